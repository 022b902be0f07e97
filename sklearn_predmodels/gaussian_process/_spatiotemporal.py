"""Spatio-temporal GP with the separable kernel (4.6) for DGPISRegressor (private).

All coordinates here are *scaled*: space to the unit box of the padded bounding
box, time by the span of the scans, so that the hyperparameter bounds are
relative. Hyperparameters are ``theta = log([sigma_f, sigma_t, l_1..l_d, sigma_eps])``.
"""

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular
from scipy.optimize import minimize


def unpack(theta, n_dims):
    p = np.exp(np.asarray(theta, dtype=float))
    return p[0], p[1], p[2 : 2 + n_dims], p[2 + n_dims]


def st_kernel(x1, t1, x2, t2, signal_std, time_scale, length_scales):
    """Kernel (4.6): ``sf^2 exp(-dt^2 / 2 st^2) exp(-sum_r dx_r^2 / 2 l_r^2)``."""
    d2 = np.zeros((x1.shape[0], x2.shape[0]))
    for r in range(x1.shape[1]):
        d2 += np.subtract.outer(x1[:, r], x2[:, r]) ** 2 / length_scales[r] ** 2
    d2 += np.subtract.outer(t1, t2) ** 2 / time_scale**2
    return signal_std**2 * np.exp(-0.5 * d2)


def log_marginal_likelihood(theta, x, t, y, prior_mean, eval_gradient=False):
    """Log marginal likelihood of ``y ~ N(prior_mean, K + sigma_eps^2 I)`` and its gradient."""
    n, n_dims = x.shape
    sf, st, ls, sn = unpack(theta, n_dims)
    k = st_kernel(x, t, x, t, sf, st, ls)
    c = k + (sn**2 + 1e-10) * np.eye(n)
    try:
        chol = cholesky(c, lower=True)
    except np.linalg.LinAlgError:
        return (-np.inf, np.zeros_like(theta)) if eval_gradient else -np.inf
    resid = y - prior_mean
    alpha = cho_solve((chol, True), resid)
    lml = (
        -0.5 * resid @ alpha
        - np.log(np.diag(chol)).sum()
        - 0.5 * n * np.log(2.0 * np.pi)
    )
    if not eval_gradient:
        return lml
    inner = np.outer(alpha, alpha) - cho_solve((chol, True), np.eye(n))
    grad = np.empty(len(theta))
    grad[0] = 0.5 * np.sum(inner * 2.0 * k)
    grad[1] = 0.5 * np.sum(inner * k * np.subtract.outer(t, t) ** 2 / st**2)
    for r in range(n_dims):
        dx2 = np.subtract.outer(x[:, r], x[:, r]) ** 2 / ls[r] ** 2
        grad[2 + r] = 0.5 * np.sum(inner * k * dx2)
    grad[-1] = 0.5 * np.trace(inner) * 2.0 * sn**2
    return lml, grad


def fit_hyperparameters(
    x, t, y, prior_mean, theta0, bounds, n_restarts, rng, extra_starts=()
):
    """Maximise the log marginal likelihood in ``theta`` within log-bounds (L-BFGS-B).

    Starts from ``theta0``, each of ``extra_starts`` (clipped to the bounds)
    and ``n_restarts`` random points; the highest optimum is returned.
    """

    def obj(theta):
        lml, grad = log_marginal_likelihood(theta, x, t, y, prior_mean, True)
        if not np.isfinite(lml):
            return 1e25, np.zeros_like(theta)
        return -lml, -grad

    starts = [np.asarray(theta0, dtype=float)]
    starts += [
        np.clip(np.asarray(s, float), bounds[:, 0], bounds[:, 1]) for s in extra_starts
    ]
    for _ in range(n_restarts):
        starts.append(rng.uniform(bounds[:, 0], bounds[:, 1]))
    best = None
    for start in starts:
        res = minimize(
            obj,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": 500},
        )
        if best is None or res.fun < best.fun:
            best = res
    return best.x, -best.fun


class SpatioTemporalGP:
    """Posterior of the GP (4.2)-(4.5) given observations, on grids and blocks.

    Parameters
    ----------
    x, t, y : arrays
        Scaled observation positions (p, d), times (p,) and values (p,).
    theta : array
        Log hyperparameters.
    prior_mean : float
        Constant prior mean (1 in [1]_).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """

    def __init__(self, x, t, y, theta, prior_mean):
        self.x, self.t, self.theta, self.prior_mean = x, t, theta, prior_mean
        n_dims = x.shape[1]
        self.signal_std, self.time_scale, self.length_scales, self.noise_std = unpack(
            theta, n_dims
        )
        k = st_kernel(x, t, x, t, self.signal_std, self.time_scale, self.length_scales)
        c = k + (self.noise_std**2 + 1e-10) * np.eye(len(y))
        self.chol = cholesky(c, lower=True)
        self.alpha = cho_solve((self.chol, True), y - prior_mean)
        # explicit L^{-1}: the many right-hand sides become one GEMM per chunk
        self.chol_inv = solve_triangular(self.chol, np.eye(len(y)), lower=True)

    def _axis_factors(self, axes):
        return [
            np.exp(
                -0.5
                * (np.subtract.outer(ax, self.x[:, r]) / self.length_scales[r]) ** 2
            )
            for r, ax in enumerate(axes)
        ]

    def _cross(self, factors, flat_idx, shape, tau):
        multi = np.unravel_index(flat_idx, shape)
        kx = factors[0][multi[0]]
        for r in range(1, len(factors)):
            kx = kx * factors[r][multi[r]]
        kt = np.exp(-0.5 * ((tau - self.t) / self.time_scale) ** 2)
        return self.signal_std**2 * kx * kt

    def grid_moments(self, axes, taus, chunk_size=4096):
        """Posterior mean and variance (4.5) of the field on a tensor grid per time.

        Returns arrays of shape (len(taus), n_sites); chunks of ``chunk_size``
        sites bound the memory to ``chunk_size * p`` floats.
        """
        shape = tuple(len(a) for a in axes)
        n_sites = int(np.prod(shape))
        factors = self._axis_factors(axes)
        means = np.empty((len(taus), n_sites))
        variances = np.empty((len(taus), n_sites))
        sf2 = self.signal_std**2
        for start in range(0, n_sites, chunk_size):
            idx = np.arange(start, min(start + chunk_size, n_sites))
            for s, tau in enumerate(taus):
                kstar = self._cross(factors, idx, shape, tau)
                means[s, idx] = self.prior_mean + kstar @ self.alpha
                v = kstar @ self.chol_inv.T
                variances[s, idx] = sf2 - np.einsum("ij,ij->i", v, v)
        np.maximum(variances, 1e-8 * sf2, out=variances)
        return means, variances

    def grid_mean(self, axes, tau, chunk_size=4096):
        """Posterior mean (4.5) alone on a tensor grid at one scaled time."""
        shape = tuple(len(a) for a in axes)
        n_sites = int(np.prod(shape))
        factors = self._axis_factors(axes)
        out = np.empty(n_sites)
        for start in range(0, n_sites, chunk_size):
            idx = np.arange(start, min(start + chunk_size, n_sites))
            out[idx] = (
                self.prior_mean + self._cross(factors, idx, shape, tau) @ self.alpha
            )
        return out

    def block_moments(self, axes, flat_idx, taus):
        """Posterior mean (T, m) and full covariance (T, m, m) on a block of sites."""
        shape = tuple(len(a) for a in axes)
        factors = self._axis_factors(axes)
        multi = np.unravel_index(flat_idx, shape)
        coords = np.column_stack([axes[r][multi[r]] for r in range(len(axes))])
        prior = st_kernel(
            coords,
            np.zeros(len(coords)),
            coords,
            np.zeros(len(coords)),
            self.signal_std,
            1.0,
            self.length_scales,
        )
        m = len(flat_idx)
        means = np.empty((len(taus), m))
        covs = np.empty((len(taus), m, m))
        jitter = 1e-8 * self.signal_std**2 * np.eye(m)
        for s, tau in enumerate(taus):
            kstar = self._cross(factors, flat_idx, shape, tau)
            means[s] = self.prior_mean + kstar @ self.alpha
            v = self.chol_inv @ kstar.T
            covs[s] = prior - v.T @ v + jitter
        return means, covs, prior + jitter

    def predict(self, x, t):
        """Posterior mean and variance at scattered scaled points."""
        kstar = st_kernel(
            x, t, self.x, self.t, self.signal_std, self.time_scale, self.length_scales
        )
        mean = self.prior_mean + kstar @ self.alpha
        v = solve_triangular(self.chol, kstar.T, lower=True, check_finite=False)
        var = np.maximum(self.signal_std**2 - np.einsum("ij,ij->j", v, v), 0.0)
        return mean, var
