"""Fault matrix of the localization half: every public estimator, loader, simulator, metric.

One parametrised test per input class (NaN, inf, empty, one sample, wrong width,
wrong dtype, extreme scales, absurd sizes, conflicting or out-of-range arguments,
damaged files). Each case expects a ``ValueError``/``TypeError`` whose message
names the argument, or a correct documented result (asserted in numbers).
"""

import numpy as np
import pytest
from scipy.io import savemat
from sklearn.linear_model import Ridge

from sklearn_predmodels.datasets import (
    load_tuc_labyrinth,
    load_victoria_park,
    make_panoramic_world,
)
from sklearn_predmodels.decomposition import WhiteningSVD
from sklearn_predmodels.feature_extraction import (
    PanoramaFeatures,
    estimate_mirror_geometry,
    reconstruct_steerable_pyramid,
    steerable_pyramid,
    unwrap_panorama,
    wrap_panorama,
)
from sklearn_predmodels.feature_selection import BackwardElimination
from sklearn_predmodels.filtering import KalmanSmoother
from sklearn_predmodels.filtering._ekf import (
    block_starts,
    rts_smooth,
    vehicle_ekf_block_loglik,
    vehicle_ekf_filter,
)
from sklearn_predmodels.filtering._kalman_smoother import process_covariances
from sklearn_predmodels.filtering._motion_models import dead_reckoning
from sklearn_predmodels.gaussian_process import GPFieldLocalizer
from sklearn_predmodels.linear_model import GroupLassoLocalizer
from sklearn_predmodels.metrics import (
    compression_ratio,
    localization_rmse,
    max_position_error,
)
from sklearn_predmodels.utils import memory_budget
from sklearn_predmodels.utils._memory import MemoryBudgetError

pytestmark = pytest.mark.filterwarnings(
    "ignore::sklearn.exceptions.ConvergenceWarning",
    "ignore:Linear regression models with a zero l1:UserWarning",
)


# --------------------------------------------------------------------------- #
# Small data sets                                                             #
# --------------------------------------------------------------------------- #


def _regression(n=40, p=5, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, p))
    Y = X[:, :2] @ np.array([[1.0, 0.5], [0.2, 1.0]]) + 0.05 * rng.normal(size=(n, 2))
    return X, Y


def _field(n=30, seed=0):
    rng = np.random.default_rng(seed)
    S = rng.uniform(0, 10, (n, 2))
    Z = np.c_[np.sin(S[:, 0] / 2), np.cos(S[:, 1] / 3)]
    return Z + 0.05 * rng.normal(size=Z.shape), S


def _track(n=120, seed=0):
    rng = np.random.default_rng(seed)
    C = np.c_[np.full(n, 1.0), 0.1 + 0.05 * np.sin(np.arange(n) / 9), np.full(n, 0.5)]
    truth = dead_reckoning(np.zeros(3), C, "unicycle", 1.0)[:, :2]
    obs = truth + 0.3 * rng.normal(size=truth.shape)
    return np.c_[obs, C], truth


def _images(n=3, seed=0):
    return np.random.default_rng(seed).random((n, 32, 96))


_KS = {"observation_noise": 0.3, "process_noise": (0.05, 0.02)}


def _estimators():
    """(name, estimator factory, training data, is_regressor)."""
    X, Y = _regression()
    Z, S = _field()
    Xk, yk = _track()
    return {
        "GroupLassoLocalizer": (
            lambda **kw: GroupLassoLocalizer(random_state=0, **kw),
            X,
            Y,
        ),
        "BackwardElimination": (
            lambda **kw: BackwardElimination(Ridge(), **kw),
            X,
            Y,
        ),
        "GPFieldLocalizer": (
            lambda **kw: GPFieldLocalizer(grid_resolution=5, **kw),
            Z,
            S,
        ),
        "WhiteningSVD": (lambda **kw: WhiteningSVD(**kw), X, None),
        "KalmanSmoother": (lambda **kw: KalmanSmoother(**_KS, **kw), Xk, yk),
        "PanoramaFeatures": (
            lambda **kw: PanoramaFeatures(sp_shape=(24, 96), sp_scales=3, **kw),
            _images(),
            None,
        ),
    }


ESTIMATORS = sorted(_estimators())


def _fit(name, X, y, **kw):
    factory, _, _ = _estimators()[name]
    return factory(**kw).fit(X) if y is None else factory(**kw).fit(X, y)


def _apply(model, X):
    return model.transform(X) if hasattr(model, "transform") else model.predict(X)


# --------------------------------------------------------------------------- #
# Estimators: one test per input class                                        #
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("name", ESTIMATORS)
def test_nan_input(name):
    _, X, y = _estimators()[name]
    X = np.array(X, dtype=float)
    if name == "KalmanSmoother":
        # documented: NaN observations are missing rows; NaN controls are refused
        Xm = X.copy()
        Xm[5:15, :2] = np.nan
        model = _fit(name, Xm, y)
        assert np.all(np.isfinite(model.predict(Xm)))
        X[3, 3] = np.nan
        with pytest.raises(ValueError, match=r"control columns \(u, eta, dt"):
            _fit(name, X, y)
        return
    X.flat[7] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        _fit(name, X, y)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_inf_input(name):
    _, X, y = _estimators()[name]
    X = np.array(X, dtype=float)
    X.flat[7] = np.inf
    with pytest.raises(ValueError, match="infinity"):
        _fit(name, X, y)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_empty_input(name):
    _, X, y = _estimators()[name]
    X = np.asarray(X)[:0]
    y = None if y is None else np.asarray(y)[:0]
    with pytest.raises(ValueError, match="0 sample"):
        _fit(name, X, y)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_one_sample(name):
    _, X, y = _estimators()[name]
    X1 = np.asarray(X)[:1]
    y1 = None if y is None else np.asarray(y)[:1]
    expected = {
        "GroupLassoLocalizer": "at least 3 samples",
        "BackwardElimination": "at least 3 samples",
        "GPFieldLocalizer": "at least 2 samples",
        "WhiteningSVD": "at least 2 samples",
    }
    if name in expected:
        with pytest.raises(ValueError, match=expected[name]):
            _fit(name, X1, y1)
        return
    model = _fit(name, X1, y1)
    out = _apply(model, X1)
    assert out.shape[0] == 1 and np.all(np.isfinite(out))
    if name == "KalmanSmoother":
        # one row: the filter's estimate lies between the prior and the fix
        assert localization_rmse(y1, out) <= localization_rmse(y1, X1[:, :2]) + 1e-12


@pytest.mark.parametrize("name", ESTIMATORS)
def test_wrong_width(name):
    _, X, y = _estimators()[name]
    model = _fit(name, X, y)
    X = np.asarray(X)
    if name == "PanoramaFeatures":
        with pytest.raises(ValueError, match="images of shape"):
            model.transform(X[:, :, :-1])
        return
    if name == "KalmanSmoother":
        with pytest.raises(ValueError, match="X has 4 features"):
            model.predict(X[:, 1:])
        return
    with pytest.raises(ValueError, match=f"X has {X.shape[1] - 1} features"):
        _apply(model, X[:, :-1])


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize("kind", ["str", "complex"])
def test_wrong_dtype(name, kind):
    _, X, y = _estimators()[name]
    X = np.asarray(X)
    bad = X.astype(str) if kind == "str" else X.astype(complex) * (1 + 1j)
    if kind == "str":
        bad = bad.astype(object)
        bad.flat[0] = "a"
    with pytest.raises(
        (ValueError, TypeError), match="(?i)complex|string|convert|numeric"
    ):
        _fit(name, bad, y)


@pytest.mark.parametrize("scale", [1e-200, 1e250])
@pytest.mark.parametrize("name", ["GroupLassoLocalizer", "KalmanSmoother"])
def test_extreme_scales_are_scale_free(name, scale):
    """Positions (and features) in any units give the same answers in those units."""
    _, X, y = _estimators()[name]
    X = np.asarray(X, dtype=float)
    ref = _fit(name, X, y).predict(X)
    Xs = X * scale
    if name == "KalmanSmoother":
        Xs[:, 3:] = X[:, 3:]  # turn rate and dt keep their units; speed scales
        model = KalmanSmoother(
            observation_noise=0.3 * scale, process_noise=(0.05 * scale, 0.02)
        )
        got = model.fit(Xs, y * scale).predict(Xs) / scale
        np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6)
        # estimated noises (maximum likelihood) scale with the data too
        est = KalmanSmoother().fit(Xs, y * scale)
        base = KalmanSmoother().fit(X, y)
        np.testing.assert_allclose(
            est.observation_noise_ / scale, base.observation_noise_, rtol=1e-6
        )
        np.testing.assert_allclose(
            est.predict(Xs) / scale, base.predict(X), rtol=1e-4, atol=1e-4
        )
        return
    got = _fit(name, Xs, y * scale).predict(Xs) / scale
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-9)
    # features alone in tiny units: the same positions
    np.testing.assert_allclose(_fit(name, Xs, y).predict(Xs), ref, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("scale", [1e-100, 1e100, 1e300])
def test_extreme_scales_whitening(scale):
    X, _ = _regression()
    ref = WhiteningSVD().fit_transform(X)
    if scale == 1e300:
        with pytest.raises(ValueError, match="variance of X .* overflows"):
            WhiteningSVD().fit(X * scale)
        with pytest.raises(ValueError, match="variance of X .* underflows"):
            WhiteningSVD().fit(X / scale)
        return
    model = WhiteningSVD().fit(X * scale)
    np.testing.assert_allclose(model.transform(X * scale), ref, atol=1e-10)
    np.testing.assert_allclose(model.inverse_transform(ref), X * scale, rtol=1e-10)


@pytest.mark.parametrize(
    "Zs, Ss, match",
    [
        (1e-200, 1.0, r"feature X\[:, 0\] has magnitude"),
        (1e200, 1.0, r"feature X\[:, 0\] has magnitude"),
        (1.0, 1e-200, r"positions y\[:, 0\] span"),
        (1.0, 1e300, r"positions y\[:, 0\] span"),
    ],
)
def test_extreme_scales_gp_field(Zs, Ss, match):
    Z, S = _field()
    with pytest.raises(ValueError, match=match):
        GPFieldLocalizer(grid_resolution=5).fit(Z * Zs, S * Ss)


def test_gp_field_moderate_scales_are_unit_free():
    Z, S = _field()
    ref = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    big = GPFieldLocalizer(grid_resolution=5).fit(Z * 1e40, S * 1e-40)
    np.testing.assert_allclose(big.predict(Z * 1e40) * 1e40, ref.predict(Z), atol=1e-9)


def test_extreme_scales_metrics():
    a = np.array([[0.0, 0.0], [1.0, 1.0]])
    b = np.array([[3.0, 4.0], [1.0, 1.0]])
    for scale in (1e-300, 1e300):
        assert localization_rmse(a * scale, b * scale) / scale == pytest.approx(
            localization_rmse(a, b), rel=1e-12
        )
        assert max_position_error(a * scale, b * scale) / scale == pytest.approx(5.0)
    with pytest.raises(ValueError, match="overflows"):
        localization_rmse([[1e308, 0]], [[-1e308, 0]])


def test_extreme_scales_panorama_features():
    """Float images far outside [0, 1]: documented end bins, finite features."""
    X = _images()
    out = PanoramaFeatures(sp_shape=(24, 96), sp_scales=3).fit(X).transform(X * 1e200)
    assert np.all(np.isfinite(out))
    hist = out[:, 128:284]
    np.testing.assert_allclose(hist[:, -1], 1.0)  # every pixel in the top bin


# ------------------------------------------------------------- absurd sizes


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: PanoramaFeatures(sp_scales=10**12), "sp_scales=1000000000000"),
        (lambda: PanoramaFeatures(sp_orientations=10**12), "sp_orientations"),
        (lambda: PanoramaFeatures(n_bins=10**12), "n_bins=1000000000000"),
        (lambda: PanoramaFeatures(n_fft=10**12, fft_size=10**12 + 1), "n_fft"),
        (lambda: PanoramaFeatures(sp_shape=(10**6, 10**6)), "subbands"),
        (
            lambda: PanoramaFeatures(
                center=(16, 16),
                inner_radius=2,
                outer_radius=15,
                panorama_shape=(10**6, 10**5),
            ),
            "panorama_shape",
        ),
    ],
)
def test_absurd_sizes_panorama_features(make, match):
    with pytest.raises(ValueError, match=match):
        make().fit(_images())


def test_absurd_sizes_memory_guard_is_configurable():
    X = _images()
    with memory_budget(10**6), pytest.raises(MemoryBudgetError, match="memory_budget"):
        PanoramaFeatures(sp_shape=(96, 384)).fit(X)
    with memory_budget(None):  # the guard off: the settings themselves are fine
        assert PanoramaFeatures(sp_shape=(96, 384)).fit(X).transform(X).shape == (
            3,
            356,
        )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_obstacles": 10**5}, "n_obstacles=100000"),
        ({"grid_shape": (10**6, 10**6)}, "grid_shape"),
        ({"layout": "route", "n_steps": 10**9}, "n_steps=1000000000"),
        ({"image_size": 10**6}, "image_size=1000000"),
        ({"render_shape": (10**6, 10)}, "render_shape"),
    ],
)
def test_absurd_sizes_panoramic_world(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_panoramic_world(**kwargs)


def test_obstacles_up_to_the_capacity_finish_quickly():
    with pytest.warns(UserWarning, match="boxes fit"):
        world = make_panoramic_world(
            grid_shape=(2, 1), image_size=32, n_obstacles=189, random_state=0
        )
    assert 8 <= len(world.world["box_height"]) < 189


@pytest.mark.parametrize(
    "make, fit_args, match",
    [
        (lambda: GroupLassoLocalizer(max_iter=10**12), "reg", "'max_iter' parameter"),
        (lambda: GroupLassoLocalizer(alphas=10**9), "reg", "alphas=1e"),
        (lambda: GPFieldLocalizer(grid_resolution=10**6), "field", "grid_resolution"),
        (
            lambda: GPFieldLocalizer(n_restarts_optimizer=10**9),
            "field",
            "n_restarts_optimizer",
        ),
        (lambda: GPFieldLocalizer(n_jobs=0), "field", "'n_jobs' parameter"),
        (lambda: WhiteningSVD(n_components=10**9), "reg1", "n_components"),
        (
            lambda: KalmanSmoother(method="pf", n_particles=10**12, **_KS),
            "track",
            "n_particles=1000000000000",
        ),
        (
            lambda: KalmanSmoother(method="pf", n_runs=10**9, **_KS),
            "track",
            "n_runs=1000000000",
        ),
    ],
)
def test_absurd_sizes_estimators(make, fit_args, match):
    data = {
        "reg": _regression(),
        "reg1": (_regression()[0],),
        "field": _field(),
        "track": _track(),
    }[fit_args]
    model = make()
    with pytest.raises(ValueError, match=match):
        model.fit(*data)
        # the particle filter allocates in predict
        model.predict(data[0])


def test_absurd_sizes_steerable_pyramid():
    img = np.zeros((16, 16))
    with pytest.raises(ValueError, match="height=1000000000000 exceeds 5"):
        steerable_pyramid(img, height=10**12)
    with pytest.raises(ValueError, match="n_orientations"):
        steerable_pyramid(img, n_orientations=10**12)
    # many orientations beyond the factorials' float range: still a tight frame
    pyr = steerable_pyramid(np.random.default_rng(0).random((8, 8)), 1, 100)
    np.testing.assert_allclose(
        reconstruct_steerable_pyramid(pyr),
        np.random.default_rng(0).random((8, 8)),
        atol=1e-9,
    )


def test_kalman_memory_guard_names_the_rows():
    X, y = _track()
    with memory_budget(10_000), pytest.raises(MemoryBudgetError, match="n_samples=120"):
        KalmanSmoother(**_KS).fit(X, y)


# ------------------------------------------------ conflicting / out of range


@pytest.mark.parametrize(
    "make, data, match",
    [
        (lambda: GroupLassoLocalizer(cv=[]), "reg", "cv=\\[\\] yields no"),
        (
            lambda: GroupLassoLocalizer(cv=[(np.arange(1), np.arange(1, 40))]),
            "reg",
            "split 0 has 1 training",
        ),
        (lambda: BackwardElimination(Ridge(), cv=[]), "reg", "cv=\\[\\] yields no"),
        (
            lambda: BackwardElimination(Ridge(), n_features_to_select=9),
            "reg",
            "n_features_to_select=9",
        ),
        (
            lambda: GPFieldLocalizer(noise_std_bounds=(2.0, 1.0)),
            "field",
            "noise_std_bounds",
        ),
        (lambda: GPFieldLocalizer(grid_resolution=2.5), "field", "grid_resolution"),
        (lambda: WhiteningSVD(n_components=1.5), "reg1", "n_components"),
        (lambda: PanoramaFeatures(n_fft=200), "img", "n_fft=200 must be smaller"),
        (
            lambda: PanoramaFeatures(inner_radius=3),
            "img",
            "inner_radius/outer_radius need center",
        ),
        (lambda: PanoramaFeatures(sp_shape=(0, 5)), "img", "sp_shape"),
        (
            lambda: KalmanSmoother(estimator=Ridge(), beacons=[[0, 0]]),
            "track",
            "beacons cannot",
        ),
        (
            lambda: KalmanSmoother(process_noise=(1e300, 0.0)),
            "track",
            "process_noise\\[0\\]",
        ),
        (
            lambda: KalmanSmoother(observation_noise=1e-300),
            "track",
            "observation_noise=1e-300",
        ),
        (lambda: KalmanSmoother(initial_state=[0, 0]), "track", "initial_state"),
        (
            lambda: KalmanSmoother(initial_covariance=-np.eye(3)),
            "track",
            "initial_covariance",
        ),
    ],
)
def test_conflicting_or_out_of_range_arguments(make, data, match):
    data = {
        "reg": _regression(),
        "reg1": (_regression()[0],),
        "field": _field(),
        "track": _track(),
        "img": (_images(),),
    }[data]
    with pytest.raises(ValueError, match=match):
        make().fit(*data)


def test_backward_elimination_refuses_a_nan_rmse_path():
    class NaNRegressor(Ridge):
        def predict(self, X):
            return np.full((len(X), 2), np.nan)

    X, Y = _regression()
    with pytest.raises(ValueError, match="NaN or infinity"):
        BackwardElimination(NaNRegressor()).fit(X, Y)


@pytest.mark.parametrize("shape", [(3, 32, 0), (3, 0, 32), (3, 32, 0, 3)])
def test_panorama_features_zero_size_images(shape):
    with pytest.raises(ValueError, match=r"X has shape \(3, (32, 0|0, 32)"):
        PanoramaFeatures().fit(np.zeros(shape))
    model = PanoramaFeatures(sp_shape=(24, 96), sp_scales=3).fit(np.zeros((3, 32, 32)))
    with pytest.raises(ValueError, match="images of shape|X has shape"):
        model.transform(np.zeros(shape))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: unwrap_panorama(np.zeros((0, 10)), (5, 5), 1, 4), "image"),
        (lambda: unwrap_panorama(np.zeros((10, 10)), (5, 5), 4, 1), "radius"),
        (
            lambda: unwrap_panorama(np.full((10, 10), np.nan), (5, 5), 1, 4),
            "NaN or infinity",
        ),
        (lambda: wrap_panorama(np.zeros((4, 8)), (5, 5), 1, 4, (0, 10)), "shape|size"),
        (lambda: estimate_mirror_geometry(np.zeros((0, 10, 10))), "image"),
        (lambda: steerable_pyramid(np.zeros((1, 5))), "at least 2 x 2"),
        (lambda: steerable_pyramid(np.full((4, 4), np.inf)), "NaN or infinity"),
        (lambda: steerable_pyramid(np.zeros((4, 4)), height=-1), "height must be >= 0"),
    ],
)
def test_image_functions_bad_input(call, match):
    with pytest.raises((ValueError, TypeError), match=match):
        call()


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: localization_rmse([[0, 0]], [[np.nan, 0]]), "NaN or infinity"),
        (lambda: localization_rmse([[0, 0]], [[np.inf, 0]]), "NaN or infinity"),
        (lambda: localization_rmse(np.zeros((0, 2)), np.zeros((0, 2))), "at least one"),
        (lambda: localization_rmse([[0, 0]], [[0, 0, 0]]), "position dimensions"),
        (lambda: localization_rmse([["a", 0]], [[0, 0]]), "y_true must be a numeric"),
        (lambda: max_position_error([[0, 0]], [["b", 0]]), "y_pred must be a numeric"),
        (lambda: localization_rmse([[0, 0], [1, 1]], [[0, 0]]), "inconsistent"),
        (lambda: compression_ratio(10, 20), "n_selected=20 exceeds"),
        (lambda: compression_ratio([False, False]), "selects no feature"),
        (lambda: compression_ratio(True, 1), "booleans"),
    ],
)
def test_metrics_bad_input(call, match):
    with pytest.raises((ValueError, TypeError), match=match):
        call()


def test_metrics_one_sample_documented_result():
    assert localization_rmse([[0, 0]], [[3, 4]]) == 5.0
    assert max_position_error([0.0], [2.0]) == 2.0
    assert compression_ratio(128, 20) == 6.4


# --------------------------------------------------------- KalmanSmoother items


def test_kalman_x_missing_at_the_start_uses_the_first_values_per_coordinate():
    """obs_x missing for the first 20 rows, obs_y present, initial_state=None."""
    X, y = _track(200)
    X[:20, 0] = np.nan
    model = KalmanSmoother(**_KS).fit(X, y)
    rmse = localization_rmse(y, model.predict(X))
    known = KalmanSmoother(**_KS, initial_state=[0, 0, 0]).fit(X, y)
    assert rmse < 0.3  # below the observation noise
    assert rmse < 1.5 * localization_rmse(y, known.predict(X))
    X[:, 0] = np.nan  # x never observed: the start's x is 0, y still tracked
    assert np.all(np.isfinite(KalmanSmoother(**_KS).fit(X, y).predict(X)))


def test_kalman_blocked_likelihood_equals_the_sequential_one():
    rng = np.random.default_rng(1)
    n = 3000
    C = np.c_[
        1 + 0.2 * np.sin(np.arange(n) / 50),
        0.1 * np.sin(np.arange(n) / 300),
        np.full(n, 0.5),
    ]
    obs = dead_reckoning(np.zeros(3), C, "bicycle", 2.0)[:, :2] + 0.5 * rng.normal(
        size=(n, 2)
    )
    obs[rng.random(n) < 0.3] = np.nan
    obs[rng.random(n) < 0.1, 0] = np.nan
    obs[rng.random(n) < 0.1, 1] = np.nan
    q, sigma = (0.05, 0.01), 0.5
    res = vehicle_ekf_filter(
        np.zeros(3),
        np.diag([0.25, 0.25, 0.01]),
        C,
        "bicycle",
        2.0,
        obs,
        process_covariances(C, q),
        sigma**2 * np.eye(2),
    )
    starts = block_starts(n, 250)
    ll = vehicle_ekf_block_loglik(
        res["x_pred"][starts],
        res["P_pred"][starts],
        C,
        "bicycle",
        2.0,
        obs,
        q,
        sigma,
        250,
    )
    assert ll == pytest.approx(res["log_likelihood"], rel=1e-12)


def test_kalman_blocked_rts_equals_the_row_loop():
    X, _ = _track(700)
    C = X[:, 2:]
    obs = X[:, :2].copy()
    obs[::3] = np.nan
    res = vehicle_ekf_filter(
        np.zeros(3),
        np.diag([0.1, 0.1, 0.01]),
        C,
        "unicycle",
        1.0,
        obs,
        process_covariances(C, (0.05, 0.02)),
        0.09 * np.eye(2),
    )
    x_s, P_s = res["x_filt"].copy(), res["P_filt"].copy()
    Gt = np.linalg.solve(res["P_pred"][1:], res["F"][1:] @ res["P_filt"][:-1])
    for i in range(len(C) - 2, -1, -1):  # the textbook recursion
        g = Gt[i].T
        x_s[i] = res["x_filt"][i] + g @ (x_s[i + 1] - res["x_pred"][i + 1])
        P_s[i] = res["P_filt"][i] + g @ (P_s[i + 1] - res["P_pred"][i + 1]) @ Gt[i]
    for block in (None, 1, 7, 699, 5000):
        got_x, got_P = rts_smooth(res, block_len=block)
        np.testing.assert_allclose(got_x, x_s, atol=1e-10)
        np.testing.assert_allclose(
            got_P, 0.5 * (P_s + np.swapaxes(P_s, 1, 2)), atol=1e-12
        )


def test_kalman_long_sequence_noise_estimate_matches_the_sequential_search(monkeypatch):
    """The blocked search (forced on 6,000 rows) finds the sequential estimate."""
    from sklearn_predmodels.filtering import _kalman_smoother as ks

    X, y = _track(6000, seed=3)
    X[::4, :2] = np.nan
    seq = KalmanSmoother().fit(X, y)
    monkeypatch.setattr(ks, "_BLOCK_MIN_STEPS", 1000)
    monkeypatch.setattr(ks, "_BLOCK_SEARCH_STEPS", 2000)
    blk = KalmanSmoother().fit(X, y)
    np.testing.assert_allclose(blk.process_noise_, seq.process_noise_, rtol=0.1)
    assert blk.log_likelihood_ >= seq.log_likelihood_ - 1.0
    blk_obs = KalmanSmoother().fit(X)
    seq_obs = None
    monkeypatch.setattr(ks, "_BLOCK_MIN_STEPS", 10**9)
    seq_obs = KalmanSmoother().fit(X)
    assert blk_obs.log_likelihood_ >= seq_obs.log_likelihood_ - 1.0
    np.testing.assert_allclose(
        blk_obs.observation_noise_, seq_obs.observation_noise_, rtol=0.05
    )


# --------------------------------------------------------------- damaged files


def _write_victoria(folder, n=50, speed=1.0, gps=None, time=None):
    t = np.arange(n) * 25 + 1000 if time is None else time
    savemat(
        folder / "aa3_dr.mat",
        {"time": t, "speed": np.full(n, speed), "steering": np.zeros(n)},
    )
    g = np.c_[np.arange(5.0), np.zeros(5)] if gps is None else gps
    savemat(
        folder / "aa3_gpsx.mat",
        {"timeGps": 1000 + 25 * np.arange(len(g)), "Lo_m": g[:, 0], "La_m": g[:, 1]},
    )


def test_victoria_park_reads_a_valid_file(tmp_path):
    _write_victoria(tmp_path)
    data = load_victoria_park(tmp_path)
    assert data.X.shape == (50, 5)
    np.testing.assert_allclose(data.X[:5, :2], np.c_[np.arange(5.0), np.zeros(5)])


@pytest.mark.parametrize(
    "damage, match",
    [
        ("empty", "aa3_dr.mat is not a readable MATLAB file"),
        ("random", "aa3_dr.mat is not a readable MATLAB file"),
        ("truncated50", "aa3_dr.mat"),
        ("truncated90", "aa3_dr.mat"),
        ("header", "aa3_dr.mat"),
        ("speed", r"aa3_dr.mat: a speed \(m/s\) of 100000"),
        ("nan", "aa3_dr.mat: speed holds NaN"),
        ("time", "aa3_dr.mat: the time stamps must increase"),
        ("gps", r"aa3_gpsx.mat: a GPS coordinate Lo_m \(m\) of 1e\+09"),
        ("short", "aa3_dr.mat: time, speed and steering must have the same length"),
    ],
)
def test_victoria_park_damaged_files(tmp_path, damage, match):
    _write_victoria(tmp_path)
    dr = tmp_path / "aa3_dr.mat"
    raw = dr.read_bytes()
    if damage == "empty":
        dr.write_bytes(b"")
    elif damage == "random":
        dr.write_bytes(np.random.default_rng(0).bytes(2000))
    elif damage.startswith("truncated"):
        dr.write_bytes(raw[: len(raw) * int(damage[-2:]) // 100])
    elif damage == "header":
        dr.write_bytes(raw[:128])
    elif damage == "speed":
        _write_victoria(tmp_path, speed=1e5)
    elif damage == "nan":
        _write_victoria(tmp_path, speed=np.nan)
    elif damage == "time":
        _write_victoria(tmp_path, time=np.r_[np.arange(25) * 25, np.arange(25) * 25])
    elif damage == "gps":
        _write_victoria(tmp_path, gps=np.array([[1e9, 0.0]]))
    elif damage == "short":
        savemat(
            dr, {"time": np.arange(5.0), "speed": np.ones(4), "steering": np.ones(5)}
        )
    with pytest.raises(ValueError, match=match):
        load_victoria_park(tmp_path)


_TUC_INPUT = (
    "range2 0.1 2.9 0.01 -0.02 -0.01 105 0\n"
    "odom2diff 0.1 0.2 0.2 0.0 0.3\n"
    "range2 0.2 1.6 0.01 -0.02 2.365 107 0\n"
    "odom2diff 0.2 0.2 0.1 0.0 0.3\n"
)
_TUC_GT = "point2 0.1 1.0 2.0 0 0 0 0\npoint2 0.2 1.1 2.0 0 0 0 0\n"


def test_tuc_reads_a_valid_file(tmp_path):
    (tmp_path / "Indoor_UWB_GT.txt").write_text(_TUC_GT)
    (tmp_path / "Indoor_UWB_Input.txt").write_text(_TUC_INPUT)
    data = load_tuc_labyrinth(tmp_path)
    assert data.X.shape == (2, 5)
    np.testing.assert_allclose(data.controls[1], [0.15, 0.1 / 0.3, 0.1])


@pytest.mark.parametrize(
    "file, content, match",
    [
        ("Indoor_UWB_Input.txt", b"", "Indoor_UWB_Input.txt is empty"),
        ("Indoor_UWB_GT.txt", b"  \n", "Indoor_UWB_GT.txt is empty"),
        (
            "Indoor_UWB_Input.txt",
            b"\xff\xfe\x00garbage\x9c",
            "Input.txt is not a libRSF text",
        ),
        (
            "Indoor_UWB_Input.txt",
            _TUC_INPUT[: len(_TUC_INPUT) // 2].encode(),
            "Input.txt",
        ),
        ("Indoor_UWB_Input.txt", _TUC_INPUT[:-12].encode(), "Input.txt line 4"),
        ("Indoor_UWB_GT.txt", b"# header only\n", "GT.txt holds no point2"),
        ("Indoor_UWB_GT.txt", _TUC_GT.split("\n")[0].encode(), "a file is truncated"),
        (
            "Indoor_UWB_Input.txt",
            _TUC_INPUT.replace("0.2 0.2 0.0", "1e5 0.2 0.0").encode(),
            r"Input.txt: a wheel speed \(m/s\) of 100000",
        ),
        (
            "Indoor_UWB_Input.txt",
            _TUC_INPUT.replace("2.9 0.01", "nan 0.01").encode(),
            "range2 record 1 holds NaN",
        ),
        (
            "Indoor_UWB_Input.txt",
            _TUC_INPUT.replace("2.9 0.01", "-3 0.01").encode(),
            "range -3 m",
        ),
        (
            "Indoor_UWB_GT.txt",
            _TUC_GT.replace("0.2 1.1", "0.05 1.1").encode(),
            "GT.txt: the point2 time stamps must increase",
        ),
    ],
)
def test_tuc_damaged_files(tmp_path, file, content, match):
    (tmp_path / "Indoor_UWB_GT.txt").write_text(_TUC_GT)
    (tmp_path / "Indoor_UWB_Input.txt").write_text(_TUC_INPUT)
    (tmp_path / file).write_bytes(content)
    with pytest.raises(ValueError, match=match):
        load_tuc_labyrinth(tmp_path)
