"""Extended Kalman filter (the dissertation's eqs. (3.11)-(3.15)) and extended RTS smoother.

Pure functions over arrays. The filter is sequential in time, so it loops over
the rows; everything that is not sequential (the smoother gains of all steps,
the measurement set-up) is batched.
"""

import math
from typing import NamedTuple

import numpy as np

_LOG_2PI = math.log(2.0 * math.pi)


def position_measurement(n_state=3):
    """Measurement ``q = M x`` of the dissertation's eq. (3.13): the first two state components.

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
    P = P - PHt @ Kt  # = (I - K H) P^-, the dissertation's eq. (3.14)
    P = 0.5 * (P + P.T)
    ll = -0.5 * (white @ white + 2.0 * np.sum(np.log(np.diag(L))) + len(idx) * _LOG_2PI)
    return x, P, ll


def rts_smooth(filtered, block_len=None):
    """Extended Rauch-Tung-Striebel smoother on a :func:`vehicle_ekf_filter` result.

    ``G_i = P_i F_{i+1}^T (P_{i+1}^-)^{-1}``, ``x_i^s = x_i + G_i (x_{i+1}^s - x_{i+1}^-)``,
    ``P_i^s = P_i + G_i (P_{i+1}^s - P_{i+1}^-) G_i^T``, with the Jacobians of
    the forward pass. The gains of all steps are one batched solve. The
    backward recursions are affine, ``x_i^s = G_i x_{i+1}^s + c_i`` and
    ``P_i^s = G_i P_{i+1}^s G_i^T + D_i``, so they are solved in blocks of
    ``block_len`` rows: every block composes its maps in lockstep (array
    operations over the blocks), a short loop over the blocks carries the
    smoothed state across their boundaries, and one batched product gives
    every row. The work is linear in the steps with ``O(block_len + n /
    block_len)`` Python iterations (``block_len=None``: about ``sqrt(n)``).

    Returns
    -------
    x_smooth : ndarray of shape (n, d)
    P_smooth : ndarray of shape (n, d, d)
    """
    x_f, P_f = filtered["x_filt"], filtered["P_filt"]
    x_p, P_p, F = filtered["x_pred"], filtered["P_pred"], filtered["F"]
    n, d = x_f.shape
    if n < 2:
        return x_f.copy(), P_f.copy()
    # G_i^T = (P_{i+1}^-)^{-1} F_{i+1} P_i  (P^- symmetric)
    try:
        Gt = np.linalg.solve(P_p[1:], F[1:] @ P_f[:-1])
    except np.linalg.LinAlgError as exc:
        raise ValueError(
            "a predicted covariance is singular; the smoother needs a positive "
            "process noise or initial covariance."
        ) from exc
    G = np.swapaxes(Gt, 1, 2)  # rows 0 .. n-2
    m = n - 1  # rows with a successor
    c = x_f[:-1] - np.einsum("nij,nj->ni", G, x_p[1:])
    D = P_f[:-1] - G @ P_p[1:] @ Gt
    L = int(block_len) if block_len else max(16, int(math.sqrt(m)))
    B = -(-m // L)
    pad = B * L - m
    # padded rows are identity maps with no offset
    eye = np.broadcast_to(np.eye(d), (pad, d, d))
    Gb = np.concatenate([G, eye]).reshape(B, L, d, d)
    cb = np.concatenate([c, np.zeros((pad, d))]).reshape(B, L, d)
    Db = np.concatenate([D, np.zeros((pad, d, d))]).reshape(B, L, d, d)
    # within each block, row t's state from the row after the block:
    # x_t = A_t x_next + b_t, P_t = A_t P_next A_t^T + M_t
    A = np.empty((B, L, d, d))
    b = np.empty((B, L, d))
    M = np.empty((B, L, d, d))
    A[:, L - 1], b[:, L - 1], M[:, L - 1] = Gb[:, L - 1], cb[:, L - 1], Db[:, L - 1]
    for t in range(L - 2, -1, -1):
        g = Gb[:, t]
        A[:, t] = g @ A[:, t + 1]
        b[:, t] = np.einsum("bij,bj->bi", g, b[:, t + 1]) + cb[:, t]
        M[:, t] = g @ M[:, t + 1] @ np.swapaxes(g, 1, 2) + Db[:, t]
    # the smoothed state after each block, from the last block backwards
    x_next = np.empty((B, d))
    P_next = np.empty((B, d, d))
    xs, Ps = x_f[-1], P_f[-1]
    for k in range(B - 1, -1, -1):
        x_next[k], P_next[k] = xs, Ps
        xs = A[k, 0] @ xs + b[k, 0]
        Ps = A[k, 0] @ Ps @ A[k, 0].T + M[k, 0]
    x_s = np.einsum("bnij,bj->bni", A, x_next) + b
    P_s = A @ P_next[:, None] @ np.swapaxes(A, 2, 3) + M
    x_s = np.concatenate([x_s.reshape(B * L, d)[:m], x_f[-1:]])
    P_s = np.concatenate([P_s.reshape(B * L, d, d)[:m], P_f[-1:]])
    P_s = 0.5 * (P_s + np.swapaxes(P_s, 1, 2))
    return x_s, P_s


class _RowInputs(NamedTuple):
    """Per-row inputs of :func:`vehicle_ekf_filter` as Python lists (scalar loop)."""

    step_len: list  # u dt
    dpsi: list  # heading increment
    q: tuple  # lists q00, q01, q02, q11, q12, q22 of the process covariances
    full: list  # every component observed
    any_obs: list  # some component observed


def _row_inputs(controls, model, wheelbase, finite, Q):
    from ._motion_models import heading_rate

    step_len = (controls[:, 2] * controls[:, 0]).tolist()
    dpsi = (
        controls[:, 2] * heading_rate(controls[:, 0], controls[:, 1], model, wheelbase)
    ).tolist()
    q = tuple(
        Q[:, a, b].tolist() for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    )
    return _RowInputs(
        step_len, dpsi, q, finite.all(axis=1).tolist(), finite.any(axis=1).tolist()
    )


def _not_positive_definite(i):
    return ValueError(
        f"innovation covariance is not positive definite at row {i}; "
        "check the noise levels."
    )


def _position_update(state, z0, z1, r00, r01, r11, i):
    """Update (3.14)-(3.15) by a complete position, the 2x2 ``S`` inverted in closed form.

    ``state`` is ``(x0, x1, x2, p00, p01, p02, p11, p12, p22)``; returns the
    updated state and the innovation log density.
    """
    X0, X1, X2, p00, p01, p02, p11, p12, p22 = state
    s00, s01, s11 = p00 + r00, p01 + r01, p11 + r11
    det = s00 * s11 - s01 * s01
    if not det > 0.0:
        raise _not_positive_definite(i)
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    e0, e1 = z0 - X0, z1 - X1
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
    ll = -0.5 * (maha + math.log(det) + 2.0 * _LOG_2PI)
    return (X0, X1, X2, p00, p01, p02, p11, p12, p22), ll


def _range_update(state, bx, by, r, z, i):
    """Update (3.14)-(3.15) by one range ``z`` to the beacon ``(bx, by)`` (variance ``r``)."""
    X0, X1, X2, p00, p01, p02, p11, p12, p22 = state
    dx, dy = X0 - bx, X1 - by
    rng = math.sqrt(dx * dx + dy * dy)
    h0, h1 = (dx / rng, dy / rng) if rng > 1e-9 else (0.0, 0.0)
    c0, c1, c2 = p00 * h0 + p01 * h1, p01 * h0 + p11 * h1, p02 * h0 + p12 * h1
    S = h0 * c0 + h1 * c1 + r
    if not S > 0.0:
        raise _not_positive_definite(i)
    e = z - rng
    X0, X1, X2 = X0 + c0 * e / S, X1 + c1 * e / S, X2 + c2 * e / S
    p00, p01, p02 = p00 - c0 * c0 / S, p01 - c0 * c1 / S, p02 - c0 * c2 / S
    p11, p12, p22 = p11 - c1 * c1 / S, p12 - c1 * c2 / S, p22 - c2 * c2 / S
    ll = -0.5 * (e * e / S + math.log(S) + _LOG_2PI)
    return (X0, X1, X2, p00, p01, p02, p11, p12, p22), ll


def _matrix_update(state, z, idx, measure, R, full, i):
    """Update by the components ``idx`` through :func:`_update` (ranges, partial rows)."""
    X0, X1, X2, p00, p01, p02, p11, p12, p22 = state
    x = np.array([X0, X1, X2])
    P = np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])
    x, P, ll = _update(x, P, z, idx, measure, R, full, i)
    X0, X1, X2 = x.tolist()
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = P.tolist()
    return (X0, X1, X2, p00, p01, p02, p11, p12, p22), ll


class _Updater:
    """The measurement update of each observed row, by the fastest applicable path.

    Complete positions: :func:`_position_update`; a single range:
    :func:`_range_update`; otherwise :func:`_matrix_update`.
    """

    def __init__(self, obs, finite, R, beacons):
        n, m = obs.shape
        self.obs, self.finite, self.R = obs, finite, R
        self.all_idx = np.arange(m)
        self.beacons = beacons
        if beacons is None:
            self.measure = position_measurement()
            self.r = (R[0, 0], R[0, 1], R[1, 1])
            self.z0s, self.z1s = obs[:, 0].tolist(), obs[:, 1].tolist()
        else:
            self.measure = range_measurement(beacons)
            # rows with a single range (round-robin ranging): scalar update
            single = finite.sum(axis=1) == 1
            self.j_single = np.where(single, np.argmax(finite, axis=1), -1).tolist()
            z_single = np.where(
                single, np.nansum(np.where(finite, obs, 0.0), axis=1), 0.0
            )
            self.z_single = z_single.tolist()
            self.bxs, self.bys = beacons[:, 0].tolist(), beacons[:, 1].tolist()
            self.r_diag = np.diag(R).tolist()

    def __call__(self, state, i, full):
        if self.beacons is None:
            if full:
                r00, r01, r11 = self.r
                return _position_update(
                    state, self.z0s[i], self.z1s[i], r00, r01, r11, i
                )
        elif self.j_single[i] >= 0:
            j = self.j_single[i]
            return _range_update(
                state, self.bxs[j], self.bys[j], self.r_diag[j], self.z_single[i], i
            )
        idx = self.all_idx if full else np.flatnonzero(self.finite[i])
        return _matrix_update(
            state, self.obs[i, idx], idx, self.measure, self.R, full, i
        )


def _unpack_states(rows):
    """States ``(k, 3)`` and covariances ``(k, 3, 3)`` from flat 9-float rows."""
    rows = np.array(rows).reshape(-1, 9)
    P = np.empty((len(rows), 3, 3))
    P[:, 0, 0], P[:, 0, 1], P[:, 0, 2] = rows[:, 3], rows[:, 4], rows[:, 5]
    P[:, 1, 0], P[:, 1, 1], P[:, 1, 2] = rows[:, 4], rows[:, 6], rows[:, 7]
    P[:, 2, 0], P[:, 2, 1], P[:, 2, 2] = rows[:, 5], rows[:, 7], rows[:, 8]
    return rows[:, :3].copy(), P


def _jacobians(jac, n):
    """The Jacobians ``I + v e_3^T`` from their entries ``(F_02, F_12)`` per row."""
    ab = np.array(jac)
    F = np.zeros((n, 3, 3))
    F[:, 0, 0] = F[:, 1, 1] = F[:, 2, 2] = 1.0
    F[:, 0, 2], F[:, 1, 2] = ab[:, 0], ab[:, 1]
    return F


def vehicle_ekf_filter(
    x0, P0, controls, model, wheelbase, observations, Q, R, beacons=None, keep=None
):
    """Extended Kalman filter for the vehicle models, with the prediction in scalars.

    Row 0 starts from the prior ``N(x0, P0)``; row ``i >= 1`` is predicted by
    (3.11); a row whose observations are all NaN is only predicted, otherwise
    its finite components update the state by (3.14)-(3.15). The Jacobian
    (3.12) is ``I + v e_3^T`` with ``v = (-s sin psi, s cos psi, 0)`` and
    ``s = u dt``, so ``F P F^T`` has a closed form in the six entries of the
    symmetric ``P``. Predict-only rows (most rows when observations are
    sparse) then cost a few scalar operations; so do complete position updates
    (the 2x2 innovation covariance is inverted in closed form) and single
    ranges. Other range and partial updates use the matrix form
    :func:`_update`. The result equals the generic matrix recursion
    ``P^- = F P F^T + Q``.

    Parameters
    ----------
    x0, P0 : ndarray of shape (3,), (3, 3)
    controls : ndarray of shape (n, 3)
        ``(u, eta, dt)``.
    model : {"unicycle", "bicycle"}
    wheelbase : float
    observations : ndarray of shape (n, m)
        Positions (``m = 2``) or ranges; NaN marks a missing component.
    Q : ndarray of shape (n, 3, 3) or (3, 3)
        Process noise covariance of the transition into each row.
    R : ndarray of shape (m, m)
        Observation noise covariance.
    beacons : ndarray of shape (m, 2) or None, default=None
        Range measurements to these beacons; None observes positions (3.13).
    keep : array-like of int or None, default=None
        Rows whose predicted state to return; None returns everything. With
        ``keep`` the result holds only ``x_pred``, ``P_pred`` (of those rows),
        ``log_likelihood`` and ``n_updates`` (a likelihood pass that stores
        almost nothing).

    Returns
    -------
    result : dict
        ``x_pred, P_pred`` (predicted, before the update of each row),
        ``x_filt, P_filt``, ``F`` (Jacobians, ``F[0]`` is the identity),
        ``log_likelihood`` (sum of the innovation log densities) and
        ``n_updates``.
    """
    controls = np.asarray(controls, dtype=float)
    obs = np.asarray(observations, dtype=float)
    n = len(obs)
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 2:
        Q = np.broadcast_to(Q, (n, 3, 3))
    R = np.asarray(R, dtype=float)
    if beacons is not None:
        beacons = np.asarray(beacons, dtype=float)
    finite = np.isfinite(obs)
    rows = _row_inputs(controls, model, wheelbase, finite, Q)
    update = _Updater(obs, finite, R, beacons)
    kept = None
    if keep is not None:
        kept = [False] * n
        for i in np.asarray(keep, dtype=int).tolist():
            kept[i] = True
    P0 = np.asarray(P0, dtype=float)
    prior = (float(x0[0]), float(x0[1]), float(x0[2]))
    prior += (P0[0, 0], P0[0, 1], P0[0, 2], P0[1, 1], P0[1, 2], P0[2, 2])
    passed = _scalar_pass(prior, rows, update, kept)

    x_pred, P_pred = _unpack_states(passed.pred)
    result = {"x_pred": x_pred, "P_pred": P_pred}
    if kept is None:
        result["x_filt"], result["P_filt"] = _unpack_states(passed.filt)
        result["F"] = _jacobians(passed.jac, n)
    result["log_likelihood"] = passed.log_likelihood
    result["n_updates"] = passed.n_updates
    return result


class _Pass(NamedTuple):
    """The flat outputs of :func:`_scalar_pass`."""

    pred: list  # 9 floats per stored row: predicted state and covariance
    filt: list  # the same, filtered (empty unless every row is stored)
    jac: list  # (F_02, F_12) per row (empty unless every row is stored)
    log_likelihood: float
    n_updates: int


def _scalar_pass(prior, rows, update, kept):
    """The forward recursion over the rows, in Python floats.

    ``prior`` is the 9-tuple state ``(x0, x1, x2, p00, p01, p02, p11, p12,
    p22)`` at row 0; ``kept`` flags the rows whose prediction to store (None:
    store every row's prediction, filtered state and Jacobian).
    """
    store = kept is None
    step_len, dpsi, full, any_obs = rows.step_len, rows.dpsi, rows.full, rows.any_obs
    q00, q01, q02, q11, q12, q22 = rows.q
    cos, sin = math.cos, math.sin
    X0, X1, X2, p00, p01, p02, p11, p12, p22 = prior
    pred, filt, jac = [], [], [(0.0, 0.0)]
    loglik = 0.0
    n_updates = 0
    for i in range(len(step_len)):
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
            if store:
                jac.append((a, b))
        state = (X0, X1, X2, p00, p01, p02, p11, p12, p22)
        if store or kept[i]:
            pred.extend(state)
        if any_obs[i]:
            state, ll = update(state, i, full[i])
            loglik += ll
            n_updates += 1
            X0, X1, X2, p00, p01, p02, p11, p12, p22 = state
        if store:
            filt.extend(state)
    return _Pass(pred, filt, jac, loglik, n_updates)


def block_starts(n, block_len):
    """First rows of the blocks of :func:`vehicle_ekf_block_loglik` (``block_len`` rows each)."""
    return np.arange(0, n, int(block_len))


def vehicle_ekf_block_loglik(
    x_prior, P_prior, controls, model, wheelbase, observations, q, sigma, block_len
):
    """EKF log-likelihood of position observations, every block filtered at once.

    The sequence is cut into blocks of ``block_len`` rows; block ``b`` starts
    at row ``b * block_len`` from the *predicted* state ``N(x_prior[b],
    P_prior[b])`` of that row (before its update), and all blocks run the
    recursions of :func:`vehicle_ekf_filter` (prediction (3.11), update
    (3.14)-(3.15), complete or one-coordinate position observations, missing
    rows only predicted) in lockstep: ``block_len`` iterations of array
    operations over the blocks instead of ``n`` scalar iterations. With the
    priors taken from a sequential pass at the same noises the sum equals that
    pass's log-likelihood (the filter is Markov); at other noises only the
    first rows of each block differ.

    Parameters
    ----------
    x_prior : ndarray of shape (n_blocks, 3)
    P_prior : ndarray of shape (n_blocks, 3, 3)
    controls : ndarray of shape (n, 3)
        ``(u, eta, dt)``.
    model : {"unicycle", "bicycle"}
    wheelbase : float
    observations : ndarray of shape (n, 2)
        Positions, NaN where missing.
    q : array-like of shape (2,)
        ``(q_p, q_psi)``: ``Q_i = dt_i diag(q_p^2, q_p^2, q_psi^2)``.
    sigma : float
        Observation noise per axis.
    block_len : int

    Returns
    -------
    log_likelihood : float
        ``-inf`` where an innovation covariance is not positive definite.
    """
    layout = block_layout(controls, model, wheelbase, observations, block_len)
    return block_loglik(layout, x_prior, P_prior, q, sigma)


def block_layout(controls, model, wheelbase, observations, block_len):
    """The per-row inputs of :func:`block_loglik`, as ``(block_len, n_blocks)`` grids.

    Independent of the noises: computed once per noise search.
    """
    from ._motion_models import heading_rate

    controls = np.asarray(controls, dtype=float)
    obs = np.asarray(observations, dtype=float)
    n = len(obs)
    L = int(block_len)
    B = -(-n // L)
    pad = B * L - n

    def grid(values, fill):
        return np.concatenate([values, np.full(pad, fill)]).reshape(B, L).T.copy()

    dt = controls[:, 2]
    z0, z1 = grid(obs[:, 0], np.nan), grid(obs[:, 1], np.nan)
    has0, has1 = np.isfinite(z0), np.isfinite(z1)
    both = has0 & has1
    m_full = both.astype(float)
    m_x = (has0 & ~has1).astype(float)
    m_y = (has1 & ~has0).astype(float)
    return {
        "L": L,
        "B": B,
        "step_len": grid(dt * controls[:, 0], 0.0),
        "dpsi": grid(
            dt * heading_rate(controls[:, 0], controls[:, 1], model, wheelbase), 0.0
        ),
        "dt": grid(dt, 0.0),
        "z0": np.where(has0, z0, 0.0),
        "z1": np.where(has1, z1, 0.0),
        "m_full": m_full,
        "m_x": m_x,
        "m_y": m_y,
        "w0": m_full + m_x,
        "w1": m_full + m_y,
        "m_none": 1.0 - m_full - m_x - m_y,
        "observed": (has0 | has1).any(axis=1).tolist(),
        "n_dims": float(np.sum(has0) + np.sum(has1)),
    }


def block_loglik(layout, x_prior, P_prior, q, sigma):
    """Blocked EKF log-likelihood on a :func:`block_layout` (see :func:`vehicle_ekf_block_loglik`)."""
    L = layout["L"]
    step_len, dpsi, dts = layout["step_len"], layout["dpsi"], layout["dt"]
    z0, z1, w0, w1 = layout["z0"], layout["z1"], layout["w0"], layout["w1"]
    m_full, m_x, m_y, m_none = (layout[k] for k in ("m_full", "m_x", "m_y", "m_none"))
    observed = layout["observed"]
    q_p2, q_h2 = float(q[0]) ** 2, float(q[1]) ** 2
    r = float(sigma) ** 2

    X0, X1, X2 = (np.array(x_prior[:, k], dtype=float) for k in range(3))
    p00, p01, p02 = (np.array(P_prior[:, 0, k], dtype=float) for k in range(3))
    p11, p12, p22 = (
        np.array(P_prior[:, a, b], dtype=float) for a, b in ((1, 1), (1, 2), (2, 2))
    )
    maha_sum = np.zeros(len(X0))
    logdet_sum = np.zeros(len(X0))
    for t in range(L):
        if t > 0:
            s = step_len[t]
            c, sn = np.cos(X2), np.sin(X2)
            a, b = -s * sn, s * c
            X0 = X0 + s * c
            X1 = X1 + s * sn
            X2 = X2 + dpsi[t]
            qp = dts[t] * q_p2
            a_p22, b_p22 = a * p22, b * p22
            p00, p01, p02, p11, p12 = (
                p00 + a * (2.0 * p02 + a_p22) + qp,
                p01 + a * p12 + b * p02 + a * b_p22,
                p02 + a_p22,
                p11 + b * (2.0 * p12 + b_p22) + qp,
                p12 + b_p22,
            )
            p22 = p22 + dts[t] * q_h2
        if not observed[t]:
            continue
        mf, mx, my = m_full[t], m_x[t], m_y[t]
        s00, s11 = p00 + r, p11 + r
        det = s00 * s11 - p01 * p01
        if not det.min() > 0.0:
            return -np.inf
        inv_det = mf / det
        # complete rows: S^-1; one coordinate: 1 / S_jj; missing: 0
        i00 = s11 * inv_det + mx / s00
        i11 = s00 * inv_det + my / s11
        i01 = -p01 * inv_det
        e0 = (z0[t] - X0) * w0[t]
        e1 = (z1[t] - X1) * w1[t]
        k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
        k10, k11 = p01 * i00 + p11 * i01, p01 * i01 + p11 * i11
        k20, k21 = p02 * i00 + p12 * i01, p02 * i01 + p12 * i11
        X0 = X0 + k00 * e0 + k01 * e1
        X1 = X1 + k10 * e0 + k11 * e1
        X2 = X2 + k20 * e0 + k21 * e1
        p00, p01, p02, p11, p12, p22 = (
            p00 - (k00 * p00 + k01 * p01),
            p01 - (k00 * p01 + k01 * p11),
            p02 - (k00 * p02 + k01 * p12),
            p11 - (k10 * p01 + k11 * p11),
            p12 - (k10 * p02 + k11 * p12),
            p22 - (k20 * p02 + k21 * p12),
        )
        maha_sum += e0 * (i00 * e0 + 2.0 * i01 * e1) + e1 * (i11 * e1)
        logdet_sum += np.log(mf * det + mx * s00 + my * s11 + m_none[t])
    return -0.5 * (
        float(maha_sum.sum()) + float(logdet_sum.sum()) + layout["n_dims"] * _LOG_2PI
    )
