"""Simulated AAA scans: MASS growth, surfaces and the real CT aorta."""

import json

import numpy as np
import pytest
from _paths import shared_data

from sklearn_predmodels.datasets import make_aaa_cohort, make_aaa_scans
from sklearn_predmodels.datasets._aaa_scans import MASS_GROWTH_MEN, PATIENT_SCAN_TIMES

pytest.importorskip("skimage")


def test_parametric_scans_follow_the_mass_model():
    times = [0.0, 1.0, 2.5, 4.0]
    data = make_aaa_scans(times, n_points=400, noise=0.0, random_state=0)
    assert data.points.shape == (1600, 4)
    np.testing.assert_array_equal(np.unique(data.points[:, 3]), times)
    b0, b1 = data.random_effects
    p = MASS_GROWTH_MEN
    expected = 10.0 * np.exp(
        p["beta0"] + b0 + (p["beta1_per_year"] + b1) * np.array(times)
    )
    np.testing.assert_allclose(data.max_diameters, expected, rtol=1e-12)
    # the surface's largest diameter is the MASS diameter (marching-cubes step 1.5 mm)
    for mesh, d in zip(data.meshes, data.max_diameters):
        v = mesh.vertices
        trunk = v[(v[:, 2] > 45) & (v[:, 2] < 65)]
        measured = 2.0 * np.max(np.linalg.norm(trunk[:, :2], axis=1))
        assert abs(measured - d) < 1.5
    # noiseless points lie on the trunk r(z) = 10 + bulge * exp(-(z - 55)^2 / 2 18^2)
    resid = _trunk_residual(data, 0)
    assert np.max(np.abs(resid)) < 0.3


def _trunk_residual(data, scan):
    pts = data.points[data.scan_index == scan, :3]
    pts = pts[(pts[:, 2] > 20) & (pts[:, 2] < 100)]
    bulge = data.max_diameters[scan] / 2 - 10.0
    radius = 10.0 + bulge * np.exp(-0.5 * ((pts[:, 2] - 55.0) / 18.0) ** 2)
    return np.linalg.norm(pts[:, :2], axis=1) - radius


def test_reproducible_and_noise_level():
    a = make_aaa_scans([0.0, 1.0], n_points=300, noise=0.5, random_state=3)
    b = make_aaa_scans([0.0, 1.0], n_points=300, noise=0.5, random_state=3)
    np.testing.assert_array_equal(a.points, b.points)
    # the normal component of an isotropic N(0, 0.5^2) offset is N(0, 0.5^2)
    resid = _trunk_residual(a, 0)
    assert 0.4 < np.std(resid) < 0.6


def test_growth_parameters_from_the_shared_json_match_the_embedded_defaults():
    path = shared_data("aaa", "growth_parameters.json")
    data = json.loads(path.read_text())
    for key, value in MASS_GROWTH_MEN.items():
        assert data["mass_log_linear_growth_men"][key] == value
    for pid, times in PATIENT_SCAN_TIMES.items():
        assert data["seed_scan_times_years"][pid] == times
    a = make_aaa_scans([0.0, 1.0], n_points=50, growth_parameters=path, random_state=0)
    b = make_aaa_scans([0.0, 1.0], n_points=50, random_state=0)
    np.testing.assert_array_equal(a.max_diameters, b.max_diameters)


def test_real_ct_aorta_with_a_growing_bulge():
    path = shared_data("aaa", "vmtk_aorta", "aorta-surface.stl")
    data = make_aaa_scans([0.0, 2.0, 4.0], geometry=path, n_points=500, random_state=0)
    assert data.points.shape == (1500, 4)
    widths = []
    for mesh in data.meshes:
        v = mesh.vertices
        sl = v[np.abs(v[:, 1] - 156.5) < 3.0]  # the trunk, where the bulge sits
        widths.append(np.ptp(sl[:, 0]))
        assert len(mesh.faces) == 12932  # same topology as the CT surface
    assert widths[0] < widths[1] < widths[2]


def test_cohort_uses_the_dissertation_schedule():
    cohort = make_aaa_cohort(
        {"P5": PATIENT_SCAN_TIMES["P5"], "P7": PATIENT_SCAN_TIMES["P7"]},
        n_points=100,
        random_state=0,
    )
    assert sorted(cohort) == ["P5", "P7"]
    np.testing.assert_array_equal(cohort["P5"].times, PATIENT_SCAN_TIMES["P5"])
    assert not np.allclose(cohort["P5"].random_effects, cohort["P7"].random_effects)


def test_bad_input():
    with pytest.raises(ValueError, match="strictly increasing"):
        make_aaa_scans([1.0, 0.0])
    with pytest.raises(ValueError, match="geometry"):
        make_aaa_scans([0.0], geometry=3)
    with pytest.raises(FileNotFoundError):
        make_aaa_scans([0.0], geometry="/no/such/file.stl")
    with pytest.raises(ValueError, match="lacks"):
        make_aaa_scans([0.0], growth_parameters={"beta0": 1.0})


def test_growth_parameters_out_of_range_are_rejected():
    for key, value, match in [
        ("rho", 2.0, "correlation, must lie in"),
        ("sigma0", -0.1, r"'sigma0'\] is a standard deviation"),
        ("beta0", np.nan, "finite"),
    ]:
        params = {**MASS_GROWTH_MEN, key: value}
        with pytest.raises(ValueError, match=match):
            make_aaa_scans([0.0, 1.0], n_points=10, growth_parameters=params)


def test_far_future_scan_times_raise_before_allocating():
    """A 100-year scan (a 2 m aneurysm for this seed): the surfaces are refused first."""
    from sklearn_predmodels.datasets._aaa_scans import _parametric_grid_bytes
    from sklearn_predmodels.utils import MemoryBudgetError, memory_budget

    with (
        memory_budget(10**9),
        pytest.raises(
            MemoryBudgetError, match=r"parametric surfaces of 2 scans.*scan time 100 y"
        ),
    ):
        make_aaa_scans(scan_times=[0, 100], n_points=100, random_state=0)
    # centuries overflow the MASS model's diameter: a clear error, whatever the budget
    with memory_budget(None), pytest.raises(ValueError, match="scan_times up to 1e"):
        make_aaa_scans(scan_times=[0, 1e5], n_points=100, random_state=0)
    # the estimate for an ordinary 50 mm aneurysm is small (tens of MB)
    assert _parametric_grid_bytes(50.0, 1.5) < 2e8


def test_growth_scale_multiplies_the_growth_rate():
    kw = dict(n_points=50, noise=0.0, random_state=3)
    base = make_aaa_scans([0.0, 2.0], **kw)
    fast = make_aaa_scans([0.0, 2.0], growth_scale=4.0, **kw)
    np.testing.assert_allclose(fast.max_diameters[0], base.max_diameters[0])
    slope = np.log(base.max_diameters[1] / base.max_diameters[0])
    np.testing.assert_allclose(
        np.log(fast.max_diameters[1] / fast.max_diameters[0]), 4.0 * slope
    )
    cohort = make_aaa_cohort(
        {"A": [0, 1], "B": [0, 1]}, n_points=20, growth_scale={"A": 3.0}, random_state=0
    )
    assert set(cohort) == {"A", "B"}
    with pytest.raises(ValueError, match="growth_scale"):
        make_aaa_scans([0.0, 1.0], growth_scale="fast")
