"""Faults of the localization half: fitted state, global state, time, bad values.

- output methods read what ``fit`` decided, never the parameters
  (``set_params`` after ``fit`` changes nothing until the next ``fit``);
- ``fit`` and the output methods leave numpy's global RNG and the BLAS thread
  limits as they found them, also when called from several threads;
- the work of a fit is bounded by its data, or refused up front naming the
  argument that bounds it;
- NaN, infinity, huge (1e308) and denormal (1e-320) numbers, booleans where
  numbers are expected and ragged sequences in every numeric argument give a
  ``ValueError``/``TypeError`` naming the argument, or a correct result
  (asserted in numbers); inputs are never modified.
"""

import threading

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.linear_model import Ridge
from threadpoolctl import threadpool_info, threadpool_limits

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
from sklearn_predmodels.feature_selection._backward import _n_subsets
from sklearn_predmodels.filtering import (
    KalmanSmoother,
    em_block,
    em_diagonal,
    kalman_smooth_block,
    kalman_smooth_diagonal,
)
from sklearn_predmodels.gaussian_process import GPFieldLocalizer
from sklearn_predmodels.gaussian_process._se_ard import (
    _BatchedSEARDEvaluator,
    _SEARDEvaluator,
)
from sklearn_predmodels.linear_model import GroupLassoLocalizer
from sklearn_predmodels.utils._memory import MemoryBudgetError
from sklearn_predmodels.utils._test_common._localization_filtering import (
    make_feature_positions,
    make_noisy_track,
)
from sklearn_predmodels.utils._test_common._localization_gp import make_gp_field_data
from sklearn_predmodels.utils._threadpool import single_threaded_blas

pytestmark = pytest.mark.filterwarnings(
    "ignore::sklearn.exceptions.ConvergenceWarning",
    "ignore:Linear regression models with a zero l1:UserWarning",
    # Ridge's own products of the huge entries, before it raises
    "ignore:overflow encountered in matmul:RuntimeWarning",
)

# --------------------------------------------------------------------------- #
# Small data sets                                                             #
# --------------------------------------------------------------------------- #


def _regression(n=40, p=5):
    """Features linear in a planar position (the first four), positions."""
    return make_feature_positions(0, n_samples=n, n_features=p)


def _field(n=30):
    """Four features that are smooth fields (one pure noise) over 2-D positions."""
    return make_gp_field_data(0, n_samples=n)


def _track(n=80):
    """A unicycle track [obs_x, obs_y, u, eta, dt] (some rows missing), positions."""
    return make_noisy_track(0, n_samples=n)


def _images(n=3, seed=0):
    return np.random.default_rng(seed).random((n, 32, 96))


_KS = {"observation_noise": 0.3, "process_noise": (0.05, 0.02)}


def _blas():
    return {info["filepath"]: info["num_threads"] for info in threadpool_info()}


# --------------------------------------------------------------------------- #
# set_params after fit: the output methods read what fit decided             #
# --------------------------------------------------------------------------- #

_PANORAMA = {"sp_shape": (24, 96), "sp_scales": 3, "fft_size": 32, "n_fft": 8}


@pytest.mark.parametrize(
    "make, data, changes",
    [
        (
            lambda: PanoramaFeatures(**_PANORAMA),
            (_images(),),
            [
                {"n_bins": 5},
                {"n_fft": 4},
                {"fft_size": 16},
                {"features": ("hist",)},
                {"sp_scales": 2},
                {"sp_orientations": 2},
                {"sp_shape": (12, 48)},
                {"center": (48, 16), "inner_radius": 2, "outer_radius": 15},
            ],
        ),
        (
            lambda: KalmanSmoother(**_KS, n_particles=30, random_state=0),
            _track(),
            [
                {"method": "ekf"},
                {"method": "pf"},
                {"method": "open_loop"},
                {"motion_model": "bicycle"},
                {"motion_model": "bicycle", "wheelbase": 3.0},
                {"initial_state": [5.0, 5.0, 1.0]},
                {"initial_covariance": [4.0, 4.0, 1.0]},
                {"beacons": [[0.0, 0.0], [5.0, 5.0]]},
            ],
        ),
        (
            lambda: GroupLassoLocalizer(alphas=10, random_state=0),
            _regression(),
            [
                {"alpha": 0.5},
                {"validation_fraction": 0.5},
                {"alphas": 5},
                {"refit": False},
            ],
        ),
        (
            lambda: WhiteningSVD(),
            (_regression()[0],),
            [{"n_components": 2}, {"rtol": 0.5}],
        ),
        (
            lambda: GPFieldLocalizer(grid_resolution=5),
            _field(),
            [{"grid_resolution": 9}, {"grid": [[1.0, 1.0], [5.0, 5.0]]}],
        ),
        (
            lambda: BackwardElimination(Ridge(), random_state=0),
            _regression(),
            [{"n_features_to_select": 1}, {"estimator": Ridge(alpha=1e6)}],
        ),
    ],
    ids=[
        "PanoramaFeatures",
        "KalmanSmoother",
        "GroupLassoLocalizer",
        "WhiteningSVD",
        "GPFieldLocalizer",
        "BackwardElimination",
    ],
)
def test_set_params_after_fit_changes_nothing_until_refit(make, data, changes):
    model = make().fit(*data)
    method = "predict" if hasattr(model, "predict") else "transform"
    X = data[0]
    before = getattr(model, method)(X)
    extra = {}
    if isinstance(model, KalmanSmoother):
        extra = {
            "states": model.predict_states(X)[0],
            "runs": model.predict_runs(X),
        }
    if isinstance(model, PanoramaFeatures):
        extra = {"names": model.get_feature_names_out()}
    for change in changes:
        model.set_params(**change)
        np.testing.assert_array_equal(getattr(model, method)(X), before, str(change))
        if isinstance(model, KalmanSmoother):
            np.testing.assert_array_equal(model.predict_states(X)[0], extra["states"])
            np.testing.assert_array_equal(model.predict_runs(X), extra["runs"])
        if isinstance(model, PanoramaFeatures):
            np.testing.assert_array_equal(model.get_feature_names_out(), extra["names"])
        # the next fit reads the new value
        refit = clone(model).fit(*data)
        after = getattr(refit, method)(X)
        assert after.shape != before.shape or not np.array_equal(after, before), change
        model = make().fit(*data)


def test_panorama_width_follows_the_fit_not_set_params():
    X = _images()
    model = PanoramaFeatures(**_PANORAMA).fit(X)
    width = model.transform(X).shape[1]
    model.set_params(n_bins=5)
    assert model.transform(X).shape[1] == width == model.n_features_out_
    assert model.fit(X).transform(X).shape[1] == width - 156 + 5


def test_kalman_method_follows_the_fit():
    X, y = _track()
    rts = KalmanSmoother(**_KS).fit(X, y)
    smoothed = rts.predict(X)
    rts.set_params(method="ekf")
    np.testing.assert_array_equal(rts.predict(X), smoothed)
    filtered = KalmanSmoother(**_KS, method="ekf").fit(X, y).predict(X)
    np.testing.assert_allclose(rts.fit(X, y).predict(X), filtered, rtol=0, atol=0)
    assert not np.allclose(filtered, smoothed)


def test_gp_field_feature_subset_is_a_documented_prediction_option():
    """feature_subset chooses among fitted maps (no refit), checked at fit too."""
    Z, S = _field()
    model = GPFieldLocalizer(grid_resolution=7).fit(Z, S)
    only_first = GPFieldLocalizer(grid_resolution=7).fit(Z[:, :1], S)
    got = model.set_params(feature_subset=[0]).predict(Z)
    np.testing.assert_allclose(got, only_first.predict(Z[:, :1]), atol=1e-12)


# --------------------------------------------------------------------------- #
# Global state                                                                #
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    "kwargs",
    [
        {"random_state": 0},
        {"random_state": 0, "cv": 3},
        {"alpha": 0.1},  # no split: nothing random at all, even without a seed
        {"alpha": 0.1, "random_state": None},
    ],
)
def test_group_lasso_leaves_the_global_rng_alone(kwargs):
    X, Y = _regression()
    np.random.seed(1)  # noqa: NPY002 (the state under test)
    before = repr(np.random.get_state())  # noqa: NPY002
    model = GroupLassoLocalizer(alphas=10, **kwargs).fit(X, Y)
    model.predict(X)
    assert repr(np.random.get_state()) == before  # noqa: NPY002
    # and the fit is reproducible
    again = GroupLassoLocalizer(alphas=10, **kwargs).fit(X, Y)
    np.testing.assert_array_equal(again.coef_, model.coef_)


def test_kalman_smooth_block_from_threads_restores_the_blas_limits():
    """Four threads at once, entering and leaving the BLAS limit in any order."""
    rng = np.random.default_rng(0)
    args = (
        rng.normal(size=(6, 20, 3)),
        0.1 * np.eye(3),
        np.arange(20.0),
        np.zeros(3),
        0.01 * np.eye(3),
        np.zeros(3),
        np.eye(3),
    )
    reference = kalman_smooth_block(*args)
    before = _blas()
    for _ in range(3):
        barrier = threading.Barrier(4)
        results = []

        def work(barrier=barrier, results=results):
            barrier.wait()
            for _ in range(3):
                results.append(kalman_smooth_block(*args))

        threads = [threading.Thread(target=work) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert _blas() == before, "thread-pool limits were not restored"
    assert len(results) == 12
    for res in results:
        np.testing.assert_array_equal(res.smoothed_means, reference.smoothed_means)


def test_shared_blas_limit_holds_until_the_last_exit_and_survives_errors():
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas()
        outer = single_threaded_blas()
        outer.__enter__()
        with pytest.raises(RuntimeError), single_threaded_blas():
            raise RuntimeError("inside")
        assert _blas() != before  # the outer block still holds the limit
        outer.__exit__(None, None, None)
        assert _blas() == before


# --------------------------------------------------------------------------- #
# Work bounded by the data, or refused up front                               #
# --------------------------------------------------------------------------- #


def test_gp_field_on_few_samples_and_many_features_is_fast_and_per_feature():
    """5 positions, 10,000 features: the small GPs are evaluated in batches.

    Each feature's fit does not depend on the others: feature 7 of the big
    fit equals the fit of feature 7 alone.
    """
    rng = np.random.default_rng(0)
    S = rng.uniform(0, 10, (5, 2))
    Z = rng.normal(size=(5, 10_000))
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    assert model.hyperparameters_.shape == (10_000, 4)
    assert np.all(np.isfinite(model.predict(Z)))
    alone = GPFieldLocalizer(grid_resolution=5).fit(Z[:, [7]], S)
    np.testing.assert_allclose(
        model.hyperparameters_[7], alone.hyperparameters_[0], rtol=1e-9
    )
    np.testing.assert_allclose(
        model.log_marginal_likelihood_[7], alone.log_marginal_likelihood_[0]
    )


@pytest.mark.parametrize("n, d", [(2, 1), (5, 2), (16, 3)])
def test_batched_gp_evaluator_equals_the_per_feature_one(n, d):
    rng = np.random.default_rng(n)
    S = rng.uniform(0, 3, (n, d))
    k = 6
    Z = rng.normal(size=(k, n))
    theta = 0.5 * rng.normal(size=(k, d + 2))
    theta[:, 1] = np.maximum(theta[:, 1], -2.0)
    S_dup = np.vstack([S[:1], S[:1], S[2:]]) if n > 2 else S[[0, 0]]
    single, batched = _SEARDEvaluator(S, 1e-10), _BatchedSEARDEvaluator(S, 1e-10)
    lml, grad, hess = batched(theta, Z, lambda i, f, g: True)
    values = batched.value(theta, Z)
    for i in range(k):
        l1, g1, h1 = single(theta[i], Z[i], True)
        np.testing.assert_allclose(lml[i], l1, rtol=1e-10)
        np.testing.assert_allclose(values[i], single.value(theta[i], Z[i]), rtol=1e-10)
        np.testing.assert_allclose(grad[i], g1, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(hess[i], h1, rtol=1e-7, atol=1e-8)
    # the lazy predicate: Hessians only where asked, zero elsewhere
    _, _, lazy = batched(theta, Z, lambda i, f, g: i % 2 == 0)
    np.testing.assert_array_equal(lazy[1::2], 0.0)
    np.testing.assert_allclose(lazy[::2], hess[::2])
    # a covariance that is not positive definite (duplicate positions, no
    # noise) is infeasible for that problem alone
    bad = theta.copy()
    bad[0, 1] = -400.0
    # (a negative jitter makes the first problem's R indefinite)
    bad[1:, 1] = 2.0
    dup = _BatchedSEARDEvaluator(S_dup, -1.0)
    lml_dup, grad_dup, _ = dup(bad, Z, lambda i, f, g: True)
    assert lml_dup[0] == -np.inf and np.all(grad_dup[0] == 0)
    assert dup.value(bad, Z)[0] == -np.inf
    assert _SEARDEvaluator(S_dup, -1.0)(bad[0], Z[0], True)[0] == -np.inf
    assert np.all(np.isfinite(lml_dup[1:]))


def test_backward_elimination_refuses_a_quadratic_path_up_front():
    X = np.random.default_rng(0).normal(size=(5, 10_000))
    y = X[:, :2]
    match = r"n_features=10000.*n_features_to_select=None.*max_subsets=100,000"
    with pytest.raises(ValueError, match=match) as info:
        BackwardElimination(Ridge()).fit(X, y)
    assert "at least 9990" in str(info.value)
    # the bound is exact: 20 -> 15 features scores _n_subsets(20, 15) subsets
    X, Y = _regression(p=20)
    bound = _n_subsets(20, 15)
    assert bound == 20 + 19 + 18 + 17 + 16 + 1
    model = BackwardElimination(Ridge(), n_features_to_select=15, max_subsets=bound)
    assert model.fit(X, Y).n_features_ == 15
    with pytest.raises(ValueError, match="at least 15"):
        model.set_params(n_features_to_select=14).fit(X, Y)
    BackwardElimination(Ridge(), n_features_to_select=14, max_subsets=None).fit(X, Y)


# --------------------------------------------------------------------------- #
# The reported bad values                                                     #
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("value", [1e308, -1e308])
def test_backward_elimination_huge_entry_names_the_estimator_and_x(value):
    X, Y = _regression()
    X[3, 2] = value
    X_copy = X.copy()
    split = [(np.arange(30), np.arange(30, 40))]  # the huge row is trained on
    with pytest.raises(ValueError, match=r"Ridge failed.*X holds values up to 1e\+308"):
        BackwardElimination(Ridge(), cv=split).fit(X, Y)
    np.testing.assert_array_equal(X, X_copy)


_RAGGED = [[1.0], [1.0, 2.0]]


@pytest.mark.parametrize(
    "make, data, name",
    [
        (lambda v: KalmanSmoother(process_noise=v), "track", "process_noise"),
        (lambda v: KalmanSmoother(**_KS, initial_state=v), "track", "initial_state"),
        (
            lambda v: KalmanSmoother(**_KS, initial_covariance=v),
            "track",
            "initial_covariance",
        ),
        (lambda v: KalmanSmoother(**_KS, beacons=v), "track", "beacons"),
        (
            lambda v: GPFieldLocalizer(grid_resolution=5, signal_std_bounds=v),
            "field",
            "signal_std_bounds",
        ),
        (
            lambda v: GPFieldLocalizer(grid_resolution=5, noise_std_bounds=v),
            "field",
            "noise_std_bounds",
        ),
        (
            lambda v: GPFieldLocalizer(grid_resolution=5, length_scale_bounds=v),
            "field",
            "length_scale_bounds",
        ),
        (lambda v: GPFieldLocalizer(grid=v), "field", "grid"),
        (lambda v: GPFieldLocalizer(grid_resolution=v), "field", "grid_resolution"),
        (
            lambda v: GPFieldLocalizer(grid_resolution=5, feature_subset=v),
            "field",
            "feature_subset",
        ),
        (lambda v: GroupLassoLocalizer(alphas=v), "reg", "alphas"),
    ],
)
def test_ragged_array_parameters_name_the_parameter(make, data, name):
    data = {"track": _track(), "field": _field(), "reg": _regression()}[data]
    with pytest.raises((ValueError, TypeError), match=name):
        make(_RAGGED).fit(*data)


def _resampler(kind):
    def resample(weights):
        n = len(weights)
        if kind == "out_of_range":
            return np.arange(n) + 1
        if kind == "negative":
            return np.arange(n) - 1
        if kind == "float":
            return np.arange(n, dtype=float)
        if kind == "short":
            return np.arange(n - 1)
        return np.arange(n)

    return resample


@pytest.mark.parametrize(
    "kind, error",
    [
        ("out_of_range", ValueError),
        ("negative", ValueError),
        ("float", TypeError),
        ("short", ValueError),
    ],
)
def test_resampling_callable_output_is_checked(kind, error):
    X, y = _track(40)
    model = KalmanSmoother(**_KS, method="pf", n_particles=20, random_state=0)
    model.set_params(resampling=_resampler(kind)).fit(X, y)
    with pytest.raises(error, match="resampling=resample"):
        model.predict(X)


def test_resampling_callable_identity_keeps_the_particles():
    """Resampling by the identity: every particle kept, the estimate still finite."""
    X, y = _track(40)
    model = KalmanSmoother(
        **_KS, method="pf", n_particles=20, resampling=_resampler("identity")
    )
    assert np.all(np.isfinite(model.fit(X, y).predict(X)))


def test_gp_field_feature_subset_out_of_range_is_refused_in_fit(monkeypatch):
    from sklearn_predmodels.gaussian_process import _gp_field

    def no_search(*args, **kwargs):
        raise AssertionError("the hyperparameter search ran")

    monkeypatch.setattr(_gp_field, "fit_se_ard", no_search)
    Z, S = _field()
    with pytest.raises(ValueError, match=r"feature_subset .*from 0 to 99"):
        GPFieldLocalizer(feature_subset=[0, 99]).fit(Z, S)
    with pytest.raises(ValueError, match="feature_subset as a boolean mask needs 4"):
        GPFieldLocalizer(feature_subset=[True, False, True]).fit(Z, S)


def test_panorama_ring_outside_the_images_is_refused():
    images = np.random.default_rng(0).random((2, 100, 100))
    geometry = {"center": (500, 500), "inner_radius": 5, "outer_radius": 40}
    match = r"center=\(500, 500\).*outer_radius=40.*\(100, 100\)"
    with pytest.raises(ValueError, match=match):
        PanoramaFeatures(**geometry, panorama_shape=(16, 64)).fit(images)
    with pytest.raises(ValueError, match=match):
        unwrap_panorama(images, panorama_shape=(16, 64), **geometry)
    # a ring partly outside the image is fine: the features differ per image
    inside = {"center": (90, 50), "inner_radius": 5, "outer_radius": 40}
    model = PanoramaFeatures(**inside, panorama_shape=(16, 64), **_PANORAMA)
    out = model.fit(images).transform(images)
    assert not np.allclose(out[0], out[1])


# ---------------------------------------------------------------- displays


def test_gp_field_display_absurd_resolution_is_refused_before_allocating():
    pytest.importorskip("matplotlib")
    from sklearn_predmodels.plotting import GPFieldDisplay

    Z, S = _field()
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    with pytest.raises(
        MemoryBudgetError, match=r"grid_resolution=1000000.*memory_budget"
    ):
        GPFieldDisplay.from_estimator(model, grid_resolution=10**6)
    for bad, error in (
        (_RAGGED, TypeError),
        (True, TypeError),
        (2.5, TypeError),
        ((10, 1), ValueError),
        (np.nan, TypeError),
    ):
        with pytest.raises(error, match="resolution"):
            GPFieldDisplay.from_estimator(model, grid_resolution=bad)
    with pytest.raises(ValueError, match="bounds"):
        GPFieldDisplay.from_estimator(model, bounds=((-1e308, 0), (1e308, 1)))


@pytest.mark.parametrize(
    "P, match",
    [
        ([[1.0, 0.0], [0.0, -0.5]], r"covariances\[3\] is not positive semi-definite"),
        ([[1.0, 2.0], [2.0, 1.0]], r"covariances\[3\] is not positive semi-definite"),
        ([[1.0, 0.5], [0.0, 1.0]], r"covariances\[3\] is not symmetric"),
    ],
)
def test_trajectory_display_refuses_invalid_covariances(P, match):
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sklearn_predmodels.plotting import TrajectoryDisplay

    cov = np.tile(0.01 * np.eye(2), (6, 1, 1))
    cov[3] = P
    estimate = np.c_[np.arange(6.0), np.zeros(6)]
    with pytest.raises(ValueError, match=match):
        TrajectoryDisplay(estimate=estimate, covariances=cov).plot(ellipse_every=1)
    # zero covariances (one particle-filter run) are valid: points
    cov[:] = 0.0
    disp = TrajectoryDisplay(estimate=estimate, covariances=cov).plot(ellipse_every=1)
    assert [e.width for e in disp.ellipses_] == [0.0] * 6
    plt.close("all")


# --------------------------------------------------------------------------- #
# Numeric parameters: NaN, infinity, booleans, huge and denormal numbers      #
# --------------------------------------------------------------------------- #

_NUMERIC = [
    # (estimator factory, data, parameter)
    (lambda **k: GroupLassoLocalizer(alphas=5, **k), "reg", "alpha"),
    (lambda **k: GroupLassoLocalizer(**{"alphas": 5, **k}), "reg", "alphas"),
    (lambda **k: GroupLassoLocalizer(alphas=5, **k), "reg", "eps"),
    (lambda **k: GroupLassoLocalizer(alphas=5, **k), "reg", "threshold"),
    (lambda **k: GroupLassoLocalizer(alphas=5, **k), "reg", "max_iter"),
    (lambda **k: GroupLassoLocalizer(alphas=5, **k), "reg", "tol"),
    (lambda **k: GroupLassoLocalizer(alphas=5, **k), "reg", "validation_fraction"),
    (lambda **k: KalmanSmoother(**_KS, **k), "track", "wheelbase"),
    (lambda **k: KalmanSmoother(**{**_KS, **k}), "track", "observation_noise"),
    (lambda **k: KalmanSmoother(**_KS, method="pf", **k), "track", "n_particles"),
    (lambda **k: KalmanSmoother(**_KS, method="pf", **k), "track", "n_runs"),
    (
        lambda **k: GPFieldLocalizer(**{"grid_resolution": 5, **k}),
        "field",
        "grid_resolution",
    ),
    (
        lambda **k: GPFieldLocalizer(grid_resolution=5, **k),
        "field",
        "n_restarts_optimizer",
    ),
    (lambda **k: GPFieldLocalizer(grid_resolution=5, **k), "field", "max_iter"),
    (lambda **k: GPFieldLocalizer(grid_resolution=5, **k), "field", "tol"),
    (
        lambda **k: GPFieldLocalizer(grid_resolution=5, **k),
        "field",
        "subsample",
    ),
    (lambda **k: BackwardElimination(Ridge(), **k), "reg", "n_features_to_select"),
    (lambda **k: BackwardElimination(Ridge(), **k), "reg", "max_subsets"),
    (lambda **k: WhiteningSVD(**k), "reg1", "n_components"),
    (lambda **k: WhiteningSVD(**k), "reg1", "rtol"),
    (lambda **k: PanoramaFeatures(**{**_PANORAMA, **k}), "img", "n_bins"),
    (lambda **k: PanoramaFeatures(**{**_PANORAMA, **k}), "img", "n_fft"),
    (lambda **k: PanoramaFeatures(**{**_PANORAMA, **k}), "img", "sp_orientations"),
    (lambda **k: PanoramaFeatures(**{**_PANORAMA, **k}), "img", "batch_size"),
]


def _data(kind):
    return {
        "reg": _regression(),
        "reg1": (_regression()[0],),
        "track": _track(40),
        "field": _field(),
        "img": (_images(),),
    }[kind]


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, True, False])
@pytest.mark.parametrize(
    "make, data, name", _NUMERIC, ids=[f"{row[2]}" for row in _NUMERIC]
)
def test_non_finite_and_boolean_numbers_are_refused(make, data, name, value):
    with pytest.raises((ValueError, TypeError), match=rf"'{name}' parameter"):
        make(**{name: value}).fit(*_data(data))


@pytest.mark.parametrize(
    "make, name, match",
    [
        (lambda v: GPFieldLocalizer(grid_resolution=[True, 3]), "", "grid_resolution"),
        (lambda v: KalmanSmoother(process_noise=[True, 0.1]), "", "process_noise"),
        (
            lambda v: KalmanSmoother(**_KS, initial_state=[0, 0, True]),
            "",
            "initial_state",
        ),
        (
            lambda v: GPFieldLocalizer(grid_resolution=5, signal_std_bounds=(True, 2)),
            "",
            "signal_std_bounds",
        ),
        (lambda v: GroupLassoLocalizer(alphas=[True, 0.1]), "", "alphas"),
    ],
)
def test_booleans_inside_array_parameters_are_refused(make, name, match):
    data = _field() if "GP" in match or "grid" in match or "bounds" in match else None
    if match in ("process_noise", "initial_state"):
        data = _track(40)
    if match == "alphas":
        data = _regression()
    with pytest.raises((ValueError, TypeError), match=match):
        make(None).fit(*data)


def test_huge_and_denormal_group_lasso_penalties_give_the_limits():
    """alpha=1e308: every coefficient 0 (predict the mean); alpha=1e-320: least squares."""
    X, Y = _regression()
    zero = GroupLassoLocalizer(alpha=1e308).fit(X, Y)
    assert zero.n_selected_ == 0
    np.testing.assert_allclose(zero.predict(X), np.broadcast_to(Y.mean(0), Y.shape))
    tiny = GroupLassoLocalizer(alpha=1e-320, tol=1e-12, max_iter=10_000).fit(X, Y)
    lstsq = np.linalg.lstsq(np.c_[X, np.ones(len(X))], Y, rcond=None)[0]
    np.testing.assert_allclose(tiny.coef_, lstsq[:-1].T, rtol=1e-6, atol=1e-8)
    # a denormal eps: the path reaches down to it (and stays finite)
    path = GroupLassoLocalizer(alphas=5, eps=1e-320, random_state=0).fit(X, Y)
    assert path.alphas_[-1] / path.alphas_[0] == pytest.approx(1e-320, rel=1e-3)
    assert np.all(np.isfinite(path.coef_))


def test_huge_and_denormal_gp_bounds_give_a_fit_inside_them():
    Z, S = _field()
    wide = GPFieldLocalizer(
        grid_resolution=5,
        signal_std_bounds=(1e-320, 1e308),
        noise_std_bounds=(1e-320, 1e308),
        length_scale_bounds=(1e-320, 1e308),
    ).fit(Z, S)
    auto = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    # wider bounds: an optimum at least as good, finite
    assert np.all(wide.log_marginal_likelihood_ >= auto.log_marginal_likelihood_ - 1e-6)
    assert np.all(np.isfinite(wide.hyperparameters_))
    assert np.all(np.isfinite(wide.predict(Z)))
    tight = GPFieldLocalizer(grid_resolution=5, signal_std_bounds=(1e-320, 1e-300))
    tight.fit(Z, S)
    assert np.all(tight.hyperparameters_[:, 0] <= 1e-300 * (1 + 1e-9))
    assert np.all(np.isfinite(tight.predict(Z)))


# --------------------------------------------------------------------------- #
# Data values: huge numbers at prediction time, in the public functions        #
# --------------------------------------------------------------------------- #


def test_kalman_prediction_lengths_beyond_the_fitted_units_are_refused():
    X, y = _track(40)
    model = KalmanSmoother(**_KS).fit(X, y)
    for column, what in (
        (0, r"observations up to 1e\+308"),
        (2, r"steps u \* dt up to 5e\+307"),
    ):
        bad = X.copy()
        bad[5, column] = 1e308
        with pytest.raises(ValueError, match=rf"X holds {what}"):
            model.predict(bad)
    # huge initial_state in fit: the message names where the lengths come from
    with pytest.raises(
        ValueError, match=r"observation_noise.*largest in initial_state"
    ):
        KalmanSmoother(**_KS, initial_state=[1e308, 0, 0]).fit(X, y)


def test_kalman_run_rmse_and_particle_steps_validate_their_arguments():
    X, y = _track(40)
    model = KalmanSmoother(**_KS, method="pf", n_particles=20, random_state=0)
    model.fit(X, y)
    mean, std = model.run_rmse(X, y)
    assert np.isfinite(mean) and std == 0.0
    # huge true positions: the RMSE is computed without overflow
    big_mean, _ = model.run_rmse(X, y + 1e307)
    assert big_mean == pytest.approx(np.sqrt(2) * 1e307, rel=1e-6)
    for bad in (np.nan, np.inf):
        y_bad = y.copy()
        y_bad[3, 0] = bad
        with pytest.raises(ValueError, match="y must be finite"):
            model.run_rmse(X, y_bad)
    with pytest.raises(ValueError, match="y must be a rectangular"):
        model.run_rmse(X, _RAGGED)
    for steps, error in (
        ([np.nan], TypeError),
        ([True], TypeError),
        ([2.5], TypeError),
        (5, TypeError),
        ([_RAGGED], TypeError),
        ([10**6], ValueError),
    ):
        with pytest.raises(error, match="steps"):
            model.predict_particles(X, steps)


def test_gp_field_query_and_theta_magnitudes_are_checked():
    Z, S = _field()
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    bad = Z.copy()
    bad[2, 1] = 1e308
    for method in ("predict", "predict_log_likelihood"):
        with pytest.raises(
            ValueError, match=r"feature X\[:, 1\] has magnitude 1e\+308"
        ):
            getattr(model, method)(bad)
    with pytest.raises(ValueError, match=r"feature X\[:, 1\]"):
        model.bic(bad, S)
    theta = np.log(model.hyperparameters_)
    theta[0, 0] = 1e308
    with pytest.raises(ValueError, match="theta holds log hyperparameters"):
        model.log_marginal_likelihood(theta)
    with pytest.raises(ValueError, match="y contains NaN"):
        model.bic(Z, np.where(np.arange(S.size).reshape(S.shape) == 3, np.nan, S))
    # denormal queries and positions: correct, finite
    assert np.all(np.isfinite(model.predict(Z * 1e-320)))
    mean, var = model.predict_field(np.full((1, 2), 1e308))  # far away: the prior
    np.testing.assert_allclose(mean, 0.0, atol=1e-300)
    np.testing.assert_allclose(var[0], model.hyperparameters_[:, 0] ** 2)


def test_panorama_huge_float_pixels_are_refused_at_transform():
    X = _images()
    model = PanoramaFeatures(**_PANORAMA).fit(X)
    with pytest.raises(ValueError, match=r"X holds pixel values up to 1e\+308"):
        model.transform(X * 1e308)
    # histogram alone: no sum, the documented end bins
    hist = PanoramaFeatures(features=("hist",), n_bins=4).fit(X)
    np.testing.assert_allclose(hist.transform(X * 1e308)[:, -1], 1.0)
    # denormal pixels: every pixel in the first bin
    np.testing.assert_allclose(hist.transform(X * 1e-320)[:, 0], 1.0)


_T = np.arange(6.0)
_Y = np.random.default_rng(0).normal(size=(6, 3))
_EYE = np.eye(3)
_DIAG = {
    "y": _Y,
    "obs_var": 0.1,
    "times": _T,
    "growth_rate": 0.0,
    "process_var": 0.1,
    "initial_mean": 0.0,
    "initial_var": 1.0,
}
_BLOCK = {
    "y": _Y,
    "obs_cov": 0.1 * _EYE,
    "times": _T,
    "growth_rate": np.zeros(3),
    "process_cov": 0.1 * _EYE,
    "initial_mean": np.zeros(3),
    "initial_cov": _EYE,
}


def _with(base, name, value):
    arr = np.array(base[name], dtype=float)
    if arr.ndim == 0:
        return {**base, name: value}
    arr.flat[1] = value
    return {**base, name: arr}


@pytest.mark.parametrize(
    "function, base, name",
    [(kalman_smooth_diagonal, _DIAG, name) for name in _DIAG]
    + [(kalman_smooth_block, _BLOCK, name) for name in _BLOCK],
)
def test_linear_gaussian_arguments_ragged_strings_and_huge_values(function, base, name):
    for bad, error in ((_RAGGED, ValueError), ("a", ValueError), ([True], TypeError)):
        with pytest.raises(error, match=name):
            function(**{**base, name: bad})
    if name == "times":
        return
    limit_ok = 1e-320 if name != "y" else 1e100  # tiny variances, moderate data
    result = function(**_with(base, name, limit_ok))
    assert np.all(np.isfinite(result.smoothed_means))
    assert np.all(np.isfinite(result.log_likelihood))
    with pytest.raises(ValueError, match=rf"{name} holds .* up to 1e\+308"):
        function(**_with(base, name, 1e308))


def test_em_refuses_overflowing_rates_and_bad_options():
    times = np.array([0.0, 1e-320, 2.0, 3.0, 4.0, 5.0])
    with pytest.raises(ValueError, match="rates .* overflow.*times"):
        em_diagonal(_Y, 0.1, times, initial_mean=0.0, initial_var=1.0)
    with pytest.raises(ValueError, match="rates .* overflow.*times"):
        em_block(_Y, 0.1 * _EYE, times, initial_mean=np.zeros(3), initial_cov=_EYE)
    for kwargs, match in (
        ({"n_iter": True}, "n_iter"),
        ({"tol": np.inf}, "tol"),
        ({"tol": True}, "tol"),
        ({"min_process_var": np.inf}, "min_process_var"),
        ({"min_process_var": 1e308}, "min_process_var"),
    ):
        with pytest.raises(ValueError, match=match):
            em_diagonal(_Y, 0.1, _T, initial_mean=0.0, initial_var=1.0, **kwargs)


@pytest.mark.parametrize(
    "call, match",
    [
        (
            lambda: unwrap_panorama(_RAGGED, (5, 5), 1, 4),
            "images must be a rectangular",
        ),
        (lambda: wrap_panorama(_RAGGED, (5, 5), 1, 4, (10, 10)), "panoramas must be"),
        (lambda: estimate_mirror_geometry(_RAGGED), "images must be a rectangular"),
        (lambda: steerable_pyramid(_RAGGED), "image must be a rectangular"),
        (
            lambda: unwrap_panorama(
                np.zeros((10, 10)), (5, 5), 1, 4, interpolation=[1]
            ),
            "interpolation",
        ),
        (
            lambda: unwrap_panorama(np.zeros((10, 10)), (5, 5), np.nan, 4),
            "inner_radius",
        ),
        (
            lambda: unwrap_panorama(np.zeros((10, 10)), (5, 5), 1, np.inf),
            "outer_radius",
        ),
        (lambda: unwrap_panorama(np.zeros((10, 10)), (5, 5), True, 4), "inner_radius"),
        (
            lambda: estimate_mirror_geometry(
                np.random.default_rng(0).random((20, 20)), smooth=1e308
            ),
            "smooth=1e\\+308",
        ),
        (lambda: steerable_pyramid(np.full((8, 8), 1e308)), "image holds values"),
        (
            lambda: reconstruct_steerable_pyramid(
                {
                    "highpass": np.full((8, 8), np.nan),
                    "bands": [],
                    "lowpass": np.zeros((8, 8)),
                }
            ),
            "pyramid contains NaN",
        ),
        (
            lambda: reconstruct_steerable_pyramid(
                {"highpass": _RAGGED, "bands": [], "lowpass": np.zeros((8, 8))}
            ),
            "pyramid's",
        ),
    ],
)
def test_image_functions_bad_values_name_the_argument(call, match):
    with pytest.raises((ValueError, TypeError), match=match):
        call()


def test_image_functions_denormal_and_huge_but_summable_values():
    """Values that the transforms can sum: the results are exact."""
    rng = np.random.default_rng(0)
    img = rng.random((16, 16))
    for scale in (1e-300, 1e290):
        pyr = steerable_pyramid(img * scale, 2, 4)
        np.testing.assert_allclose(
            reconstruct_steerable_pyramid(pyr) / scale, img, atol=1e-9
        )
    pano = unwrap_panorama(img * 1e300, (7.5, 7.5), 1, 7, (4, 16))
    np.testing.assert_allclose(
        pano / 1e300, unwrap_panorama(img, (7.5, 7.5), 1, 7, (4, 16))
    )


# --------------------------------------------------------------------------- #
# Inputs are never modified                                                   #
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize(
    "make, data",
    [
        (
            lambda: GroupLassoLocalizer(alphas=np.array([1.0, 0.1]), random_state=0),
            "reg",
        ),
        (
            lambda: KalmanSmoother(
                process_noise=np.array([0.05, 0.02]),
                initial_state=np.zeros(3),
                initial_covariance=np.eye(3),
                beacons=None,
            ),
            "track",
        ),
        (
            lambda: GPFieldLocalizer(
                grid_resolution=np.array([4, 5]),
                feature_subset=np.array([1, 0]),
                noise_std_bounds=np.array([0.01, 1.0]),
            ),
            "field",
        ),
        (lambda: BackwardElimination(Ridge()), "reg"),
        (lambda: WhiteningSVD(), "reg1"),
        (lambda: PanoramaFeatures(**_PANORAMA), "img"),
    ],
)
def test_inputs_and_array_parameters_are_not_modified(make, data):
    data = _data(data)
    copies = [np.array(d, copy=True) for d in data]
    model = make()
    params = {
        k: np.array(v, copy=True)
        for k, v in model.get_params().items()
        if isinstance(v, np.ndarray)
    }
    model.fit(*data)
    out = (
        model.predict(data[0])
        if hasattr(model, "predict")
        else model.transform(data[0])
    )
    assert np.all(np.isfinite(out))
    for d, c in zip(data, copies):
        np.testing.assert_array_equal(d, c)
    for k, v in params.items():
        np.testing.assert_array_equal(model.get_params()[k], v)
