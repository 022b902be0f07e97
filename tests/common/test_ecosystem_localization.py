"""Ecosystem behaviour of the localization estimators.

Parallel work through the active joblib backend, thread limits that do not
leak, float32 preservation, filterpy's resampling schemes, progress through
logging.
"""

import threading

import numpy as np
import pytest
from joblib import parallel_backend, register_parallel_backend
from joblib._parallel_backends import ThreadingBackend
from threadpoolctl import threadpool_info, threadpool_limits

from sklearn_predmodels.gaussian_process import GPFieldLocalizer
from sklearn_predmodels.utils._test_common._localization_gp import make_gp_field_data


class _CountingBackend(ThreadingBackend):
    """A threading backend that counts the tasks it receives and where they run."""

    tasks = 0
    threads = set()

    def submit(self, func, callback=None):
        type(self).tasks += len(func) if hasattr(func, "__len__") else 1

        def run():
            type(self).threads.add(threading.get_ident())
            return func()

        return super().submit(run, callback=callback)


register_parallel_backend("sklearn_predmodels_counting", _CountingBackend)


def _blas_limits():
    return sorted(
        (info["internal_api"], info["filepath"], info["num_threads"])
        for info in threadpool_info()
        if info["user_api"] == "blas"
    )


@pytest.fixture(scope="module")
def field_data():
    return make_gp_field_data(0, n_samples=40)


def test_gp_fit_goes_through_the_active_joblib_backend(field_data):
    """n_jobs=None under a backend context: the backend receives the feature groups."""
    Z, S = field_data
    serial = GPFieldLocalizer(grid_resolution=7).fit(Z, S)
    _CountingBackend.tasks, _CountingBackend.threads = 0, set()
    with parallel_backend("sklearn_predmodels_counting", n_jobs=2):
        model = GPFieldLocalizer(grid_resolution=7).fit(Z, S)
    # two groups for the hyperparameter search and two for the maps
    assert _CountingBackend.tasks == 4
    assert threading.get_ident() not in _CountingBackend.threads
    np.testing.assert_array_equal(model.hyperparameters_, serial.hyperparameters_)
    np.testing.assert_allclose(model.mean_map_, serial.mean_map_, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.variance_map_, serial.variance_map_, atol=1e-12)
    np.testing.assert_array_equal(model.predict(Z[:5]), serial.predict(Z[:5]))


def test_gp_fit_with_n_jobs_none_starts_no_thread(field_data, monkeypatch):
    """Outside a backend context n_jobs=None runs in the calling thread."""
    Z, S = field_data
    started = []
    original = threading.Thread.start

    def spy(self):
        started.append(self.name)
        return original(self)

    monkeypatch.setattr(threading.Thread, "start", spy)
    _CountingBackend.tasks = 0
    GPFieldLocalizer(grid_resolution=7).fit(Z, S)
    assert started == []
    # an explicit n_jobs=2 inside the counting context still goes to it
    with parallel_backend("sklearn_predmodels_counting"):
        GPFieldLocalizer(grid_resolution=7, n_jobs=2).fit(Z, S)
    assert _CountingBackend.tasks == 4


def test_gp_threading_backend_equals_serial(field_data):
    Z, S = field_data
    serial = GPFieldLocalizer(grid_resolution=7, n_restarts_optimizer=1, random_state=0)
    serial.fit(Z, S)
    with parallel_backend("threading", n_jobs=2):
        threaded = GPFieldLocalizer(
            grid_resolution=7, n_restarts_optimizer=1, random_state=0
        )
        threaded.fit(Z, S)
    np.testing.assert_array_equal(threaded.hyperparameters_, serial.hyperparameters_)
    np.testing.assert_array_equal(
        threaded.log_marginal_likelihood_, serial.log_marginal_likelihood_
    )


def test_gp_blas_limits_do_not_leak(field_data):
    """The one-thread BLAS limit of the fit is restored afterwards."""
    Z, S = field_data
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_limits()
        model = GPFieldLocalizer(grid_resolution=7, refine=True, n_jobs=2)
        model.fit(Z, S)
        assert _blas_limits() == before
        model.predict(Z[:3])
        assert _blas_limits() == before


# --------------------------------------------------------------- dtypes
@pytest.mark.parametrize(
    "dtype, expected",
    [
        (np.uint8, np.float32),
        (np.float32, np.float32),
        (np.float64, np.float64),
        (np.int64, np.float64),
    ],
)
def test_panorama_features_dtype_follows_the_images(dtype, expected):
    from sklearn_predmodels.feature_extraction import PanoramaFeatures

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (3, 24, 48))
    X = img.astype(dtype) if np.issubdtype(dtype, np.integer) else img / 255.0
    X = X.astype(dtype)
    X0 = X.copy()
    pf = PanoramaFeatures(features=("fft", "hist", "sp"), fft_size=16, n_fft=4)
    out = pf.fit_transform(X)
    assert out.dtype == expected
    np.testing.assert_array_equal(X, X0)
    # the same numbers as the float64 computation, rounded once
    ref = pf.fit_transform(img / 255.0)
    np.testing.assert_allclose(out, ref, rtol=1e-6, atol=1e-6)
    tags = pf.__sklearn_tags__().transformer_tags
    assert tags.preserves_dtype == ["float64", "float32"]


def test_whitening_keeps_float32_and_float64():
    from sklearn_predmodels.decomposition import WhiteningSVD

    rng = np.random.default_rng(1)
    Y = rng.normal(size=(50, 4)) @ rng.normal(size=(4, 4))
    for dtype in (np.float32, np.float64):
        model = WhiteningSVD().fit(Y.astype(dtype))
        assert model.transform(Y.astype(dtype)).dtype == dtype
        assert model.inverse_transform(model.transform(Y.astype(dtype))).dtype == dtype
    tags = WhiteningSVD().__sklearn_tags__().transformer_tags
    assert tags.preserves_dtype == ["float64", "float32"]


# ----------------------------------------------------------- resampling
class _GlobalSeed:
    """Seed NumPy's global generator (filterpy draws from it), restored on exit."""

    def __init__(self, seed):
        self.seed = seed

    def __enter__(self):
        self.state = np.random.get_state()  # noqa: NPY002
        np.random.seed(self.seed)  # noqa: NPY002

    def __exit__(self, *exc):
        np.random.set_state(self.state)  # noqa: NPY002


def _filterpy_on(function, weights, seed):
    """filterpy's scheme on one row, its global draws seeded by ``seed``."""
    with _GlobalSeed(seed):
        return np.asarray(function(weights.copy()))


def _row_uniforms(seed, n):
    with _GlobalSeed(seed):
        return np.random.random(n)  # noqa: NPY002 (the stream filterpy draws from)


@pytest.mark.parametrize("scheme", ["systematic", "stratified", "multinomial"])
def test_batched_resampling_equals_filterpy_on_the_same_draws(scheme):
    from filterpy import monte_carlo

    from sklearn_predmodels.filtering import _particle_filter as pf

    rng = np.random.default_rng(4)
    n = 60
    W = rng.gamma(0.3, size=(5, n))
    W /= W.sum(axis=1, keepdims=True)
    expected = np.stack(
        [
            _filterpy_on(getattr(monte_carlo, f"{scheme}_resample"), w, s)
            for s, w in enumerate(W)
        ]
    )
    if scheme == "systematic":
        u = np.array([_row_uniforms(s, 1)[0] for s in range(len(W))])
        ours = pf.systematic_resample(W, u)
    else:
        u = np.stack([_row_uniforms(s, n) for s in range(len(W))])
        ours = getattr(pf, f"{scheme}_resample")(W, u)
    np.testing.assert_array_equal(ours, expected)


def test_residual_resampling_copies_and_unbiased_draws():
    from filterpy.monte_carlo import residual_resample as filterpy_residual

    from sklearn_predmodels.filtering._particle_filter import residual_resample

    w = np.array([0.05, 0.45, 0.3, 0.2])
    # deterministic copies floor(N w) = (0, 1, 1, 0) first, as in filterpy
    u = _row_uniforms(0, 4)
    ours = residual_resample(w[None], u[None])[0]
    theirs = _filterpy_on(filterpy_residual, w, 0)
    np.testing.assert_array_equal(ours[:2], [1, 2])
    np.testing.assert_array_equal(theirs[:2], [1, 2])
    # the residuals N w - floor(N w) = (0.2, 0.8, 0.2, 0.8) / 2, searched as filterpy
    cumsum = np.array([0.1, 0.5, 0.6, 1.0])
    np.testing.assert_array_equal(ours[2:], np.searchsorted(cumsum, u[:2]))
    # unbiased: the mean number of copies is N w (filterpy's is not)
    rng = np.random.default_rng(0)
    runs = 20000
    W = np.tile(w, (runs, 1))
    idx = residual_resample(W, rng.random(W.shape))
    counts = (idx[:, :, None] == np.arange(4)).sum(axis=1).mean(axis=0)
    np.testing.assert_allclose(counts, 4 * w, atol=0.02)


@pytest.fixture(scope="module")
def track():
    from sklearn_predmodels.utils._test_common._localization_filtering import (
        make_noisy_track,
    )

    return make_noisy_track(0)


@pytest.mark.parametrize("scheme", ["stratified", "residual", "multinomial"])
def test_kalman_smoother_pf_resampling_schemes(track, scheme):
    """Every scheme tracks as well as systematic, reproducibly under random_state."""
    from sklearn_predmodels.filtering import KalmanSmoother

    X, y = track
    kw = dict(method="pf", n_particles=300, n_runs=2, random_state=0)
    ref = KalmanSmoother(**kw).fit(X, y)
    model = KalmanSmoother(resampling=scheme, **kw).fit(X, y)
    rmse = lambda p: float(np.sqrt(np.mean(np.sum((p - y) ** 2, axis=1))))  # noqa: E731
    seen = np.isfinite(X[:, 0])
    raw = float(np.sqrt(np.mean(np.sum((X[seen, :2] - y[seen]) ** 2, axis=1))))
    ours, systematic = rmse(model.predict(X)), rmse(ref.predict(X))
    assert ours < raw and ours < 1.5 * systematic
    np.testing.assert_array_equal(model.predict(X), model.predict(X))
    assert not np.array_equal(model.predict(X), ref.predict(X))


def test_kalman_smoother_resampling_callable_and_bad_value(track):
    from filterpy.monte_carlo import systematic_resample as filterpy_systematic

    from sklearn_predmodels.filtering import KalmanSmoother

    X, y = track
    kw = dict(method="pf", n_particles=200, random_state=0)
    calls = []

    def counting(w):
        calls.append(len(w))
        return filterpy_systematic(w)

    model = KalmanSmoother(resampling=counting, **kw).fit(X, y)
    pred = model.predict(X)
    assert calls and set(calls) == {200}
    ref = KalmanSmoother(**kw).fit(X, y).predict(X)
    rmse = lambda p: float(np.sqrt(np.mean(np.sum((p - y) ** 2, axis=1))))  # noqa: E731
    assert rmse(pred) < 1.5 * rmse(ref)
    with pytest.raises(ValueError, match="resampling"):
        KalmanSmoother(resampling="bogus", **kw).fit(X, y)


# ------------------------------------------------------------- progress
def test_progress_prints_only_when_logging_is_not_configured(capsys, monkeypatch):
    import logging

    from sklearn_predmodels.utils._progress import LOGGER_NAME, VerboseReporter

    logger = logging.getLogger(LOGGER_NAME)
    monkeypatch.setattr(logger, "propagate", False)
    monkeypatch.setattr(logger, "handlers", [])
    VerboseReporter("Est", 1)("step 1", 2)  # above the verbose level
    VerboseReporter("Est", 0)("step 1")
    assert capsys.readouterr().out == ""
    VerboseReporter("Est", 2)("step 1", 2)
    assert capsys.readouterr().out == "[Est] step 1\n"
    # a configured handler receives records instead, nothing is printed
    records = []

    class Collect(logging.Handler):
        def emit(self, record):
            records.append(record)

    monkeypatch.setattr(logger, "handlers", [Collect()])
    monkeypatch.setattr(logger, "level", logging.INFO)
    VerboseReporter("Est", 1)("step 2")
    assert capsys.readouterr().out == ""
    assert [(r.levelno, r.getMessage()) for r in records] == [
        (logging.INFO, "[Est] step 2")
    ]


def test_gp_progress_per_feature_group_under_threads(field_data, caplog):
    import logging

    caplog.set_level(logging.INFO, logger="sklearn_predmodels")
    Z, S = field_data
    m = Z.shape[1]
    GPFieldLocalizer(grid_resolution=7, n_jobs=2, verbose=2).fit(Z, S)
    lines = [r.getMessage() for r in caplog.records]
    half = (m + 1) // 2
    for label, size in ((f"0-{half - 1}", half), (f"{half}-{m - 1}", m - half)):
        group = [line for line in lines if f"features {label}: " in line]
        assert len(group) > 2 and "iteration 1, 0 of" in group[0]
        assert group[-1].endswith(f"iterations, {size} of {size} GPs converged")


# -------------------------------------------------------- sample_weight
def _localization_estimators():
    from sklearn.neighbors import KNeighborsRegressor

    from sklearn_predmodels.decomposition import WhiteningSVD
    from sklearn_predmodels.feature_extraction import PanoramaFeatures
    from sklearn_predmodels.feature_selection import BackwardElimination
    from sklearn_predmodels.filtering import KalmanSmoother
    from sklearn_predmodels.linear_model import GroupLassoLocalizer

    return [
        GPFieldLocalizer(),
        BackwardElimination(KNeighborsRegressor(3)),
        KalmanSmoother(),
        PanoramaFeatures(),
        WhiteningSVD(),
        GroupLassoLocalizer(),
    ]


@pytest.mark.parametrize(
    "estimator", _localization_estimators(), ids=lambda e: type(e).__name__
)
def test_sample_weight_is_documented_and_refused(estimator):
    """No half-working weights: fit has no sample_weight, the docstring says why."""
    from sklearn.utils.validation import has_fit_parameter

    assert not has_fit_parameter(estimator, "sample_weight")
    doc = " ".join(type(estimator).__doc__.split())
    assert "takes no ``sample_weight``" in doc
    assert "not implemented" in doc.split("takes no ``sample_weight``")[1][:700]
    X = np.random.default_rng(0).normal(size=(20, 5))
    with pytest.raises(TypeError, match="sample_weight"):
        estimator.fit(X, X[:, :2], sample_weight=np.ones(20))


def test_panorama_chunks_go_through_the_active_joblib_backend():
    from sklearn_predmodels.feature_extraction import PanoramaFeatures

    rng = np.random.default_rng(0)
    X = rng.random((6, 16, 32))
    pf = PanoramaFeatures(features=("fft", "hist"), fft_size=16, n_fft=4, batch_size=2)
    serial = pf.fit_transform(X)
    _CountingBackend.tasks = 0
    with parallel_backend("sklearn_predmodels_counting", n_jobs=2):
        out = pf.fit_transform(X)
    assert _CountingBackend.tasks == 3  # three chunks of two images
    np.testing.assert_array_equal(out, serial)


def test_blas_limit_shared_by_overlapping_fits_is_restored_by_the_last():
    """Exits out of order (two threads): the limit holds until the last one leaves."""
    from sklearn_predmodels.gaussian_process._se_ard import single_threaded_blas

    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_limits()
        first, second = single_threaded_blas(), single_threaded_blas()
        first.__enter__()
        second.__enter__()
        one = [(api, path, 1) for api, path, _ in before]
        first.__exit__(None, None, None)  # the first in leaves first
        assert _blas_limits() == one
        second.__exit__(None, None, None)
        assert _blas_limits() == before
    # concurrent fits in threads leave nothing behind either
    Z, S = make_gp_field_data(0, n_samples=30)
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_limits()
        from joblib import Parallel, delayed

        Parallel(n_jobs=3, backend="threading")(
            delayed(GPFieldLocalizer(grid_resolution=5).fit)(Z, S) for _ in range(3)
        )
        assert _blas_limits() == before


def test_panorama_features_verbose_logs_chunks(caplog):
    import logging

    from sklearn_predmodels.feature_extraction import PanoramaFeatures

    X = np.random.default_rng(0).random((5, 16, 32))
    pf = PanoramaFeatures(features=("fft", "hist"), fft_size=16, n_fft=4, batch_size=2)
    with caplog.at_level(logging.INFO, logger="sklearn_predmodels"):
        quiet = pf.fit_transform(X)
        assert not caplog.records
        loud = pf.set_params(verbose=2).fit_transform(X)
    lines = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("[PanoramaFeatures] chunk") for m in lines) == 3
    assert any("5 images in 3 chunks" in m for m in lines)
    np.testing.assert_array_equal(quiet, loud)
