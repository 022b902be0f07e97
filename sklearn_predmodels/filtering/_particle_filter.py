"""Bootstrap particle filter for the vehicle models, vectorised over particles and runs.

Seed 3.5: the group lasso positions are the measurements; weights are updated
where an observation is made and are uniform elsewhere (after resampling).
Several independent Monte Carlo runs (Table 3.1, "(mu, sigma)") are one array
of shape ``(n_runs, n_particles, 3)``.
"""

import numpy as np

from ._motion_models import transition


def systematic_resample(weights, offsets):
    """Systematic resampling of each row of ``weights``.

    Equals ``filterpy.monte_carlo.systematic_resample`` for one row when
    ``offsets`` holds the uniform draw it would make: index ``i`` of a row is
    the first ``j`` with ``(offset + i) / N < cumsum(w)[j]``.

    Parameters
    ----------
    weights : ndarray of shape (n_runs, n_particles)
        Normalised weights, one row per run.
    offsets : ndarray of shape (n_runs,)
        Uniform draws in [0, 1).

    Returns
    -------
    indexes : ndarray of int of shape (n_runs, n_particles)
    """
    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    offsets = np.asarray(offsets, dtype=float).reshape(-1)
    n_runs, n = weights.shape
    positions = (offsets[:, None] + np.arange(n)) / n
    cumsum = np.cumsum(weights, axis=1)
    cumsum[:, -1] = np.maximum(cumsum[:, -1], 1.0)
    if n_runs == 1:
        idx = np.searchsorted(cumsum[0], positions[0], side="right")[None]
    else:
        # one searchsorted for every run: shift run r by 2 r
        shift = 2.0 * np.arange(n_runs)[:, None]
        flat = np.searchsorted(
            (cumsum + shift).ravel(), (positions + shift).ravel(), side="right"
        )
        idx = flat.reshape(n_runs, n) - n * np.arange(n_runs)[:, None]
    return np.clip(idx, 0, n - 1)


def _noise_factors(Q, n):
    """Square roots ``L`` with ``L L^T = Q`` for every step (Q may be singular)."""
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 2:
        Q = np.broadcast_to(Q, (n,) + Q.shape)
    w, V = np.linalg.eigh(Q)
    return V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]


def _log_likelihood(particles, z, R_inv, beacons):
    """Gaussian log-likelihood (up to a constant) of observation ``z`` per particle."""
    finite = np.isfinite(z)
    idx = np.flatnonzero(finite)
    if beacons is None:
        resid = z[idx] - particles[..., idx]
    else:
        d = particles[..., None, :2] - beacons[idx]
        resid = z[idx] - np.sqrt(np.sum(d * d, axis=-1))
    Ri = R_inv[np.ix_(idx, idx)] if len(idx) < len(z) else R_inv
    return -0.5 * np.einsum("...i,ij,...j->...", resid, Ri, resid)


def particle_filter(
    x0,
    P0,
    controls,
    observations,
    Q,
    R,
    *,
    model,
    wheelbase=1.0,
    beacons=None,
    n_particles=800,
    n_runs=1,
    rng=None,
    snapshot_steps=(),
):
    """Bootstrap (sampling-importance-resampling) particle filter.

    Particles start from ``N(x0, P0)``, are propagated through (3.9) plus
    process noise ``N(0, Q_i)``, weighted by the Gaussian likelihood of each
    observed row, averaged into the estimate (weighted mean) and resampled
    systematically. Rows without observations keep uniform weights.

    Parameters
    ----------
    x0, P0 : ndarray of shape (3,), (3, 3)
    controls : ndarray of shape (n, 3)
    observations : ndarray of shape (n, m)
        Positions (m = 2) or beacon ranges; NaN is missing.
    Q : ndarray of shape (n, 3, 3) or (3, 3)
    R : ndarray of shape (m, m)
    model : {"unicycle", "bicycle"}
    wheelbase : float, default=1.0
    beacons : ndarray of shape (m, 2) or None
    n_particles, n_runs : int
    rng : numpy.random.Generator
    snapshot_steps : iterable of int
        Rows at which to return run 0's particles and (pre-resampling) weights
        (seed Figure 3.10).

    Returns
    -------
    estimates : ndarray of shape (n_runs, n, 3)
        Weighted particle means.
    snapshots : dict of int to (particles, weights)
    """
    rng = np.random.default_rng(rng)
    controls = np.asarray(controls, dtype=float)
    obs = np.asarray(observations, dtype=float)
    n = len(controls)
    L_q = _noise_factors(Q, n)
    L0 = _noise_factors(P0, 1)[0]
    R_inv = np.linalg.inv(np.asarray(R, dtype=float))
    if beacons is not None:
        beacons = np.asarray(beacons, dtype=float)
    snapshot_steps = set(int(s) for s in snapshot_steps)
    observed = np.isfinite(obs).any(axis=1)

    particles = (
        np.asarray(x0, dtype=float)
        + rng.standard_normal((n_runs, n_particles, 3)) @ L0.T
    )
    estimates = np.empty((n_runs, n, 3))
    snapshots = {}
    for i in range(n):
        if i > 0:
            particles = transition(particles, controls[i], model, wheelbase)
            particles += rng.standard_normal((n_runs, n_particles, 3)) @ L_q[i].T
        if observed[i]:
            logw = _log_likelihood(particles, obs[i], R_inv, beacons)
            logw -= logw.max(axis=1, keepdims=True)
            w = np.exp(logw)
            w /= w.sum(axis=1, keepdims=True)
            estimates[:, i] = np.einsum("rp,rpk->rk", w, particles)
            if i in snapshot_steps:
                snapshots[i] = (particles[0].copy(), w[0].copy())
            idx = systematic_resample(w, rng.random(n_runs))
            particles = np.take_along_axis(particles, idx[..., None], axis=1)
        else:
            estimates[:, i] = particles.mean(axis=1)
            if i in snapshot_steps:
                snapshots[i] = (
                    particles[0].copy(),
                    np.full(n_particles, 1.0 / n_particles),
                )
    return estimates, snapshots
