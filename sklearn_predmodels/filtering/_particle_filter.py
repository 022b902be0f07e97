"""Bootstrap particle filter for the vehicle models, vectorised over particles and runs.

Dissertation section 3.5: the group lasso positions are the measurements; weights are updated
where an observation is made and are uniform elsewhere (after resampling).
Several independent Monte Carlo runs (Table 3.1, "(mu, sigma)") are one array
of shape ``(n_runs, n_particles, 3)``.
"""

import numpy as np

from ._motion_models import transition

#: the resampling schemes of ``filterpy.monte_carlo``, batched over runs
RESAMPLING_SCHEMES = ("systematic", "stratified", "residual", "multinomial")


def _batched_searchsorted(cumsum, values, side):
    """``searchsorted(cumsum[r], values[r], side)`` for every row ``r`` at once.

    ``cumsum`` rows lie in ``[0, 1]`` and ``values`` in ``[0, 1)``: shifting
    row ``r`` of both by ``2 r`` makes one sorted array of all rows.
    """
    n_runs, n = cumsum.shape
    if n_runs == 1:
        return np.searchsorted(cumsum[0], values[0], side=side)[None]
    shift = 2.0 * np.arange(n_runs)[:, None]
    flat = np.searchsorted(
        (cumsum + shift).ravel(), (values + shift).ravel(), side=side
    )
    return flat.reshape(values.shape) - n * np.arange(n_runs)[:, None]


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
    n = weights.shape[1]
    return _stratified_positions(weights, (offsets[:, None] + np.arange(n)) / n)


def _stratified_positions(weights, positions):
    """First ``j`` with ``position < cumsum(w)[j]`` (filterpy's loop), per row."""
    n = weights.shape[1]
    cumsum = np.cumsum(weights, axis=1)
    cumsum[:, -1] = np.maximum(cumsum[:, -1], 1.0)
    idx = _batched_searchsorted(cumsum, positions, "right")
    return np.clip(idx, 0, n - 1)


def stratified_resample(weights, uniforms):
    """Stratified resampling of each row: one uniform draw per stratum.

    Equals ``filterpy.monte_carlo.stratified_resample`` for one row when
    ``uniforms`` holds its ``N`` draws: position ``i`` is ``(u_i + i) / N``.

    Parameters
    ----------
    weights : ndarray of shape (n_runs, n_particles)
    uniforms : ndarray of shape (n_runs, n_particles)
        Uniform draws in [0, 1).

    Returns
    -------
    indexes : ndarray of int of shape (n_runs, n_particles)
    """
    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    uniforms = np.atleast_2d(np.asarray(uniforms, dtype=float))
    n = weights.shape[1]
    return _stratified_positions(weights, (uniforms + np.arange(n)) / n)


def multinomial_resample(weights, uniforms):
    """Multinomial resampling of each row: ``N`` independent draws.

    Equals ``filterpy.monte_carlo.multinomial_resample`` for one row when
    ``uniforms`` holds its ``N`` draws (``searchsorted`` on the cumulative
    weights, the last set to one).

    Parameters
    ----------
    weights : ndarray of shape (n_runs, n_particles)
    uniforms : ndarray of shape (n_runs, n_particles)
        Uniform draws in [0, 1).

    Returns
    -------
    indexes : ndarray of int of shape (n_runs, n_particles)
    """
    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    uniforms = np.atleast_2d(np.asarray(uniforms, dtype=float))
    cumsum = np.cumsum(weights, axis=1)
    cumsum[:, -1] = 1.0
    idx = _batched_searchsorted(cumsum, uniforms, "left")
    return np.clip(idx, 0, weights.shape[1] - 1)


def residual_resample(weights, uniforms):
    """Residual resampling of each row (Liu & Chen, 1998).

    Particle ``j`` first gets ``floor(N w_j)`` copies; the remaining
    ``N - k`` particles are drawn multinomially from the residual weights
    ``N w_j - floor(N w_j)``, from the first ``N - k`` entries of the row of
    ``uniforms``. filterpy's ``residual_resample`` (1.4.5 to 2.0.0) forms the
    residuals as ``w_j - floor(N w_j)``, negative wherever a particle got a
    copy, which biases the draw (with ``w = (0.05, 0.45, 0.3, 0.2)`` it never
    picks the last particle's residual 0.8); the deterministic copies and the
    search on the residuals are the same here and there.

    Parameters
    ----------
    weights : ndarray of shape (n_runs, n_particles)
    uniforms : ndarray of shape (n_runs, n_particles)
        Uniform draws in [0, 1); row ``r`` uses its first ``N - k_r``.

    Returns
    -------
    indexes : ndarray of int of shape (n_runs, n_particles)
    """
    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    uniforms = np.atleast_2d(np.asarray(uniforms, dtype=float))
    n_runs, n = weights.shape
    scaled = n * weights
    copies = np.floor(scaled).astype(np.int64)
    k = copies.sum(axis=1)
    cols = np.arange(n)
    indexes = np.empty((n_runs, n), dtype=np.int64)
    deterministic = cols < k[:, None]
    indexes[deterministic] = np.repeat(np.tile(cols, n_runs), copies.ravel())
    residual = scaled - copies
    total = residual.sum(axis=1, keepdims=True)
    residual /= np.where(total > 0, total, 1.0)
    cumsum = np.cumsum(residual, axis=1)
    cumsum[:, -1] = 1.0
    drawn = np.clip(_batched_searchsorted(cumsum, uniforms, "left"), 0, n - 1)
    indexes[~deterministic] = drawn[cols < (n - k)[:, None]]
    return indexes


def _check_indexes(indexes, n, scheme):
    """The output of a ``resampling`` callable as ``n`` particle indexes in [0, n)."""
    name = getattr(scheme, "__name__", type(scheme).__name__)
    try:
        arr = np.asarray(indexes)
    except ValueError:
        arr = np.asarray(indexes, dtype=object)
    if arr.dtype.kind not in "iu":
        raise TypeError(
            f"resampling={name} must return integer particle indexes; got "
            f"dtype {arr.dtype}."
        )
    if arr.shape != (n,):
        raise ValueError(
            f"resampling={name} must return {n} indexes (one per particle) for "
            f"weights of shape ({n},); got shape {arr.shape}."
        )
    if n and (arr.min() < 0 or arr.max() >= n):
        raise ValueError(
            f"resampling={name} returned indexes outside [0, {n}) (from "
            f"{int(arr.min())} to {int(arr.max())}): they must index the "
            f"{n} particles."
        )
    return arr.astype(np.int64, copy=False)


def resample(weights, scheme, rng):
    """Indexes of the resampled particles of every run, by ``scheme``.

    Parameters
    ----------
    weights : ndarray of shape (n_runs, n_particles)
        Normalised weights.
    scheme : str or callable
        One of :data:`RESAMPLING_SCHEMES` (batched, draws from ``rng``), or a
        callable ``scheme(w) -> indexes`` applied to each run's weights, e.g.
        ``filterpy.monte_carlo.systematic_resample`` (which draws from
        NumPy's global generator). Its output must be ``n_particles`` integer
        indexes in ``[0, n_particles)``: other dtypes raise a ``TypeError``,
        other shapes and values a ``ValueError``, naming ``resampling``.
    rng : numpy.random.Generator

    Returns
    -------
    indexes : ndarray of int of shape (n_runs, n_particles)
    """
    n_runs, n = weights.shape
    if callable(scheme):
        return np.stack([_check_indexes(scheme(w), n, scheme) for w in weights])
    if scheme == "systematic":
        return systematic_resample(weights, rng.random(n_runs))
    uniforms = rng.random((n_runs, n))
    if scheme == "stratified":
        return stratified_resample(weights, uniforms)
    if scheme == "multinomial":
        return multinomial_resample(weights, uniforms)
    if scheme == "residual":
        return residual_resample(weights, uniforms)
    raise ValueError(
        f"resampling must be one of {RESAMPLING_SCHEMES} or a callable; got {scheme!r}."
    )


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
    resampling="systematic",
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
        (the dissertation's Figure 3.10).
    resampling : str or callable, default="systematic"
        See :func:`resample`.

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
            idx = resample(w, resampling, rng)
            particles = np.take_along_axis(particles, idx[..., None], axis=1)
        else:
            estimates[:, i] = particles.mean(axis=1)
            if i in snapshot_steps:
                snapshots[i] = (
                    particles[0].copy(),
                    np.full(n_particles, 1.0 / n_particles),
                )
    return estimates, snapshots
