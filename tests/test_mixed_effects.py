"""MixedEffectsGrowth against statsmodels MixedLM and the published dietox figures."""

import os
import pickle

import numpy as np
import pytest
from _paths import shared_data

from sklearn_predmodels.linear_model import MixedEffectsGrowth
from sklearn_predmodels.linear_model._mixed_effects import (
    _fixed_design,
    _sufficient_statistics,
    profiled_deviance,
)

statsmodels = pytest.importorskip("statsmodels")
pd = pytest.importorskip("pandas")
smf = pytest.importorskip("statsmodels.formula.api")


@pytest.fixture(scope="module")
def dietox():
    path = os.path.join(
        os.path.dirname(statsmodels.__file__), "regression/tests/results/dietox.csv"
    )
    if not os.path.exists(path):
        pytest.skip("statsmodels' dietox.csv is missing")
    return pd.read_csv(path)


def _xy(frame):
    return frame[["Pig", "Time"]].to_numpy(float), frame["Weight"].to_numpy(float)


def _statsmodels_fit(frame, formula, re_formula, reml):
    model = smf.mixedlm(formula, frame, groups=frame["Pig"], re_formula=re_formula)
    return model.fit(reml=reml)


@pytest.mark.parametrize(
    "reml, published_llf, published_aic",
    [(False, -2125.9006, 4265.80), (True, -2131.2340, None)],
)
def test_dietox_intercept_slope_quadratic(dietox, reml, published_llf, published_aic):
    X, y = _xy(dietox)
    ours = MixedEffectsGrowth(reml=reml).fit(X, y)
    ref = _statsmodels_fit(dietox, "Weight ~ Time + I(Time**2)", "~Time", reml)
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3
    assert abs(ours.log_likelihood_ - published_llf) < 1e-3
    if published_aic is not None:
        assert abs(ours.aic_ - ref.aic) < 2e-3
        assert abs(ours.aic_ - published_aic) < 5e-3
    np.testing.assert_allclose(ours.fixed_effects_, ref.fe_params.values, rtol=1e-5)
    np.testing.assert_allclose(ours.random_effects_cov_, ref.cov_re.values, rtol=1e-3)
    np.testing.assert_allclose(ours.scale_, ref.scale, rtol=1e-4)
    # standard errors of the fixed effects
    np.testing.assert_allclose(
        np.sqrt(np.diag(ours.fixed_effects_cov_)), ref.bse_fe.values, rtol=1e-3
    )
    # BLUPs of every pig, in the order of ours.groups_
    blups = np.array([ref.random_effects[g].values for g in ours.groups_])
    np.testing.assert_allclose(ours.random_effects_, blups, rtol=1e-3, atol=1e-4)


def test_dietox_random_intercept_reml_published(dietox):
    X, y = _xy(dietox)
    ours = MixedEffectsGrowth(degree=1, random_effects="intercept", reml=True).fit(X, y)
    assert abs(ours.log_likelihood_ - (-2404.7753)) < 1e-3
    np.testing.assert_allclose(ours.fixed_effects_, [15.724, 6.943], atol=1e-3)
    assert abs(ours.random_effects_cov_[0, 0] - 40.394) < 2e-3
    assert abs(ours.scale_ - 11.3669) < 1e-3
    ref = _statsmodels_fit(dietox, "Weight ~ Time", None, True)
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3


def test_dietox_seed_model_and_covariate(dietox):
    """The seed's random effects on t and t^2 only, and a covariate column."""
    X, y = _xy(dietox)
    ours = MixedEffectsGrowth(random_effects="slope+quadratic").fit(X, y)
    ref = _statsmodels_fit(
        dietox, "Weight ~ Time + I(Time**2)", "0 + Time + I(Time**2)", False
    )
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3
    np.testing.assert_allclose(ours.fixed_effects_, ref.fe_params.values, rtol=1e-4)

    Xc = np.column_stack([X, dietox["Cu"].to_numpy(float)])
    ours = MixedEffectsGrowth().fit(Xc, y)
    ref = _statsmodels_fit(dietox, "Weight ~ Time + I(Time**2) + Cu", "~Time", False)
    assert abs(ours.log_likelihood_ - ref.llf) < 1e-3
    np.testing.assert_allclose(ours.fixed_effects_, ref.fe_params.values, rtol=1e-4)


def test_profiled_deviance_gradient():
    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(15), 6)
    t = rng.uniform(0, 2, size=90)
    y = 3 + rng.normal(size=15)[groups] + (1 + 0.3 * rng.normal(size=15)[groups]) * t
    y = y + 0.3 * rng.normal(size=90)
    Xf = _fixed_design(t, np.zeros((90, 0)), 2)
    stats = _sufficient_statistics(Xf, np.c_[y, 2 * y**2], groups, 15, (0, 1))
    theta = np.array([[1.2, 0.3, 0.8], [0.5, -0.2, 0.4]])
    for reml in (False, True):
        dev, grad, _ = profiled_deviance(theta, stats, reml=reml)
        numeric = np.zeros_like(theta)
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1e-6
            up = profiled_deviance(theta + e, stats, reml=reml, gradient=False)[0]
            down = profiled_deviance(theta - e, stats, reml=reml, gradient=False)[0]
            numeric[:, k] = (up - down) / 2e-6
        np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)


def test_multi_output_equals_separate_fits(dietox):
    X, y = _xy(dietox)
    rng = np.random.default_rng(1)
    Y = np.column_stack([y, 0.5 * y + rng.normal(size=len(y)), np.log(y)])
    joint = MixedEffectsGrowth().fit(X, Y)
    assert joint.fixed_effects_.shape == (3, 3)
    assert joint.random_effects_.shape == (3, len(joint.groups_), 2)
    assert joint.predict(X).shape == Y.shape
    for j in range(3):
        alone = MixedEffectsGrowth().fit(X, Y[:, j])
        assert abs(alone.log_likelihood_ - joint.log_likelihood_[j]) < 1e-6
        np.testing.assert_allclose(
            alone.fixed_effects_, joint.fixed_effects_[j], rtol=1e-6
        )
        np.testing.assert_allclose(
            alone.predict(X), joint.predict(X)[:, j], rtol=1e-5, atol=1e-6
        )


def test_predictions_seen_and_unseen_groups(dietox):
    X, y = _xy(dietox)
    model = MixedEffectsGrowth().fit(X, y)
    t = np.array([3.0, 3.0])
    pig = model.groups_[0]
    pred = model.predict(np.column_stack([[pig, -1.0], t]))
    a0, a1, a2 = model.fixed_effects_
    b0, b1 = model.random_effects_[0]
    assert pred[0] == pytest.approx(a0 + b0 + (a1 + b1) * 3 + a2 * 9)
    assert pred[1] == pytest.approx(a0 + a1 * 3 + a2 * 9)  # unseen: fixed effects
    fixed = model.predict(np.column_stack([[pig, pig], t]), random_effects=False)
    assert fixed == pytest.approx([pred[1], pred[1]])
    # the BLUPs improve the fit on the training data
    resid_blup = np.sqrt(np.mean((model.predict(X) - y) ** 2))
    resid_fixed = np.sqrt(np.mean((model.predict(X, random_effects=False) - y) ** 2))
    assert resid_blup < 0.5 * resid_fixed


def test_float_labels_and_invariances(dietox):
    X, y = _xy(dietox)
    base = MixedEffectsGrowth().fit(X, y)
    # relabel the pigs with arbitrary floats: identical fit
    labels, inverse = np.unique(X[:, 0], return_inverse=True)
    new = np.random.default_rng(0).uniform(-1e3, 1e3, size=len(labels))
    X2 = X.copy()
    X2[:, 0] = new[inverse]
    other = MixedEffectsGrowth().fit(X2, y)
    assert abs(other.log_likelihood_ - base.log_likelihood_) < 1e-8
    np.testing.assert_allclose(other.predict(X2), base.predict(X), rtol=1e-6)
    # rows shuffled: identical fit
    order = np.random.default_rng(1).permutation(len(y))
    shuffled = MixedEffectsGrowth().fit(X[order], y[order])
    np.testing.assert_allclose(shuffled.predict(X), base.predict(X), rtol=1e-6)
    # inputs untouched, pickle round trip
    X_copy, y_copy = X.copy(), y.copy()
    MixedEffectsGrowth().fit(X, y)
    np.testing.assert_array_equal(X, X_copy)
    np.testing.assert_array_equal(y, y_copy)
    restored = pickle.loads(pickle.dumps(base))
    np.testing.assert_array_equal(restored.predict(X), base.predict(X))


def test_bad_input():
    X = np.column_stack([np.repeat([0.0, 1.0, 2.0], 4), np.tile(np.arange(4.0), 3)])
    y = X[:, 1] ** 2 + np.arange(12) % 3
    with pytest.raises(ValueError, match=r"1 feature\(s\)"):
        MixedEffectsGrowth().fit(X[:, :1], y)
    with pytest.raises(ValueError, match="degree=1"):
        MixedEffectsGrowth(degree=1, random_effects="slope+quadratic").fit(X, y)
    with pytest.raises(ValueError, match="sample"):
        MixedEffectsGrowth().fit(X[:3], y[:3])
    X_flat = X.copy()
    X_flat[:, 1] = np.tile([0.0, 1.0], 6)
    with pytest.raises(ValueError, match="rank deficient"):
        MixedEffectsGrowth().fit(X_flat, y)
    with pytest.raises(ValueError, match="random_effects"):
        MixedEffectsGrowth(random_effects="bogus").fit(X, y)


def test_verbose_prints_progress(dietox, capsys):
    X, y = _xy(dietox)
    MixedEffectsGrowth(verbose=1).fit(X, y)
    assert "deviance" in capsys.readouterr().out


def test_chichester_quadratic_growth_reference():
    """REFERENCE.md: D = 38.65 + 1.955 t + 0.160 t^2 mm, residual SD about 3.2 mm."""
    from sklearn_predmodels.datasets import load_aneurysm_screening

    data = load_aneurysm_screening(shared_data("aaa", "msm_aneur"))
    model = MixedEffectsGrowth(random_effects="intercept+slope").fit(
        data.data, data.target
    )
    np.testing.assert_allclose(model.fixed_effects_, [38.65, 1.955, 0.160], atol=6e-3)
    assert abs(np.sqrt(model.scale_) - 3.2) < 0.1
    # per-patient linear slopes: median 1.91 mm/yr
    slopes = [
        np.polyfit(data.t[data.patient == p], data.diameter[data.patient == p], 1)[0]
        for p in np.unique(data.patient)
    ]
    assert abs(np.median(slopes) - 1.91) < 0.01


def test_forecast_equals_blup_of_fit(dietox):
    """With the whole history of a seen pig, forecast reproduces fit's BLUP."""
    X, y = _xy(dietox)
    model = MixedEffectsGrowth().fit(X, y)
    pig = model.groups_[3]
    rows = X[:, 0] == pig
    X_new = np.column_stack([[pig, pig, 1e6], [13.0, 14.0, 13.0]])
    np.testing.assert_allclose(
        model.forecast(X[rows], y[rows], X_new)[:2], model.predict(X_new)[:2], rtol=1e-6
    )
    # a group with no history gets the fixed effects
    assert model.forecast(X[rows], y[rows], X_new)[2] == pytest.approx(
        model.predict(X_new)[2]
    )
    # a pig left out of the fit: its first 6 weeks forecast week 12 better than
    # the population curve does
    held = model.groups_[10]
    rows = X[:, 0] == held
    others = MixedEffectsGrowth().fit(X[~rows], y[~rows])
    hist = rows & (X[:, 1] <= 6)
    last = rows & (X[:, 1] == 12)
    err_forecast = abs(others.forecast(X[hist], y[hist], X[last])[0] - y[last][0])
    err_fixed = abs(others.predict(X[last])[0] - y[last][0])
    assert err_forecast < err_fixed
    with pytest.raises(ValueError, match="target"):
        model.forecast(X[rows], np.c_[y[rows], y[rows]], X_new)


def test_forecast_history_length_mismatch_is_a_clear_error():
    X = np.column_stack([np.repeat([0.0, 1.0, 2.0], 4), np.tile(np.arange(4.0), 3)])
    y = X[:, 1] ** 2 + np.arange(12) % 3
    model = MixedEffectsGrowth().fit(X, y)
    with pytest.raises(ValueError, match="one row per row of X_history"):
        model.forecast(X[:5], y[:4], X[:2])


def test_single_group_reduces_to_ordinary_least_squares():
    rng = np.random.default_rng(0)
    t = np.tile(np.arange(6.0), 3)
    y = 40 + 2 * t + 0.1 * t**2 + rng.normal(0, 0.5, t.size)
    model = MixedEffectsGrowth().fit(np.column_stack([np.zeros(t.size), t]), y)
    # one group: its random effects are confounded with the fixed ones -> Sigma_b = 0
    assert np.abs(model.random_effects_cov_).max() < 1e-8
    np.testing.assert_allclose(
        model.fixed_effects_, np.polyfit(t, y, 2)[::-1], rtol=1e-6
    )
    resid = y - np.polyval(np.polyfit(t, y, 2), t)
    np.testing.assert_allclose(model.scale_, np.mean(resid**2), rtol=1e-6)
