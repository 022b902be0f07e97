"""Diagonal and block Kalman smoother + EM (dissertation Appendix A) against exact references."""

import numpy as np
import pytest

from sklearn_predmodels.filtering import (
    em_block,
    em_diagonal,
    kalman_smooth_block,
    kalman_smooth_diagonal,
)


def _joint_prior(times, a, q, m0, p0):
    """Dense prior of (f_0..f_{T-1}) for one site of f_t = f_{t-1} + D (a + w)."""
    deltas = np.diff(times)
    mean = m0 + np.concatenate([[0.0], np.cumsum(deltas)]) * a
    cum = np.concatenate([[0.0], np.cumsum(deltas**2 * q)])
    idx = np.arange(len(times))
    cov = p0 + cum[np.minimum.outer(idx, idx)]
    return mean, cov


def _condition(mean, cov, y, r):
    """Exact Gaussian conditioning of f on y = f + v (v ~ N(0, diag r)), NaN dropped."""
    obs = ~np.isnan(y)
    s = cov[np.ix_(obs, obs)] + np.diag(r[obs])
    k = cov[:, obs] @ np.linalg.inv(s)
    post_mean = mean + k @ (y[obs] - mean[obs])
    post_cov = cov - k @ cov[obs]
    e = y[obs] - mean[obs]
    _, logdet = np.linalg.slogdet(s)
    ll = -0.5 * (obs.sum() * np.log(2 * np.pi) + logdet + e @ np.linalg.solve(s, e))
    return post_mean, post_cov, ll


def _problem(rng, n_times=6, n_sites=5, missing=True):
    times = np.cumsum(rng.uniform(0.3, 2.0, n_times))
    y = rng.normal(size=(n_times, n_sites)) + np.outer(times, rng.normal(size=n_sites))
    if missing:
        y[2, 1] = np.nan
        y[0, 3] = np.nan
    r = rng.uniform(0.05, 0.5, size=(n_times, n_sites))
    a = rng.normal(size=n_sites)
    q = rng.uniform(0.01, 0.3, n_sites)
    m0 = rng.normal(size=n_sites)
    p0 = rng.uniform(0.5, 2.0, n_sites)
    return y, r, times, a, q, m0, p0


def test_diagonal_smoother_equals_exact_conditioning_per_site():
    rng = np.random.default_rng(0)
    y, r, times, a, q, m0, p0 = _problem(rng)
    res = kalman_smooth_diagonal(y, r, times, a, q, m0, p0)
    for i in range(y.shape[1]):
        mean, cov = _joint_prior(times, a[i], q[i], m0[i], p0[i])
        pm, pc, ll = _condition(mean, cov, y[:, i], r[:, i])
        np.testing.assert_allclose(res.smoothed_means[:, i], pm, rtol=0, atol=1e-11)
        np.testing.assert_allclose(res.smoothed_vars[:, i], np.diag(pc), atol=1e-11)
        np.testing.assert_allclose(
            res.pairwise_covs[1:, i], np.diag(pc, k=-1), rtol=0, atol=1e-11
        )
        np.testing.assert_allclose(res.log_likelihood[i], ll, rtol=1e-12)
    # the last filtered state is the last smoothed one
    np.testing.assert_array_equal(res.filtered_means[-1], res.smoothed_means[-1])


def test_block_smoother_equals_exact_conditioning():
    rng = np.random.default_rng(1)
    n_times, m = 5, 3
    times = np.cumsum(rng.uniform(0.5, 1.5, n_times))
    deltas = np.diff(times)
    g = rng.normal(size=(m, m))
    q = g @ g.T / m + 0.1 * np.eye(m)
    g0 = rng.normal(size=(m, m))
    p0 = g0 @ g0.T + np.eye(m)
    a, m0 = rng.normal(size=m), rng.normal(size=m)
    rs = []
    for _ in range(n_times):
        h = rng.normal(size=(m, m))
        rs.append(0.1 * h @ h.T + 0.2 * np.eye(m))
    rs = np.array(rs)
    y = rng.normal(size=(n_times, m))
    y[3] = np.nan  # a whole missing scan
    # dense joint over stacked states
    mean = np.concatenate([m0 + (times[t] - times[0]) * a for t in range(n_times)])
    cov = np.zeros((n_times * m, n_times * m))
    cum = [np.zeros((m, m))]
    for d in deltas:
        cum.append(cum[-1] + d**2 * q)
    for s in range(n_times):
        for t in range(n_times):
            cov[s * m : (s + 1) * m, t * m : (t + 1) * m] = p0 + cum[min(s, t)]
    obs = ~np.isnan(y.ravel())
    rfull = np.zeros_like(cov)
    for t in range(n_times):
        rfull[t * m : (t + 1) * m, t * m : (t + 1) * m] = rs[t]
    s_mat = cov[np.ix_(obs, obs)] + rfull[np.ix_(obs, obs)]
    k = cov[:, obs] @ np.linalg.inv(s_mat)
    pm = mean + k @ (y.ravel()[obs] - mean[obs])
    pc = cov - k @ cov[obs]
    e = y.ravel()[obs] - mean[obs]
    ll = -0.5 * (
        obs.sum() * np.log(2 * np.pi)
        + np.linalg.slogdet(s_mat)[1]
        + e @ np.linalg.solve(s_mat, e)
    )

    res = kalman_smooth_block(y, rs[None], times, a, q, m0, p0)
    np.testing.assert_allclose(res.smoothed_means[0].ravel(), pm, atol=1e-10)
    for t in range(n_times):
        blk = pc[t * m : (t + 1) * m, t * m : (t + 1) * m]
        np.testing.assert_allclose(res.smoothed_covs[0, t], blk, atol=1e-10)
        if t:
            lag = pc[t * m : (t + 1) * m, (t - 1) * m : t * m]
            np.testing.assert_allclose(res.pairwise_covs[0, t], lag, atol=1e-10)
    np.testing.assert_allclose(res.log_likelihood[0], ll, rtol=1e-11)


def test_block_with_diagonal_covariances_equals_diagonal_smoother():
    rng = np.random.default_rng(2)
    y, r, times, a, q, m0, p0 = _problem(rng, missing=False)
    diag = kalman_smooth_diagonal(y, r, times, a, q, m0, p0)
    blk = kalman_smooth_block(y, r[None], times, a, np.diag(q), m0, np.diag(p0))
    np.testing.assert_allclose(blk.smoothed_means[0], diag.smoothed_means, atol=1e-12)
    np.testing.assert_allclose(
        np.diagonal(blk.smoothed_covs[0], axis1=-2, axis2=-1),
        diag.smoothed_vars,
        atol=1e-12,
    )
    np.testing.assert_allclose(blk.log_likelihood[0], diag.log_likelihood.sum())


def test_one_em_iteration_equals_pykalman():
    """The E-step equals pykalman's; one M-step in pykalman's order (the process
    variance at the old growth rate, a reference in the tests) equals its ``em``;
    the library's joint M-step has the same growth rate and the variance at it."""
    pykalman = pytest.importorskip("pykalman")
    from _reference_filters import m_step_old_rate_first

    rng = np.random.default_rng(3)
    n_times, n_sites = 8, 4
    times = np.arange(n_times, dtype=float)  # unit gaps: pykalman's offset b = A
    y = rng.normal(size=(n_times, n_sites)) + np.outer(times, [0.5, -1.0, 0.0, 2.0])
    r = rng.uniform(0.1, 0.4, n_sites)
    a0 = rng.normal(size=n_sites)
    q0 = rng.uniform(0.05, 0.5, n_sites)
    m0, p0 = rng.normal(size=n_sites), rng.uniform(0.5, 1.5, n_sites)
    ours = em_diagonal(
        y,
        r,
        times,
        initial_mean=m0,
        initial_var=p0,
        growth_rate=a0,
        process_var=q0,
        n_iter=1,
        tol=None,
    )
    smoothed = kalman_smooth_diagonal(y, r, times, a0, q0, m0, p0)
    a_ref, q_ref = m_step_old_rate_first(smoothed, times, a0)
    np.testing.assert_allclose(ours.growth_rate, a_ref, rtol=1e-12)
    m, p, pair = smoothed.smoothed_means, smoothed.smoothed_vars, smoothed.pairwise_covs
    rate, var_rate = m[1:] - m[:-1], p[1:] + p[:-1] - 2.0 * pair[1:]  # unit gaps
    q_joint = (var_rate + (rate - ours.growth_rate) ** 2).mean(axis=0)
    np.testing.assert_allclose(ours.process_var, q_joint, rtol=1e-10)
    for i in range(n_sites):
        kf = pykalman.KalmanFilter(
            transition_matrices=[[1.0]],
            observation_matrices=[[1.0]],
            transition_covariance=[[q0[i]]],
            observation_covariance=[[r[i]]],
            transition_offsets=[a0[i]],
            observation_offsets=[0.0],
            initial_state_mean=[m0[i]],
            initial_state_covariance=[[p0[i]]],
            em_vars=["transition_covariance", "transition_offsets"],
        )
        # same E-step
        sm, sc = kf.smooth(y[:, i : i + 1])
        base = kalman_smooth_diagonal(y[:, i], r[i], times, a0[i], q0[i], m0[i], p0[i])
        np.testing.assert_allclose(base.smoothed_means[:, 0], sm[:, 0], atol=1e-10)
        np.testing.assert_allclose(base.smoothed_vars[:, 0], sc[:, 0, 0], atol=1e-10)
        np.testing.assert_allclose(
            base.log_likelihood[0], kf.loglikelihood(y[:, i : i + 1]), rtol=1e-10
        )
        kf = kf.em(y[:, i : i + 1], n_iter=1)
        np.testing.assert_allclose(q_ref[i], kf.transition_covariance[0, 0], rtol=1e-8)
        np.testing.assert_allclose(
            ours.growth_rate[i], np.ravel(kf.transition_offsets)[0], rtol=1e-8
        )


def test_em_log_likelihood_never_decreases_diag_and_block():
    rng = np.random.default_rng(4)
    y, r, times, _, _, m0, p0 = _problem(rng, n_times=7, n_sites=30)
    res = em_diagonal(y, r, times, initial_mean=m0, initial_var=p0, n_iter=40, tol=None)
    ll = np.array(res.log_likelihood)
    assert res.n_iter == 40
    assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[:-1])), np.diff(ll).min()
    assert ll[-1] > ll[0]

    yb = rng.normal(size=(2, 6, 4)) + np.linspace(0, 3, 6)[None, :, None]
    tb = np.cumsum(rng.uniform(0.5, 1.5, 6))
    rb = rng.uniform(0.1, 0.3, size=(2, 6, 4))
    resb = em_block(
        yb,
        rb,
        tb,
        initial_mean=np.zeros((2, 4)),
        initial_cov=np.eye(4),
        n_iter=25,
        tol=None,
    )
    llb = np.array(resb.log_likelihood)
    assert np.all(np.diff(llb) >= -1e-9 * np.abs(llb[:-1])), np.diff(llb).min()


def test_em_recovers_growth_rate_with_uneven_gaps():
    rng = np.random.default_rng(5)
    times = np.array(
        [0.0, 1.07, 5.76, 6.70, 7.68, 8.64, 9.10]
    )  # patient P1's scan times (dissertation section 4.1)
    n_sites = 2000
    a_true = rng.normal(size=n_sites)
    f = 1.0 + np.outer(times, a_true)
    y = f + 0.05 * rng.normal(size=f.shape)
    res = em_diagonal(y, 0.05**2, times, initial_mean=1.0, initial_var=1.0, n_iter=50)
    err = res.growth_rate - a_true
    assert np.sqrt(np.mean(err**2)) < 0.02
    assert np.median(res.process_var) < 1e-2


def test_bad_inputs_raise_clear_errors():
    y = np.zeros((3, 2))
    with pytest.raises(ValueError, match="strictly increasing"):
        kalman_smooth_diagonal(y, 1.0, [0, 0, 1], 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="obs_var must be positive"):
        kalman_smooth_diagonal(y, 0.0, [0, 1, 2], 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="growth_rate must broadcast"):
        kalman_smooth_diagonal(y, 1.0, [0, 1, 2], np.zeros(5), 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="times must be a 1-D"):
        kalman_smooth_diagonal(y, 1.0, [0, 1], 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="at least 2 scan times"):
        em_diagonal(y[:1], 1.0, [0.0], initial_mean=0, initial_var=1)
    with pytest.raises(ValueError, match="whole block"):
        yb = np.zeros((3, 2))
        yb[1, 0] = np.nan
        kalman_smooth_block(yb, np.eye(2), [0, 1, 2], 0.0, np.eye(2), 0.0, np.eye(2))
    y_copy = y.copy()
    kalman_smooth_diagonal(y, 1.0, [0, 1, 2], 0.0, 1.0, 0.0, 1.0)
    np.testing.assert_array_equal(y, y_copy)


def test_degenerate_inputs_raise_instead_of_nan_or_index_errors():
    eye = np.eye(2)
    # no scan time at all: a ValueError, not an IndexError
    with pytest.raises(ValueError, match="at least one scan time"):
        kalman_smooth_diagonal(np.zeros((0, 3)), 1.0, [], 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="at least one scan time"):
        kalman_smooth_block(np.zeros((0, 2)), eye, [], np.zeros(2), eye, 0.0, eye)
    # the block smoother silently returned NaN for these
    y = np.arange(8.0).reshape(4, 2)
    t = [0.0, 1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="infinite"):
        kalman_smooth_block(y + np.inf, eye, t, np.zeros(2), eye, np.zeros(2), eye)
    with pytest.raises(ValueError, match="growth_rate must be finite"):
        kalman_smooth_block(y, eye, t, [np.nan, 0.0], eye, np.zeros(2), eye)
    with pytest.raises(ValueError, match="initial_mean must be finite"):
        kalman_smooth_block(y, eye, t, np.zeros(2), eye, [0.0, np.nan], eye)
    # EM options: a raw TypeError and an accepted negative floor before
    with pytest.raises(ValueError, match="tol must be a non-negative number"):
        em_diagonal(y, 1.0, t, initial_mean=0.0, initial_var=1.0, tol="small")
    with pytest.raises(ValueError, match="min_process_var"):
        em_block(
            y, eye, t, initial_mean=np.zeros(2), initial_cov=eye, min_process_var=-1
        )
