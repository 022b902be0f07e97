"""Checks of numeric constructor parameters shared by the estimators.

scikit-learn's parameter validation lets two kinds of bad numbers through:

- ``Interval(Integral, ...)`` and ``Interval(Real, ...)`` accept booleans
  (``True`` is the integer 1) and, with an open upper end, infinity;
  :class:`NumberInterval` refuses both, with scikit-learn's message naming the
  parameter;
- ``"array-like"`` accepts anything NumPy can turn into an array, and
  ``np.asarray`` of a ragged list of lists raises deep inside the computation
  (or builds an object array); :func:`float_parameter` converts an array
  parameter up front, with errors naming it.
"""

import math
from numbers import Integral, Real

import numpy as np
from sklearn.utils._param_validation import Interval

__all__ = ["NumberInterval", "N_JOBS_CONSTRAINT", "float_parameter"]


class NumberInterval(Interval):
    """scikit-learn's ``Interval`` that refuses booleans and non-finite numbers.

    Parameters
    ----------
    type, left, right, closed
        As :class:`sklearn.utils._param_validation.Interval`.
    """

    def is_satisfied_by(self, val):
        if isinstance(val, (bool, np.bool_)):
            return False
        if isinstance(val, Real) and not math.isfinite(val):
            return False
        return super().is_satisfied_by(val)

    def __str__(self):
        return f"{super().__str__()} (finite, not a bool)"


#: ``_parameter_constraints`` entry of every ``n_jobs`` parameter: ``None`` (one
#: worker unless a :func:`joblib.parallel_config` context says otherwise), a
#: positive number of workers, or a negative one counted back from the number of
#: CPUs as joblib does (``-1``: all of them); ``0`` and booleans are refused.
N_JOBS_CONSTRAINT = [
    None,
    NumberInterval(Integral, 1, None, closed="left"),
    NumberInterval(Integral, None, -1, closed="right"),
]


def _holds_bool(value):
    """Whether a (nested) list or tuple holds a boolean (NumPy would make it 0/1)."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_holds_bool(v) for v in value)
    return False


def float_parameter(value, name, *, finite=True):
    """An array parameter as a new float64 array, or an error naming ``name``.

    Parameters
    ----------
    value : array-like
        The parameter's value (a number, a sequence, nested sequences).
    name : str
        The parameter's name, for the messages.
    finite : bool, default=True
        Also refuse NaN and infinity.

    Returns
    -------
    array : ndarray of float64
        A copy: the caller's value is never modified.

    Raises
    ------
    ValueError
        For a ragged sequence (rows of different lengths), non-numeric entries
        (strings, objects) and, with ``finite``, NaN or infinity.
    TypeError
        For booleans, complex numbers, dates and durations.
    """
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be numeric; got the string {value!r:.100}.")
    if _holds_bool(value):
        raise TypeError(f"{name} must hold numbers, not booleans; got {value!r:.100}.")
    try:
        arr = np.asarray(value)
    except ValueError:
        raise ValueError(
            f"{name} must be a rectangular array of numbers; got a ragged "
            f"sequence (rows of different lengths): {value!r:.100}."
        ) from None
    kind = arr.dtype.kind
    if kind == "b":
        raise TypeError(f"{name} must hold numbers, not booleans; got {value!r:.100}.")
    if kind in "cmM":
        raise TypeError(
            f"{name} must hold real numbers; got dtype {arr.dtype}: {value!r:.100}."
        )
    if kind == "O" and any(
        isinstance(v, (list, tuple, np.ndarray)) for v in arr.ravel()
    ):
        raise ValueError(
            f"{name} must be a rectangular array of numbers; got a ragged "
            f"sequence (rows of different lengths): {value!r:.100}."
        )
    if kind == "O" and any(isinstance(v, (bool, np.bool_)) for v in arr.ravel()):
        raise TypeError(f"{name} must hold numbers, not booleans; got {value!r:.100}.")
    try:
        arr = arr.astype(np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric; got {value!r:.100}.") from None
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(
            f"{name} must be finite (no NaN or infinity); got {value!r:.100}."
        )
    return arr
