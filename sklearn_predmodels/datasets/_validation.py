"""Argument validation shared by the simulators.

Each check raises a ``ValueError`` (or :class:`_ArgumentTypeError`, a
``TypeError`` that is also a ``ValueError``) whose message names the argument:
booleans are not numbers, NaN and infinity are refused, strictly positive
lengths and times must be normal floats (subnormals are refused).
"""

import math
from numbers import Integral, Real

import numpy as np
from sklearn.utils import check_random_state

_TINY = float(np.finfo(float).tiny)


class _ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type.

    Also a :class:`ValueError`, like scikit-learn's ``InvalidParameterError``, so
    that code catching either exception sees it.
    """


def _is_bool(value):
    return isinstance(value, (bool, np.bool_))


def _range_text(low, high, low_open, high_open):
    if high is None:
        if low == 0:
            return "a positive number" if low_open else "a non-negative number"
        return f"{'>' if low_open else '>='} {low}"
    if low is None:
        return f"{'<' if high_open else '<='} {high}"
    return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


def _in_range(value, low, high, low_open, high_open):
    """Elementwise: ``value`` lies in the range (NaN never does)."""
    ok = np.ones(np.shape(value), dtype=bool)
    if low is not None:
        ok &= (value > low) if low_open else (value >= low)
    if high is not None:
        ok &= (value < high) if high_open else (value <= high)
    return ok


def _check_scalar(
    value, name, *, low=None, high=None, low_open=False, high_open=False, integer=False
):
    """A finite real scalar (an int when ``integer``) in a range, as float (or int).

    Bools, strings, None and arrays raise a TypeError; NaN, infinity and values out
    of the range raise a ValueError, both naming ``name``. A positive quantity
    (``low=0, low_open=True``) must also be a normal float: subnormal values (below
    about 2.2e-308) have lost their precision.
    """
    wanted = "an int" if integer else "a real number"
    if _is_bool(value) or not isinstance(value, Integral if integer else Real):
        raise _ArgumentTypeError(
            f"{name} must be {wanted}; got {value!r} of type {type(value).__name__}."
        )
    if integer:
        value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:
            value = math.inf
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite; got {value!r}.")
    if not _in_range(value, low, high, low_open, high_open):
        raise ValueError(
            f"{name} must be {_range_text(low, high, low_open, high_open)}; "
            f"got {value!r}."
        )
    if low == 0 and low_open and not integer and value < _TINY:
        raise ValueError(
            f"{name} must be a positive normal float (at least {_TINY:.3g}); got "
            f"{value!r}, a subnormal number."
        )
    return value


def _check_array(values, name, *, low=None, high=None, low_open=False):
    """``values`` as a float ndarray of finite reals in a range.

    Raises a TypeError naming ``name`` for None, strings, bools and non-numeric or
    complex arrays, a ValueError for NaN, infinity or values out of the range. The
    result may share memory with ``values``: never write into it.
    """
    if values is None or isinstance(values, (str, bytes)):
        raise _ArgumentTypeError(
            f"{name} must be a number or an array of numbers; got {values!r}."
        )
    try:
        array = np.asarray(values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers: {exc}") from None
    if array.dtype == bool:
        raise _ArgumentTypeError(f"{name} must hold real numbers, not bools.")
    if array.dtype.kind == "O":
        try:
            array = array.astype(float)
        except OverflowError:
            raise ValueError(
                f"{name} must be finite (within the float range)."
            ) from None
        except (TypeError, ValueError):
            raise _ArgumentTypeError(
                f"{name} must hold real numbers; got {values!r}."
            ) from None
    elif array.dtype.kind not in "iuf":
        raise _ArgumentTypeError(
            f"{name} must hold real numbers; got an array of dtype {array.dtype}."
        )
    array = array.astype(float, copy=False)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite (no NaN or infinity).")
    if not np.all(_in_range(array, low, high, low_open, False)):
        raise ValueError(
            f"{name} must be {_range_text(low, high, low_open, False)} everywhere."
        )
    return array


def _check_bool(value, name):
    if not _is_bool(value):
        raise _ArgumentTypeError(f"{name} must be a bool; got {value!r}.")
    return bool(value)


def _check_random_state(random_state, name="random_state", *, generator=False):
    """``check_random_state`` with errors that name the argument (bools refused)."""
    if generator and isinstance(random_state, np.random.Generator):
        return random_state
    kinds = "None, an int in [0, 2**32 - 1], a RandomState instance" + (
        " or a numpy Generator" if generator else ""
    )
    if _is_bool(random_state) or not (
        random_state is None
        or isinstance(random_state, (Integral, np.random.RandomState))
    ):
        raise _ArgumentTypeError(f"{name} must be {kinds}; got {random_state!r}.")
    try:
        return check_random_state(random_state)
    except ValueError:
        raise ValueError(f"{name} must be {kinds}; got {random_state!r}.") from None


def _broadcast_shape(shapes, names):
    """The broadcast of ``shapes``; a ValueError naming the arguments if none."""
    try:
        return np.broadcast_shapes(*shapes)
    except ValueError:
        listed = ", ".join(f"{n} {tuple(sh)}" for n, sh in zip(names, shapes))
        who = ", ".join(names[:-1]) + " and " + names[-1]
        raise ValueError(f"{who} do not broadcast: shapes {listed}.") from None


def _n_elements(shape):
    return float(np.prod([float(v) for v in shape]))
