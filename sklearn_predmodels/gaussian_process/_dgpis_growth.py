"""Growth rate A(x) shrunk by its posterior uncertainty (DGPIS, private).

Eq. (4.8) of [1]_, ``f_t = f_{t-1} + Delta_t (A + w_t)``, observed through (4.9),
``y_t = f_t + v_t``. The EM of [1]_ (Appendix A) estimates ``A`` per site as a
free parameter; with a few scans and reconstruction noise of the order of
the growth itself that estimate is noise, and extrapolating it makes the
forecast worse than no growth at all. Here ``A`` gets a prior
``A ~ N(0, tau^2)``, ``tau^2`` chosen by the marginal likelihood of the
observations, pooled over a neighbourhood of each site; the forecast uses the
posterior mean of ``A`` (shrunk towards 0 where the data do not show growth)
and adds its posterior variance to the predictive variance.

With ``d_k = y_k - y_{k-1}`` (``k = 1..T-1``) and ``f_0`` free, the differences
are ``d = Delta A + e``, ``e ~ N(0, C)``, ``C = diag(Delta_k^2 q + r_k +
r_{k-1}) - r_k`` on the first off-diagonals (consecutive differences share an
observation). With ``a = Delta' C^-1 Delta``, ``b = Delta' C^-1 d``:

* posterior ``A | d ~ N(tau^2 b / (1 + tau^2 a), tau^2 / (1 + tau^2 a))``;
* ``log p(d | tau^2) = const - (log(1 + tau^2 a) - tau^2 b^2 / (1 + tau^2 a)) / 2``
  (matrix determinant lemma and Sherman-Morrison);

``tau^2 -> inf`` gives the generalised-least-squares rate ``b / a`` (the EM
maximiser of (5a) at fixed ``Sigma_w``), ``tau^2 = 0`` the no-growth model.

References
----------
.. [1] "Predictive Models for Robotics and Biomedical Applications",
   doctoral dissertation.
"""

import numpy as np
from scipy.ndimage import gaussian_filter

# candidate prior variances of A, in multiples of the median GLS variance 1 / a
_TAU2_GRID = np.r_[0.0, np.geomspace(1e-2, 1e4, 25)]


def drift_statistics(y, obs_var, times, process_var):
    """``a = Delta' C^-1 Delta`` and ``b = Delta' C^-1 d`` per site.

    Parameters
    ----------
    y : ndarray of shape (T, S)
        Observations (GP fields at the scans).
    obs_var : ndarray of shape (T, S)
        Their variances.
    times : ndarray of shape (T,)
        Scan times.
    process_var : ndarray of shape (S,)
        ``Sigma_w`` per site.

    Returns
    -------
    a, b : ndarray of shape (S,)
    """
    deltas = np.diff(np.asarray(times, dtype=float))
    m = len(deltas)
    d = np.diff(y, axis=0).T  # (S, m)
    r = np.asarray(obs_var, dtype=float).T  # (S, T)
    n_sites = d.shape[0]
    cov = np.zeros((n_sites, m, m))
    idx = np.arange(m)
    cov[:, idx, idx] = deltas**2 * process_var[:, None] + r[:, 1:] + r[:, :-1]
    if m > 1:
        cov[:, idx[1:], idx[:-1]] = -r[:, 1:-1]
        cov[:, idx[:-1], idx[1:]] = -r[:, 1:-1]
    rhs = np.concatenate(
        [np.broadcast_to(deltas, (n_sites, m))[..., None], d[..., None]], -1
    )
    sol = np.linalg.solve(cov, rhs)  # (S, m, 2)
    a = np.einsum("k,skj->sj", deltas, sol)
    return a[:, 0], a[:, 1]


def shrunk_growth_rate(a, b, shape, pool_sigma=1.5):
    """Posterior mean and variance of ``A`` with ``tau^2`` chosen by local likelihood.

    Parameters
    ----------
    a, b : ndarray of shape (S,)
        From :func:`drift_statistics`.
    shape : tuple of int
        Grid shape (``S = prod(shape)``).
    pool_sigma : float, default=1.5
        Standard deviation (grid sites) of the Gaussian weights that pool
        ``a`` and ``b`` (the drift evidence) and then the log-likelihood of
        each candidate ``tau^2`` over neighbouring sites.

    Returns
    -------
    mean, var, tau2 : ndarray of shape (S,)
        Posterior mean and variance of ``A`` and the chosen prior variance.
    """
    a = np.maximum(a, 1e-300)
    if pool_sigma > 0:
        # a smooth growth field: pool the evidence of neighbouring sites (a
        # local regression of the drift, Gaussian weights)
        a_pool = gaussian_filter(a.reshape(shape), pool_sigma, mode="nearest").ravel()
        b_pool = gaussian_filter(b.reshape(shape), pool_sigma, mode="nearest").ravel()
    else:
        a_pool, b_pool = a, b
    unit = float(np.median(1.0 / a_pool))
    best = np.full(a.shape, -np.inf)
    tau2 = np.zeros(a.shape)
    for c in _TAU2_GRID * unit:
        ll = -0.5 * (np.log1p(c * a_pool) - c * b_pool**2 / (1.0 + c * a_pool))
        if pool_sigma > 0:
            ll = gaussian_filter(ll.reshape(shape), pool_sigma, mode="nearest").ravel()
        better = ll > best
        best[better], tau2[better] = ll[better], c
    mean = tau2 * b_pool / (1.0 + tau2 * a_pool)
    # the variance from the site's own evidence (neighbouring fields are
    # correlated, so the pooled precision would be overconfident)
    var = tau2 / (1.0 + tau2 * a)
    return mean, var, tau2
