"""Memory guard: estimate the bytes an argument-driven allocation needs, refuse above a budget.

Functions whose allocations grow with their arguments (grid sizes, numbers of terms,
scan counts, window counts) call :func:`check_memory` with their estimate *before*
allocating, so that one absurd argument gives a clear error instead of a process that
grows until the kernel kills it.

The budget defaults to 4 GiB. Change it for a whole session with the environment
variable ``SKLEARN_PREDMODELS_MEMORY_BUDGET`` (bytes, or a number with a ``K``/``M``/``G``
suffix, read when checked) or for a block of code with the :func:`memory_budget`
context manager; ``None`` (or ``0`` in the variable) switches the guard off.
"""

import contextlib
import os
import threading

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


def _parse_budget(text):
    text = text.strip().upper().removesuffix("B").removesuffix("I")
    factor = 1
    if text and text[-1] in _SUFFIXES:
        factor = _SUFFIXES[text[-1]]
        text = text[:-1]
    try:
        value = float(text) * factor
    except ValueError:
        raise ValueError(
            f"{_ENV_VAR}={os.environ[_ENV_VAR]!r} is not a byte count "
            "(e.g. 8G, 512M or 1000000000)"
        ) from None
    if value < 0:
        raise ValueError(f"{_ENV_VAR} must be >= 0, got {os.environ[_ENV_VAR]!r}")
    return None if value == 0 else int(value)


def get_memory_budget():
    """Return the memory budget in bytes in force for this thread, or None (no guard).

    Returns
    -------
    budget : int or None
        The innermost :func:`memory_budget` value, else ``SKLEARN_PREDMODELS_MEMORY_BUDGET``,
        else ``DEFAULT_MEMORY_BUDGET`` (4 GiB).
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
    n_bytes : int or None
        Largest estimated allocation allowed, in bytes; None switches the guard off.

    Examples
    --------
    >>> from sklearn_predmodels.utils import memory_budget, check_memory
    >>> with memory_budget(1000):
    ...     check_memory(8 * 100, "a 100-element work array")
    >>> with memory_budget(None):
    ...     check_memory(10**15, "anything")
    """
    if n_bytes is not None:
        if isinstance(n_bytes, bool) or not isinstance(n_bytes, (int, float)):
            raise TypeError(f"n_bytes must be a number or None, got {n_bytes!r}")
        if not n_bytes > 0:
            raise ValueError(f"n_bytes must be > 0 or None, got {n_bytes!r}")
        n_bytes = int(n_bytes)
    stack = getattr(_local, "stack", None)
    if stack is None:
        stack = _local.stack = []
    stack.append(n_bytes)
    try:
        yield
    finally:
        stack.pop()


def _human(n_bytes):
    for unit, size in (("TiB", 1024**4), ("GiB", 1024**3), ("MiB", 1024**2)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} bytes"


def check_memory(n_bytes, what, hint=""):
    """Raise :class:`MemoryBudgetError` when an estimated allocation exceeds the budget.

    Parameters
    ----------
    n_bytes : float
        Estimated bytes of the allocation (compute it in float: no integer overflow).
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
    if budget is None or not n_bytes > budget:
        return
    message = f"{what} needs about {_human(float(n_bytes))}, above the memory budget of {_human(budget)}"
    if hint:
        message += f"; {hint}"
    message += (
        f". Raise the budget with sklearn_predmodels.utils.memory_budget(n_bytes) "
        f"or the environment variable {_ENV_VAR} if the machine has the memory."
    )
    raise MemoryBudgetError(message)
