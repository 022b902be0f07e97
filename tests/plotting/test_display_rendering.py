"""Every display renders what it labels (Agg backend).

Each display is drawn from an estimator and from arrays, then checked: every
axes has its x and y labels (a colour bar its label), every legend entry is an
artist that is drawn, not transparent, of nonzero size inside the axes, and no
colour panel is constant. The API follows scikit-learn's displays: ``plot(ax=None,
*, name=None, **kwargs)`` returns the display with ``ax_`` and ``figure_``.
"""

import inspect

import numpy as np
import pytest
from scipy import stats

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import PathCollection, QuadMesh  # noqa: E402
from matplotlib.container import Container  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.transforms import Bbox  # noqa: E402

from sklearn_predmodels.plotting import (  # noqa: E402
    DiameterForecastDisplay,
    EliminationPathDisplay,
    GPFieldDisplay,
    SobolDisplay,
    SurfaceSectionDisplay,
    TrajectoryDisplay,
)

DISPLAYS = [
    TrajectoryDisplay,
    GPFieldDisplay,
    EliminationPathDisplay,
    SurfaceSectionDisplay,
    DiameterForecastDisplay,
    SobolDisplay,
]
# displays whose data only an estimator's procedure gives (their docstrings say why)
NO_FROM_PREDICTIONS = {EliminationPathDisplay, SobolDisplay}

# smallest drawn size that counts as visible: pixels (at the default 100 dpi)
MIN_PIXELS = 1.0
MIN_AREA = 20.0  # square pixels, for filled regions (bands)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


# --------------------------------------------------------------------------- #
# checks                                                                      #
# --------------------------------------------------------------------------- #


def _rgba_alphas(colors):
    colors = np.atleast_2d(np.asarray(colors, dtype=float))
    return colors[:, 3] if colors.size else np.zeros(0)


def _has_ink(artist):
    """Whether ``artist`` draws with a colour that is not fully transparent."""
    alpha = artist.get_alpha()
    if alpha is not None and np.all(np.asarray(alpha) <= 0):
        return False
    if isinstance(artist, Line2D):
        from matplotlib.colors import to_rgba

        line = artist.get_linestyle() not in ("None", "none", "", " ")
        line = line and artist.get_linewidth() > 0
        marker = artist.get_marker() not in (None, "None", "none", "", " ")
        marker = marker and artist.get_markersize() > 0
        return to_rgba(artist.get_color())[3] > 0 and (line or marker)
    face = _rgba_alphas(artist.get_facecolor())
    edge = _rgba_alphas(artist.get_edgecolor())
    widths = np.atleast_1d(artist.get_linewidth())
    return bool(np.any(face > 0) or (np.any(edge > 0) and np.any(widths > 0)))


def _inside(points, box):
    tol = 0.5
    return (
        (points[:, 0] >= box.x0 - tol)
        & (points[:, 0] <= box.x1 + tol)
        & (points[:, 1] >= box.y0 - tol)
        & (points[:, 1] <= box.y1 + tol)
    )


def _polygon_area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _check_extent(artist, ax, renderer, what):
    """Nonzero drawn size of ``artist`` inside the axes, in pixels."""
    box = ax.get_window_extent(renderer)
    if isinstance(artist, Line2D):
        xy = artist.get_xydata()
        xy = xy[np.isfinite(xy).all(axis=1)]
        pts = artist.get_transform().transform(xy)
        pts = pts[_inside(pts, box)]
        assert len(pts), f"{what}: no point inside the axes"
        span = np.ptp(pts, axis=0).max()
        has_marker = artist.get_marker() not in (None, "None", "none", "", " ")
        assert span >= MIN_PIXELS or has_marker, f"{what}: spans {span:.2g} px"
    elif isinstance(artist, PathCollection) and len(artist.get_offsets()):
        pts = artist.get_offset_transform().transform(artist.get_offsets())
        assert _inside(pts, box).any(), f"{what}: no marker inside the axes"
        assert np.all(np.asarray(artist.get_sizes()) > 0), f"{what}: zero size"
    elif isinstance(artist, Patch):
        ext = Bbox.intersection(artist.get_window_extent(renderer), box)
        assert ext is not None, f"{what}: outside the axes"
        assert min(ext.width, ext.height) >= MIN_PIXELS, f"{what}: {ext}"
    else:  # collections of paths: fills, contour sets
        transform = artist.get_transform()
        polygons = [
            transform.transform(poly)
            for path in artist.get_paths()
            for poly in path.to_polygons(closed_only=False)
            if len(poly)
        ]
        assert polygons, f"{what}: nothing drawn"
        pts = np.vstack(polygons)
        pts = pts[_inside(pts, box)]
        assert len(pts), f"{what}: nothing inside the axes"
        assert np.ptp(pts, axis=0).max() >= MIN_PIXELS, f"{what}: too small"
        face = _rgba_alphas(artist.get_facecolor())
        if np.any(face > 0) and getattr(artist, "filled", True):
            # a filled region: its area must show, not only its outline
            area = abs(sum(_polygon_area(p) for p in polygons))
            assert area >= MIN_AREA, f"{what}: fills {area:.3g} px^2"


def _drawn_artists(ax, label, aliases):
    """The artists drawn on ``ax`` that a legend entry ``label`` stands for."""
    if label in aliases:
        return [aliases[label]]
    found = [a for a in ax.get_children() if a.get_label() == label]
    found += [c for c in ax.containers if c.get_label() == label]
    return found


def check_rendering(display, aliases=None):
    """Labels, legend entries and colour panels of a drawn display."""
    aliases = aliases or {}
    fig = display.figure_
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    assert display.ax_ is not None and display.figure_ is fig
    for ax in fig.axes:
        colorbar = getattr(ax, "_colorbar", None)
        if colorbar is not None:
            long_axis = ax.yaxis if colorbar.orientation == "vertical" else ax.xaxis
            assert long_axis.get_label_text(), "a colour bar has no label"
            continue
        if ax.name == "3d" or ax.images:
            assert ax.get_title(), "a 3-D or image axes has no title"
        else:
            assert ax.get_xlabel() and ax.get_ylabel(), f"axes {ax} lacks a label"
        for panel in [c for c in ax.collections if isinstance(c, QuadMesh)] + list(
            ax.images
        ):
            values = np.asarray(panel.get_array(), dtype=float)
            assert np.ptp(values[np.isfinite(values)]) > 0, "a colour panel is constant"
        legend = ax.get_legend()
        if legend is None:
            continue
        for text, handle in zip(legend.get_texts(), legend.legend_handles):
            label = text.get_text()
            assert handle is not None and _has_ink(handle), f"{label}: blank handle"
            artists = _drawn_artists(ax, label, aliases)
            assert artists, f"legend entry {label!r} has no drawn artist"
            for artist in artists:
                parts = list(artist) if isinstance(artist, Container) else [artist]
                parts = [p for p in parts if p is not None]
                assert parts and all(p.get_visible() for p in parts), label
                assert any(_has_ink(p) for p in parts), f"{label}: transparent"
                errors = []
                for p in parts:
                    try:
                        _check_extent(p, ax, renderer, label)
                    except AssertionError as exc:
                        errors.append(str(exc))
                # a bar chart shows when one of its bars does (an index may be 0)
                assert len(errors) < len(parts), "; ".join(errors)


def _legend_outside_axes(display):
    fig = display.figure_
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legend_box = display.ax_.get_legend().get_window_extent(renderer)
    return not legend_box.overlaps(display.ax_.get_window_extent(renderer))


# --------------------------------------------------------------------------- #
# small fitted models and synthetic inputs                                    #
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def smoother_case():
    from sklearn_predmodels.filtering import KalmanSmoother

    rng = np.random.default_rng(0)
    n = 60
    controls = np.c_[np.full(n, 1.0), np.full(n, 0.1), np.full(n, 0.5)]
    psi = 0.05 * np.arange(n)
    truth = np.c_[np.cumsum(0.5 * np.cos(psi)), np.cumsum(0.5 * np.sin(psi))]
    obs = truth + 0.3 * rng.normal(size=truth.shape)
    obs[10:20] = np.nan
    X = np.c_[obs, controls]
    return KalmanSmoother(process_noise=(0.05, 0.01)).fit(X, truth), X, truth


@pytest.fixture(scope="module")
def gp_case():
    from sklearn_predmodels.gaussian_process import GPFieldLocalizer

    rng = np.random.default_rng(0)
    S = rng.uniform(0, [4, 2], size=(40, 2))
    Z = np.column_stack([np.cos(S[:, 0]), np.sin(2 * S[:, 1])])
    Z = Z + 0.05 * rng.normal(size=Z.shape)
    return GPFieldLocalizer(grid_resolution=11).fit(Z, S), S


@pytest.fixture(scope="module")
def elimination_model():
    from sklearn_predmodels.feature_selection import BackwardElimination
    from sklearn_predmodels.gaussian_process import GPFieldLocalizer

    rng = np.random.default_rng(0)
    S = rng.uniform(0, 3, size=(80, 2))
    Z = np.column_stack([np.cos(S[:, 0]), np.cos(S[:, 1]), rng.normal(size=80)])
    return BackwardElimination(
        GPFieldLocalizer(grid_resolution=11), random_state=0
    ).fit(Z, S)


@pytest.fixture(scope="module")
def dgpis_case():
    from sklearn_predmodels.gaussian_process import DGPISRegressor

    rng = np.random.default_rng(0)
    rows = []
    for t in [0.0, 1.0, 2.0]:
        u = rng.normal(size=(100, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rows.append(np.column_stack([(1.0 + 0.1 * t) * u, np.full(100, t)]))
    X = np.vstack(rows)
    model = DGPISRegressor(
        grid_shape=10, max_iter=3, subsample=60, max_points=200, random_state=0
    ).fit(X)
    return model, X


@pytest.fixture(scope="module")
def mdc_case():
    from sklearn.linear_model import Ridge

    from sklearn_predmodels.neural_network import MDCForecaster

    rng = np.random.default_rng(0)
    s = np.linspace(0, 1, 21)
    curves = np.array(
        [
            [2 + (1 + 0.1 * t) * np.exp(-((s - c) ** 2) / 0.05) for t in range(5)]
            for c in np.linspace(0.3, 0.7, 12)
        ]
    )
    curves = curves + 0.02 * rng.normal(size=curves.shape)
    X, y = curves[:, :3].reshape(12, -1), curves[:, 3]
    return MDCForecaster(shape_estimator=Ridge(1e-3)).fit(X[:10], y[:10]), X, y, s


@pytest.fixture(scope="module")
def growth_case():
    from sklearn_predmodels.linear_model import MixedEffectsGrowth

    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(15), 5)
    t = np.tile(np.arange(5.0), 15)
    b = rng.normal(0, [3.0, 0.5], size=(15, 2))[groups]
    y = 40 + b[:, 0] + (2 + b[:, 1]) * t + 0.1 * t**2 + rng.normal(0, 0.5, 75)
    return MixedEffectsGrowth().fit(np.column_stack([groups, t]), y)


@pytest.fixture(scope="module")
def pcm():
    from sklearn_predmodels.surrogate import PCMSurrogate

    model = PCMSurrogate([stats.uniform(-1, 2)] * 3, order=3)
    G = model.collocation_points()
    return model.fit(G, G[:, 0] + 2 * G[:, 1] + 3 * G[:, 0] * G[:, 1])


def _sphere_field():
    g = np.linspace(-1.5, 1.5, 25)
    xx, yy, zz = np.meshgrid(g, g, g, indexing="ij")
    r = np.sqrt(xx**2 + yy**2 + zz**2)
    return (g, g, g), r - 1.0, 0.02 + 0.02 * (xx + 1.5)


def _surface_aliases(display):
    """The contour sets that the surface display's proxy legend entries stand for."""
    texts = [t.get_text() for t in display.ax_.get_legend().get_texts()]
    return {texts[0]: display.contour_, texts[1]: display.band_fill_}


# --------------------------------------------------------------------------- #
# rendering                                                                   #
# --------------------------------------------------------------------------- #


def test_trajectory_from_estimator_renders(smoother_case):
    model, X, truth = smoother_case
    disp = TrajectoryDisplay.from_estimator(model, X, truth, open_loop=True)
    check_rendering(disp)
    assert len(disp.ellipses_) > 0
    assert _legend_outside_axes(disp)  # it hides no part of the track


def test_trajectory_from_predictions_renders():
    t = np.linspace(0, 3, 40)
    truth = np.c_[5 * np.cos(t), 5 * np.sin(t)]
    cov = np.tile(np.array([[0.09, 0.02], [0.02, 0.04]]), (40, 1, 1))
    obs = truth + 0.1 * np.random.default_rng(0).normal(size=truth.shape)
    obs[5:10] = np.nan
    disp = TrajectoryDisplay.from_predictions(
        truth + 0.05,
        covariances=cov,
        truth=truth,
        observations=obs,
        open_loop=1.1 * truth,
        beacons=[[0.0, 0.0], [4.0, 4.0]],
        name="my filter",
    )
    check_rendering(disp)
    assert disp.line_.get_label() == "my filter"
    np.testing.assert_allclose(disp.line_.get_xydata(), truth + 0.05)
    # inside the axes on request
    inside = TrajectoryDisplay.from_predictions(
        truth, covariances=cov, legend_kwargs={"loc": "best", "bbox_to_anchor": None}
    )
    check_rendering(inside)
    assert not _legend_outside_axes(inside)


def test_gp_field_renders(gp_case):
    model, S = gp_case
    disp = GPFieldDisplay.from_estimator(model, feature=1, grid_resolution=(20, 12))
    check_rendering(disp)
    assert disp.ax_[0].get_title() == "feature 1: mean"
    named = GPFieldDisplay.from_estimator(model, grid_resolution=8, name="rho")
    assert named.ax_[1].get_title() == "rho: std"

    gx, gy = np.linspace(0, 4, 15), np.linspace(0, 2, 9)
    xx, yy = np.meshgrid(gx, gy)
    mean, var = model.predict_field(np.column_stack([xx.ravel(), yy.ravel()]))
    flat = GPFieldDisplay.from_predictions(
        gx, gy, mean[:, 0], np.sqrt(var[:, 0]), positions=S, name="a"
    )
    check_rendering(flat)
    np.testing.assert_allclose(flat.mean, mean[:, 0].reshape(9, 15))
    # the flat layout is that of the estimator's own grid
    ref = GPFieldDisplay.from_estimator(
        model, grid_resolution=(15, 9), bounds=((0, 0), (4, 2))
    )
    np.testing.assert_allclose(flat.mean, ref.mean)
    with pytest.raises(ValueError, match="mean as a flat array"):
        GPFieldDisplay.from_predictions(gx, gy, mean[:10, 0], np.sqrt(var[:10, 0]))


def test_elimination_path_renders(elimination_model):
    check_rendering(EliminationPathDisplay.from_estimator(elimination_model))
    disp = EliminationPathDisplay(
        rmse_path=[1.4, 1.9, 0.3, 0.35], n_features_selected=2
    )
    check_rendering(disp.plot(name="path", color="tab:green"))
    assert disp.line_.get_label() == "path"


def test_surface_section_renders(dgpis_case):
    model, X = dgpis_case
    disp = SurfaceSectionDisplay.from_estimator(model, 2.0, points=X[X[:, -1] == 2.0])
    check_rendering(disp, _surface_aliases(disp))
    assert _legend_outside_axes(disp)
    named = SurfaceSectionDisplay.from_estimator(model, 4.0, name="DGPIS forecast")
    check_rendering(named, _surface_aliases(named))
    assert named.ax_.get_title() == "DGPIS forecast"


def test_surface_section_from_predictions_renders():
    grid, mean, std = _sphere_field()
    rng = np.random.default_rng(0)
    u = rng.normal(size=(300, 3))
    points = u / np.linalg.norm(u, axis=1, keepdims=True)
    disp = SurfaceSectionDisplay.from_predictions(
        grid, mean, std, points=points, slice_axis=1, slice_value=0.0
    )
    check_rendering(disp, _surface_aliases(disp))
    assert disp.slice_axis_ == 1 and disp.ax_.get_title() == "y = 0"
    np.testing.assert_allclose(disp.mean, mean[:, 12, :].T)
    assert (disp.ax_.get_xlabel(), disp.ax_.get_ylabel()) == ("x", "z")
    # a 2-D field, with the estimator's slicing of it
    plane = SurfaceSectionDisplay.from_predictions(
        grid[:2], mean[:, :, 12], std[:, :, 12], level=0.1, name="2-D"
    )
    check_rendering(plane, _surface_aliases(plane))
    with pytest.raises(ValueError, match="grid's shape"):
        SurfaceSectionDisplay.from_predictions(grid, mean[:-1], std)


def test_surface_band_narrower_than_a_grid_step_is_filled():
    """The band fills the strip between its edges even when no node lies in it."""
    g = np.linspace(-2, 2, 11)  # step 0.4; the band is 0.08 wide
    r = np.hypot(*np.meshgrid(g, g))
    assert not np.any(np.abs(r - 1.0) <= 0.04)
    disp = SurfaceSectionDisplay.from_predictions(
        (g, g), r.T - 1.0, np.full_like(r, 0.02)
    )
    check_rendering(disp, _surface_aliases(disp))
    polygons = [p for path in disp.band_fill_.get_paths() for p in path.to_polygons()]
    area = abs(sum(_polygon_area(p) for p in polygons))
    # pi (1.04^2 - 0.96^2), up to the linear interpolation of r between nodes
    assert 0.3 < area < 0.7
    # no uncertainty, no band in the legend
    flat = SurfaceSectionDisplay.from_predictions((g, g), r.T - 1.0, np.zeros_like(r))
    assert [t.get_text() for t in flat.legend_.get_texts()] == ["surface (f = 0)"]


def test_diameter_forecast_renders(mdc_case, growth_case):
    model, X, y, s = mdc_case
    disp = DiameterForecastDisplay.from_estimator(model, X[10:11], y[10:11], x=s)
    check_rendering(disp)
    mean, sd = model.predict(X[10:11], return_std=True)
    np.testing.assert_allclose(disp.lines_[0].get_ydata(), mean[0])
    assert len(disp.history_) == 3 and disp.lines_[0].get_label() == "MDCForecaster"
    lower = disp.fills_[0].get_paths()[0].vertices[:, 1].min()
    assert lower == pytest.approx(np.min(mean[0] - 2 * sd[0]))

    t_hist, d_hist = np.array([0.0, 1.0, 2.0]), np.array([45.0, 47.5, 50.2])
    X_new = np.c_[np.full(13, 99), np.linspace(0, 6, 13)]
    growth = DiameterForecastDisplay.from_estimator(
        growth_case, X_new, X_history=np.c_[np.full(3, 99), t_hist], y_history=d_hist
    )
    check_rendering(growth)
    np.testing.assert_allclose(growth.lines_[0].get_xdata(), X_new[:, 1])
    np.testing.assert_allclose(growth.history_[0].get_offsets(), np.c_[t_hist, d_hist])
    assert growth.ax_.get_xlabel() == "time"
    # a plain regressor: predict without return_std draws no band
    from sklearn.linear_model import LinearRegression

    lin = LinearRegression().fit(X[:10], y[:10])
    plain = DiameterForecastDisplay.from_estimator(lin, X[10:], y[10:], name="OLS")
    check_rendering(plain)
    assert not plain.fills_ and len(plain.lines_) == 2
    with pytest.raises(TypeError, match="forecast"):
        DiameterForecastDisplay.from_estimator(lin, X, X_history=X, y_history=y)

    x = np.linspace(0, 10, 30)
    arrays = DiameterForecastDisplay.from_predictions(
        x,
        3 + 0.1 * x,
        y_std=np.full(30, 0.1),
        y_true=3.05 + 0.1 * x,
        history=np.vstack([2.6 + 0.1 * x, 2.8 + 0.1 * x]),
    )
    check_rendering(arrays)


def test_sobol_renders(pcm):
    disp = SobolDisplay.from_estimator(
        pcm, feature_names=["k1", "k2", "k3"], name="PCM", edgecolor="black"
    )
    check_rendering(disp)
    assert disp.ax_.get_title() == "PCM"
    assert all(b.get_edgecolor() == (0, 0, 0, 1) for b in disp.bars_total_)
    bars = SobolDisplay(first_order=[0.2, 0.5], total=[0.4, 0.6]).plot(
        alpha=0.8, total_kwargs={"alpha": 0.5}
    )
    check_rendering(bars)
    assert bars.bars_first_[0].get_alpha() == 0.8
    assert bars.bars_total_[0].get_alpha() == 0.5


def test_checks_catch_an_invisible_entry():
    """The checks fail on a legend entry that cannot be seen."""
    disp = EliminationPathDisplay(rmse_path=[1.0, 0.5, 0.4]).plot(alpha=0.0)
    disp.ax_.legend()
    with pytest.raises(AssertionError):
        check_rendering(disp)
    x = np.linspace(0, 10, 30)
    # a band that is a hair's width at the default scale
    thin = DiameterForecastDisplay.from_predictions(
        x, 100 * x, y_std=np.full(30, 1e-4), band_kwargs={"linewidth": 0}
    )
    with pytest.raises(AssertionError, match="px"):
        check_rendering(thin)


# --------------------------------------------------------------------------- #
# scikit-learn's display conventions                                          #
# --------------------------------------------------------------------------- #


def _keyword_only(method, name):
    parameter = inspect.signature(method).parameters[name]
    return parameter.kind is inspect.Parameter.KEYWORD_ONLY


@pytest.mark.parametrize("display", DISPLAYS, ids=lambda d: d.__name__)
def test_display_api(display):
    params = inspect.signature(display.plot).parameters
    assert list(params)[:2] == ["self", "ax"] and params["ax"].default is None
    assert _keyword_only(display.plot, "name")
    assert any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    methods = ["from_estimator"]
    if display in NO_FROM_PREDICTIONS:
        assert not hasattr(display, "from_predictions")
        assert "There is no ``from_predictions``" in display.__doc__
    else:
        methods.append("from_predictions")
    for method in methods:
        params = inspect.signature(getattr(display, method)).parameters
        assert params["ax"].default is None, method
        assert _keyword_only(getattr(display, method), "name"), method
        assert any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
