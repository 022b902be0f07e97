"""skops persistence of every estimator, and GridSearchCV through joblib's dask backend."""

import numpy as np
import pytest
from joblib import parallel_backend
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV

from sklearn_predmodels.utils import all_estimators
from sklearn_predmodels.utils._test_common import get_spec

ESTIMATORS = all_estimators()
OUTPUT_METHODS = ("predict", "transform")


def _instance(cls):
    return cls(**get_spec(cls).init_params)


def _outputs(estimator, X):
    return {
        m: getattr(estimator, m)(X) for m in OUTPUT_METHODS if hasattr(estimator, m)
    }


@pytest.mark.parametrize("name, cls", ESTIMATORS, ids=[n for n, _ in ESTIMATORS])
def test_skops_round_trip(name, cls, tmp_path):
    sio = pytest.importorskip("skops.io")
    estimator = _instance(cls)
    X, y = get_spec(estimator).make_data(0)
    fitted = clone(estimator).fit(X, y)
    path = tmp_path / f"{name}.skops"
    sio.dump(fitted, path)
    untrusted = sio.get_untrusted_types(file=path)
    # what a user must trust: only this package's, numpy's, scipy's, sklearn's and
    # (for the DBN) torch's and skorch's types, never arbitrary callables
    allowed = (
        "sklearn_predmodels.",
        "numpy.",
        "scipy.",
        "sklearn.",
        "torch",
        "skorch.",
    )
    assert all(t.startswith(allowed) for t in untrusted), untrusted
    restored = sio.load(path, trusted=untrusted)
    before, after = _outputs(fitted, X), _outputs(restored, X)
    assert before
    for method in before:
        np.testing.assert_allclose(after[method], before[method], err_msg=method)


SCALE_OUT = [
    "GPFieldLocalizer",
    "GroupLassoLocalizer",
    "KalmanSmoother",
    "PCMSurrogate",
]


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    )
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.mark.slow
@pytest.mark.parametrize("name", SCALE_OUT)
def test_grid_search_on_a_dask_cluster_equals_serial(name, dask_client):
    from distributed import get_task_stream

    cls = dict(ESTIMATORS)[name]
    spec = get_spec(cls)
    X, y = spec.make_data(0)
    serial = GridSearchCV(_instance(cls), spec.grid, cv=spec.cv, scoring=spec.scoring)
    serial.fit(X, y)
    with get_task_stream(dask_client) as stream, parallel_backend("dask"):
        dask = GridSearchCV(
            _instance(cls), spec.grid, cv=spec.cv, scoring=spec.scoring, n_jobs=-1
        ).fit(X, y)
    assert len(stream.data) > 0, "no task reached the dask workers"
    np.testing.assert_allclose(
        dask.cv_results_["mean_test_score"], serial.cv_results_["mean_test_score"]
    )
    assert dask.best_params_ == serial.best_params_


@pytest.mark.parametrize(
    "name",
    [
        "PanoramaFeatures",
        "KalmanSmoother",
        "DGPISRegressor",
        "MixedEffectsGrowth",
        "NextScanMixedEffects",
        "MDCForecaster",
    ],
)
def test_pickles_without_the_fitted_settings_load_and_predict_identically(name):
    """Models pickled before fit froze its settings get them from the parameters."""
    import pickle

    cls = dict(all_estimators())[name]
    spec = get_spec(cls)
    X, y = spec.make_data(0)
    model = cls(**spec.init_params).fit(X, y)
    method = model.predict if hasattr(model, "predict") else model.transform
    expected = method(X)
    missing = set(cls._fitted_settings)
    assert missing and missing <= set(vars(model))

    class Old:  # what an earlier release pickled: the state without those attributes
        def __reduce__(self):
            state = {k: v for k, v in model.__getstate__().items() if k not in missing}
            return (cls.__new__, (cls,), state)

    loaded = pickle.loads(pickle.dumps(Old()))
    assert isinstance(loaded, cls) and missing <= set(vars(loaded))
    restored = loaded.predict if hasattr(loaded, "predict") else loaded.transform
    np.testing.assert_array_equal(restored(X), expected)
