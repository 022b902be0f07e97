"""Per-estimator settings for the conformance and composition tests.

Like ``sklearn/utils/_test_common/instance_generator.py``: the table of fast
constructor settings, expected check failures (each with a reason that holds),
a small data generator and a parameter grid for every public estimator.

Each module ``_<family>.py`` in this folder defines ``SPECS``, a dict mapping an
estimator's class name to an :class:`EstimatorSpec`; they are merged here. An
estimator without an entry gets :data:`DEFAULT_SPEC` (which has no grid, so the
GridSearchCV test asks for one).
"""

import importlib
import pkgutil

from ._spec import DEFAULT_SPEC, EstimatorSpec, make_regression_data

SPECS = {}
for _info in pkgutil.iter_modules(__path__):
    if _info.name.startswith("_") and _info.name != "_spec":
        _module = importlib.import_module(f"{__name__}.{_info.name}")
        _duplicated = set(SPECS) & set(_module.SPECS)
        if _duplicated:
            raise RuntimeError(f"specs defined twice: {sorted(_duplicated)}")
        SPECS.update(_module.SPECS)


def get_spec(estimator_or_class):
    """Return the :class:`EstimatorSpec` of an estimator (instance or class)."""
    cls = (
        estimator_or_class
        if isinstance(estimator_or_class, type)
        else type(estimator_or_class)
    )
    return SPECS.get(cls.__name__, DEFAULT_SPEC)


__all__ = ["DEFAULT_SPEC", "EstimatorSpec", "SPECS", "get_spec", "make_regression_data"]
