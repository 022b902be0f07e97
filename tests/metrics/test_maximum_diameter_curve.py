"""maximum_diameter_curve on an analytic tube and on vmtk's real aorta."""

import numpy as np
import pytest
from _paths import shared_data
from scipy.spatial import cKDTree

from sklearn_predmodels.metrics import maximum_diameter_curve

trimesh = pytest.importorskip("trimesh")


def _bulged_tube(h=0.6):
    """Capped tube of radius R(z) = 4 + 1.5 exp(-z^2 / 64), by marching cubes."""
    measure = pytest.importorskip("skimage.measure")
    z = np.arange(-25, 25 + h, h)
    x = np.arange(-7, 7 + h, h)
    X, Y, Z = np.meshgrid(x, x, z, indexing="ij")
    field = np.maximum(
        np.sqrt(X**2 + Y**2) - (4 + 1.5 * np.exp(-(Z**2) / 64)), np.abs(Z) - 22
    )
    v, f, _, _ = measure.marching_cubes(field, 0.0, spacing=(h, h, h))
    return trimesh.Trimesh(v + [x[0], x[0], z[0]], f)


def _exact_diameter(z):
    """Largest ball centred on the axis at z: 2 R / sqrt(1 + R'^2) to first order."""
    R = 4 + 1.5 * np.exp(-(z**2) / 64)
    dR = -1.5 * 2 * z / 64 * np.exp(-(z**2) / 64)
    return 2 * R / np.sqrt(1 + dR**2)


def test_analytic_tube():
    mesh = _bulged_tube()
    d, points, s = maximum_diameter_curve(
        mesh, n_points=41, source=[0, 0, -22], target=[0, 0, 22], return_centerline=True
    )
    assert d.shape == (41,) and points.shape == (41, 3)
    np.testing.assert_allclose(np.diff(s), s[-1] / 40)
    middle = np.abs(points[:, 2]) < 15
    assert middle.sum() > 20
    np.testing.assert_allclose(points[middle, :2], 0, atol=0.2)  # on the axis
    err = np.abs(d - _exact_diameter(points[:, 2]))[middle]
    assert err.max() < 0.15
    assert d.max() == pytest.approx(11.0, abs=0.15)
    # without seeds: the same curve, from end to end
    auto, auto_points, _ = maximum_diameter_curve(
        mesh, n_points=41, return_centerline=True
    )
    near = np.abs(auto_points[:, 2]) < 15
    err = np.abs(auto - _exact_diameter(auto_points[:, 2]))[near]
    assert err.max() < 0.2


@pytest.fixture(scope="module")
def aorta():
    from sklearn_predmodels.datasets import load_vmtk_aorta

    return load_vmtk_aorta(shared_data("aaa", "vmtk_aorta"))


def test_vmtk_aorta_main_branch_with_vmtk_seeds(aorta):
    """Seeded at vmtk's own end points: index-by-index against vmtk's 221 diameters."""
    branch = aorta.centerline.branches[0]
    ends = aorta.centerline.points[branch[[0, -1]]]
    d, points, s = maximum_diameter_curve(
        aorta.mesh, source=ends[0], target=ends[1], return_centerline=True
    )
    assert d.shape == (221,)
    err = np.abs(d - aorta.diameter[0])
    # measured: median 0.10 mm, 90th percentile 0.16 mm (diameters 6.7-15.2 mm)
    assert np.median(err) <= 1.0
    assert np.median(err) < 0.2
    assert np.percentile(err, 90) < 0.3
    assert s[-1] == pytest.approx(aorta.s[0, -1], rel=0.03)


def test_vmtk_aorta_automatic_main_branch(aorta):
    """No seeds: the longest centerline is vmtk's main branch (inlet -> branch 0)."""
    cl = aorta.centerline
    branch = cl.branches[0]
    d, points, _ = maximum_diameter_curve(aorta.mesh, return_centerline=True)
    # oriented from the wide inlet; ends near vmtk's inlet and branch-0 outlet
    assert np.linalg.norm(points[0] - cl.points[branch[0]]) < 8
    assert np.linalg.norm(points[-1] - cl.points[branch[-1]]) < 8
    # compare where both curves exist: each sample against the nearest vmtk point
    _, j = cKDTree(cl.points[branch]).query(points)
    inner = (j > 0) & (j < len(branch) - 1)
    err = np.abs(d - 2 * cl.radius[branch][j])[inner]
    assert inner.sum() > 150
    assert np.median(err) <= 1.0  # measured 0.10 mm


def test_bad_input():
    with pytest.raises(TypeError, match="trimesh"):
        maximum_diameter_curve(np.zeros((4, 3)))
    tube = trimesh.creation.cylinder(radius=2.0, height=10.0, sections=16)
    with pytest.raises(ValueError, match="n_points"):
        maximum_diameter_curve(tube, n_points=1)
    with pytest.raises(ValueError, match="spacing"):
        maximum_diameter_curve(tube, spacing=0.0)
    with pytest.raises(ValueError, match="both source and target"):
        maximum_diameter_curve(tube, source=[0, 0, 0])
    with pytest.raises(ValueError, match="faces"):
        maximum_diameter_curve((tube.vertices, tube.faces + 1000))


def _noisy_cylinder():
    tube = trimesh.creation.cylinder(radius=3.0, height=20.0, sections=32)
    v, f = trimesh.remesh.subdivide_to_size(tube.vertices, tube.faces, max_edge=1.0)
    return v + np.random.default_rng(0).normal(scale=0.01, size=v.shape), f


def test_units_scale_with_spacing_and_smoothing():
    v, f = _noisy_cylinder()
    ends = np.array([[0, 0, -10], [0, 0, 10]])
    mm = maximum_diameter_curve((v, f), n_points=11, source=ends[0], target=ends[1])
    # the same tube in metres, with the parameters in metres: the same curve
    metres = maximum_diameter_curve(
        (v * 1e-3, f),
        n_points=11,
        source=ends[0] * 1e-3,
        target=ends[1] * 1e-3,
        spacing=3e-4,
        smoothing=1e-3,
    )
    np.testing.assert_allclose(metres * 1e3, mm, rtol=1e-5)
    # millimetre defaults on a metre mesh: the smoothing would erase the curve
    with pytest.warns(UserWarning, match="smoothing=1.0 is more than a quarter"):
        maximum_diameter_curve(
            (v * 1e-3, f), n_points=11, source=ends[0] * 1e-3, target=ends[1] * 1e-3
        )
    # millimetre defaults on a micrometre mesh: refused before sampling ~3e10 points
    with pytest.raises(ValueError, match="spacing=0.3 would sample about"):
        maximum_diameter_curve((v * 1e3, f), n_points=11)


@pytest.mark.parametrize("seeded", [False, True])
def test_exact_trimesh_cylinder_is_not_zigzagged(seeded):
    """A trimesh cylinder of radius 5: co-circular rings used to break the Voronoi step.

    Without the internal joggle the centerline zigzagged to the wall (median 5.95,
    seeded samples down to 5.13). The inscribed diameter of the 32-gon is
    10 cos(pi / 32) = 9.952.
    """
    h = 40.0
    tube = trimesh.creation.cylinder(radius=5.0, height=h)
    kw = {"source": [0, 0, -h / 2], "target": [0, 0, h / 2]} if seeded else {}
    d, points, _ = maximum_diameter_curve(tube, return_centerline=True, **kw)
    interior = np.abs(points[:, 2]) < h / 2 - 6
    assert interior.sum() > 140
    np.testing.assert_allclose(d[interior], 10.0, rtol=0.02)
    assert np.median(d[interior]) == pytest.approx(10 * np.cos(np.pi / 32), abs=0.01)
    np.testing.assert_allclose(points[interior, :2], 0, atol=0.2)  # on the axis


def test_open_mesh_is_refused():
    tube = trimesh.creation.cylinder(radius=5.0, height=40.0)
    top = tube.triangles_center[:, 2] > 19.9  # drop the top cap
    open_tube = (tube.vertices, tube.faces[~top])
    with pytest.raises(ValueError, match="not a closed.*one face only"):
        maximum_diameter_curve(open_tube)
    with pytest.raises(ValueError, match="not a closed"):
        maximum_diameter_curve(trimesh.Trimesh(tube.vertices, tube.faces[~top]))
    with pytest.raises(ValueError, match="faces: a closed surface needs"):
        maximum_diameter_curve((tube.vertices, tube.faces[:3]))
