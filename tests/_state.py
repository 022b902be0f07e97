"""The process-wide state that no call of the package may change.

:func:`global_state` snapshots numpy's global RNG, the thread-pool limits of
the BLAS and OpenMP libraries loaded so far, and the logging configuration;
:func:`assert_unchanged` compares a later snapshot with it (a library loaded
in between, such as torch's OpenMP, is new, not changed).
"""

import logging

import numpy as np
from threadpoolctl import threadpool_info


def global_state():
    package = logging.getLogger("sklearn_predmodels")
    root = logging.getLogger()
    return {
        "rng": repr(np.random.get_state()),  # noqa: NPY002 (the state under test)
        "blas": {info["filepath"]: info["num_threads"] for info in threadpool_info()},
        "logging": (
            root.level,
            tuple(root.handlers),
            package.level,
            tuple(package.handlers),
            package.propagate,
            package.disabled,
            logging.root.manager.disable,
        ),
    }


def assert_unchanged(before):
    after = global_state()
    assert after["rng"] == before["rng"], "numpy's global RNG was advanced"
    blas = {path: after["blas"][path] for path in before["blas"]}
    assert blas == before["blas"], "thread-pool limits were not restored"
    assert after["logging"] == before["logging"], "logging configuration changed"
