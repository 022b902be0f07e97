"""DGPIS on simulated AAA scans: the sampling floor, forecasts against the last scan.

Smaller settings than ``examples/ch4_dgpis_aaa.py`` (600 points per scan, one
patient per claim); the example prints the same claims on the full cohort.
"""

import warnings

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from sklearn_predmodels.datasets import make_aaa_scans
from sklearn_predmodels.gaussian_process import (
    DGPISRegressor,
    evaluate_surface_forecast,
    point_cloud_max_diameter,
)
from sklearn_predmodels.metrics import hausdorff_distance, mean_surface_distance

pytest.importorskip("skimage")
TIMES = [0.0, 1.11, 2.15, 3.2]  # seed patient P7
N_POINTS = 600
FAST = dict(grid_shape=24, max_points=400, n_subsample=300, max_iter=10, random_state=0)


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _fit(X, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return DGPISRegressor(**{**FAST, **kw}).fit(X)


def _split(data):
    n = len(data.times)
    test = data.points[data.scan_index == n - 1, :3]
    last = data.points[data.scan_index == n - 2, :3]
    return data.points[data.scan_index < n - 1], test, last


@pytest.fixture(scope="module")
def fast_growth():
    """Bulge radius +3.9 mm between the last two scans (growth_scale 4)."""
    data = make_aaa_scans(TIMES, n_points=N_POINTS, growth_scale=4.0, random_state=3)
    train, test, last = _split(data)
    return data, _fit(train), test, last


@pytest.mark.slow
def test_surface_at_the_sampling_floor():
    """Target scan in training: as close to it as a fresh sample (within 1.15x)."""
    import trimesh

    data = make_aaa_scans(TIMES, n_points=N_POINTS, random_state=0)
    test = data.points[data.scan_index == 3, :3]
    model = _fit(data.points)
    pred = model.predict_point_cloud(TIMES[-1])
    assert len(pred) == N_POINTS
    fresh, _ = trimesh.sample.sample_surface(data.meshes[-1], N_POINTS, seed=1)
    fresh += 0.5 * np.random.default_rng(1).standard_normal(fresh.shape)
    assert mean_surface_distance(pred, test) <= 1.15 * mean_surface_distance(
        fresh, test
    )
    assert hausdorff_distance(pred, test) <= 1.15 * hausdorff_distance(fresh, test)
    # the seed's unsigned field on the same grid: far from the floor (issue item 1)
    seed = _fit(data.points, field="unsigned", growth="em", forecast_origin="smoothed")
    old = seed.predict_point_cloud(TIMES[-1])
    assert mean_surface_distance(old, test) > 1.1 * mean_surface_distance(pred, test)


def test_fast_growth_forecast_beats_the_last_scan(fast_growth):
    data, model, test, last = fast_growth
    grown = (data.max_diameters[-1] - data.max_diameters[-2]) / 2
    assert grown >= 3.0
    scores = evaluate_surface_forecast(model, TIMES[-1], test, last)
    dg, ls = scores["dgpis"], scores["last_scan"]
    # 600 points per scan: 7% lower here; 20-25% at the example's 2,000 points
    assert dg["mean_distance"] <= 0.95 * ls["mean_distance"]
    assert dg["max_diameter_error"] < ls["max_diameter_error"]
    # the growth extrapolation is what wins: A = 0 is no better than the last scan
    assert dg["mean_distance"] < 0.95 * scores["zero_growth"]["mean_distance"]
    assert set(scores) == {
        "true_max_diameter",
        "dgpis",
        "last_scan",
        "zero_growth",
        "st_gp",
    }
    # the predictive band covers the true surface
    assert dg["coverage"] >= 0.9


@pytest.mark.slow
def test_realistic_growth_holds_still(fast_growth):
    """MASS growth (radius +0.3 mm): no worse than the last scan (within 5%)."""
    data = make_aaa_scans(TIMES, n_points=N_POINTS, random_state=0)
    train, test, last = _split(data)
    model = _fit(train)
    pred = model.predict_point_cloud(TIMES[-1])
    assert mean_surface_distance(pred, test) <= 1.05 * mean_surface_distance(last, test)
    # the shrunk growth rate is small at the wall: the forecast field moves the
    # last scan's surface by well under a millimetre
    at_last = np.column_stack([last, np.full(len(last), TIMES[-1])])
    at_scan = np.column_stack([last, np.full(len(last), TIMES[-2])])
    moved = np.abs(model.predict(at_last) - model.predict(at_scan))
    assert np.median(moved) < 0.3


def test_sample_surfaces_spread_with_the_horizon(fast_growth):
    _, model, _, _ = fast_growth
    t_last = model.scan_times_[-1]
    near = model.sample_surfaces(t_last + 0.1, 20, random_state=0, n_points=200)
    far = model.sample_surfaces(t_last + 3.0, 20, random_state=0, n_points=200)
    spread = [np.std(np.stack(s), axis=0).mean() for s in (near, far)]
    assert spread[1] > spread[0] > 0


def test_hyperparameter_at_a_bound_warns_with_its_name():
    data = make_aaa_scans(TIMES[:2], n_points=200, random_state=0)
    from sklearn.exceptions import ConvergenceWarning

    with pytest.warns(ConvergenceWarning) as record:
        DGPISRegressor(
            grid_shape=8,
            max_points=100,
            n_subsample=100,
            max_iter=2,
            noise_std_bounds=(10.0, 20.0),
            random_state=0,
        ).fit(data.points)
    messages = [str(w.message) for w in record if w.category is ConvergenceWarning]
    # the point noise is 0.5 mm: the likelihood wants a noise std below 10
    assert any("noise_std" in m and "lower bound" in m for m in messages)


def test_point_cloud_max_diameter_matches_the_mass_diameter():
    data = make_aaa_scans([0.0, 3.0], n_points=2000, random_state=1)
    for k in (0, 1):
        d = point_cloud_max_diameter(data.points[data.scan_index == k, :3])
        assert abs(d - data.max_diameters[k]) < 1.0
    with pytest.raises(ValueError, match="points must have shape"):
        point_cloud_max_diameter(np.zeros((5, 3)))
