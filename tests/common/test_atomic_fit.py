"""Atomic fits: an interrupted or failing fit leaves the previous state intact.

Every public estimator is fitted once while a trace function counts the calls
into ``sklearn_predmodels`` functions; the fit is then repeated with a
``KeyboardInterrupt`` raised from inside the call at 10%, 50% and 90% of that
count (a Ctrl-C at an arbitrary point deep in the numerical code). Afterwards
the estimator must be either unfitted (``NotFittedError`` from every output
method) or exactly as its previous fit left it (same attributes, same outputs).
"""

import sys

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.utils.validation import check_is_fitted

from sklearn_predmodels.utils import all_estimators
from sklearn_predmodels.utils._fit import fit_context
from sklearn_predmodels.utils._test_common import get_spec

ESTIMATORS = all_estimators()
IDS = [name for name, _ in ESTIMATORS]
OUTPUT_METHODS = ("predict", "transform")
FRACTIONS = (0.1, 0.5, 0.9)


class _Interrupt:
    """A global trace function raising ``KeyboardInterrupt`` at call ``at``."""

    def __init__(self, at=None):
        self.at, self.calls = at, 0

    def __call__(self, frame, event, arg):
        if event == "call" and frame.f_globals.get("__name__", "").startswith(
            "sklearn_predmodels."
        ):
            self.calls += 1
            if self.at is not None and self.calls == self.at:
                raise KeyboardInterrupt(f"interrupted at call {self.at}")
        return None

    def run(self, function):
        previous = sys.gettrace()
        sys.settrace(self)
        try:
            return function()
        finally:
            sys.settrace(previous)


def _instance(cls):
    return cls(**get_spec(cls).init_params)


def _outputs(estimator, X):
    return {
        m: getattr(estimator, m)(X) for m in OUTPUT_METHODS if hasattr(estimator, m)
    }


def _count_calls(estimator, X, y):
    counter = _Interrupt()
    counter.run(lambda: clone(estimator).fit(X, y))
    return counter.calls


def _interrupted_fit(estimator, X, y, at):
    with pytest.raises(KeyboardInterrupt):
        _Interrupt(at).run(lambda: estimator.fit(X, y))


@pytest.mark.parametrize("cls", [cls for _, cls in ESTIMATORS], ids=IDS)
def test_interrupted_fit_leaves_unfitted_or_previous_state(cls):
    estimator = _instance(cls)
    X, y = get_spec(cls).make_data(0)
    n_calls = _count_calls(estimator, X, y)
    assert n_calls >= 5, "the trace saw too few calls to interrupt inside the fit"
    for fraction in FRACTIONS:
        at = max(1, int(fraction * n_calls))
        fresh = clone(estimator)
        _interrupted_fit(fresh, X, y, at)
        with pytest.raises(NotFittedError):
            check_is_fitted(fresh)
        for method in OUTPUT_METHODS:
            if hasattr(fresh, method):
                with pytest.raises(NotFittedError):
                    getattr(fresh, method)(X)
        assert fresh.get_params() == estimator.get_params() or repr(fresh) == repr(
            estimator
        )

    fitted = clone(estimator).fit(X, y)
    before_keys, before = set(vars(fitted)), _outputs(fitted, X)
    X2, y2 = get_spec(cls).make_data(1)
    n_calls = _count_calls(estimator, X2, y2)
    for fraction in FRACTIONS:
        _interrupted_fit(fitted, X2, y2, max(1, int(fraction * n_calls)))
        assert set(vars(fitted)) == before_keys
        after = _outputs(fitted, X)
        for method, expected in before.items():
            np.testing.assert_array_equal(after[method], expected, err_msg=method)


class _Toy:
    """A minimal estimator whose fit sets state, then fails."""

    _parameter_constraints: dict = {}

    def __init__(self, fail=False):
        self.fail = fail
        self.warm_start = False

    def get_params(self, deep=True):
        return {"fail": self.fail}

    def _validate_params(self):
        pass

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, values):
        self.n_features_in_ = len(values)
        self.values_ = values
        values.append(0)  # an in-place change a deep snapshot undoes
        if self.fail:
            raise RuntimeError("failed inside fit")
        return self


def test_fit_context_restores_on_exception_and_keeps_success():
    toy = _Toy().fit([1, 2])
    assert toy.values_ == [1, 2, 0] and toy.n_features_in_ == 2
    toy.fail = True
    with pytest.raises(RuntimeError, match="failed inside fit"):
        toy.fit([5])
    assert toy.values_ == [1, 2, 0] and toy.n_features_in_ == 2
    fresh = _Toy(fail=True)
    with pytest.raises(RuntimeError):
        fresh.fit([5])
    assert not hasattr(fresh, "values_") and not hasattr(fresh, "n_features_in_")


def test_fit_context_deep_snapshot_undoes_in_place_updates():
    toy = _Toy().fit([1])
    toy.warm_start = True  # deep=None: deep-copies under warm_start

    def fit_in_place():
        toy.values_.append(9)
        raise KeyboardInterrupt

    toy.fail = True
    wrapped = fit_context(prefer_skip_nested_validation=True)(
        lambda self: fit_in_place()
    )
    with pytest.raises(KeyboardInterrupt):
        wrapped(toy)
    assert toy.values_ == [1, 0]
