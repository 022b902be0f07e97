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
import scipy.special
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import FittedSettingsMixin, fit_context
from ..utils._memory import check_memory
from ..utils._progress import log_progress
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._growth_increments import (
    conditional_columns,
    last_before,
    pair_features,
    random_effect_columns,
    random_effects_posterior,
)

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
            log_progress(
                f"[MixedEffectsGrowth] iteration {n_iter[0]}: deviance {value:.6f}"
            )

    try:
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
    except np.linalg.LinAlgError:
        raise ValueError(
            "the fixed-effect design is singular or too ill-conditioned to fit "
            f"({n} rows, {p} fixed effects, {n_groups} patients): the times in X are "
            "collinear or far apart relative to their spread (e.g. one time far from "
            "the others with a quadratic degree); lower degree, use fewer random "
            "effects, or check the times' units"
        ) from None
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
# Scaling helpers                                                              #
# --------------------------------------------------------------------------- #

# a response whose magnitude squared leaves float64's normal range cannot carry
# a variance; beyond these bounds the fit says so instead of returning 0 or inf
_Y_RANGE = (1e-150, 1e150)


def _robust_rms(values, axis=0):
    """Root mean square that neither overflows nor underflows (0 -> 1)."""
    peak = np.max(np.abs(values), axis=axis, initial=0.0)
    peak = np.where(peak > 0, peak, 1.0)
    rms = peak * np.sqrt(np.mean((values / peak) ** 2, axis=axis))
    return np.where(rms > 0, rms, 1.0)


def _response_scale(Y, name="y"):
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


def _check_time_range(t_scale, degree):
    log_power = degree * np.log10(t_scale)
    if not -300.0 < log_power < 300.0:
        raise ValueError(
            f"t is out of range for degree={degree}: its root mean square "
            f"{t_scale:.3g} raised to the power {degree} is not representable in "
            "float64; rescale t (e.g. to years)."
        )


def _identifiable_columns(X_fixed, degree, re_columns):
    """Columns of the conditional design to fit, dropping confounded ones.

    With equal intervals the offsets ``[1, x]`` are confounded with the rate terms
    ``[dt, dt x]`` (same predictions), and with two scans per group the previous
    change ``delta`` is 0 throughout: those columns are dropped (coefficient 0).
    Anything else that leaves the design rank deficient is an error.
    """
    p = X_fixed.shape[1]
    delta = 3 + degree
    for drop in ((), (0, 1), (delta,), (0, 1, delta)):
        keep = np.array([c for c in range(p) if c not in drop])
        if set(drop) & set(re_columns):
            continue
        if np.linalg.matrix_rank(X_fixed[:, keep]) == len(keep):
            return keep
    raise ValueError(
        "The conditional design [1, x, dt, dt x, ..., delta, covariates] is rank "
        "deficient: the last values must take at least degree + 1 = "
        f"{degree + 1} distinct values, the intervals must not all be 0, and the "
        "covariates must be linearly independent of them (with equal intervals, "
        "random_effects with 'intercept' is not identifiable)."
    )


def _outer(v):
    with np.errstate(over="ignore", under="ignore"):
        return np.outer(v, v)


# --------------------------------------------------------------------------- #
# Group labels                                                                 #
# --------------------------------------------------------------------------- #

# integers up to this magnitude are exact in float64
_EXACT_INT = 2**53


def _first_column(X):
    """Column 0 of ``X`` as given (before any conversion to float), or None."""
    if hasattr(X, "iloc"):  # a pandas DataFrame
        return np.asarray(X.iloc[:, 0]) if X.shape[1] else None
    if isinstance(X, np.ndarray):
        return X[:, 0] if X.ndim == 2 and X.shape[1] else None
    if hasattr(X, "toarray") or hasattr(X, "tocsr"):  # sparse: refused by validation
        return None
    try:
        arr = np.asarray(X, dtype=object)
    except (TypeError, ValueError):
        return None
    return arr[:, 0] if arr.ndim == 2 and arr.shape[1] else None


def group_labels(values, name="groups"):
    """Group labels as exact keys: a float64 array when that is exact, else objects.

    Labels are compared as labels, never rounded: integers beyond ``2**53`` that
    float64 would merge (``2**60`` and ``2**60 + 1``) are kept as Python ints in
    an object array. Labels must be finite real numbers.

    Parameters
    ----------
    values : array-like of shape (n,)
    name : str, default="groups"
        The argument's name, for the messages.

    Returns
    -------
    labels : ndarray of shape (n,)
        ``float64`` when every label is exactly a float64, else ``object``.
    """
    values = np.asarray(values)
    kind = values.dtype.kind
    if kind in "fb":
        labels = values.astype(np.float64)
        if not np.all(np.isfinite(labels)):
            raise ValueError(f"{name} contains NaN or infinity.")
        return labels
    if kind in "iu":
        if values.size == 0 or (
            int(values.min()) >= -_EXACT_INT and int(values.max()) <= _EXACT_INT
        ):
            return values.astype(np.float64)
        keys = [int(v) for v in values.tolist()]
    elif kind == "O":
        keys = []
        for v in values.tolist():
            if isinstance(v, numbers.Integral):
                keys.append(int(v))
            elif isinstance(v, numbers.Real) and np.isfinite(v):
                keys.append(float(v))
            elif isinstance(v, numbers.Real):
                raise ValueError(f"{name} contains NaN or infinity.")
            else:
                raise ValueError(
                    f"{name} must be numeric labels (e.g. patient ids); got {v!r}."
                )
    else:
        raise ValueError(
            f"{name} must be numeric labels (e.g. patient ids); got dtype "
            f"{values.dtype}."
        )
    if all(_exact_in_float(k) for k in keys):  # distinct labels stay distinct
        return np.array(keys, dtype=np.float64)
    out = np.empty(len(keys), dtype=object)
    out[:] = keys
    return out


def _exact_in_float(key):
    try:
        return float(key) == key
    except OverflowError:  # an int beyond float64's range
        return False


def label_codes(known, labels):
    """Index of each of ``labels`` in the sorted unique ``known``, -1 where absent."""
    if len(known) == 0:
        return np.full(len(labels), -1, dtype=np.int64)
    if known.dtype != object and labels.dtype != object:
        idx = np.clip(np.searchsorted(known, labels), 0, len(known) - 1)
        return np.where(known[idx] == labels, idx, -1).astype(np.int64)
    lookup = {key: i for i, key in enumerate(known.tolist())}
    return np.array([lookup.get(k, -1) for k in labels.tolist()], dtype=np.int64)


def joint_codes(first, second):
    """Integer codes of two label arrays in one shared label space."""
    both = np.concatenate([first, second])
    if both.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    _, codes = np.unique(both, return_inverse=True)
    codes = codes.ravel().astype(np.int64)
    return codes[: len(first)], codes[len(first) :]


def _normal_sf(z):
    return 0.5 * scipy.special.erfc(z / np.sqrt(2.0))


def _check_bool(value, name):
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False; got {value!r}.")


# --------------------------------------------------------------------------- #
# Estimator                                                                    #
# --------------------------------------------------------------------------- #


class MixedEffectsGrowth(
    FittedSettingsMixin, DocLinkMixin, RegressorMixin, BaseEstimator
):
    """Growth model with per-group random effects (linear mixed model).

    Two designs share one (RE)ML fitter and one interface:

    * ``design="curve"`` (the default) fits the seed's growth curve (section 5.5.1)

      ``y_ij = a0 + (a1 + b1) t_ij + (a2 + b2) t_ij^2 + e_ij``,
      ``b_i ~ N(0, Sigma_b)``, ``e_ij ~ N(0, sigma_w^2)``,

      for observations ``j`` of group (patient) ``i``; which powers of ``t`` carry
      a random effect is chosen with ``random_effects``; the fixed effects are the
      polynomial ``1, t, ..., t**degree`` plus any further columns of ``X``.
    * ``design="conditional"`` models each scan given the previous ones, the
      forecasting design:

      ``y_ij - y_i,j-1 = a0 + a1 x + (g_0 + g_1 x + ... + g_K x^K + b_i) dt_ij
      + c delta_ij + e_ij``,

      with ``dt_ij = t_ij - t_i,j-1``, ``x = y_i,j-1 - centre`` (the last value,
      centred at the training mean), ``delta_ij = y_i,j-2 - y_i,j-1`` (0 for a
      patient's second scan), ``K = degree`` and a random growth rate ``b_i`` per
      patient (by default). Growth depends on the current diameter and the
      interval, and the previous change absorbs part of the measurement error of
      the last value. Only intervals enter, so any time origin works (age or time
      since the first scan).

    Parameters
    ----------
    design : {"curve", "conditional"}, default="curve"
        The seed's population curve in time, or the next-scan model above.
    degree : int, default=2
        ``"curve"``: degree of the fixed-effects polynomial in ``t`` (2: the
        seed's quadratic). ``"conditional"``: degree of the growth rate's
        polynomial in the last value.
    random_effects : {"auto", "intercept", "slope", "intercept+slope", \
            "slope+quadratic", "intercept+slope+quadratic"}, default="auto"
        Which terms carry random effects, with an unstructured covariance over
        them. ``"curve"``: powers ``t^0, t^1, t^2`` of time; ``"auto"`` means
        ``"intercept+slope"``, ``"slope+quadratic"`` is the seed's exact model
        (``b = [b1, b2]``). ``"conditional"``: the offset ``a0`` ("intercept"), the
        growth rate (``dt``, "slope") and its dependence on the last value
        (``dt x``, "quadratic"); ``"auto"`` means ``"slope"``, a random growth
        rate.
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
        ``"curve"``: ``[a0, a1, ..., a_degree, covariate coefficients]``.
        ``"conditional"``: ``[a0, a1, g_0, ..., g_degree, c, covariate
        coefficients]`` (one target only).
    fixed_effects_cov_ : ndarray of shape (n_fixed, n_fixed) or (n_targets, ...)
        Covariance of the fixed-effects estimates, ``sigma^2 (X'V^{-1}X)^{-1}``.
    random_effects_cov_ : ndarray of shape (q, q) or (n_targets, q, q)
        ``Sigma_b``, over the terms of ``random_effects``.
    scale_ : float or ndarray of shape (n_targets,)
        Residual variance ``sigma_w^2``.
    random_effects_ : ndarray of shape (n_groups, q) or (n_targets, n_groups, q)
        Best linear unbiased predictions (BLUPs) of each seen group's ``b``
        (``"conditional"``: zero for a group with one scan).
    random_effects_powers_ : tuple of int
        ``"curve"``: powers of ``t`` that carry the random effects.
        ``"conditional"``: columns of the design (0: offset, 2: rate, 3: rate x).
    groups_ : ndarray of shape (n_groups,)
        Sorted labels of the groups seen in ``fit``: float64, or an object array
        of Python numbers when float64 would merge labels (integer ids beyond
        ``2**53``).
    groups_in_X_ : bool
        Whether the groups were read from ``X[:, 0]`` (``fit`` without ``groups``).
    last_value_centre_ : float
        ``"conditional"`` only: the centre of ``x``, the training mean of the last
        values.
    first_scan_mean_, first_scan_var_ : float
        ``"conditional"`` only: mean and variance of the groups' first scans, the
        prediction for a row without an earlier scan.
    log_likelihood_ : float or ndarray of shape (n_targets,)
        Maximised log-likelihood (the REML criterion when ``reml=True``).
    aic_, bic_ : float or ndarray of shape (n_targets,)
        ``-2 log L + 2 k`` and ``-2 log L + k log n``, with ``k`` the number of
        fixed effects, covariance parameters and 1 for ``sigma_w^2``. With
        ``reml=True`` they only compare models with the same fixed effects.
    n_iter_ : int
        Number of optimiser iterations.
    n_features_in_ : int
        Number of columns of ``X``.

    See Also
    --------
    statsmodels.regression.mixed_linear_model.MixedLM : the same model, used as
        the test oracle.

    Notes
    -----
    **Groups.** By default ``X`` holds ``[group, t, covariates...]``: column 0 is
    the group label (any numbers, e.g. patient ids), column 1 the time, and
    further columns enter the fixed effects linearly. ``fit(X, y, groups=g)``
    takes the groups separately instead; ``X`` is then ``[t, covariates...]``
    and ``predict``/``forecast`` take ``groups`` (``groups_history``) the same way.
    With ``sklearn.set_config(enable_metadata_routing=True)``,
    ``set_fit_request(groups=True)`` routes a Pipeline's or a GridSearchCV's
    ``groups`` here (the same ``groups`` that GroupKFold splits on). Labels are
    compared as labels, never rounded: they are read from ``X`` as given (before
    its conversion to float), so integer ids that float64 cannot tell apart
    (``2**60`` and ``2**60 + 1``, as ints, an object array or a DataFrame column)
    remain different patients.

    **Fitted state.** ``predict``, ``forecast`` and ``forecast_proba`` use the
    ``design`` and ``degree`` of the last ``fit``: ``set_params`` changes
    nothing until the next one.

    **Curve design.** Predictions add a group's BLUP random effects when the
    group was seen in ``fit``, and use the fixed effects alone otherwise;
    :meth:`forecast` estimates the random effects of any group (e.g. a new
    patient) from a given history of its scans, keeping the fitted parameters.
    Fitting is the profiled-deviance method of lme4 (Bates et al. 2015): the
    fixed effects and ``sigma_w^2`` are solved in closed form for a relative
    covariance ``Sigma_b / sigma_w^2 = Lambda Lambda'``, and the lower-triangular
    ``Lambda`` is found by L-BFGS-B with the analytic gradient, starting from the
    identity (``y``, ``t`` and the covariates are rescaled internally, so the fit
    is scale-free; results are reported in the original units, and a ``y`` or
    ``t`` whose variance float64 cannot hold raises a ValueError naming it). The
    seed used MATLAB's ``fminsearch`` on the same likelihood (seed section 5.5.1,
    the equation of the "Mixed-effect model" paragraph, which is unnumbered). The
    entries of ``Lambda`` are bounded by 1e3, which only matters when the
    likelihood is unbounded (every group fitted exactly).

    The seed's model has random effects on ``t`` and ``t^2`` only; with ``t``
    measured from each patient's first scan that forces every patient's baseline
    to the population intercept, which does not fit diameters whose baselines
    differ by centimetres, hence the default ``"intercept+slope"``.

    For diameter curves, pass a 2-D ``y`` of shape ``(n_scans, n_sites)``: each
    column (centerline site) gets its own fixed effects, ``Sigma_b`` and
    ``sigma_w^2`` (the seed applies the model per site), fitted together in one
    vectorised optimisation (``"curve"`` only).

    **Conditional design, measured.** On the Chichester trial (patients with >= 3
    scans, each patient's last scan forecast from the earlier ones, 5-fold
    GroupKFold, ``examples/ch5_screening_real_data.py``) the curve design loses
    to the last value and the conditional one beats it by about 12% RMSE, with
    90% intervals covering 0.94 of the held-out scans; see the user guide's
    mixed-effects page for the table. The gain comes from conditioning on the last
    value, the interval and the previous change: the patient's random growth rate
    adds 0.5% on the >= 30 mm subset (3.741 -> 3.723 mm) and nothing on the whole
    trial, where its ML variance is 0. ``predict`` in this design forecasts each
    row from the training scans of its group strictly before it (a one-step
    forecast); rows without an earlier scan get ``first_scan_mean_``.

    **Uncertainty.** ``forecast(..., return_std=True)`` returns the predictive SD
    of a new scan: ``sigma_w^2`` plus the variance of the group's random effects
    given its history (posterior covariance ``Sigma_b - Sigma_b Z'V^{-1}Z
    Sigma_b``) plus that of the fixed effects (their correlation with the random
    effects is neglected). :meth:`forecast_proba` turns it into the normal
    probability of exceeding a threshold (55 mm: the repair threshold).

    Sample weights: ``fit`` takes no ``sample_weight``. Weights would scale the
    residual variance per scan (``sigma_w^2 / w_i``) in the profiled likelihood;
    not implemented. Patients are given by ``groups`` (metadata routing) or by
    column 0 of ``X``.

    **Limits.** The profiled likelihood needs only per-patient moment sums, so the
    cost is linear in the scans: 5,000 scans of 1,000 patients fit in well under a
    second, 221 curve sites in one vectorised fit (0.3 s on dietox's 861 rows), 30-60x
    faster than statsmodels' ``MixedLM`` (``benchmarks/bench_mixed_effects.py``).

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

    The next-scan design forecasts each group's next observation from its last
    ones, with a predictive SD and an exceedance probability:

    >>> X = np.column_stack([groups, t])
    >>> nxt = MixedEffectsGrowth(design="conditional").fit(X, y)
    >>> history = [[99.0, 0.0], [99.0, 1.0], [99.0, 2.0]]
    >>> scans = [40.0, 42.0, 44.5]
    >>> mean, sd = nxt.forecast(history, scans, [[99.0, 3.0]], return_std=True)
    >>> mean.round(1), sd.round(1)
    (array([47.]), array([0.7]))
    >>> nxt.forecast_proba(history, scans, [[99.0, 3.0]], threshold=47.5).round(2)
    array([0.22])
    """

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {
        "_design": lambda self: self.design,
        "_degree": lambda self: int(self.degree),
    }

    _parameter_constraints: dict = {
        "design": [StrOptions({"curve", "conditional"})],
        "degree": [Interval(numbers.Integral, 0, None, closed="left")],
        "random_effects": [StrOptions(set(_RANDOM_EFFECTS) | {"auto"})],
        "reml": ["boolean"],
        "max_iter": [Interval(numbers.Integral, 1, None, closed="left")],
        "tol": [Interval(numbers.Real, 0, None, closed="neither")],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        *,
        design="curve",
        degree=2,
        random_effects="auto",
        reml=False,
        max_iter=500,
        tol=1e-10,
        verbose=0,
    ):
        self.design = design
        self.degree = degree
        self.random_effects = random_effects
        self.reml = reml
        self.max_iter = max_iter
        self.tol = tol
        self.verbose = verbose

    # ------------------------------------------------------------------ inputs
    def _random_effects_option(self):
        if self.random_effects != "auto":
            return self.random_effects
        return "intercept+slope" if self.design == "curve" else "slope"

    def _split(self, X, groups=None, in_X=None, name="groups", raw=None, x_name="X"):
        """``(group labels, t, covariates)`` from ``X`` (and ``groups`` when given).

        ``raw`` is column 0 of ``X`` as given (before the float conversion of
        the validation), read for exact group labels.
        """
        in_X = groups is None if in_X is None else in_X
        if in_X:
            if groups is not None:
                raise ValueError(
                    f"{name} was given, but this model was fitted with the groups "
                    "in X[:, 0]; pass X with its group column and no groups."
                )
            if X.shape[1] < 2:
                raise ValueError(
                    "X must have at least 2 columns [group, t, covariates...]; got "
                    f"{X.shape[1]} feature(s) (or pass groups= to fit)."
                )
            exact = raw is not None and np.asarray(raw).dtype.kind in "iuO"
            labels = group_labels(raw if exact else X[:, 0], f"{x_name}[:, 0]")
            return labels, X[:, 1], X[:, 2:]
        if groups is None:
            raise ValueError(
                f"this model was fitted with groups=...; pass {name} (one label "
                "per row of X) here too."
            )
        groups = np.asarray(groups)
        if groups.ndim != 1 or len(groups) != len(X):
            raise ValueError(
                f"{name} must be 1-D with one label per row of X ({len(X)}); got "
                f"shape {groups.shape}."
            )
        groups = group_labels(groups, name)
        if X.shape[1] < 1:
            raise ValueError("X must have at least 1 column [t, covariates...].")
        return groups, X[:, 0], X[:, 1:]

    def _check_design_memory(self, n_samples, n_covariates, n_targets):
        """Refuse a fixed-effects design whose moment sums exceed the memory budget."""
        extra = 1 if self.design == "curve" else 4
        p = float(self.degree) + extra + n_covariates
        # the per-row outer products X_i X_i' and X_i y_i' of the moment sums
        check_memory(
            8.0 * 2.0 * n_samples * p * (p + n_targets),
            f"the per-scan moments of {p:.3g} fixed effects (degree={self.degree}, "
            f"{n_covariates} covariate(s)) over {n_samples} scans",
            "lower degree or the number of covariate columns",
        )

    # --------------------------------------------------------------------- fit
    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, groups=None):
        """Fit the fixed effects, ``Sigma_b`` and ``sigma_w^2`` by (RE)ML.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[group, t, covariates...]``, or ``[t, covariates...]`` when
            ``groups`` is given.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Responses; each column (e.g. a centerline site) is fitted on its own
            (``design="curve"``; ``"conditional"`` takes one).
        groups : array-like of shape (n_samples,), default=None
            Group (patient) label of each row; None reads it from ``X[:, 0]``.
            Routed by metadata routing (``set_fit_request(groups=True)``).

        Returns
        -------
        self : object
            Fitted estimator.
        """
        for name in ("degree", "max_iter", "tol"):
            if isinstance(getattr(self, name), (bool, np.bool_)):
                raise TypeError(
                    f"{name} must be a number, not the bool {getattr(self, name)!r}."
                )
        raw = _first_column(X) if groups is None else None
        X, y = validate_data(
            self, X, y, multi_output=True, y_numeric=True, dtype=np.float64
        )
        # what the output methods use, fixed at fit (set_params changes nothing
        # until the next fit)
        self._design, self._degree = self.design, int(self.degree)
        self.groups_in_X_ = groups is None
        g, t, covariates = self._split(X, groups, raw=raw)
        Y = y.reshape(len(y), -1).astype(np.float64)
        self._check_design_memory(len(Y), covariates.shape[1], Y.shape[1])
        if self.design == "curve":
            result = self._fit_curve(g, t, covariates, Y)
        else:
            if Y.shape[1] != 1:
                raise ValueError(
                    "design='conditional' fits one response; got y with "
                    f"{Y.shape[1]} columns (use design='curve' for curves)."
                )
            result = self._fit_conditional(g, t, covariates, Y[:, 0])
        self._set_fitted(result, single=y.ndim == 1 or self.design != "curve")
        return self

    def _fit_curve(self, g, t, covariates, Y):
        powers = _RANDOM_EFFECTS[self._random_effects_option()]
        if max(powers) > self.degree:
            raise ValueError(
                f"random_effects={self.random_effects!r} needs t**{max(powers)} in "
                f"the fixed effects, but degree={self.degree}."
            )
        n = len(Y)
        n_fixed = self.degree + 1 + covariates.shape[1]
        if n <= n_fixed:
            raise ValueError(
                f"Got {n} sample(s) for {n_fixed} fixed effects; a mixed model needs "
                "more samples than fixed effects."
            )
        y_scale = _response_scale(Y)
        t_scale = float(_robust_rms(t))
        _check_time_range(t_scale, self.degree)
        cov_scale = _robust_rms(covariates)
        X_fixed = _fixed_design(t / t_scale, covariates / cov_scale, self.degree)
        col_scale = np.concatenate([t_scale ** np.arange(self.degree + 1), cov_scale])
        if np.linalg.matrix_rank(X_fixed) < n_fixed:
            raise ValueError(
                "The fixed-effects design [1, t, ..., t**degree, covariates] is rank "
                f"deficient: t needs at least degree + 1 = {self.degree + 1} distinct "
                "values and the covariates must be linearly independent."
            )
        self.groups_, group_index = np.unique(g, return_inverse=True)
        fit = self._optimise(
            X_fixed, Y / y_scale, group_index, len(self.groups_), powers
        )
        z_scale = col_scale[list(powers)]
        ys = y_scale[:, None]
        return {
            "fit": fit,
            "beta": fit["beta"] / col_scale * ys,
            "beta_cov": fit["beta_cov"]
            / np.outer(col_scale, col_scale)
            * ys[..., None] ** 2,
            "re_cov": fit["sigma2"][:, None, None]
            * fit["psi"]
            / np.outer(z_scale, z_scale)
            * ys[..., None] ** 2,
            "sigma2": fit["sigma2"] * y_scale**2,
            "blup": fit["blup"] / z_scale * ys[..., None],
            "powers": tuple(powers),
            "log_scale": np.log(col_scale).sum(),
            "y_scale": y_scale,
            "n": n,
            "n_fixed": n_fixed,
        }

    def _optimise(self, X_fixed, Y, group_index, n_groups, re_columns):
        fit = fit_mixed_effects(
            X_fixed,
            Y,
            group_index,
            n_groups,
            re_columns,
            reml=self.reml,
            max_iter=self.max_iter,
            tol=self.tol,
            verbose=self.verbose,
        )
        if not fit["converged"]:
            warnings.warn(
                f"MixedEffectsGrowth did not converge: {fit['message']}",
                ConvergenceWarning,
                stacklevel=4,
            )
        return fit

    def _fit_conditional(self, g, t, covariates, y):
        re_columns = random_effect_columns(self._random_effects_option(), self.degree)
        y_scale = _response_scale(y[:, None])[0]
        ys = y / y_scale
        self.groups_, group_index = np.unique(g, return_inverse=True)
        # intervals in units of their root mean square: scale-free in t
        raw = pair_features(group_index, t, ys, covariates, 0.0)
        t_scale = float(_robust_rms(raw["dt"])) if len(raw["dt"]) else 1.0
        t = t / t_scale
        last = raw["last"]
        n_fixed = 4 + self.degree + covariates.shape[1]
        if len(last) <= n_fixed:
            raise ValueError(
                f"design='conditional' learns from consecutive scans of a group: got "
                f"{len(last)} such pair(s) for {n_fixed} fixed effects; it needs more "
                "pairs than fixed effects (groups with 2 or more scans)."
            )
        centre = float(np.mean(last))
        pairs = pair_features(group_index, t, ys, covariates, centre)
        design = conditional_columns(
            pairs["x"], pairs["delta"], pairs["dt"], pairs["covariates"], self.degree
        )
        col_scale = _robust_rms(design)
        keep = _identifiable_columns(design / col_scale, self.degree, re_columns)
        kept_re = [int(np.flatnonzero(keep == c)[0]) for c in re_columns]
        pair_groups, pair_index = np.unique(pairs["group"], return_inverse=True)
        fit = self._optimise(
            design[:, keep] / col_scale[keep],
            pairs["increment"][:, None],
            pair_index,
            len(pair_groups),
            kept_re,
        )
        z_scale = col_scale[list(re_columns)]
        blup = np.zeros((1, len(self.groups_), len(re_columns)))
        blup[:, pair_groups.astype(np.int64)] = fit["blup"] / z_scale
        # dropped (confounded) columns get a coefficient of 0 and no variance
        beta = np.zeros(n_fixed)
        beta[keep] = fit["beta"][0] / col_scale[keep]
        beta_cov = np.zeros((n_fixed, n_fixed))
        beta_cov[np.ix_(keep, keep)] = fit["beta_cov"][0] / np.outer(
            col_scale[keep], col_scale[keep]
        )
        n_fixed = len(keep)
        first = np.ones(len(ys), dtype=bool)
        first[pairs["rows"]] = False
        # internal parameters, in units of y / y_scale
        self._conditional = {
            "beta": beta,
            "beta_cov": beta_cov,
            "re_cov": fit["sigma2"][0] * fit["psi"][0] / np.outer(z_scale, z_scale),
            "sigma2": float(fit["sigma2"][0]),
            "centre": centre,
            "y_scale": float(y_scale),
            "first_mean": float(np.mean(ys[first])),
            "first_var": float(np.var(ys[first])) if first.sum() > 1 else 0.0,
            # the training scans by group code (index into groups_)
            "history": (group_index.copy(), t, covariates.copy(), ys),
            "t_scale": t_scale,
        }
        # y-power of each design column: [1, x, dt x^0..x^K, delta, w]
        ypow = np.r_[0, 1, np.arange(self.degree + 1), 1, np.zeros(covariates.shape[1])]
        self._conditional["kept_columns"] = keep
        tpow = np.r_[0, 0, np.ones(self.degree + 1), 0, np.zeros(covariates.shape[1])]
        with np.errstate(over="ignore", under="ignore"):
            to_y = y_scale ** (1.0 - ypow) / t_scale**tpow
            zpow, ztpow = ypow[list(re_columns)], tpow[list(re_columns)]
            to_z = y_scale ** (1.0 - zpow) / t_scale**ztpow
        return {
            "fit": fit,
            "beta": (self._conditional["beta"] * to_y)[None],
            "beta_cov": (self._conditional["beta_cov"] * _outer(to_y))[None],
            "re_cov": (self._conditional["re_cov"] * _outer(to_z))[None],
            "sigma2": fit["sigma2"] * y_scale**2,
            "blup": blup * to_z,
            "powers": tuple(re_columns),
            "log_scale": np.log(col_scale[keep]).sum(),
            "y_scale": np.array([y_scale]),
            "n": len(pairs["rows"]),
            "n_fixed": n_fixed,
        }

    def _set_fitted(self, result, single):
        fit = result["fit"]
        n, n_fixed = result["n"], result["n_fixed"]
        n_eff = n - n_fixed if self.reml else n
        # ML is invariant to the column scaling; REML's log det(X'V^-1 X) is not;
        # scaling y by s shifts the deviance by 2 n_eff log s
        deviance = fit["deviance"] + 2.0 * n_eff * np.log(result["y_scale"])
        if self.reml:
            deviance = deviance + 2.0 * result["log_scale"]
        loglik = -0.5 * deviance
        q = len(result["powers"])
        k = n_fixed + q * (q + 1) // 2 + 1
        pick = (lambda a: a[0]) if single else (lambda a: a)
        self.fixed_effects_ = pick(result["beta"])
        self.fixed_effects_cov_ = pick(result["beta_cov"])
        self.random_effects_cov_ = pick(result["re_cov"])
        self.scale_ = pick(result["sigma2"])
        self.random_effects_ = pick(result["blup"])
        self.random_effects_powers_ = result["powers"]
        self.log_likelihood_ = pick(loglik)
        self.aic_ = pick(-2.0 * loglik + 2.0 * k)
        self.bic_ = pick(-2.0 * loglik + k * np.log(n))
        self.n_iter_ = fit["n_iter"]
        if self._design == "conditional":
            c = self._conditional
            self.last_value_centre_ = c["centre"] * c["y_scale"]
            self.first_scan_mean_ = c["first_mean"] * c["y_scale"]
            self.first_scan_var_ = c["first_var"] * c["y_scale"] ** 2

    # ----------------------------------------------------------------- predict
    def predict(self, X, groups=None, *, random_effects=True):
        """Predict with the fixed effects plus the group's random effects.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[group, t, covariates...]`` (or ``[t, covariates...]`` with
            ``groups``), as in :meth:`fit`.
        groups : array-like of shape (n_samples,), default=None
            Group labels, when ``fit`` was given ``groups``. Without them such a
            model predicts the population curve (``"curve"``).
        random_effects : bool, default=True
            ``"curve"``: add the BLUP random effects of groups seen in ``fit``;
            False gives the population (fixed-effects) curve for every row.
            ``"conditional"``: False forecasts with the random effects at 0.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,) or (n_samples, n_targets)
            ``"conditional"``: the one-step forecast of each row from the training
            scans of its group before it.
        """
        check_is_fitted(self)
        _check_bool(random_effects, "random_effects")
        raw = _first_column(X) if self.groups_in_X_ else None
        X = validate_data(self, X, reset=False, dtype=np.float64)
        if not self.groups_in_X_ and groups is None:
            if self._design == "conditional":
                raise ValueError(
                    "design='conditional' forecasts from a group's earlier scans: "
                    "pass groups (one label per row of X)."
                )
            groups, random_effects = np.zeros(len(X)), False
        g, t, covariates = self._split(X, groups, in_X=self.groups_in_X_, raw=raw)
        # the group of each row among those seen in fit (-1: not seen)
        codes = label_codes(self.groups_, g)
        if self._design == "conditional":
            hg, ht, hc, hy = self._conditional["history"]
            mean, _ = self._forecast_conditional(
                hg,
                ht,
                hc,
                hy,
                codes,
                t / self._conditional["t_scale"],
                covariates,
                random_effects=random_effects,
            )
            return mean * self._conditional["y_scale"]
        X_fixed = _fixed_design(t, covariates, self._degree)
        beta = np.atleast_2d(self.fixed_effects_)  # (S, p)
        pred = X_fixed @ beta.T  # (n, S)
        if random_effects and len(self.groups_):
            seen = codes >= 0
            idx = np.maximum(codes, 0)
            blup = self.random_effects_.reshape(beta.shape[0], len(self.groups_), -1)
            Z = t[:, None] ** np.asarray(self.random_effects_powers_)[None, :]
            contrib = np.einsum("nq,snq->ns", Z, blup[:, idx, :])
            pred = pred + np.where(seen[:, None], contrib, 0.0)
        return pred[:, 0] if np.ndim(self.fixed_effects_) == 1 else pred

    def _check_history(self, X_history, y_history):
        X_history = validate_data(self, X_history, reset=False, dtype=np.float64)
        S = np.atleast_2d(self.fixed_effects_).shape[0]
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
        return X_history, y_history

    def forecast(
        self,
        X_history,
        y_history,
        X,
        *,
        groups_history=None,
        groups=None,
        return_std=False,
    ):
        """Predict ``X`` with each group's random effects estimated from a history.

        The fitted fixed effects, ``Sigma_b`` and ``sigma_w^2`` are kept; the random
        effects of every group in ``X_history`` (seen in ``fit`` or not) are its
        BLUPs given only ``y_history``. This forecasts a new patient's next scans
        from the earlier ones. ``"curve"``: rows of ``X`` whose group has no
        history get the fixed effects. ``"conditional"``: each row is forecast
        from its group's last history scan before it; rows without one get
        ``first_scan_mean_``.

        Parameters
        ----------
        X_history : array-like of shape (n_history, n_features)
            Observed scans, columns as in :meth:`fit`.
        y_history : array-like of shape (n_history,) or (n_history, n_targets)
            Their observed responses.
        X : array-like of shape (n_samples, n_features)
            Rows to predict.
        groups_history, groups : array-like of shape (n_history,) and \
                (n_samples,), default=None
            Group labels of the history and of ``X``, when ``fit`` took
            ``groups``.
        return_std : bool, default=False
            Also return the predictive standard deviation of a new observation:
            residual, random-effect posterior and fixed-effects variance.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,) or (n_samples, n_targets)
        y_std : ndarray of the same shape
            Only when ``return_std`` is True.
        """
        check_is_fitted(self)
        _check_bool(return_std, "return_std")
        raw_history = _first_column(X_history) if self.groups_in_X_ else None
        raw = _first_column(X) if self.groups_in_X_ else None
        X_history, y_history = self._check_history(X_history, y_history)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        hg, ht, hc = self._split(
            X_history,
            groups_history,
            in_X=self.groups_in_X_,
            name="groups_history",
            raw=raw_history,
            x_name="X_history",
        )
        g, t, covariates = self._split(X, groups, in_X=self.groups_in_X_, raw=raw)
        # the history's groups and X's in one label space of integer codes
        hg, g = joint_codes(hg, g)
        if self._design == "conditional":
            s, ts = self._conditional["y_scale"], self._conditional["t_scale"]
            mean, var = self._forecast_conditional(
                hg, ht / ts, hc, y_history[:, 0] / s, g, t / ts, covariates
            )
            mean, std = mean * s, np.sqrt(var) * s
        else:
            mean, std = self._forecast_curve(hg, ht, hc, y_history, g, t, covariates)
            if np.ndim(self.fixed_effects_) == 1:
                mean, std = mean[:, 0], std[:, 0]
        return (mean, std) if return_std else mean

    def _forecast_curve(self, hg, ht, hc, y_history, g, t, covariates):
        beta = np.atleast_2d(self.fixed_effects_)
        S = beta.shape[0]
        powers = np.asarray(self.random_effects_powers_)
        labels, index = np.unique(hg, return_inverse=True)
        residuals = y_history - _fixed_design(ht, hc, self._degree) @ beta.T
        re_cov = np.reshape(self.random_effects_cov_, (S, len(powers), len(powers)))
        scale = np.reshape(self.scale_, (S,))
        post_mean, post_cov = random_effects_posterior(
            ht[:, None] ** powers[None, :], residuals, index, len(labels), re_cov, scale
        )
        X_fixed = _fixed_design(t, covariates, self._degree)
        Z = t[:, None] ** powers[None, :]
        mean = X_fixed @ beta.T
        beta_cov = np.reshape(self.fixed_effects_cov_, (S,) + (beta.shape[1],) * 2)
        var = scale[None, :] + np.einsum("np,spr,nr->ns", X_fixed, beta_cov, X_fixed)
        prior = np.einsum("nq,sqr,nr->ns", Z, re_cov, Z)
        if len(labels):
            idx = np.clip(np.searchsorted(labels, g), 0, len(labels) - 1)
            seen = (labels[idx] == g)[:, None]
            contrib = np.einsum("nq,snq->ns", Z, post_mean[:, idx])
            post = np.einsum("nq,snqr,nr->ns", Z, post_cov[:, idx], Z)
            mean = mean + np.where(seen, contrib, 0.0)
            var = var + np.where(seen, post, prior)
        else:
            var = var + prior
        return mean, np.sqrt(var)

    def _forecast_conditional(
        self, hg, ht, hc, hy, g, t, covariates, random_effects=True
    ):
        """Mean and variance in units of ``y / y_scale`` (times in ``t / t_scale``)."""
        c = self._conditional
        re_cols = list(self.random_effects_powers_)
        labels, index = np.unique(hg, return_inverse=True)
        pairs = pair_features(index, ht, hy, hc, c["centre"])
        design = conditional_columns(
            pairs["x"], pairs["delta"], pairs["dt"], pairs["covariates"], self._degree
        )
        residuals = pairs["increment"] - design @ c["beta"]
        post_mean, post_cov = random_effects_posterior(
            design[:, re_cols],
            residuals[:, None],
            pairs["group"],
            len(labels),
            c["re_cov"][None],
            np.array([c["sigma2"]]),
        )
        found, last, t_last, delta = last_before(hg, ht, hy, g, t)
        x = np.where(found, last - c["centre"], 0.0)
        dt = np.where(found, t - t_last, 0.0)
        rows = conditional_columns(x, delta, dt, covariates, self._degree)
        Z = rows[:, re_cols]
        gi = np.clip(np.searchsorted(labels, g), 0, max(len(labels) - 1, 0))
        b_mean = post_mean[0, gi] if len(labels) else np.zeros_like(Z)
        b_cov = (
            post_cov[0, gi]
            if len(labels)
            else np.broadcast_to(c["re_cov"], (len(Z),) + c["re_cov"].shape)
        )
        if not random_effects:
            b_mean = np.zeros_like(b_mean)
            b_cov = np.broadcast_to(c["re_cov"], b_cov.shape)
        mean = np.where(found, x + c["centre"], 0.0)
        mean = mean + rows @ c["beta"] + np.einsum("nq,nq->n", Z, b_mean)
        var = (
            c["sigma2"]
            + np.einsum("np,pr,nr->n", rows, c["beta_cov"], rows)
            + np.einsum("nq,nqr,nr->n", Z, b_cov, Z)
        )
        mean = np.where(found, mean, c["first_mean"])
        var = np.where(
            found, var, c["first_var"] + c["first_var"] / max(len(self.groups_), 1)
        )
        return mean, var

    def forecast_proba(
        self,
        X_history,
        y_history,
        X,
        threshold=55.0,
        *,
        groups_history=None,
        groups=None,
    ):
        """Probability that a new observation at each row of ``X`` exceeds ``threshold``.

        ``P(y > threshold) = 1 - Phi((threshold - mean) / sd)`` with the predictive
        mean and SD of :meth:`forecast` (normal predictive distribution).

        Parameters
        ----------
        X_history, y_history, X, groups_history, groups
            As in :meth:`forecast`.
        threshold : float, default=55.0
            In units of ``y``; 55 mm is the usual repair threshold for an
            abdominal aortic aneurysm.

        Returns
        -------
        proba : ndarray of shape (n_samples,) or (n_samples, n_targets)
        """
        if isinstance(threshold, (bool, np.bool_)) or not isinstance(
            threshold, numbers.Real
        ):
            raise TypeError(f"threshold must be a finite number; got {threshold!r}.")
        if not np.isfinite(threshold):
            raise ValueError(f"threshold must be a finite number; got {threshold!r}.")
        mean, std = self.forecast(
            X_history,
            y_history,
            X,
            groups_history=groups_history,
            groups=groups,
            return_std=True,
        )
        return _normal_sf(
            (threshold - mean) / np.maximum(std, 1e-300 * np.abs(mean) + 1e-300)
        )

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = self.design == "curve"
        return tags
