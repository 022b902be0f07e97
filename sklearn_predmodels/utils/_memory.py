"""Memory guard: estimate the bytes an argument-driven allocation needs, refuse above a budget.

Functions whose allocations grow with their arguments (grid sizes, numbers of terms,
scan counts, window counts) call :func:`check_memory` with their estimate *before*
allocating, so that one absurd argument gives a clear error instead of a process that
grows until the kernel kills it.

The budget defaults to 4 GiB. Change it for a whole session with the environment
variable ``SKLEARN_PREDMODELS_MEMORY_BUDGET`` (bytes, or a number with a ``K``/``M``/``G``/``T``
suffix, read when checked) or for a block of code with the :func:`memory_budget`
context manager; ``None`` (or ``0`` or ``none`` in the variable) switches the guard off.

A budget is a finite, positive number of bytes: a fraction of a byte is rounded up
(``0.5`` is a budget of one byte, which refuses every estimate; it never switches the
guard off), and NaN, infinite or negative values are refused with a ``ValueError``
(an unlimited budget is spelled ``None``, ``0`` or ``none``, never ``inf``).
"""

import contextlib
import math
import os
import threading
from numbers import Integral, Real

__all__ = ["MemoryBudgetError", "check_memory", "get_memory_budget", "memory_budget"]

DEFAULT_MEMORY_BUDGET = 4 * 1024**3
_ENV_VAR = "SKLEARN_PREDMODELS_MEMORY_BUDGET"
_UNSET = object()
_local = threading.local()
_SUFFIXES = {"K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}


class MemoryBudgetError(ValueError, MemoryError):
    """An estimated allocation exceeds the memory budget.

    Subclasses :class:`ValueError` (an argument is out of range) and
    :class:`MemoryError` (the allocation would not be affordable).
    """


def _whole_bytes(value, source):
    """A finite, positive number of bytes, rounded up; ``source`` names the setting."""
    if isinstance(value, Integral):
        if value <= 0:
            raise ValueError(f"{source} must be > 0 bytes; got {value!r}.")
        return int(value)
    value = float(value)
    if math.isnan(value) or math.isinf(value):
        raise ValueError(
            f"{source} must be a finite number of bytes; got {value!r} (switch the "
            "guard off with None, or 0 in the environment variable)."
        )
    if value <= 0:
        raise ValueError(f"{source} must be > 0 bytes; got {value!r}.")
    return int(math.ceil(value))


def _parse_budget(text):
    raw = text
    text = text.strip().upper()
    if text == "NONE":
        return None
    text = text.removesuffix("B").removesuffix("I")
    factor = 1
    if text and text[-1] in _SUFFIXES:
        factor = _SUFFIXES[text[-1]]
        text = text[:-1]
    source = f"{_ENV_VAR}={raw!r}"
    try:
        number = float(text)
    except ValueError:
        raise ValueError(
            f"{source} is not a byte count (e.g. 8G, 512M or 1000000000; 0 or none "
            "switches the guard off)"
        ) from None
    if number == 0:
        return None
    if number < 0:
        raise ValueError(f"{_ENV_VAR} must be >= 0, got {raw!r}")
    return _whole_bytes(number * factor, source)


def get_memory_budget():
    """Return the memory budget in bytes in force for this thread, or None (no guard).

    Returns
    -------
    budget : int or None
        The innermost :func:`memory_budget` value, else ``SKLEARN_PREDMODELS_MEMORY_BUDGET``,
        else ``DEFAULT_MEMORY_BUDGET`` (4 GiB).

    Raises
    ------
    ValueError
        Naming ``SKLEARN_PREDMODELS_MEMORY_BUDGET`` if it is not a byte count, or is
        negative, NaN or infinite (``0`` and ``none`` switch the guard off).
    """
    stack = getattr(_local, "stack", None)
    if stack:
        return stack[-1]
    if os.environ.get(_ENV_VAR):
        return _parse_budget(os.environ[_ENV_VAR])
    return DEFAULT_MEMORY_BUDGET


@contextlib.contextmanager
def memory_budget(n_bytes):
    """Set the memory budget for the code in the ``with`` block (this thread only).

    Parameters
    ----------
    n_bytes : int, float or None
        Largest estimated allocation allowed, in bytes (> 0 and finite; a fraction
        is rounded up); None switches the guard off.

    Raises
    ------
    TypeError
        If ``n_bytes`` is not a number (bools included) or None.
    ValueError
        If ``n_bytes`` is not positive, or is NaN or infinite (spell "no limit"
        as None).

    Examples
    --------
    >>> from sklearn_predmodels.utils import memory_budget, check_memory
    >>> with memory_budget(1000):
    ...     check_memory(8 * 100, "a 100-element work array")
    >>> with memory_budget(None):
    ...     check_memory(10**15, "anything")
    """
    if n_bytes is not None:
        if isinstance(n_bytes, bool) or not isinstance(n_bytes, Real):
            raise TypeError(f"n_bytes must be a number or None, got {n_bytes!r}")
        n_bytes = _whole_bytes(n_bytes, "n_bytes")
    stack = getattr(_local, "stack", None)
    if stack is None:
        stack = _local.stack = []
    stack.append(n_bytes)
    try:
        yield
    finally:
        stack.pop()


def _human(n_bytes):
    try:
        n_bytes = float(n_bytes)
    except OverflowError:
        n_bytes = math.inf
    for unit, size in (("TiB", 1024**4), ("GiB", 1024**3), ("MiB", 1024**2)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} bytes"


def check_memory(n_bytes, what, hint=""):
    """Raise :class:`MemoryBudgetError` when an estimated allocation exceeds the budget.

    Parameters
    ----------
    n_bytes : float
        Estimated bytes of the allocation (compute it in float: no integer overflow);
        NaN or infinite estimates are above every budget.
    what : str
        What would be allocated, named by the arguments that size it, e.g.
        ``"the (n_terms, n_outputs) coefficient matrix for n_terms=781250"``.
    hint : str, default=""
        What the user can change to get under the budget.

    Raises
    ------
    MemoryBudgetError
        Naming ``what``, the estimate, the budget, ``hint`` and how to raise the budget.
    """
    budget = get_memory_budget()
    # an estimate that is NaN (e.g. 0 * inf from absurd arguments) is refused too
    if budget is None or n_bytes <= budget:
        return
    message = f"{what} needs about {_human(n_bytes)}, above the memory budget of {_human(budget)}"
    if hint:
        message += f"; {hint}"
    message += (
        f". Raise the budget with sklearn_predmodels.utils.memory_budget(n_bytes) "
        f"or the environment variable {_ENV_VAR} if the machine has the memory."
    )
    raise MemoryBudgetError(message)
