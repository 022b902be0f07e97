"""Progress messages of the neural-network estimators through :mod:`logging`.

Messages go to the ``"sklearn_predmodels"`` logger hierarchy at level INFO, only
when the estimator's ``verbose`` is positive (silent by default). When logging is
not configured at all (no handler on the logger or its ancestors), a ``verbose``
fit attaches a temporary stdout handler for its duration, so ``verbose=1`` shows
its lines as sklearn's ``verbose`` does; a configured application (or pytest's
``caplog``) receives the records through its own handlers instead.
"""

import logging
import sys
from contextlib import contextmanager

logger = logging.getLogger("sklearn_predmodels.neural_network")


def log_progress(verbose, message, *args):
    """Log ``message % args`` at INFO when ``verbose`` is positive."""
    if verbose:
        logger.info(message, *args)


@contextmanager
def verbose_logging(verbose):
    """Make INFO records of :data:`logger` visible inside the block if needed."""
    if not verbose or logger.hasHandlers():
        yield
        return
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("%(message)s"))
    previous = logger.level
    logger.addHandler(handler)
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(previous)
