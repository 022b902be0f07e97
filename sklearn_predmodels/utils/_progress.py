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
  configuring logging.

Higher ``verbose`` levels add detail (e.g. ``2``: every optimiser iteration);
each estimator documents its levels.
"""

import logging
import sys

LOGGER_NAME = "sklearn_predmodels"

logger = logging.getLogger(LOGGER_NAME)


def log_progress(message, *, level=logging.INFO):
    """Emit one progress line through the ``"sklearn_predmodels"`` logger.

    Parameters
    ----------
    message : str
    level : int, default=logging.INFO
        Logging level of the record.
    """
    if logger.hasHandlers():
        logger.log(level, message)
    else:  # nothing configured: print, as scikit-learn's verbose output
        print(message, file=sys.stdout, flush=True)


class VerboseReporter:
    """Progress lines of one estimator, emitted when ``verbose >= level``.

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
