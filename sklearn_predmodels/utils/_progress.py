"""Progress of long work through :mod:`logging`, in scikit-learn's verbose style.

Every estimator with a ``verbose`` parameter reports through the logger
``"sklearn_predmodels"`` (:data:`LOGGER_NAME`) at level ``INFO``, one line per
event, prefixed by the estimator's name as scikit-learn's verbose output is::

    [GPFieldLocalizer] iteration 3: 20 of 24 GPs converged

``verbose=0`` (every default) emits nothing. With ``verbose > 0``:

- when logging is configured (a handler on ``"sklearn_predmodels"`` or an
  ancestor, e.g. after ``logging.basicConfig(level=logging.INFO)``), the lines
  are log records of that logger, filtered and formatted by the application's
  configuration (a level above ``INFO`` on the logger or its handlers drops
  them);
- when no handler is configured anywhere, the lines are printed to standard
  output, as scikit-learn's ``verbose`` does, so that scripts see them without
  configuring logging. The standard logging calls still silence them:
  ``logging.getLogger("sklearn_predmodels").setLevel(logging.WARNING)`` (any
  level above ``INFO`` on that logger), ``.disabled = True`` and
  ``logging.disable(logging.INFO)``.

Neither case adds a handler or changes any logging state.

Higher ``verbose`` levels add detail (e.g. ``2``: every optimiser iteration);
each estimator documents its levels.
"""

import logging
import sys
import threading
import time

__all__ = ["LOGGER_NAME", "log_progress", "VerboseReporter", "ThrottledReporter"]

LOGGER_NAME = "sklearn_predmodels"

logger = logging.getLogger(LOGGER_NAME)


def _explicit_level(log):
    """The level set on ``log`` or its nearest non-root ancestor, else NOTSET.

    The root logger's level is left out: it is ``WARNING`` without any
    configuration, which must not hide the printed lines.
    """
    while log is not None and log is not logging.root:
        if log.level != logging.NOTSET:
            return log.level
        log = log.parent
    return logging.NOTSET


def _prints(log, level):
    """Whether an unconfigured ``log`` (no handler anywhere) prints ``level``."""
    if log.disabled or log.manager.disable >= level:
        return False
    return _explicit_level(log) <= level


def log_progress(message, *, level=logging.INFO):
    """Emit one progress line through the ``"sklearn_predmodels"`` logger.

    A log record when a handler is configured on the logger or an ancestor;
    else a line on standard output, unless a level above ``level`` on the
    logger, ``logger.disabled`` or :func:`logging.disable` silences it.

    Parameters
    ----------
    message : str
    level : int, default=logging.INFO
        Logging level of the record.
    """
    if logger.hasHandlers():
        logger.log(level, message)
    elif _prints(logger, level):  # nothing configured: print, as sklearn's verbose
        print(message, file=sys.stdout, flush=True)


class VerboseReporter:
    """Progress lines of one estimator, emitted when ``verbose >= level``.

    Call it with a message (and optionally the verbose level the line needs,
    default 1); every line is ``[name] message`` through :func:`log_progress`.

    Parameters
    ----------
    name : str
        Prefix of every line, in brackets (the estimator's class name).
    verbose : int or bool
        The estimator's ``verbose`` parameter.

    Examples
    --------
    >>> from sklearn_predmodels.utils._progress import VerboseReporter
    >>> report = VerboseReporter("MyEstimator", verbose=1)
    >>> report.enabled(2)
    False
    """

    def __init__(self, name, verbose):
        self.name = name
        self.verbose = int(verbose)

    def enabled(self, level=1):
        """Whether lines of ``level`` are emitted."""
        return self.verbose >= level

    def __call__(self, message, level=1):
        """Emit ``[name] message`` when ``verbose >= level``."""
        if self.verbose >= level:
            log_progress(f"[{self.name}] {message}")


# seconds of work between two progress lines of a long stage at verbose=1
PROGRESS_INTERVAL = 5.0


class ThrottledReporter(VerboseReporter):
    """A :class:`VerboseReporter` with timed lines.

    Lines given to ``report(message, level)`` are emitted as by
    ``VerboseReporter``; :meth:`throttled` lines (level 1) only when at least
    ``interval`` seconds have passed since the last line this reporter emitted,
    so that a long stage reports its progress at ``verbose=1`` every few
    seconds and a short one not at all. Safe to share between threads.

    Parameters
    ----------
    name : str
        Prefix of every line, in brackets (the estimator's class name).
    verbose : int or bool
        The estimator's ``verbose`` parameter.
    interval : float or None, default=None
        Seconds between throttled lines; None reads ``PROGRESS_INTERVAL``.

    Examples
    --------
    >>> from sklearn_predmodels.utils._progress import ThrottledReporter
    >>> report = ThrottledReporter("MyEstimator", verbose=1, interval=60.0)
    >>> report.due()
    False
    """

    def __init__(self, name, verbose, interval=None):
        super().__init__(name, verbose)
        self.interval = PROGRESS_INTERVAL if interval is None else float(interval)
        self._last = time.monotonic()
        self._lock = threading.Lock()

    def __call__(self, message, level=1):
        """Emit ``[name] message`` when ``verbose >= level``."""
        if self.enabled(level):
            with self._lock:
                self._last = time.monotonic()
        super().__call__(message, level)

    def __getstate__(self):
        # the lock does not pickle: a reporter travels with the tasks that a
        # distributed joblib backend (dask) serialises
        state = self.__dict__.copy()
        state.pop("_lock", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def due(self):
        """Whether a throttled line would be emitted now."""
        return self.enabled(1) and time.monotonic() - self._last >= self.interval

    def throttled(self, message):
        """Emit ``message`` (level 1) if ``interval`` seconds passed since the last line.

        ``message`` is a string, or a callable returning one (built only when
        the line is emitted).
        """
        with self._lock:
            if not self.due():
                return
            self._last = time.monotonic()
        super().__call__(message() if callable(message) else message, 1)
