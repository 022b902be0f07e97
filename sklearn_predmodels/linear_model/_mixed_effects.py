"""Linear mixed-effects growth curve (dissertation section 5.5.1).

The model of the dissertation's "Mixed-effect model" paragraph (section 5.5.1) is

.. math::

    y_{ij} = \\alpha_0 + (\\alpha_1 + b_1) t_{ij} + (\\alpha_2 + b_2) t_{ij}^2
    + \\epsilon_{ij}, \\quad \\mathbf b \\sim \\mathcal N(0, \\Sigma_b), \\quad
    \\epsilon_{ij} \\sim \\mathcal N(0, \\sigma_w^2),

for the diameter ``y`` of patient ``i`` at scan ``j``. It is fitted by maximum
likelihood (or REML) with the profiled deviance of :mod:`._mixed_model`,
vectorised over several response columns (the sites of a diameter curve).
"""

import numbers

import numpy as np
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import fit_context
from ..utils._validation import validate_data
from ._group_labels import first_column, label_codes
from ._mixed_effects_base import ScaledFit, _GroupedMixedModel, check_bool
from ._mixed_model import random_effects_posterior, response_scale, robust_rms

__all__ = ["MixedEffectsGrowth"]

# powers of t carried by the random effects, per option of ``random_effects``
_RANDOM_EFFECTS = {
    "intercept": (0,),
    "slope": (1,),
    "intercept+slope": (0, 1),
    "slope+quadratic": (1, 2),
    "intercept+slope+quadratic": (0, 1, 2),
}


def _fixed_design(t, covariates, degree):
    """Columns ``[1, t, ..., t**degree, covariates]`` of the fixed effects."""
    powers = t[:, None] ** np.arange(degree + 1)[None, :]
    return np.hstack([powers, covariates])


def _check_time_range(t_scale, degree):
    log_power = degree * np.log10(t_scale)
    if not -300.0 < log_power < 300.0:
        raise ValueError(
            f"t is out of range for degree={degree}: its root mean square "
            f"{t_scale:.3g} raised to the power {degree} is not representable in "
            "float64; rescale t (e.g. to years)."
        )


def _predictive_variance(X_fixed, Z, beta_cov, scale, re_cov, post_cov, seen):
    """Variance of a new observation: residual, fixed effects, random effects.

    ``post_cov`` (S, n, q, q) is the posterior covariance of each row's random
    effects, used where ``seen``; the prior ``re_cov`` elsewhere.
    """
    var = scale[None, :] + np.einsum("np,spr,nr->ns", X_fixed, beta_cov, X_fixed)
    prior = np.einsum("nq,sqr,nr->ns", Z, re_cov, Z)
    if post_cov is None:
        return var + prior
    post = np.einsum("nq,snqr,nr->ns", Z, post_cov, Z)
    return var + np.where(seen, post, prior)


class MixedEffectsGrowth(_GroupedMixedModel):
    """Growth curve in time with per-group random effects (linear mixed model).

    The growth curve of [1]_ section 5.5.1

    ``y_ij = a0 + (a1 + b1) t_ij + (a2 + b2) t_ij^2 + e_ij``,
    ``b_i ~ N(0, Sigma_b)``, ``e_ij ~ N(0, sigma_w^2)``,

    for observations ``j`` of group (patient) ``i``; which powers of ``t`` carry
    a random effect is chosen with ``random_effects``; the fixed effects are the
    polynomial ``1, t, ..., t**degree`` plus any further columns of ``X``. To
    forecast a patient's next scan from the last ones, see
    :class:`NextScanMixedEffects`.

    Parameters
    ----------
    degree : int, default=2
        Degree of the fixed-effects polynomial in ``t`` (2: the dissertation's
        quadratic).
    random_effects : {"intercept", "slope", "intercept+slope", \
            "slope+quadratic", "intercept+slope+quadratic"}, \
            default="intercept+slope"
        Powers ``t^0, t^1, t^2`` of time that carry random effects, with an
        unstructured covariance over them; ``"slope+quadratic"`` is the exact
        model of [1]_ (``b = [b1, b2]``).
    reml : bool, default=False
        Restricted maximum likelihood instead of maximum likelihood.
    max_iter : int, default=500
        Maximum number of L-BFGS-B iterations.
    tol : float, default=1e-10
        Relative tolerance on the deviance for stopping.
    verbose : int, default=0
        Log the deviance at each iteration when positive.

    Attributes
    ----------
    fixed_effects_ : ndarray of shape (n_fixed,) or (n_targets, n_fixed)
        ``[a0, a1, ..., a_degree, covariate coefficients]``.
    fixed_effects_cov_ : ndarray of shape (n_fixed, n_fixed) or (n_targets, ...)
        Covariance of the fixed-effects estimates, ``sigma^2 (X'V^{-1}X)^{-1}``.
    random_effects_cov_ : ndarray of shape (q, q) or (n_targets, q, q)
        ``Sigma_b``, over the powers of ``random_effects``.
    scale_ : float or ndarray of shape (n_targets,)
        Residual variance ``sigma_w^2``.
    random_effects_ : ndarray of shape (n_groups, q) or (n_targets, n_groups, q)
        Best linear unbiased predictions (BLUPs) of each seen group's ``b``.
    random_effects_posterior_cov_ : ndarray of shape (n_groups, q, q) or \
            (n_targets, n_groups, q, q)
        Covariance of each seen group's ``b`` given its observations.
    random_effects_powers_ : tuple of int
        Powers of ``t`` that carry the random effects.
    groups_ : ndarray of shape (n_groups,)
        Sorted labels of the groups seen in ``fit``: float64, or an object array
        of Python numbers when float64 would merge labels (integer ids beyond
        ``2**53``).
    groups_in_X_ : bool
        Whether the groups were read from ``X[:, 0]`` (``fit`` without ``groups``).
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
    NextScanMixedEffects : The next scan given the last ones, the forecasting
        model.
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

    **Fitted state.** The output methods use the ``degree`` of the last ``fit``:
    ``set_params`` changes nothing until the next one.

    **Predictions.** ``predict`` adds a group's BLUP random effects when the
    group was seen in ``fit``, and uses the fixed effects alone otherwise;
    :meth:`forecast` estimates the random effects of any group (e.g. a new
    patient) from a given history of its scans, keeping the fitted parameters.

    **Fitting.** The profiled-deviance method of lme4 (Bates et al. 2015): the
    fixed effects and ``sigma_w^2`` are solved in closed form for a relative
    covariance ``Sigma_b / sigma_w^2 = Lambda Lambda'``, and the lower-triangular
    ``Lambda`` is found by L-BFGS-B with the analytic gradient, starting from the
    identity (``y``, ``t`` and the covariates are rescaled internally, so the fit
    is scale-free; results are reported in the original units, and a ``y`` or
    ``t`` whose variance float64 cannot hold raises a ValueError naming it).
    [1]_ used MATLAB's ``fminsearch`` on the same likelihood (section 5.5.1, the
    equation of the "Mixed-effect model" paragraph, which is unnumbered). The
    entries of ``Lambda`` are bounded by 1e3, which only matters when the
    likelihood is unbounded (every group fitted exactly).

    The model of [1]_ has random effects on ``t`` and ``t^2`` only; with ``t``
    measured from each patient's first scan that forces every patient's baseline
    to the population intercept, which does not fit diameters whose baselines
    differ by centimetres, hence the default ``"intercept+slope"``.

    For diameter curves, pass a 2-D ``y`` of shape ``(n_scans, n_sites)``: each
    column (centerline site) gets its own fixed effects, ``Sigma_b`` and
    ``sigma_w^2`` ([1]_ applies the model per site), fitted together in one
    vectorised optimisation.

    **Uncertainty.** ``forecast(..., return_std=True)`` returns the predictive SD
    of a new scan: ``sigma_w^2`` plus the variance of the group's random effects
    given its history (posterior covariance ``Sigma_b - Sigma_b Z'V^{-1}Z
    Sigma_b``) plus that of the fixed effects (their correlation with the random
    effects is neglected). ``predict(..., return_std=True)`` is the same with the
    groups' observations in ``fit`` as their history.
    ``forecast_exceedance`` and ``predict_exceedance`` turn them into the
    normal probability of exceeding a threshold.

    Sample weights: ``fit`` takes no ``sample_weight``. Weights would scale the
    residual variance per scan (``sigma_w^2 / w_i``) in the profiled likelihood;
    not implemented.

    **Limits.** The profiled likelihood needs only per-patient moment sums, so the
    cost is linear in the scans (timings against statsmodels' ``MixedLM``:
    ``benchmarks/bench_mixed_effects.py``).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation.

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

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {"_degree": lambda self: int(self.degree)}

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

    def _n_design_columns(self, n_covariates):
        return float(self.degree) + 1 + n_covariates

    # --------------------------------------------------------------------- fit

    # the shared methods, listed here so that the API page documents them
    forecast_exceedance = _GroupedMixedModel.forecast_exceedance
    predict_exceedance = _GroupedMixedModel.predict_exceedance

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, groups=None):
        """Fit the fixed effects, ``Sigma_b`` and ``sigma_w^2`` by (RE)ML.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[group, t, covariates...]``, or ``[t, covariates...]`` when
            ``groups`` is given.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Responses; each column (e.g. a centerline site) is fitted on its own.
        groups : array-like of shape (n_samples,), default=None
            Group (patient) label of each row; None reads it from ``X[:, 0]``.
            Routed by metadata routing (``set_fit_request(groups=True)``).

        Returns
        -------
        self : object
            Fitted estimator.
        """
        g, t, covariates, Y, single = self._fit_inputs(X, y, groups)
        # what the output methods use, fixed at fit (set_params changes nothing
        # until the next fit)
        self._degree = int(self.degree)
        result = self._fit_curve(g, t, covariates, Y)
        self._set_fitted(result, single=single)
        self.random_effects_powers_ = result.columns
        return self

    def _check_curve_design(self, n, n_fixed, powers):
        if max(powers) > self.degree:
            raise ValueError(
                f"random_effects={self.random_effects!r} needs t**{max(powers)} in "
                f"the fixed effects, but degree={self.degree}."
            )
        if n <= n_fixed:
            raise ValueError(
                f"Got {n} sample(s) for {n_fixed} fixed effects; a mixed model needs "
                "more samples than fixed effects."
            )

    def _fit_curve(self, g, t, covariates, Y):
        powers = _RANDOM_EFFECTS[self.random_effects]
        n = len(Y)
        n_fixed = self.degree + 1 + covariates.shape[1]
        self._check_curve_design(n, n_fixed, powers)
        y_scale = response_scale(Y)
        t_scale = float(robust_rms(t))
        _check_time_range(t_scale, self.degree)
        cov_scale = robust_rms(covariates)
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
        return ScaledFit(
            fit=fit,
            beta=fit.beta / col_scale * ys,
            beta_cov=fit.beta_cov / np.outer(col_scale, col_scale) * ys[..., None] ** 2,
            re_cov=fit.sigma2[:, None, None]
            * fit.psi
            / np.outer(z_scale, z_scale)
            * ys[..., None] ** 2,
            sigma2=fit.sigma2 * y_scale**2,
            blup=fit.blup / z_scale * ys[..., None],
            blup_cov=fit.blup_cov
            / np.outer(z_scale, z_scale)
            * ys[..., None, None] ** 2,
            columns=tuple(powers),
            log_scale=np.log(col_scale).sum(),
            y_scale=y_scale,
            n=n,
            n_fixed=n_fixed,
        )

    # ----------------------------------------------------------------- predict
    def predict(self, X, groups=None, *, random_effects=True, return_std=False):
        """Predict with the fixed effects plus the group's random effects.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[group, t, covariates...]`` (or ``[t, covariates...]`` with
            ``groups``), as in :meth:`fit`.
        groups : array-like of shape (n_samples,), default=None
            Group labels, when ``fit`` was given ``groups``. Without them such a
            model predicts the population curve.
        random_effects : bool, default=True
            Add the BLUP random effects of groups seen in ``fit``; False gives
            the population (fixed-effects) curve for every row.
        return_std : bool, default=False
            Also return the predictive standard deviation of a new observation,
            with the random effects of a seen group given its observations in
            ``fit`` (their prior for an unseen group or ``random_effects=False``).

        Returns
        -------
        y_pred : ndarray of shape (n_samples,) or (n_samples, n_targets)
        y_std : ndarray of the same shape
            Only when ``return_std`` is True.
        """
        check_is_fitted(self)
        check_bool(random_effects, "random_effects")
        check_bool(return_std, "return_std")
        raw = first_column(X) if self.groups_in_X_ else None
        X = validate_data(self, X, reset=False, dtype=np.float64)
        if not self.groups_in_X_ and groups is None:
            groups, random_effects = np.zeros(len(X)), False
        g, t, covariates = self._split(X, groups, in_X=self.groups_in_X_, raw=raw)
        # the group of each row among those seen in fit (-1: not seen)
        codes = label_codes(self.groups_, g)
        X_fixed = _fixed_design(t, covariates, self._degree)
        beta = np.atleast_2d(self.fixed_effects_)  # (S, p)
        S, G = beta.shape[0], len(self.groups_)
        pred = X_fixed @ beta.T  # (n, S)
        Z = t[:, None] ** np.asarray(self.random_effects_powers_)[None, :]
        seen, idx = codes >= 0, np.maximum(codes, 0)
        use_blup = random_effects and G > 0
        if use_blup:
            blup = self.random_effects_.reshape(S, G, -1)
            contrib = np.einsum("nq,snq->ns", Z, blup[:, idx, :])
            pred = pred + np.where(seen[:, None], contrib, 0.0)
        single = np.ndim(self.fixed_effects_) == 1
        if not return_std:
            return pred[:, 0] if single else pred
        q = Z.shape[1]
        post_cov = None
        if use_blup:
            post_cov = np.reshape(self.random_effects_posterior_cov_, (S, G, q, q))
            post_cov = post_cov[:, idx]
        std = np.sqrt(
            _predictive_variance(
                X_fixed,
                Z,
                np.reshape(self.fixed_effects_cov_, (S,) + (beta.shape[1],) * 2),
                np.reshape(self.scale_, (S,)),
                np.reshape(self.random_effects_cov_, (S, q, q)),
                post_cov,
                seen[:, None],
            )
        )
        return (pred[:, 0], std[:, 0]) if single else (pred, std)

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
        from the earlier ones. Rows of ``X`` whose group has no history get the
        fixed effects.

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
        check_bool(return_std, "return_std")
        hg, ht, hc, y_history, g, t, covariates = self._forecast_inputs(
            X_history, y_history, X, groups_history, groups
        )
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
        if not len(labels):
            var = _predictive_variance(X_fixed, Z, beta_cov, scale, re_cov, None, None)
            return mean, np.sqrt(var)
        idx = np.clip(np.searchsorted(labels, g), 0, len(labels) - 1)
        seen = (labels[idx] == g)[:, None]
        mean = mean + np.where(seen, np.einsum("nq,snq->ns", Z, post_mean[:, idx]), 0.0)
        var = _predictive_variance(
            X_fixed, Z, beta_cov, scale, re_cov, post_cov[:, idx], seen
        )
        return mean, np.sqrt(var)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags
