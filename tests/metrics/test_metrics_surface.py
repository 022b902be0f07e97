"""Hausdorff distances (dissertation Appendix B eq. (6)) against scipy's documented example."""

import numpy as np
import pytest
from scipy.spatial.distance import directed_hausdorff

from sklearn_predmodels.metrics import directed_hausdorff_distance, hausdorff_distance

U = np.array([(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)])
V = np.array([(2.0, 0.0), (0.0, 2.0), (-2.0, 0.0), (0.0, -4.0)])


def test_scipy_docstring_example():
    assert directed_hausdorff_distance(U, V) == pytest.approx(
        2.23606797749979, abs=1e-14
    )
    assert directed_hausdorff_distance(V, U) == pytest.approx(3.0, abs=1e-14)
    assert hausdorff_distance(U, V) == 3.0
    assert hausdorff_distance(V, U) == 3.0


def test_matches_scipy_on_random_3d_clouds():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(300, 3)), rng.normal(size=(200, 3)) + 0.3
    assert directed_hausdorff_distance(a, b) == pytest.approx(
        directed_hausdorff(a, b)[0]
    )
    expected = max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0])
    assert hausdorff_distance(a, b) == pytest.approx(expected)


def test_accepts_a_mesh():
    trimesh = pytest.importorskip("trimesh")
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=2.0)
    assert hausdorff_distance(sphere, sphere.vertices) == 0.0
    assert hausdorff_distance(sphere, np.zeros((1, 3))) == pytest.approx(2.0)


def test_bad_input():
    with pytest.raises(ValueError, match="same number of dimensions"):
        hausdorff_distance(U, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-empty"):
        hausdorff_distance(np.zeros((0, 2)), U)
    with pytest.raises(ValueError, match="finite"):
        hausdorff_distance(np.array([[np.nan, 0.0]]), U)


def test_mean_surface_distance_reference_example():
    """REFERENCE.md: u -> v nearest (1, 1, 1, sqrt 5), v -> u (1, 1, 1, 3)."""
    from sklearn_predmodels.metrics import mean_surface_distance

    expected = 0.5 * ((3.0 + np.sqrt(5.0)) / 4.0 + 6.0 / 4.0)
    assert expected == pytest.approx(1.404508, abs=1e-6)
    assert mean_surface_distance(U, V) == pytest.approx(expected, abs=1e-12)
    assert mean_surface_distance(V, U) == pytest.approx(expected, abs=1e-12)
    assert mean_surface_distance(U, U) == 0.0
    # brute force on random clouds
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(70, 3))
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    brute = 0.5 * (d.min(1).mean() + d.min(0).mean())
    assert mean_surface_distance(a, b) == pytest.approx(brute, rel=1e-12)
    with pytest.raises(ValueError, match="same number of dimensions"):
        mean_surface_distance(U, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-empty"):
        mean_surface_distance(np.zeros((0, 2)), U)
