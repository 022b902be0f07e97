"""DGPIS on simulated AAA scans: the sampling floor, forecasts against the last scan.

Smaller settings than ``examples/ch4_dgpis_aaa.py`` (600 points per scan for the
floor on the whole cohort, two patients at 2,000 points for the fast-growth
claim); the example prints the same claims on the full cohort.
"""

import warnings

import numpy as np
import pytest
from _paths import shared_data
from sklearn.exceptions import ConvergenceWarning
from threadpoolctl import threadpool_limits

from sklearn_predmodels.datasets import make_aaa_cohort, make_aaa_scans
from sklearn_predmodels.datasets._aaa_scans import (
    PATIENT_SCAN_TIMES,
    fast_growth_scales,
)
from sklearn_predmodels.gaussian_process import (
    DGPISRegressor,
    evaluate_surface_forecast,
    point_cloud_max_diameter,
)
from sklearn_predmodels.metrics import hausdorff_distance, mean_surface_distance

pytest.importorskip("skimage")
TIMES = [0.0, 1.11, 2.15, 3.2]  # the dissertation's patient P7
N_POINTS = 600
FAST = dict(grid_shape=24, max_points=400, subsample=300, max_iter=10, random_state=0)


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


def _floor_ratios(data, model):
    """(mean distance, Hausdorff) of the surface over those of a fresh sample."""
    import trimesh

    n = len(data.times)
    test = data.points[data.scan_index == n - 1, :3]
    pred = model.predict_point_cloud(data.times[-1])
    assert len(pred) == len(test)
    fresh, _ = trimesh.sample.sample_surface(data.meshes[-1], len(test), seed=1)
    fresh += 0.5 * np.random.default_rng(1).standard_normal(fresh.shape)
    return (
        mean_surface_distance(pred, test) / mean_surface_distance(fresh, test),
        hausdorff_distance(pred, test) / hausdorff_distance(fresh, test),
    )


def _fit_no_bound(X, **kw):
    """Fit and check that no hyperparameter ends at a bound."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = DGPISRegressor(**{**FAST, **kw}).fit(X)
    at_bound = [str(w.message) for w in caught if w.category is ConvergenceWarning]
    assert not at_bound, at_bound
    return model


@pytest.fixture(scope="module")
def cohort():
    """The 7 patients of the dissertation's Table 4.1, 600 points per scan, MASS growth."""
    return make_aaa_cohort(n_points=N_POINTS, random_state=0)


@pytest.mark.slow
@pytest.mark.parametrize("pid", sorted(PATIENT_SCAN_TIMES))
def test_sampling_floor_and_interior_optima_on_the_cohort(cohort, pid):
    """Target scan in training, every patient of Table 4.1 (600 points per scan).

    The surface is as close to the scan as a fresh noisy sample of the true
    surface with as many points (mean distance and Hausdorff within 1.15x),
    and the maximum-likelihood hyperparameters are interior (no
    ConvergenceWarning) with sigma_t beyond three times the longest scan gap.
    """
    data = cohort[pid]
    model = _fit_no_bound(data.points)
    ratios = _floor_ratios(data, model)
    assert max(ratios) <= 1.15, ratios
    assert model.hyperparameters_[1] > 3 * np.diff(data.times).max()


@pytest.mark.slow
def test_sampling_floor_on_the_ct_aorta():
    """The same on the real vmtk CT aorta with a growing bulge."""
    path = shared_data("aaa", "vmtk_aorta", "aorta-surface.stl")
    data = make_aaa_scans(TIMES, geometry=path, n_points=N_POINTS, random_state=0)
    ratios = _floor_ratios(data, _fit_no_bound(data.points))
    assert max(ratios) <= 1.15, ratios


@pytest.mark.slow
def test_unsigned_field_is_far_from_the_floor():
    """The dissertation's unsigned field on the same grid (P7 times)."""
    data = make_aaa_scans(TIMES, n_points=N_POINTS, random_state=0)
    test = data.points[data.scan_index == 3, :3]
    pred = _fit(data.points).predict_point_cloud(TIMES[-1])
    unsigned = _fit(
        data.points, field="unsigned", growth="em", forecast_origin="smoothed"
    )
    old = unsigned.predict_point_cloud(TIMES[-1])
    assert mean_surface_distance(old, test) > 1.1 * mean_surface_distance(pred, test)


def test_fast_growth_forecast_beats_the_last_scan(fast_growth):
    """600 points, one patient: the baselines and the coverage of the band."""
    data, model, test, last = fast_growth
    grown = (data.max_diameters[-1] - data.max_diameters[-2]) / 2
    assert grown >= 3.0
    scores = evaluate_surface_forecast(model, TIMES[-1], test, last)
    dg, ls = scores["dgpis"], scores["last_scan"]
    assert scores["diameter_method"] == "points"
    assert dg["mean_distance"] <= 0.95 * ls["mean_distance"]
    # the growth extrapolation is what wins: A = 0 is no better than the last scan
    assert dg["mean_distance"] < 0.95 * scores["zero_growth"]["mean_distance"]
    assert set(scores) == {
        "true_max_diameter",
        "diameter_method",
        "dgpis",
        "last_scan",
        "zero_growth",
        "st_gp",
    }
    assert dg["coverage"] >= 0.9


@pytest.mark.slow
def test_fast_growth_claim_on_two_patients():
    """The example's fast-growth claim at 2,000 points (P5 and P7, 24^3 grid).

    The last four scans, the bulge radius growing 3.5 mm over the last gap:
    DGPIS beats the last scan on every patient, its mean surface distance is
    at least 20% lower, its maximum-diameter error (inscribed spheres on the
    meshes) lower, and the 95% band covers >= 90% of the true points.
    """
    schedule = {
        p: list(np.subtract(PATIENT_SCAN_TIMES[p][-4:], PATIENT_SCAN_TIMES[p][-4]))
        for p in ("P5", "P7")
    }
    cohort = make_aaa_cohort(
        schedule,
        n_points=2000,
        growth_scale=fast_growth_scales(schedule, random_state=0),
        random_state=0,
    )
    rows = []
    for data in cohort.values():
        train, test, last = _split(data)
        model = _fit(train)
        rows.append(
            evaluate_surface_forecast(
                model,
                data.times[-1],
                test,
                last,
                baselines=False,
                true_mesh=data.meshes[-1],
                last_mesh=data.meshes[-2],
            )
        )
    dg = np.array([r["dgpis"]["mean_distance"] for r in rows])
    ls = np.array([r["last_scan"]["mean_distance"] for r in rows])
    assert np.all(dg < ls)
    assert dg.mean() <= 0.8 * ls.mean()
    assert all(r["diameter_method"] == "mesh" for r in rows)
    d_dg = np.mean([r["dgpis"]["max_diameter_error"] for r in rows])
    d_ls = np.mean([r["last_scan"]["max_diameter_error"] for r in rows])
    assert d_dg < d_ls
    assert min(r["dgpis"]["coverage"] for r in rows) >= 0.9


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
            subsample=100,
            max_iter=2,
            noise_std_bounds=(10.0, 20.0),
            random_state=0,
        ).fit(data.points)
    messages = [str(w.message) for w in record if w.category is ConvergenceWarning]
    # the point noise is 0.5 mm: the likelihood wants a noise std below 10
    assert any("noise_std" in m and "lower bound" in m for m in messages)


def test_max_diameter_estimates_match_the_mass_diameter():
    """Inscribed spheres on the true mesh within 0.5 mm; slab circles within 2 mm."""
    from sklearn_predmodels.gaussian_process._dgpis_evaluation import (
        mesh_max_diameter,
    )

    data = make_aaa_scans([0.0, 3.0], n_points=2000, random_state=1)
    for k in (0, 1):
        d = mesh_max_diameter(data.meshes[k])
        assert abs(d - data.max_diameters[k]) < 0.5
        # the slab-circle estimate on the noisy points is coarser
        d = point_cloud_max_diameter(data.points[data.scan_index == k, :3])
        assert abs(d - data.max_diameters[k]) < 2.0
    with pytest.raises(ValueError, match="points must have shape"):
        point_cloud_max_diameter(np.zeros((5, 3)))
