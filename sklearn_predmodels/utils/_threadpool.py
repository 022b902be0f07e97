"""A BLAS thread limit that concurrent callers share, restored by the last one out.

``threadpoolctl.threadpool_limits`` changes a process-wide setting and, used as
a context manager, restores on exit what it saw on entry. Two threads that each
enter and exit one block therefore race: if the first to enter leaves first,
the second restores the limit of 1 it saw on entry, and the whole process keeps
one BLAS thread after both have returned. :func:`single_threaded_blas` is
reference counted under a lock instead: the first caller in sets the limit, the
callers inside share it, and the last one out restores the limits the first one
found, whatever the order of the exits.

Use it around work made of many small dense products (where BLAS threads only
spin between calls), from any number of threads::

    from sklearn_predmodels.utils._threadpool import single_threaded_blas

    with single_threaded_blas():
        ...  # small products, possibly in several threads at once
"""

import threading
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

__all__ = ["single_threaded_blas"]

_LOCK = threading.Lock()
_STATE = {"users": 0, "limiter": None}


@contextmanager
def single_threaded_blas():
    """BLAS limited to one thread while any caller is inside; restored after the last.

    Reentrant and thread-safe: nested blocks and blocks in several threads
    share one limit; the process's limits are those found by the first caller
    again once every block has exited (also when a block raises).

    Examples
    --------
    >>> from threadpoolctl import threadpool_info
    >>> from sklearn_predmodels.utils._threadpool import single_threaded_blas
    >>> before = [i["num_threads"] for i in threadpool_info()]
    >>> with single_threaded_blas():
    ...     pass
    >>> [i["num_threads"] for i in threadpool_info()] == before
    True
    """
    with _LOCK:
        if _STATE["users"] == 0:
            _STATE["limiter"] = threadpool_limits(limits=1, user_api="blas")
        _STATE["users"] += 1
    try:
        yield
    finally:
        with _LOCK:
            _STATE["users"] -= 1
            if _STATE["users"] == 0:
                _STATE["limiter"].restore_original_limits()
                _STATE["limiter"] = None
