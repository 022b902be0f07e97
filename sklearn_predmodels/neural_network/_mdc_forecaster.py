"""Forecasting the next maximum diameter curve: scale and shape models (seed Fig. 5.2)."""

import inspect
import time
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context, clone
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.utils._param_validation import HasMethods, Interval, StrOptions
from sklearn.utils.validation import check_is_fitted, validate_data

from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ._mdc_scale import _LogGrowthRidge

# fewest held-out windows (and fewest left to train on) for the calibration split
_MIN_CALIBRATION = 10
_Z90 = 1.6448536269514722  # standard normal 95% quantile: 90% central interval


def curve_scale(curves):
    """Normalisation scale of each curve: ``max_s |f(s)|`` over the last axis.

    For diameters (positive) this is the seed's ``max(f)`` (section 5.2); the
    absolute value keeps signed data well defined. A zero curve gets scale 1.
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


def seed_scale_estimator():
    """The seed's scale model: a GP on the recent scales (section 5.2).

    ``GaussianProcessRegressor(ConstantKernel() * RBF() + WhiteKernel(),
    normalize_y=True)``, eqs. (4.3)-(4.4). O(n^3) time and O(n^2) memory in
    the windows (28 s at 1,000 windows, 7.2 GB at 10,000, see
    ``benchmarks/bench_mdc_scale.py``).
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


class MDCForecaster(DocLinkMixin, RegressorMixin, BaseEstimator):
    """Forecast the next maximum diameter curve from the previous ones (seed Fig. 5.2).

    Each row of ``X`` holds ``n_lags`` consecutive curves ``[f_{t-2}, f_{t-1}, f_t]``
    (each of ``n_sites`` points, the number of columns of ``y``), optionally
    followed by the ``n_lags`` scan intervals (input gaps, then the gap to the
    forecast scan), and ``y`` is the next curve ``f_{t+1}`` (section 5.2; see
    :func:`~sklearn_predmodels.datasets.make_mdc_windows`). Every curve is divided
    by its scale ``max f``; a *scale estimator* predicts the next scale from
    ``u = [max f_{t-2}, max f_{t-1}, max f_t]`` and the intervals, a *shape
    estimator* the normalised next curve from the normalised inputs and the
    intervals, and the forecast is their product.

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
        The seed's GP is ``seed_scale_estimator()`` (``sklearn_predmodels.neural_network._mdc_scale``). Cloned in :meth:`fit`.
    n_intervals : "auto" or int, default="auto"
        Interval columns at the end of ``X``. "auto": none when the width of
        ``X`` is a multiple of ``n_sites``, else ``n_lags`` (the layout of
        ``make_mdc_windows(curves, times=...)``); single-point curves
        (``n_sites = 1``) need it explicitly.
    shape_target : {"curve", "residual"}, default="curve"
        "curve": the shape estimator predicts the normalised next curve
        ``f_{t+1} / max f_{t+1}`` (the seed's design). "residual": it predicts
        the change ``f_{t+1} / max f_{t+1} - f_t / max f_t`` from the last
        normalised curve, so that a shape model that learns nothing reproduces
        the last curve's shape (persistence is the starting point). On the
        chapter's simulated cohort "residual" was worse (DBN 0.093 against 0.083
        cm, ridge 0.077 against 0.073 cm mean RMSE): the last curve carries its
        measurement noise into the forecast, while the seed's target lets the
        model average the input curves.
    calibration_fraction : float in [0, 0.5), default=0.1
        Fraction of the windows (the last rows: whole series when ``X`` comes
        from ``make_mdc_windows``, which orders rows by series) held out of the
        shape model's training to estimate its per-site error, used by
        ``predict(X, return_std=True)``. Used only when it holds out at least 10
        windows and leaves at least 10; otherwise the shape model trains on every
        window and its error comes from the training residuals (optimistic),
        or, in a warm fit, stays that of the previous fit.
    verbose : int, default=0
        ``1``: one line per stage of :meth:`fit` (scale model, shape model,
        calibration) with its time, through the ``"sklearn_predmodels"`` logger
        (printed when logging is not configured). The shape model reports on its own
        ``verbose`` (e.g. ``DBNRegressor(verbose=1)``: pre-training and epochs).
    warm_start : bool, default=False
        If True and already fitted, :meth:`fit` fits the existing ``shape_estimator_``
        again instead of a fresh clone (a ``DBNRegressor(warm_start=True)`` then
        continues fine-tuning: the seed's artificial-then-real training), and the
        default scale model is refitted as a correction of the previous one
        (shrunk toward it, so a few patient windows adjust a model fitted on
        thousands of simulated ones). A user scale estimator is refitted from a
        clone.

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
        (``mean +- 1.645 sd``) cover 90% of the held-out sites.
    scale_std_ : float
        Relative SD of the next scale for scale models without ``return_std``
        (training residuals).
    n_lags_ : int
        Curves per input row (3 in the seed).
    n_sites_ : int
        Points per curve (221 in the seed).
    n_intervals_ : int
        Interval columns of ``X``.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Defined only when X has feature names that are all strings.

    See Also
    --------
    DBNRegressor : The seed's shape model.
    sklearn_predmodels.datasets.make_mdc_windows : Windows with intervals.

    Notes
    -----
    The scale of a curve is ``max_s |f(s)|``, the seed's ``max f`` for positive
    diameters (well defined for signed data too). Normalised curves lie in
    ``[-1, 1]`` (``(0, 1]`` for diameters), which suits the shape model's sigmoid
    output. The scale model's bias passes straight into the forecast, as the seed
    observes for its patient P5 (section 5.5.2); a scale model that knows the
    interval to the forecast scan does not overshoot short gaps.

    The predictive SD (``return_std=True``) treats the shape and scale errors as
    independent: ``sd^2 = c^2 [(shape sd_v)^2 + (v shape_std_)^2]`` per site, with
    ``sd_v`` the scale model's predictive SD (its ``predict(return_std=True)``
    when it has one, for the default model from its leave-one-out residuals;
    otherwise ``scale_std_`` times the predicted scale) and ``c = std_factor_``,
    which scales the 90% interval to cover 90% of the held-out sites (errors
    are heavier-tailed than normal: curves differ in where they grow). The seed names this
    combination as future work (chapter 6).

    Sample weights: ``fit`` takes no ``sample_weight``: the scale and the shape
    models would both need them, and the calibration of the predictive SD;
    not implemented.

    **Limits.** The default scale model (a ridge on a few columns per window) fits
    10,000 windows in about 6 s with 27 MB and 100,000 in 39 s with 272 MB
    (``benchmarks/bench_mdc_scale.py``); the seed's GP scale model is cubic in the
    windows (about 35 s at 500). The shape model's cost is its own (``DBNRegressor``).

    References
    ----------
    Seed dissertation, section 5.2 (regression set-up, normalisation, GP scale
    model), Fig. 5.2 (overall method), section 5.5 (Table 5.4).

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

    _parameter_constraints: dict = {
        "shape_estimator": [HasMethods(["fit", "predict"]), None],
        "scale_estimator": [HasMethods(["fit", "predict"]), None],
        "n_intervals": [
            StrOptions({"auto"}),
            Interval(Integral, 0, None, closed="left"),
        ],
        "shape_target": [StrOptions({"residual", "curve"})],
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
        calibration_fraction=0.1,
        warm_start=False,
        verbose=0,
    ):
        self.shape_estimator = shape_estimator
        self.scale_estimator = scale_estimator
        self.n_intervals = n_intervals
        self.shape_target = shape_target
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
        if split or not (warm and hasattr(self, "shape_std_")):
            held = slice(n - n_cal, n) if split else train
            self._calibrate([a[held] for a in inputs], target[held], Y[held])

    def _calibrate(self, inputs, target, Y):
        """Per-site shape error SD, then one factor for a 90% interval that covers."""
        pred = self._shape_model_output(inputs[1])
        self.shape_std_ = np.sqrt(np.mean((target - pred) ** 2, axis=0))
        self.std_factor_ = 1.0
        mean, sd = self._forecast(*inputs, return_std=True)
        z = np.abs(Y - mean)[sd > 0] / sd[sd > 0]
        if z.size:
            self.std_factor_ = float(max(np.quantile(z, 0.9) / _Z90, 1e-3))

    def _shape_model_output(self, shape_in):
        out = np.asarray(self.shape_estimator_.predict(shape_in), dtype=float)
        return out.reshape(len(shape_in), self.n_sites_)

    # ------------------------------------------------------------------ API
    @_fit_context(prefer_skip_nested_validation=False)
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
        warm = self.warm_start and hasattr(self, "shape_estimator_")
        X, y = validate_data(
            self, X, y, multi_output=True, y_numeric=True, reset=not warm
        )
        Y = y.reshape(-1, 1) if y.ndim == 1 else y
        layout = self._check_layout(X, Y, warm)
        self.n_sites_, self.n_lags_, self.n_intervals_ = layout
        self._single_output = y.ndim == 1
        if not warm:
            blocks, _ = split_windows(X, self.n_sites_, self.n_intervals_)
            self.scale_unit_ = float(np.median(curve_scale(blocks[:, -1])))
        scale_in, shape_in, last_shape = self._inputs(X)
        target_scale = curve_scale(Y)
        target_shape = Y / target_scale[:, None]
        if self.shape_target == "residual":
            target_shape = target_shape - last_shape

        if not warm:
            shape = self.shape_estimator
            self.shape_estimator_ = clone(
                _default_shape_estimator() if shape is None else shape
            )
        report = VerboseReporter("MDCForecaster", self.verbose)
        start = time.perf_counter()
        self._fit_scale(scale_in, target_scale / self.scale_unit_, warm)
        report(
            f"scale model fitted on {len(X)} windows "
            f"({time.perf_counter() - start:.2f} s)"
        )
        start = time.perf_counter()
        self._fit_shape((scale_in, shape_in, last_shape), target_shape, Y, warm)
        report(
            f"shape model {type(self.shape_estimator_).__name__} fitted and calibrated "
            f"({time.perf_counter() - start:.2f} s)"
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
        """Predicted scale ``max f_{t+1}`` of the next curve (seed section 5.2).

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
        if self._single_output:
            return (out[0][:, 0], out[1][:, 0]) if return_std else out[:, 0]
        return out

    def _forecast(self, scale_in, shape_in, last_shape, return_std=False):
        v, v_sd = self._predict_scale(scale_in, return_std)
        shape = self._shape_model_output(shape_in)
        if self.shape_target == "residual":
            shape = shape + last_shape
        y = shape * v[:, None]
        if not return_std:
            return y
        sd = np.sqrt((shape * v_sd[:, None]) ** 2 + (v[:, None] * self.shape_std_) ** 2)
        return y, self.std_factor_ * sd

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.single_output = True
        tags.target_tags.multi_output = True
        return tags
