"""Linear mixed-effects growth model (seed section 5.5.1).

The model of the seed's "Mixed-effect model" paragraph (section 5.5.1) is

.. math::

    y_{ij} = \\alpha_0 + (\\alpha_1 + b_1) t_{ij} + (\\alpha_2 + b_2) t_{ij}^2
    + \\epsilon_{ij}, \\quad \\mathbf b \\sim \\mathcal N(0, \\Sigma_b), \\quad
    \\epsilon_{ij} \\sim \\mathcal N(0, \\sigma_w^2),

for the diameter ``y`` of patient ``i`` at scan ``j``. Here it is fitted by
maximum likelihood (or REML) with the profiled deviance of Bates et al. (2015):
the fixed effects and the residual variance are profiled out in closed form, and
only the relative Cholesky factor of ``Sigma_b / sigma_w^2`` is optimised
(L-BFGS-B with the analytic gradient). Every quantity the deviance needs is a
sum over groups of small moment matrices, computed once, so an evaluation costs
``O(n_groups q^3)`` whatever the number of scans, and it is vectorised over
several response columns (the sites of a diameter curve).
"""

import numbers
import warnings

import numpy as np
import scipy.optimize
import scipy.sparse
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted, validate_data

__all__ = ["MixedEffectsGrowth"]

# powers of t carried by the random effects, per option of ``random_effects``
_RANDOM_EFFECTS = {
    "intercept": (0,),
    "slope": (1,),
    "intercept+slope": (0, 1),
    "slope+quadratic": (1, 2),
    "intercept+slope+quadratic": (0, 1, 2),
}


# --------------------------------------------------------------------------- #
# Pure functions                                                               #
# --------------------------------------------------------------------------- #


def _fixed_design(t, covariates, degree):
    """Columns ``[1, t, ..., t**degree, covariates]`` of the fixed effects."""
    powers = t[:, None] ** np.arange(degree + 1)[None, :]
    return np.hstack([powers, covariates])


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
    rows, cols = np.tril_indices(lam.shape[-1])
    return lam[:, rows, cols]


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
        Sufficient statistics from :func:`_sufficient_statistics`.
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
    return deviance, _lambda_to_theta(grad_lam), extras


def _sufficient_statistics(X_fixed, Y, group_index, n_groups, re_columns):
    """Moment sums the profiled deviance needs (computed once per fit)."""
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
    verbose=0,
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
    verbose : int, default=0

    Returns
    -------
    result : dict
        ``theta`` (S, m), ``beta`` (S, p), ``sigma2`` (S,), ``psi`` (S, q, q)
        (relative covariance), ``blup`` (S, G, q), ``beta_cov`` (S, p, p),
        ``deviance`` (S,), ``n_iter``, ``converged``.
    """
    # the model is invariant to adding X @ c to Y: fit on the OLS residuals, which
    # keeps the moment sums free of cancellation, and add the OLS fit back at the end
    beta_ols = np.linalg.lstsq(X_fixed, Y, rcond=None)[0]  # (p, S)
    Y = Y - X_fixed @ beta_ols
    stats = _sufficient_statistics(X_fixed, Y, group_index, n_groups, re_columns)
    n, p = X_fixed.shape
    q, S = len(re_columns), Y.shape[1]
    theta0 = np.tile(_lambda_to_theta(np.eye(q)[None])[0], (S, 1))
    m = theta0.shape[1]
    diag = np.zeros(m, dtype=bool)
    rows, cols = np.tril_indices(q)
    diag[rows == cols] = True
    lower = np.where(diag, 0.0, -theta_bound)
    bounds = [(lo, theta_bound) for lo in np.tile(lower, S)]

    def objective(flat):
        dev, grad, _ = profiled_deviance(flat.reshape(S, m), stats, reml=reml)
        return dev.sum() / n, grad.ravel() / n

    n_iter = [0]

    def callback(intermediate_result):
        n_iter[0] += 1
        if verbose:
            value = intermediate_result.fun * n
            print(f"[MixedEffectsGrowth] iteration {n_iter[0]}: deviance {value:.6f}")

    result = scipy.optimize.minimize(
        objective,
        theta0.ravel(),
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        callback=callback,
        options={"maxiter": max_iter, "ftol": tol, "gtol": 1e-9, "maxcor": 20},
    )
    theta = result.x.reshape(S, m)
    dev, extras = profiled_deviance(theta, stats, reml=reml, gradient=False)
    n_eff = n - p if reml else n
    sigma2 = extras["r2"] / n_eff
    lam = _theta_to_lambda(theta, q)
    psi = lam @ np.swapaxes(lam, 1, 2)
    blup = np.einsum("sgij,sgj->sgi", extras["W"], extras["u"])
    beta_cov = sigma2[:, None, None] * np.linalg.inv(extras["H"])
    return {
        "theta": theta,
        "beta": extras["beta"] + beta_ols.T,
        "sigma2": sigma2,
        "psi": psi,
        "blup": blup,
        "beta_cov": beta_cov,
        "deviance": dev,
        "n_iter": max(int(result.nit), n_iter[0]),
        "converged": bool(result.success),
        "message": str(result.message),
    }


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
    order = np.argsort(group_index, kind="stable")
    bounds = np.searchsorted(group_index[order], np.arange(n_groups + 1))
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


# --------------------------------------------------------------------------- #
# Estimator                                                                    #
# --------------------------------------------------------------------------- #


class MixedEffectsGrowth(RegressorMixin, BaseEstimator):
    """Quadratic growth curve with per-group random effects (linear mixed model).

    Fits the seed's growth model (section 5.5.1)

    ``y_ij = a0 + (a1 + b1) t_ij + (a2 + b2) t_ij^2 + e_ij``,
    ``b_i ~ N(0, Sigma_b)``, ``e_ij ~ N(0, sigma_w^2)``,

    for observations ``j`` of group (patient) ``i``, by maximum likelihood
    (``reml=False``, as in the seed) or REML. Which powers of ``t`` carry a random
    effect is chosen with ``random_effects``; the fixed effects are the
    polynomial ``1, t, ..., t**degree`` plus any further columns of ``X``.

    Parameters
    ----------
    degree : int, default=2
        Degree of the fixed-effects polynomial in ``t`` (2: the seed's quadratic).
    random_effects : {"intercept", "slope", "intercept+slope", "slope+quadratic", \
            "intercept+slope+quadratic"}, default="intercept+slope"
        Powers of ``t`` with a random effect, an unstructured ``Sigma_b`` over them.
        ``"slope+quadratic"`` is the seed's exact model (``b = [b1, b2]``);
        ``"intercept+slope"`` (the default) adds the per-patient offset that
        diameters need (see Notes).
    reml : bool, default=False
        Restricted maximum likelihood instead of maximum likelihood.
    max_iter : int, default=500
        Maximum number of L-BFGS-B iterations.
    tol : float, default=1e-10
        Relative tolerance on the deviance for stopping.
    verbose : int, default=0
        Print the deviance at each iteration when positive.

    Attributes
    ----------
    fixed_effects_ : ndarray of shape (n_fixed,) or (n_targets, n_fixed)
        ``[a0, a1, ..., a_degree, covariate coefficients]``.
    fixed_effects_cov_ : ndarray of shape (n_fixed, n_fixed) or (n_targets, ...)
        Covariance of the fixed-effects estimates, ``sigma^2 (X'V^{-1}X)^{-1}``.
    random_effects_cov_ : ndarray of shape (q, q) or (n_targets, q, q)
        ``Sigma_b``, over the powers in ``random_effects_powers_``.
    scale_ : float or ndarray of shape (n_targets,)
        Residual variance ``sigma_w^2``.
    random_effects_ : ndarray of shape (n_groups, q) or (n_targets, n_groups, q)
        Best linear unbiased predictions (BLUPs) of each seen group's ``b``.
    random_effects_powers_ : tuple of int
        Powers of ``t`` that carry the random effects.
    groups_ : ndarray of shape (n_groups,)
        Sorted labels of the groups seen in ``fit``.
    log_likelihood_ : float or ndarray of shape (n_targets,)
        Maximised log-likelihood (the REML criterion when ``reml=True``).
    aic_, bic_ : float or ndarray of shape (n_targets,)
        ``-2 log L + 2 k`` and ``-2 log L + k log n``, with ``k`` the number of
        fixed effects, covariance parameters and 1 for ``sigma_w^2``. With
        ``reml=True`` they only compare models with the same fixed effects.
    n_iter_ : int
        Number of optimiser iterations.
    n_features_in_ : int
        Number of columns of ``X`` (2 + number of covariates).

    See Also
    --------
    statsmodels.regression.mixed_linear_model.MixedLM : the same model, used as
        the test oracle.

    Notes
    -----
    ``X`` holds ``[group, t, covariates...]``: column 0 is the group label (any
    numbers, e.g. patient ids), column 1 the time, and further columns enter the
    fixed effects linearly. Predictions add a group's BLUP random effects when the
    group was seen in ``fit``, and use the fixed effects alone otherwise;
    :meth:`forecast` estimates the random effects of any group (e.g. a new patient)
    from a given history of its scans, keeping the fitted parameters.

    Fitting is the profiled-deviance method of lme4 (Bates et al. 2015): the
    fixed effects and ``sigma_w^2`` are solved in closed form for a relative
    covariance ``Sigma_b / sigma_w^2 = Lambda Lambda'``, and the lower-triangular
    ``Lambda`` is found by L-BFGS-B with the analytic gradient, starting from the
    identity (``t`` and the covariates are rescaled internally to unit root mean
    square; results are reported in the original units). The seed used MATLAB's
    ``fminsearch`` on the same likelihood (seed section 5.5.1, the equation of the
    "Mixed-effect model" paragraph, which is unnumbered). The entries of ``Lambda`` are bounded
    by 1e3, which only matters when the likelihood is unbounded (every group fitted
    exactly).

    The seed's model has random effects on ``t`` and ``t^2`` only; with ``t``
    measured from each patient's first scan that forces every patient's baseline to
    the population intercept, which does not fit diameters whose baselines differ by
    centimetres, hence the default ``"intercept+slope"`` (the model whose Chichester
    figures are quoted in the project's references). ``"slope+quadratic"`` gives the
    seed's model exactly.

    For diameter curves, pass a 2-D ``y`` of shape ``(n_scans, n_sites)``: each
    column (centerline site) gets its own fixed effects, ``Sigma_b`` and
    ``sigma_w^2`` (the seed applies the model per site), fitted together in one
    vectorised optimisation.

    References
    ----------
    Seed dissertation, chapter 5, section 5.5.1 ("Mixed-effect model").
    D. Bates, M. Maechler, B. Bolker and S. Walker, "Fitting linear mixed-effects
    models using lme4", Journal of Statistical Software 67(1), 2015.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.linear_model import MixedEffectsGrowth
    >>> rng = np.random.default_rng(0)
    >>> groups = np.repeat(np.arange(20), 5)
    >>> t = np.tile(np.arange(5.0), 20)
    >>> b = rng.normal(0, [3.0, 0.5], size=(20, 2))[groups]
    >>> y = 40 + b[:, 0] + (2 + b[:, 1]) * t + 0.1 * t**2 + rng.normal(0, 0.5, 100)
    >>> model = MixedEffectsGrowth().fit(np.column_stack([groups, t]), y)
    >>> np.round(model.fixed_effects_, 1)
    array([39.2,  2.2,  0.1])
    >>> model.predict([[0, 5.0], [99, 5.0]]).round(1)  # seen group, new group
    array([53. , 51.8])
    """

    _parameter_constraints: dict = {
        "degree": [Interval(numbers.Integral, 0, None, closed="left")],
        "random_effects": [StrOptions(set(_RANDOM_EFFECTS))],
        "reml": ["boolean"],
        "max_iter": [Interval(numbers.Integral, 1, None, closed="left")],
        "tol": [Interval(numbers.Real, 0, None, closed="neither")],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        *,
        degree=2,
        random_effects="intercept+slope",
        reml=False,
        max_iter=500,
        tol=1e-10,
        verbose=0,
    ):
        self.degree = degree
        self.random_effects = random_effects
        self.reml = reml
        self.max_iter = max_iter
        self.tol = tol
        self.verbose = verbose

    def _split(self, X):
        if X.shape[1] < 2:
            raise ValueError(
                "X must have at least 2 columns [group, t, covariates...]; got "
                f"{X.shape[1]} feature(s)."
            )
        return X[:, 0], X[:, 1], X[:, 2:]

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Fit the fixed effects, ``Sigma_b`` and ``sigma_w^2`` by (RE)ML.

        Parameters
        ----------
        X : array-like of shape (n_samples, 2 + n_covariates)
            Columns ``[group, t, covariates...]``.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Responses; each column (e.g. a centerline site) is fitted on its own.

        Returns
        -------
        self : object
            Fitted estimator.
        """
        X, y = validate_data(
            self, X, y, multi_output=True, y_numeric=True, dtype=np.float64
        )
        groups, t, covariates = self._split(X)
        powers = _RANDOM_EFFECTS[self.random_effects]
        if max(powers) > self.degree:
            raise ValueError(
                f"random_effects={self.random_effects!r} needs t**{max(powers)} in "
                f"the fixed effects, but degree={self.degree}."
            )
        Y = y.reshape(len(y), -1).astype(np.float64)
        n = X.shape[0]
        n_fixed = self.degree + 1 + covariates.shape[1]
        if n <= n_fixed:
            raise ValueError(
                f"Got {n} sample(s) for {n_fixed} fixed effects; a mixed model needs "
                "more samples than fixed effects."
            )

        # unit root-mean-square scaling of t and of the covariates
        t_scale = np.sqrt(np.mean(t**2))
        t_scale = t_scale if t_scale > 0 else 1.0
        cov_scale = np.sqrt(np.mean(covariates**2, axis=0))
        cov_scale[cov_scale == 0] = 1.0
        X_fixed = _fixed_design(t / t_scale, covariates / cov_scale, self.degree)
        col_scale = np.concatenate([t_scale ** np.arange(self.degree + 1), cov_scale])
        if np.linalg.matrix_rank(X_fixed) < n_fixed:
            raise ValueError(
                "The fixed-effects design [1, t, ..., t**degree, covariates] is rank "
                f"deficient: t needs at least degree + 1 = {self.degree + 1} distinct "
                "values and the covariates must be linearly independent."
            )

        self.groups_, group_index = np.unique(groups, return_inverse=True)
        fit = fit_mixed_effects(
            X_fixed,
            Y,
            group_index,
            len(self.groups_),
            powers,
            reml=self.reml,
            max_iter=self.max_iter,
            tol=self.tol,
            verbose=self.verbose,
        )
        if not fit["converged"]:
            warnings.warn(
                f"MixedEffectsGrowth did not converge: {fit['message']}",
                ConvergenceWarning,
                stacklevel=2,
            )

        z_scale = col_scale[list(powers)]
        beta = fit["beta"] / col_scale
        beta_cov = fit["beta_cov"] / np.outer(col_scale, col_scale)
        sigma2 = fit["sigma2"]
        re_cov = sigma2[:, None, None] * fit["psi"] / np.outer(z_scale, z_scale)
        blup = fit["blup"] / z_scale
        # ML is invariant to the column scaling; REML's log det(X'V^-1 X) is not
        deviance = fit["deviance"]
        if self.reml:
            deviance = deviance + 2.0 * np.log(col_scale).sum()
        loglik = -0.5 * deviance
        q = len(powers)
        k = n_fixed + q * (q + 1) // 2 + 1

        single = y.ndim == 1
        pick = (lambda a: a[0]) if single else (lambda a: a)
        self.fixed_effects_ = pick(beta)
        self.fixed_effects_cov_ = pick(beta_cov)
        self.random_effects_cov_ = pick(re_cov)
        self.scale_ = pick(sigma2)
        self.random_effects_ = pick(blup)
        self.random_effects_powers_ = tuple(powers)
        self.log_likelihood_ = pick(loglik)
        self.aic_ = pick(-2.0 * loglik + 2.0 * k)
        self.bic_ = pick(-2.0 * loglik + k * np.log(n))
        self.n_iter_ = fit["n_iter"]
        return self

    def predict(self, X, *, random_effects=True):
        """Predict with the fixed effects plus the group's BLUP when it was seen.

        Parameters
        ----------
        X : array-like of shape (n_samples, 2 + n_covariates)
            Columns ``[group, t, covariates...]``.
        random_effects : bool, default=True
            Add the BLUP random effects of groups seen in ``fit``; False gives the
            population (fixed-effects) curve for every row.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,) or (n_samples, n_targets)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        groups, t, covariates = self._split(X)
        X_fixed = _fixed_design(t, covariates, self.degree)
        beta = np.atleast_2d(self.fixed_effects_)  # (S, p)
        pred = X_fixed @ beta.T  # (n, S)
        if random_effects and len(self.groups_):
            idx = np.clip(
                np.searchsorted(self.groups_, groups), 0, len(self.groups_) - 1
            )
            seen = self.groups_[idx] == groups
            blup = self.random_effects_.reshape(beta.shape[0], len(self.groups_), -1)
            Z = t[:, None] ** np.asarray(self.random_effects_powers_)[None, :]
            contrib = np.einsum("nq,snq->ns", Z, blup[:, idx, :])
            pred = pred + np.where(seen[:, None], contrib, 0.0)
        return pred[:, 0] if np.ndim(self.fixed_effects_) == 1 else pred

    def forecast(self, X_history, y_history, X):
        """Predict ``X`` with each group's random effects estimated from a history.

        The fitted fixed effects, ``Sigma_b`` and ``sigma_w^2`` are kept; the random
        effects of every group in ``X_history`` (seen in ``fit`` or not) are its
        BLUPs given only ``y_history``. This forecasts a new patient's next scans
        from the earlier ones. Rows of ``X`` whose group has no history get the
        fixed effects.

        Parameters
        ----------
        X_history : array-like of shape (n_history, 2 + n_covariates)
            ``[group, t, covariates...]`` of the observed scans.
        y_history : array-like of shape (n_history,) or (n_history, n_targets)
            Their observed responses.
        X : array-like of shape (n_samples, 2 + n_covariates)
            Rows to predict.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,) or (n_samples, n_targets)
        """
        check_is_fitted(self)
        X_history = validate_data(self, X_history, reset=False, dtype=np.float64)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        beta = np.atleast_2d(self.fixed_effects_)
        S = beta.shape[0]
        y_history = np.asarray(y_history, dtype=np.float64)
        if y_history.ndim not in (1, 2) or y_history.shape[0] != len(X_history):
            raise ValueError(
                f"y_history must have one row per row of X_history ({len(X_history)}); "
                f"got shape {y_history.shape}."
            )
        y_history = y_history.reshape(len(X_history), -1)
        if y_history.shape[1] != S:
            raise ValueError(
                f"y_history has {y_history.shape[1]} target(s); the model has {S}."
            )
        if not np.all(np.isfinite(y_history)):
            raise ValueError("y_history contains NaN or infinity.")
        powers = np.asarray(self.random_effects_powers_)
        g_hist, t_hist, c_hist = self._split(X_history)
        labels, index = np.unique(g_hist, return_inverse=True)
        residuals = y_history - _fixed_design(t_hist, c_hist, self.degree) @ beta.T
        re_cov = np.reshape(self.random_effects_cov_, (S, len(powers), len(powers)))
        blup = conditional_random_effects(
            t_hist[:, None] ** powers[None, :],
            residuals,
            index,
            len(labels),
            re_cov,
            np.reshape(self.scale_, (S,)),
        )
        groups, t, covariates = self._split(X)
        pred = _fixed_design(t, covariates, self.degree) @ beta.T
        if len(labels):
            idx = np.clip(np.searchsorted(labels, groups), 0, len(labels) - 1)
            seen = labels[idx] == groups
            contrib = np.einsum(
                "nq,snq->ns", t[:, None] ** powers[None, :], blup[:, idx]
            )
            pred = pred + np.where(seen[:, None], contrib, 0.0)
        return pred[:, 0] if np.ndim(self.fixed_effects_) == 1 else pred

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags
