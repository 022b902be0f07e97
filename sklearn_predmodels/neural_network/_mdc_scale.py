"""Scale model of the next maximum diameter curve: log growth in time (seed section 5.2).

The seed predicts the next curve's scale ``v = max f_{t+1}`` from the recent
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
    ``RidgeCV`` whose penalty is chosen by leave-one-out cross-validation. In
    ``benchmarks/bench_mdc_scale.py`` the quadratic terms cut the grouped CV
    error of the next maximum from 2.09 to 1.58 mm on 1,000 simulated windows.

    Private: the default scale model of ``MDCForecaster``. Columns of ``X`` are
    ``n_scales`` positive scales (oldest first), then either nothing or
    ``n_scales`` intervals (the input gaps and the forecast gap).

    Parameters
    ----------
    n_scales : int, default=3
        Scales per row.
    warm_start : bool, default=False
        Refit as a correction of the fitted coefficients: the new fit regresses
        the residual of the previous model, with the same standardisation, so a
        few new windows (e.g. 8 patient windows after thousands of simulated
        ones) shrink toward the previous model instead of replacing it.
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
        if not warm:
            Fs, self.mean_, self.std_ = _standardise(self._features(X))
            Fs, self.mean2_, self.std2_ = _standardise(quadratic_expansion(Fs))
            self.coef_, self.intercept_ = np.zeros(Fs.shape[1]), 0.0
        else:
            Fs = self._design(X)
        base = Fs @ self.coef_ + self.intercept_
        ridge = RidgeCV(alphas=_ALPHAS, store_cv_results=True).fit(Fs, r - base)
        self.coef_ = self.coef_ + ridge.coef_
        self.intercept_ = self.intercept_ + float(ridge.intercept_)
        self.alpha_ = float(ridge.alpha_)
        best = int(np.flatnonzero(_ALPHAS == ridge.alpha_)[0])
        loo_sq = ridge.cv_results_[:, best]
        self.noise_coef_ = _noise_model(loo_sq, X, self.n_scales)
        return self

    def _design(self, X):
        Fs, _, _ = _standardise(self._features(X), self.mean_, self.std_)
        Fs, _, _ = _standardise(quadratic_expansion(Fs), self.mean2_, self.std2_)
        return Fs

    def predict(self, X, return_std=False):
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        Fs = self._design(X)
        v = X[:, self.n_scales - 1] * np.exp(Fs @ self.coef_ + self.intercept_)
        if not return_std:
            return v
        d_f = X[:, -1] if X.shape[1] == 2 * self.n_scales else np.ones(len(X))
        var_log = self.noise_coef_[0] + self.noise_coef_[1] * d_f**2
        return v, v * np.sqrt(np.maximum(var_log, 0.0))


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
