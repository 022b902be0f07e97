"""Localization metrics of the dissertation's chapter 2: RMSE (2.12), maximum error, compression ratio."""

from numbers import Integral

import numpy as np
from sklearn.utils import check_consistent_length
from sklearn.utils._param_validation import Interval, validate_params


def _as_positions(value, name):
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"{name} must be a numeric array of positions; got {value!r:.80}"
        ) from exc


def _position_errors(y_true, y_pred, scaled=False):
    """Euclidean errors; ``scaled=True`` returns ``(errors / peak, peak)``.

    The errors are computed from the differences divided by their largest
    magnitude, so positions anywhere in double precision's range neither
    overflow nor underflow when squared.
    """
    y_true = _as_positions(y_true, "y_true")
    y_pred = _as_positions(y_pred, "y_pred")
    if y_true.ndim == 1:
        y_true = y_true[:, None]
    if y_pred.ndim == 1:
        y_pred = y_pred[:, None]
    if y_true.ndim != 2 or y_pred.ndim != 2:
        raise ValueError("positions must be 1-D or 2-D arrays of shape (n_samples, d).")
    check_consistent_length(y_true, y_pred)
    if y_true.shape[1] != y_pred.shape[1]:
        raise ValueError(
            f"y_true and y_pred have different position dimensions: "
            f"{y_true.shape[1]} and {y_pred.shape[1]}."
        )
    if y_true.shape[0] == 0:
        raise ValueError("at least one position is needed.")
    if y_true.shape[1] == 0:
        raise ValueError("positions need at least one coordinate (d >= 1).")
    if not (np.all(np.isfinite(y_true)) and np.all(np.isfinite(y_pred))):
        raise ValueError("positions contain NaN or infinity (y_true or y_pred).")
    with np.errstate(over="ignore"):
        diff = y_true - y_pred
    peak = float(np.max(np.abs(diff)))
    if not np.isfinite(peak):
        raise ValueError(
            "y_true - y_pred overflows double precision (positions near 1e308); "
            "rescale the positions."
        )
    unit = diff / peak if peak > 0 else diff
    errors = np.sqrt(np.sum(unit * unit, axis=1))
    if scaled:
        return errors, (peak if peak > 0 else 1.0)
    return errors * (peak if peak > 0 else 1.0)


@validate_params(
    {"y_true": ["array-like"], "y_pred": ["array-like"]},
    prefer_skip_nested_validation=True,
)
def localization_rmse(y_true, y_pred):
    """Root mean squared Euclidean position error ([1]_ eq. (2.12)).

    ``sqrt(mean_i ||s_i - s_hat_i||^2)``: the Euclidean norm of each position
    error, not the per-coordinate RMSE that
    :func:`sklearn.metrics.root_mean_squared_error` averages over outputs.

    Parameters
    ----------
    y_true : array-like of shape (n_samples, d) or (n_samples,)
        True positions (a 1-D array is ``n_samples`` positions on a line).
    y_pred : array-like of shape (n_samples, d) or (n_samples,)
        Estimated positions, of the same shape. NaN or infinity in either
        raises a ``ValueError``.

    Returns
    -------
    rmse : float
        In the units of the positions (lower is better).

    See Also
    --------
    max_position_error : the largest of the same errors (``e_max`` of Tables 2.1-2.2).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2, eq. (2.12).

    Examples
    --------
    >>> from sklearn_predmodels.metrics import localization_rmse
    >>> localization_rmse([[0, 0], [1, 1]], [[3, 4], [1, 1]])
    3.5355...
    """
    errors, peak = _position_errors(y_true, y_pred, scaled=True)
    return float(peak * np.sqrt(np.mean(errors**2)))


@validate_params(
    {"y_true": ["array-like"], "y_pred": ["array-like"]},
    prefer_skip_nested_validation=True,
)
def max_position_error(y_true, y_pred):
    """Largest Euclidean position error, ``e_max`` of [1]_ Tables 2.1-2.2.

    Parameters
    ----------
    y_true : array-like of shape (n_samples, d) or (n_samples,)
        True positions (a 1-D array is ``n_samples`` positions on a line).
    y_pred : array-like of shape (n_samples, d) or (n_samples,)
        Estimated positions, of the same shape.

    Returns
    -------
    e_max : float
        ``max_i ||s_i - s_hat_i||``.

    See Also
    --------
    localization_rmse : the root mean square of the same errors.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2, section 2.4.4.

    Examples
    --------
    >>> from sklearn_predmodels.metrics import max_position_error
    >>> max_position_error([[0, 0], [1, 1]], [[3, 4], [1, 1]])
    5.0
    """
    return float(np.max(_position_errors(y_true, y_pred)))


#: ``max_error`` is the name the chapter-2 tables use for ``e_max``; unlike
#: :func:`sklearn.metrics.max_error` (the largest absolute residual of one
#: target) it is the largest Euclidean distance between positions.
max_error = max_position_error


@validate_params(
    {
        "n_features": [Interval(Integral, 1, None, closed="left"), "array-like"],
        "n_selected": [Interval(Integral, 1, None, closed="left"), None],
    },
    prefer_skip_nested_validation=True,
)
def compression_ratio(n_features, n_selected=None):
    """Number of original features over number of selected ones ([1]_ section 2.4.4).

    Parameters
    ----------
    n_features : int or array-like of bool
        The number of original features, or a support mask (as
        ``BackwardElimination.support_``), whose length and sum are then used.
    n_selected : int or None, default=None
        The number of selected features; required when ``n_features`` is an int.

    Returns
    -------
    ratio : float

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2, section 2.4.4 (after its
       reference [95]).

    Examples
    --------
    >>> from sklearn_predmodels.metrics import compression_ratio
    >>> compression_ratio(128, 20)
    6.4
    >>> compression_ratio([True, False, False, True])
    2.0
    """
    if isinstance(n_features, (bool, np.bool_)) or isinstance(
        n_selected, (bool, np.bool_)
    ):
        raise TypeError("n_features and n_selected must be ints, not booleans.")
    if not isinstance(n_features, Integral):
        mask = np.asarray(n_features)
        if mask.dtype != bool or mask.ndim != 1:
            raise TypeError("n_features must be an int or a 1-D boolean support mask.")
        if n_selected is not None:
            raise ValueError("give n_selected only with an int n_features.")
        n_features, n_selected = mask.size, int(mask.sum())
        if n_selected == 0:
            raise ValueError("the support mask selects no feature.")
    elif n_selected is None:
        raise ValueError("n_selected is required when n_features is an int.")
    if n_selected > n_features:
        raise ValueError(
            f"n_selected={n_selected} exceeds the number of features {n_features}."
        )
    return float(n_features) / float(n_selected)
