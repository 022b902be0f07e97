"""Linear-Gaussian growth model on a grid: Kalman smoother and EM (dissertation Appendix A).

The dynamic implicit-surface model of the dissertation's eqs. (4.8)-(4.9) at each grid site is

.. math::

    f_t = f_{t-1} + \\Delta_t (A + w_t), \\quad w_t \\sim N(0, \\Sigma_w),
    \\qquad y_t = f_t + v_t, \\quad v_t \\sim N(0, \\Sigma_v(t)),

with ``Delta_t = tau_t - tau_{t-1}`` the gap between scans. With independent sites
(``"diag"``: diagonal ``Sigma_w``, ``Sigma_v``) the model splits into scalar filters
that are run for all sites at once with array arithmetic; with ``"block"`` each
block of sites carries full covariances (the dissertation's distributed sub-grid scheme).

Conventions (shared with pykalman): ``initial_mean``/``initial_var`` is the prior
of the state at the *first* scan time ``tau_0``, before its observation; there are
``T - 1`` transitions. ``pairwise_covs[t]`` is ``Cov(f_t, f_{t-1} | y_{0:T-1})``
(``pairwise_covs[0]`` is zero).
"""

import math
from numbers import Real

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from sklearn.utils import Bunch

from ..utils._param_checks import float_parameter
from ..utils._progress import VerboseReporter
from ..utils._threadpool import single_threaded_blas

__all__ = ["kalman_smooth_diagonal", "em_diagonal", "kalman_smooth_block", "em_block"]

_LOG_2PI = np.log(2.0 * np.pi)
_TINY = 1e-300
# observations and means above this magnitude square (innovations, the
# log-likelihood) beyond double precision; variances above _MAX_VARIANCE add up
# beyond it
_MAX_LEVEL = 1e150
_MAX_VARIANCE = 1e300


def _check_magnitude(values, name, limit, what):
    """Refuse ``values`` whose magnitude would overflow the recursions."""
    values = np.abs(np.asarray(values, dtype=float))
    values = values[~np.isnan(values)]  # NaN: a missing observation
    peak = float(values.max()) if values.size else 0.0
    if peak > limit:
        raise ValueError(
            f"{name} holds {what} up to {peak:.3g}, above {limit:.0e}: the "
            "Kalman recursions would overflow double precision; rescale the "
            "data (y, the means and the variances together)."
        )


def _check_levels(deltas, growth_rate, initial_mean, variances):
    """Magnitude checks of one smoother call's inputs (``variances``: name -> values)."""
    _check_magnitude(initial_mean, "initial_mean", _MAX_LEVEL, "values")
    gap = float(deltas.max()) if deltas.size else 0.0
    with np.errstate(over="ignore"):
        steps = np.asarray(growth_rate) * gap
    _check_magnitude(
        steps,
        "growth_rate",
        _MAX_LEVEL,
        f"steps growth_rate * (times[t] - times[t-1]) (largest gap {gap:.3g})",
    )
    for name, (values, factor) in variances.items():
        with np.errstate(over="ignore"):
            scaled = np.asarray(values) * factor
        _check_magnitude(scaled, name, _MAX_VARIANCE, "variances")


def _check_rates(rates, deltas, y):
    """The finite-difference rates that start EM must be finite."""
    if np.any(np.isinf(rates)):
        gap = float(deltas.min())
        raise ValueError(
            "the finite-difference rates (y[t] - y[t-1]) / (times[t] - times[t-1]) "
            f"overflow double precision (smallest gap in times {gap:.3g}, largest "
            f"|y| {float(np.nanmax(np.abs(y))):.3g}); rescale times or y."
        )


def _check_times(times, n_steps):
    times = float_parameter(times, "times", finite=False)
    if times.ndim != 1 or times.shape[0] != n_steps:
        raise ValueError(
            f"times must be a 1-D array of length {n_steps} (one per scan); "
            f"got shape {times.shape}."
        )
    if not np.all(np.isfinite(times)):
        raise ValueError("times must be finite.")
    if n_steps > 1 and np.any(np.diff(times) <= 0):
        raise ValueError("times must be strictly increasing.")
    return times


def _as_2d_observations(y):
    y = float_parameter(y, "y", finite=False)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2:
        raise ValueError(f"y must have shape (n_times, n_sites); got {y.shape}.")
    if y.shape[0] == 0:
        raise ValueError("y must hold at least one scan time; got n_times=0.")
    if np.any(np.isinf(y)):
        raise ValueError(
            "y must not contain infinite values (NaN marks a missing one)."
        )
    _check_magnitude(y, "y", _MAX_LEVEL, "observations")
    return y


def _broadcast_sites(value, n_sites, name, ndim_time=None):
    arr = float_parameter(value, name, finite=False)
    try:
        if ndim_time is None:
            arr = np.broadcast_to(arr, (n_sites,))
        else:
            arr = np.broadcast_to(arr, (ndim_time, n_sites))
    except ValueError:
        shape = (n_sites,) if ndim_time is None else (ndim_time, n_sites)
        raise ValueError(
            f"{name} must broadcast to shape {shape}; got shape {np.shape(value)}."
        ) from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite.")
    return arr


def kalman_smooth_diagonal(
    y, obs_var, times, growth_rate, process_var, initial_mean, initial_var
):
    """Kalman filter and RTS smoother for independent sites ([1]_ Algorithm 4).

    Every site ``i`` follows the scalar model
    ``f_t = f_{t-1} + Delta_t (A_i + w_t)``, ``w_t ~ N(0, q_i)`` and
    ``y_t = f_t + v_t``, ``v_t ~ N(0, r_{t,i})`` ([1]_ eqs. (4.8)-(4.9)); all
    sites are filtered and smoothed at once.

    Parameters
    ----------
    y : array-like of shape (n_times, n_sites)
        Observations; NaN marks a missing one (no update at that site and time).
    obs_var : array-like of shape (n_times, n_sites), (n_sites,) or float
        Observation variances ``Sigma_v(t)`` ([1]_ eq. (4.9)), positive.
    times : array-like of shape (n_times,)
        Strictly increasing scan times ``tau_t``.
    growth_rate : array-like of shape (n_sites,) or float
        Growth rate ``A`` of [1]_ eq. (4.8).
    process_var : array-like of shape (n_sites,) or float
        Process-noise variance ``Sigma_w`` (per unit time squared).
    initial_mean : array-like of shape (n_sites,) or float
        Prior mean of the state at ``times[0]``.
    initial_var : array-like of shape (n_sites,) or float
        Prior variance of the state at ``times[0]``.

    Returns
    -------
    result : Bunch
        ``filtered_means``, ``filtered_vars``, ``predicted_means``,
        ``predicted_vars``, ``smoothed_means``, ``smoothed_vars`` and
        ``pairwise_covs`` (all of shape (n_times, n_sites)), and
        ``log_likelihood`` of shape (n_sites,): ``log p(y_i)`` per site.

    Notes
    -----
    Forward pass: the first two lines are the prediction (4.10). The lag-one
    smoothed covariance is computed as ``P^s_t J_{t-1}``, which equals the
    recursion at the end of [1]_ Algorithm 4 (Shumway and Stoffer, 1982).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.filtering import kalman_smooth_diagonal
    >>> res = kalman_smooth_diagonal(np.array([[0.0], [1.0]]), 0.1, [0.0, 1.0],
    ...                              growth_rate=1.0, process_var=0.01,
    ...                              initial_mean=0.0, initial_var=1.0)
    >>> res.smoothed_means.shape
    (2, 1)
    """
    y = _as_2d_observations(y)
    n_times, n_sites = y.shape
    times = _check_times(times, n_times)
    r = _broadcast_sites(obs_var, n_sites, "obs_var", ndim_time=n_times)
    if np.any(r <= 0):
        raise ValueError("obs_var must be positive.")
    a = _broadcast_sites(growth_rate, n_sites, "growth_rate")
    q = _broadcast_sites(process_var, n_sites, "process_var")
    m0 = _broadcast_sites(initial_mean, n_sites, "initial_mean")
    p0 = _broadcast_sites(initial_var, n_sites, "initial_var")
    if np.any(q < 0) or np.any(p0 < 0):
        raise ValueError("process_var and initial_var must be non-negative.")

    deltas = np.diff(times)
    gap = float(deltas.max()) if deltas.size else 0.0
    _check_levels(
        deltas,
        a,
        m0,
        {"obs_var": (r, 1.0), "process_var": (q, gap**2), "initial_var": (p0, 1.0)},
    )
    filt = _filter_diagonal(y, r, deltas, a, q, m0, p0)
    m_s, p_s, pair = _smooth_diagonal(filt)
    return Bunch(
        filtered_means=filt.filtered_means,
        filtered_vars=filt.filtered_vars,
        predicted_means=filt.predicted_means,
        predicted_vars=filt.predicted_vars,
        smoothed_means=m_s,
        smoothed_vars=p_s,
        pairwise_covs=pair,
        log_likelihood=filt.log_likelihood,
    )


def _filter_diagonal(y, r, deltas, a, q, m0, p0):
    """Forward pass of :func:`kalman_smooth_diagonal`: prediction (4.10) and update."""
    n_times, n_sites = y.shape
    shape = (n_times, n_sites)
    m_pred, p_pred = np.empty(shape), np.empty(shape)
    m_filt, p_filt = np.empty(shape), np.empty(shape)
    loglik = np.zeros(n_sites)
    observed = ~np.isnan(y)
    for t in range(n_times):
        if t == 0:
            m_pred[0], p_pred[0] = m0, p0
        else:
            d = deltas[t - 1]
            m_pred[t] = m_filt[t - 1] + d * a
            p_pred[t] = p_filt[t - 1] + d * d * q
        s = p_pred[t] + r[t]
        gain = p_pred[t] / s
        innov = np.where(observed[t], y[t] - m_pred[t], 0.0)
        m_filt[t] = m_pred[t] + gain * innov
        p_filt[t] = np.where(observed[t], (1.0 - gain) * p_pred[t], p_pred[t])
        loglik -= np.where(observed[t], 0.5 * (_LOG_2PI + np.log(s) + innov**2 / s), 0)
    return Bunch(
        filtered_means=m_filt,
        filtered_vars=p_filt,
        predicted_means=m_pred,
        predicted_vars=p_pred,
        log_likelihood=loglik,
    )


def _smooth_diagonal(out):
    """Backward (RTS) pass of :func:`kalman_smooth_diagonal`: means, variances, lag-one covariances."""
    m_filt, p_filt = out.filtered_means, out.filtered_vars
    m_pred, p_pred = out.predicted_means, out.predicted_vars
    n_times = len(m_filt)
    m_s, p_s = np.empty(m_filt.shape), np.empty(m_filt.shape)
    pair = np.zeros(m_filt.shape)
    m_s[-1], p_s[-1] = m_filt[-1], p_filt[-1]
    for t in range(n_times - 2, -1, -1):
        j = p_filt[t] / np.maximum(p_pred[t + 1], _TINY)
        m_s[t] = m_filt[t] + j * (m_s[t + 1] - m_pred[t + 1])
        p_s[t] = p_filt[t] + j * j * (p_s[t + 1] - p_pred[t + 1])
        pair[t + 1] = p_s[t + 1] * j
    return m_s, p_s, pair


def _m_step_diagonal(res, times):
    """Growth rate and process variance maximising the expected log-likelihood."""
    deltas = np.diff(times)[:, None]
    m, p, pair = res.smoothed_means, res.smoothed_vars, res.pairwise_covs
    rate = (m[1:] - m[:-1]) / deltas  # E[(f_t - f_{t-1}) / Delta_t]
    var_rate = (p[1:] + p[:-1] - 2.0 * pair[1:]) / deltas**2
    a_new = rate.mean(axis=0)
    q_new = (var_rate + (rate - a_new) ** 2).mean(axis=0)
    return a_new, q_new


def _em_diagonal_start(y, times, growth_rate, process_var, min_process_var):
    """Starting ``A`` and ``Sigma_w`` of :func:`em_diagonal` (the given ones, or from ``y``).

    The M-step applied to the observations themselves: the mean
    finite-difference rate and the mean squared rate (a generous ``Sigma_w``,
    so that EM does not start locked on a straight line).
    """
    n_sites = y.shape[1]
    deltas = np.diff(times)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        rates = np.diff(y, axis=0) / deltas[:, None]
        _check_rates(rates, deltas, y)
        has_rate = np.any(~np.isnan(rates), axis=0)
        a_init = np.where(has_rate, np.nanmean(np.where(has_rate, rates, 0), 0), 0.0)
        q_init = np.where(has_rate, np.nanmean(np.where(has_rate, rates, 0) ** 2, 0), 0)
    if growth_rate is None:
        a = a_init
    else:
        a = np.array(_broadcast_sites(growth_rate, n_sites, "growth_rate"))
    if process_var is None:
        fallback = np.mean(q_init) if np.mean(q_init) > 0 else 1.0
        q = np.where(q_init > 0, q_init, fallback) + min_process_var
    else:
        q = np.array(_broadcast_sites(process_var, n_sites, "process_var"))
    return a, q


def _is_number(value):
    return isinstance(value, Real) and not isinstance(value, (bool, np.bool_))


def _check_em_options(n_iter, tol, n_times, min_process_var):
    if (
        isinstance(n_iter, (bool, np.bool_))
        or not isinstance(n_iter, (int, np.integer))
        or n_iter < 0
    ):
        raise ValueError(f"n_iter must be a non-negative integer; got {n_iter!r}.")
    if tol is not None and (
        not _is_number(tol) or not (tol >= 0 and math.isfinite(tol))
    ):
        raise ValueError(
            f"tol must be a non-negative number or None, and finite; got {tol!r}."
        )
    if not _is_number(min_process_var) or not (0 <= min_process_var <= _MAX_VARIANCE):
        raise ValueError(
            f"min_process_var must be a number in [0, {_MAX_VARIANCE:.0e}]; got "
            f"{min_process_var!r}."
        )
    if n_times < 2 and n_iter > 0:
        raise ValueError("EM needs at least 2 scan times to estimate the growth rate.")


def em_diagonal(
    y,
    obs_var,
    times,
    *,
    initial_mean,
    initial_var,
    growth_rate=None,
    process_var=None,
    n_iter=20,
    tol=1e-8,
    min_process_var=1e-12,
    verbose=0,
):
    """Fit ``A`` and ``Sigma_w`` of the diagonal growth model by EM ([1]_ Appendix A).

    Parameters
    ----------
    y : array-like of shape (n_times, n_sites)
        Observations (NaN = missing).
    obs_var : array-like of shape (n_times, n_sites), (n_sites,) or float
        Known observation variances ``Sigma_v(t)``.
    times : array-like of shape (n_times,)
        Strictly increasing scan times.
    initial_mean, initial_var : array-like of shape (n_sites,) or float
        Prior of the state at ``times[0]`` (kept fixed, as in [1]_).
    growth_rate : array-like of shape (n_sites,), float or None, default=None
        Starting ``A``; None uses the mean finite-difference rate of ``y``.
    process_var : array-like of shape (n_sites,), float or None, default=None
        Starting ``Sigma_w``; None uses the mean squared finite-difference rate
        of ``y`` (a generous start: EM then shrinks it).
    n_iter : int, default=20
        Maximum number of EM iterations.
    tol : float or None, default=1e-8
        Stop when the mean per-site log-likelihood gains less than ``tol``;
        None runs all ``n_iter`` iterations.
    min_process_var : float, default=1e-12
        Floor on ``Sigma_w`` (keeps the model non-degenerate).
    verbose : int, default=0
        Print the log-likelihood per iteration when positive.

    Returns
    -------
    result : Bunch
        ``growth_rate`` and ``process_var`` (n_sites,), ``log_likelihood``
        (list: total log-likelihood before each M-step and after the last one),
        ``n_iter`` (iterations run) and ``smoother`` (the final
        :func:`kalman_smooth_diagonal` result).

    Notes
    -----
    Per site, ``E[(f_t - f_{t-1} - Delta_t A)^2] / Delta_t^2`` is the expected
    squared deviation of the rate ``(f_t - f_{t-1}) / Delta_t`` from ``A``, so
    the maximiser is ``A = mean_t E[f_t - f_{t-1}] / Delta_t`` and
    ``Sigma_w = mean_t E[((f_t - f_{t-1}) / Delta_t - A)^2]``. Eq. (5a) of [1]_
    weights the rates by ``Delta_t^4`` (its derivation writes ``M`` where
    ``M^{-1}`` belongs); both agree for equal gaps, and the unweighted mean is
    the one that makes each EM step increase the likelihood.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.filtering import em_diagonal
    >>> t = np.arange(6.0)
    >>> y = 2.0 * t[:, None] + np.zeros((6, 3))
    >>> res = em_diagonal(y, 0.01, t, initial_mean=0.0, initial_var=1.0)
    >>> bool(np.allclose(res.growth_rate, 2.0, atol=1e-2))
    True
    """
    y = _as_2d_observations(y)
    n_times, n_sites = y.shape
    times = _check_times(times, n_times)
    _check_em_options(n_iter, tol, n_times, min_process_var)
    a, q = _em_diagonal_start(y, times, growth_rate, process_var, min_process_var)
    report = VerboseReporter("em_diagonal", verbose)
    history = []
    res = kalman_smooth_diagonal(y, obs_var, times, a, q, initial_mean, initial_var)
    history.append(float(res.log_likelihood.sum()))
    done = 0
    for it in range(n_iter):
        a, q = _m_step_diagonal(res, times)
        q = np.maximum(q, min_process_var)
        res = kalman_smooth_diagonal(y, obs_var, times, a, q, initial_mean, initial_var)
        history.append(float(res.log_likelihood.sum()))
        done = it + 1
        report(f"iteration {done}: log-likelihood {history[-1]:.6f}")
        if tol is not None and (history[-1] - history[-2]) / n_sites < tol:
            break
    return Bunch(
        growth_rate=a,
        process_var=q,
        log_likelihood=history,
        n_iter=done,
        smoother=res,
    )


# --------------------------------------------------------------------------- #
# Block model: full covariances inside each block, blocks in a batch           #
# --------------------------------------------------------------------------- #


def _sym(a):
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _block_inputs(y, obs_cov, growth_rate, process_cov, initial_mean, initial_cov):
    y = float_parameter(y, "y", finite=False)
    if y.ndim == 2:
        y = y[None]
    if y.ndim != 3:
        raise ValueError(
            f"y must have shape (n_times, m) or (n_blocks, n_times, m); got {y.shape}."
        )
    n_blocks, n_times, m = y.shape
    if n_times == 0:
        raise ValueError("y must hold at least one scan time; got n_times=0.")
    if np.any(np.isinf(y)):
        raise ValueError(
            "y must not contain infinite values (NaN marks a missing one)."
        )
    _check_magnitude(y, "y", _MAX_LEVEL, "observations")
    r = float_parameter(obs_cov, "obs_cov", finite=False)
    growth_rate = float_parameter(growth_rate, "growth_rate", finite=False)
    process_cov = float_parameter(process_cov, "process_cov", finite=False)
    initial_mean = float_parameter(initial_mean, "initial_mean", finite=False)
    initial_cov = float_parameter(initial_cov, "initial_cov", finite=False)
    if r.shape in ((n_times, m), (n_blocks, n_times, m)):  # diagonal variances
        r = np.broadcast_to(r, (n_blocks, n_times, m))
        r = r[..., :, None] * np.eye(m)
    try:
        r = np.broadcast_to(r, (n_blocks, n_times, m, m))
        a = np.broadcast_to(np.asarray(growth_rate, dtype=float), (n_blocks, m))
        q = np.broadcast_to(np.asarray(process_cov, dtype=float), (n_blocks, m, m))
        m0 = np.broadcast_to(np.asarray(initial_mean, dtype=float), (n_blocks, m))
        p0 = np.broadcast_to(np.asarray(initial_cov, dtype=float), (n_blocks, m, m))
    except ValueError as exc:
        raise ValueError(
            f"block model inputs have inconsistent shapes: {exc}"
        ) from None
    for name, arr in (
        ("obs_cov", r),
        ("growth_rate", a),
        ("process_cov", q),
        ("initial_mean", m0),
        ("initial_cov", p0),
    ):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite.")
    nan_rows = np.isnan(y)
    if np.any(nan_rows.any(-1) != nan_rows.all(-1)):
        raise ValueError(
            "the block model supports missing observations only for a whole "
            "block at a time (all sites NaN)."
        )
    return y, r, a, q, m0, p0


def kalman_smooth_block(
    y, obs_cov, times, growth_rate, process_cov, initial_mean, initial_cov
):
    """Kalman filter and RTS smoother with full covariances inside blocks of sites.

    The block (batched) form of :func:`kalman_smooth_diagonal`: the state of a
    block of ``m`` sites is a vector with full covariance, as in [1]_ Algorithm 4
    with the sub-grid decomposition of section 4.2.5. Independent blocks are
    processed one after the other (each with LAPACK Cholesky solves).

    Parameters
    ----------
    y : array-like of shape (n_blocks, n_times, m) or (n_times, m)
        Observations; a time with every site of a block NaN skips that update.
    obs_cov : array-like of shape (n_blocks, n_times, m, m) or (n_blocks, n_times, m)
        Observation covariances ``Sigma_v(t)`` (full, or their diagonals).
    times : array-like of shape (n_times,)
        Strictly increasing scan times.
    growth_rate : array-like of shape (n_blocks, m) or (m,)
        Growth rates ``A``.
    process_cov : array-like of shape (n_blocks, m, m) or (m, m)
        Process-noise covariance ``Sigma_w``.
    initial_mean : array-like of shape (n_blocks, m) or (m,)
        Prior mean at ``times[0]``.
    initial_cov : array-like of shape (n_blocks, m, m) or (m, m)
        Prior covariance at ``times[0]``.

    Returns
    -------
    result : Bunch
        ``filtered_means`` (n_blocks, n_times, m), ``filtered_covs``,
        ``predicted_means``, ``predicted_covs``, ``smoothed_means``,
        ``smoothed_covs``, ``pairwise_covs`` (``Cov(f_t, f_{t-1})``,
        (n_blocks, n_times, m, m)) and ``log_likelihood`` (n_blocks,).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.filtering import kalman_smooth_block
    >>> res = kalman_smooth_block(np.zeros((3, 2)), 0.1 * np.eye(2), [0, 1, 2],
    ...                           np.zeros(2), 0.01 * np.eye(2), np.zeros(2),
    ...                           np.eye(2))
    >>> res.smoothed_covs.shape
    (1, 3, 2, 2)
    """
    y, r, a, q, m0, p0 = _block_inputs(
        y, obs_cov, growth_rate, process_cov, initial_mean, initial_cov
    )
    n_blocks, n_times, m = y.shape
    times = _check_times(times, n_times)
    deltas = np.diff(times)
    gap = float(deltas.max()) if deltas.size else 0.0
    _check_levels(
        deltas,
        a,
        m0,
        {"obs_cov": (r, 1.0), "process_cov": (q, gap**2), "initial_cov": (p0, 1.0)},
    )
    mshape, pshape = (n_blocks, n_times, m), (n_blocks, n_times, m, m)
    out = Bunch(
        filtered_means=np.empty(mshape),
        filtered_covs=np.empty(pshape),
        predicted_means=np.empty(mshape),
        predicted_covs=np.empty(pshape),
        smoothed_means=np.empty(mshape),
        smoothed_covs=np.empty(pshape),
        pairwise_covs=np.zeros(pshape),
        log_likelihood=np.zeros(n_blocks),
    )
    # one block at a time: LAPACK on each (m, m) matrix is much faster than
    # numpy's batched linalg for the block sizes used here; single-threaded BLAS
    # avoids oversubscription on these small matrices (parallelise over blocks);
    # the limit is shared by concurrent calls and restored by the last one out
    with single_threaded_blas():
        for b in range(n_blocks):
            _smooth_one_block(y[b], r[b], deltas, a[b], q[b], m0[b], p0[b], out, b)
    return out


def _cho(mat, what):
    try:
        return cho_factor(_sym(mat), lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise ValueError(
            f"{what} is not positive definite; check obs_cov, process_cov and "
            "initial_cov."
        ) from None


def _smooth_one_block(y, r, deltas, a, q, m0, p0, out, b):
    n_times, m = y.shape
    m_pred, p_pred = out.predicted_means[b], out.predicted_covs[b]
    m_filt, p_filt = out.filtered_means[b], out.filtered_covs[b]
    loglik = 0.0
    for t in range(n_times):
        if t == 0:
            m_pred[0], p_pred[0] = m0, p0
        else:
            d = deltas[t - 1]
            m_pred[t] = m_filt[t - 1] + d * a
            p_pred[t] = p_filt[t - 1] + d * d * q
        if np.isnan(y[t, 0]):
            m_filt[t], p_filt[t] = m_pred[t], p_pred[t]
            continue
        cs = _cho(p_pred[t] + r[t], "the innovation covariance")
        innov = y[t] - m_pred[t]
        # K = P S^{-1} = (S^{-1} P)^T since both are symmetric
        gain = cho_solve(cs, p_pred[t], check_finite=False).T
        m_filt[t] = m_pred[t] + gain @ innov
        p_filt[t] = _sym(p_pred[t] - gain @ p_pred[t])
        logdet = 2.0 * np.log(np.diag(cs[0])).sum()
        loglik -= 0.5 * (
            m * _LOG_2PI + logdet + innov @ cho_solve(cs, innov, check_finite=False)
        )
    out.log_likelihood[b] = loglik
    m_s, p_s, pair = out.smoothed_means[b], out.smoothed_covs[b], out.pairwise_covs[b]
    m_s[-1], p_s[-1] = m_filt[-1], p_filt[-1]
    for t in range(n_times - 2, -1, -1):
        cp = _cho(p_pred[t + 1], "the predicted covariance")
        j = cho_solve(cp, p_filt[t], check_finite=False).T
        m_s[t] = m_filt[t] + j @ (m_s[t + 1] - m_pred[t + 1])
        p_s[t] = _sym(p_filt[t] + j @ (p_s[t + 1] - p_pred[t + 1]) @ j.T)
        pair[t + 1] = p_s[t + 1] @ j.T


def _em_block_start(y, deltas, growth_rate, process_cov, a0, q0, min_process_var):
    """Starting ``A`` and ``Sigma_w`` of :func:`em_block`: ``a0``, ``q0`` if given, else from ``y``."""
    eye = np.eye(y.shape[2])
    with np.errstate(invalid="ignore", over="ignore"):
        rates = np.diff(y, axis=1) / deltas[None, :, None]
        _check_rates(rates, deltas, y)
        has_rate = np.any(~np.isnan(rates), axis=1)
        a_init = np.where(
            has_rate, np.nanmean(np.where(has_rate[:, None], rates, 0), 1), 0
        )
        sq = np.nanmean(np.where(has_rate[:, None], rates, 0) ** 2, 1)
    a = a_init if growth_rate is None else np.array(a0)
    if process_cov is None:
        fallback = np.mean(sq) if np.mean(sq) > 0 else 1.0
        q = np.where(sq > 0, sq, fallback)[..., None] * eye + min_process_var * eye
    else:
        q = np.array(q0)
    return a, q


def _m_step_block(res, deltas, min_process_var):
    """Growth rates and process covariances maximising the expected log-likelihood."""
    ms, ps, pair = res.smoothed_means, res.smoothed_covs, res.pairwise_covs
    eye = np.eye(ms.shape[-1])
    d = deltas[None, :, None]
    rate = (ms[:, 1:] - ms[:, :-1]) / d
    cov_rate = (
        ps[:, 1:] + ps[:, :-1] - pair[:, 1:] - np.swapaxes(pair[:, 1:], -1, -2)
    ) / d[..., None] ** 2
    a_new = rate.mean(axis=1)
    dev = rate - a_new[:, None, :]
    q = cov_rate.mean(axis=1) + np.einsum("bti,btj->bij", dev, dev) / dev.shape[1]
    return a_new, _sym(q) + min_process_var * eye


def em_block(
    y,
    obs_cov,
    times,
    *,
    initial_mean,
    initial_cov,
    growth_rate=None,
    process_cov=None,
    n_iter=20,
    tol=1e-8,
    min_process_var=1e-12,
    verbose=0,
):
    """Fit ``A`` and a full ``Sigma_w`` per block by EM ([1]_ Appendix A, (5a)-(5b)).

    Parameters
    ----------
    y : array-like of shape (n_blocks, n_times, m) or (n_times, m)
        Observations.
    obs_cov : array-like of shape (n_blocks, n_times, m, m) or (n_blocks, n_times, m)
        Known observation covariances.
    times : array-like of shape (n_times,)
        Strictly increasing scan times.
    initial_mean, initial_cov : array-like
        Prior at ``times[0]``: shapes (n_blocks, m) and (n_blocks, m, m).
    growth_rate : array-like of shape (n_blocks, m) or None, default=None
        Starting ``A``; None uses the mean finite-difference rate of ``y``.
    process_cov : array-like of shape (n_blocks, m, m) or None, default=None
        Starting ``Sigma_w``; None uses a diagonal of mean squared
        finite-difference rates.
    n_iter : int, default=20
        Maximum EM iterations.
    tol : float or None, default=1e-8
        Stop when the mean per-site log-likelihood gains less than ``tol``;
        None runs all ``n_iter`` iterations.
    min_process_var : float, default=1e-12
        Jitter added to the diagonal of ``Sigma_w``.
    verbose : int, default=0
        Print the log-likelihood per iteration when positive.

    Returns
    -------
    result : Bunch
        ``growth_rate`` (n_blocks, m), ``process_cov`` (n_blocks, m, m),
        ``log_likelihood`` (list of totals), ``n_iter`` and ``smoother``.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.filtering import em_block
    >>> t = np.arange(5.0)
    >>> y = np.outer(t, [1.0, 2.0])
    >>> res = em_block(y, 0.01 * np.eye(2), t, initial_mean=np.zeros(2),
    ...                initial_cov=np.eye(2))
    >>> np.round(res.growth_rate, 1)
    array([[1., 2.]])
    """
    y, r, a0, q0, m0, p0 = _block_inputs(
        y,
        obs_cov,
        np.zeros(1) if growth_rate is None else growth_rate,
        np.zeros((1, 1)) if process_cov is None else process_cov,
        initial_mean,
        initial_cov,
    )
    n_blocks, n_times, m = y.shape
    times = _check_times(times, n_times)
    _check_em_options(n_iter, tol, n_times, min_process_var)
    deltas = np.diff(times)
    a, q = _em_block_start(y, deltas, growth_rate, process_cov, a0, q0, min_process_var)
    report = VerboseReporter("em_block", verbose)
    res = kalman_smooth_block(y, r, times, a, q, m0, p0)
    history = [float(res.log_likelihood.sum())]
    done = 0
    for it in range(n_iter):
        a, q = _m_step_block(res, deltas, min_process_var)
        res = kalman_smooth_block(y, r, times, a, q, m0, p0)
        history.append(float(res.log_likelihood.sum()))
        done = it + 1
        report(f"iteration {done}: log-likelihood {history[-1]:.6f}")
        if tol is not None and (history[-1] - history[-2]) / (n_blocks * m) < tol:
            break
    return Bunch(
        growth_rate=a, process_cov=q, log_likelihood=history, n_iter=done, smoother=res
    )
