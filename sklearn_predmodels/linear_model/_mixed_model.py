"""The (RE)ML fitter of a linear mixed model, shared by the mixed-effects estimators.

The fixed effects and the residual variance are profiled out in closed form, and
only the relative Cholesky factor of ``Sigma_b / sigma^2`` is optimised (L-BFGS-B
with the analytic gradient), the profiled-deviance method of lme4 (Bates et al.
2015). Every quantity the deviance needs is a sum over groups of small moment
matrices, computed once, so an evaluation costs ``O(n_groups q^3)`` whatever the
number of rows, and it is vectorised over several response columns.

Also here: the posterior of each group's random effects for known parameters,
and the scaling helpers that make the fits scale-free.
"""

from typing import NamedTuple

import numpy as np
import scipy.optimize
import scipy.sparse
import scipy.special

__all__ = [
    "MixedModelFit",
    "conditional_random_effects",
    "fit_mixed_effects",
    "profiled_deviance",
    "random_effects_posterior",
    "sufficient_statistics",
]


# --------------------------------------------------------------------------- #
# Profiled deviance                                                            #
# --------------------------------------------------------------------------- #


def _group_moments(X, Y, group_index, n_groups):
    """Per-group sums ``X_g'X_g`` (G, p, p) and ``X_g'Y_g`` (G, p, S).

    One sparse group-indicator product does every group at once.
    """
    n, p = X.shape
    indicator = scipy.sparse.csr_array(
        (np.ones(n), (group_index, np.arange(n))), shape=(n_groups, n)
    )
    xx = indicator @ (X[:, :, None] * X[:, None, :]).reshape(n, p * p)
    xy = indicator @ (X[:, :, None] * Y[:, None, :]).reshape(n, -1)
    return xx.reshape(n_groups, p, p), xy.reshape(n_groups, p, Y.shape[1])


def _theta_to_lambda(theta, q):
    """Lower-triangular relative factors ``Lambda`` (S, q, q) from ``theta`` (S, m)."""
    rows, cols = np.tril_indices(q)
    lam = np.zeros((theta.shape[0], q, q))
    lam[:, rows, cols] = theta
    return lam


def _lambda_to_theta(lam):
    """Lower-triangular entries (row-major) of the factors ``lam`` (S, q, q)."""
    rows, cols = np.tril_indices(lam.shape[-1])
    return lam[:, rows, cols]


def sufficient_statistics(X_fixed, Y, group_index, n_groups, re_columns):
    """Moment sums the profiled deviance needs (computed once per fit).

    Parameters
    ----------
    X_fixed : ndarray of shape (n_samples, p)
        Fixed-effects design.
    Y : ndarray of shape (n_samples, n_responses)
    group_index : ndarray of int of shape (n_samples,)
        Group of each row, in ``range(n_groups)``.
    n_groups : int
    re_columns : sequence of int
        Columns of ``X_fixed`` that also carry a random effect (``Z``).

    Returns
    -------
    stats : dict
        ``A`` (G, q, q), ``B`` (G, q, p), ``C`` (S, G, q), ``XtX`` (1, p, p),
        ``XtY`` (S, p), ``yty`` (S,) and ``n``.
    """
    xx, xy = _group_moments(X_fixed, Y, group_index, n_groups)
    re = list(re_columns)
    return {
        "A": xx[:, re][:, :, re],  # (G, q, q)
        "B": xx[:, re, :],  # (G, q, p)
        "C": np.transpose(xy[:, re, :], (2, 0, 1)),  # (S, G, q)
        "XtX": xx.sum(axis=0)[None],  # (1, p, p)
        "XtY": xy.sum(axis=0).T,  # (S, p)
        "yty": np.einsum("ns,ns->s", Y, Y),  # (S,)
        "n": X_fixed.shape[0],
    }


def _deviance_gradient(lam, W, u, r2, H, stats, reml):
    """Gradient of the profiled deviance with respect to ``theta``."""
    A, B, n = stats["A"], stats["B"], stats["n"]
    p = B.shape[2]
    n_eff = n - p if reml else n
    # gradient w.r.t. Psi = Lambda Lambda', with E_g = (I + A_g Psi)^{-1} = I - A_g W_g
    AW = np.einsum("gij,sgjk->sgik", A, W)
    grad_psi = np.einsum("gij->ij", A)[None] - np.einsum("sgij,gjk->sik", AW, A)
    eu = u - np.einsum("sgij,sgj->sgi", AW, u)
    grad_psi = grad_psi - (n_eff / r2)[:, None, None] * np.einsum(
        "sgi,sgj->sij", eu, eu
    )
    if reml:
        eb = B[None] - np.einsum("sgij,gjp->sgip", AW, B)  # (S, G, q, p)
        h_inv = np.linalg.inv(H)
        grad_psi = grad_psi - np.einsum("sgip,spr,sgjr->sij", eb, h_inv, eb)
    grad_lam = 2.0 * np.einsum("sij,sjk->sik", grad_psi, lam)
    return _lambda_to_theta(grad_lam)


def profiled_deviance(theta, stats, reml=False, gradient=True):
    """Profiled deviance ``-2 log L`` of the linear mixed model, per response.

    The random effects of group ``g`` have covariance ``sigma^2 Lambda Lambda'``;
    ``beta`` and ``sigma^2`` are profiled out (Bates et al. 2015, eqs. 32-41).
    With ``A_g = Z_g'Z_g``, ``B_g = Z_g'X_g``, ``c_g = Z_g'y_g`` and
    ``W_g = Lambda (I + Lambda'A_g Lambda)^{-1} Lambda'``:
    ``H = X'X - sum B_g'W_g B_g`` (this is ``X'V^{-1}X`` times ``sigma^2``),
    ``r^2 = y'V^{-1}y - (X'V^{-1}y)' H^{-1} (X'V^{-1}y)`` (times ``sigma^2``) and

    * ML: ``n (1 + log(2 pi r^2 / n)) + sum_g log det(I + Lambda'A_g Lambda)``,
    * REML: ``(n - p)(1 + log(2 pi r^2 / (n - p))) + sum_g log det(...) + log det H``.

    Parameters
    ----------
    theta : ndarray of shape (n_responses, q * (q + 1) / 2)
        Lower-triangular entries (row-major) of each response's ``Lambda``.
    stats : dict
        Sufficient statistics from :func:`sufficient_statistics`.
    reml : bool, default=False
        Restricted instead of full maximum likelihood.
    gradient : bool, default=True
        Also return the gradient with respect to ``theta``.

    Returns
    -------
    deviance : ndarray of shape (n_responses,)
    grad : ndarray of shape (n_responses, q * (q + 1) / 2)
        Only when ``gradient`` is True.
    extras : dict
        ``beta`` (S, p), ``r2`` (S,), ``H`` (S, p, p), ``W`` (S, G, q, q), ``u`` (S, G, q).
    """
    A, B, C = stats["A"], stats["B"], stats["C"]
    XtX, XtY, yty, n = stats["XtX"], stats["XtY"], stats["yty"], stats["n"]
    q, p = B.shape[1], B.shape[2]
    lam = _theta_to_lambda(np.atleast_2d(theta), q)  # (S, q, q)
    eye_q = np.eye(q)

    # M_g = I + Lambda' A_g Lambda, SPD, (S, G, q, q)
    M = eye_q + np.einsum("sji,gjk,skl->sgil", lam, A, lam)
    chol = np.linalg.cholesky(M)
    logdet_m = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(axis=(1, 2))
    # W_g = Lambda M_g^{-1} Lambda'
    lam_t = np.broadcast_to(np.swapaxes(lam, 1, 2)[:, None], M.shape)
    W = np.einsum("sij,sgjk->sgik", lam, np.linalg.solve(M, lam_t))

    H = XtX - np.einsum("gip,sgij,gjr->spr", B, W, B)
    WC = np.einsum("sgij,sgj->sgi", W, C)
    xvy = XtY - np.einsum("gip,sgi->sp", B, WC)
    yvy = yty - np.einsum("sgi,sgi->s", C, WC)
    beta = np.linalg.solve(H, xvy[..., None])[..., 0]
    r2 = yvy - np.einsum("sp,sp->s", beta, xvy)
    r2 = np.maximum(r2, 1e-300 + 1e-14 * np.abs(yty))

    n_eff = n - p if reml else n
    deviance = n_eff * (1.0 + np.log(2.0 * np.pi * r2 / n_eff)) + logdet_m
    if reml:
        deviance = deviance + np.linalg.slogdet(H)[1]

    u = C - np.einsum("gip,sp->sgi", B, beta)
    extras = {"beta": beta, "r2": r2, "H": H, "W": W, "u": u}
    if not gradient:
        return deviance, extras
    return deviance, _deviance_gradient(lam, W, u, r2, H, stats, reml), extras


# --------------------------------------------------------------------------- #
# Fitter                                                                       #
# --------------------------------------------------------------------------- #


class MixedModelFit(NamedTuple):
    """Result of :func:`fit_mixed_effects`, in the units of the design it was given.

    ``S`` responses, ``p`` fixed effects, ``q`` random effects, ``G`` groups.
    """

    theta: np.ndarray  #: (S, q (q + 1) / 2) relative Cholesky factor entries
    beta: np.ndarray  #: (S, p) fixed effects
    sigma2: np.ndarray  #: (S,) residual variance
    psi: np.ndarray  #: (S, q, q) relative covariance ``Sigma_b / sigma^2``
    blup: np.ndarray  #: (S, G, q) random effects given the data (BLUPs)
    blup_cov: np.ndarray  #: (S, G, q, q) their posterior covariance
    beta_cov: np.ndarray  #: (S, p, p) covariance of the fixed effects
    deviance: np.ndarray  #: (S,) minimised deviance
    n_iter: int
    converged: bool
    message: str


class _DevianceObjective:
    """Summed deviance per row and its gradient, for L-BFGS-B; counts iterations."""

    def __init__(self, stats, reml, shape, report):
        self.stats, self.reml, self.shape, self.report = stats, reml, shape, report
        self.n_iter = 0

    def __call__(self, flat):
        dev, grad, _ = profiled_deviance(
            flat.reshape(self.shape), self.stats, reml=self.reml
        )
        n = self.stats["n"]
        return dev.sum() / n, grad.ravel() / n

    def callback(self, intermediate_result):
        self.n_iter += 1
        if self.report is not None:
            value = intermediate_result.fun * self.stats["n"]
            self.report(f"iteration {self.n_iter}: deviance {value:.6f}")


def _start_and_bounds(q, n_responses, theta_bound):
    """Identity start ``(S, m)`` and L-BFGS-B bounds (diagonal entries >= 0)."""
    theta0 = np.tile(_lambda_to_theta(np.eye(q)[None])[0], (n_responses, 1))
    m = theta0.shape[1]
    diag = np.zeros(m, dtype=bool)
    rows, cols = np.tril_indices(q)
    diag[rows == cols] = True
    lower = np.where(diag, 0.0, -theta_bound)
    bounds = [(lo, theta_bound) for lo in np.tile(lower, n_responses)]
    return theta0, bounds


def _singular_design_error(n, p, n_groups):
    return ValueError(
        "the fixed-effect design is singular or too ill-conditioned to fit "
        f"({n} rows, {p} fixed effects, {n_groups} patients): the times in X are "
        "collinear or far apart relative to their spread (e.g. one time far from "
        "the others with a quadratic degree); lower degree, use fewer random "
        "effects, or check the times' units"
    )


def fit_mixed_effects(
    X_fixed,
    Y,
    group_index,
    n_groups,
    re_columns,
    *,
    reml=False,
    max_iter=500,
    tol=1e-10,
    theta_bound=1e3,
    report=None,
):
    """Fit a linear mixed model with random effects on columns ``re_columns``.

    Every response column of ``Y`` gets its own fixed effects, random-effects
    covariance and residual variance; the fits are independent but optimised
    together in one vectorised L-BFGS-B problem (the deviances add up).

    Parameters
    ----------
    X_fixed : ndarray of shape (n_samples, p)
        Fixed-effects design (well scaled: callers scale the columns).
    Y : ndarray of shape (n_samples, n_responses)
    group_index : ndarray of int of shape (n_samples,)
        Group of each row, in ``range(n_groups)``.
    n_groups : int
    re_columns : sequence of int
        Columns of ``X_fixed`` that also carry a random effect (``Z``).
    reml : bool, default=False
    max_iter : int, default=500
    tol : float, default=1e-10
        Relative tolerance on the deviance (L-BFGS-B ``ftol``).
    theta_bound : float, default=1e3
        Bound on the entries of the relative factor, which keeps the fit finite
        when the likelihood is unbounded (groups fitted exactly).
    report : callable or None, default=None
        Called as ``report(message)`` at every iteration with the deviance
        (e.g. a :class:`~sklearn_predmodels.utils._progress.VerboseReporter`).

    Returns
    -------
    result : MixedModelFit
    """
    # the model is invariant to adding X @ c to Y: fit on the OLS residuals, which
    # keeps the moment sums free of cancellation, and add the OLS fit back at the end
    beta_ols = np.linalg.lstsq(X_fixed, Y, rcond=None)[0]  # (p, S)
    Y = Y - X_fixed @ beta_ols
    stats = sufficient_statistics(X_fixed, Y, group_index, n_groups, re_columns)
    n, p = X_fixed.shape
    q, S = len(re_columns), Y.shape[1]
    theta0, bounds = _start_and_bounds(q, S, theta_bound)
    objective = _DevianceObjective(stats, reml, theta0.shape, report)
    try:
        result = scipy.optimize.minimize(
            objective,
            theta0.ravel(),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            callback=objective.callback,
            options={"maxiter": max_iter, "ftol": tol, "gtol": 1e-9, "maxcor": 20},
        )
        theta = result.x.reshape(theta0.shape)
        dev, extras = profiled_deviance(theta, stats, reml=reml, gradient=False)
    except np.linalg.LinAlgError:
        raise _singular_design_error(n, p, n_groups) from None
    n_eff = n - p if reml else n
    sigma2 = extras["r2"] / n_eff
    lam = _theta_to_lambda(theta, q)
    return MixedModelFit(
        theta=theta,
        beta=extras["beta"] + beta_ols.T,
        sigma2=sigma2,
        psi=lam @ np.swapaxes(lam, 1, 2),
        blup=np.einsum("sgij,sgj->sgi", extras["W"], extras["u"]),
        # Var(b_g | y_g) = sigma^2 Lambda (I + Lambda' Z_g'Z_g Lambda)^{-1} Lambda'
        blup_cov=sigma2[:, None, None, None] * extras["W"],
        beta_cov=sigma2[:, None, None] * np.linalg.inv(extras["H"]),
        deviance=dev,
        n_iter=max(int(result.nit), objective.n_iter),
        converged=bool(result.success),
        message=str(result.message),
    )


# --------------------------------------------------------------------------- #
# Random effects for known parameters                                          #
# --------------------------------------------------------------------------- #


def _group_rows(group_index, n_groups):
    """Rows of each group: ``order[bounds[g]:bounds[g + 1]]``."""
    order = np.argsort(group_index, kind="stable")
    bounds = np.searchsorted(group_index[order], np.arange(n_groups + 1))
    return order, bounds


def conditional_random_effects(Z, residuals, group_index, n_groups, re_cov, scale):
    """BLUPs ``b_g = Sigma_b Z_g' (Z_g Sigma_b Z_g' + sigma^2 I)^{-1} r_g`` per group.

    The random effects of each group given its observations, for known
    parameters (the fitted ones, or published ones such as the MASS model).

    Parameters
    ----------
    Z : ndarray of shape (n_samples, q)
        Random-effects design of the observed rows.
    residuals : ndarray of shape (n_samples, n_responses)
        Observations minus the fixed-effects prediction.
    group_index : ndarray of int of shape (n_samples,)
    n_groups : int
    re_cov : ndarray of shape (n_responses, q, q)
        ``Sigma_b`` of each response.
    scale : ndarray of shape (n_responses,)
        Residual variance ``sigma^2`` of each response.

    Returns
    -------
    blup : ndarray of shape (n_responses, n_groups, q)
        Zero for groups without observations.
    """
    S, q = residuals.shape[1], Z.shape[1]
    blup = np.zeros((S, n_groups, q))
    order, bounds = _group_rows(group_index, n_groups)
    for g in range(n_groups):
        rows = order[bounds[g] : bounds[g + 1]]
        if len(rows) == 0:
            continue
        Zg = Z[rows]  # (m, q)
        V = np.einsum("mi,sij,nj->smn", Zg, re_cov, Zg)
        V = V + scale[:, None, None] * np.eye(len(rows))
        alpha = np.linalg.solve(V, residuals[rows].T[..., None])[..., 0]  # (S, m)
        blup[:, g] = np.einsum("sij,mj,sm->si", re_cov, Zg, alpha)
    return blup


def random_effects_posterior(Z, residuals, group_index, n_groups, re_cov, scale):
    """Posterior mean and covariance of each group's random effects.

    ``b_g | r_g ~ N(Sigma Z_g' V_g^{-1} r_g, Sigma - Sigma Z_g' V_g^{-1} Z_g Sigma)``
    with ``V_g = Z_g Sigma Z_g' + sigma^2 I``, for known ``Sigma`` and ``sigma^2``.

    Parameters
    ----------
    Z : ndarray of shape (n, q)
    residuals : ndarray of shape (n, S)
    group_index : ndarray of int of shape (n,)
    n_groups : int
    re_cov : ndarray of shape (S, q, q)
    scale : ndarray of shape (S,)

    Returns
    -------
    mean : ndarray of shape (S, n_groups, q)
        Zero for groups without rows.
    cov : ndarray of shape (S, n_groups, q, q)
        ``re_cov`` for groups without rows.
    """
    S, q = residuals.shape[1], Z.shape[1]
    mean = np.zeros((S, n_groups, q))
    cov = np.broadcast_to(re_cov[:, None], (S, n_groups, q, q)).copy()
    order, bounds = _group_rows(group_index, n_groups)
    for g in range(n_groups):
        rows = order[bounds[g] : bounds[g + 1]]
        if len(rows) == 0:
            continue
        Zg = Z[rows]
        sz = np.einsum("sij,mj->sim", re_cov, Zg)  # Sigma Z' (S, q, m)
        V = np.einsum("mi,sin->smn", Zg, sz) + scale[:, None, None] * np.eye(len(rows))
        alpha = np.linalg.solve(V, residuals[rows].T[..., None])[..., 0]
        mean[:, g] = np.einsum("sim,sm->si", sz, alpha)
        gain = np.linalg.solve(V, np.swapaxes(sz, 1, 2))  # V^-1 Z Sigma (S, m, q)
        cov[:, g] = re_cov - np.einsum("sim,smj->sij", sz, gain)
    return mean, cov


# --------------------------------------------------------------------------- #
# Scaling and probabilities                                                    #
# --------------------------------------------------------------------------- #

# a response whose magnitude squared leaves float64's normal range cannot carry
# a variance; beyond these bounds the fit says so instead of returning 0 or inf
_Y_RANGE = (1e-150, 1e150)


def robust_rms(values, axis=0):
    """Root mean square that neither overflows nor underflows (0 -> 1)."""
    peak = np.max(np.abs(values), axis=axis, initial=0.0)
    peak = np.where(peak > 0, peak, 1.0)
    rms = peak * np.sqrt(np.mean((values / peak) ** 2, axis=axis))
    return np.where(rms > 0, rms, 1.0)


def response_scale(Y, name="y"):
    """Largest ``|y|`` per column, checked to keep ``y**2`` representable."""
    peak = np.max(np.abs(Y), axis=0, initial=0.0)
    bad = (peak > _Y_RANGE[1]) | ((peak > 0) & (peak < _Y_RANGE[0]))
    if np.any(bad):
        raise ValueError(
            f"{name} is out of range: max |{name}| = {peak[bad][0]:.3g}, but "
            f"variances of {name} must be representable in float64, which needs "
            f"{_Y_RANGE[0]:g} <= max |{name}| <= {_Y_RANGE[1]:g}; rescale {name} "
            "(e.g. to millimetres) before fitting."
        )
    return np.where(peak > 0, peak, 1.0)


def outer(v):
    """``np.outer(v, v)`` with over- and underflow left silent."""
    with np.errstate(over="ignore", under="ignore"):
        return np.outer(v, v)


def normal_sf(z):
    """Standard normal survival function ``1 - Phi(z)``."""
    return 0.5 * scipy.special.erfc(z / np.sqrt(2.0))
