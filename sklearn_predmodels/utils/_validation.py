"""Input validation shared by every estimator, on top of scikit-learn's.

scikit-learn's :func:`~sklearn.utils.validation.validate_data` casts
``datetime64``/``timedelta64`` arrays to their raw integer counts (nanoseconds,
days, ... depending on the unit) without a word, and keeps ``float16``, which
LAPACK does not support. These wrappers refuse time types with a ``TypeError``
naming the argument, and widen ``float16`` to ``float64`` (exactly), before
delegating to scikit-learn.
"""

import numpy as np
from sklearn.utils import validation as _sk

__all__ = ["check_array", "reject_time_dtypes", "validate_data"]


def _dtypes(value):
    dtypes = getattr(value, "dtypes", None)  # pandas DataFrame
    if dtypes is not None and not isinstance(value, np.ndarray):
        return list(np.atleast_1d(dtypes))
    dtype = getattr(value, "dtype", None)
    return [] if dtype is None else [dtype]


def reject_time_dtypes(value, name):
    """Raise ``TypeError`` when ``value`` holds dates or durations.

    Parameters
    ----------
    value : array-like
        The input; lists are left to scikit-learn's validation.
    name : str
        The argument's name, for the message.
    """
    for dtype in _dtypes(value):
        if getattr(dtype, "kind", None) in ("m", "M"):
            raise TypeError(
                f"{name} has dtype {dtype}: dates and durations are not numbers in a "
                "known unit. Convert them first, e.g. to years since a reference "
                "date: (t - t0) / np.timedelta64(1, 'D') / 365.25."
            )


def _widen_half(value):
    if any(
        getattr(dtype, "kind", None) == "f" and dtype.itemsize < 4
        for dtype in _dtypes(value)
    ):
        return value.astype(np.float64)
    return value


def _as_rectangular(value, name):
    """A list or tuple as an array, with a ValueError naming ``name`` when ragged."""
    try:
        return np.asarray(value)
    except ValueError:
        raise ValueError(
            f"{name} is a ragged sequence (rows of different lengths); give a "
            "rectangular array of shape (n_samples, n_features)."
        ) from None


def _prepare(value, name):
    if value is None or (isinstance(value, str) and value == "no_validation"):
        return value
    if isinstance(value, (str, bytes)):
        raise TypeError(
            f"{name} must be an array-like of numbers; got the {type(value).__name__} "
            f"{value!r:.60}."
        )
    if isinstance(value, (list, tuple)):
        value = _as_rectangular(value, name)
    reject_time_dtypes(value, name)
    return _widen_half(value)


def validate_data(_estimator, /, X="no_validation", y="no_validation", **kwargs):
    """scikit-learn's ``validate_data``, refusing time types and widening float16.

    Parameters
    ----------
    _estimator : estimator instance
    X, y : array-like or "no_validation"
    **kwargs
        Passed to :func:`sklearn.utils.validation.validate_data`.

    Returns
    -------
    out
        What scikit-learn's ``validate_data`` returns.
    """
    return _sk.validate_data(
        _estimator, X=_prepare(X, "X"), y=_prepare(y, "y"), **kwargs
    )


def check_array(array, *args, input_name="", **kwargs):
    """scikit-learn's ``check_array``, refusing time types and widening float16.

    Parameters
    ----------
    array : array-like
    *args, **kwargs
        Passed to :func:`sklearn.utils.validation.check_array`.
    input_name : str, default=""
        The argument's name, used in messages.

    Returns
    -------
    array : ndarray
    """
    array = _prepare(array, input_name or "array")
    return _sk.check_array(array, *args, input_name=input_name, **kwargs)
