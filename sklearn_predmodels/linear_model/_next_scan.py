"""Next-scan linear mixed model: a patient's next observation given the last ones."""

import numbers
from typing import NamedTuple

import numpy as np
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import fit_context
from ..utils._validation import validate_data
from ._group_labels import first_column, label_codes
from ._growth_increments import (
    RANDOM_EFFECTS_OPTIONS,
    conditional_columns,
    identifiable_columns,
    last_before,
    pair_features,
    random_effect_columns,
)
from ._mixed_effects_base import ScaledFit, _GroupedMixedModel, check_bool
from ._mixed_model import (
    outer,
    random_effects_posterior,
    response_scale,
    robust_rms,
)

__all__ = ["NextScanMixedEffects"]


class _PairDesign(NamedTuple):
    """The consecutive-scan pairs of a fit and their scaled design."""

    pairs: dict  # from pair_features, times in units of t_scale
    design: np.ndarray  # conditional_columns of the pairs
    col_scale: np.ndarray  # root mean square of each design column
    keep: np.ndarray  # identifiable columns
    centre: float  # training mean of the last values (in units of y_scale)
    t_scale: float  # root mean square of the intervals


class _NextScanState(NamedTuple):
    """Parameters the output methods use, in units of ``y / y_scale`` and
    ``t / t_scale``."""

    beta: np.ndarray
    beta_cov: np.ndarray
    re_cov: np.ndarray
    sigma2: float
    centre: float
    y_scale: float
    t_scale: float
    first_mean: float
    first_var: float
    history: tuple  # (group index, t, covariates, y) of the training scans


class NextScanMixedEffects(_GroupedMixedModel):
    """Forecast each group's next observation from its last ones (mixed model).

    For consecutive scans ``j - 1 -> j`` of group (patient) ``i``:

    ``y_ij - y_i,j-1 = a0 + a1 x + (g_0 + g_1 x + ... + g_K x^K + b_i) dt_ij
    + c delta_ij + e_ij``,

    with ``dt_ij = t_ij - t_i,j-1``, ``x = y_i,j-1 - centre`` (the last value,
    centred at the training mean), ``delta_ij = y_i,j-2 - y_i,j-1`` (0 for a
    patient's second scan), ``K = degree``, a random growth rate ``b_i`` per
    patient (by default) and ``e_ij ~ N(0, sigma^2)``. Growth depends on the
    current value and the interval, and the previous change absorbs part of the
    measurement error of the last value. Only intervals enter, so any time origin
    works (age or time since the first scan). It is the same linear mixed model as
    :class:`MixedEffectsGrowth` on the design of consecutive pairs, fitted by the
    same profiled (RE)ML.

    Parameters
    ----------
    degree : int, default=2
        Degree ``K`` of the growth rate's polynomial in the last value ``x``.
    random_effects : {"offset", "rate", "offset+rate", "rate+rate_x", \
            "offset+rate+rate_x"}, default="rate"
        Terms that carry random effects, with an unstructured covariance over
        them: the offset ``a0``, the growth rate (the ``dt`` column) and the
        rate's dependence on the last value (the ``dt x`` column, ``rate_x``).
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
    fixed_effects_ : ndarray of shape (4 + degree + n_covariates,)
        ``[a0, a1, g_0, ..., g_degree, c, covariate coefficients]``; a column
        confounded by the data (below) has coefficient 0.
    fixed_effects_cov_ : ndarray of shape (n_fixed, n_fixed)
        Covariance of the fixed-effects estimates, ``sigma^2 (X'V^{-1}X)^{-1}``.
    random_effects_cov_ : ndarray of shape (q, q)
        Covariance of the random effects, over the terms of ``random_effects``.
    scale_ : float
        Residual variance ``sigma^2`` of an increment.
    random_effects_ : ndarray of shape (n_groups, q)
        BLUPs of each seen group's random effects (zero for a group with one
        scan).
    random_effects_posterior_cov_ : ndarray of shape (n_groups, q, q)
        Their covariance given the group's pairs (the prior for a group with one
        scan).
    random_effects_columns_ : tuple of int
        Columns of the design with a random effect (0: offset, 2: rate,
        3: rate x).
    groups_ : ndarray of shape (n_groups,)
        Sorted labels of the groups seen in ``fit`` (as in
        :class:`MixedEffectsGrowth`).
    groups_in_X_ : bool
        Whether the groups were read from ``X[:, 0]`` (``fit`` without ``groups``).
    last_value_centre_ : float
        The centre of ``x``, the training mean of the last values.
    first_scan_mean_, first_scan_var_ : float
        Mean and variance of the groups' first scans, the prediction for a row
        without an earlier scan.
    log_likelihood_ : float
        Maximised log-likelihood of the increments (the REML criterion when
        ``reml=True``).
    aic_, bic_ : float
        ``-2 log L + 2 k`` and ``-2 log L + k log n``, ``k`` counting the fitted
        fixed effects, covariance parameters and 1 for ``sigma^2``.
    n_iter_ : int
        Number of optimiser iterations.
    n_features_in_ : int
        Number of columns of ``X``.

    See Also
    --------
    MixedEffectsGrowth : The growth curve in time of [1]_ section 5.5.1.

    Notes
    -----
    ``X`` and ``groups`` are read as in :class:`MixedEffectsGrowth`: ``X`` is
    ``[group, t, covariates...]``, or ``[t, covariates...]`` with
    ``fit(X, y, groups=g)``. The model learns from consecutive scans, so the
    groups need at least two scans each to contribute, and more pairs than fixed
    effects overall. One response only (curves: :class:`MixedEffectsGrowth`).

    With equal intervals the offsets ``[1, x]`` are confounded with the rate
    terms ``[dt, dt x]``, and with two scans per group ``delta`` is 0 throughout:
    those coefficients are then fixed at 0 (same predictions). ``y`` and the
    intervals are rescaled internally, so the fit is scale-free.

    ``forecast`` uses each row's last history scan before it and the group's
    posterior random effects given all its history pairs; ``predict`` is the
    one-step forecast of each row from the training scans of its group strictly
    before it. Rows without an earlier scan get ``first_scan_mean_`` (variance
    ``first_scan_var_`` plus that of its mean).

    **Uncertainty.** ``return_std=True`` gives the predictive SD of a new scan:
    ``sigma^2`` plus the variance of the group's random effects given its history
    plus that of the fixed effects (their correlation with the random effects is
    neglected). ``forecast_exceedance`` and ``predict_exceedance`` turn
    it into the normal probability of exceeding a threshold. Measured forecasts
    on the Chichester screening trial are in the user guide's mixed-effects page.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.linear_model import NextScanMixedEffects
    >>> rng = np.random.default_rng(0)
    >>> groups = np.repeat(np.arange(20), 5)
    >>> t = np.tile(np.arange(5.0), 20)
    >>> b = rng.normal(0, [3.0, 0.5], size=(20, 2))[groups]
    >>> y = 40 + b[:, 0] + (2 + b[:, 1]) * t + 0.1 * t**2 + rng.normal(0, 0.5, 100)
    >>> model = NextScanMixedEffects().fit(np.column_stack([groups, t]), y)
    >>> history = [[99.0, 0.0], [99.0, 1.0], [99.0, 2.0]]
    >>> scans = [40.0, 42.0, 44.5]
    >>> mean, sd = model.forecast(history, scans, [[99.0, 3.0]], return_std=True)
    >>> mean.round(1), sd.round(1)
    (array([47.]), array([0.7]))
    >>> model.forecast_exceedance(history, scans, [[99.0, 3.0]], 47.5).round(2)
    array([0.22])
    """

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {"_degree": lambda self: int(self.degree)}

    _parameter_constraints: dict = {
        "degree": [Interval(numbers.Integral, 0, None, closed="left")],
        "random_effects": [StrOptions(set(RANDOM_EFFECTS_OPTIONS))],
        "reml": ["boolean"],
        "max_iter": [Interval(numbers.Integral, 1, None, closed="left")],
        "tol": [Interval(numbers.Real, 0, None, closed="neither")],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        *,
        degree=2,
        random_effects="rate",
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
        return float(self.degree) + 4 + n_covariates

    # --------------------------------------------------------------------- fit

    # the shared methods, listed here so that the API page documents them
    forecast_exceedance = _GroupedMixedModel.forecast_exceedance
    predict_exceedance = _GroupedMixedModel.predict_exceedance

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, groups=None):
        """Fit the fixed effects, random-effects covariance and ``sigma^2`` by (RE)ML.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[group, t, covariates...]``, or ``[t, covariates...]`` when
            ``groups`` is given.
        y : array-like of shape (n_samples,)
            The observations (one response).
        groups : array-like of shape (n_samples,), default=None
            Group (patient) label of each row; None reads it from ``X[:, 0]``.
            Routed by metadata routing (``set_fit_request(groups=True)``).

        Returns
        -------
        self : object
            Fitted estimator.
        """
        g, t, covariates, Y, _ = self._fit_inputs(X, y, groups)
        # what the output methods use, fixed at fit (set_params changes nothing
        # until the next fit)
        self._degree = int(self.degree)
        if Y.shape[1] != 1:
            raise ValueError(
                f"{type(self).__name__} fits one response; got y with "
                f"{Y.shape[1]} columns (MixedEffectsGrowth fits curves)."
            )
        result = self._fit_next_scan(g, t, covariates, Y[:, 0])
        self._set_fitted(result, single=True)
        self.random_effects_columns_ = result.columns
        state = self._state
        self.last_value_centre_ = state.centre * state.y_scale
        self.first_scan_mean_ = state.first_mean * state.y_scale
        self.first_scan_var_ = state.first_var * state.y_scale**2
        return self

    def _pair_design(self, group_index, t, ys, covariates, re_columns):
        """Pairs of consecutive scans, their design and its identifiable columns."""
        # intervals in units of their root mean square: scale-free in t
        raw = pair_features(group_index, t, ys, covariates, 0.0)
        t_scale = float(robust_rms(raw["dt"])) if len(raw["dt"]) else 1.0
        last = raw["last"]
        n_fixed = 4 + self.degree + covariates.shape[1]
        if len(last) <= n_fixed:
            raise ValueError(
                f"{type(self).__name__} learns from consecutive scans of a group: "
                f"got {len(last)} such pair(s) for {n_fixed} fixed effects; it needs "
                "more pairs than fixed effects (groups with 2 or more scans)."
            )
        centre = float(np.mean(last))
        pairs = pair_features(group_index, t / t_scale, ys, covariates, centre)
        design = conditional_columns(
            pairs["x"], pairs["delta"], pairs["dt"], pairs["covariates"], self.degree
        )
        col_scale = robust_rms(design)
        keep = identifiable_columns(design / col_scale, self.degree, re_columns)
        return _PairDesign(pairs, design, col_scale, keep, centre, t_scale)

    def _fit_next_scan(self, g, t, covariates, y):
        re_columns = random_effect_columns(self.random_effects, self.degree)
        y_scale = response_scale(y[:, None])[0]
        ys = y / y_scale
        self.groups_, group_index = np.unique(g, return_inverse=True)
        pd_ = self._pair_design(group_index, t, ys, covariates, re_columns)
        keep, col_scale, pairs = pd_.keep, pd_.col_scale, pd_.pairs
        kept_re = [int(np.flatnonzero(keep == c)[0]) for c in re_columns]
        pair_groups, pair_index = np.unique(pairs["group"], return_inverse=True)
        fit = self._optimise(
            pd_.design[:, keep] / col_scale[keep],
            pairs["increment"][:, None],
            pair_index,
            len(pair_groups),
            kept_re,
        )
        n_fixed = pd_.design.shape[1]
        z_scale = col_scale[list(re_columns)]
        re_cov = fit.sigma2[0] * fit.psi[0] / np.outer(z_scale, z_scale)
        blup = np.zeros((1, len(self.groups_), len(re_columns)))
        blup[:, pair_groups.astype(np.int64)] = fit.blup / z_scale
        blup_cov = np.broadcast_to(re_cov, (1, len(self.groups_)) + re_cov.shape).copy()
        blup_cov[:, pair_groups.astype(np.int64)] = fit.blup_cov / outer(z_scale)
        # dropped (confounded) columns get a coefficient of 0 and no variance
        beta = np.zeros(n_fixed)
        beta[keep] = fit.beta[0] / col_scale[keep]
        beta_cov = np.zeros((n_fixed, n_fixed))
        beta_cov[np.ix_(keep, keep)] = fit.beta_cov[0] / np.outer(
            col_scale[keep], col_scale[keep]
        )
        first = np.ones(len(ys), dtype=bool)
        first[pairs["rows"]] = False
        self._state = _NextScanState(
            beta=beta,
            beta_cov=beta_cov,
            re_cov=re_cov,
            sigma2=float(fit.sigma2[0]),
            centre=pd_.centre,
            y_scale=float(y_scale),
            t_scale=pd_.t_scale,
            first_mean=float(np.mean(ys[first])),
            first_var=float(np.var(ys[first])) if first.sum() > 1 else 0.0,
            # the training scans by group code (index into groups_)
            history=(group_index.copy(), t / pd_.t_scale, covariates.copy(), ys),
        )
        to_y, to_z = self._unit_factors(y_scale, pd_.t_scale, covariates, re_columns)
        return ScaledFit(
            fit=fit,
            beta=(beta * to_y)[None],
            beta_cov=(beta_cov * outer(to_y))[None],
            re_cov=(re_cov * outer(to_z))[None],
            sigma2=fit.sigma2 * y_scale**2,
            blup=blup * to_z,
            blup_cov=blup_cov * outer(to_z),
            columns=tuple(re_columns),
            log_scale=np.log(col_scale[keep]).sum(),
            y_scale=np.array([y_scale]),
            n=len(pairs["rows"]),
            n_fixed=len(keep),
        )

    def _unit_factors(self, y_scale, t_scale, covariates, re_columns):
        """Factors from scaled to original units of the fixed and random effects."""
        # y-power and t-power of each design column: [1, x, dt x^0..x^K, delta, w]
        n_cov = covariates.shape[1]
        ypow = np.r_[0, 1, np.arange(self.degree + 1), 1, np.zeros(n_cov)]
        tpow = np.r_[0, 0, np.ones(self.degree + 1), 0, np.zeros(n_cov)]
        with np.errstate(over="ignore", under="ignore"):
            to_y = y_scale ** (1.0 - ypow) / t_scale**tpow
            zpow, ztpow = ypow[list(re_columns)], tpow[list(re_columns)]
            to_z = y_scale ** (1.0 - zpow) / t_scale**ztpow
        return to_y, to_z

    # ----------------------------------------------------------------- predict
    def predict(self, X, groups=None, *, random_effects=True, return_std=False):
        """One-step forecast of each row from the training scans of its group.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[group, t, covariates...]`` (or ``[t, covariates...]`` with
            ``groups``), as in :meth:`fit`.
        groups : array-like of shape (n_samples,), default=None
            Group labels, when ``fit`` was given ``groups`` (required then).
        random_effects : bool, default=True
            False forecasts with the random effects at 0 (their prior).
        return_std : bool, default=False
            Also return the predictive standard deviation of a new observation.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,)
            The forecast of each row from the training scans of its group
            strictly before it (``first_scan_mean_`` without one).
        y_std : ndarray of shape (n_samples,)
            Only when ``return_std`` is True.
        """
        check_is_fitted(self)
        check_bool(random_effects, "random_effects")
        check_bool(return_std, "return_std")
        raw = first_column(X) if self.groups_in_X_ else None
        X = validate_data(self, X, reset=False, dtype=np.float64)
        if not self.groups_in_X_ and groups is None:
            raise ValueError(
                f"{type(self).__name__} forecasts from a group's earlier scans: "
                "pass groups (one label per row of X)."
            )
        g, t, covariates = self._split(X, groups, in_X=self.groups_in_X_, raw=raw)
        # the group of each row among those seen in fit (-1: not seen)
        codes = label_codes(self.groups_, g)
        state = self._state
        hg, ht, hc, hy = state.history
        mean, var = self._forecast_scaled(
            hg,
            ht,
            hc,
            hy,
            codes,
            t / state.t_scale,
            covariates,
            random_effects=random_effects,
        )
        mean = mean * state.y_scale
        return (mean, np.sqrt(var) * state.y_scale) if return_std else mean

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
        """Forecast ``X`` from each group's scans in a given history.

        The fitted parameters are kept; the random effects of every group in
        ``X_history`` (seen in ``fit`` or not) are estimated from its pairs of
        consecutive history scans. Each row of ``X`` is forecast from its group's
        last history scan before it; rows without one get ``first_scan_mean_``.

        Parameters
        ----------
        X_history : array-like of shape (n_history, n_features)
            Observed scans, columns as in :meth:`fit`.
        y_history : array-like of shape (n_history,)
            Their observed values.
        X : array-like of shape (n_samples, n_features)
            Rows to forecast.
        groups_history, groups : array-like of shape (n_history,) and \
                (n_samples,), default=None
            Group labels of the history and of ``X``, when ``fit`` took
            ``groups``.
        return_std : bool, default=False
            Also return the predictive standard deviation of a new observation:
            residual, random-effect posterior and fixed-effects variance.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,)
        y_std : ndarray of shape (n_samples,)
            Only when ``return_std`` is True.
        """
        check_is_fitted(self)
        check_bool(return_std, "return_std")
        hg, ht, hc, y_history, g, t, covariates = self._forecast_inputs(
            X_history, y_history, X, groups_history, groups
        )
        s, ts = self._state.y_scale, self._state.t_scale
        mean, var = self._forecast_scaled(
            hg, ht / ts, hc, y_history[:, 0] / s, g, t / ts, covariates
        )
        mean, std = mean * s, np.sqrt(var) * s
        return (mean, std) if return_std else mean

    def _history_posterior(self, hg, ht, hc, hy):
        """Labels of the history's groups and their random effects' posterior."""
        c = self._state
        re_cols = list(self.random_effects_columns_)
        labels, index = np.unique(hg, return_inverse=True)
        pairs = pair_features(index, ht, hy, hc, c.centre)
        design = conditional_columns(
            pairs["x"], pairs["delta"], pairs["dt"], pairs["covariates"], self._degree
        )
        residuals = pairs["increment"] - design @ c.beta
        post_mean, post_cov = random_effects_posterior(
            design[:, re_cols],
            residuals[:, None],
            pairs["group"],
            len(labels),
            c.re_cov[None],
            np.array([c.sigma2]),
        )
        return labels, post_mean, post_cov

    def _forecast_scaled(self, hg, ht, hc, hy, g, t, covariates, random_effects=True):
        """Mean and variance in units of ``y / y_scale`` (times in ``t / t_scale``)."""
        c = self._state
        re_cols = list(self.random_effects_columns_)
        labels, post_mean, post_cov = self._history_posterior(hg, ht, hc, hy)
        found, last, t_last, delta = last_before(hg, ht, hy, g, t)
        x = np.where(found, last - c.centre, 0.0)
        dt = np.where(found, t - t_last, 0.0)
        rows = conditional_columns(x, delta, dt, covariates, self._degree)
        Z = rows[:, re_cols]
        gi = np.clip(np.searchsorted(labels, g), 0, max(len(labels) - 1, 0))
        b_mean = post_mean[0, gi] if len(labels) else np.zeros_like(Z)
        b_cov = (
            post_cov[0, gi]
            if len(labels)
            else np.broadcast_to(c.re_cov, (len(Z),) + c.re_cov.shape)
        )
        if not random_effects:
            b_mean = np.zeros_like(b_mean)
            b_cov = np.broadcast_to(c.re_cov, b_cov.shape)
        mean = np.where(found, x + c.centre, 0.0)
        mean = mean + rows @ c.beta + np.einsum("nq,nq->n", Z, b_mean)
        var = (
            c.sigma2
            + np.einsum("np,pr,nr->n", rows, c.beta_cov, rows)
            + np.einsum("nq,nqr,nr->n", Z, b_cov, Z)
        )
        mean = np.where(found, mean, c.first_mean)
        var = np.where(
            found, var, c.first_var + c.first_var / max(len(self.groups_), 1)
        )
        return mean, var
