"""make_mdc_windows and MDCForecaster (seed section 5.2, Fig. 5.2)."""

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
    model = MDCForecaster(Ridge(alpha=0.1), LinearRegression()).fit(X, y)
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
    scale_error = np.abs(model.predict_scale(X_new) - y_new.max(axis=1)).max()
    assert scale_error < 1e-8
    rmse = np.sqrt(np.mean((model.predict(X_new) - y_new) ** 2))
    assert rmse < 0.02 * y_new.max()


def test_default_estimators_and_gp_scale_model():
    pytest.importorskip("torch")
    from sklearn_predmodels.neural_network import DBNRegressor
    from sklearn_predmodels.neural_network._mdc_forecaster import (
        _default_shape_estimator,
    )

    default_shape = _default_shape_estimator()
    assert isinstance(default_shape, DBNRegressor)
    assert default_shape.hidden_layer_sizes == (400, 100)
    X, y = make_mdc_windows(_growing_cohort(6, 6))
    dbn = DBNRegressor((32,), max_epochs=200, learning_rate=0.01, n_threads=1)
    model = MDCForecaster(dbn).fit(X, y)
    assert isinstance(model.scale_estimator_, GaussianProcessRegressor)
    assert model.predict(X).shape == y.shape
    assert np.sqrt(np.mean((model.predict(X) - y) ** 2)) < 0.05 * y.max()


def test_warm_start_continues_the_shape_estimator():
    pytest.importorskip("torch")
    from sklearn_predmodels.neural_network import DBNRegressor

    X_art, y_art = make_mdc_windows(_growing_cohort(10, 6, seed=2))
    X_real, y_real = make_mdc_windows(_growing_cohort(2, 6, seed=3))
    dbn = DBNRegressor(
        (16,), max_epochs=10, warm_start=True, random_state=0, n_threads=1
    )
    model = MDCForecaster(dbn, LinearRegression(), warm_start=True).fit(X_art, y_art)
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
    with pytest.raises(ValueError, match="multiple of the curve length"):
        MDCForecaster(Ridge()).fit(np.ones((10, 7)), np.ones((10, 3)))
    with pytest.raises(ValueError, match="features"):
        model.predict(X[:, :2])
