"""Discovery of the package's public estimators (the registry behind the tests)."""

import importlib
import inspect
import pkgutil
import warnings

from sklearn.base import (
    BaseEstimator,
    ClassifierMixin,
    ClusterMixin,
    RegressorMixin,
    TransformerMixin,
)

_TYPE_MIXINS = {
    "classifier": ClassifierMixin,
    "regressor": RegressorMixin,
    "transformer": TransformerMixin,
    "cluster": ClusterMixin,
}


def all_estimators(type_filter=None):
    """List every public estimator of ``sklearn_predmodels``.

    An estimator is public when a subpackage exports it in its ``__all__``;
    that is all it takes to be covered by the conformance tests.

    Parameters
    ----------
    type_filter : {"classifier", "regressor", "transformer", "cluster"} or list of \
            such str, default=None
        Keep only estimators with the matching scikit-learn mixin.

    Returns
    -------
    estimators : list of (str, type)
        ``(name, class)`` pairs sorted by name.

    Examples
    --------
    >>> from sklearn_predmodels.utils import all_estimators
    >>> names = [name for name, _ in all_estimators()]
    >>> "WhiteningSVD" in names
    True
    """
    import sklearn_predmodels

    found = {}
    for info in pkgutil.iter_modules(sklearn_predmodels.__path__):
        if not info.ispkg or info.name.startswith("_"):
            continue
        subpackage_name = info.name
        subpackage = importlib.import_module(f"sklearn_predmodels.{info.name}")
        for name in subpackage.__all__:
            try:
                obj = getattr(subpackage, name)
            except ModuleNotFoundError as exc:
                # a mapped module that is not there (yet): tests/common/test_common.py's
                # test_public_names_resolve fails on it, discovery goes on
                if not (exc.name or "").startswith("sklearn_predmodels."):
                    raise
                warnings.warn(
                    f"{subpackage_name}.{name} is declared but {exc.name} is missing",
                    RuntimeWarning,
                    stacklevel=2,
                )
                continue
            if (
                inspect.isclass(obj)
                and issubclass(obj, BaseEstimator)
                and not inspect.isabstract(obj)
            ):
                found[name] = obj

    if type_filter is not None:
        filters = [type_filter] if isinstance(type_filter, str) else list(type_filter)
        unknown = set(filters) - set(_TYPE_MIXINS)
        if unknown:
            raise ValueError(
                f"type_filter must be among {sorted(_TYPE_MIXINS)}; got {sorted(unknown)}."
            )
        found = {
            name: cls
            for name, cls in found.items()
            if any(issubclass(cls, _TYPE_MIXINS[f]) for f in filters)
        }
    return sorted(found.items())


def _estimators_defined_in_modules():
    """Every BaseEstimator subclass defined anywhere in the package's modules.

    Used by the tests to catch an estimator that was written but not exported.
    """
    import sklearn_predmodels

    classes = {}
    for info in pkgutil.walk_packages(
        sklearn_predmodels.__path__, prefix="sklearn_predmodels."
    ):
        if "._test_common" in info.name or info.name.endswith("__main__"):
            continue
        try:
            module = importlib.import_module(info.name)
        except ImportError:
            continue
        for name, obj in vars(module).items():
            if (
                inspect.isclass(obj)
                and issubclass(obj, BaseEstimator)
                and obj.__module__ == module.__name__
                and not name.startswith("_")
                and not inspect.isabstract(obj)
            ):
                classes[name] = obj
    return classes
