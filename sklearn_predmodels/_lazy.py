"""Lazy attribute loading for the package's public namespaces (PEP 562).

Each subpackage maps its public names to the private module that defines them.
A name is imported the first time it is used, so ``import sklearn_predmodels``
stays cheap and an estimator whose optional dependency (torch for
:class:`~sklearn_predmodels.DBNRegressor`) is missing never breaks the others.
"""

import importlib


def attach(package_name, submodules=(), submod_attrs=None):
    """Return ``__getattr__``, ``__dir__`` and ``__all__`` for a package.

    Parameters
    ----------
    package_name : str
        ``__name__`` of the package being populated.
    submodules : iterable of str, default=()
        Public subpackages, imported on first access.
    submod_attrs : dict of str to list of str, default=None
        Private module (relative to the package) to the public names it defines.

    Returns
    -------
    __getattr__, __dir__, __all__
        To be assigned at module level in the package's ``__init__``.
    """
    submodules = set(submodules)
    submod_attrs = submod_attrs or {}
    attr_to_module = {
        attr: module for module, attrs in submod_attrs.items() for attr in attrs
    }
    __all__ = sorted(submodules | set(attr_to_module))

    def __getattr__(name):
        if name in submodules:
            return importlib.import_module(f"{package_name}.{name}")
        if name in attr_to_module:
            module = importlib.import_module(f"{package_name}.{attr_to_module[name]}")
            return getattr(module, name)
        raise AttributeError(f"module {package_name!r} has no attribute {name!r}")

    def __dir__():
        return list(__all__)

    return __getattr__, __dir__, __all__
