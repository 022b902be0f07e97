"""Extended Kalman filter (seed eqs. (3.11)-(3.15)) and extended RTS smoother.

Pure functions over arrays. The filter is sequential in time, so it loops over
the rows; everything that is not sequential (the smoother gains of all steps,
the measurement set-up) is batched.
"""

import math

import numpy as np

_LOG_2PI = math.log(2.0 * math.pi)


def position_measurement(n_state=3):
    """Measurement ``q = M x`` of seed eq. (3.13): the first two state components.

    Returns
    -------
    measure : callable
        ``measure(x, idx) -> (h, H)`` for the observed components ``idx``.
    """
    M = np.eye(2, n_state)

    def measure(x, idx):
        H = M[idx]
        return H @ x, H

    return measure


def linear_measurement(C):
    """Measurement ``z = C x`` (used by the tests' linear-Gaussian models)."""
    C = np.asarray(C, dtype=float)

    def measure(x, idx):
        H = C[idx]
        return H @ x, H

    return measure


def range_measurement(beacons):
    """Ranges ``||p - b_j||`` from the position to known beacons ``b_j``.

    Parameters
    ----------
    beacons : ndarray of shape (n_beacons, 2)

    Returns
    -------
    measure : callable
        ``measure(x, idx) -> (h, H)``; ``H`` rows are ``((p - b_j) / r_j, 0)``.
    """
    beacons = np.asarray(beacons, dtype=float)

    def measure(x, idx):
        d = x[:2] - beacons[idx]
        r = np.sqrt(np.sum(d * d, axis=1))
        r_safe = np.maximum(r, 1e-9)
        H = np.zeros((len(idx), x.shape[0]))
        H[:, :2] = d / r_safe[:, None]
        return r, H

    return measure


def _update(x, P, z, idx, measure, R, full, i):
    """Measurement update (3.14)-(3.15) with the components ``idx``; returns x, P, log density."""
    h, H = measure(x, idx)
    innov = z - h
    PHt = P @ H.T
    S = H @ PHt + (R if full else R[np.ix_(idx, idx)])
    S = 0.5 * (S + S.T)
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError as exc:
        raise ValueError(
            f"innovation covariance is not positive definite at row {i}; "
            "check the noise levels."
        ) from exc
    # K = P H^T S^-1 via the Cholesky factor of S
    Kt = np.linalg.solve(L.T, np.linalg.solve(L, PHt.T))
    white = np.linalg.solve(L, innov)
    x = x + Kt.T @ innov
    P = P - PHt @ Kt  # = (I - K H) P^-, seed eq. (3.14)
    P = 0.5 * (P + P.T)
    ll = -0.5 * (white @ white + 2.0 * np.sum(np.log(np.diag(L))) + len(idx) * _LOG_2PI)
    return x, P, ll


def ekf_filter(x0, P0, step, measure, observations, Q, R):
    """Extended Kalman filter with missing observations.

    Row 0 starts from the prior ``N(x0, P0)``; row ``i >= 1`` is predicted by
    (3.11) with ``step(x, i)``; a row whose observations are all NaN is only
    predicted (seed 3.5.1), otherwise its finite components update the state by
    (3.14)-(3.15).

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
        ``n_updates``.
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
            x, P, ll = _update(x, P, obs[i, idx], idx, measure, R, full[i], i)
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


def rts_smooth(filtered):
    """Extended Rauch-Tung-Striebel smoother on an :func:`ekf_filter` result.

    ``G_i = P_i F_{i+1}^T (P_{i+1}^-)^{-1}``, ``x_i^s = x_i + G_i (x_{i+1}^s - x_{i+1}^-)``,
    ``P_i^s = P_i + G_i (P_{i+1}^s - P_{i+1}^-) G_i^T``, with the Jacobians of
    the forward pass. The gains of all steps are one batched solve; only the
    backward recursion loops.

    Returns
    -------
    x_smooth : ndarray of shape (n, d)
    P_smooth : ndarray of shape (n, d, d)
    """
    x_f, P_f = filtered["x_filt"], filtered["P_filt"]
    x_p, P_p, F = filtered["x_pred"], filtered["P_pred"], filtered["F"]
    n = len(x_f)
    x_s = x_f.copy()
    P_s = P_f.copy()
    if n < 2:
        return x_s, P_s
    # G_i^T = (P_{i+1}^-)^{-1} F_{i+1} P_i  (P^- symmetric)
    try:
        Gt = np.linalg.solve(P_p[1:], F[1:] @ P_f[:-1])
    except np.linalg.LinAlgError as exc:
        raise ValueError(
            "a predicted covariance is singular; the smoother needs a positive "
            "process noise or initial covariance."
        ) from exc
    G = np.swapaxes(Gt, 1, 2)
    for i in range(n - 2, -1, -1):
        g = G[i]
        x_s[i] = x_f[i] + g @ (x_s[i + 1] - x_p[i + 1])
        P_s[i] = P_f[i] + g @ (P_s[i + 1] - P_p[i + 1]) @ Gt[i]
    P_s = 0.5 * (P_s + np.swapaxes(P_s, 1, 2))
    return x_s, P_s


def vehicle_ekf_filter(
    x0, P0, controls, model, wheelbase, observations, Q, R, beacons=None
):
    """:func:`ekf_filter` for the vehicle models, with the prediction in scalars.

    The Jacobian (3.12) is ``I + v e_3^T`` with ``v = (-s sin psi, s cos psi, 0)``
    and ``s = u dt``, so ``F P F^T`` has a closed form in the six entries of
    the symmetric ``P``. Predict-only rows (most rows when observations are
    sparse) then cost a few scalar operations; so do complete position
    updates (the 2x2 innovation covariance is inverted in closed form). Range
    and partial updates use :func:`_update`. The result equals ``ekf_filter``
    with :func:`~._motion_models.make_step_function` (tested to 1e-12).

    Parameters
    ----------
    x0, P0 : ndarray of shape (3,), (3, 3)
    controls : ndarray of shape (n, 3)
        ``(u, eta, dt)``.
    model : {"unicycle", "bicycle"}
    wheelbase : float
    observations, Q, R
        As in :func:`ekf_filter`.
    beacons : ndarray of shape (m, 2) or None, default=None
        Range measurements to these beacons; None observes positions (3.13).

    Returns
    -------
    result : dict
        As :func:`ekf_filter`.
    """
    from ._motion_models import heading_rate

    controls = np.asarray(controls, dtype=float)
    obs = np.asarray(observations, dtype=float)
    n, m = obs.shape
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 2:
        Q = np.broadcast_to(Q, (n, 3, 3))
    R = np.asarray(R, dtype=float)
    step_len = (controls[:, 2] * controls[:, 0]).tolist()
    dpsi = (
        controls[:, 2] * heading_rate(controls[:, 0], controls[:, 1], model, wheelbase)
    ).tolist()
    q00, q01, q02 = Q[:, 0, 0].tolist(), Q[:, 0, 1].tolist(), Q[:, 0, 2].tolist()
    q11, q12, q22 = Q[:, 1, 1].tolist(), Q[:, 1, 2].tolist(), Q[:, 2, 2].tolist()
    finite = np.isfinite(obs)
    full = finite.all(axis=1).tolist()
    any_obs = finite.any(axis=1).tolist()
    all_idx = np.arange(m)
    cos, sin, log = math.cos, math.sin, math.log
    if beacons is None:
        measure = position_measurement()
        r00, r01, r11 = R[0, 0], R[0, 1], R[1, 1]
        fast = full
        z0s, z1s = obs[:, 0].tolist(), obs[:, 1].tolist()
    else:
        measure = range_measurement(beacons)
        fast = [False] * n
        beacons = np.asarray(beacons, dtype=float)
        # rows with a single range (round-robin ranging): scalar update
        single = finite.sum(axis=1) == 1
        j_single = np.where(single, np.argmax(finite, axis=1), -1).tolist()
        z_single = np.where(single, np.nansum(np.where(finite, obs, 0.0), axis=1), 0.0)
        z_single = z_single.tolist()
        bxs, bys = beacons[:, 0].tolist(), beacons[:, 1].tolist()
        r_diag = np.diag(R).tolist()

    X0, X1, X2 = (float(v) for v in x0)
    P0 = np.asarray(P0, dtype=float)
    p00, p01, p02 = P0[0, 0], P0[0, 1], P0[0, 2]
    p11, p12, p22 = P0[1, 1], P0[1, 2], P0[2, 2]
    pred, filt, jac = [], [], [(0.0, 0.0)]
    loglik = 0.0
    n_updates = 0
    for i in range(n):
        if i > 0:
            s = step_len[i]
            c, sn = cos(X2), sin(X2)
            a, b = -s * sn, s * c
            X0, X1, X2 = X0 + s * c, X1 + s * sn, X2 + dpsi[i]
            p00, p01, p02, p11, p12 = (
                p00 + 2.0 * a * p02 + a * a * p22 + q00[i],
                p01 + a * p12 + b * p02 + a * b * p22 + q01[i],
                p02 + a * p22 + q02[i],
                p11 + 2.0 * b * p12 + b * b * p22 + q11[i],
                p12 + b * p22 + q12[i],
            )
            p22 = p22 + q22[i]
            jac.append((a, b))
        state = (X0, X1, X2, p00, p01, p02, p11, p12, p22)
        pred.append(state)
        if fast[i]:
            s00, s01, s11 = p00 + r00, p01 + r01, p11 + r11
            det = s00 * s11 - s01 * s01
            if not det > 0.0:
                raise ValueError(
                    f"innovation covariance is not positive definite at row {i}; "
                    "check the noise levels."
                )
            i00, i01, i11 = s11 / det, -s01 / det, s00 / det
            e0, e1 = z0s[i] - X0, z1s[i] - X1
            # K = P M^T S^-1, rows (k_r0, k_r1); P M^T has rows (p_r0, p_r1)
            k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
            k10, k11 = p01 * i00 + p11 * i01, p01 * i01 + p11 * i11
            k20, k21 = p02 * i00 + p12 * i01, p02 * i01 + p12 * i11
            X0, X1, X2 = (
                X0 + k00 * e0 + k01 * e1,
                X1 + k10 * e0 + k11 * e1,
                X2 + k20 * e0 + k21 * e1,
            )
            p00, p01, p02, p11, p12, p22 = (
                p00 - (k00 * p00 + k01 * p01),
                p01 - (k00 * p01 + k01 * p11),
                p02 - (k00 * p02 + k01 * p12),
                p11 - (k10 * p01 + k11 * p11),
                p12 - (k10 * p02 + k11 * p12),
                p22 - (k20 * p02 + k21 * p12),
            )
            maha = e0 * (i00 * e0 + i01 * e1) + e1 * (i01 * e0 + i11 * e1)
            loglik -= 0.5 * (maha + log(det) + 2.0 * _LOG_2PI)
            n_updates += 1
            state = (X0, X1, X2, p00, p01, p02, p11, p12, p22)
        elif beacons is not None and j_single[i] >= 0:
            j = j_single[i]
            dx, dy = X0 - bxs[j], X1 - bys[j]
            rng = math.sqrt(dx * dx + dy * dy)
            h0, h1 = (dx / rng, dy / rng) if rng > 1e-9 else (0.0, 0.0)
            c0, c1, c2 = p00 * h0 + p01 * h1, p01 * h0 + p11 * h1, p02 * h0 + p12 * h1
            S = h0 * c0 + h1 * c1 + r_diag[j]
            if not S > 0.0:
                raise ValueError(
                    f"innovation covariance is not positive definite at row {i}; "
                    "check the noise levels."
                )
            e = z_single[i] - rng
            X0, X1, X2 = X0 + c0 * e / S, X1 + c1 * e / S, X2 + c2 * e / S
            p00, p01, p02 = p00 - c0 * c0 / S, p01 - c0 * c1 / S, p02 - c0 * c2 / S
            p11, p12, p22 = p11 - c1 * c1 / S, p12 - c1 * c2 / S, p22 - c2 * c2 / S
            loglik -= 0.5 * (e * e / S + log(S) + _LOG_2PI)
            n_updates += 1
            state = (X0, X1, X2, p00, p01, p02, p11, p12, p22)
        elif any_obs[i]:
            idx = all_idx if full[i] else np.flatnonzero(finite[i])
            x = np.array([X0, X1, X2])
            P = np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])
            x, P, ll = _update(x, P, obs[i, idx], idx, measure, R, full[i], i)
            loglik += ll
            n_updates += 1
            X0, X1, X2 = x.tolist()
            (p00, p01, p02), (_, p11, p12), (_, _, p22) = P.tolist()
            state = (X0, X1, X2, p00, p01, p02, p11, p12, p22)
        filt.append(state)

    def unpack(rows):
        rows = np.array(rows)
        P = np.empty((n, 3, 3))
        P[:, 0, 0], P[:, 0, 1], P[:, 0, 2] = rows[:, 3], rows[:, 4], rows[:, 5]
        P[:, 1, 0], P[:, 1, 1], P[:, 1, 2] = rows[:, 4], rows[:, 6], rows[:, 7]
        P[:, 2, 0], P[:, 2, 1], P[:, 2, 2] = rows[:, 5], rows[:, 7], rows[:, 8]
        return rows[:, :3].copy(), P

    x_pred, P_pred = unpack(pred)
    x_filt, P_filt = unpack(filt)
    ab = np.array(jac)
    F = np.zeros((n, 3, 3))
    F[:, 0, 0] = F[:, 1, 1] = F[:, 2, 2] = 1.0
    F[:, 0, 2], F[:, 1, 2] = ab[:, 0], ab[:, 1]
    return {
        "x_pred": x_pred,
        "P_pred": P_pred,
        "x_filt": x_filt,
        "P_filt": P_filt,
        "F": F,
        "log_likelihood": loglik,
        "n_updates": n_updates,
    }
