"""BackwardElimination (dissertation eqs. (2.12)-(2.14)) against sklearn's SequentialFeatureSelector."""

import pickle

import numpy as np
import pytest
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.feature_selection import SequentialFeatureSelector
from sklearn.metrics import make_scorer
from sklearn.model_selection import KFold, PredefinedSplit
from sklearn.neighbors import KNeighborsRegressor
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from sklearn_predmodels.feature_selection import BackwardElimination
from sklearn_predmodels.gaussian_process import GPFieldLocalizer
from sklearn_predmodels.metrics import localization_rmse

RMSE_SCORER = make_scorer(localization_rmse, greater_is_better=False)


def _data(seed=0, n=90, n_noise=3):
    """Three informative fields, ``n_noise`` noise features, interleaved."""
    rng = np.random.default_rng(seed)
    S = rng.uniform(0, 3, size=(n, 2))
    informative = np.column_stack(
        [np.cos(S[:, 0]), np.cos(S[:, 1]), np.sin(S[:, 0] + 0.5 * S[:, 1])]
    )
    informative += 0.1 * rng.normal(size=informative.shape)
    noise = rng.normal(size=(n, n_noise))
    Z = np.empty((n, 3 + n_noise))
    Z[:, ::2][:, :3] = informative
    rest = [j for j in range(3 + n_noise) if j not in (0, 2, 4)]
    Z[:, rest] = noise
    return Z, S


def _split(n, n_val):
    fold = -np.ones(n, dtype=int)
    fold[n - n_val :] = 0
    return PredefinedSplit(fold)


def test_no_refit_path_selects_exactly_what_the_refit_path_selects():
    Z, S = _data()
    gp = GPFieldLocalizer(grid_resolution=13)
    split = _split(len(Z), 30)
    fast = BackwardElimination(gp, cv=split).fit(Z, S)
    slow = BackwardElimination(gp, cv=split, refit=True).fit(Z, S)
    assert fast.used_no_refit_ and not slow.used_no_refit_
    np.testing.assert_array_equal(fast.elimination_order_, slow.elimination_order_)
    np.testing.assert_array_equal(fast.support_, slow.support_)
    np.testing.assert_array_equal(fast.ranking_, slow.ranking_)
    np.testing.assert_allclose(fast.rmse_path_, slow.rmse_path_, rtol=1e-12)
    # and the path entries are the RMSE of refits on those subsets
    train, val = next(split.split(Z))
    for k in (2, 4):
        keep = np.setdiff1d(np.arange(Z.shape[1]), fast.elimination_order_[: 6 - k])
        model = GPFieldLocalizer(grid_resolution=13).fit(Z[train][:, keep], S[train])
        rmse = localization_rmse(S[val], model.predict(Z[val][:, keep]))
        assert fast.rmse_path_[k] == pytest.approx(rmse, rel=1e-12)
    median = np.median(S[val], axis=0)
    assert fast.rmse_path_[0] == pytest.approx(
        localization_rmse(S[val], np.tile(median, (30, 1)))
    )


@pytest.mark.parametrize(
    "estimator",
    [
        KNeighborsRegressor(n_neighbors=3),
        make_pipeline(StandardScaler(), KNeighborsRegressor(n_neighbors=5)),
    ],
    ids=["knn", "pipeline"],
)
def test_refit_path_equals_sequential_feature_selector(estimator):
    Z, S = _data(seed=1, n_noise=5)
    split = _split(len(Z), 30)
    for k in (1, 3, 6):
        ours = BackwardElimination(estimator, n_features_to_select=k, cv=split).fit(
            Z, S
        )
        sfs = SequentialFeatureSelector(
            estimator,
            n_features_to_select=k,
            direction="backward",
            cv=split,
            scoring=RMSE_SCORER,
        ).fit(Z, S)
        np.testing.assert_array_equal(ours.support_, sfs.support_)


def test_no_refit_gp_path_equals_sequential_feature_selector():
    Z, S = _data(seed=2)
    gp = GPFieldLocalizer(grid_resolution=11)
    split = _split(len(Z), 30)
    ours = BackwardElimination(gp, n_features_to_select=2, cv=split).fit(Z, S)
    assert ours.used_no_refit_
    sfs = SequentialFeatureSelector(
        gp, n_features_to_select=2, direction="backward", cv=split, scoring=RMSE_SCORER
    ).fit(Z, S)
    np.testing.assert_array_equal(ours.support_, sfs.support_)


def test_selection_keeps_informative_features_and_lowers_validation_rmse():
    Z, S = _data(seed=3, n=120)
    Z_val, S_val = _data(seed=4, n=40)
    sel = BackwardElimination(GPFieldLocalizer(grid_resolution=16)).fit(
        Z, S, X_val=Z_val, y_val=S_val
    )
    # the three informative fields survive, some noise features go
    assert sel.support_[[0, 2, 4]].all()
    assert sel.n_features_ < 6
    path = sel.rmse_path_
    assert path[sel.n_features_] == np.nanmin(path[1:])
    assert path[sel.n_features_] <= path[-1]
    # estimator_ is the learning-set model restricted to the selection: same as a refit
    refit = GPFieldLocalizer(grid_resolution=16).fit(Z[:, sel.support_], S)
    # (the same optimum up to the optimiser's tolerance)
    np.testing.assert_allclose(
        sel.estimator_.hyperparameters_, refit.hyperparameters_, rtol=1e-6
    )
    np.testing.assert_array_equal(
        sel.predict(Z_val), refit.predict(Z_val[:, sel.support_])
    )
    assert sel.score(Z_val, S_val) == pytest.approx(
        refit.score(Z_val[:, sel.support_], S_val)
    )
    assert sel.transform(Z_val).shape == (40, sel.n_features_)


def test_ranking_and_elimination_order():
    Z, S = _data(seed=5)
    sel = BackwardElimination(
        KNeighborsRegressor(3), n_features_to_select=2, random_state=0
    ).fit(Z, S)
    order = sel.elimination_order_
    assert order.size == 4
    assert np.all(sel.ranking_[sel.support_] == 1)
    # the last feature removed ranks 2, the first len(order) + 1
    assert sel.ranking_[order[-1]] == 2 and sel.ranking_[order[0]] == 5
    assert np.isnan(sel.rmse_path_[1])
    assert np.isfinite(sel.rmse_path_[2:]).all()


def test_float_n_features_to_select_and_cv_folds():
    Z, S = _data(seed=6)
    sel = BackwardElimination(
        KNeighborsRegressor(3), n_features_to_select=0.5, cv=KFold(3)
    ).fit(Z, S)
    assert sel.n_features_ == 3
    sfs = SequentialFeatureSelector(
        KNeighborsRegressor(3),
        n_features_to_select=3,
        direction="backward",
        cv=KFold(3),
        scoring=RMSE_SCORER,
    ).fit(Z, S)
    np.testing.assert_array_equal(sel.support_, sfs.support_)
    # cv folds in the no-refit path too
    gp = GPFieldLocalizer(grid_resolution=9)
    fast = BackwardElimination(gp, n_features_to_select=3, cv=KFold(3)).fit(Z, S)
    slow = BackwardElimination(gp, n_features_to_select=3, cv=KFold(3), refit=True).fit(
        Z, S
    )
    np.testing.assert_array_equal(fast.support_, slow.support_)
    np.testing.assert_allclose(fast.rmse_path_, slow.rmse_path_, rtol=1e-12)


def test_random_validation_split_is_reproducible_and_parallel_equal():
    Z, S = _data(seed=7)
    a = BackwardElimination(KNeighborsRegressor(3), random_state=0).fit(Z, S)
    b = BackwardElimination(KNeighborsRegressor(3), random_state=0, n_jobs=2).fit(Z, S)
    np.testing.assert_array_equal(a.support_, b.support_)
    np.testing.assert_array_equal(a.rmse_path_, b.rmse_path_)


def test_pipeline_last_step_and_pickle():
    Z, S = _data(seed=8)
    pipe = make_pipeline(
        StandardScaler(), BackwardElimination(GPFieldLocalizer(grid_resolution=9))
    ).fit(Z, S)
    pred = pipe.predict(Z)
    assert pred.shape == S.shape
    restored = pickle.loads(pickle.dumps(pipe))
    np.testing.assert_array_equal(restored.predict(Z), pred)


def test_verbose_progress(caplog):
    """One line per elimination step through the "sklearn_predmodels" logger."""
    import logging

    caplog.set_level(logging.INFO, logger="sklearn_predmodels")
    Z, S = _data(seed=9)
    BackwardElimination(GPFieldLocalizer(grid_resolution=7)).fit(Z, S)
    assert caplog.records == []
    sel = BackwardElimination(GPFieldLocalizer(grid_resolution=7), verbose=1)
    sel.fit(Z, S)
    lines = [
        r.getMessage()
        for r in caplog.records
        if r.getMessage().startswith("[BackwardElimination]")
    ]
    assert len(lines) == Z.shape[1] + 1
    assert lines[0].startswith("[BackwardElimination] fitting GPFieldLocalizer on 1")
    assert lines[1].startswith(f"[BackwardElimination] step 0: {Z.shape[1]} features")
    for step, line in enumerate(lines[2:], start=1):
        assert (
            f"step {step}: removed feature {sel.elimination_order_[step - 1]}," in line
        )
        size = Z.shape[1] - step
        assert f"validation RMSE {sel.rmse_path_[size]:.6g}" in line


def test_refit_path_reports_progress_within_a_step(caplog, monkeypatch):
    """The refits of one step emit time-throttled lines at verbose=1 (here every
    line is due), none at verbose=0."""
    import logging

    from sklearn.linear_model import Ridge

    from sklearn_predmodels.utils import _progress

    monkeypatch.setattr(_progress, "PROGRESS_INTERVAL", 0.0)
    caplog.set_level(logging.INFO, logger="sklearn_predmodels")
    Z, S = _data(seed=9)
    BackwardElimination(Ridge(), n_features_to_select=3).fit(Z, S)
    assert caplog.records == []
    BackwardElimination(Ridge(), n_features_to_select=3, verbose=1).fit(Z, S)
    lines = [r.getMessage() for r in caplog.records]
    m = Z.shape[1]
    assert f"[BackwardElimination] step 1: {m} of {m} candidate subsets refitted" in (
        " ".join(lines)
    )


class _TemplateLocalizer(RegressorMixin, BaseEstimator):
    """A minimal estimator with the no-refit protocol: per-feature squared
    distances to the features' means at the training positions."""

    def fit(self, X, y):
        self.grid_ = np.asarray(y, dtype=float).copy()
        self.templates_ = np.asarray(X, dtype=float).copy()  # (n_grid, m)
        self.n_features_in_ = self.templates_.shape[1]
        return self

    def feature_log_likelihoods(self, X, features):
        X = np.asarray(X, dtype=float)
        features = np.asarray(features)
        r = X[:, features].T[:, :, None] - self.templates_[:, features].T[:, None, :]
        return -0.5 * r**2

    def predict(self, X):
        terms = self.feature_log_likelihoods(X, np.arange(self.n_features_in_))
        return self.grid_[np.argmax(terms.sum(axis=0), axis=1)]

    def select_features(self, features):
        new = clone(self)
        new.grid_ = self.grid_.copy()
        new.templates_ = self.templates_[:, features].copy()
        new.n_features_in_ = len(features)
        return new


def test_any_estimator_with_the_protocol_is_eliminated_over_without_refits():
    """The no-refit path duck-types on feature_log_likelihoods and
    select_features, and selects what refitting every subset selects."""
    Z, S = _data(seed=5, n=80)
    split = _split(80, 20)
    fast = BackwardElimination(_TemplateLocalizer(), cv=split).fit(Z, S)
    slow = BackwardElimination(_TemplateLocalizer(), cv=split, refit=True).fit(Z, S)
    assert fast.used_no_refit_ and not slow.used_no_refit_
    np.testing.assert_array_equal(fast.support_, slow.support_)
    np.testing.assert_allclose(fast.rmse_path_, slow.rmse_path_, rtol=1e-12)
    explicit = BackwardElimination(_TemplateLocalizer(), refit=False)
    explicit.fit(Z[:60], S[:60], X_val=Z[60:], y_val=S[60:])
    assert explicit.estimator_.n_features_in_ == explicit.n_features_


def test_bad_input_messages():
    Z, S = _data()
    with pytest.raises(ValueError, match="both X_val and y_val"):
        BackwardElimination(KNeighborsRegressor(3)).fit(Z, S, X_val=Z)
    with pytest.raises(ValueError, match="exceeds"):
        BackwardElimination(KNeighborsRegressor(3), n_features_to_select=9).fit(Z, S)
    with pytest.raises(ValueError, match="refit=False"):
        BackwardElimination(KNeighborsRegressor(3), refit=False).fit(Z, S)
    with pytest.raises(ValueError, match="y_val must have shape"):
        BackwardElimination(KNeighborsRegressor(3)).fit(Z, S, X_val=Z[:5], y_val=S[:4])
    Z0, S0 = Z.copy(), S.copy()
    BackwardElimination(
        GPFieldLocalizer(grid_resolution=5), n_features_to_select=4
    ).fit(Z, S)
    np.testing.assert_array_equal(Z, Z0)
    np.testing.assert_array_equal(S, S0)


def test_ranking_is_contiguous_when_the_path_runs_past_the_selection():
    """RFE's convention: eliminated features rank 2, 3, ... (last removed first)."""
    Z, S = _data(seed=1)
    sel = BackwardElimination(GPFieldLocalizer(grid_resolution=9), cv=_split(90, 30))
    sel.fit(Z, S)
    m, k = Z.shape[1], sel.n_features_
    assert 1 < k < m  # the path went on below the selected size
    eliminated = sel.elimination_order_[: m - k]
    np.testing.assert_array_equal(sel.ranking_[eliminated], np.arange(m - k + 1, 1, -1))
    assert np.all(sel.ranking_[sel.support_] == 1)
    assert sorted(sel.ranking_) == [1] * k + list(range(2, m - k + 2))


def test_validation_set_and_wrapped_subset_checks():
    Z, S = _data(seed=1)
    gp = GPFieldLocalizer(grid_resolution=5)
    with pytest.raises(ValueError, match="y_val contains NaN"):
        BackwardElimination(gp).fit(Z, S, X_val=Z[:10], y_val=np.full((10, 2), np.nan))
    with pytest.raises(ValueError, match="feature_subset"):
        BackwardElimination(GPFieldLocalizer(feature_subset=[0, 1])).fit(Z, S)


def test_validation_set_with_nan_when_the_estimator_allows_it():
    """X_val is checked like X: NaN passes when the wrapped estimator accepts it."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    Z, S = _data(seed=2, n=60)
    Z[::7, 1] = np.nan
    hgb = HistGradientBoostingRegressor(max_iter=3, min_samples_leaf=5)
    sel = BackwardElimination(hgb, n_features_to_select=5).fit(
        Z[:40], S[:40, 0], X_val=Z[40:], y_val=S[40:, 0]
    )
    assert sel.n_features_ == 5
    assert sel.predict(Z).shape == (60,)


def test_predict_with_pandas_output_keeps_no_feature_name_warning():
    """``estimator_`` is fitted on an array: predict gives it the columns as one too."""
    import warnings

    pd = pytest.importorskip("pandas")
    Z, S = _data(seed=3, n=60)
    df = pd.DataFrame(Z, columns=[f"f{j}" for j in range(Z.shape[1])])
    sel = BackwardElimination(GPFieldLocalizer(grid_resolution=7), random_state=0)
    sel.fit(df, S).set_output(transform="pandas")
    assert list(sel.transform(df).columns) == list(sel.get_feature_names_out())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pred = sel.predict(df)
        score = sel.score(df, S)
    np.testing.assert_array_equal(pred, sel.estimator_.predict(Z[:, sel.support_]))
    assert score == pytest.approx(sel.estimator_.score(Z[:, sel.support_], S))


def test_pipeline_with_whitening_takes_the_refit_path():
    """Whitening mixes the columns: removing one changes every GP term, so no shortcut."""
    from sklearn_predmodels.decomposition import WhiteningSVD

    Z, S = _data(seed=4, n=60, n_noise=2)
    split = _split(60, 20)
    pipe = make_pipeline(WhiteningSVD(), GPFieldLocalizer(grid_resolution=7))
    sel = BackwardElimination(pipe, n_features_to_select=2, cv=split).fit(Z, S)
    assert not sel.used_no_refit_
    sfs = SequentialFeatureSelector(
        pipe,
        n_features_to_select=2,
        direction="backward",
        cv=split,
        scoring=RMSE_SCORER,
    ).fit(Z, S)
    np.testing.assert_array_equal(sel.support_, sfs.support_)
    with pytest.raises(ValueError, match="refit=False"):
        BackwardElimination(pipe, refit=False).fit(Z, S)
