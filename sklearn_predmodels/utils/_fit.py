"""Atomic fits: scikit-learn's ``_fit_context`` plus a restore of the prior state.

A fit that raises, or is interrupted (``KeyboardInterrupt``, a memory error, a
failing callback), must not leave an estimator half-fitted: scikit-learn sets
``n_features_in_`` at validation, long before the model attributes exist, so a
half-fitted estimator passes ``check_is_fitted`` and then fails deep inside
``predict``. :func:`fit_context` snapshots the instance dictionary before the
fit and puts it back on any exception, so the estimator is afterwards either
unfitted (``NotFittedError``) or exactly as its previous fit left it.
"""

import copy
import functools

from sklearn.base import _fit_context

__all__ = ["fit_context"]


def _snapshot(estimator, deep):
    state = estimator.__dict__.copy()
    if deep:
        # fitted sub-objects that a warm or partial fit updates in place
        for key, value in state.items():
            if key.endswith("_") and not key.startswith("__"):
                state[key] = copy.deepcopy(value)
    return state


def fit_context(*, prefer_skip_nested_validation, deep=None):
    """Decorate a fit method: validate its parameters and make it atomic.

    Parameters
    ----------
    prefer_skip_nested_validation : bool
        Passed to scikit-learn's ``_fit_context`` (``False`` for
        meta-estimators, whose inner estimators validate themselves).
    deep : bool or callable, default=None
        Whether the snapshot deep-copies the fitted attributes (names ending in
        ``_``), for fits that update fitted objects in place (``partial_fit``,
        ``warm_start=True``). ``None`` deep-copies exactly when the estimator
        has ``warm_start=True``; a callable is called with the estimator.

    Returns
    -------
    decorator : callable
        Wraps ``fit(self, ...)``; on any exception (``BaseException``,
        including ``KeyboardInterrupt``) the instance dictionary is restored
        to what it was before the call, then the exception propagates.
    """

    def decorator(fit_method):
        validated = _fit_context(
            prefer_skip_nested_validation=prefer_skip_nested_validation
        )(fit_method)

        @functools.wraps(fit_method)
        def wrapper(estimator, *args, **kwargs):
            if deep is None:
                is_deep = bool(getattr(estimator, "warm_start", False))
            elif callable(deep):
                is_deep = bool(deep(estimator))
            else:
                is_deep = bool(deep)
            state = _snapshot(estimator, is_deep)
            try:
                return validated(estimator, *args, **kwargs)
            except BaseException:
                estimator.__dict__.clear()
                estimator.__dict__.update(state)
                raise

        return wrapper

    return decorator


class FittedSettingsMixin:
    """Load models pickled before their fit stored the settings its outputs read.

    An estimator whose output methods read settings frozen by ``fit`` (so that
    ``set_params`` changes nothing until the next fit) lists them in
    ``_fitted_settings``: a dict from the private attribute to a function of
    the estimator that computes it from the parameters, as ``fit`` does. A
    pickle of a fitted model that lacks one gets it from its stored
    parameters, which are those its outputs read when it was saved.
    """

    _fitted_settings: dict = {}

    def __setstate__(self, state):
        super().__setstate__(state)
        if "n_features_in_" not in state:
            return
        for attr, compute in self._fitted_settings.items():
            if attr not in state:
                setattr(self, attr, compute(self))
