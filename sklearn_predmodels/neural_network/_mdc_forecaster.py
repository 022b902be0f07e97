"""Forecasting the next maximum diameter curve: scale and shape models (seed Fig. 5.2)."""

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context, clone
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.utils._param_validation import HasMethods
from sklearn.utils.validation import check_is_fitted, validate_data


def curve_scale(curves):
    """Normalisation scale of each curve: ``max_s |f(s)|`` over the last axis.

    For diameters (positive) this is the seed's ``max(f)`` (section 5.2); the
    absolute value keeps signed data well defined. A zero curve gets scale 1.
    """
    scale = np.max(np.abs(curves), axis=-1)
    return np.where(scale > 0, scale, 1.0)


def split_windows(X, n_sites):
    """Reshape windows ``(n, n_lags * n_sites)`` into curves ``(n, n_lags, n_sites)``."""
    n_samples, n_features = X.shape
    if n_features % n_sites:
        raise ValueError(
            f"X has {n_features} columns, not a multiple of the curve length "
            f"{n_sites} (the number of outputs of y): X must hold whole lagged "
            "curves [f_{t-2}, f_{t-1}, f_t] as made by make_mdc_windows."
        )
    return X.reshape(n_samples, n_features // n_sites, n_sites)


def _default_scale_estimator():
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(1.0, (1e-2, 1e3)) + WhiteKernel(
        1e-2, (1e-6, 1e1)
    )
    return GaussianProcessRegressor(kernel=kernel, normalize_y=True)


def _default_shape_estimator():
    from ._dbn import DBNRegressor

    return DBNRegressor()


class MDCForecaster(RegressorMixin, BaseEstimator):
    """Forecast the next maximum diameter curve from the previous ones (seed Fig. 5.2).

    Each row of ``X`` holds ``n_lags`` consecutive curves ``[f_{t-2}, f_{t-1}, f_t]``
    (each of ``n_sites`` points, the number of columns of ``y``) and ``y`` is the next
    curve ``f_{t+1}`` (section 5.2; see :func:`~sklearn_predmodels.datasets.make_mdc_windows`).
    Every curve is divided by its scale ``max f``; a *scale estimator* predicts the
    next scale from ``u = [max f_{t-2}, max f_{t-1}, max f_t]``, a *shape estimator*
    the normalised next curve from the normalised inputs, and the forecast is their
    product.

    Parameters
    ----------
    shape_estimator : estimator or None, default=None
        Multi-output regressor of the normalised next curve; None means
        ``DBNRegressor()`` (needs the ``deep`` extra). Cloned in :meth:`fit`.
    scale_estimator : estimator or None, default=None
        Regressor of the next scale; None means
        ``GaussianProcessRegressor(ConstantKernel() * RBF() + WhiteKernel(),
        normalize_y=True)`` (seed section 5.2, eqs. (4.3)-(4.4)). Cloned in :meth:`fit`.
    warm_start : bool, default=False
        If True and already fitted, :meth:`fit` fits the existing ``shape_estimator_``
        again instead of a fresh clone (a ``DBNRegressor(warm_start=True)`` then
        continues fine-tuning: the seed's artificial-then-real training). The scale
        estimator is always refitted from a clone.

    Attributes
    ----------
    shape_estimator_ : estimator
        The fitted shape model.
    scale_estimator_ : estimator
        The fitted scale model.
    n_lags_ : int
        Curves per input row (3 in the seed).
    n_sites_ : int
        Points per curve (221 in the seed).
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Defined only when X has feature names that are all strings.

    See Also
    --------
    DBNRegressor : The seed's shape model.
    sklearn.gaussian_process.GaussianProcessRegressor : The seed's scale model.

    Notes
    -----
    The scale of a curve is ``max_s |f(s)|``, the seed's ``max f`` for positive
    diameters (well defined for signed data too). Normalised curves lie in
    ``[-1, 1]`` (``(0, 1]`` for diameters), which suits the shape model's sigmoid
    output. The scale model's bias passes straight into the forecast, as the seed
    observes for its patient P5 (section 5.5.2).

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
    >>> model.n_lags_, model.n_sites_
    (3, 21)
    >>> bool(np.abs(model.predict(X) - y).max() < 0.1)
    True
    """

    _parameter_constraints: dict = {
        "shape_estimator": [HasMethods(["fit", "predict"]), None],
        "scale_estimator": [HasMethods(["fit", "predict"]), None],
        "warm_start": ["boolean"],
    }

    def __init__(self, shape_estimator=None, scale_estimator=None, *, warm_start=False):
        self.shape_estimator = shape_estimator
        self.scale_estimator = scale_estimator
        self.warm_start = warm_start

    def _split(self, X, y=None):
        """Scales ``(n, n_lags)`` and normalised windows ``(n, n_lags * n_sites)``."""
        blocks = split_windows(X, self.n_sites_ if y is None else y.shape[1])
        scales = curve_scale(blocks)
        return scales, (blocks / scales[..., None]).reshape(X.shape[0], -1)

    @_fit_context(prefer_skip_nested_validation=False)
    def fit(self, X, y):
        """Fit the scale and shape models on windows ``X`` and next curves ``y``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_lags * n_sites)
            Consecutive curves, oldest first.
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
        if warm and Y.shape[1] != self.n_sites_:
            raise ValueError(
                f"y has {Y.shape[1]} sites but the fitted forecaster has "
                f"{self.n_sites_}; warm_start needs curves of the same length."
            )
        scales, shapes_X = self._split(X, Y)
        target_scale = curve_scale(Y)
        target_shape = Y / target_scale[:, None]

        self.n_sites_ = Y.shape[1]
        self.n_lags_ = X.shape[1] // self.n_sites_
        self._single_output = y.ndim == 1

        if not warm:
            shape = self.shape_estimator
            self.shape_estimator_ = clone(
                _default_shape_estimator() if shape is None else shape
            )
        scale = self.scale_estimator
        self.scale_estimator_ = clone(
            _default_scale_estimator() if scale is None else scale
        )
        self.scale_estimator_.fit(scales, target_scale)
        self.shape_estimator_.fit(
            shapes_X, target_shape[:, 0] if self._single_output else target_shape
        )
        return self

    def predict_scale(self, X):
        """Predicted scale ``max f_{t+1}`` of the next curve (seed section 5.2).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_lags * n_sites)

        Returns
        -------
        scale : ndarray of shape (n_samples,)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        scales, _ = self._split(X)
        return np.asarray(self.scale_estimator_.predict(scales), dtype=float).ravel()

    def predict(self, X):
        """Forecast the next curve: predicted shape times predicted scale.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_lags * n_sites)

        Returns
        -------
        y_pred : ndarray of shape (n_samples, n_sites) or (n_samples,)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        scales, shapes_X = self._split(X)
        scale = np.asarray(self.scale_estimator_.predict(scales), dtype=float).ravel()
        shape = np.asarray(self.shape_estimator_.predict(shapes_X), dtype=float)
        shape = shape.reshape(X.shape[0], self.n_sites_)
        y = shape * scale[:, None]
        return y[:, 0] if self._single_output else y

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.single_output = True
        tags.target_tags.multi_output = True
        return tags
