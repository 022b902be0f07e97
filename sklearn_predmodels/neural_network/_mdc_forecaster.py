"""Forecasting the next maximum diameter curve: scale and shape models.

The method of Fig. 5.2 of the dissertation "Predictive Models for Robotics and
Biomedical Applications" (section 5.2), with a time-aware scale model, a
ridge-network shape blend and warm fits that cannot move far from the first fit.
"""

import inspect
import time
from numbers import Integral, Real

import numpy as np
from scipy.stats import norm
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.utils._param_validation import HasMethods, Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import FittedSettingsMixin, fit_context
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._mdc_scale import _LogGrowthRidge

# fewest held-out windows (and fewest left to train on) for the calibration split
_MIN_CALIBRATION = 10
_Z90 = 1.6448536269514722  # standard normal 95% quantile: 90% central interval
# shape_blend="ridge": ridge penalties and shape-model weights searched on held-out rows
BLEND_ALPHAS = np.logspace(-1, 3, 9)
BLEND_WEIGHTS = np.linspace(0.0, 1.0, 11)
# fewest windows of a warm fit that may re-select the blend
_MIN_VALIDATION = 2
# most held-out windows kept to re-calibrate the interval after a warm fit
_MAX_STORED_CALIBRATION = 1_000
# credibility of a warm fit's windows in the interval's calibration: n / (n + k)
_CREDIBILITY_WINDOWS = 24


def ridge_path_factors(Z, Y):
    """SVD factors of a centred multi-output ridge regression, for any penalty.

    Returns ``(z_mean, y_mean, V, s, UtY)`` with ``Z - z_mean = U diag(s) V'``
    and ``UtY = U' (Y - y_mean)``; :func:`ridge_path_coef` then gives the
    coefficients of every penalty without refitting, and :func:`ridge_path_gcv`
    their generalised cross-validation error.
    """
    z_mean, y_mean = Z.mean(axis=0), Y.mean(axis=0)
    U, s, Vt = np.linalg.svd(Z - z_mean, full_matrices=False)
    return z_mean, y_mean, Vt.T, s, U.T @ (Y - y_mean)


def ridge_path_coef(factors, alpha):
    """Coefficients ``(coef (p, k), intercept (k,))`` of ridge penalty ``alpha``.

    ``coef = V diag(s / (s^2 + alpha)) U'(Y - y_mean)``: the minimiser of
    ``||Y - y_mean - (Z - z_mean) B||^2 + alpha ||B||^2``.
    """
    z_mean, y_mean, V, s, UtY = factors
    coef = V @ ((s / (s**2 + alpha))[:, None] * UtY)
    return coef, y_mean - z_mean @ coef


def ridge_path_gcv(factors, Y, alphas):
    """Generalised cross-validation error of each penalty.

    ``n RSS / (n - df - 1)^2`` with ``df = sum s^2 / (s^2 + alpha)`` (the
    intercept is the extra degree of freedom), summed over the outputs.
    """
    _, y_mean, _, s, UtY = factors
    n = len(Y)
    total = np.sum((Y - y_mean) ** 2) - np.sum(UtY**2)
    out = []
    for alpha in alphas:
        shrink = alpha / (s**2 + alpha)
        rss = total + np.sum((shrink[:, None] * UtY) ** 2)
        df = np.sum(s**2 / (s**2 + alpha))
        out.append(n * rss / max(n - df - 1.0, 1.0) ** 2)
    return np.asarray(out)


def select_blend(errors):
    """Penalty and weight of a blend by the one-standard-error rule.

    ``errors[a, w, i]`` is the squared error of held-out window ``i`` for
    penalty ``a`` and shape-model weight ``w`` (weights in increasing order).
    The best pair has the lowest mean; among the weights of its penalty whose
    mean lies within one standard error (of the best pair's mean over the
    windows) of it, the smallest is chosen: the model closest to the linear
    one that is not measurably worse (Hastie, Tibshirani and Friedman, *The
    Elements of Statistical Learning*, section 7.10). Returns ``(a, w)``.
    """
    mean = errors.mean(axis=2)
    a, w = np.unravel_index(np.argmin(mean), mean.shape)
    n = errors.shape[2]
    se = errors[a, w].std(ddof=1) / np.sqrt(n) if n > 1 else 0.0
    w_simple = int(np.flatnonzero(mean[a] <= mean[a, w] + se)[0])
    return int(a), w_simple


def nested_selection_errors(errors):
    """Leave-one-window-out errors of selecting a blend by ``select_blend``.

    For each window ``i``, the pair is selected on the other windows and
    scored on ``i``: the scores estimate the error of the selection procedure
    itself on new windows, which the in-sample minimum
    ``errors.mean(axis=2).min()`` underestimates. Returns an array of shape
    ``(n_windows,)``.
    """
    n = errors.shape[2]
    scores = np.empty(n)
    for i in range(n):
        a, w = select_blend(np.delete(errors, i, axis=2))
        scores[i] = errors[a, w, i]
    return scores


def wins_held_out(candidate, current):
    """Whether ``candidate`` errors beat ``current`` by more than one standard error.

    Paired per-window squared errors: the mean difference plus its standard
    error must be negative, so a few windows switch only on a clear win.
    """
    diff = np.asarray(candidate) - np.asarray(current)
    if diff.size < 2:
        return False
    return bool(diff.mean() + diff.std(ddof=1) / np.sqrt(diff.size) < 0)


def conformal_factor(z, level=0.9):
    """Factor ``c`` with ``|error| <= c z90 sd`` on a ``level`` fraction of ``z``.

    ``z = |error| / sd`` over held-out points; the split-conformal quantile
    (rank ``ceil((n + 1) level)``), floored at 1e-3, divided by ``z90``.
    """
    z = np.sort(np.asarray(z, dtype=float).ravel())
    if not z.size:
        return 1.0
    rank = min(int(np.ceil((z.size + 1) * level)), z.size)
    return float(max(z[rank - 1] / _Z90, 1e-3))


def weighted_conformal_factor(z_sets, weights, level=0.9):
    """:func:`conformal_factor` over several sources of ``|error| / sd``.

    Each source ``z_sets[k]`` carries the total weight ``weights[k]``, spread
    evenly over its points; the factor is the weighted ``level`` quantile of
    the pooled points, floored at 1e-3, divided by ``z90``.
    """
    z = np.concatenate([np.ravel(v) for v in z_sets])
    w = np.concatenate(
        [np.full(np.size(v), wk / max(np.size(v), 1)) for v, wk in zip(z_sets, weights)]
    )
    if not z.size:
        return 1.0
    order = np.argsort(z)
    cumulative = np.cumsum(w[order]) / np.sum(w)
    rank = min(int(np.searchsorted(cumulative, level)), z.size - 1)
    return float(max(z[order][rank] / _Z90, 1e-3))


def curve_scale(curves):
    """Normalisation scale of each curve: ``max_s |f(s)|`` over the last axis.

    For diameters (positive) this is the dissertation's ``max(f)`` (its section
    5.2); the absolute value keeps signed data well defined. A zero curve gets
    scale 1.
    """
    scale = np.max(np.abs(curves), axis=-1)
    return np.where(scale > 0, scale, 1.0)


def split_windows(X, n_sites, n_intervals=0):
    """Split windows into curves ``(n, n_lags, n_sites)`` and intervals ``(n, k)``.

    ``X`` holds ``n_lags`` curves of ``n_sites`` points, then ``n_intervals``
    interval columns (the layout of ``make_mdc_windows(..., times=...)``).
    """
    n_samples, n_features = X.shape
    n_curve = n_features - n_intervals
    if n_curve <= 0 or n_curve % n_sites:
        raise ValueError(
            f"X has {n_features} columns: {n_intervals} interval column(s) leave "
            f"{n_curve}, not a multiple of the curve length {n_sites} (the number "
            "of outputs of y): X must hold whole lagged curves [f_{t-2}, f_{t-1}, "
            "f_t] (then the intervals) as made by make_mdc_windows."
        )
    blocks = X[:, :n_curve].reshape(n_samples, n_curve // n_sites, n_sites)
    return blocks, X[:, n_curve:]


def infer_n_intervals(n_features, n_sites, n_intervals="auto"):
    """Number of interval columns of windows with ``n_features`` columns.

    "auto": 0 when ``n_features`` is a multiple of ``n_sites``, otherwise
    ``n_lags = n_features // n_sites`` intervals (``make_mdc_windows`` with
    ``times``), which must account for the remaining columns.
    """
    if n_intervals != "auto":
        return int(n_intervals)
    if n_features % n_sites == 0:
        return 0
    n_lags = n_features // n_sites
    if n_lags * (n_sites + 1) != n_features:
        raise ValueError(
            f"X has {n_features} columns, neither whole curves of {n_sites} sites "
            f"(the outputs of y) nor n_lags curves plus n_lags intervals: use "
            "make_mdc_windows, or set n_intervals."
        )
    return n_lags


def gp_scale_estimator():
    """The dissertation's scale model: a GP on the recent scales.

    ``GaussianProcessRegressor(ConstantKernel() * RBF() + WhiteKernel(),
    normalize_y=True)`` on ``u = [max f_{t-2}, max f_{t-1}, max f_t]`` ([1]_
    section 5.2, eqs. (4.3)-(4.4)), for
    ``MDCForecaster(scale_estimator=gp_scale_estimator())``. It ignores the
    scan intervals, and costs O(n^3) time and O(n^2) memory in the windows
    (``benchmarks/bench_mdc_scale.py`` measures both).

    Returns
    -------
    estimator : GaussianProcessRegressor
        Unfitted.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.

    Examples
    --------
    >>> from sklearn_predmodels.neural_network import gp_scale_estimator
    >>> gp_scale_estimator().normalize_y
    True
    """
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(1.0, (1e-2, 1e3)) + WhiteKernel(
        1e-2, (1e-6, 1e1)
    )
    return GaussianProcessRegressor(kernel=kernel, normalize_y=True)


def _default_shape_estimator():
    from ._dbn import DBNRegressor

    return DBNRegressor()


def _accepts_return_std(estimator):
    try:
        return "return_std" in inspect.signature(estimator.predict).parameters
    except (TypeError, ValueError):  # pragma: no cover - builtins
        return False


# curves whose values exceed the typical curve's scale by more than this have
# squared errors (of the blend selection and the intervals) beyond double precision
_MAX_SPREAD = 1e150


def _check_curve_spread(Y, scales):
    """Refuse next curves ``y`` whose values dwarf the typical curve's scale."""
    unit = float(np.median(scales))
    peak = float(np.max(np.abs(Y)))
    if not unit > 0 or peak / unit > _MAX_SPREAD:
        raise ValueError(
            f"y holds values up to {peak:.3g}, more than {_MAX_SPREAD:g} times the "
            f"typical curve scale {unit:.3g}: their squared errors overflow double "
            "precision. Check y for corrupted entries or mixed units."
        )


def _check_finite_forecast(mean):
    """Refuse forecasts that overflowed: X was far beyond the training curves."""
    bad = ~np.all(np.isfinite(mean), axis=1)
    if np.any(bad):
        rows = np.flatnonzero(bad)
        raise ValueError(
            f"the forecast of X's row(s) {rows[:5].tolist()} overflows double "
            "precision: their curves are far beyond the scale of the training "
            "curves; give X in the units of the curves the model was fitted on."
        )


class MDCForecaster(FittedSettingsMixin, DocLinkMixin, RegressorMixin, BaseEstimator):
    """Forecast the next maximum diameter curve from the previous ones.

    Each row of ``X`` holds ``n_lags`` consecutive curves ``[f_{t-2}, f_{t-1}, f_t]``
    (each of ``n_sites`` points, the number of columns of ``y``), optionally
    followed by the ``n_lags`` scan intervals (input gaps, then the gap to the
    forecast scan), and ``y`` is the next curve ``f_{t+1}`` ([1]_ section 5.2;
    see :func:`~sklearn_predmodels.datasets.make_mdc_windows`). Every curve is
    divided by its scale ``max f``; a *scale estimator* predicts the next scale
    from ``u = [max f_{t-2}, max f_{t-1}, max f_t]`` and the intervals, a *shape
    estimator* the normalised next curve from the normalised inputs and the
    intervals, and the forecast is their product ([1]_ Fig. 5.2).

    Parameters
    ----------
    shape_estimator : estimator or None, default=None
        Multi-output regressor of the normalised next curve (or of its change, see
        ``shape_target``); None means ``DBNRegressor()`` (needs the ``deep``
        extra). Cloned in :meth:`fit`. Its inputs are the ``n_lags * n_sites``
        normalised curves followed by the intervals.
    scale_estimator : estimator or None, default=None
        Regressor of the next scale from ``[u / scale_unit_, intervals]``
        (``n_lags`` scales in units of ``scale_unit_``, then the intervals);
        predictions are multiplied back by ``scale_unit_``. None means a ridge
        regression of the log growth ``log(v / u_t)`` on growth rates and the
        intervals, its penalty chosen by leave-one-out cross-validation (linear
        time and memory in the windows, with a predictive standard deviation).
        The dissertation's GP is :func:`gp_scale_estimator`. Cloned in
        :meth:`fit`.
    n_intervals : "auto" or int, default="auto"
        Interval columns at the end of ``X``. "auto": none when the width of
        ``X`` is a multiple of ``n_sites``, else ``n_lags`` (the layout of
        ``make_mdc_windows(curves, times=...)``); single-point curves
        (``n_sites = 1``) need it explicitly.
    shape_target : {"curve", "residual"}, default="curve"
        "curve": the shape estimator predicts the normalised next curve
        ``f_{t+1} / max f_{t+1}`` (the dissertation's design). "residual": it
        predicts the change ``f_{t+1} / max f_{t+1} - f_t / max f_t`` from the
        last normalised curve, so that a shape model that learns nothing
        reproduces the last curve's shape; the last curve then carries its
        measurement noise into the forecast, while "curve" lets the model
        average the input curves (the user guide compares both).
    shape_blend : {"ridge", None}, default="ridge"
        "ridge" (the default: it wins in the user guide's comparison): the shape
        is the blend ``(1 - w) R_alpha + w S`` of a linear ridge shape model
        ``R_alpha`` and the shape estimator ``S``, fitted on the same windows;
        the penalty ``alpha`` (of ``BLEND_ALPHAS``) and the weight ``w`` (of
        ``BLEND_WEIGHTS``) are chosen on the held-out calibration windows by the
        one-standard-error rule (``select_blend``). None: the shape
        estimator alone predicts the shape (the dissertation's design), and a
        warm fit fine-tunes it.
    calibration_fraction : float in [0, 0.5), default=0.1
        Fraction of the windows (the last rows: whole series when ``X`` comes
        from ``make_mdc_windows``, which orders rows by series) held out of the
        shape model's training to select the blend and calibrate the
        predictive SD of ``predict(X, return_std=True)``. Used only when it
        holds out at least 10 windows and leaves at least 10; otherwise the
        shape model trains on every window and its error comes from the
        training residuals (optimistic).
    verbose : int, default=0
        ``1``: one line per stage of :meth:`fit` (scale model, shape model,
        calibration) with its time, through the ``"sklearn_predmodels"``
        logger. The shape model reports on its own ``verbose`` (e.g.
        ``DBNRegressor(verbose=1)``: pre-training and epochs).
    warm_start : bool, default=False
        If True and already fitted, :meth:`fit` treats its windows as a second
        stage (e.g. a few patient windows after thousands of simulated ones)
        that may correct the first fit only where it is evidence against it:

        - the default scale model keeps its coefficients and gains a growth-rate
          correction, shrunk toward zero by an empirical-Bayes prior
          (:func:`shrunk_rate_bias`); a user
          scale estimator is refitted from a clone;
        - with ``shape_blend="ridge"`` no shape model is refitted; the blend is
          re-selected on the new windows only when the re-selection, validated
          leave-one-window-out, beats the current blend by more than one
          standard error (``wins_held_out``). The interval's factor is the
          split-conformal quantile over the first fit's held-out windows and
          the new windows together, the new windows weighted by their
          credibility ``n / (n + 24)`` (``weighted_conformal_factor``): a few
          new windows adjust an interval calibrated on hundreds, and many
          new windows take it over;
        - with ``shape_blend=None`` the existing ``shape_estimator_`` is fitted
          again instead of a fresh clone (a ``DBNRegressor(warm_start=True)``
          then continues fine-tuning: the dissertation's artificial-then-real
          training).

    Attributes
    ----------
    shape_estimator_ : estimator
        The fitted shape model.
    scale_estimator_ : estimator
        The fitted scale model.
    scale_unit_ : float
        Median last scale of the training windows of the first (cold) fit: scales
        enter the scale model in this unit, which makes the forecaster
        independent of the units of the curves.
    shape_std_ : ndarray of shape (n_sites,)
        Estimated error SD of the normalised shape at each site.
    std_factor_ : float
        Factor on the combined SD that makes its 90% interval
        (``mean +- 1.645 sd``) cover 90% of the held-out calibration sites
        (``conformal_factor``; after a warm fit, of those and the new
        windows' sites, weighted).
    blend_alpha_ : float
        ``shape_blend`` only: the ridge penalty of the blend.
    blend_weight_ : float
        ``shape_blend`` only: the shape estimator's weight ``w`` in the blend.
    blend_errors_ : ndarray of shape (len(BLEND_ALPHAS), len(BLEND_WEIGHTS))
        ``shape_blend`` only: mean squared forecast error (curve units) of each
        penalty and weight on the latest fit's held-out or new windows.
    blend_reselected_ : bool
        ``shape_blend`` only, after a warm fit: whether its windows re-selected
        the blend.
    ridge_coef_ : ndarray of shape (n_shape_inputs, n_sites)
        ``shape_blend`` only: coefficients of the linear shape model
        (``ridge_intercept_``: its intercept).
    scale_std_ : float
        Relative SD of the next scale for scale models without ``return_std``
        (training residuals).
    n_lags_ : int
        Curves per input row (3 in the dissertation).
    n_sites_ : int
        Points per curve (221 in the dissertation).
    n_intervals_ : int
        Interval columns of ``X``.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Defined only when X has feature names that are all strings.

    See Also
    --------
    DBNRegressor : The dissertation's shape model.
    sklearn_predmodels.datasets.make_mdc_windows : Windows with intervals.

    Notes
    -----
    The scale of a curve is ``max_s |f(s)|``, the dissertation's ``max f`` for
    positive diameters (well defined for signed data too). Normalised curves lie
    in ``[-1, 1]`` (``(0, 1]`` for diameters), which suits the shape model's
    sigmoid output. The scale model's bias passes straight into the forecast,
    as [1]_ observes for its patient P5 (section 5.5.2); a scale model that
    knows the interval to the forecast scan does not overshoot short gaps.

    The predictive SD (``return_std=True``) treats the shape and scale errors as
    independent: ``sd^2 = c^2 [(shape sd_v)^2 + (v shape_std_)^2]`` per site, with
    ``sd_v`` the scale model's predictive SD (its ``predict(return_std=True)``
    when it has one; for the default model from its leave-one-out residuals and
    the posterior variance of its rate correction; otherwise ``scale_std_`` times
    the predicted scale) and ``c = std_factor_``, the split-conformal factor that
    makes the 90% interval cover 90% of the held-out sites (errors are
    heavier-tailed than normal: curves differ in where they grow). [1]_ names
    this combination as future work (chapter 6).

    **Blend** (``shape_blend="ridge"``). A network fitted on simulated windows
    can be better than a linear map on simulated data and worse on patients
    (the simulator's surrogate differs from the patients' growth). The blend
    scores each candidate ``(alpha, w)`` by its forecast error on windows held
    out of both models, and the one-standard-error rule prefers the smaller
    network weight when the difference is within the noise.

    **Fitted state.** The forecasts use the ``shape_blend`` and ``shape_target``
    of the last ``fit``: ``set_params`` changes nothing until the next one (a
    warm fit after ``set_params(shape_blend=None)`` fine-tunes the network
    alone). The blend's errors are computed in units of the windows' typical
    scale and the SD by ``hypot``, so curves of any magnitude (1e-300 to 1e300)
    give the same forecast, rescaled.

    Sample weights: ``fit`` takes no ``sample_weight``: the scale and the shape
    models would both need them, and the calibration of the predictive SD;
    not implemented.

    **Limits.** The default scale model is linear in time and memory in the
    windows; the dissertation's GP scale model is cubic. The shape model's cost
    is its own (``DBNRegressor``). ``shape_blend="ridge"`` adds one SVD of the
    training windows' shape inputs (``n x p``, ``p = n_lags n_sites +
    n_intervals``) and keeps its factors for warm re-selection, ``p^2 + p
    n_sites`` floats, and up to 1,000 held-out windows for re-calibration.
    ``benchmarks/bench_mdc_scale.py`` measures the costs.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation: section 5.2 (regression set-up, normalisation, GP
       scale model), Fig. 5.2 (overall method), section 5.5 (Table 5.4).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn.linear_model import Ridge
    >>> from sklearn_predmodels.neural_network import MDCForecaster
    >>> s = np.linspace(0, 1, 21)
    >>> curves = np.array([[2 + (1 + 0.1 * t) * np.exp(-(s - c) ** 2 / 0.05)
    ...                     for t in range(5)] for c in np.linspace(0.3, 0.7, 12)])
    >>> X = curves[:, :3].reshape(12, -1)
    >>> y = curves[:, 3]
    >>> model = MDCForecaster(shape_estimator=Ridge(1e-3)).fit(X, y)
    >>> model.n_lags_, model.n_sites_, model.n_intervals_
    (3, 21, 0)
    >>> bool(np.abs(model.predict(X) - y).max() < 0.1)
    True
    >>> mean, sd = model.predict(X, return_std=True)
    >>> sd.shape
    (12, 21)
    """

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {
        "_shape_blend": lambda self: self.shape_blend,
        "_shape_target": lambda self: self.shape_target,
    }

    _parameter_constraints: dict = {
        "shape_estimator": [HasMethods(["fit", "predict"]), None],
        "scale_estimator": [HasMethods(["fit", "predict"]), None],
        "n_intervals": [
            StrOptions({"auto"}),
            Interval(Integral, 0, None, closed="left"),
        ],
        "shape_target": [StrOptions({"residual", "curve"})],
        "shape_blend": [StrOptions({"ridge"}), None],
        "calibration_fraction": [Interval(Real, 0, 0.5, closed="left")],
        "warm_start": ["boolean"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        shape_estimator=None,
        scale_estimator=None,
        *,
        n_intervals="auto",
        shape_target="curve",
        shape_blend="ridge",
        calibration_fraction=0.1,
        warm_start=False,
        verbose=0,
    ):
        self.shape_estimator = shape_estimator
        self.scale_estimator = scale_estimator
        self.n_intervals = n_intervals
        self.shape_target = shape_target
        self.shape_blend = shape_blend
        self.calibration_fraction = calibration_fraction
        self.warm_start = warm_start
        self.verbose = verbose

    # ------------------------------------------------------------------ helpers
    def _inputs(self, X):
        """Scale-model inputs, shape-model inputs and the last normalised curve."""
        blocks, intervals = split_windows(X, self.n_sites_, self.n_intervals_)
        if intervals.size and np.any(intervals <= 0):
            raise ValueError(
                "the interval columns of X must be positive (strictly increasing "
                "scan times)."
            )
        scales = curve_scale(blocks)
        shapes = blocks / scales[..., None]
        scale_in = np.hstack([scales / self.scale_unit_, intervals])
        shape_in = np.hstack([shapes.reshape(len(X), -1), intervals])
        return scale_in, shape_in, shapes[:, -1]

    def _check_layout(self, X, Y, warm):
        n_sites = Y.shape[1]
        if isinstance(self.n_intervals, (bool, np.bool_)):
            raise TypeError(
                f"n_intervals must be 'auto' or an int; got {self.n_intervals!r}."
            )
        if self.n_intervals != "auto" and self.n_intervals >= X.shape[1]:
            raise ValueError(
                f"n_intervals={self.n_intervals} leaves no curve columns in X "
                f"({X.shape[1]} columns)."
            )
        if warm and n_sites != self.n_sites_:
            raise ValueError(
                f"y has {n_sites} sites but the fitted forecaster has "
                f"{self.n_sites_}; warm_start needs curves of the same length."
            )
        n_intervals = infer_n_intervals(X.shape[1], n_sites, self.n_intervals)
        blocks, _ = split_windows(X, n_sites, n_intervals)
        if n_intervals not in (0, blocks.shape[1]):
            raise ValueError(
                f"n_intervals={n_intervals} but X holds {blocks.shape[1]} curves: "
                "give one interval per curve (the input gaps, then the forecast "
                "gap) or none."
            )
        return n_sites, blocks.shape[1], n_intervals

    def _fit_scale(self, scale_in, target, warm):
        if (
            warm
            and self.scale_estimator is None
            and isinstance(self.scale_estimator_, _LogGrowthRidge)
        ):
            self.scale_estimator_.set_params(warm_start=True)
        else:
            scale = self.scale_estimator
            self.scale_estimator_ = clone(
                _LogGrowthRidge(self.n_lags_) if scale is None else scale
            )
        self.scale_estimator_.fit(scale_in, target)
        if not _accepts_return_std(self.scale_estimator_):
            pred = np.asarray(self.scale_estimator_.predict(scale_in), dtype=float)
            self.scale_std_ = float(np.sqrt(np.mean((pred.ravel() / target - 1) ** 2)))
        else:
            self.scale_std_ = np.nan

    def _fit_shape(self, inputs, target, Y, warm):
        """Fit the shape model, holding out the last rows to calibrate the SD."""
        n = len(Y)
        n_cal = int(np.floor(self.calibration_fraction * n))
        split = n_cal >= _MIN_CALIBRATION and n - n_cal >= _MIN_CALIBRATION
        train = slice(0, n - n_cal) if split else slice(0, n)
        fit_target = target[:, 0] if self._single_output else target
        self.shape_estimator_.fit(inputs[1][train], fit_target[train])
        held = slice(n - n_cal, n) if split else train
        if self._shape_blend is not None:
            self._ridge_factors = ridge_path_factors(inputs[1][train], target[train])
            gcv = None
            if not split:  # no held-out rows: the penalty by GCV, w in-sample
                gcv = ridge_path_gcv(self._ridge_factors, target[train], BLEND_ALPHAS)
            self._select_blend([a[held] for a in inputs], Y[held], gcv)
            self._stored_calibration = None
            if split:  # kept to re-calibrate after a warm fit re-selects the blend
                keep = np.unique(
                    np.linspace(0, n_cal - 1, min(n_cal, _MAX_STORED_CALIBRATION))
                    .round()
                    .astype(int)
                ) + (n - n_cal)
                self._stored_calibration = (
                    tuple(a[keep] for a in inputs),
                    target[keep],
                    Y[keep],
                )
        if split or not (warm and hasattr(self, "shape_std_")):
            self._calibrate([a[held] for a in inputs], target[held], Y[held])

    def _calibrate(self, inputs, target, Y):
        """Per-site shape error SD, then one factor for a 90% interval that covers."""
        pred = self._shape_model_output(inputs[1])
        self.shape_std_ = np.sqrt(np.mean((target - pred) ** 2, axis=0))
        self._rescale_std(inputs, Y)

    def _rescale_std(self, inputs, Y):
        """``std_factor_``: the 90% interval covers 90% of the sites of ``Y``."""
        self.std_factor_ = 1.0
        mean, sd = self._forecast(*inputs, return_std=True)
        z = np.abs(Y - mean)[sd > 0] / sd[sd > 0]
        if self._shape_blend is not None:
            self.std_factor_ = conformal_factor(z)
        elif z.size:
            self.std_factor_ = float(max(np.quantile(z, 0.9) / _Z90, 1e-3))

    def _blend_errors(self, inputs, Y):
        """Squared errors ``(len(BLEND_ALPHAS), len(BLEND_WEIGHTS), len(Y))``.

        In units of the windows' typical scale (returned as ``unit``): their
        squares stay representable for curves of any magnitude (one common
        factor, so every choice is that of the errors in curve units).
        """
        scale_in, shape_in, last_shape = inputs
        unit = float(np.median(curve_scale(Y)))
        v, _ = self._predict_scale(scale_in, False)
        v, Y = v / unit, Y / unit
        net = self._network_output(shape_in)
        errors = np.empty((BLEND_ALPHAS.size, BLEND_WEIGHTS.size, len(Y)))
        for i, alpha in enumerate(BLEND_ALPHAS):
            coef, intercept = ridge_path_coef(self._ridge_factors, alpha)
            linear = shape_in @ coef + intercept
            for j, w in enumerate(BLEND_WEIGHTS):
                shape = (1 - w) * linear + w * net
                if self._shape_target == "residual":
                    shape = shape + last_shape
                errors[i, j] = np.mean((shape * v[:, None] - Y) ** 2, axis=1)
        return errors, unit

    def _set_blend(self, a, w):
        self.blend_alpha_ = float(BLEND_ALPHAS[a])
        self.blend_weight_ = float(BLEND_WEIGHTS[w])
        self.ridge_coef_, self.ridge_intercept_ = ridge_path_coef(
            self._ridge_factors, self.blend_alpha_
        )

    def _select_blend(self, inputs, Y, gcv=None):
        """Choose the blend's penalty and weight on the windows ``Y`` (held out).

        ``gcv``: penalties' GCV errors, which then fix the penalty (``Y`` are
        training windows, the weight is chosen in-sample).
        """
        errors, unit = self._blend_errors(inputs, Y)
        with np.errstate(over="ignore", under="ignore"):
            self.blend_errors_ = errors.mean(axis=2) * unit * unit
        if gcv is not None:
            errors[np.arange(BLEND_ALPHAS.size) != np.argmin(gcv)] = np.inf
        self._set_blend(*select_blend(errors))

    def _reselect_blend(self, inputs, Y):
        """Warm fit: re-select the blend only where re-selecting wins held out.

        The current blend is kept unless selecting on the new windows, validated
        by leave-one-window-out (``nested_selection_errors``), beats the
        current blend on them by more than one standard error
        (``wins_held_out``).
        """
        errors, unit = self._blend_errors(inputs, Y)
        with np.errstate(over="ignore", under="ignore"):
            self.blend_errors_ = errors.mean(axis=2) * unit * unit
        current = (
            int(np.argmin(np.abs(BLEND_ALPHAS - self.blend_alpha_))),
            int(np.argmin(np.abs(BLEND_WEIGHTS - self.blend_weight_))),
        )
        self.blend_reselected_ = wins_held_out(
            nested_selection_errors(errors), errors[current]
        )
        if self.blend_reselected_:
            self._set_blend(*select_blend(errors))

    def _validate_blend(self, inputs, Y):
        """Warm fit with a blend: the new windows may re-select it (held out)."""
        if not hasattr(self, "_ridge_factors"):
            raise ValueError(
                "warm_start with shape_blend needs a previous fit with the same "
                "shape_blend; fit once with warm_start=False first."
            )
        if len(Y) < _MIN_VALIDATION:
            return
        self._reselect_blend(inputs, Y)
        stored = self._stored_calibration
        if stored is None:  # the first fit held nothing out: the new windows
            self._rescale_std(inputs, Y)
            return
        if self.blend_reselected_:  # the profile of the new blend
            self._calibrate(*stored)
        # both sources, the new windows with the credibility n / (n + k)
        share = len(Y) / (len(Y) + _CREDIBILITY_WINDOWS)
        self.std_factor_ = weighted_conformal_factor(
            [
                self._standardised_errors(stored[0], stored[2]),
                self._standardised_errors(inputs, Y),
            ],
            [1.0 - share, share],
        )

    def _standardised_errors(self, inputs, Y):
        """``|error| / sd`` at every site of ``Y`` with the unscaled SD."""
        mean, sd = self._forecast(*inputs, return_std=True)
        sd = sd / self.std_factor_
        return np.abs(Y - mean)[sd > 0] / sd[sd > 0]

    def _network_output(self, shape_in):
        out = np.asarray(self.shape_estimator_.predict(shape_in), dtype=float)
        return out.reshape(len(shape_in), self.n_sites_)

    def _shape_model_output(self, shape_in):
        if self._shape_blend is None:
            return self._network_output(shape_in)
        w = self.blend_weight_
        shape = (1 - w) * (shape_in @ self.ridge_coef_ + self.ridge_intercept_)
        return shape + w * self._network_output(shape_in) if w > 0 else shape

    # ------------------------------------------------------------------ API
    @fit_context(prefer_skip_nested_validation=False)
    def fit(self, X, y):
        """Fit the scale and shape models on windows ``X`` and next curves ``y``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_lags * n_sites [+ n_lags])
            Consecutive curves, oldest first, then optionally the intervals.
        y : array-like of shape (n_samples, n_sites) or (n_samples,)
            The next curve (1-D for single-point "curves").

        Returns
        -------
        self : MDCForecaster
        """
        if isinstance(self.calibration_fraction, (bool, np.bool_)):
            raise TypeError(
                "calibration_fraction must be a number, not the bool "
                f"{self.calibration_fraction!r}."
            )
        warm = self.warm_start and hasattr(self, "shape_estimator_")
        X, y = validate_data(
            self, X, y, multi_output=True, y_numeric=True, reset=not warm
        )
        # what the output methods use, fixed at fit (set_params changes nothing
        # until the next fit)
        self._shape_blend, self._shape_target = self.shape_blend, self.shape_target
        Y = y.reshape(-1, 1) if y.ndim == 1 else y
        layout = self._check_layout(X, Y, warm)
        self.n_sites_, self.n_lags_, self.n_intervals_ = layout
        self._single_output = y.ndim == 1
        if not warm:
            blocks, _ = split_windows(X, self.n_sites_, self.n_intervals_)
            self.scale_unit_ = float(np.median(curve_scale(blocks[:, -1])))
        scale_in, shape_in, last_shape = self._inputs(X)
        target_scale = curve_scale(Y)
        _check_curve_spread(Y, target_scale)
        target_shape = Y / target_scale[:, None]
        if self._shape_target == "residual":
            target_shape = target_shape - last_shape

        if not warm:
            shape = self.shape_estimator
            self.shape_estimator_ = clone(
                _default_shape_estimator() if shape is None else shape
            )
        report = VerboseReporter("MDCForecaster", self.verbose)
        inputs = (scale_in, shape_in, last_shape)
        validate = warm and self._shape_blend is not None
        if validate:  # held out of every model: validate before correcting the scale
            self._validate_blend(inputs, Y)
            report(
                f"blend selected on {len(X)} new windows: alpha {self.blend_alpha_:g}"
                f", weight {self.blend_weight_:g}"
            )
        start = time.perf_counter()
        self._fit_scale(scale_in, target_scale / self.scale_unit_, warm)
        report(
            f"scale model fitted on {len(X)} windows "
            f"({time.perf_counter() - start:.2f} s)"
        )
        if not validate:
            start = time.perf_counter()
            self._fit_shape(inputs, target_shape, Y, warm)
            report(
                f"shape model {type(self.shape_estimator_).__name__} fitted and "
                f"calibrated ({time.perf_counter() - start:.2f} s)"
            )
        return self

    def _predict_scale(self, scale_in, return_std):
        if return_std and _accepts_return_std(self.scale_estimator_):
            v, sd = self.scale_estimator_.predict(scale_in, return_std=True)
            v, sd = (np.asarray(a, dtype=float).ravel() for a in (v, sd))
        else:
            v = np.asarray(self.scale_estimator_.predict(scale_in), dtype=float).ravel()
            sd = self.scale_std_ * np.abs(v)
        return v * self.scale_unit_, sd * self.scale_unit_

    def predict_scale(self, X, return_std=False):
        """Predicted scale ``max f_{t+1}`` of the next curve.

        Parameters
        ----------
        X : array-like of shape (n_samples, ``n_features_in_``)
        return_std : bool, default=False
            Also return the scale model's predictive SD.

        Returns
        -------
        scale : ndarray of shape (n_samples,)
        scale_std : ndarray of shape (n_samples,), only if ``return_std``
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        scale_in, _, _ = self._inputs(X)
        v, sd = self._predict_scale(scale_in, return_std)
        return (v, sd) if return_std else v

    def predict_exceedance(self, X, threshold):
        """Probability that the next curve's maximum exceeds ``threshold``.

        The clinical question of the dissertation's chapter 5 (repair is
        considered when the maximum diameter reaches 5.5 cm):
        ``P(max f_{t+1} > threshold)`` under a
        normal predictive distribution of the next scale with the scale model's
        mean and SD (:meth:`predict_scale` with ``return_std=True``).

        Parameters
        ----------
        X : array-like of shape (n_samples, ``n_features_in_``)
        threshold : float or array-like of shape (n_samples,)
            In the units of the curves (e.g. 5.5 for centimetres).

        Returns
        -------
        proba : ndarray of shape (n_samples,)
        """
        v, sd = self.predict_scale(X, return_std=True)
        try:
            kind = np.asarray(threshold).dtype.kind
        except (TypeError, ValueError):
            kind = "O"
        if kind not in "iuf":  # bools, strings and objects are not thresholds
            raise TypeError(
                f"threshold must be a number or an array of numbers; got {threshold!r}."
            )
        threshold = np.asarray(threshold, dtype=float)
        if threshold.ndim > 1 or threshold.size not in (1, len(v)):
            raise ValueError(
                f"threshold must be a number or have one value per row of X "
                f"({len(v)}); got shape {threshold.shape}."
            )
        if not np.all(np.isfinite(threshold)):
            raise ValueError("threshold must be finite.")
        with np.errstate(over="ignore"):  # a far threshold: z = +-inf, P = 0 or 1
            z = (threshold - v) / np.maximum(sd, np.finfo(float).tiny)
        return norm.sf(z)

    def predict(self, X, return_std=False):
        """Forecast the next curve: predicted shape times predicted scale.

        Parameters
        ----------
        X : array-like of shape (n_samples, ``n_features_in_``)
        return_std : bool, default=False
            Also return the predictive SD at every site (see Notes).

        Returns
        -------
        y_pred : ndarray of shape (n_samples, n_sites) or (n_samples,)
        y_std : ndarray of the same shape, only if ``return_std``
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        out = self._forecast(*self._inputs(X), return_std=return_std)
        _check_finite_forecast(out[0] if return_std else out)
        if self._single_output:
            return (out[0][:, 0], out[1][:, 0]) if return_std else out[:, 0]
        return out

    def _forecast(self, scale_in, shape_in, last_shape, return_std=False):
        v, v_sd = self._predict_scale(scale_in, return_std)
        shape = self._shape_model_output(shape_in)
        if self._shape_target == "residual":
            shape = shape + last_shape
        y = shape * v[:, None]
        if not return_std:
            return y
        # hypot: no overflow or underflow of the squares at any curve scale
        sd = np.hypot(shape * v_sd[:, None], v[:, None] * self.shape_std_)
        return y, self.std_factor_ * sd

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.single_output = True
        tags.target_tags.multi_output = True
        return tags
