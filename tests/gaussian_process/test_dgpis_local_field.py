"""The partition-of-unity scan field against the exact one (DGPIS, dissertation eq. (4.5))."""

import functools
import pickle

import numpy as np
import pytest

from sklearn_predmodels.gaussian_process import _dgpis_path
from sklearn_predmodels.gaussian_process._dgpis_field import (
    ScanField,
    signed_observations,
)
from sklearn_predmodels.gaussian_process._dgpis_local_field import (
    LocalScanField,
    scan_field,
)
from sklearn_predmodels.gaussian_process._surface_extraction import (
    project_to_level_set,
)

SF, SN, OFFSET = 0.1, 0.005, 0.03
# short length scales: several exact cells; long ones: one inducing-point cell
SHORT = np.array([0.04, 0.04, 0.08])
LONG = np.array([0.15, 0.15, 0.3])


def _tube(n=800, seed=0):
    """A noisy tube (radius 0.3, axis 2) in the unit box and its observations (4.7)."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(0.0, 2.0 * np.pi, n)
    pts = np.column_stack(
        [0.5 + 0.3 * np.cos(th), 0.5 + 0.3 * np.sin(th), rng.uniform(0.1, 0.9, n)]
    )
    pts += 0.003 * rng.standard_normal(pts.shape)
    x, y, _, _ = signed_observations(pts, OFFSET)
    return pts, x, y


@pytest.fixture(scope="module")
def tube():
    return _tube()


@pytest.fixture(scope="module", params=["short", "long"])
def fields(request, tube):
    # long length scales: inducing points pay off once the observations
    # outnumber them about two to one (n m^2 < n^3 / 3)
    pts, x, y = tube if request.param == "short" else _tube(n=1600, seed=5)
    ls = SHORT if request.param == "short" else LONG
    max_local = 600 if request.param == "short" else 500
    exact = ScanField(x, y, SF, ls, SN, 0.0)
    local = LocalScanField(x, y, SF, ls, SN, 0.0, max_local=max_local)
    return request.param, pts, exact, local


def _grid():
    axes = [np.linspace(0.0, 1.0, 21)] * 3
    mesh = np.meshgrid(*axes, indexing="ij")
    return axes, np.column_stack([g.ravel() for g in mesh])


def test_cells_are_what_the_regime_needs(fields):
    kind, _, _, local = fields
    n = len(local.x)
    if kind == "short":
        # several exact cells, each factorising at most its own observations
        assert local.n_cells >= 5
        assert all(c.centres is None for c in local._cells)
        assert local.factor_sizes.max() < n / 2
    else:
        # long length scales: one cell, inducing points instead of all n
        assert local.n_cells == 1 and local._cells[0].centres is not None
        assert local.factor_sizes.max() < 0.5 * n
    assert np.all(local.factor_sizes <= max(local.max_local, 2 * local.max_inducing))


def test_grid_mean_matches_the_exact_field(fields):
    kind, _, exact, local = fields
    axes, sites = _grid()
    near = exact._tree.query(sites / exact.length_scales)[0] < 1.0
    diff = np.abs(local.grid_mean(axes) - exact.grid_mean(axes))
    # measured max / signal_std within 1 length scale of the data:
    # 0.019 (short, 7 exact cells), 0.0004 (long, 1,814 inducing points)
    tol = 0.04 if kind == "short" else 0.002
    assert diff[near].max() < tol * SF
    assert diff.max() < 0.2 * SF  # measured 0.11 (short), 0.002 (long)
    # the grid path and the scattered path are the same blended field
    np.testing.assert_allclose(local.mean(sites), local.grid_mean(axes), atol=1e-10)


def test_mean_and_gradient_match_near_the_surface(fields):
    kind, pts, exact, local = fields
    rng = np.random.default_rng(1)
    q = pts + 0.3 * exact.length_scales * rng.standard_normal(pts.shape)
    me, ge = exact.mean(q, return_grad=True)
    ml, gl = local.mean(q, return_grad=True)
    assert np.abs(me - ml).max() < (0.04 if kind == "short" else 0.002) * SF
    rel = np.linalg.norm(ge - gl, axis=1) / np.linalg.norm(ge, axis=1)
    assert np.percentile(rel, 99) < (0.08 if kind == "short" else 0.005)


def test_weights_are_a_partition_of_unity(fields):
    _, _, _, local = fields
    rng = np.random.default_rng(2)
    z = rng.uniform(-0.1, 1.1, size=(3000, 3)) / local.length_scales
    total = np.zeros(len(z))
    grad = np.zeros(z.shape)
    for j, rows in local._covering(z):
        w, g = local._cells[j].weight(z[rows], local.overlap, return_grad=True)
        assert np.all(w >= 0)
        total[rows] += w
        grad[rows] += g
    np.testing.assert_allclose(total, 1.0, atol=1e-12)
    np.testing.assert_allclose(grad, 0.0, atol=1e-10)


def test_mean_and_gradient_are_continuous_across_the_blending_zones(tube):
    _, x, y = tube
    local = LocalScanField(x, y, SF, SHORT, SN, 0.0, max_local=600)
    assert len(local._nodes) >= 2
    # a segment through a split plane and both ends of its blending zone
    axis, plane = (
        int(local._nodes[0, 0]),
        local._nodes[0, 1] * SHORT[int(local._nodes[0, 0])],
    )
    delta = local.overlap * SHORT[axis]
    base = x[np.argmin(np.abs(x[:, axis] - plane))].copy()
    h = 1e-6
    for c in (plane - delta, plane, plane + delta):
        pts = np.repeat(base[None], 2, axis=0)
        pts[:, axis] = [c - h, c + h]
        m, g = local.mean(pts, return_grad=True)
        # the value changes by the gradient times the step; the gradient barely
        assert abs(m[1] - m[0]) < 4 * h * np.abs(g[:, axis]).max() + 1e-12
        assert np.abs(g[1] - g[0]).max() < 1e-3 * np.abs(g).max()
    # the analytic gradient is the derivative of the blended mean
    rng = np.random.default_rng(3)
    q = x[rng.choice(len(x), 50)] + 0.01 * rng.standard_normal((50, 3))
    _, g = local.mean(q, return_grad=True)
    eps = 1e-6
    for r in range(3):
        e = np.zeros(3)
        e[r] = eps
        fd = (local.mean(q + e) - local.mean(q - e)) / (2 * eps)
        np.testing.assert_allclose(g[:, r], fd, rtol=1e-4, atol=1e-4 * np.abs(g).max())


def test_zero_level_set_is_close_to_the_exact_one(fields):
    kind, pts, exact, local = fields
    u, f, g = project_to_level_set(lambda v: local.mean(v, return_grad=True), pts)
    assert np.abs(f).max() < 1e-6
    # distance of the local zero level set to the exact one: |f_exact| / |grad|
    fe, ge = exact.mean(u, return_grad=True)
    dist = np.abs(fe) / np.linalg.norm(ge, axis=1)
    assert np.mean(dist) < (0.02 if kind == "short" else 0.001) * OFFSET
    assert np.percentile(dist, 99) < (0.1 if kind == "short" else 0.005) * OFFSET


def test_block_moments_match_the_exact_ones(fields):
    kind, _, exact, local = fields
    axes = [np.linspace(0.0, 1.0, 25)] * 3
    # a 4 x 4 x 4 block of grid sites on the tube's wall
    idx = [np.arange(3, 7), np.arange(10, 14), np.arange(10, 14)]
    mesh = np.meshgrid(*[axes[r][idx[r]] for r in range(3)], indexing="ij")
    coords = np.column_stack([g.ravel() for g in mesh])
    me, ce, pe = exact.block_moments(coords)
    ml, cl, pl = local.block_moments(coords)
    np.testing.assert_allclose(pl, pe, atol=1e-14)
    assert np.abs(ml - me).max() < (0.04 if kind == "short" else 0.002) * SF
    # posterior covariance given a subset: close to, and not below, the exact one
    assert np.abs(cl - ce).max() < 0.02 * SF**2
    assert np.linalg.eigvalsh(cl - ce).min() > -1e-3 * SF**2
    assert np.linalg.eigvalsh(cl).min() > 0


def test_pickle_round_trip_gives_identical_predictions(fields):
    _, pts, _, local = fields
    local.mean(pts[:5])  # builds the tree
    local.block_moments(pts[:8])  # fills the factor cache
    clone = pickle.loads(pickle.dumps(local))
    assert clone._kd_tree is None and not clone._factors
    axes, sites = _grid()
    np.testing.assert_array_equal(clone.grid_mean(axes), local.grid_mean(axes))
    for a, b in zip(clone.mean(pts, True), local.mean(pts, True)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(
        clone.local_variance(sites[:500]), local.local_variance(sites[:500])
    )
    for a, b in zip(clone.block_moments(pts[:8]), local.block_moments(pts[:8])):
        np.testing.assert_array_equal(a, b)


def test_no_factor_is_larger_than_a_cell():
    # 14,000 observations: one dense factor would be 14,000^2 (1.5 GiB)
    _, x, y = _tube(n=5000, seed=4)
    local = LocalScanField(x, y, SF, SHORT / 2, SN, 0.0, max_local=1000)
    assert len(x) > 12_000
    assert local.n_cells > 10
    # a cell that cannot be split (2.5 length scales wide) may exceed max_local;
    # it then factorises its observations or its inducing points, the cheaper
    assert local.factor_sizes.max() <= 2 * local.max_inducing < len(x) / 2
    assert np.median(local.factor_sizes) <= 1000
    exact = np.array([c.centres is None for c in local._cells])
    np.testing.assert_array_equal(local.cell_sizes[exact], local.factor_sizes[exact])
    # each observation is repeated in a few cells only (the margins)
    assert local.cell_sizes.sum() < 8 * len(x)
    axes = [np.linspace(0.0, 1.0, 9)] * 3
    assert np.all(np.isfinite(local.grid_mean(axes)))


def test_scan_field_picks_the_solver(tube):
    _, x, y = tube
    assert type(scan_field(x, y, SF, SHORT, SN, 0.0)) is ScanField
    field = scan_field(x, y, SF, SHORT, SN, 0.0, max_exact=1000, max_local=600)
    assert type(field) is LocalScanField and field.max_local == 600
    for name in ("x", "signal_std", "length_scales", "noise_std", "prior_mean"):
        assert hasattr(field, name)
    with pytest.raises(ValueError, match="max_local"):
        LocalScanField(x, y, SF, SHORT, SN, 0.0, max_local=0)


@pytest.mark.parametrize("covariance", ["diag", "block"])
def test_dgpis_runs_on_local_fields(monkeypatch, covariance):
    from sklearn_predmodels.gaussian_process import DGPISRegressor

    monkeypatch.setattr(
        _dgpis_path,
        "scan_field",
        functools.partial(scan_field, max_exact=200, max_local=150),
    )
    rng = np.random.default_rng(0)
    rows = []
    for t in (0.0, 1.0, 2.0):
        u = rng.normal(size=(150, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rows.append(np.column_stack([(1.0 + 0.1 * t) * u, np.full(150, t)]))
    model = DGPISRegressor(
        grid_shape=10,
        max_iter=3,
        subsample=100,
        max_points=150,
        covariance=covariance,
        random_state=0,
    ).fit(np.vstack(rows))
    assert all(isinstance(f, LocalScanField) for f in model._scan_gp)
    pts = model.predict_point_cloud(3.0, n_points=200)
    radius = np.linalg.norm(pts, axis=1)
    assert len(pts) > 100 and abs(np.median(radius) - 1.3) < 0.1
    clone = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(clone.predict_point_cloud(3.0, n_points=200), pts)


def test_expanded_kernel_equals_the_per_axis_one():
    """The one-product squared distances give the SE kernel to rounding."""
    from sklearn_predmodels.gaussian_process._dgpis_field import _se
    from sklearn_predmodels.gaussian_process._dgpis_local_field import _se_expanded

    rng = np.random.default_rng(3)
    a, b = rng.uniform(size=(300, 3)), rng.uniform(size=(200, 3))
    np.testing.assert_allclose(
        _se_expanded(a, b, SHORT, 2.5), 2.5 * _se(a, b, SHORT), rtol=0, atol=1e-11
    )
    np.testing.assert_allclose(np.diagonal(_se_expanded(a, a, SHORT)), 1.0, atol=1e-12)


@pytest.mark.parametrize("noise, single", [(0.3, True), (1e-3, False)])
def test_refined_solve_is_a_double_precision_solve(monkeypatch, noise, single):
    """float32 factor + float64 refinement where well conditioned, float64 otherwise."""
    from sklearn_predmodels.gaussian_process import _dgpis_local_field as module

    _, x, _ = _tube(n=400, seed=2)
    k = module._se_expanded(x, x, SHORT)
    k[np.diag_indices_from(k)] += noise**2
    rhs = np.random.default_rng(0).normal(size=len(x))
    before = k.copy()
    calls = {"double": 0, "single": 0}

    def counted(name, function):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return function(*args, **kwargs)

        return wrapper

    monkeypatch.setattr(module, "cholesky", counted("double", module.cholesky))
    lapack = type(
        "Lapack",
        (),
        {
            "spotrf": staticmethod(counted("single", module.lapack.spotrf)),
            "spotrs": staticmethod(module.lapack.spotrs),
        },
    )
    monkeypatch.setattr(module, "lapack", lapack)
    solution = module._refined_solve(k, rhs, noise**2)
    np.testing.assert_array_equal(k, before)
    assert calls == (
        {"double": 0, "single": 1} if single else {"double": 1, "single": 0}
    )
    # the backward error of a double-precision solve
    residual = np.abs(k @ solution - rhs).max() / np.abs(rhs).max()
    assert residual < 1e-9
    np.testing.assert_allclose(
        solution, np.linalg.solve(k, rhs), rtol=1e-7, atol=1e-9 * np.abs(solution).max()
    )
