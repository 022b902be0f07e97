"""Scale model of the next maximum diameter curve: log growth in time.

The dissertation (section 5.2) predicts the next curve's scale ``v = max f_{t+1}`` from the recent
scales ``u = [max f_{t-2}, max f_{t-1}, max f_t]`` by a Gaussian process. That
model ignores the time between scans (a GP fitted on yearly windows overshoots a
short gap) and costs O(n^3) time and O(n^2) memory in the number of windows.
This module's model regresses the *log growth* ``log(v / u_t)`` on growth
features built from the scales and the scan intervals and their pairwise
products, by ridge regression with
the penalty chosen by efficient leave-one-out cross-validation (``RidgeCV``):
linear in the number of windows, scale-free (only ratios of scales and the log
size enter), and its leave-one-out residuals give a predictive standard
deviation.
"""

from numbers import Integral

import numpy as np
from scipy.optimize import nnls
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.linear_model import RidgeCV
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted

from ..utils._memory import check_memory
from ..utils._validation import validate_data

_ALPHAS = np.logspace(-6, 4, 21)


def quadratic_expansion(F):
    """``[F, F_i F_j for i <= j]``: the linear and pairwise-product columns."""
    i, j = np.triu_indices(F.shape[1])
    return np.hstack([F, F[:, i] * F[:, j]])


def _standardise(F, mean=None, std=None):
    if mean is None:
        mean = F.mean(axis=0)
        std = F.std(axis=0)
        std = np.where(std > 1e-12 * (1 + np.abs(mean)), std, 1.0)
    return (F - mean) / std, mean, std


def growth_features(scales, intervals=None):
    """Growth features of recent curve scales for the log growth to the next scan.

    With scales ``u_1..u_L`` (oldest first), input gaps ``d_2..d_L`` and forecast
    gap ``d_f`` (all 1 when ``intervals`` is None), the columns are: ``log u_L``;
    the step log growths ``g_k = log(u_k / u_{k-1})``; the rates ``g_k / d_k``;
    their extrapolations ``d_f g_k / d_k`` over the forecast gap; the mean rate
    ``log(u_L / u_1) / (d_2 + ... + d_L)`` and its extrapolation; ``d_f`` and
    ``d_f log u_L`` (growth accelerates with size).

    Parameters
    ----------
    scales : ndarray of shape (n, L)
        Positive scales, oldest first.
    intervals : ndarray of shape (n, L) or None
        ``[d_2, ..., d_L, d_f]`` (the layout of ``make_mdc_windows``).

    Returns
    -------
    features : ndarray of shape (n, 4 L)
    """
    n, L = scales.shape
    if intervals is None:
        intervals = np.ones((n, L))
    log_u = np.log(scales)
    gaps, d_f = intervals[:, :-1], intervals[:, -1:]
    steps = np.diff(log_u, axis=1)
    rates = steps / gaps
    span = gaps.sum(axis=1, keepdims=True)
    if L > 1:
        mean_rate = (log_u[:, -1:] - log_u[:, :1]) / span
    else:
        mean_rate = np.zeros((n, 1))
    return np.hstack(
        [
            log_u[:, -1:],
            steps,
            rates,
            d_f * rates,
            mean_rate,
            d_f * mean_rate,
            d_f,
            d_f * log_u[:, -1:],
        ]
    )


class _LogGrowthRidge(RegressorMixin, BaseEstimator):
    """Next scale from ``[u_1..u_L, d_2..d_L, d_f]`` by ridge on log growth.

    The standardised growth features and their pairwise products (a quadratic
    response surface: growth depends nonlinearly on size, rate and gap) enter a
    ``RidgeCV`` whose penalty is chosen by leave-one-out cross-validation
    (``benchmarks/bench_mdc_scale.py`` compares it with the linear terms alone
    and with GPs).

    Private: the default scale model of ``MDCForecaster``. Columns of ``X`` are
    ``n_scales`` positive scales (oldest first), then either nothing or
    ``n_scales`` intervals (the input gaps and the forecast gap).

    Parameters
    ----------
    n_scales : int, default=3
        Scales per row.
    warm_start : bool, default=False
        Keep the fitted coefficients and estimate from the new windows only a
        growth-rate correction ``delta`` (``log v`` gains ``delta d_f``), shrunk
        toward zero by an empirical-Bayes prior (:func:`shrunk_rate_bias`): a few
        new windows (e.g. 8 patient windows after thousands of simulated ones)
        move the model only as far as they are evidence of a bias, and not at all
        when their errors are within the model's predictive noise. Each warm fit
        re-estimates ``delta`` from its windows against the cold fit's model.

    Attributes
    ----------
    coef_, intercept_ : ndarray, float
        Ridge coefficients on the standardised quadratic growth features.
    alpha_ : float
        Penalty chosen by leave-one-out cross-validation in the cold fit.
    noise_coef_ : ndarray of shape (2,)
        ``(a, b)`` of the log-growth variance ``a + b d_f^2``.
    rate_bias_ : float
        Growth-rate correction ``delta`` of the last warm fit (0 before one).
    rate_bias_var_ : float
        Its posterior variance, added to the log-growth variance as
        ``rate_bias_var_ d_f^2``.
    """

    _parameter_constraints: dict = {
        "n_scales": [Interval(Integral, 1, None, closed="left")],
        "warm_start": ["boolean"],
    }

    def __init__(self, n_scales=3, *, warm_start=False):
        self.n_scales = n_scales
        self.warm_start = warm_start

    def _features(self, X):
        L = self.n_scales
        if X.shape[1] in (L, 2 * L):
            # 4 L growth features and their pairwise products: the expansion
            # and its standardised copy are alive together at the peak
            n_features = 4.0 * L
            n_columns = n_features + n_features * (n_features + 1) / 2
            check_memory(
                8.0 * 3.0 * X.shape[0] * n_columns,
                f"the scale model's {n_columns:.3g} quadratic growth features of "
                f"{X.shape[0]} windows with n_lags={L} curves each",
                "use fewer lagged curves per window (n_lags), or a scale_estimator "
                "of your own",
            )
        if X.shape[1] not in (L, 2 * L):
            raise ValueError(
                f"X has {X.shape[1]} columns; the scale model expects n_scales={L} "
                f"scales, optionally followed by {L} intervals."
            )
        scales = X[:, :L]
        if np.any(scales <= 0):
            raise ValueError("scales (the first n_scales columns) must be positive.")
        intervals = X[:, L:] if X.shape[1] == 2 * L else None
        if intervals is not None and np.any(intervals <= 0):
            raise ValueError("intervals must be positive (strictly increasing times).")
        return growth_features(scales, intervals)

    def fit(self, X, y):
        self._validate_params()
        warm = self.warm_start and hasattr(self, "coef_")
        X, y = validate_data(self, X, y, reset=not warm, dtype=np.float64)
        if np.any(y <= 0):
            raise ValueError("the next scales y must be positive.")
        r = np.log(y / X[:, self.n_scales - 1])
        if warm:
            errors = r - (self._design(X) @ self.coef_ + self.intercept_)
            d_f = self._forecast_gap(X)
            var = self.noise_coef_[0] + self.noise_coef_[1] * d_f**2
            self.rate_bias_, self.rate_bias_var_ = shrunk_rate_bias(errors, d_f, var)
            return self
        Fs, self.mean_, self.std_ = _standardise(self._features(X))
        Fs, self.mean2_, self.std2_ = _standardise(quadratic_expansion(Fs))
        ridge = RidgeCV(alphas=_ALPHAS, store_cv_results=True).fit(Fs, r)
        self.coef_, self.intercept_ = ridge.coef_, float(ridge.intercept_)
        self.alpha_ = float(ridge.alpha_)
        best = int(np.flatnonzero(_ALPHAS == ridge.alpha_)[0])
        self.noise_coef_ = _noise_model(ridge.cv_results_[:, best], X, self.n_scales)
        self.rate_bias_, self.rate_bias_var_ = 0.0, 0.0
        return self

    def _forecast_gap(self, X):
        return X[:, -1] if X.shape[1] == 2 * self.n_scales else np.ones(len(X))

    def _design(self, X):
        Fs, _, _ = _standardise(self._features(X), self.mean_, self.std_)
        Fs, _, _ = _standardise(quadratic_expansion(Fs), self.mean2_, self.std2_)
        return Fs

    def predict(self, X, return_std=False):
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        d_f = self._forecast_gap(X)
        log_growth = self._design(X) @ self.coef_ + self.intercept_
        log_growth = log_growth + self.rate_bias_ * d_f
        v = X[:, self.n_scales - 1] * np.exp(log_growth)
        if not return_std:
            return v
        var_log = (
            self.noise_coef_[0] + (self.noise_coef_[1] + self.rate_bias_var_) * d_f**2
        )
        return v, v * np.sqrt(np.maximum(var_log, 0.0))


def shrunk_rate_bias(errors, gaps, variances):
    """Growth-rate bias of a model from its log-growth errors, shrunk by a prior.

    The errors are modelled as ``e_i = delta d_i + eps_i`` with
    ``eps_i ~ N(0, s_i^2)`` (the model's own predictive variances) and the
    prior ``delta ~ N(0, tau^2)``. The marginal likelihood of ``tau^2`` is
    maximal at ``tau^2 = max(0, (z^2 - 1) / S)`` with ``S = sum d_i^2 / s_i^2``,
    ``q = sum d_i e_i / s_i^2`` and ``z^2 = q^2 / S`` (the squared z-score of
    the generalised least-squares estimate ``q / S``). The posterior mean is the
    positive-part shrinkage ``max(0, 1 - 1 / z^2) q / S``: zero unless the
    errors are more than one standard error from no bias, and never beyond
    the least-squares estimate.

    Parameters
    ----------
    errors : ndarray of shape (n,)
        Log-growth errors ``log(v / u_t) - predicted``.
    gaps : ndarray of shape (n,)
        Forecast gaps ``d_i``.
    variances : ndarray of shape (n,)
        Predictive variances ``s_i^2`` of the log growth, positive.

    Returns
    -------
    delta : float
        Posterior mean of the rate bias (log growth per unit of time).
    delta_var : float
        Its posterior variance ``tau^2 / (1 + tau^2 S)``.

    Notes
    -----
    The closed form is the empirical-Bayes (type-II maximum likelihood) estimate
    of a normal prior's variance for one coefficient: with ``x = tau^2 S`` the
    marginal log-likelihood is ``-(log(1 + x) - z^2 x / (1 + x)) / 2`` up to a
    constant, maximal at ``1 + x = z^2``.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.neural_network import shrunk_rate_bias
    >>> gaps, var = np.ones(8), np.full(8, 0.01)
    >>> shrunk_rate_bias(np.full(8, 0.01), gaps, var)  # within the noise
    (0.0, 0.0)
    >>> delta, _ = shrunk_rate_bias(np.full(8, 0.1), gaps, var)
    >>> round(delta, 4)  # a clear bias (z^2 = 8), shrunk by 1 - 1/8
    0.0875
    """
    w = 1.0 / np.maximum(variances, np.finfo(float).tiny)
    S = float(np.sum(w * gaps**2))
    q = float(np.sum(w * gaps * errors))
    if not S > 0:
        return 0.0, 0.0
    z2 = q * q / S
    if z2 <= 1.0:
        return 0.0, 0.0
    tau2 = (z2 - 1.0) / S
    return float(tau2 * q / (1.0 + tau2 * S)), float(tau2 / (1.0 + tau2 * S))


def _noise_model(loo_sq, X, n_scales):
    """Variance of the log growth, ``a + b d_f^2`` (a, b >= 0), from LOO errors."""
    d_f = X[:, -1] if X.shape[1] == 2 * n_scales else np.ones(len(X))
    A = np.column_stack([np.ones_like(d_f), d_f**2])
    if np.ptp(d_f) == 0:
        return np.array([float(np.mean(loo_sq)), 0.0])
    coef, _ = nnls(A, loo_sq)
    if coef.sum() == 0:
        coef = np.array([float(np.mean(loo_sq)), 0.0])
    return coef
