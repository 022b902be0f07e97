"""GroupLassoLocalizer: sklearn's MultiTaskLasso, KKT conditions, alpha_max, validation path."""

import pickle

import numpy as np
import pytest
from sklearn.linear_model import MultiTaskLasso
from sklearn.model_selection import KFold

from sklearn_predmodels.linear_model import GroupLassoLocalizer
from sklearn_predmodels.linear_model._group_lasso import alpha_max


def _data(n=150, p=25, k=2, informative=5, seed=0, noise=0.3):
    rng = np.random.default_rng(seed)
    scale = rng.uniform(0.5, 20.0, p)
    X = rng.normal(size=(n, p)) * scale + rng.uniform(-5, 5, p)
    B = np.zeros((p, k))
    B[:informative] = rng.normal(size=(informative, k)) / scale[:informative, None]
    signal = X @ B
    Y = signal + noise * signal.std() * rng.normal(size=(n, k)) + [3.0, -7.0][:k]
    return X, Y


def _standardized(X, Y):
    return (X - X.mean(0)) / X.std(0), (Y - Y.mean(0)) / Y.std(0)


def test_fixed_alpha_equals_multitask_lasso():
    X, Y = _data()
    Xs, Ys = _standardized(X, Y)
    for alpha in (0.01, 0.1, 0.3):
        ours = GroupLassoLocalizer(alpha, tol=1e-10, max_iter=10000).fit(X, Y)
        ref = MultiTaskLasso(
            alpha=alpha, fit_intercept=False, tol=1e-10, max_iter=10000
        )
        ref.fit(Xs, Ys)
        np.testing.assert_allclose(ours.coef_std_, ref.coef_, atol=1e-6)
        # predictions in original units are the standardised ones mapped back
        expected = (Xs @ ref.coef_.T) * Y.std(0) + Y.mean(0)
        np.testing.assert_allclose(ours.predict(X), expected, atol=1e-6)


def test_kkt_conditions_at_the_solution():
    X, Y = _data(seed=1)
    Xs, Ys = _standardized(X, Y)
    alpha = 0.05
    model = GroupLassoLocalizer(alpha, tol=1e-12, max_iter=100000).fit(X, Y)
    W = model.coef_std_.T  # (p, k)
    g = Xs.T @ (Ys - Xs @ W) / len(X)
    norms = np.linalg.norm(W, axis=1)
    active = norms > 0
    assert 0 < active.sum() < len(W)
    assert np.all(np.linalg.norm(g[~active], axis=1) <= alpha + 1e-8)
    np.testing.assert_allclose(
        g[active], alpha * W[active] / norms[active, None], atol=1e-7
    )


def test_everything_zero_above_alpha_max():
    X, Y = _data(seed=2)
    Xs, Ys = _standardized(X, Y)
    amax = alpha_max(Xs, Ys)
    assert amax == pytest.approx(np.max(np.linalg.norm(Xs.T @ Ys, axis=1)) / len(X))
    for alpha in (amax, 1.5 * amax):
        model = GroupLassoLocalizer(alpha).fit(X, Y)
        assert np.all(model.coef_ == 0) and model.n_selected_ == 0
        np.testing.assert_allclose(model.predict(X), np.tile(Y.mean(0), (len(X), 1)))
    assert GroupLassoLocalizer(0.98 * amax).fit(X, Y).n_selected_ >= 1
    # the automatic path starts at alpha_max
    path = GroupLassoLocalizer(alphas=20, random_state=0).fit(X, Y)
    assert path.alphas_[0] == pytest.approx(amax)
    assert path.alphas_[-1] == pytest.approx(1e-3 * amax)
    assert np.all(path.coef_path_[0] == 0)


def test_validation_path_and_choice():
    X, Y = _data(n=300, seed=3)
    X, Y, X_val, Y_val = X[:150], Y[:150], X[150:], Y[150:]
    model = GroupLassoLocalizer(alphas=30).fit(X, Y, X_val=X_val, y_val=Y_val)
    assert model.validation_rmse_path_.shape == (30,)
    best = int(np.argmin(model.validation_rmse_path_))
    assert model.alpha_ == model.alphas_[best]
    # the path's validation RMSE is the position RMSE of the training-set fit
    check = GroupLassoLocalizer(model.alphas_[best], refit=False).fit(X, Y)
    rmse = np.sqrt(np.mean(np.sum((check.predict(X_val) - Y_val) ** 2, axis=1)))
    assert model.validation_rmse_ == pytest.approx(rmse, rel=1e-3)
    # it recovers the informative features (the first five), as a group
    assert model.support_[:5].all()
    assert model.n_selected_ < 25
    # refit=False keeps the training fit (the dissertation's procedure)
    training_fit = GroupLassoLocalizer(alphas=30, refit=False, random_state=0)
    assert training_fit.fit(X, Y).coef_path_.shape == (30, 2, 25)
    # a cv splitter averages over its folds
    cv = GroupLassoLocalizer(alphas=15, cv=KFold(3)).fit(X, Y)
    assert cv.validation_rmse_path_.shape == (15,)


def test_groups_select_both_coordinates_together():
    X, Y = _data(seed=5, informative=8)
    path = GroupLassoLocalizer(alphas=25, random_state=0).fit(X, Y).coef_path_
    zero = path == 0
    np.testing.assert_array_equal(zero[:, 0, :], zero[:, 1, :])


def test_support_selector_one_d_pickle_and_errors():
    X, Y = _data(seed=6)
    model = GroupLassoLocalizer(alphas=10, random_state=0).fit(X, Y)
    np.testing.assert_array_equal(
        model.get_support(indices=True), np.flatnonzero(model.support_)
    )
    restored = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(restored.predict(X), model.predict(X))
    one = GroupLassoLocalizer(alpha=0.05).fit(X, Y[:, 0])
    assert one.predict(X).shape == (len(X),)
    assert one.coef_.shape == (1, X.shape[1])
    X_copy = X.copy()
    GroupLassoLocalizer(alphas=5, random_state=0).fit(X, Y)
    np.testing.assert_array_equal(X, X_copy)
    with pytest.raises(ValueError, match="both X_val and y_val"):
        GroupLassoLocalizer().fit(X, Y, X_val=X)
    with pytest.raises(ValueError, match="alphas"):
        GroupLassoLocalizer(alphas=[0.1, -1.0]).fit(X, Y)
    with pytest.raises(ValueError, match="3 samples"):
        GroupLassoLocalizer().fit(X[:2], Y[:2])
    # a constant feature does not break standardisation
    Xc = X.copy()
    Xc[:, 3] = 7.0
    assert not GroupLassoLocalizer(alpha=0.05).fit(Xc, Y).support_[3]


def test_explicit_validation_set_is_checked():
    X, Y = _data(seed=7)
    X_val, Y_val = X[:20], Y[:20]
    # a y_val of the wrong length was reshaped into a "wrong number of targets"
    with pytest.raises(ValueError, match="X_val has 20 samples but y_val has 10"):
        GroupLassoLocalizer().fit(X, Y, X_val=X_val, y_val=Y_val[:10])
    # a NaN in y_val made every validation RMSE NaN and alpha_ = alphas[0]
    bad = Y_val.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="y_val contains NaN"):
        GroupLassoLocalizer().fit(X, Y, X_val=X_val, y_val=bad)
    # 1-D y with a 1-D y_val works and predicts 1-D
    one = GroupLassoLocalizer(alphas=5).fit(X, Y[:, 0], X_val=X_val, y_val=Y_val[:, 0])
    assert one.predict(X_val).shape == (20,)
    assert np.isfinite(one.validation_rmse_)


def test_automatic_grid_equals_multitask_lasso_cv():
    from sklearn.linear_model import MultiTaskLassoCV

    X, Y = _data(n=80, p=6, seed=8)
    Xs, Ys = _standardized(X, Y)
    ref = MultiTaskLassoCV(alphas=12, fit_intercept=False, cv=3).fit(Xs, Ys)
    ours = GroupLassoLocalizer(alphas=12, random_state=0).fit(X, Y)
    np.testing.assert_allclose(ours.alphas_, ref.alphas_, rtol=1e-12)


def test_features_in_tiny_units_are_not_constant():
    """Standardisation is unit-free: features x 1e-16 were all taken as constant."""
    X, Y = _data(seed=9)
    ref = GroupLassoLocalizer(alpha=0.05).fit(X, Y)
    for s in (1e-16, 1e-20, 1e12):
        tiny = GroupLassoLocalizer(alpha=0.05).fit(X * s, Y)
        np.testing.assert_array_equal(tiny.support_, ref.support_)
        np.testing.assert_allclose(tiny.predict(X * s), ref.predict(X), atol=1e-8)
    Xc = X * 1e-16
    Xc[:, 2] = 5e-16  # a truly constant column is still one
    model = GroupLassoLocalizer(alpha=0.05).fit(Xc, Y)
    assert not model.support_[2] and model.x_scale_[2] == 1.0
