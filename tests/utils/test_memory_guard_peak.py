"""The memory guard's estimates against the measured peak (tracemalloc).

Each guarded function hands :func:`~sklearn_predmodels.utils.check_memory` its
estimate of the peak bytes before allocating; the estimate is captured by
replacing ``check_memory`` in the function's module, and compared with the peak
of numpy's traced allocations during the call: it must lie within a factor of
2 (``estimate / peak`` in [0.5, 2]). The cases are small (a few MB to some tens
of MB) but large enough for the arrays that grow with the arguments to dominate.
"""

import tracemalloc
import warnings

import numpy as np
import pytest

import sklearn_predmodels.datasets._aaa_scans as aaa_scans
import sklearn_predmodels.datasets._mdc_growth as mdc_growth
import sklearn_predmodels.datasets._mdc_windows as mdc_windows
import sklearn_predmodels.datasets._panoramic_world as panoramic_world
import sklearn_predmodels.datasets._scan_schedules as scan_schedules
import sklearn_predmodels.feature_extraction._steerable_pyramid as steerable
from sklearn_predmodels.datasets import (
    draw_scan_intervals,
    elastin_damage,
    make_aaa_cohort,
    make_aaa_scans,
    make_mdc_windows,
    make_panoramic_world,
    make_scan_schedules,
    merge_second_peak,
    resample_mdc_times,
    simulate_mdc_growth,
    translate_mdc,
)
from sklearn_predmodels.feature_extraction import steerable_pyramid

pytest.importorskip("skimage")

RNG = np.random.default_rng(0)
SETS = np.column_stack(
    [RNG.uniform(0.1, 0.9, 40), RNG.uniform(1.0, 3.0, 40), RNG.uniform(5, 17, 40)]
)
SCHEDULES = np.sort(RNG.uniform(0.0, 3.0, (10, 5)), axis=1)
CURVES = RNG.random((2000, 221))
OTHER = RNG.random((2000, 221))
SHIFTS = RNG.uniform(-5.0, 5.0, 2000)
GRID_CURVES = RNG.random((50, 40, 221))
GRID_TIMES = RNG.uniform(0.0, 39.0, (50, 10))
SERIES = RNG.random((20, 30, 221))
SERIES_TIMES = np.cumsum(RNG.uniform(0.1, 2.0, (20, 30)), axis=1)
IMAGES = RNG.random((4, 128, 128))
DAMAGES = RNG.uniform(0.0, 1.0, (3000, 1))

CASES = {
    # ------------------------------------------------------------- AAA scans
    "aaa: 2 scans of 2000 points": (
        aaa_scans,
        lambda: make_aaa_scans([0.0, 2.0], random_state=0),
    ),
    "aaa: one scan of 2e5 points": (
        aaa_scans,
        lambda: make_aaa_scans([0.0], n_points=200_000, random_state=0),
    ),
    "aaa: fine grid": (
        aaa_scans,
        lambda: make_aaa_scans([0.0], n_points=100, resolution=0.7, random_state=0),
    ),
    "aaa: a cohort": (
        aaa_scans,
        lambda: make_aaa_cohort(
            {"A": [0.0, 1.0], "B": [0.0, 2.0, 3.0]}, n_points=500, random_state=0
        ),
    ),
    # ------------------------------------------------------- panoramic world
    "world: 4 images of 480 px": (
        panoramic_world,
        lambda: make_panoramic_world(grid_shape=(2, 2), image_size=480, random_state=0),
    ),
    "world: a 300 x 1200 panorama": (
        panoramic_world,
        lambda: make_panoramic_world(
            grid_shape=(2, 1), image_size=64, render_shape=(300, 1200), random_state=0
        ),
    ),
    "world: 100 occluders": (
        panoramic_world,
        lambda: make_panoramic_world(
            grid_shape=(2, 1),
            image_size=64,
            occluders=100,
            render_shape=(60, 2000),
            random_state=0,
        ),
    ),
    "world: a 30 x 20 m room": (
        panoramic_world,
        lambda: make_panoramic_world(
            grid_shape=(2, 1),
            image_size=64,
            room_size=(30.0, 20.0),
            margin=6.0,
            random_state=0,
        ),
    ),
    # ----------------------------------------------------------- MDC simulator
    "mdc: 40 sets, 3 times": (
        mdc_growth,
        lambda: simulate_mdc_growth(SETS, [0.0, 1.0, 2.0]),
    ),
    "mdc: 5 sets, 60 times": (
        mdc_growth,
        lambda: simulate_mdc_growth(SETS[:5], np.linspace(0.0, 2.0, 60)),
    ),
    "mdc: one schedule per set": (
        mdc_growth,
        lambda: simulate_mdc_growth(SETS[:10], SCHEDULES),
    ),
    "mdc: resampling": (
        mdc_growth,
        lambda: resample_mdc_times(GRID_CURVES, np.arange(40.0), GRID_TIMES),
    ),
    "mdc: translation": (mdc_growth, lambda: translate_mdc(CURVES, SHIFTS)),
    "mdc: merge": (mdc_growth, lambda: merge_second_peak(CURVES, OTHER, shift=3.0)),
    "mdc: damage": (
        mdc_growth,
        lambda: elastin_damage(np.linspace(0, 22, 221)[None, :], DAMAGES, 2.0, 11.0),
    ),
    "mdc: windows": (mdc_windows, lambda: make_mdc_windows(SERIES, n_lags=3)),
    "mdc: windows with times": (
        mdc_windows,
        lambda: make_mdc_windows(SERIES, times=SERIES_TIMES, n_lags=5),
    ),
    "mdc: schedules": (
        scan_schedules,
        lambda: make_scan_schedules(2000, 300, random_state=0),
    ),
    "mdc: intervals": (
        scan_schedules,
        lambda: draw_scan_intervals(10**6, random_state=0),
    ),
    # ------------------------------------------ elsewhere, estimator-free
    "steerable pyramid": (
        steerable,
        lambda: steerable_pyramid(IMAGES, n_orientations=4),
    ),
}


def _estimate_and_peak(module, call, monkeypatch):
    estimates = []
    guard = module.check_memory

    def spy(n_bytes, *args, **kwargs):
        estimates.append(float(n_bytes))
        return guard(n_bytes, *args, **kwargs)

    monkeypatch.setattr(module, "check_memory", spy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tracemalloc.start()
        try:
            start = tracemalloc.get_traced_memory()[0]
            result = call()
            peak = tracemalloc.get_traced_memory()[1] - start
        finally:
            tracemalloc.stop()
    del result
    assert estimates, "the function did not consult the memory guard"
    # the guard is consulted for parts first (early refusals), then for the total
    return max(estimates), peak


# a small call per module first: imports and first-call caches stay out of the
# measurement
WARM_UP = {
    aaa_scans: lambda: make_aaa_scans([0.0], n_points=10, resolution=3.0),
    panoramic_world: lambda: make_panoramic_world(grid_shape=(1, 1), image_size=32),
    steerable: lambda: steerable_pyramid(IMAGES[0, :16, :16], n_orientations=2),
}


@pytest.mark.parametrize("case", list(CASES))
def test_estimate_is_within_twice_the_measured_peak(case, monkeypatch):
    module, call = CASES[case]
    WARM_UP.get(module, lambda: None)()
    estimate, peak = _estimate_and_peak(module, call, monkeypatch)
    assert peak > 1e6, "too small a case: fixed overheads would dominate"
    assert 0.5 <= estimate / peak <= 2.0, (estimate, peak)


@pytest.mark.parametrize("cached", [False, True], ids=["first call", "cached filters"])
@pytest.mark.parametrize("n_orientations", [2, 8, 16])
def test_pyramid_estimate_counts_the_filters_of_a_new_shape(
    cached, n_orientations, monkeypatch
):
    """One image: building the filters of a new shape is most of the peak."""
    image = IMAGES[0]
    steerable._PLANS.clear()
    if cached:
        steerable_pyramid(image, height=3, n_orientations=n_orientations)
    estimate, peak = _estimate_and_peak(
        steerable,
        lambda: steerable_pyramid(image, height=3, n_orientations=n_orientations),
        monkeypatch,
    )
    assert 0.5 <= estimate / peak <= 2.0, (estimate, peak)
