"""Display objects: the artists carry the estimators' numbers (Agg backend)."""

import copy
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.path import Path  # noqa: E402

from sklearn_predmodels.plotting import (  # noqa: E402
    DiameterForecastDisplay,
    EliminationPathDisplay,
    GPFieldDisplay,
    SobolDisplay,
    SurfaceSectionDisplay,
    TrajectoryDisplay,
)
from sklearn_predmodels.plotting._sobol import aggregate_sobol  # noqa: E402
from sklearn_predmodels.plotting._trajectory import ellipse_geometry  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def ellipse_boundary(patch):
    """On-curve points of a drawn Ellipse's outline, in data coordinates.

    The outline is the unit circle as cubic Bezier segments: a MOVETO, then
    (control, control, end point) triples; every third vertex lies on the curve.
    """
    path = patch.get_path()
    assert path.codes[0] == path.MOVETO and set(path.codes[1:-1]) == {path.CURVE4}
    return patch.get_patch_transform().transform(path.vertices[:-1:3])


# --------------------------------------------------------------------------- #
# TrajectoryDisplay                                                           #
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def smoother_case():
    from sklearn_predmodels.filtering import KalmanSmoother

    rng = np.random.default_rng(0)
    n = 120
    controls = np.c_[np.full(n, 1.0), np.full(n, 0.1), np.full(n, 0.5)]
    psi = 0.05 * np.arange(n)
    truth = np.c_[np.cumsum(0.5 * np.cos(psi)), np.cumsum(0.5 * np.sin(psi))]
    obs = truth + 0.5 * rng.normal(size=truth.shape)
    obs[10:30] = np.nan  # a gap: the ellipses grow there
    X = np.c_[obs, controls]
    model = KalmanSmoother(process_noise=(0.05, 0.01)).fit(X, truth)
    return model, X, truth


def test_ellipse_geometry_matches_eigendecomposition():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(20, 2, 2))
    P = A @ np.swapaxes(A, 1, 2) + 1e-3 * np.eye(2)
    angle, width, height = ellipse_geometry(P, n_std=2.0)
    w, V = np.linalg.eigh(P)  # ascending
    np.testing.assert_allclose(width, 2.0 * np.sqrt(w[:, 1]), rtol=1e-12)
    np.testing.assert_allclose(height, 2.0 * np.sqrt(w[:, 0]), rtol=1e-12)
    major = V[:, :, 1]
    # the major axis direction, up to sign
    np.testing.assert_allclose(
        np.abs(np.cos(angle) * major[:, 0] + np.sin(angle) * major[:, 1]),
        1.0,
        atol=1e-10,
    )


def test_ellipse_geometry_equals_filterpy():
    """filterpy's covariance_ellipse (an SVD per matrix) is the reference."""
    from filterpy.stats import covariance_ellipse

    rng = np.random.default_rng(4)
    A = rng.normal(size=(30, 2, 2))
    P = np.concatenate(
        [[[[2.0, 0.6], [0.6, 0.5]], [[1.0, 0.0], [0.0, 3.0]]], A @ np.swapaxes(A, 1, 2)]
    )
    angle, width, height = ellipse_geometry(P, n_std=3.0)
    for i, Pi in enumerate(P):
        ref_angle, ref_width, ref_height = covariance_ellipse(Pi, deviations=3.0)
        # eigh and SVD agree to rounding on these well-separated eigenvalues
        np.testing.assert_allclose(
            [width[i], height[i]], [ref_width, ref_height], rtol=1e-12
        )
        # an axis has no sign: the angles agree modulo pi
        np.testing.assert_allclose(np.sin(angle[i] - ref_angle), 0.0, atol=1e-12)
    assert np.all((angle > -np.pi / 2) & (angle <= np.pi / 2))
    empty = ellipse_geometry(np.zeros((0, 2, 2)))
    assert all(a.shape == (0,) for a in empty)


def test_trajectory_from_estimator(smoother_case):
    model, X, truth = smoother_case
    before = copy.deepcopy(model.get_params())
    X_copy = X.copy()
    disp = TrajectoryDisplay.from_estimator(
        model, X, truth, open_loop=True, ellipse_every=15
    )
    states, cov = model.predict_states(X)
    np.testing.assert_allclose(disp.line_.get_xydata(), states[:, :2])
    np.testing.assert_allclose(disp.line_.get_xydata(), model.predict(X))
    np.testing.assert_allclose(disp.truth_line_.get_xydata(), truth)
    observed = np.isfinite(X[:, 0])
    np.testing.assert_allclose(disp.observations_.get_offsets(), X[observed, :2])
    # open loop: the same model fitted with method="open_loop"
    open_loop = copy.deepcopy(model).set_params(method="open_loop")
    open_loop = open_loop.fit(X, truth).predict(X)
    np.testing.assert_allclose(disp.open_loop_line_.get_xydata(), open_loop)
    assert model.get_params() == before and model.method == "rts"
    np.testing.assert_array_equal(X, X_copy)

    np.testing.assert_array_equal(disp.ellipse_rows_, np.arange(0, 120, 15))
    assert len(disp.ellipses_) == 8
    for row, e in zip(disp.ellipse_rows_, disp.ellipses_):
        P = cov[row, :2, :2]
        lam = np.linalg.eigvalsh(P)
        np.testing.assert_allclose(e.center, states[row, :2])
        np.testing.assert_allclose(e.width, 2 * 2.0 * np.sqrt(lam[1]), rtol=1e-10)
        np.testing.assert_allclose(e.height, 2 * 2.0 * np.sqrt(lam[0]), rtol=1e-10)
        # every outline point is at Mahalanobis distance 2 from the estimate
        d = ellipse_boundary(e) - states[row, :2]
        maha = np.einsum("ni,ij,nj->n", d, np.linalg.inv(P), d)
        np.testing.assert_allclose(maha, 4.0, rtol=1e-8)
    # in the gap without observations (rows 10-29) the ellipses are wider than
    # anywhere observed away from the ends
    widths = {row: e.width for row, e in zip(disp.ellipse_rows_, disp.ellipses_)}
    assert widths[15] > 1.3 * max(widths[r] for r in (45, 60, 75, 90))
    assert disp.ax_ is disp.line_.axes and disp.figure_ is disp.ax_.figure


def test_trajectory_plot_options_and_existing_axes(smoother_case):
    model, X, truth = smoother_case
    fig, ax = plt.subplots()
    disp = TrajectoryDisplay.from_estimator(
        model, X, ax=ax, n_std=1.0, ellipse_every=40, color="tab:blue", ls="--"
    )
    assert disp.ax_ is ax and disp.figure_ is fig
    assert disp.truth_line_ is None and disp.open_loop_line_ is None
    assert disp.line_.get_linestyle() == "--"
    _, cov = model.predict_states(X)
    lam = np.linalg.eigvalsh(cov[40, :2, :2])
    np.testing.assert_allclose(disp.ellipses_[1].width, 2 * np.sqrt(lam[1]))


def test_trajectory_beacons_have_no_position_observations():
    from sklearn_predmodels.filtering import KalmanSmoother

    rng = np.random.default_rng(2)
    n = 60
    beacons = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    controls = np.c_[np.full(n, 1.0), np.full(n, 0.05), np.full(n, 0.5)]
    psi = 0.025 * np.arange(n)
    truth = 2 + np.c_[np.cumsum(0.5 * np.cos(psi)), np.cumsum(0.5 * np.sin(psi))]
    ranges = np.linalg.norm(truth[:, None] - beacons, axis=2)
    X = np.c_[ranges + 0.1 * rng.normal(size=ranges.shape), controls]
    model = KalmanSmoother(
        beacons=beacons,
        observation_noise=0.1,
        process_noise=(0.05, 0.01),
        initial_state=[truth[0, 0], truth[0, 1], 0.0],
    ).fit(X)
    disp = TrajectoryDisplay.from_estimator(model, X, truth)
    assert disp.observations_ is None
    np.testing.assert_allclose(disp.beacons_.get_offsets(), beacons)
    assert np.sqrt(np.mean((disp.line_.get_xydata() - truth) ** 2)) < 0.3


def test_trajectory_validation(smoother_case):
    est = np.zeros((5, 2))
    with pytest.raises(ValueError, match="truth"):
        TrajectoryDisplay(estimate=est, truth=np.zeros((4, 2))).plot()
    with pytest.raises(ValueError, match="covariances"):
        TrajectoryDisplay(estimate=est, covariances=np.zeros((5, 3, 3))).plot()
    with pytest.raises(ValueError, match="estimate"):
        TrajectoryDisplay(estimate=np.zeros((5, 3))).plot()
    with pytest.raises(ValueError, match="n_std"):
        TrajectoryDisplay(estimate=est).plot(n_std=-1)
    with pytest.raises(ValueError, match="ellipse_every"):
        TrajectoryDisplay(estimate=est).plot(ellipse_every=0)
    with pytest.raises(TypeError, match="KalmanSmoother"):
        TrajectoryDisplay.from_estimator(object(), np.zeros((3, 5)))


# --------------------------------------------------------------------------- #
# GPFieldDisplay                                                              #
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def gp_model():
    import pandas as pd

    from sklearn_predmodels.gaussian_process import GPFieldLocalizer

    rng = np.random.default_rng(0)
    S = rng.uniform(0, [4, 2], size=(50, 2))
    Z = pd.DataFrame(
        {"a": np.cos(S[:, 0]), "b": np.sin(S[:, 1] * 2), "c": np.cos(S.sum(1))}
    )
    return GPFieldLocalizer(grid_resolution=11).fit(Z, S), S


def test_gp_field_from_estimator(gp_model):
    model, S = gp_model
    disp = GPFieldDisplay.from_estimator(model, feature="b", grid_resolution=(30, 20))
    gx = np.linspace(S[:, 0].min(), S[:, 0].max(), 30)
    gy = np.linspace(S[:, 1].min(), S[:, 1].max(), 20)
    mean = disp.mean_mesh_.get_array().reshape(20, 30)
    std = disp.std_mesh_.get_array().reshape(20, 30)
    # pixel (i, j) is the position (gx[j], gy[i]): no transposition
    for i, j in [(0, 0), (3, 17), (19, 29), (12, 5)]:
        m, v = model.predict_field([[gx[j], gy[i]]])
        np.testing.assert_allclose(mean[i, j], m[0, 1], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(std[i, j], np.sqrt(v[0, 1]), rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(disp.mean, mean)
    assert disp.feature_name == "b"
    assert disp.ax_.shape == (2,) and len(disp.colorbars_) == 2
    for scatter in disp.positions_:
        np.testing.assert_allclose(scatter.get_offsets(), S)
    # the standard deviation is smallest at the training positions
    far = model.predict_field([[10.0, 10.0]])[1][0, 1]
    assert std.max() < np.sqrt(far)
    assert disp.ax_[0].get_title() == "b: mean"


def test_gp_field_index_bounds_and_axes(gp_model):
    model, _ = gp_model
    fig, axes = plt.subplots(2, 1)
    disp = GPFieldDisplay.from_estimator(
        model, feature=-1, grid_resolution=5, bounds=((0, 0), (1, 1)), ax=axes
    )
    assert disp.figure_ is fig and disp.feature_name == "c"
    xs = np.linspace(0, 1, 5)
    m, _ = model.predict_field(np.column_stack([xs, np.zeros(5)]))
    np.testing.assert_allclose(disp.mean[0], m[:, 2])


def test_gp_field_validation(gp_model):
    model, _ = gp_model
    with pytest.raises(ValueError, match="feature"):
        GPFieldDisplay.from_estimator(model, feature=3)
    with pytest.raises(ValueError, match="feature"):
        GPFieldDisplay.from_estimator(model, feature="zz")
    with pytest.raises(ValueError, match="resolution"):
        GPFieldDisplay.from_estimator(model, grid_resolution=1)
    with pytest.raises(ValueError, match="bounds"):
        GPFieldDisplay.from_estimator(model, bounds=((1, 1), (0, 2)))
    with pytest.raises(ValueError, match="ax"):
        GPFieldDisplay.from_estimator(model, ax=plt.subplots()[1])
    with pytest.raises(ValueError, match="std"):
        GPFieldDisplay(
            grid_x=[0, 1], grid_y=[0, 1, 2], mean=np.zeros((3, 2)), std=np.zeros((2, 2))
        ).plot()


def test_gp_field_rejects_1d_positions():
    from sklearn_predmodels.gaussian_process import GPFieldLocalizer

    s = np.linspace(0, 3, 20)[:, None]
    model = GPFieldLocalizer(grid_resolution=5).fit(np.cos(s), s)
    with pytest.raises(ValueError, match="2-D positions"):
        GPFieldDisplay.from_estimator(model)


# --------------------------------------------------------------------------- #
# EliminationPathDisplay                                                      #
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def elimination_data():
    rng = np.random.default_rng(0)
    S = rng.uniform(0, 3, size=(120, 2))
    informative = np.column_stack([np.cos(S[:, 0]), np.cos(S[:, 1])])
    Z = np.column_stack([informative, rng.normal(size=(120, 3))])
    return Z, S


def test_elimination_path_from_estimator(elimination_data):
    from sklearn_predmodels.feature_selection import BackwardElimination
    from sklearn_predmodels.feature_selection._backward import median_rmse
    from sklearn_predmodels.gaussian_process import GPFieldLocalizer

    Z, S = elimination_data
    sel = BackwardElimination(GPFieldLocalizer(grid_resolution=15), random_state=0)
    sel.fit(Z, S)
    disp = EliminationPathDisplay.from_estimator(sel)
    np.testing.assert_allclose(disp.line_.get_xdata(), np.arange(1, 6))
    np.testing.assert_allclose(disp.line_.get_ydata(), sel.rmse_path_[1:])
    k = sel.n_features_
    assert k == 2
    np.testing.assert_allclose(disp.selected_.get_xydata(), [[k, sel.rmse_path_[k]]])
    # the minimum of the path is the marked size
    assert sel.rmse_path_[k] == np.nanmin(sel.rmse_path_)
    np.testing.assert_allclose(disp.baseline_line_.get_ydata(), sel.rmse_path_[0])
    # rmse_path_[0] is the median position's error on the validation rows
    assert sel.rmse_path_[0] > 0.5 and median_rmse(S) > 0.5
    assert disp.line_.get_label() == "GPFieldLocalizer"


def test_elimination_path_stopped_early(elimination_data):
    from sklearn_predmodels.feature_selection import BackwardElimination
    from sklearn_predmodels.gaussian_process import GPFieldLocalizer

    Z, S = elimination_data
    sel = BackwardElimination(
        GPFieldLocalizer(grid_resolution=15), n_features_to_select=3, random_state=0
    ).fit(Z, S)
    disp = EliminationPathDisplay.from_estimator(sel, name="k=3")
    y = disp.line_.get_ydata()
    assert np.isnan(y[:2]).all() and np.isfinite(y[2:]).all()
    np.testing.assert_allclose(disp.selected_.get_xydata(), [[3, sel.rmse_path_[3]]])


def test_elimination_path_validation():
    with pytest.raises(ValueError, match="n_features_selected"):
        EliminationPathDisplay(
            rmse_path=[1.0, np.nan, 0.5], n_features_selected=1
        ).plot()
    with pytest.raises(ValueError, match="rmse_path"):
        EliminationPathDisplay(rmse_path=[1.0]).plot()
    with pytest.raises(TypeError, match="n_features_selected"):
        EliminationPathDisplay(rmse_path=[1.0, 0.5], n_features_selected=1.5).plot()
    from sklearn.linear_model import Ridge

    with pytest.raises(TypeError, match="BackwardElimination"):
        EliminationPathDisplay.from_estimator(Ridge().fit([[0.0], [1.0]], [0, 1]))


# --------------------------------------------------------------------------- #
# SurfaceSectionDisplay                                                       #
# --------------------------------------------------------------------------- #


def _radii(contour_set):
    v = np.vstack([p.vertices for p in contour_set.get_paths()])
    return np.hypot(v[:, 0], v[:, 1])


def test_surface_section_contours_of_a_circle():
    g = np.linspace(-2, 2, 101)
    xx, yy = np.meshgrid(g, g)
    r = np.hypot(xx, yy)
    sd = np.full_like(r, 0.05)
    disp = SurfaceSectionDisplay(
        grid_u=g, grid_v=g, mean=r - 1.0, std=sd, points=[[1.0, 0.0], [0.0, -1.0]]
    ).plot(n_std=2.0)
    np.testing.assert_allclose(_radii(disp.contour_), 1.0, atol=2e-3)
    outer, inner = disp.band_contours_
    np.testing.assert_allclose(_radii(outer), 1.1, atol=2e-3)
    np.testing.assert_allclose(_radii(inner), 0.9, atol=2e-3)
    np.testing.assert_allclose(disp.mesh_.get_array().reshape(r.shape), r - 1.0)
    # the filled band is an annulus: a point is in it when inside an odd
    # number of its rings
    rings = [Path(p) for p in disp.band_fill_.get_paths()[0].to_polygons()]
    in_band = [
        sum(ring.contains_point(p) for ring in rings) % 2 == 1
        for p in [
            (1.0, 0.0),
            (0.0, 0.95),
            (-1.05, 0),
            (0.0, 0.0),
            (0.5, 0.0),
            (1.5, 0.3),
        ]
    ]
    assert in_band == [True, True, True, False, False, False]
    np.testing.assert_allclose(disp.points_.get_offsets(), [[1.0, 0.0], [0.0, -1.0]])
    # a level other than zero moves the contour: r - 1 = 0.5 at r = 1.5
    disp = SurfaceSectionDisplay(
        grid_u=g, grid_v=g, mean=r - 1.0, std=sd, level=0.5
    ).plot()
    np.testing.assert_allclose(_radii(disp.contour_), 1.5, atol=2e-3)


@pytest.fixture(scope="module")
def dgpis_case():
    from sklearn_predmodels.gaussian_process import DGPISRegressor

    rng = np.random.default_rng(0)
    rows = []
    for t in [0.0, 1.0, 2.0]:
        u = rng.normal(size=(120, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rows.append(np.column_stack([(1.0 + 0.1 * t) * u, np.full(120, t)]))
    X = np.vstack(rows)
    model = DGPISRegressor(
        grid_shape=10, max_iter=3, subsample=80, max_points=240, random_state=0
    ).fit(X)
    return model, X


def test_surface_section_from_dgpis(dgpis_case):
    model, X = dgpis_case
    X_copy = X.copy()
    last = X[X[:, -1] == 2.0]
    disp = SurfaceSectionDisplay.from_estimator(model, 3.0, points=last)
    mean, std = model.predict_field(3.0, return_std=True)
    k = len(model.grid_[2]) // 2
    assert disp.slice_axis_ == 2 and disp.slice_value_ == model.grid_[2][k]
    np.testing.assert_allclose(disp.mean, mean[:, :, k].T)
    np.testing.assert_allclose(disp.std, std[:, :, k].T)
    np.testing.assert_allclose(
        disp.mesh_.get_array().reshape(disp.mean.shape), mean[:, :, k].T
    )
    np.testing.assert_allclose(disp.contour_.levels, [model.threshold_])
    # the points drawn are those of the scan within one grid step of the plane
    step = model.grid_[2][1] - model.grid_[2][0]
    near = last[np.abs(last[:, 2] - disp.slice_value_) <= step][:, :2]
    np.testing.assert_allclose(disp.points_.get_offsets(), near)
    assert len(near) > 0
    np.testing.assert_array_equal(X, X_copy)
    assert disp.ax_.get_xlabel() == "x" and disp.ax_.get_ylabel() == "y"


def test_surface_section_other_axis_and_gp_field(dgpis_case):
    model, _ = dgpis_case
    disp = SurfaceSectionDisplay.from_estimator(
        model, 1.0, slice_axis=0, slice_value=0.3, level=0.0, field="gp"
    )
    mean = model.predict_gp_field(1.0)
    i = int(np.argmin(np.abs(model.grid_[0] - 0.3)))
    np.testing.assert_allclose(disp.mean, mean[i].T)
    np.testing.assert_allclose(disp.contour_.levels, [0.0])
    assert (disp.ax_.get_xlabel(), disp.ax_.get_ylabel()) == ("y", "z")
    # the forecast's band widens with the horizon (variance grows as d^2 q, (4.10))
    near = SurfaceSectionDisplay.from_estimator(model, 2.0)
    far = SurfaceSectionDisplay.from_estimator(model, 6.0)
    assert far.std.mean() > near.std.mean()


def test_surface_section_validation(dgpis_case):
    model, _ = dgpis_case
    with pytest.raises(ValueError, match="slice_value"):
        SurfaceSectionDisplay.from_estimator(model, 1.0, slice_value=99.0)
    with pytest.raises(ValueError, match="slice_axis"):
        SurfaceSectionDisplay.from_estimator(model, 1.0, slice_axis=3)
    with pytest.raises(ValueError, match="points"):
        SurfaceSectionDisplay.from_estimator(model, 1.0, points=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="field"):
        SurfaceSectionDisplay.from_estimator(model, 1.0, field="static")
    with pytest.raises(TypeError, match="level"):
        SurfaceSectionDisplay(
            grid_u=[0, 1],
            grid_v=[0, 1],
            mean=np.zeros((2, 2)),
            std=np.zeros((2, 2)),
            level="0",
        ).plot()
    with pytest.raises(ValueError, match="mean"):
        SurfaceSectionDisplay(
            grid_u=[0, 1], grid_v=[0, 1, 2], mean=np.zeros((2, 2)), std=np.zeros((3, 2))
        ).plot()


# --------------------------------------------------------------------------- #
# DiameterForecastDisplay                                                     #
# --------------------------------------------------------------------------- #


def _band_bounds(poly, x):
    """Lower and upper edge of a fill_between polygon at the abscissas ``x``."""
    v = poly.get_paths()[0].vertices
    lower = np.array([v[np.isclose(v[:, 0], xi), 1].min() for xi in x])
    upper = np.array([v[np.isclose(v[:, 0], xi), 1].max() for xi in x])
    return lower, upper


def test_diameter_forecast_bands():
    x = np.linspace(0, 20, 9)
    y_pred = np.vstack([3 + np.sin(x / 5), 3.5 + np.sin(x / 5)])
    y_std = np.vstack([np.full(9, 0.1), 0.05 + 0.01 * x])
    y_true = y_pred + 0.05
    history = np.vstack([2.5 + np.sin(x / 5), 2.8 + np.sin(x / 5)])
    disp = DiameterForecastDisplay.from_predictions(
        x, y_pred, y_std=y_std, y_true=y_true, history=history, n_std=2.0, name="DBN"
    )
    assert len(disp.lines_) == len(disp.fills_) == len(disp.true_lines_) == 2
    for i in range(2):
        np.testing.assert_allclose(disp.lines_[i].get_xydata(), np.c_[x, y_pred[i]])
        np.testing.assert_allclose(disp.true_lines_[i].get_ydata(), y_true[i])
        lower, upper = _band_bounds(disp.fills_[i], x)
        np.testing.assert_allclose(lower, y_pred[i] - 2 * y_std[i])
        np.testing.assert_allclose(upper, y_pred[i] + 2 * y_std[i])
    assert [h.get_ydata().tolist() for h in disp.history_] == history.tolist()
    assert disp.lines_[0].get_label() == "DBN 1"
    # the oldest history curve is the lightest
    assert float(disp.history_[0].get_color()) > float(disp.history_[1].get_color())


def test_diameter_forecast_with_mdc_forecaster():
    from sklearn.linear_model import Ridge

    from sklearn_predmodels.neural_network import MDCForecaster

    s = np.linspace(0, 1, 21)
    curves = np.array(
        [
            [2 + (1 + 0.1 * t) * np.exp(-((s - c) ** 2) / 0.05) for t in range(5)]
            for c in np.linspace(0.3, 0.7, 12)
        ]
    )
    X, y = curves[:, :3].reshape(12, -1), curves[:, 3]
    model = MDCForecaster(shape_estimator=Ridge(1e-3)).fit(X[:10], y[:10])
    y_pred = model.predict(X[10:])
    resid_std = np.std(model.predict(X[:10]) - y[:10], axis=0)
    disp = DiameterForecastDisplay.from_predictions(
        s,
        y_pred[0],
        y_std=resid_std,
        y_true=y[10],
        history=curves[10, :3],
        name="MDCForecaster",
    )
    np.testing.assert_allclose(disp.lines_[0].get_ydata(), y_pred[0])
    lower, upper = _band_bounds(disp.fills_[0], s)
    np.testing.assert_allclose(upper - lower, 4 * resid_std, atol=1e-12)
    assert len(disp.history_) == 3 and disp.lines_[0].get_label() == "MDCForecaster"


def test_diameter_forecast_with_mixed_effects_history_points():
    from sklearn_predmodels.linear_model import MixedEffectsGrowth

    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(15), 5)
    t = np.tile(np.arange(5.0), 15)
    b = rng.normal(0, [3.0, 0.5], size=(15, 2))[groups]
    y = 40 + b[:, 0] + (2 + b[:, 1]) * t + 0.1 * t**2 + rng.normal(0, 0.5, 75)
    model = MixedEffectsGrowth().fit(np.column_stack([groups, t]), y)
    # a new patient: three scans, forecast the growth curve
    t_hist = np.array([0.0, 1.0, 2.0])
    y_hist = np.array([45.0, 47.5, 50.2])
    t_new = np.linspace(0, 6, 13)
    X_hist = np.column_stack([np.full(3, 99), t_hist])
    pred = model.forecast(X_hist, y_hist, np.column_stack([np.full(13, 99), t_new]))
    sd = np.full(13, np.sqrt(model.scale_))
    disp = DiameterForecastDisplay.from_predictions(
        t_new, pred, y_std=sd, history=(t_hist, y_hist), xlabel="time (years)"
    )
    np.testing.assert_allclose(disp.lines_[0].get_ydata(), pred)
    np.testing.assert_allclose(disp.history_[0].get_offsets(), np.c_[t_hist, y_hist])
    lower, _ = _band_bounds(disp.fills_[0], t_new)
    np.testing.assert_allclose(lower, pred - 2 * sd)
    assert disp.ax_.get_xlabel() == "time (years)" and not disp.true_lines_


def test_diameter_forecast_validation():
    x = np.arange(5.0)
    with pytest.raises(ValueError, match="y_pred"):
        DiameterForecastDisplay.from_predictions(x, np.zeros(4))
    with pytest.raises(ValueError, match="y_std"):
        DiameterForecastDisplay.from_predictions(x, np.zeros(5), y_std=-np.ones(5))
    with pytest.raises(ValueError, match="y_true"):
        DiameterForecastDisplay.from_predictions(
            x, np.zeros((2, 5)), y_true=np.zeros(5)
        )
    with pytest.raises(ValueError, match="history"):
        DiameterForecastDisplay.from_predictions(x, np.zeros(5), history=(x, x, x))
    with pytest.raises(ValueError, match="y_pred"):
        DiameterForecastDisplay.from_predictions(x, np.full(5, np.nan))
    with pytest.raises(TypeError, match="style keywords"):
        DiameterForecastDisplay.from_predictions(
            x, np.zeros(5), y_std=np.ones(5), band_kwargs="red"
        )


# --------------------------------------------------------------------------- #
# SobolDisplay                                                                #
# --------------------------------------------------------------------------- #


def test_sobol_bars_equal_analytic_indices():
    from sklearn_predmodels.surrogate import PCMSurrogate

    # y = a x0 + b x1 + c x0 x1 on U(-1, 1)^3 (x2 inert):
    # V = a^2/3 + b^2/3 + c^2/9, S_0 = a^2/3 / V, S_T0 = (a^2/3 + c^2/9) / V
    a, b, c = 1.0, 2.0, 3.0
    pcm = PCMSurrogate([stats.uniform(-1, 2)] * 3, order=3)
    X = pcm.collocation_points()
    pcm.fit(X, a * X[:, 0] + b * X[:, 1] + c * X[:, 0] * X[:, 1])
    disp = SobolDisplay.from_estimator(pcm, feature_names=["a", "b", "inert"])
    V = a**2 / 3 + b**2 / 3 + c**2 / 9
    first = [a**2 / 3 / V, b**2 / 3 / V, 0.0]
    total = [(a**2 / 3 + c**2 / 9) / V, (b**2 / 3 + c**2 / 9) / V, 0.0]
    heights = [
        [r.get_height() for r in bars] for bars in (disp.bars_first_, disp.bars_total_)
    ]
    np.testing.assert_allclose(heights[0], first, atol=1e-12)
    np.testing.assert_allclose(heights[1], total, atol=1e-12)
    np.testing.assert_allclose(heights, pcm.sobol_indices(), atol=0)
    labels = [t.get_text() for t in disp.ax_.get_xticklabels()]
    assert labels == ["a", "b", "inert"]


def test_sobol_multi_output():
    from sklearn_predmodels.surrogate import PCMSurrogate

    pcm = PCMSurrogate([stats.uniform(-1, 2)] * 2, order=3)
    X = pcm.collocation_points()
    # output 0 depends on x0 only (variance 1/3); output 1 on x1 (variance 4/3)
    Y = np.column_stack([X[:, 0], 2 * X[:, 1]])
    pcm.fit(X, Y)
    disp = SobolDisplay.from_estimator(pcm, output=1)
    np.testing.assert_allclose(
        [r.get_height() for r in disp.bars_first_], [0, 1], atol=1e-12
    )
    agg = SobolDisplay.from_estimator(pcm)
    # variance-weighted: (1/3 * [1, 0] + 4/3 * [0, 1]) / (5/3)
    np.testing.assert_allclose(
        [r.get_height() for r in agg.bars_first_], [0.2, 0.8], atol=1e-12
    )
    first, total = aggregate_sobol(*pcm.sobol_indices(), pcm.variance_)
    np.testing.assert_allclose([r.get_height() for r in agg.bars_total_], total)
    with pytest.raises(ValueError, match="output"):
        SobolDisplay.from_estimator(pcm, output=2)


def test_sobol_validation():
    with pytest.raises(ValueError, match="first_order and total"):
        SobolDisplay(first_order=[0.1, 0.2], total=[0.3]).plot()
    with pytest.raises(ValueError, match="feature_names"):
        SobolDisplay(first_order=[0.1], total=[0.3], feature_names=["a", "b"]).plot()
    with pytest.raises(TypeError, match="PCMSurrogate"):
        SobolDisplay.from_estimator(object())


# --------------------------------------------------------------------------- #
# lazy matplotlib                                                             #
# --------------------------------------------------------------------------- #


def test_importing_the_displays_does_not_import_matplotlib():
    code = (
        "import sys\n"
        "import sklearn_predmodels.plotting as p\n"
        "for name in p.__all__:\n"
        "    getattr(p, name)\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    "call",
    [
        lambda: TrajectoryDisplay(estimate=np.zeros((3, 2))).plot(),
        lambda: TrajectoryDisplay.from_estimator(None, None),
        lambda: GPFieldDisplay.from_estimator(None),
        lambda: EliminationPathDisplay(rmse_path=[1.0, 0.5]).plot(),
        lambda: EliminationPathDisplay.from_estimator(None),
        lambda: SurfaceSectionDisplay.from_estimator(None, 0.0),
        lambda: DiameterForecastDisplay.from_predictions([0.0], [1.0]),
        lambda: SobolDisplay.from_estimator(None),
        lambda: SobolDisplay(first_order=[0.5], total=[0.5]).plot(),
        lambda: TrajectoryDisplay.from_predictions(np.zeros((3, 2))),
        lambda: GPFieldDisplay.from_predictions([0, 1], [0, 1], np.eye(2), np.eye(2)),
        lambda: SurfaceSectionDisplay.from_predictions(
            ([0, 1], [0, 1]), np.eye(2), np.eye(2)
        ),
        lambda: DiameterForecastDisplay.from_estimator(None, None),
    ],
)
def test_missing_matplotlib_names_the_plot_extra(call, monkeypatch):
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ImportError, match=r"pip install sklearn_predmodels\[plot\]"):
        call()
