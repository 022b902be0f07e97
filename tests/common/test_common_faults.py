"""Faults every public estimator must handle the same way.

- global state: numpy's global RNG, the BLAS thread limits and the logging
  configuration are the same after ``fit`` and the output methods as before;
- ``set_params`` after ``fit`` changes nothing until the next ``fit``: output
  methods read fitted attributes, never the parameters;
- input types that scikit-learn's validation lets through or mangles:
  ``datetime64``/``timedelta64`` arrays are refused with a ``TypeError`` naming
  ``X``; ``float16`` is computed in a supported precision (the result of the same
  values given in ``float64``, up to single-precision rounding).
"""

import numpy as np
import pytest
from _state import assert_unchanged, global_state
from sklearn.base import clone

from sklearn_predmodels.utils import all_estimators
from sklearn_predmodels.utils._test_common import get_spec

ESTIMATORS = all_estimators()
IDS = [name for name, _ in ESTIMATORS]
CLASSES = [cls for _, cls in ESTIMATORS]
OUTPUT_METHODS = ("predict", "transform")


def _instance(cls):
    return cls(**get_spec(cls).init_params)


def _outputs(estimator, X):
    return {
        m: getattr(estimator, m)(X) for m in OUTPUT_METHODS if hasattr(estimator, m)
    }


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_fit_and_predict_leave_global_state_unchanged(cls):
    X, y = get_spec(cls).make_data(0)
    np.random.seed(1)  # noqa: NPY002 (the state under test)
    before = global_state()
    estimator = _instance(cls).fit(X, y)
    _outputs(estimator, X)
    if "verbose" in estimator.get_params():
        clone(estimator).set_params(verbose=2).fit(X, y)
    assert_unchanged(before)


def _changed(value, choices):
    for choice in choices:
        if not (choice is value or (np.ndim(choice) == 0 and choice == value)):
            return choice
    return None


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_set_params_after_fit_changes_nothing_until_refit(cls):
    spec = get_spec(cls)
    X, y = spec.make_data(0)
    estimator = _instance(cls).fit(X, y)
    before = _outputs(estimator, X)
    params = estimator.get_params(deep=False)
    for name, choices in (spec.grid or {}).items():
        new = _changed(params[name], choices)
        if new is None:
            continue
        estimator.set_params(**{name: new})
        after = _outputs(estimator, X)
        for method, expected in before.items():
            np.testing.assert_array_equal(
                after[method], expected, err_msg=f"{method} after set_params({name}=)"
            )
        estimator.set_params(**{name: params[name]})


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
@pytest.mark.parametrize("kind", ["datetime64[D]", "timedelta64[s]"])
def test_datetime_input_is_refused_naming_x(cls, kind):
    X, y = get_spec(cls).make_data(0)
    X_time = np.asarray(np.round(np.asarray(X, dtype=float) * 100)).astype("int64")
    X_time = X_time.astype(kind)
    with pytest.raises(TypeError, match=r"\bX\b"):
        _instance(cls).fit(X_time, y)
    fitted = _instance(cls).fit(X, y)
    for method in OUTPUT_METHODS:
        if hasattr(fitted, method):
            with pytest.raises(TypeError, match=r"\bX\b"):
                getattr(fitted, method)(X_time)


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_float16_input_is_computed_in_a_supported_precision(cls):
    X, y = get_spec(cls).make_data(0)
    X = np.asarray(X)
    if not np.issubdtype(X.dtype, np.floating):
        pytest.skip("integer-valued input")
    X16 = X.astype(np.float16)
    X64 = X16.astype(np.float64)  # the same values, exactly
    half = _instance(cls).fit(X16, y)
    double = _instance(cls).fit(X64, y)
    for method, expected in _outputs(double, X64).items():
        got = getattr(half, method)(X16)
        assert got.dtype != np.float16, f"{method} returned float16"
        # float16 data may be computed in float32: its rounding, not float16's
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5, err_msg=method)


# image transformers name the images' shapes instead
RAGGED = r"X is a ragged sequence|images must all have the same shape"


@pytest.mark.parametrize("cls", CLASSES, ids=IDS)
def test_ragged_and_string_input_is_refused_naming_x(cls):
    X, y = get_spec(cls).make_data(0)
    rows = np.asarray(X, dtype=float).tolist()
    ragged = [rows[0][:-1], *rows[1:]]
    with pytest.raises(ValueError, match=RAGGED):
        _instance(cls).fit(ragged, y)
    with pytest.raises(TypeError, match=r"\bX\b"):
        _instance(cls).fit("not an array", y)
    fitted = _instance(cls).fit(X, y)
    for method in OUTPUT_METHODS:
        if hasattr(fitted, method):
            with pytest.raises(ValueError, match=RAGGED):
                getattr(fitted, method)(ragged)
