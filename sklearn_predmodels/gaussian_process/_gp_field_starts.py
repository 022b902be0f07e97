"""Starting points and optimisation subsets of the per-feature GP fits (dissertation ch. 2).

Pure functions on arrays, used by
:class:`~sklearn_predmodels.gaussian_process.GPFieldLocalizer`:

- :func:`default_start`, the start every feature's Newton run begins from;
- :func:`screened_starts`, the best few of a grid of data-driven candidate
  starts, ranked by the profile log marginal likelihood (the dissertation's
  eq. (2.4)) in one batched evaluation per candidate, and
  :func:`needs_screened_start`, which tells where they are away from the
  default start's optimum;
- :func:`space_filling_subset`, a greedy maximin subset of the positions on
  which the hyperparameters can be optimised when there are many.

The log marginal likelihood (2.4) of a feature has several local maxima (e.g. a
long-length-scale "mostly noise" optimum next to a shorter-length-scale one);
one start finds the one whose basin holds it. Screening many candidates costs
little because, with the signal variance profiled out, a candidate's
covariance ``K_l + q I`` does not depend on the feature: one Cholesky
factorisation and one triangular solve with all the features' columns rank
the candidate for every feature at once.
"""

import numpy as np
from scipy.linalg import lapack
from sklearn.utils import check_random_state

from ._se_ard import LOG_2PI, squared_differences

# candidate length scales, as fractions of the positions' extent along each axis
LENGTH_FRACTIONS = (0.03, 0.06, 0.12, 0.25, 0.5, 1.0, 2.0)
# candidate noise-to-signal variance ratios sigma_eps^2 / sigma_f^2
NOISE_RATIOS = (0.01, 0.1, 0.5, 2.0, 10.0)
# a screened candidate this close to the default start's optimum (factors on the
# length scales and on the noise-to-signal variance ratio, half the grid's
# spacing) lies in its basin: Newton from it is skipped
_SAME_LENGTH, _SAME_RATIO = np.sqrt(2.0), np.sqrt(5.0)
# the default start: fractions of the feature's standard deviation and of the extent
_DEFAULT_SIGNAL, _DEFAULT_NOISE, _DEFAULT_LENGTH = 0.8, 0.4, 0.25


def _positive(values):
    values = np.asarray(values, dtype=float)
    return np.where(values > 0, values, 1.0)


def default_start(Z, S, lower, upper):
    """The default start ``log(0.8 std, 0.4 std, 0.25 extent_1, ..., 0.25 extent_d)``.

    Parameters
    ----------
    Z : ndarray of shape (n, m)
    S : ndarray of shape (n, d)
    lower, upper : ndarrays of shape (m, d + 2)
        Bounds on the log hyperparameters; the start is clipped into them.

    Returns
    -------
    theta0 : ndarray of shape (m, d + 2)
    """
    std = _positive(Z.std(axis=0))
    extent = _positive(np.ptp(S, axis=0))
    start = np.empty((Z.shape[1], S.shape[1] + 2))
    start[:, 0] = np.log(_DEFAULT_SIGNAL * std)
    start[:, 1] = np.log(_DEFAULT_NOISE * std)
    start[:, 2:] = np.log(_DEFAULT_LENGTH * extent)
    return np.clip(start, lower, upper)


def profile_log_likelihoods(D, Z, log_length, ratio):
    """Profile log marginal likelihood (2.4) of every feature at one candidate.

    With ``R = sigma_f^2 (K_l + q I)`` (``K_l`` the unit SE-ARD kernel (2.2),
    ``q = sigma_eps^2 / sigma_f^2``), the likelihood is maximised over
    ``sigma_f^2`` by ``z^T (K_l + q I)^-1 z / n``; the profile likelihood is
    ``-n/2 (log(2 pi sigma_f^2) + 1) - log det(K_l + q I) / 2``. ``K_l + q I`` is
    shared by the features: one Cholesky factorisation and one triangular solve
    with the ``(n, m)`` right-hand side give all ``m`` values.

    Parameters
    ----------
    D : ndarray of shape (d, n, n)
        Squared differences of the positions along each axis
        (:func:`~._se_ard.squared_differences`).
    Z : ndarray of shape (n, m)
    log_length : ndarray of shape (d,)
    ratio : float
        ``q > 0``.

    Returns
    -------
    lml : ndarray of shape (m,)
        ``-inf`` where the factorisation fails.
    log_signal_std : ndarray of shape (m,)
        The maximising ``log sigma_f``.
    """
    n = D.shape[1]
    A = np.exp(-0.5 * np.tensordot(np.exp(-2.0 * log_length), D, axes=1))
    A.reshape(n * n)[:: n + 1] += ratio
    L, info = lapack.dpotrf(A, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        return np.full(Z.shape[1], -np.inf), np.zeros(Z.shape[1])
    V, _ = lapack.dtrtrs(L, Z, lower=1)
    # a constant feature profiles to sigma_f = 0; the bounds clip its start
    s2 = np.maximum(np.einsum("nm,nm->m", V, V) / n, np.finfo(float).tiny)
    logdet = 2.0 * np.log(np.diagonal(L)).sum()
    return -0.5 * n * (np.log(s2) + LOG_2PI + 1.0) - 0.5 * logdet, 0.5 * np.log(s2)


def screened_starts(S, Z, lower, upper, n_best):
    """The ``n_best`` best candidate starts of every feature by profile likelihood.

    Candidates: every length scale ``f * extent_l`` (the same fraction ``f`` of
    :data:`LENGTH_FRACTIONS` along every axis) with every noise-to-signal
    variance ratio ``q`` of :data:`NOISE_RATIOS`, 35 in all, each with its
    profiled signal variance (:func:`profile_log_likelihoods`). The length
    scales are clipped into the bounds before the screening, the signal and
    noise standard deviations after it.

    Parameters
    ----------
    S : ndarray of shape (n, d)
    Z : ndarray of shape (n, m)
    lower, upper : ndarrays of shape (m, d + 2)
        Bounds on the log hyperparameters; the length-scale bounds are shared by
        the features (as :class:`GPFieldLocalizer` sets them).
    n_best : int
        Starts kept per feature, at most the number of candidates.

    Returns
    -------
    starts : ndarray of shape (n_best, m, d + 2)
        Best first. Fewer than ``n_best`` (but at least one) when factorisations
        failed.
    """
    n, d = S.shape
    m = Z.shape[1]
    extent = _positive(np.ptp(S, axis=0))
    D = squared_differences(S, S)
    lml, theta = [], []
    for fraction in LENGTH_FRACTIONS:
        log_length = np.clip(np.log(fraction * extent), lower[0, 2:], upper[0, 2:])
        for ratio in NOISE_RATIOS:
            value, log_sf = profile_log_likelihoods(D, Z, log_length, ratio)
            candidate = np.empty((m, d + 2))
            candidate[:, 0] = log_sf
            candidate[:, 1] = log_sf + 0.5 * np.log(ratio)
            candidate[:, 2:] = log_length
            lml.append(value)
            theta.append(np.clip(candidate, lower, upper))
    lml, theta = np.array(lml), np.array(theta)  # (c, m), (c, m, p)
    n_valid = int(np.sum(np.isfinite(lml), axis=0).min())
    n_best = max(1, min(n_best, n_valid))
    # stable sort: ties keep the grid order, so the choice is reproducible
    order = np.argsort(-lml, axis=0, kind="stable")[:n_best]
    return theta[order, np.arange(m)[None, :]]


def needs_screened_start(theta, candidates):
    """Features whose screened candidates are away from the optimum ``theta``.

    A candidate is near the optimum (in its basin, presumably) when its length
    scales are within a factor ``sqrt(2)`` of the optimum's on every axis and
    its noise-to-signal variance ratio within a factor ``sqrt(5)``: about half
    the spacing of the candidate grid, so that only the candidate nearest the
    optimum can be near it.

    Parameters
    ----------
    theta : ndarray of shape (k, d + 2)
        Optima (log hyperparameters) from the default start.
    candidates : ndarray of shape (r, k, d + 2)
        Screened starts (:func:`screened_starts`).

    Returns
    -------
    mask : ndarray of shape (k,) of bool
        True where some candidate is not near the optimum.
    """
    length_gap = np.max(np.abs(candidates[..., 2:] - theta[None, :, 2:]), axis=-1)
    log_ratio = 2.0 * (candidates[..., 1] - candidates[..., 0])
    ratio_gap = np.abs(log_ratio - 2.0 * (theta[None, :, 1] - theta[None, :, 0]))
    near = (length_gap <= np.log(_SAME_LENGTH)) & (ratio_gap <= np.log(_SAME_RATIO))
    return ~np.all(near, axis=0)


def space_filling_subset(S, n_subset, random_state=None):
    """``n_subset`` positions spread over the design by greedy maximin selection.

    The first position is drawn by ``random_state``; each next one is the
    position farthest (in coordinates scaled by the extent of each axis) from
    those already chosen (farthest-point sampling). ``O(n n_subset d)``.

    Parameters
    ----------
    S : ndarray of shape (n, d)
    n_subset : int
        ``2 <= n_subset <= n``.
    random_state : int, RandomState instance or None

    Returns
    -------
    indices : ndarray of shape (n_subset,)
        Sorted indices into the rows of ``S``.
    """
    S = np.asarray(S, dtype=float)
    U = (S - S.min(axis=0)) / _positive(np.ptp(S, axis=0))
    rng = check_random_state(random_state)
    chosen = np.empty(n_subset, dtype=int)
    chosen[0] = rng.randint(S.shape[0])
    dist = np.sum((U - U[chosen[0]]) ** 2, axis=1)
    dist[chosen[0]] = -np.inf  # never chosen twice, even among duplicate positions
    for k in range(1, n_subset):
        chosen[k] = int(np.argmax(dist))
        np.minimum(dist, np.sum((U - U[chosen[k]]) ** 2, axis=1), out=dist)
        dist[chosen[k]] = -np.inf
    return np.sort(chosen)
