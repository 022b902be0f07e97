"""Reference filters: a generic extended Kalman filter and its ingredients.

A test oracle, not library code. :func:`ekf_filter` is the textbook matrix
recursion of the dissertation's eqs. (3.11)-(3.15) for any transition and
measurement, with missing observations; the tests compare the library's
scalar vehicle filter (``sklearn_predmodels.filtering._ekf.vehicle_ekf_filter``)
with it to 1e-12, and the extended RTS smoother on its output with exact
Gaussian conditioning of the stacked states. :func:`transition_jacobian`
(eq. (3.12)) and :func:`make_step_function` give the vehicle models in the form
:func:`ekf_filter` and filterpy's ``ExtendedKalmanFilter`` take.
"""

import math

import numpy as np

from sklearn_predmodels.filtering._motion_models import heading_rate

_LOG_2PI = math.log(2.0 * math.pi)


def transition_jacobian(states, controls):
    """Jacobian of ``transition`` with respect to the state (eq. (3.12)).

    The heading increment does not depend on the state in either model, so the
    Jacobian is the same for both.

    Returns
    -------
    F : ndarray of shape (..., 3, 3)
    """
    states = np.asarray(states, dtype=float)
    controls = np.asarray(controls, dtype=float)
    psi = states[..., 2]
    step = controls[..., 2] * controls[..., 0]
    shape = np.broadcast_shapes(psi.shape, step.shape)
    F = np.zeros(shape + (3, 3))
    F[..., 0, 0] = F[..., 1, 1] = F[..., 2, 2] = 1.0
    F[..., 0, 2] = -step * np.sin(psi)
    F[..., 1, 2] = step * np.cos(psi)
    return F


def make_step_function(controls, model, wheelbase):
    """The vehicle transition for :func:`ekf_filter`: ``step(x, i) -> (f(x), F)``.

    Equals ``transition`` and :func:`transition_jacobian` at row ``i``.
    """
    controls = np.asarray(controls, dtype=float)
    step_len = (controls[:, 2] * controls[:, 0]).tolist()
    dpsi = (
        controls[:, 2] * heading_rate(controls[:, 0], controls[:, 1], model, wheelbase)
    ).tolist()
    cos, sin = math.cos, math.sin

    def step(x, i):
        s, psi = step_len[i], x[2]
        c, sn = cos(psi), sin(psi)
        fx = np.array([x[0] + s * c, x[1] + s * sn, psi + dpsi[i]])
        F = np.array([[1.0, 0.0, -s * sn], [0.0, 1.0, s * c], [0.0, 0.0, 1.0]])
        return fx, F

    return step


def linear_measurement(C):
    """Measurement ``z = C x``: ``measure(x, idx) -> (h, H)`` for the components ``idx``."""
    C = np.asarray(C, dtype=float)

    def measure(x, idx):
        H = C[idx]
        return H @ x, H

    return measure


def _update(x, P, z, idx, measure, R, full):
    """Measurement update (3.14)-(3.15) with the components ``idx``; returns x, P, log density."""
    h, H = measure(x, idx)
    innov = z - h
    PHt = P @ H.T
    S = H @ PHt + (R if full else R[np.ix_(idx, idx)])
    S = 0.5 * (S + S.T)
    L = np.linalg.cholesky(S)
    # K = P H^T S^-1 via the Cholesky factor of S
    Kt = np.linalg.solve(L.T, np.linalg.solve(L, PHt.T))
    white = np.linalg.solve(L, innov)
    x = x + Kt.T @ innov
    P = P - PHt @ Kt  # = (I - K H) P^-, eq. (3.14)
    P = 0.5 * (P + P.T)
    ll = -0.5 * (white @ white + 2.0 * np.sum(np.log(np.diag(L))) + len(idx) * _LOG_2PI)
    return x, P, ll


def ekf_filter(x0, P0, step, measure, observations, Q, R):
    """Extended Kalman filter with missing observations.

    Row 0 starts from the prior ``N(x0, P0)``; row ``i >= 1`` is predicted by
    (3.11) with ``step(x, i)``; a row whose observations are all NaN is only
    predicted (dissertation section 3.5.1), otherwise its finite components
    update the state by (3.14)-(3.15).

    Parameters
    ----------
    x0 : ndarray of shape (d,)
    P0 : ndarray of shape (d, d)
    step : callable
        ``step(x, i) -> (f(x), F)``, the transition into row ``i`` and its
        Jacobian at ``x``.
    measure : callable
        ``measure(x, idx) -> (h, H)`` for the observed components ``idx``.
    observations : ndarray of shape (n, m)
        NaN marks a missing component.
    Q : ndarray of shape (n, d, d) or (d, d)
        Process noise covariance of the transition into each row.
    R : ndarray of shape (m, m)
        Observation noise covariance.

    Returns
    -------
    result : dict
        ``x_pred, P_pred`` (predicted, before the update of each row),
        ``x_filt, P_filt``, ``F`` (Jacobians, ``F[0]`` is the identity),
        ``log_likelihood`` (sum of the innovation log densities) and
        ``n_updates``: the keys of ``vehicle_ekf_filter``.
    """
    obs = np.asarray(observations, dtype=float)
    n, m = obs.shape
    d = len(x0)
    Q = np.asarray(Q, dtype=float)
    Q_seq = Q if Q.ndim == 3 else None
    R = np.asarray(R, dtype=float)
    finite = np.isfinite(obs)
    full = finite.all(axis=1)
    any_obs = finite.any(axis=1)
    all_idx = np.arange(m)

    x_pred = np.empty((n, d))
    P_pred = np.empty((n, d, d))
    x_filt = np.empty((n, d))
    P_filt = np.empty((n, d, d))
    F_all = np.empty((n, d, d))
    F_all[0] = np.eye(d)
    x = np.asarray(x0, dtype=float).copy()
    P = np.asarray(P0, dtype=float).copy()
    loglik = 0.0
    n_updates = 0
    for i in range(n):
        if i > 0:
            x, F = step(x, i)
            P = F @ P @ F.T + (Q_seq[i] if Q_seq is not None else Q)
            F_all[i] = F
        x_pred[i] = x
        P_pred[i] = P
        if any_obs[i]:
            idx = all_idx if full[i] else np.flatnonzero(finite[i])
            x, P, ll = _update(x, P, obs[i, idx], idx, measure, R, full[i])
            loglik += ll
            n_updates += 1
        x_filt[i] = x
        P_filt[i] = P
    return {
        "x_pred": x_pred,
        "P_pred": P_pred,
        "x_filt": x_filt,
        "P_filt": P_filt,
        "F": F_all,
        "log_likelihood": loglik,
        "n_updates": n_updates,
    }


def m_step_old_rate_first(smoothed, times, growth_rate):
    """pykalman's M-step order for the diagonal growth model, as a reference.

    pykalman's ``em`` updates the process variance with the *old* growth rate
    ``A`` and then ``A``; the library's ``em_diagonal`` maximises over ``A``
    first and then ``Sigma_w`` at the new ``A`` (the exact joint maximiser).
    Returns ``(A_new, Sigma_w_new)`` of one M-step from a smoother result
    (``smoothed_means``, ``smoothed_vars``, ``pairwise_covs``).
    """
    deltas = np.diff(times)[:, None]
    m, p, pair = smoothed.smoothed_means, smoothed.smoothed_vars, smoothed.pairwise_covs
    rate = (m[1:] - m[:-1]) / deltas
    var_rate = (p[1:] + p[:-1] - 2.0 * pair[1:]) / deltas**2
    return rate.mean(axis=0), (var_rate + (rate - growth_rate) ** 2).mean(axis=0)
