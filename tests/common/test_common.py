"""Conformance and composition tests run over every public estimator.

An estimator is covered by being public: :func:`sklearn_predmodels.utils.all_estimators`
finds it, and its fast settings come from ``sklearn_predmodels/utils/_test_common``.
"""

import pickle
import warnings

import numpy as np
import pytest
from sklearn.base import clone, is_regressor
from sklearn.linear_model import Ridge
from sklearn.model_selection import GridSearchCV
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import FunctionTransformer
from sklearn.utils import estimator_checks as ec
from sklearn.utils.estimator_checks import parametrize_with_checks

import sklearn_predmodels
from sklearn_predmodels.utils import all_estimators, expected_failed_checks
from sklearn_predmodels.utils._discovery import _estimators_defined_in_modules
from sklearn_predmodels.utils._test_common import get_spec

ESTIMATORS = all_estimators()
ESTIMATOR_IDS = [name for name, _ in ESTIMATORS]


def _instance(cls):
    return cls(**get_spec(cls).init_params)


INSTANCES = [_instance(cls) for _, cls in ESTIMATORS]
TRANSFORMERS = [est for est in INSTANCES if hasattr(est, "transform")]
OUTPUT_METHODS = ("predict", "transform", "decision_function", "score_samples")


# --------------------------------------------------------------------------- #
# Registry                                                                     #
# --------------------------------------------------------------------------- #


def test_every_defined_estimator_is_public_and_exported():
    public = set(ESTIMATOR_IDS)
    defined = set(_estimators_defined_in_modules())
    assert defined <= public, f"estimators not exported: {sorted(defined - public)}"
    top_level = set(sklearn_predmodels.__all__)
    assert public <= top_level, f"not re-exported at top level: {public - top_level}"
    for name in public:
        assert getattr(sklearn_predmodels, name) is dict(ESTIMATORS)[name]


def test_public_names_resolve():
    for subpackage_name in sklearn_predmodels.__all__:
        obj = getattr(sklearn_predmodels, subpackage_name)
        for name in getattr(obj, "__all__", ()):
            getattr(obj, name)
    with pytest.raises(AttributeError, match="no attribute"):
        sklearn_predmodels.NoSuchEstimator  # noqa: B018


def test_all_estimators_type_filter():
    regressors = all_estimators(type_filter="regressor")
    assert all(is_regressor(cls()) for _, cls in regressors)
    with pytest.raises(ValueError, match="type_filter"):
        all_estimators(type_filter="no-such-type")


# --------------------------------------------------------------------------- #
# scikit-learn's checks                                                        #
# --------------------------------------------------------------------------- #


@parametrize_with_checks(
    INSTANCES,
    expected_failed_checks=expected_failed_checks,
)
def test_sklearn_compatible_estimator(estimator, check):
    check(estimator)


def _xfail_if_expected(estimator, check_name):
    reason = expected_failed_checks(estimator).get(check_name)
    if reason is not None:
        pytest.xfail(reason)


@pytest.mark.parametrize("estimator", INSTANCES, ids=ESTIMATOR_IDS)
def test_param_validation(estimator):
    """check_estimator does not run this one: every parameter has a constraint."""
    _xfail_if_expected(estimator, "check_param_validation")
    ec.check_param_validation(type(estimator).__name__, clone(estimator))


@pytest.mark.parametrize("estimator", INSTANCES, ids=ESTIMATOR_IDS)
def test_dataframe_column_names_consistency(estimator):
    pytest.importorskip("pandas")
    _xfail_if_expected(estimator, "check_dataframe_column_names_consistency")
    ec.check_dataframe_column_names_consistency(
        type(estimator).__name__, clone(estimator)
    )


TRANSFORMER_CHECKS = [
    ec.check_set_output_transform,
    ec.check_set_output_transform_pandas,
    ec.check_global_output_transform_pandas,
    ec.check_transformer_get_feature_names_out,
    ec.check_transformer_get_feature_names_out_pandas,
    ec.check_get_feature_names_out_error,
]


@pytest.mark.parametrize(
    "transformer", TRANSFORMERS, ids=[type(t).__name__ for t in TRANSFORMERS]
)
@pytest.mark.parametrize("check", TRANSFORMER_CHECKS, ids=lambda c: c.__name__)
def test_transformer_output_and_feature_names(transformer, check):
    pytest.importorskip("pandas")
    _xfail_if_expected(transformer, check.__name__)
    with warnings.catch_warnings():
        # the pandas checks skip with a SkipTest when pandas is missing; make
        # sure that never silently happens here
        warnings.simplefilter("error", ec.SkipTestWarning)
        check(type(transformer).__name__, clone(transformer))


# --------------------------------------------------------------------------- #
# Composition                                                                  #
# --------------------------------------------------------------------------- #


def _fit_data(estimator):
    return get_spec(estimator).make_data(0)


def _outputs(estimator, X):
    return {
        method: getattr(estimator, method)(X)
        for method in OUTPUT_METHODS
        if hasattr(estimator, method)
    }


@pytest.mark.parametrize("estimator", INSTANCES, ids=ESTIMATOR_IDS)
def test_in_pipeline(estimator):
    X, y = _fit_data(estimator)
    alone = clone(estimator).fit(X, y)
    pipe = Pipeline(
        [("identity", FunctionTransformer()), ("estimator", clone(estimator))]
    ).fit(X, y)
    for method, expected in _outputs(alone, X).items():
        np.testing.assert_allclose(getattr(pipe, method)(X), expected, err_msg=method)


@pytest.mark.parametrize("estimator", INSTANCES, ids=ESTIMATOR_IDS)
def test_in_grid_search(estimator):
    spec = get_spec(estimator)
    assert spec.grid, (
        f"{type(estimator).__name__} needs a parameter grid in "
        "sklearn_predmodels/utils/_test_common"
    )
    X, y = _fit_data(estimator)
    model, grid = clone(estimator), dict(spec.grid)
    if spec.scoring is None and not hasattr(model, "score"):
        model = make_pipeline(model, Ridge())
        grid = {f"{type(estimator).__name__.lower()}__{k}": v for k, v in grid.items()}
    search = GridSearchCV(model, grid, cv=spec.cv, scoring=spec.scoring)
    search.fit(X, y)
    n_candidates = int(np.prod([len(v) for v in grid.values()]))
    assert len(search.cv_results_["params"]) == n_candidates
    assert np.all(np.isfinite(search.cv_results_["mean_test_score"]))
    assert set(search.best_params_) == set(grid)


@pytest.mark.parametrize("estimator", INSTANCES, ids=ESTIMATOR_IDS)
def test_clone_and_pickle_round_trip(estimator):
    X, y = _fit_data(estimator)
    cloned = clone(estimator)
    assert cloned.get_params() == estimator.get_params() or repr(cloned) == repr(
        estimator
    )
    fitted = cloned.fit(X, y)
    restored = pickle.loads(pickle.dumps(fitted))
    before, after = _outputs(fitted, X), _outputs(restored, X)
    assert before, "estimator has none of " + ", ".join(OUTPUT_METHODS)
    for method in before:
        np.testing.assert_array_equal(after[method], before[method], err_msg=method)


@pytest.mark.parametrize("estimator", INSTANCES, ids=ESTIMATOR_IDS)
def test_html_repr_links_to_the_api_page(estimator):
    cls = type(estimator)
    public_module = cls.__module__.rsplit("._", 1)[0]
    page = f"generated/{public_module}.{cls.__name__}.html"
    assert estimator._get_doc_link().endswith(page)
    assert page in estimator._repr_html_()
    api = (sklearn_predmodels.__path__[0] + "/../docs/api.rst").replace("\\", "/")
    with open(api) as fh:
        assert f"   {cls.__name__}\n" in fh.read()


def test_check_estimator_passes_with_the_public_expected_failures():
    """What a user runs: ``check_estimator`` on the default constructor."""
    from sklearn_predmodels.filtering import KalmanSmoother

    estimator = KalmanSmoother()
    reasons = expected_failed_checks(estimator)
    results = ec.check_estimator(
        estimator, expected_failed_checks=reasons, on_fail=None
    )
    assert not [r["check_name"] for r in results if r["status"] == "failed"]
    assert {r["check_name"] for r in results if r["status"] == "xfail"} <= set(reasons)
    assert all(isinstance(reason, str) and reason for reason in reasons.values())
