"""KalmanSmoother and its pure functions: filterpy, exact Gaussian conditioning, synthetic tracks."""

import pickle

import numpy as np
import pytest
from _reference_filters import (
    ekf_filter,
    linear_measurement,
    make_step_function,
    transition_jacobian,
)
from filterpy.kalman import ExtendedKalmanFilter
from filterpy.monte_carlo import systematic_resample as filterpy_systematic_resample

from sklearn_predmodels.filtering import KalmanSmoother
from sklearn_predmodels.filtering._ekf import (
    position_measurement,
    range_measurement,
    rts_smooth,
    vehicle_ekf_filter,
)
from sklearn_predmodels.filtering._motion_models import (
    dead_reckoning,
    process_covariances,
    transition,
)
from sklearn_predmodels.filtering._particle_filter import (
    particle_filter,
    systematic_resample,
)
from sklearn_predmodels.linear_model import GroupLassoLocalizer


def _track(n=300, model="unicycle", wheelbase=2.0, seed=0, q=(0.05, 0.02), dt=0.5):
    """A noisy-kinematics trajectory and its controls (true states, controls)."""
    rng = np.random.default_rng(seed)
    u = 1.0 + 0.3 * np.sin(np.arange(n) / 25.0)
    eta = (
        0.25 * np.sin(np.arange(n) / 40.0)
        if model == "unicycle"
        else (0.2 * np.sin(np.arange(n) / 40.0))
    )
    C = np.c_[u, eta, np.full(n, dt)]
    Q = process_covariances(C, q)
    states = np.empty((n, 3))
    states[0] = [1.0, -2.0, 0.3]
    for i in range(1, n):
        states[i] = transition(states[i - 1], C[i], model, wheelbase)
        states[i] += rng.multivariate_normal(np.zeros(3), Q[i])
    return states, C


def _rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


# --------------------------------------------------------------------------- #
# Motion models                                                               #
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("model", ["unicycle", "bicycle"])
def test_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(1)
    x, c = rng.normal(size=3), np.r_[1.3, 0.2, 0.7]
    F = transition_jacobian(x, c)
    h = 1e-6
    num = np.column_stack(
        [
            (
                transition(x + h * e, c, model, 2.5)
                - transition(x - h * e, c, model, 2.5)
            )
            / (2 * h)
            for e in np.eye(3)
        ]
    )
    np.testing.assert_allclose(F, num, atol=1e-8)
    fx, F2 = make_step_function(np.tile(c, (2, 1)), model, 2.5)(x, 1)
    np.testing.assert_allclose(fx, transition(x, c, model, 2.5), atol=1e-14)
    np.testing.assert_allclose(F2, F, atol=1e-14)


def test_bicycle_equation_3_9():
    x, (u, eta, dt), L = np.array([0.0, 0.0, 0.5]), (2.0, 0.1, 0.25), 2.83
    expected = [
        dt * u * np.cos(0.5),
        dt * u * np.sin(0.5),
        0.5 + dt * np.tan(eta) / L * u,
    ]
    np.testing.assert_allclose(transition(x, [u, eta, dt], "bicycle", L), expected)


@pytest.mark.parametrize("model", ["unicycle", "bicycle"])
def test_dead_reckoning_equals_iterated_transition(model):
    _, C = _track(50, model)
    x0 = np.array([0.5, 1.0, -0.4])
    states = [x0]
    for i in range(1, 50):
        states.append(transition(states[-1], C[i], model, 2.0))
    np.testing.assert_allclose(dead_reckoning(x0, C, model, 2.0), states, atol=1e-12)


# --------------------------------------------------------------------------- #
# EKF against filterpy, step by step                                          #
# --------------------------------------------------------------------------- #


class _FilterpyEKF(ExtendedKalmanFilter):
    def __init__(self, model, wheelbase, dim_z):
        super().__init__(dim_x=3, dim_z=dim_z)
        self.model, self.wheelbase = model, wheelbase

    def predict_x(self, u=0):
        self.x = transition(self.x, u, self.model, self.wheelbase)


@pytest.mark.parametrize(
    "model, beacons",
    [
        ("unicycle", None),
        ("bicycle", None),
        ("unicycle", np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0], [30.0, 30.0]])),
    ],
)
def test_ekf_equals_filterpy_step_by_step(model, beacons):
    states, C = _track(200, model)
    rng = np.random.default_rng(3)
    sigma = 0.4
    if beacons is None:
        obs = states[:, :2] + sigma * rng.normal(size=(200, 2))
        measure = position_measurement()
    else:
        d = states[:, None, :2] - beacons
        obs = np.sqrt((d**2).sum(-1)) + sigma * rng.normal(size=(200, 4))
        obs[rng.random(obs.shape) < 0.3] = np.nan  # partial rows
        measure = range_measurement(beacons)
    obs[rng.random(200) < 0.4] = np.nan  # whole rows missing
    Q = process_covariances(C, (0.05, 0.02))
    m = obs.shape[1]
    R = sigma**2 * np.eye(m)
    x0, P0 = states[0] + [0.3, -0.2, 0.05], np.diag([0.5, 0.5, 0.02])
    ours = vehicle_ekf_filter(x0, P0, C, model, 2.0, obs, Q, R, beacons)
    generic = ekf_filter(x0, P0, make_step_function(C, model, 2.0), measure, obs, Q, R)
    for key in ("x_pred", "P_pred", "x_filt", "P_filt", "F", "log_likelihood"):
        np.testing.assert_allclose(ours[key], generic[key], rtol=0, atol=1e-12)

    fp = _FilterpyEKF(model, 2.0, m)
    fp.x, fp.P = x0.copy(), P0.copy()
    for i in range(200):
        if i > 0:
            fp.F = transition_jacobian(fp.x, C[i])
            fp.Q = Q[i]
            fp.predict(u=C[i])
        np.testing.assert_allclose(ours["x_pred"][i], fp.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ours["P_pred"][i], fp.P, rtol=0, atol=1e-9)
        idx = np.flatnonzero(np.isfinite(obs[i]))
        if len(idx) == 0:
            fp.update(None, None, None)
        else:
            fp.update(
                obs[i, idx],
                lambda x, idx=idx: measure(x, idx)[1],
                lambda x, idx=idx: measure(x, idx)[0],
                R=R[np.ix_(idx, idx)],
            )
        np.testing.assert_allclose(ours["x_filt"][i], fp.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ours["P_filt"][i], fp.P, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- #
# Linear-Gaussian model against exact conditioning of the stacked states      #
# --------------------------------------------------------------------------- #


def _exact_conditioning(m0, P0, A, b, Q, Cobs, R, z, rows_upto):
    """Posterior mean and covariance of all stacked states given the observations
    of rows ``< rows_upto`` (dense Gaussian algebra, no recursion)."""
    n, d = len(A), len(m0)
    mean = np.empty((n, d))
    mean[0] = m0
    for i in range(1, n):
        mean[i] = A[i] @ mean[i - 1] + b[i]
    # x = mean + T w,  w = (x0 - m0, w_1, ..., w_{n-1}),  T[i, j] = A_i ... A_{j+1}
    T = np.zeros((n * d, n * d))
    for j in range(n):
        block = np.eye(d)
        for i in range(j, n):
            if i > j:
                block = A[i] @ block
            T[i * d : (i + 1) * d, j * d : (j + 1) * d] = block
    W = np.zeros((n * d, n * d))
    W[:d, :d] = P0
    for i in range(1, n):
        W[i * d : (i + 1) * d, i * d : (i + 1) * d] = Q[i]
    Sigma = T @ W @ T.T
    H_rows, z_vals, r_idx = [], [], []
    for i in range(rows_upto):
        for k in np.flatnonzero(np.isfinite(z[i])):
            row = np.zeros(n * d)
            row[i * d : (i + 1) * d] = Cobs[k]
            H_rows.append(row)
            z_vals.append(z[i, k])
            r_idx.append(k)
    mu = mean.ravel()
    if not H_rows:
        return mean, Sigma
    H = np.array(H_rows)
    Rm = np.diag([R[k, k] for k in r_idx])
    S = H @ Sigma @ H.T + Rm
    K = np.linalg.solve(S, H @ Sigma).T
    post_mu = mu + K @ (np.array(z_vals) - H @ mu)
    post_S = Sigma - K @ H @ Sigma
    return post_mu.reshape(n, d), post_S


def test_linear_model_equals_exact_gaussian_conditioning():
    rng = np.random.default_rng(7)
    n, d = 25, 3
    A = np.array([np.eye(d) + 0.1 * rng.normal(size=(d, d)) for _ in range(n)])
    b = rng.normal(size=(n, d))
    Q = np.array([np.diag(rng.uniform(0.05, 0.3, d)) for _ in range(n)])
    Cobs = np.array([[1.0, 0.0, 0.0], [0.3, 1.0, -0.2]])
    R = np.diag([0.2, 0.5])
    z = rng.normal(size=(n, 2)) * 2.0
    z[rng.random(n) < 0.35] = np.nan  # missing rows
    z[3, 1] = np.nan  # and a partial one
    z[4, 0] = np.nan
    m0, P0 = rng.normal(size=d), np.diag([1.0, 2.0, 0.5])

    def step(x, i):
        return A[i] @ x + b[i], A[i]

    res = ekf_filter(m0, P0, step, linear_measurement(Cobs), z, Q, R)
    x_s, P_s = rts_smooth(res)
    post_mu, post_S = _exact_conditioning(m0, P0, A, b, Q, Cobs, R, z, n)
    np.testing.assert_allclose(x_s, post_mu, rtol=0, atol=1e-10)
    for i in range(n):
        np.testing.assert_allclose(
            P_s[i], post_S[i * d : (i + 1) * d, i * d : (i + 1) * d], rtol=0, atol=1e-10
        )
    for i in (0, 3, 4, 10, n - 1):  # filtering = conditioning on rows <= i
        mu_i, S_i = _exact_conditioning(m0, P0, A, b, Q, Cobs, R, z, i + 1)
        np.testing.assert_allclose(res["x_filt"][i], mu_i[i], rtol=0, atol=1e-10)
        np.testing.assert_allclose(
            res["P_filt"][i], S_i[i * d : (i + 1) * d, i * d : (i + 1) * d], atol=1e-10
        )
    # the log-likelihood is that of the observed values under the prior
    from scipy.stats import multivariate_normal

    prior_mu, prior_S = _exact_conditioning(m0, P0, A, b, Q, Cobs, R, z, 0)
    rows = [(i, k) for i in range(n) for k in np.flatnonzero(np.isfinite(z[i]))]
    H = np.zeros((len(rows), n * d))
    for r, (i, k) in enumerate(rows):
        H[r, i * d : (i + 1) * d] = Cobs[k]
    cov = H @ prior_S @ H.T + np.diag([R[k, k] for _, k in rows])
    expected = multivariate_normal(H @ prior_mu.ravel(), cov).logpdf(
        [z[i, k] for i, k in rows]
    )
    assert res["log_likelihood"] == pytest.approx(expected, abs=1e-9)


# --------------------------------------------------------------------------- #
# Particle filter                                                             #
# --------------------------------------------------------------------------- #


def test_systematic_resample_equals_filterpy():
    rng = np.random.default_rng(0)
    for n in (5, 50, 800):
        w = rng.random(n) ** 3
        w /= w.sum()
        # filterpy draws its offset from numpy's global state
        np.random.seed(n)  # noqa: NPY002
        expected = filterpy_systematic_resample(w)
        np.random.seed(n)  # noqa: NPY002
        offset = np.random.random()  # noqa: NPY002
        np.testing.assert_array_equal(
            systematic_resample(w[None], [offset])[0], expected
        )
    # many runs at once equal the runs one by one
    W = rng.random((7, 40))
    W /= W.sum(axis=1, keepdims=True)
    offsets = rng.random(7)
    batched = systematic_resample(W, offsets)
    for r in range(7):
        np.testing.assert_array_equal(
            batched[r], systematic_resample(W[r], offsets[r])[0]
        )


def test_particle_filter_tracks_and_is_seeded():
    states, C = _track(150)
    rng = np.random.default_rng(5)
    obs = states[:, :2] + 0.5 * rng.normal(size=(150, 2))
    obs[rng.random(150) < 0.5] = np.nan
    Q = process_covariances(C, (0.05, 0.02))
    args = (states[0], np.diag([0.25, 0.25, 0.01]), C, obs, Q, 0.25 * np.eye(2))
    est, snaps = particle_filter(
        *args, model="unicycle", n_particles=500, n_runs=4, rng=1, snapshot_steps=[50]
    )
    again, _ = particle_filter(
        *args, model="unicycle", n_particles=500, n_runs=4, rng=1
    )
    np.testing.assert_array_equal(est, again)
    assert est.shape == (4, 150, 3)
    particles, weights = snaps[50]
    assert particles.shape == (500, 3) and weights.sum() == pytest.approx(1.0)
    ekf = ekf_filter(
        args[0],
        args[1],
        make_step_function(C, "unicycle", 1.0),
        position_measurement(),
        obs,
        Q,
        args[5],
    )
    ekf_rmse = _rmse(ekf["x_filt"][:, :2], states[:, :2])
    for r in range(4):  # each run close to the EKF, well below the raw observations
        assert _rmse(est[r, :, :2], states[:, :2]) < 1.25 * ekf_rmse
    assert ekf_rmse < 0.6 * _rmse(
        obs[np.isfinite(obs[:, 0])], states[np.isfinite(obs[:, 0]), :2]
    )


# --------------------------------------------------------------------------- #
# The estimator                                                               #
# --------------------------------------------------------------------------- #


def _data(model="unicycle", n=300, seed=0, sigma=0.6, missing=0.3):
    states, C = _track(n, model, seed=seed)
    rng = np.random.default_rng(seed + 100)
    obs = states[:, :2] + sigma * rng.normal(size=(n, 2))
    obs[rng.random(n) < missing] = np.nan
    return np.c_[obs, C], states


@pytest.mark.parametrize("model", ["unicycle", "bicycle"])
def test_methods_ordering_on_synthetic_track(model):
    X, states = _data(model)
    truth = states[:, :2]
    common = dict(motion_model=model, wheelbase=2.0, random_state=0)
    fitted = KalmanSmoother(**common).fit(X, truth)  # ML process noise once
    rmse = {}
    for method in ("open_loop", "ekf", "rts", "pf"):
        est = KalmanSmoother(
            method=method,
            n_particles=400,
            process_noise=fitted.process_noise_,
            **common,
        ).fit(X, truth)
        rmse[method] = _rmse(est.predict(X), truth)
    observed = np.isfinite(X[:, 0])
    rmse["obs"] = _rmse(X[observed, :2], truth[observed])
    assert rmse["rts"] < rmse["ekf"] < 0.7 * rmse["obs"]
    assert rmse["pf"] < 0.7 * rmse["obs"]
    assert rmse["ekf"] < rmse["open_loop"]


def test_fit_estimates_noises():
    X, states = _data(n=600, sigma=0.6, missing=0.0)
    est = KalmanSmoother().fit(X, states[:, :2])
    # sigma_e is the per-axis RMS observation error (true 0.6)
    assert est.observation_noise_ == pytest.approx(0.6, rel=0.1)
    # maximum-likelihood process noise of the right order (true 0.05, 0.02)
    assert 0.01 < est.process_noise_[0] < 0.2
    assert 0.002 < est.process_noise_[1] < 0.1
    # without y, sigma_e is a maximum-likelihood estimate too
    blind = KalmanSmoother().fit(X)
    assert blind.observation_noise_ == pytest.approx(0.6, rel=0.15)
    assert blind.log_likelihood_ >= est.log_likelihood_ - 1e-6
    # the ML noise beats badly wrong noises on the likelihood
    for wrong in ([1.0, 0.5], [1e-3, 1e-4]):
        other = KalmanSmoother(process_noise=wrong).fit(X, states[:, :2])
        assert other.log_likelihood_ < est.log_likelihood_


def test_missing_rows_predict_only_and_covariance_grows():
    X, states = _data(missing=0.0)
    X[100:140, :2] = np.nan
    est = KalmanSmoother(method="ekf", process_noise=(0.05, 0.02)).fit(X, states[:, :2])
    _, P = est.predict_states(X)
    var = P[:, 0, 0] + P[:, 1, 1]
    assert np.all(np.diff(var[100:140]) > 0)  # uncertainty grows without observations
    assert (
        var[140] < var[139]
    )  # and drops at the next observation (dissertation Fig. 3.3)


def test_beacon_ranges():
    beacons = np.array([[-10.0, -10.0], [60.0, -10.0], [-10.0, 60.0], [60.0, 60.0]])
    states, C = _track(300)
    rng = np.random.default_rng(9)
    d = states[:, None, :2] - beacons
    ranges = np.sqrt((d**2).sum(-1)) + 0.3 * rng.normal(size=(300, 4))
    ranges[rng.random((300, 4)) < 0.5] = np.nan
    X = np.c_[ranges, C]
    ol = KalmanSmoother(method="open_loop", beacons=beacons).fit(X, states[:, :2])
    rts = KalmanSmoother(method="rts", beacons=beacons).fit(X, states[:, :2])
    assert ol.observation_noise_ == pytest.approx(0.3, rel=0.15)
    assert _rmse(rts.predict(X), states[:, :2]) < 0.5 * _rmse(
        ol.predict(X), states[:, :2]
    )
    assert _rmse(rts.predict(X), states[:, :2]) < 0.3


def _composed_data(n=400):
    """Features linear in the position (10 informative, 20 noise), half missing."""
    X, states = _data(n=n, missing=0.0)
    truth = states[:, :2]
    rng = np.random.default_rng(2)
    W = rng.normal(size=(2, 10))
    feats = (truth - truth.mean(0)) @ np.linalg.pinv(W).T
    F = np.c_[feats, rng.normal(size=(n, 20))] + 0.3 * rng.normal(size=(n, 30))
    F[rng.random(n) < 0.5] = np.nan  # missing images
    return np.c_[F, X[:, 2:]], truth, F


def test_composed_in_grid_search_with_time_ordered_splits():
    from sklearn.model_selection import GridSearchCV, TimeSeriesSplit

    Xc, truth, _ = _composed_data(300)
    model = KalmanSmoother(
        GroupLassoLocalizer(), process_noise=(0.05, 0.02), random_state=0
    )
    grid = {"method": ["ekf", "rts"], "estimator__alpha": [0.01, 0.3]}
    search = GridSearchCV(model, grid, cv=TimeSeriesSplit(3)).fit(Xc, truth)
    scores = search.cv_results_["mean_test_score"]
    assert np.all(np.isfinite(scores)) and len(scores) == 4
    # the lightly penalised localizer wins (the features are informative)
    assert search.best_params_["estimator__alpha"] == 0.01
    assert search.best_score_ > 0.9


def test_composed_with_group_lasso():
    """X = [features..., u, eta, dt]: the localizer's outputs are filtered."""
    Xc, truth, F = _composed_data()
    train, test = slice(0, 200), slice(200, 400)
    model = KalmanSmoother(
        GroupLassoLocalizer(alphas=20, random_state=0), method="ekf", random_state=0
    ).fit(Xc[train], truth[train])
    assert model.estimator_.n_selected_ < 30
    raw = model.estimator_.predict(F[test][np.isfinite(F[test]).all(1)])
    rows = np.isfinite(F[test]).all(1)
    raw_rmse = _rmse(raw, truth[test][rows])
    assert _rmse(model.predict(Xc[test]), truth[test]) < 0.8 * raw_rmse
    restored = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(restored.predict(Xc[test]), model.predict(Xc[test]))


def test_dataframe_named_controls_in_any_order():
    pd = pytest.importorskip("pandas")
    X, states = _data()
    df = pd.DataFrame(X, columns=["obs_x", "obs_y", "u", "eta", "dt"])
    shuffled = df[["dt", "obs_x", "u", "obs_y", "eta"]]
    a = KalmanSmoother(process_noise=(0.05, 0.02)).fit(df, states[:, :2])
    b = KalmanSmoother(process_noise=(0.05, 0.02)).fit(shuffled, states[:, :2])
    np.testing.assert_allclose(a.predict(df), b.predict(shuffled), atol=1e-12)


def test_pf_runs_reproducible_and_pickle():
    X, states = _data(n=120)
    est = KalmanSmoother(method="pf", n_particles=200, n_runs=5, random_state=3)
    est.fit(X, states[:, :2])
    runs = est.predict_runs(X)
    assert runs.shape == (5, 120, 2)
    np.testing.assert_allclose(est.predict(X), runs.mean(0))
    np.testing.assert_array_equal(
        pickle.loads(pickle.dumps(est)).predict(X), est.predict(X)
    )
    again = KalmanSmoother(method="pf", n_particles=200, n_runs=5, random_state=3)
    np.testing.assert_array_equal(again.fit(X, states[:, :2]).predict_runs(X), runs)
    snaps = est.predict_particles(X, [10])
    assert snaps[10][0].shape == (200, 3)


def test_input_not_modified_and_errors():
    X, states = _data(n=80)
    X_copy = X.copy()
    KalmanSmoother().fit(X, states[:, :2]).predict(X)
    np.testing.assert_array_equal(X, X_copy)
    with pytest.raises(ValueError, match="5 columns"):
        KalmanSmoother().fit(X[:, 1:], states[:, :2])
    with pytest.raises(ValueError, match=r"\(n_samples, 2\)"):
        KalmanSmoother().fit(X, states[:, 0])
    bad = X.copy()
    bad[3, -1] = -1.0
    with pytest.raises(ValueError, match="dt"):
        KalmanSmoother().fit(bad, states[:, :2])
    bad = X.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="control"):
        KalmanSmoother().fit(bad, states[:, :2])
    with pytest.raises(ValueError, match="needs y"):
        KalmanSmoother(GroupLassoLocalizer()).fit(np.c_[X[:, :2], X])
    no_obs = X.copy()
    no_obs[:, :2] = np.nan
    with pytest.raises(ValueError, match="none"):
        KalmanSmoother(initial_state=[0, 0, 0]).fit(no_obs)
    with pytest.raises(ValueError, match="process_noise"):
        KalmanSmoother(process_noise=(0.1, 0.1, 0.3)).fit(X, states[:, :2])
    with pytest.raises(ValueError, match="initial_state"):
        KalmanSmoother(initial_state=[1.0, 2.0]).fit(X, states[:, :2])
    # fit without y with given noises
    est = KalmanSmoother(observation_noise=0.6, process_noise=(0.05, 0.02)).fit(X)
    assert est.predict(X).shape == (80, 2)


def test_conformance_on_valid_sequences():
    """What the xfailed generic checks test, on data a sequence model accepts."""
    from sklearn.base import clone
    from sklearn.exceptions import NotFittedError

    X, states = _data(n=100)
    y = states[:, :2]
    est = KalmanSmoother(process_noise=(0.05, 0.02), method="rts")
    with pytest.raises(NotFittedError):
        est.predict(X)
    params = est.get_params()
    first = clone(est).fit(X, y).predict(X)
    fitted = est.fit(X, y)
    assert (
        fitted is est and est.get_params() == params
    )  # fit returns self, no overwrite
    np.testing.assert_array_equal(est.predict(X), first)  # idempotent refits
    assert est.n_features_in_ == 5
    with pytest.raises(ValueError, match="features"):
        est.predict(X[:, :4])
    # float32, integer-valued and read-only inputs
    np.testing.assert_allclose(est.predict(X.astype(np.float32)), first, atol=1e-3)
    ro = X.copy()
    ro.flags.writeable = False
    np.testing.assert_array_equal(clone(est).fit(ro, y).predict(ro), first)
    Xi = np.round(X * 4) / 4
    Xi[np.isnan(X)] = np.nan
    assert np.all(np.isfinite(clone(est).fit(Xi, y).predict(Xi)))
    # the estimator's __dict__ is unchanged by predict
    state = {k: v for k, v in est.__dict__.items() if not hasattr(v, "shape")}
    est.predict(X)
    assert state == {k: v for k, v in est.__dict__.items() if not hasattr(v, "shape")}


def test_noise_estimates_and_predictions_do_not_depend_on_position_units():
    """Metres vs micrometres (x 1e6) or kilometres: the same results.

    The maximum-likelihood search is bounded relative to the data's units, not
    in absolute log-noise units (where sigma_e in micrometres would stop at
    the bound exp(8) far below the true 6e5).
    """
    X, _ = _data(n=120)
    base = KalmanSmoother().fit(X)
    for s in (1e6, 1e-3):
        Xs = X.copy()
        Xs[:, :3] *= s  # positions and speed
        est = KalmanSmoother().fit(Xs)
        assert est.observation_noise_ / s == pytest.approx(
            base.observation_noise_, rel=1e-5
        )
        np.testing.assert_allclose(
            est.process_noise_ / [s, 1.0], base.process_noise_, rtol=1e-5
        )
        np.testing.assert_allclose(est.predict(Xs) / s, base.predict(X), atol=1e-5)


def test_layout_errors_name_the_column_and_row():
    pd = pytest.importorskip("pandas")
    X, states = _data(n=60)
    y = states[:, :2]
    est = KalmanSmoother(process_noise=(0.05, 0.02))
    bad = X.copy()
    bad[4, 4] = -0.5
    with pytest.raises(ValueError, match=r"dt .*last three columns.* -0.5 at row 4"):
        est.fit(bad, y)
    bad = X.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match="u is nan at row 7"):
        est.fit(bad, y)
    df = pd.DataFrame(bad, columns=["obs_x", "obs_y", "u", "eta", "dt"])
    with pytest.raises(ValueError, match="columns named u, eta, dt.*row 7"):
        est.fit(df[["dt", "u", "obs_x", "eta", "obs_y"]], y)
    with pytest.raises(ValueError, match=r"4 columns \[r_1, u, eta, dt\]"):
        KalmanSmoother(beacons=[[0.0, 0.0]], process_noise=(0.1, 0.1)).fit(X, y)
    no_obs = X.copy()
    no_obs[:, :2] = np.nan
    # a non-symmetric prior covariance is refused, not used as given
    with pytest.raises(ValueError, match="initial_covariance must be symmetric"):
        est.set_params(initial_covariance=[[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]).fit(X, y)
    with pytest.raises(ValueError, match="positive definite"):
        est.set_params(initial_covariance=[1.0, 1.0, 0.0]).fit(X, y)
    est.set_params(initial_covariance=None)
    with pytest.raises(ValueError, match="give observation_noise"):
        est.fit(no_obs, y)
    # with the noises given, a sequence without observations fits; predicting
    # it needs the start
    fitted = KalmanSmoother(process_noise=(0.05, 0.02), observation_noise=0.5)
    fitted.fit(no_obs, y)
    with pytest.raises(ValueError, match="give initial_state"):
        fitted.predict(no_obs)
    fitted.set_params(initial_state=[1.0, -2.0, 0.3], method="open_loop")
    fitted.fit(no_obs, y)  # the parameters take effect at the next fit
    np.testing.assert_allclose(fitted.predict(no_obs)[0], [1.0, -2.0])


def test_verbose_reports_maximum_likelihood_progress(caplog):
    """Progress lines go through the "sklearn_predmodels" logger, silent at 0."""
    import logging

    caplog.set_level(logging.INFO, logger="sklearn_predmodels")
    X, states = _data(n=80)
    KalmanSmoother().fit(X, states[:, :2])
    KalmanSmoother(method="pf", n_particles=50).fit(X, states[:, :2]).predict(X)
    assert caplog.records == []
    model = KalmanSmoother(verbose=1).fit(X, states[:, :2])
    out = [r.getMessage() for r in caplog.records]
    assert {r.name for r in caplog.records} == {"sklearn_predmodels"}
    assert (
        "[KalmanSmoother] maximum likelihood (true track): EKF pass 20, log-likelihood"
        in out[0]
    )
    assert out[-1].startswith(
        f"[KalmanSmoother] sigma_e={model.observation_noise_:.4g} "
    )
    caplog.clear()
    pf = KalmanSmoother(method="pf", n_particles=50, n_runs=3, verbose=1)
    pf.fit(X, states[:, :2])
    caplog.clear()
    pf.predict(X)
    out = [r.getMessage() for r in caplog.records]
    assert out[0] == (
        f"[KalmanSmoother] particle filter: 3 run(s) x 50 particles over {len(X)} "
        f"rows ({int(np.isfinite(X[:, 0]).sum())} observed), systematic resampling"
    )
    assert out[1].startswith("[KalmanSmoother] particle filter: done in ")


def test_run_rmse_is_mean_and_std_over_the_particle_filter_runs():
    """The dissertation's Table 3.1 reports the PF as (mu, sigma) of the RMSE over runs."""
    X, states = _data(n=200, missing=0.2)
    truth = states[:, :2]
    pf = KalmanSmoother(
        method="pf",
        n_particles=200,
        n_runs=4,
        process_noise=(0.05, 0.02),
        random_state=0,
    ).fit(X, truth)
    runs = pf.predict_runs(X)
    per_run = [_rmse(run, truth) for run in runs]
    mean, std = pf.run_rmse(X, truth)
    assert mean == pytest.approx(np.mean(per_run), rel=1e-12)
    assert std == pytest.approx(np.std(per_run), rel=1e-12)
    assert std > 0  # the runs differ
    ekf = KalmanSmoother(method="ekf", process_noise=(0.05, 0.02)).fit(X, truth)
    mean_ekf, std_ekf = ekf.run_rmse(X, truth)
    assert mean_ekf == pytest.approx(_rmse(ekf.predict(X), truth)) and std_ekf == 0.0
    with pytest.raises(ValueError, match="true planar positions"):
        pf.run_rmse(X, truth[:, :1])
