"""make_mdc_windows and MDCForecaster (seed section 5.2, Fig. 5.2)."""

import copy

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.linear_model import LinearRegression, Ridge

from sklearn_predmodels.datasets import make_mdc_windows
from sklearn_predmodels.neural_network import MDCForecaster

SITES = np.linspace(0.0, 1.0, 21)


def _growing_cohort(n_series=8, n_times=7, seed=0):
    """Curves f_t(s) = 2 + a_t g(s): a fixed bump whose height grows linearly."""
    rng = np.random.default_rng(seed)
    series = []
    for _ in range(n_series):
        centre, width = rng.uniform(0.3, 0.7), rng.uniform(0.08, 0.15)
        a0, rate = rng.uniform(1.0, 2.0), rng.uniform(0.1, 0.4)
        bump = np.exp(-((SITES - centre) ** 2) / (2 * width**2))
        series.append(np.array([2.0 + (a0 + rate * t) * bump for t in range(n_times)]))
    return np.array(series)


# ---------------------------------------------------------------- windows
def test_windows_stack_the_three_most_recent_curves():
    curves = _growing_cohort(3, 6)
    X, y, groups, times = make_mdc_windows(curves, return_groups=True)
    assert X.shape == (3 * 3, 3 * 21) and y.shape == (9, 21)
    assert groups.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert times.tolist() == [2, 3, 4] * 3
    for row, (g, t) in enumerate(zip(groups, times)):
        np.testing.assert_array_equal(X[row, :21], curves[g, t - 2])
        np.testing.assert_array_equal(X[row, 21:42], curves[g, t - 1])
        np.testing.assert_array_equal(X[row, 42:], curves[g, t])
        np.testing.assert_array_equal(y[row], curves[g, t + 1])


def test_windows_of_uneven_series_lags_and_horizon():
    a, b, c = np.ones((5, 4)), 2 * np.ones((3, 4)), 3 * np.ones((2, 4))
    X, y, groups, times = make_mdc_windows([a, b, c], n_lags=2, return_groups=True)
    assert X.shape == (3 + 1, 8) and groups.tolist() == [0, 0, 0, 1]
    ramp = np.arange(6.0)[:, None] * np.ones((1, 2))
    X, y = make_mdc_windows(ramp, n_lags=2, horizon=2)
    np.testing.assert_array_equal(X[:, ::2], [[0, 1], [1, 2], [2, 3]])
    np.testing.assert_array_equal(y[:, 0], [3, 4, 5])


def test_windows_reject_bad_input():
    with pytest.raises(ValueError, match="n_lags"):
        make_mdc_windows(np.ones((2, 5, 3)), n_lags=0)
    with pytest.raises(TypeError, match="horizon"):
        make_mdc_windows(np.ones((2, 5, 3)), horizon=1.5)
    with pytest.raises(ValueError, match="sites"):
        make_mdc_windows([np.ones((5, 3)), np.ones((5, 4))])
    with pytest.raises(ValueError, match="NaN"):
        make_mdc_windows(np.full((1, 5, 3), np.nan))
    with pytest.raises(ValueError, match="no window"):
        make_mdc_windows(np.ones((2, 3, 3)))
    with pytest.raises(ValueError, match="ndim"):
        make_mdc_windows(np.ones(4))


# ---------------------------------------------------------------- forecaster
def test_forecast_is_predicted_shape_times_predicted_scale():
    X, y = make_mdc_windows(_growing_cohort())
    X_copy = X.copy()
    model = MDCForecaster(Ridge(alpha=0.1), LinearRegression(), shape_target="curve")
    model.fit(X, y)
    np.testing.assert_array_equal(X, X_copy)
    assert model.n_lags_ == 3 and model.n_sites_ == 21
    # the same pipeline by hand (Fig. 5.2)
    blocks = X.reshape(len(X), 3, 21)
    u = blocks.max(axis=2)  # [max f_{t-2}, max f_{t-1}, max f_t]
    v = y.max(axis=1)
    shapes = (blocks / u[..., None]).reshape(len(X), -1)
    scale = LinearRegression().fit(u, v)
    shape = Ridge(alpha=0.1).fit(shapes, y / v[:, None])
    expected = shape.predict(shapes) * scale.predict(u)[:, None]
    np.testing.assert_allclose(model.predict(X), expected, rtol=1e-12)
    np.testing.assert_allclose(model.predict_scale(X), scale.predict(u), rtol=1e-12)
    np.testing.assert_allclose(
        model.shape_estimator_.coef_, shape.coef_, rtol=1e-10, atol=1e-12
    )


def test_linear_growth_is_forecast_exactly_on_unseen_patients():
    train = _growing_cohort(8, 7, seed=0)
    test = _growing_cohort(3, 6, seed=1)
    X, y = make_mdc_windows(train)
    X_new, y_new = make_mdc_windows(test)
    # scales grow linearly: v = 2 f_t - f_{t-1} is exact; shapes are a linear map
    model = MDCForecaster(Ridge(alpha=1e-8), LinearRegression()).fit(X, y)
    assert model.n_intervals_ == 0
    scale_error = np.abs(model.predict_scale(X_new) - y_new.max(axis=1)).max()
    assert scale_error < 1e-8
    rmse = np.sqrt(np.mean((model.predict(X_new) - y_new) ** 2))
    assert rmse < 0.02 * y_new.max()


def test_default_estimators_and_seed_gp_scale_model():
    pytest.importorskip("torch")
    from sklearn_predmodels.neural_network import DBNRegressor
    from sklearn_predmodels.neural_network._mdc_forecaster import (
        _default_shape_estimator,
        gp_scale_estimator,
    )
    from sklearn_predmodels.neural_network._mdc_scale import _LogGrowthRidge

    default_shape = _default_shape_estimator()
    assert isinstance(default_shape, DBNRegressor)
    assert default_shape.hidden_layer_sizes == (400, 100)
    X, y = make_mdc_windows(_growing_cohort(6, 6))
    dbn = DBNRegressor((32,), max_iter=200, learning_rate_init=0.01, n_jobs=1)
    model = MDCForecaster(dbn, gp_scale_estimator()).fit(X, y)
    assert isinstance(model.scale_estimator_, GaussianProcessRegressor)
    assert model.predict(X).shape == y.shape
    assert np.sqrt(np.mean((model.predict(X) - y) ** 2)) < 0.05 * y.max()
    default = MDCForecaster(Ridge(1e-3)).fit(X, y)
    assert isinstance(default.scale_estimator_, _LogGrowthRidge)


def test_warm_start_continues_the_shape_estimator():
    pytest.importorskip("torch")
    from sklearn_predmodels.neural_network import DBNRegressor

    X_art, y_art = make_mdc_windows(_growing_cohort(10, 6, seed=2))
    X_real, y_real = make_mdc_windows(_growing_cohort(2, 6, seed=3))
    dbn = DBNRegressor((16,), max_iter=10, warm_start=True, random_state=0, n_jobs=1)
    model = MDCForecaster(
        dbn, LinearRegression(), shape_blend=None, warm_start=True
    ).fit(X_art, y_art)
    first = model.shape_estimator_
    model.fit(X_real, y_real)
    assert model.shape_estimator_ is first and first.n_epochs_ == 20
    cold = MDCForecaster(dbn, LinearRegression()).fit(X_art, y_art)
    assert cold.shape_estimator_ is not first
    with pytest.raises(ValueError, match="sites"):
        model.fit(X_real, y_real[:, :7])


def test_single_point_curves_and_bad_shapes():
    rng = np.random.default_rng(0)
    X = rng.uniform(1, 2, size=(30, 3))
    y = X.mean(axis=1)
    model = MDCForecaster(Ridge(1e-6), LinearRegression()).fit(X, y)
    assert model.n_lags_ == 3 and model.n_sites_ == 1
    pred = model.predict(X)
    assert pred.shape == (30,)
    np.testing.assert_allclose(pred, y, atol=1e-4)
    with pytest.raises(ValueError, match="n_lags curves plus n_lags intervals"):
        MDCForecaster(Ridge()).fit(np.ones((10, 7)), np.ones((10, 3)))
    with pytest.raises(ValueError, match="multiple of the curve length"):
        MDCForecaster(Ridge(), n_intervals=2).fit(np.ones((10, 7)), np.ones((10, 3)))
    with pytest.raises(ValueError, match="features"):
        model.predict(X[:, :2])


# ------------------------------------------------------------ scan intervals
def _exponential_cohort(n_series=30, n_scans=7, noise=0.0, seed=0, rate_shift=0.0):
    """Bumps whose height grows exponentially in time, on irregular schedules.

    ``rate_shift`` is added to every series' growth rate (a population that
    grows faster than the one a model was fitted on).
    """
    from sklearn_predmodels.datasets import make_scan_schedules

    rng = np.random.default_rng(seed)
    times = make_scan_schedules(n_series, n_scans, random_state=rng)
    curves = []
    for t in times:
        centre, width = rng.uniform(0.3, 0.7), rng.uniform(0.08, 0.15)
        a0, rate = rng.uniform(1.0, 2.0), rng.uniform(0.05, 0.25) + rate_shift
        bump = np.exp(-((SITES - centre) ** 2) / (2 * width**2))
        height = a0 * np.exp(rate * t)
        c = 1.0 + height[:, None] * bump
        curves.append(c + noise * rng.standard_normal(c.shape))
    return np.array(curves), times


def _train_test_windows(n_train, n_test, noise):
    """Windows with intervals from two independent exponential cohorts."""
    train, t_train = _exponential_cohort(n_train, 7, noise=noise, seed=0)
    test, t_test = _exponential_cohort(n_test, 7, noise=noise, seed=1)
    X, y = make_mdc_windows(train, times=t_train)
    return (X, y) + make_mdc_windows(test, times=t_test)


def test_windows_carry_the_scan_intervals():
    curves, times = _exponential_cohort(3, 6)
    X, y, groups, t_index = make_mdc_windows(curves, times=times, return_groups=True)
    assert X.shape == (9, 3 * 21 + 3)
    for row, (g, t) in enumerate(zip(groups, t_index)):
        np.testing.assert_array_equal(X[row, 42:63], curves[g, t])
        expected = [
            times[g, t - 1] - times[g, t - 2],
            times[g, t] - times[g, t - 1],
            times[g, t + 1] - times[g, t],
        ]
        np.testing.assert_allclose(X[row, 63:], expected, rtol=1e-12)
    X2, _ = make_mdc_windows(list(curves), times=list(times), n_lags=2, horizon=2)
    np.testing.assert_allclose(
        X2[0, -2:], [times[0, 1] - times[0, 0], times[0, 3] - times[0, 1]]
    )
    with pytest.raises(ValueError, match="schedules"):
        make_mdc_windows(curves, times=times[:2])
    with pytest.raises(ValueError, match="one time per curve"):
        make_mdc_windows(curves, times=times[:, :4])
    with pytest.raises(ValueError, match="strictly increasing"):
        make_mdc_windows(curves, times=times[:, ::-1])
    with pytest.raises(ValueError, match="NaN"):
        make_mdc_windows(curves, times=np.full(times.shape, np.nan))


class _Spy(Ridge):
    """Ridge that records the width of what it was fitted on."""

    def fit(self, X, y):
        self.seen_width_ = np.shape(X)[1]
        return super().fit(X, y)


def test_intervals_reach_the_scale_and_the_shape_model():
    curves, times = _exponential_cohort(8, 6)
    X, y = make_mdc_windows(curves, times=times)
    model = MDCForecaster(_Spy(1e-3), _Spy(1e-3)).fit(X, y)
    assert model.n_intervals_ == 3 and model.n_lags_ == 3
    assert model.scale_estimator_.seen_width_ == 3 + 3
    assert model.shape_estimator_.seen_width_ == 3 * 21 + 3
    with pytest.raises(ValueError, match="positive"):
        model.predict(np.hstack([X[:, :-1], -np.ones((len(X), 1))]))


def test_time_aware_scale_model_forecasts_exponential_growth_exactly():
    train, t_train = _exponential_cohort(30, 7, seed=0)
    test, t_test = _exponential_cohort(10, 6, seed=1)
    X, y = make_mdc_windows(train, times=t_train)
    X_new, y_new = make_mdc_windows(test, times=t_test)
    v_new = y_new.max(axis=1)
    model = MDCForecaster(Ridge(1e-6)).fit(X, y)
    # the peak 1 + h(t) grows nearly exponentially: log(v / u_t) ~ rate * d_f
    error = np.abs(model.predict_scale(X_new) / v_new - 1).max()
    assert error < 0.01
    # without the intervals (the seed's set-up) the same model cannot know the gap
    blind = MDCForecaster(Ridge(1e-6)).fit(X[:, :-3], y)
    blind_error = np.abs(blind.predict_scale(X_new[:, :-3]) / v_new - 1).max()
    assert blind_error > 10 * error


def test_forecaster_is_scale_free():
    """Curves in other units (x 1e-6) give the same forecast in those units."""
    from sklearn_predmodels.neural_network import gp_scale_estimator

    curves, times = _exponential_cohort(12, 6, noise=0.01)
    X, y = make_mdc_windows(curves, times=times)
    small_X = np.hstack([X[:, :-3] * 1e-6, X[:, -3:]])
    for scale in (None, gp_scale_estimator()):
        big = MDCForecaster(Ridge(1e-3), scale).fit(X, y)
        small = MDCForecaster(Ridge(1e-3), scale).fit(small_X, y * 1e-6)
        np.testing.assert_allclose(
            small.predict(small_X) * 1e6, big.predict(X), rtol=1e-6
        )
        assert small.scale_unit_ == pytest.approx(big.scale_unit_ * 1e-6)


def test_predictive_std_is_calibrated_on_held_out_series():
    X, y, X_new, y_new = _train_test_windows(80, 40, noise=0.02)
    model = MDCForecaster(Ridge(1e-2)).fit(X, y)
    assert model.shape_std_.shape == (21,)
    mean, sd = model.predict(X_new, return_std=True)
    np.testing.assert_array_equal(mean, model.predict(X_new))
    coverage = np.mean(np.abs(mean - y_new) <= 1.645 * sd)
    assert 0.85 <= coverage <= 0.97
    v, v_sd = model.predict_scale(X_new, return_std=True)
    assert np.all(v_sd > 0) and np.mean(np.abs(v - y_new.max(1)) <= 1.645 * v_sd) > 0.8


def test_warm_scale_model_is_a_correction_of_the_previous_fit():
    art, t_art = _exponential_cohort(40, 7, seed=0)
    real, t_real = _exponential_cohort(2, 6, noise=0.02, seed=4)
    X_art, y_art = make_mdc_windows(art, times=t_art)
    X_real, y_real = make_mdc_windows(real, times=t_real)
    model = MDCForecaster(Ridge(1e-3), warm_start=True).fit(X_art, y_art)
    first = model.scale_estimator_
    coef = first.coef_.copy()
    model.fit(X_real, y_real)
    assert model.scale_estimator_ is first
    np.testing.assert_array_equal(model.scale_estimator_.coef_, coef)


def test_shrunk_rate_bias_is_the_marginal_likelihood_maximum():
    """Closed form against a numerical type-II maximum likelihood, dense algebra."""
    from scipy.optimize import minimize_scalar

    from sklearn_predmodels.neural_network import shrunk_rate_bias

    rng = np.random.default_rng(0)
    for true_delta in (0.0, 0.05, 0.2):
        d = rng.uniform(0.3, 3.0, 12)
        var = rng.uniform(0.5, 2.0, 12) * 1e-3
        e = true_delta * d + np.sqrt(var) * rng.standard_normal(12)

        def neg_log_marginal(log_tau2, e=e, d=d, var=var):
            C = np.diag(var) + np.exp(log_tau2) * np.outer(d, d)
            _, logdet = np.linalg.slogdet(C)
            return 0.5 * (logdet + e @ np.linalg.solve(C, e))

        delta, delta_var = shrunk_rate_bias(e, d, var)
        best = minimize_scalar(neg_log_marginal, bounds=(-30, 5), method="bounded")
        tau2 = np.exp(best.x)
        if delta == 0.0:  # the likelihood is maximal at (or very near) tau^2 = 0
            assert tau2 < 1e-9 or neg_log_marginal(-30) <= best.fun + 1e-9
            continue
        # posterior of delta given tau^2, by dense algebra
        post_var = 1.0 / (1.0 / tau2 + np.sum(d**2 / var))
        post_mean = post_var * np.sum(d * e / var)
        np.testing.assert_allclose(delta, post_mean, rtol=1e-4)
        np.testing.assert_allclose(delta_var, post_var, rtol=1e-4)
        gls = np.sum(d * e / var) / np.sum(d**2 / var)
        assert abs(delta) <= abs(gls)  # shrunk, never beyond least squares


def test_warm_fit_cannot_overshoot_and_corrects_a_clear_rate_bias():
    """A few windows within the noise leave the first stage; a clear bias moves it."""
    art, t_art = _exponential_cohort(60, 7, noise=0.01, seed=0)
    X_art, y_art = make_mdc_windows(art, times=t_art)
    first = MDCForecaster(Ridge(1e-2), shape_blend="ridge", warm_start=True)
    first.fit(X_art, y_art)
    # same population, 8 noisier windows: at most a small correction, and the
    # other windows of those series are forecast as well as by the first stage
    same, t_same = _exponential_cohort(4, 7, noise=0.05, seed=5)
    X_same, y_same = make_mdc_windows(same, times=t_same)
    warm = copy.deepcopy(first).fit(X_same[:8], y_same[:8])
    assert abs(warm.scale_estimator_.rate_bias_) < 0.03
    assert not warm.blend_reselected_

    def rmse(model, X, y):
        return np.sqrt(np.mean((model.predict(X) - y) ** 2))

    assert rmse(warm, X_same[8:], y_same[8:]) < 1.05 * rmse(
        first, X_same[8:], y_same[8:]
    )
    # a population whose next scans are exp(0.1 d_f) larger than its history
    # predicts (a log-growth bias of 0.1 per unit of time): the correction
    # recovers most of it
    other, t_other = _exponential_cohort(12, 6, noise=0.01, seed=6)
    X_fast, y_fast = make_mdc_windows(other, times=t_other)
    y_fast = y_fast * np.exp(0.1 * X_fast[:, -1:])
    half = len(X_fast) // 2
    warm = copy.deepcopy(first).fit(X_fast[:half], y_fast[:half])
    assert 0.05 < warm.scale_estimator_.rate_bias_ < 0.11
    X_held, y_held = X_fast[half:], y_fast[half:]
    assert rmse(warm, X_held, y_held) < 0.8 * rmse(first, X_held, y_held)


def test_weighted_conformal_factor_is_a_weighted_quantile():
    from sklearn_predmodels.neural_network._mdc_forecaster import (
        _Z90,
        weighted_conformal_factor,
    )

    rng = np.random.default_rng(0)
    a, b = rng.exponential(1.0, 100), rng.exponential(2.0, 50)
    # equal total weights: every point of b counts twice as much as one of a
    pooled = np.concatenate([a, b, b])
    expected = np.quantile(pooled, 0.9, method="inverted_cdf") / _Z90
    assert weighted_conformal_factor([a, b], [0.5, 0.5]) == pytest.approx(expected)
    alone = np.quantile(a, 0.9, method="inverted_cdf") / _Z90
    assert weighted_conformal_factor([a, b], [1.0, 0.0]) == pytest.approx(alone)


# ------------------------------------------------- the chapter's cohort (Table 5.4)
@pytest.fixture(scope="module")
def cohort():
    from sklearn_predmodels._demo import _ch5_dbn as ch5

    rng = np.random.default_rng(0)
    curves, times = ch5.make_cohort(rng)
    X_art, y_art, info = ch5.make_artificial_windows(2_000, rng, order=3)
    return ch5, curves, times, X_art, y_art, info


def test_surrogate_windows_are_on_irregular_schedules(cohort):
    ch5, curves, times, X_art, y_art, info = cohort
    assert X_art.shape == (2_000, 3 * 221 + 3) and y_art.shape == (2_000, 221)
    gaps = X_art[:, -3:]
    assert gaps.min() >= 0.1 and info["gap_range"][1] > 2.0
    # Chichester-like: a third or more of the gaps are near 2 years, some < 0.5
    assert np.mean(np.abs(gaps - 2.0) < 0.15) > 0.4 and np.mean(gaps < 0.5) > 0.05


def test_forecaster_beats_persistence_and_mixed_effects_per_patient(cohort):
    """Table 5.4's claim on a small setting: a ridge shape model, 2,000 windows."""
    ch5, curves, times, X_art, y_art, _ = cohort
    _, _, X_test, y_test = ch5.cohort_windows(curves, times)
    model = MDCForecaster(Ridge(1.0), shape_target="curve", shape_blend=None)
    model.fit(X_art, y_art)
    rmse = ch5.rmse_rows(model.predict(X_test), y_test)
    persistence = ch5.rmse_rows(X_test[:, 442:663], y_test)
    mixed = ch5.rmse_rows(ch5.mixed_effects_forecast(curves, "slope+quadratic"), y_test)
    assert rmse.mean() < 0.8 * persistence.mean()
    assert rmse.mean() < 0.9 * mixed.mean()
    assert np.sum(rmse < persistence) >= 4 and np.sum(rmse < mixed) >= 4
    # the 90% predictive interval on held-out simulated windows
    mean, sd = model.predict(X_art[-300:], return_std=True)
    coverage = np.mean(np.abs(mean - y_art[-300:]) <= 1.645 * sd)
    assert 0.8 <= coverage <= 0.98


@pytest.mark.slow
def test_dbn_demo_beats_the_baselines_with_calibrated_intervals(capsys):
    """The demo's forecaster (quick protocol) on cohort seed 0.

    The chapter's claims: the forecaster beats the last curve, the per-site
    linear extrapolation and both mixed-effects models on the mean and for at
    least 4 of the 6 patients; the warm stage is never worse than the first
    stage by more than rounding; the 90% interval covers 85-95% of the
    patients' sites and of never-fitted simulated windows' sites. The pooled
    interaction ridge is reported, not asserted (the user guide's table says
    which wins across cohort seeds).
    """
    pytest.importorskip("torch")
    from sklearn_predmodels._demo import _ch5_dbn as ch5

    results = ch5.run(quick=True)
    rmse = results["rmse"]
    ours = rmse["forecaster"]
    for name in (
        "last curve",
        "linear extrapolation",
        "mixed effects",
        "ME + intercept",
    ):
        assert ours.mean() < rmse[name].mean(), name
        assert np.sum(ours < rmse[name]) >= 4, name
    assert ours.mean() <= rmse["first stage"].mean() * (1 + 1e-6)
    assert 0.85 <= results["coverage"] <= 0.95
    assert 0.85 <= results["coverage_simulated"] <= 0.95
    out = capsys.readouterr().out
    assert "interaction ridge" in out and "cohort seed 0" in out and "5,000" in out


def test_residual_target_starts_from_the_last_curve():
    from sklearn.dummy import DummyRegressor

    curves, times = _exponential_cohort(10, 6)
    X, y = make_mdc_windows(curves, times=times)
    zero = DummyRegressor(strategy="constant", constant=np.zeros(21))
    model = MDCForecaster(zero, shape_target="residual", shape_blend=None).fit(X, y)
    last = X[:, 42:63]
    expected = last / last.max(axis=1, keepdims=True) * model.predict_scale(X)[:, None]
    np.testing.assert_allclose(model.predict(X), expected, rtol=1e-12)
    # a ridge on the change learns the growth of the shape too
    ridge = MDCForecaster(Ridge(1e-4), shape_target="residual", shape_blend=None)
    ridge.fit(X, y)
    assert np.sqrt(np.mean((ridge.predict(X) - y) ** 2)) < 0.5 * np.sqrt(
        np.mean((model.predict(X) - y) ** 2)
    )


# ------------------------------------------------- blend of a ridge and the network
def test_ridge_path_matches_sklearn_ridge():
    from sklearn_predmodels.neural_network._mdc_forecaster import (
        ridge_path_coef,
        ridge_path_factors,
        ridge_path_gcv,
    )

    rng = np.random.default_rng(0)
    Z, Y = rng.normal(size=(40, 7)) + 3.0, rng.normal(size=(40, 3))
    Z_copy = Z.copy()
    factors = ridge_path_factors(Z, Y)
    np.testing.assert_array_equal(Z, Z_copy)
    for alpha in (0.01, 1.0, 100.0):
        coef, intercept = ridge_path_coef(factors, alpha)
        ref = Ridge(alpha).fit(Z, Y)
        np.testing.assert_allclose(coef, ref.coef_.T, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(intercept, ref.intercept_, rtol=1e-8, atol=1e-12)
    # GCV = n RSS / (n - df - 1)^2, by brute force at one penalty
    coef, intercept = ridge_path_coef(factors, 1.0)
    rss = np.sum((Y - Z @ coef - intercept) ** 2)
    Zc = Z - Z.mean(0)
    df = np.trace(Zc @ np.linalg.solve(Zc.T @ Zc + np.eye(7), Zc.T))
    gcv = ridge_path_gcv(factors, Y, [1.0])[0]
    assert gcv == pytest.approx(40 * rss / (40 - df - 1) ** 2, rel=1e-10)


def test_one_standard_error_rule_and_conformal_factor():
    from sklearn_predmodels.neural_network._mdc_forecaster import (
        _Z90,
        conformal_factor,
        select_blend,
    )

    rng = np.random.default_rng(0)
    noise = rng.normal(0, 1.0, size=8)
    # weight 2 is best on average, weight 1 within one SE of it, weight 0 not
    errors = np.stack([10 + noise + d for d in (3.0, 0.05, 0.0, 1.0)])[None]
    assert select_blend(errors) == (0, 1)
    assert select_blend(np.stack([errors[0] + 5, errors[0]])) == (1, 1)
    # many windows: the SE vanishes and the best weight wins
    tight = np.stack([np.full(8, 10 + d) for d in (3.0, 0.05, 0.0, 1.0)])[None]
    assert select_blend(tight) == (0, 2)
    z = np.abs(rng.standard_normal(999)) * 2.0
    c = conformal_factor(z)
    assert np.mean(z <= c * _Z90) == pytest.approx(0.9, abs=1e-3)
    assert c == pytest.approx(2.0, rel=0.1)
    assert conformal_factor([]) == 1.0


def test_blend_falls_back_to_the_ridge_for_a_useless_network():
    from sklearn.dummy import DummyRegressor

    curves, times = _exponential_cohort(60, 7, noise=0.02, seed=0)
    X, y = make_mdc_windows(curves, times=times)
    useless = DummyRegressor(strategy="constant", constant=np.full(21, 0.5))
    model = MDCForecaster(useless, shape_blend="ridge").fit(X, y)
    assert model.blend_weight_ == 0.0
    assert model.blend_errors_.shape == (9, 11)
    # the forecast is then the ridge's shape (fitted on the 90% not held out)
    # times the predicted scale
    shape_in = model._inputs(X)[1]
    n_train = len(X) - int(0.1 * len(X))
    target = y / y.max(axis=1, keepdims=True)
    ridge = Ridge(model.blend_alpha_).fit(shape_in[:n_train], target[:n_train])
    expected = ridge.predict(shape_in) * model.predict_scale(X)[:, None]
    np.testing.assert_allclose(model.predict(X), expected, rtol=1e-8)
    # a good network gets weight: a Ridge "network" that equals the linear model
    same = MDCForecaster(Ridge(1e-3), shape_blend="ridge").fit(X, y)
    assert same.blend_weight_ >= 0.0 and np.isfinite(same.blend_errors_).all()
    with pytest.raises(ValueError, match="shape_blend"):
        MDCForecaster(Ridge(), shape_blend="mean").fit(X, y)


def test_blend_passes_the_estimator_checks():
    from sklearn.utils.estimator_checks import check_estimator

    check_estimator(MDCForecaster(Ridge(1e-3), shape_blend="ridge"))


def test_warm_blend_selects_on_the_new_windows_without_refitting():
    pickle = pytest.importorskip("pickle")
    art, t_art = _exponential_cohort(60, 7, noise=0.02, seed=0)
    real, t_real = _exponential_cohort(4, 6, noise=0.02, seed=4)
    X_art, y_art = make_mdc_windows(art, times=t_art)
    X_real, y_real = make_mdc_windows(real, times=t_real)
    model = MDCForecaster(Ridge(1e-2), shape_blend="ridge", warm_start=True)
    model.fit(X_art, y_art)
    net_coef = model.shape_estimator_.coef_.copy()
    ridge_coef = model.ridge_coef_.copy()
    model.fit(X_real, y_real)
    np.testing.assert_array_equal(model.shape_estimator_.coef_, net_coef)
    assert model.ridge_coef_.shape == ridge_coef.shape
    # the interval pools the first fit's held-out windows and the new ones:
    # held-out windows of the simulated population stay covered about 90%
    check, t_check = _exponential_cohort(30, 7, noise=0.02, seed=9)
    X_check, y_check = make_mdc_windows(check, times=t_check)
    mean, sd = model.predict(X_check, return_std=True)
    coverage = np.mean(np.abs(mean - y_check) <= 1.645 * sd)
    assert 0.85 <= coverage <= 0.95
    restored = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(restored.predict(X_real), model.predict(X_real))
    cold = MDCForecaster(Ridge(), shape_blend=None, warm_start=True).fit(X_art, y_art)
    cold.set_params(shape_blend="ridge")
    with pytest.raises(ValueError, match="same shape_blend"):
        cold.fit(X_real, y_real)


@pytest.fixture(scope="module")
def blend_first_stage():
    """A blended forecaster fitted on 3,000 surrogate windows (a 32-unit DBN)."""
    pytest.importorskip("torch")
    from sklearn_predmodels._demo import _ch5_dbn as ch5
    from sklearn_predmodels.neural_network import DBNRegressor

    rng = np.random.default_rng(0)
    ch5.make_cohort(rng)  # the demo's draws: cohort first, then the surrogate
    X_art, y_art, _ = ch5.make_artificial_windows(3_000, rng, order=3)
    dbn = DBNRegressor(
        (32,),
        max_iter=15,
        batch_size=32,
        learning_rate_init=3e-3,
        warm_start=True,
        random_state=0,
        n_jobs=1,
    )
    return MDCForecaster(dbn, shape_blend="ridge", warm_start=True).fit(X_art, y_art)


def test_blended_forecaster_beats_every_baseline_with_calibrated_intervals(
    blend_first_stage,
):
    """Table 5.4's claim, small setting, on two cohorts (noise seeds 0 and 1).

    Each cohort's 8 earlier windows choose the blend and re-scale the
    interval; the last scans are never used.
    """
    import copy

    from sklearn_predmodels._demo import _ch5_dbn as ch5

    epochs = blend_first_stage.shape_estimator_.n_epochs_
    for seed in (0, 1):
        curves, times = ch5.make_cohort(np.random.default_rng(seed))
        X_train, y_train, X_test, y_test = ch5.cohort_windows(curves, times)
        model = copy.deepcopy(blend_first_stage).fit(X_train, y_train)
        assert model.shape_estimator_.n_epochs_ == epochs  # selected, not refitted
        mean, sd = model.predict(X_test, return_std=True)
        rmse = ch5.rmse_rows(mean, y_test)
        baselines = {
            "persistence": X_test[:, 442:663],
            "seed ME": ch5.mixed_effects_forecast(curves, "slope+quadratic"),
            "ME + intercept": ch5.mixed_effects_forecast(curves, "intercept+slope"),
        }
        for name, pred in baselines.items():
            other = ch5.rmse_rows(pred, y_test)
            assert rmse.mean() < other.mean(), (seed, name)
            assert np.sum(rmse < other) >= 4, (seed, name)
        # a 32-unit network: the patients' sites are covered at least 85%
        # (the chapter's protocol asserts 85-95% in the demo's test)
        coverage = np.mean(np.abs(mean - y_test) <= 1.645 * sd)
        assert coverage >= 0.85, seed


def test_seed_design_fine_tunes_and_loses_to_the_blend(blend_first_stage):
    """The seed's second stage (the DBN fine-tuned on the 8 windows) stays available."""
    import copy

    from sklearn_predmodels._demo import _ch5_dbn as ch5

    curves, times = ch5.make_cohort(np.random.default_rng(0))
    X_train, y_train, X_test, y_test, groups = ch5.cohort_windows(
        curves, times, return_groups=True
    )
    assert np.unique(groups).tolist() == [0, 1, 2, 4] and len(X_train) == 8
    blend = copy.deepcopy(blend_first_stage).fit(X_train, y_train)
    seed = copy.deepcopy(blend_first_stage).set_params(shape_blend=None)
    seed.shape_estimator_.set_params(max_iter=20, batch_size=8)
    seed.fit(X_train, y_train)
    assert seed.shape_estimator_.n_epochs_ > blend.shape_estimator_.n_epochs_
    rmse = {
        name: ch5.rmse_rows(m.predict(X_test), y_test).mean()
        for name, m in (("blend", blend), ("seed", seed))
    }
    assert rmse["blend"] < rmse["seed"]
    # the same choice by leave-one-patient-out CV on the 8 windows alone
    cv = ch5.fine_tune_cv(blend_first_stage, X_train, y_train, groups, epochs=(0, 20))
    assert set(cv) == {"blend", 0, 20}
    assert cv["blend"] < cv[0] < cv[20]


def test_exceedance_probability_beats_the_last_maximum():
    """P(next maximum > threshold): Brier score far below the last value's 0/1 call."""
    X, y, X_test, y_test = _train_test_windows(200, 200, noise=0.05)
    model = MDCForecaster(Ridge(1e-2)).fit(X, y)
    threshold = float(np.median(y_test.max(axis=1)))
    proba = model.predict_exceedance(X_test, threshold)
    observed = (y_test.max(axis=1) > threshold).astype(float)
    last = (X_test[:, 42:63].max(axis=1) > threshold).astype(float)
    brier = np.mean((proba - observed) ** 2)
    assert brier < 0.25 * np.mean((last - observed) ** 2)
    assert brier < 0.1 * np.mean((observed.mean() - observed) ** 2)
    # probabilities are calibrated where they are confident
    sure = proba > 0.8
    assert sure.sum() > 50 and abs(observed[sure].mean() - proba[sure].mean()) < 0.05
    # monotone in the threshold, one threshold per row accepted
    higher = model.predict_exceedance(X_test, threshold + 0.5)
    assert np.all(higher <= proba + 1e-12)
    per_row = model.predict_exceedance(X_test, np.full(len(X_test), threshold))
    np.testing.assert_array_equal(per_row, proba)
    with pytest.raises(ValueError, match="threshold"):
        model.predict_exceedance(X_test, [1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        model.predict_exceedance(X_test, np.nan)
