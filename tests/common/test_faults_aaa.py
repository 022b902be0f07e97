"""Faults of the aneurysm-growth models: bad values, absurd sizes, state after fit.

Every public method and function of the aneurysm side (DGPISRegressor and its
evaluation helpers, MixedEffectsGrowth, MDCForecaster, DBNRegressor,
PCMSurrogate, the surface and diameter metrics and the three displays) is
called with NaN, infinite, huge (1e308), denormal (1e-320) and boolean values
in its numeric arguments and with absurd sizes. Each case expects either a
``ValueError``/``TypeError`` whose message names the argument (``match=``), or
a correct result checked by numbers. Cases that could allocate without bound
run under a small memory budget (:func:`sklearn_predmodels.utils.memory_budget`)
so that a missing guard fails fast. Further tests check that ``set_params``
after ``fit`` changes no output until the next fit, that group ids are labels,
that the BLAS thread limits, numpy's global RNG and the logging configuration
are left as they were (also when fits run in several threads), and that inputs
are never modified.
"""

import copy
import functools
import os
import pickle
import threading
import warnings
from importlib.util import find_spec

import numpy as np
import pytest
from _state import assert_unchanged, global_state
from scipy import stats
from sklearn.base import clone
from sklearn.linear_model import Ridge

from sklearn_predmodels.gaussian_process import (
    DGPISRegressor,
    evaluate_surface_forecast,
    point_cloud_max_diameter,
)
from sklearn_predmodels.linear_model import MixedEffectsGrowth, NextScanMixedEffects
from sklearn_predmodels.metrics import (
    directed_hausdorff_distance,
    hausdorff_distance,
    maximum_diameter_curve,
    mean_surface_distance,
)
from sklearn_predmodels.neural_network import MDCForecaster
from sklearn_predmodels.surrogate import PCMSurrogate
from sklearn_predmodels.utils import MemoryBudgetError, memory_budget
from sklearn_predmodels.utils._test_common import get_spec
from sklearn_predmodels.utils._test_common._dgpis import make_growing_sphere
from sklearn_predmodels.utils._test_common._mixed_effects import make_growth_data
from sklearn_predmodels.utils._test_common._neural_network import (
    _FAST_DBN,
    make_curve_windows,
)

HAS_TORCH = find_spec("torch") is not None and find_spec("skorch") is not None
HAS_SKIMAGE = find_spec("skimage") is not None
HAS_TRIMESH = find_spec("trimesh") is not None

# --------------------------------------------------------------------------- #
# fitted models, built once (cases never modify them)                         #
# --------------------------------------------------------------------------- #

DGPIS_FAST = get_spec(DGPISRegressor).init_params
X_SPHERE, Y_SPHERE = make_growing_sphere(0)
X_GROWTH, Y_GROWTH = make_growth_data(0)
X_WIN, Y_WIN = make_curve_windows(0)
U3 = [stats.uniform(-1, 2)] * 3
X3 = np.random.default_rng(0).uniform(-1, 1, (40, 3))
Y3 = 1 + X3[:, 0] - 0.5 * X3[:, 1] * X3[:, 2]


@functools.cache
def _dgpis(**params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return DGPISRegressor(**{**DGPIS_FAST, **params}).fit(X_SPHERE, Y_SPHERE)


@functools.cache
def _mixed(model_class=MixedEffectsGrowth):
    return model_class().fit(X_GROWTH, Y_GROWTH)


@functools.cache
def _mdc():
    return MDCForecaster(Ridge(alpha=1e-3)).fit(X_WIN, Y_WIN)


@functools.cache
def _dbn():
    from sklearn_predmodels.neural_network import DBNRegressor

    return DBNRegressor(**_FAST_DBN).fit(X_WIN, Y_WIN)


@functools.cache
def _pcm():
    return PCMSurrogate(U3, order=3).fit(X3, Y3)


def _with(array, index, value):
    out = np.array(array, dtype=float)
    out[index] = value
    return out


def _scaled_time(factor):
    X = X_SPHERE.copy()
    X[:, -1] *= factor
    return X


def _fit_dgpis(X=X_SPHERE, y=Y_SPHERE, **params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return DGPISRegressor(**{**DGPIS_FAST, **params}).fit(X, y)


def _guarded(fn, budget):
    with memory_budget(int(budget)):
        return fn()


def _tube(scale=1.0, flatten=None):
    import trimesh

    tube = trimesh.creation.cylinder(radius=5.0, height=30.0, sections=24)
    vertices = tube.vertices * scale
    if flatten is not None:
        vertices = vertices.copy()
        vertices[:, flatten] = 0.0
    return vertices, tube.faces


def _ring(n=200, radius=2.0, length=6.0):
    """Points on a cylinder of the given radius along z (diameter 2 radius)."""
    rng = np.random.default_rng(0)
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.c_[radius * np.cos(phi), radius * np.sin(phi), rng.uniform(0, length, n)]


def _history():
    rows = X_GROWTH[:, 0] == X_GROWTH[0, 0]
    return X_GROWTH[rows], Y_GROWTH[rows]


def _damaged_dbn_state(key):
    state = _dbn().__getstate__()
    state = dict(state, net_=dict(state["net_"]))
    del state["net_"][key]
    return state


def _load_state(state):
    from sklearn_predmodels.neural_network import DBNRegressor

    model = DBNRegressor.__new__(DBNRegressor)
    model.__setstate__(state)
    return model


needs_torch = pytest.mark.skipif(not HAS_TORCH, reason="needs the 'deep' extra")
needs_skimage = pytest.mark.skipif(not HAS_SKIMAGE, reason="needs scikit-image")
needs_trimesh = pytest.mark.skipif(not HAS_TRIMESH, reason="needs trimesh")

# --------------------------------------------------------------------------- #
# expected errors: (case id, call, exception, pattern naming the argument)     #
# --------------------------------------------------------------------------- #

ERRORS = [
    # --- DGPISRegressor: times of the output methods
    (
        "dgpis predict_field t nan",
        lambda: _dgpis().predict_field(np.nan),
        ValueError,
        r"\bt\b",
    ),
    (
        "dgpis predict_field t inf",
        lambda: _dgpis().predict_field(np.inf),
        ValueError,
        r"\bt\b",
    ),
    (
        "dgpis predict_field t 1e308",
        lambda: _dgpis().predict_field(1e308),
        ValueError,
        r"t=1e\+308 is too far",
    ),
    (
        "dgpis predict_field t -1e308",
        lambda: _dgpis().predict_field(-1e308),
        ValueError,
        r"t=-1e\+308 is too far",
    ),
    (
        "dgpis predict_field t bool",
        lambda: _dgpis().predict_field(True),
        TypeError,
        r"\bt\b",
    ),
    (
        "dgpis predict_field t str",
        lambda: _dgpis().predict_field("soon"),
        TypeError,
        r"\bt\b",
    ),
    (
        "dgpis predict_gp_field t nan",
        lambda: _dgpis().predict_gp_field(np.nan),
        ValueError,
        r"\bt\b",
    ),
    (
        "dgpis predict X time 1e308",
        lambda: _dgpis().predict(_with(X_SPHERE[:3], (0, 3), 1e308)),
        ValueError,
        "time in X",
    ),
    (
        "dgpis predict X nan",
        lambda: _dgpis().predict(_with(X_SPHERE[:3], (0, 0), np.nan)),
        ValueError,
        "X.*NaN",
    ),
    (
        "dgpis point cloud n_points bool",
        lambda: _dgpis().predict_point_cloud(2.0, n_points=True),
        ValueError,
        "n_points",
    ),
    (
        "dgpis point cloud n_points 0",
        lambda: _dgpis().predict_point_cloud(2.0, n_points=0),
        ValueError,
        "n_points",
    ),
    (
        "dgpis point cloud threshold nan",
        lambda: _dgpis().predict_point_cloud(2.0, threshold=np.nan),
        ValueError,
        "threshold",
    ),
    (
        "dgpis point cloud threshold bool",
        lambda: _dgpis().predict_point_cloud(2.0, threshold=True),
        TypeError,
        "threshold",
    ),
    (
        "dgpis point cloud t nan",
        lambda: _dgpis().predict_point_cloud(np.nan),
        ValueError,
        r"\bt\b",
    ),
    (
        "dgpis point cloud field inf",
        lambda: _dgpis().predict_point_cloud(field=np.full((3, 3, 3), np.inf)),
        ValueError,
        "field",
    ),
    pytest.param(
        "dgpis mesh level nan",
        lambda: _dgpis().predict_mesh(2.0, level=np.nan),
        ValueError,
        "level",
        marks=needs_skimage,
    ),
    pytest.param(
        "dgpis mesh level bool",
        lambda: _dgpis().predict_mesh(2.0, level=True),
        TypeError,
        "level",
        marks=needs_skimage,
    ),
    pytest.param(
        "dgpis mesh refine bool",
        lambda: _dgpis().predict_mesh(2.0, refine=True),
        ValueError,
        "refine",
        marks=needs_skimage,
    ),
    pytest.param(
        "dgpis mesh refine absurd",
        lambda: _dgpis().predict_mesh(2.0, refine=10**6),
        MemoryBudgetError,
        "refine",
        marks=needs_skimage,
    ),
    (
        "dgpis sample_fields n_samples absurd",
        lambda: _dgpis().sample_fields(3.0, n_samples=10**9),
        MemoryBudgetError,
        "n_samples",
    ),
    (
        "dgpis sample_fields n_samples bool",
        lambda: _dgpis().sample_fields(3.0, n_samples=True),
        ValueError,
        "n_samples",
    ),
    (
        "dgpis sample_fields n_samples 0",
        lambda: _dgpis().sample_fields(3.0, n_samples=0),
        ValueError,
        "n_samples",
    ),
    (
        "dgpis sample_fields t nan",
        lambda: _dgpis().sample_fields(np.nan),
        ValueError,
        r"\bt\b",
    ),
    (
        "dgpis sample_surfaces n_samples absurd",
        lambda: _dgpis().sample_surfaces(3.0, n_samples=10**9),
        MemoryBudgetError,
        "n_samples",
    ),
    (
        "dgpis velocity eps nan",
        lambda: _dgpis().surface_velocity(2.0, eps=np.nan),
        ValueError,
        "eps",
    ),
    (
        "dgpis velocity eps negative",
        lambda: _dgpis().surface_velocity(2.0, eps=-1.0),
        ValueError,
        "eps",
    ),
    (
        "dgpis velocity eps bool",
        lambda: _dgpis().surface_velocity(2.0, eps=True),
        TypeError,
        "eps",
    ),
    (
        "dgpis velocity t inf",
        lambda: _dgpis().surface_velocity(np.inf),
        ValueError,
        r"\bt\b",
    ),
    # --- DGPISRegressor: data and parameters of fit
    (
        "dgpis fit coordinate 1e308",
        lambda: _fit_dgpis(_with(X_SPHERE, (0, 0), 1e308)),
        ValueError,
        r"X\[:, 0\] spans",
    ),
    (
        "dgpis fit coordinates x 1e300",
        lambda: _fit_dgpis(X_SPHERE * 1e300),
        ValueError,
        r"X\[:, 0\] spans",
    ),
    (
        "dgpis fit y x 1e300",
        lambda: _fit_dgpis(y=Y_SPHERE * 1e300),
        ValueError,
        "y is out of range",
    ),
    (
        "dgpis fit times x 1e300",
        lambda: _fit_dgpis(_scaled_time(1e300)),
        ValueError,
        "scan times",
    ),
    (
        "dgpis fit times x 1e-300",
        lambda: _fit_dgpis(_scaled_time(1e-300)),
        ValueError,
        "scan times",
    ),
    (
        "dgpis fit one time 1e308",
        lambda: _fit_dgpis(_with(X_SPHERE, (-1, 3), 1e308)),
        ValueError,
        "scan times",
    ),
    ("dgpis offset 1e308", lambda: _fit_dgpis(offset=1e308), ValueError, "offset"),
    ("dgpis padding 1e308", lambda: _fit_dgpis(padding=1e308), ValueError, "padding"),
    ("dgpis padding bool", lambda: _fit_dgpis(padding=True), TypeError, "padding"),
    (
        "dgpis prior_mean 1e308",
        lambda: _fit_dgpis(prior_mean=1e308),
        ValueError,
        "prior_mean",
    ),
    (
        "dgpis prior_mean inf",
        lambda: _fit_dgpis(prior_mean=np.inf),
        ValueError,
        "prior_mean",
    ),
    ("dgpis n_jobs bool", lambda: _fit_dgpis(n_jobs=True), TypeError, "n_jobs"),
    ("dgpis max_iter bool", lambda: _fit_dgpis(max_iter=True), TypeError, "max_iter"),
    (
        "dgpis n_time_bins bool",
        lambda: _fit_dgpis(n_time_bins=True),
        TypeError,
        "n_time_bins",
    ),
    (
        "dgpis block_size bool",
        lambda: _fit_dgpis(covariance="block", block_size=True),
        TypeError,
        "block_size",
    ),
    (
        "dgpis grid_shape holds a bool",
        lambda: _fit_dgpis(grid_shape=(3, 3, True)),
        ValueError,
        "grid_shape",
    ),
    (
        "dgpis bounds hold a bool",
        lambda: _fit_dgpis(signal_std_bounds=(True, 2.0)),
        ValueError,
        "signal_std_bounds",
    ),
    (
        "dgpis bounds inf",
        lambda: _fit_dgpis(signal_std_bounds=(1e-2, np.inf)),
        ValueError,
        "signal_std_bounds",
    ),
    (
        "dgpis signal_std 1e308",
        lambda: _fit_dgpis(hyperparameters={"signal_std": 1e308}),
        ValueError,
        "signal_std",
    ),
    (
        "dgpis length_scales 1e-320",
        lambda: _fit_dgpis(hyperparameters={"length_scales": 1e-320}),
        ValueError,
        "length_scales",
    ),
    (
        "dgpis noise_std nan",
        lambda: _fit_dgpis(hyperparameters={"noise_std": np.nan}),
        ValueError,
        "noise_std",
    ),
    # absurd sizes of fit
    (
        "dgpis n_thresholds absurd",
        lambda: _fit_dgpis(n_thresholds=10**10),
        MemoryBudgetError,
        "n_thresholds",
    ),
    (
        "dgpis grid_shape over the budget",
        lambda: _guarded(lambda: _fit_dgpis(grid_shape=150), 1e8),
        MemoryBudgetError,
        "grid_shape",
    ),
    (
        "dgpis subsample over the budget",
        lambda: _guarded(lambda: _fit_dgpis(subsample=10**6), 1e6),
        MemoryBudgetError,
        "subsample",
    ),
    (
        "dgpis max_points over the budget",
        lambda: _guarded(lambda: _fit_dgpis(max_points=10**6, subsample=5), 1e5),
        MemoryBudgetError,
        "max_points",
    ),
    (
        "dgpis block_size over the budget",
        lambda: _guarded(
            lambda: _fit_dgpis(covariance="block", grid_shape=12, block_size=12), 1e8
        ),
        MemoryBudgetError,
        "block_size",
    ),
    # --- DGPIS evaluation helpers
    (
        "evaluate t nan",
        lambda: evaluate_surface_forecast(
            _dgpis(), np.nan, X_SPHERE[:40, :3], X_SPHERE[80:, :3], baselines=False
        ),
        ValueError,
        r"\bt\b",
    ),
    (
        "evaluate t bool",
        lambda: evaluate_surface_forecast(
            _dgpis(), True, X_SPHERE[:40, :3], X_SPHERE[80:, :3]
        ),
        TypeError,
        r"\bt\b",
    ),
    (
        "evaluate true_points nan",
        lambda: evaluate_surface_forecast(
            _dgpis(), 3.0, _with(X_SPHERE[:40, :3], (0, 0), np.nan), X_SPHERE[80:, :3]
        ),
        ValueError,
        "true_points",
    ),
    (
        "evaluate last_points inf",
        lambda: evaluate_surface_forecast(
            _dgpis(), 3.0, X_SPHERE[:40, :3], _with(X_SPHERE[80:, :3], (0, 0), np.inf)
        ),
        ValueError,
        "last_points",
    ),
    (
        "evaluate baselines str",
        lambda: evaluate_surface_forecast(
            _dgpis(), 3.0, X_SPHERE[:40, :3], X_SPHERE[80:, :3], baselines="no"
        ),
        TypeError,
        "baselines",
    ),
    (
        "diameter slab nan",
        lambda: point_cloud_max_diameter(_ring(), slab=np.nan),
        ValueError,
        "slab",
    ),
    (
        "diameter slab denormal",
        lambda: point_cloud_max_diameter(_ring(), slab=1e-320),
        ValueError,
        "slab",
    ),
    (
        "diameter slab bool",
        lambda: point_cloud_max_diameter(_ring(), slab=True),
        TypeError,
        "slab",
    ),
    (
        "diameter axis 5",
        lambda: point_cloud_max_diameter(_ring(), axis=5),
        ValueError,
        "axis",
    ),
    (
        "diameter min_points bool",
        lambda: point_cloud_max_diameter(_ring(), min_points=True),
        ValueError,
        "min_points",
    ),
    (
        "diameter points nan",
        lambda: point_cloud_max_diameter(_with(_ring(), (0, 0), np.nan)),
        ValueError,
        "points",
    ),
    # --- MixedEffectsGrowth
    (
        "mixed threshold nan",
        lambda: _mixed().forecast_exceedance(
            *_history(), X_GROWTH[:3], threshold=np.nan
        ),
        ValueError,
        "threshold",
    ),
    (
        "mixed threshold inf",
        lambda: _mixed().forecast_exceedance(
            *_history(), X_GROWTH[:3], threshold=np.inf
        ),
        ValueError,
        "threshold",
    ),
    (
        "mixed threshold bool",
        lambda: _mixed().forecast_exceedance(*_history(), X_GROWTH[:3], threshold=True),
        TypeError,
        "threshold",
    ),
    (
        "mixed threshold str",
        lambda: _mixed().forecast_exceedance(*_history(), X_GROWTH[:3], threshold="55"),
        TypeError,
        "threshold",
    ),
    (
        "mixed random_effects str",
        lambda: _mixed().predict(X_GROWTH, random_effects="yes"),
        TypeError,
        "random_effects",
    ),
    (
        "mixed return_std int",
        lambda: _mixed().forecast(*_history(), X_GROWTH[:3], return_std=2),
        TypeError,
        "return_std",
    ),
    (
        "mixed y_history inf",
        lambda: _mixed().forecast(
            _history()[0], _with(_history()[1], 0, np.inf), X_GROWTH[:3]
        ),
        ValueError,
        "y_history",
    ),
    (
        "mixed groups nan",
        lambda: MixedEffectsGrowth().fit(
            X_GROWTH[:, 1:], Y_GROWTH, groups=_with(X_GROWTH[:, 0], 0, np.nan)
        ),
        ValueError,
        "groups contains NaN",
    ),
    (
        "mixed groups text",
        lambda: MixedEffectsGrowth().fit(
            X_GROWTH[:, 1:],
            Y_GROWTH,
            groups=np.array(["a"] * len(Y_GROWTH), dtype=object),
        ),
        ValueError,
        "groups must be numeric",
    ),
    (
        "mixed degree bool",
        lambda: MixedEffectsGrowth(degree=True).fit(X_GROWTH, Y_GROWTH),
        TypeError,
        "degree",
    ),
    (
        "mixed max_iter bool",
        lambda: MixedEffectsGrowth(max_iter=True).fit(X_GROWTH, Y_GROWTH),
        TypeError,
        "max_iter",
    ),
    (
        "mixed degree absurd",
        lambda: MixedEffectsGrowth(degree=10**6).fit(X_GROWTH, Y_GROWTH),
        ValueError,
        "fixed effects",
    ),
    (
        "mixed degree over the budget",
        lambda: _guarded(
            lambda: MixedEffectsGrowth(degree=50).fit(X_GROWTH, Y_GROWTH), 1e5
        ),
        MemoryBudgetError,
        "degree",
    ),
    (
        "mixed y x 1e300",
        lambda: MixedEffectsGrowth().fit(X_GROWTH, Y_GROWTH * 1e300),
        ValueError,
        "y is out of range",
    ),
    # --- MDCForecaster
    (
        "mdc threshold nan",
        lambda: _mdc().predict_exceedance(X_WIN, np.nan),
        ValueError,
        "threshold",
    ),
    (
        "mdc threshold inf",
        lambda: _mdc().predict_exceedance(X_WIN, np.inf),
        ValueError,
        "threshold",
    ),
    (
        "mdc threshold bool",
        lambda: _mdc().predict_exceedance(X_WIN, True),
        TypeError,
        "threshold",
    ),
    (
        "mdc threshold str",
        lambda: _mdc().predict_exceedance(X_WIN, "5.5"),
        TypeError,
        "threshold",
    ),
    (
        "mdc threshold shape",
        lambda: _mdc().predict_exceedance(X_WIN, [5.5, 6.0]),
        ValueError,
        "threshold",
    ),
    (
        "mdc predict X nan",
        lambda: _mdc().predict(_with(X_WIN, (0, 0), np.nan)),
        ValueError,
        "X.*NaN",
    ),
    (
        "mdc n_intervals bool",
        lambda: MDCForecaster(Ridge(), n_intervals=True).fit(X_WIN, Y_WIN),
        TypeError,
        "n_intervals",
    ),
    (
        "mdc n_intervals absurd",
        lambda: MDCForecaster(Ridge(), n_intervals=10**12).fit(X_WIN, Y_WIN),
        ValueError,
        "n_intervals",
    ),
    (
        "mdc calibration_fraction bool",
        lambda: MDCForecaster(Ridge(), calibration_fraction=False).fit(X_WIN, Y_WIN),
        TypeError,
        "calibration_fraction",
    ),
    (
        "mdc 10,000 lagged values",
        lambda: MDCForecaster(Ridge()).fit(
            np.random.default_rng(0).uniform(1, 2, (5, 10000)),
            np.random.default_rng(1).uniform(1, 2, 5),
        ),
        MemoryBudgetError,
        "n_lags=10000",
    ),
    # --- DBNRegressor
    pytest.param(
        "dbn hidden_layer_sizes absurd",
        lambda: _fit_dbn(hidden_layer_sizes=(40000, 40000)),
        MemoryBudgetError,
        "hidden_layer_sizes",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn pretrain_rbms absurd",
        lambda: _pretrain_dbn(hidden_layer_sizes=(40000, 40000)),
        MemoryBudgetError,
        "hidden_layer_sizes",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn n_jobs bool",
        lambda: _fit_dbn(n_jobs=True),
        TypeError,
        "n_jobs",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn dropout nan",
        lambda: _fit_dbn(dropout=np.nan),
        ValueError,
        "dropout",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn damaged state: dropout",
        lambda: _load_state(_damaged_dbn_state("dropout")),
        ValueError,
        "'dropout'",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn damaged state: module_state",
        lambda: _load_state(_damaged_dbn_state("module_state")),
        ValueError,
        "'module_state'",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn damaged state: weights",
        lambda: _load_state(_resized_dbn_state()),
        ValueError,
        "do not match the layer sizes",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn damaged state: scaling",
        lambda: _load_state(_without(_dbn().__getstate__(), "input_mean_")),
        ValueError,
        "'input_mean_'",
        marks=needs_torch,
    ),
    pytest.param(
        "dbn damaged pickle",
        lambda: pickle.loads(_damaged_pickle()),
        ValueError,
        "'dropout'",
        marks=needs_torch,
    ),
    # --- PCMSurrogate
    (
        "pcm order bool",
        lambda: PCMSurrogate(U3, order=True).fit(X3, Y3),
        TypeError,
        "order",
    ),
    (
        "pcm orders hold a bool",
        lambda: PCMSurrogate(U3, order=[True, 2, 2]).fit(X3, Y3),
        TypeError,
        "order",
    ),
    (
        "pcm predict X 1e308",
        lambda: _pcm().predict([[1e308, 0.0, 0.0]]),
        ValueError,
        r"X\[0\]",
    ),
    (
        "pcm fit X far outside",
        lambda: PCMSurrogate(U3, order=3).fit(_with(X3, (0, 0), 1e200), Y3),
        ValueError,
        r"X\[:, 0\].*distributions\[0\]",
    ),
    (
        "pcm denormal distribution",
        lambda: PCMSurrogate([stats.norm(0, 1e-320)], order=3).collocation_points(),
        ValueError,
        "smallest normal",
    ),
    # --- metrics
    pytest.param(
        "mdc curve of a flat tube",
        lambda: maximum_diameter_curve(_tube(flatten=2)),
        ValueError,
        "no volume",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve of a tube flattened sideways",
        lambda: maximum_diameter_curve(_tube(flatten=1)),
        ValueError,
        "no volume",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve max_edge bool",
        lambda: maximum_diameter_curve(_tube(), max_edge=True),
        TypeError,
        "max_edge",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve max_edge nan",
        lambda: maximum_diameter_curve(_tube(), max_edge=np.nan),
        ValueError,
        "max_edge",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve max_edge denormal",
        lambda: maximum_diameter_curve(_tube(), max_edge=1e-320),
        MemoryBudgetError,
        "max_edge",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve spacing inf",
        lambda: maximum_diameter_curve(_tube(), spacing=np.inf),
        ValueError,
        "spacing",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve spacing denormal",
        lambda: maximum_diameter_curve(_tube(), spacing=1e-320),
        ValueError,
        "spacing",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve smoothing inf",
        lambda: maximum_diameter_curve(_tube(), smoothing=np.inf),
        ValueError,
        "smoothing",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve smoothing nan",
        lambda: maximum_diameter_curve(_tube(), smoothing=np.nan),
        ValueError,
        "smoothing",
        marks=needs_trimesh,
    ),
    pytest.param(
        "mdc curve n_points bool",
        lambda: maximum_diameter_curve(_tube(), n_points=True),
        ValueError,
        "n_points",
        marks=needs_trimesh,
    ),
    (
        "hausdorff beyond float64",
        lambda: hausdorff_distance([[1e308, 0, 0]], [[-1e308, 0, 0]]),
        ValueError,
        "P and O",
    ),
    (
        "mean distance beyond float64",
        lambda: mean_surface_distance([[1e308, 0, 0]], [[-1e308, 0, 0]]),
        ValueError,
        "P and O",
    ),
    (
        "hausdorff O nan",
        lambda: directed_hausdorff_distance(X3, _with(X3, (0, 0), np.nan)),
        ValueError,
        "O must contain only finite",
    ),
]


def _fit_dbn(**params):
    from sklearn_predmodels.neural_network import DBNRegressor

    return DBNRegressor(**{**_FAST_DBN, **params}).fit(X_WIN, Y_WIN)


def _pretrain_dbn(**params):
    from sklearn_predmodels.neural_network import DBNRegressor

    return DBNRegressor(**{**_FAST_DBN, **params}).pretrain_rbms(X_WIN)


def _without(state, key):
    state = dict(state)
    del state[key]
    return state


def _resized_dbn_state():
    state = _dbn().__getstate__()
    net = dict(state["net_"], sizes=[15, 9, 5])
    return dict(state, net_=net)


def _damaged_pickle():
    """A pickle of a fitted DBNRegressor whose stored network lacks 'dropout'."""
    from sklearn_predmodels.neural_network import DBNRegressor

    damaged = _damaged_dbn_state("dropout")
    model = copy.copy(_dbn())
    original = DBNRegressor.__getstate__
    try:
        DBNRegressor.__getstate__ = lambda self: damaged
        return pickle.dumps(model)
    finally:
        DBNRegressor.__getstate__ = original


def _params(cases):
    out = []
    for case in cases:
        marks = getattr(case, "marks", ())  # a pytest.param with marks
        name, fn, exc, match = case.values if hasattr(case, "marks") else case
        out.append(pytest.param(fn, exc, match, id=name, marks=marks))
    return out


@pytest.mark.parametrize(("fn", "exc", "match"), _params(ERRORS))
def test_bad_values_and_sizes_are_named(fn, exc, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(exc, match=match):
            fn()


# --------------------------------------------------------------------------- #
# correct results at the edges of the ranges                                  #
# --------------------------------------------------------------------------- #


def test_dgpis_denormal_and_far_arguments_give_correct_results():
    model = _dgpis()
    # a denormal time is time 0 to within rounding
    for a, b in zip(
        model.predict_field(1e-320, return_std=True),
        model.predict_field(0.0, return_std=True),
    ):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-300)
    # points beyond the grid are clamped to it (documented): 1e308 is the edge
    edge = X_SPHERE[:3].copy()
    edge[:, 0] = model.grid_[0][-1]
    far = _with(X_SPHERE[:3], (slice(None), 0), 1e308)
    np.testing.assert_allclose(model.predict(far), model.predict(edge), rtol=1e-12)
    # a level no field value reaches has no surface
    assert model.predict_point_cloud(2.0, threshold=1e308).shape == (0, 3)
    # n_points beyond the surface's sampling: every point found, nothing more
    many = model.predict_point_cloud(2.0, n_points=10**12)
    assert 0 < len(many) < 10**5 and np.all(np.isfinite(many))
    # eps: the regularisation saturates (no motion) or vanishes (eps = 0)
    assert np.all(model.surface_velocity(2.0, eps=1e308) == 0.0)
    np.testing.assert_allclose(
        model.surface_velocity(2.0, eps=1e-320), model.surface_velocity(2.0, eps=0.0)
    )


def test_dgpis_absurd_counts_of_bins_and_jobs_are_bounded():
    """n_time_bins above the row count is the distinct times; n_jobs is capped."""
    base = _dgpis()
    binned = _fit_dgpis(n_time_bins=10**12)
    np.testing.assert_array_equal(binned.scan_times_, base.scan_times_)
    np.testing.assert_allclose(binned.predict(X_SPHERE), base.predict(X_SPHERE))
    threads = _fit_dgpis(n_jobs=10**6)
    np.testing.assert_allclose(threads.predict(X_SPHERE), base.predict(X_SPHERE))


def test_threshold_search_evaluates_each_site_pattern_once():
    """Many more candidate thresholds than grid sites: the same choice and
    distances as evaluating every candidate (equal patterns, equal scores)."""
    from scipy.spatial import cKDTree

    from sklearn_predmodels.gaussian_process._surface_extraction import (
        _hausdorff_to_tree,
        boundary_mask,
        jaccard_index,
        matching_threshold,
        training_threshold,
    )

    model = _fit_dgpis(field="unsigned")
    field, shape, sites = model._state.means[-1], model._grid.shape, model._sites()
    points = model._surfaces.points[-1]
    thresholds = np.linspace(field.min(), model._prior, 2000)
    lam, dists = training_threshold(field, sites, shape, points, thresholds)
    tree = cKDTree(points)
    brute = [
        _hausdorff_to_tree(sites[boundary_mask(field <= t, shape)], tree, points)
        for t in thresholds
    ]
    np.testing.assert_array_equal(dists, brute)
    assert lam == thresholds[int(np.argmin(brute))]
    shifted = field + 0.01
    best, scores = matching_threshold(field, lam, shifted, thresholds)
    brute = [jaccard_index(field <= lam, shifted <= t) for t in thresholds]
    np.testing.assert_array_equal(scores, brute)
    assert best == thresholds[int(np.argmax(brute))]
    # the unsigned fit with 10**5 candidates runs (one evaluation per pattern)
    assert np.isfinite(_fit_dgpis(field="unsigned", n_thresholds=10**5).threshold_)


def test_dgpis_prior_mean_denormal_equals_zero():
    base = _dgpis()
    tiny = _fit_dgpis(prior_mean=1e-320)
    np.testing.assert_allclose(
        tiny.predict(X_SPHERE), base.predict(X_SPHERE), atol=1e-12
    )


def test_mixed_effects_thresholds_at_the_edges():
    model = _mixed()
    X_h, y_h = _history()
    assert np.all(
        model.forecast_exceedance(X_h, y_h, X_GROWTH[:3], threshold=1e308) == 0
    )
    assert np.all(
        model.forecast_exceedance(X_h, y_h, X_GROWTH[:3], threshold=-1e308) == 1
    )
    np.testing.assert_allclose(
        model.forecast_exceedance(X_h, y_h, X_GROWTH[:3], threshold=1e-320),
        model.forecast_exceedance(X_h, y_h, X_GROWTH[:3], threshold=0.0),
    )


@pytest.mark.parametrize("model_class", [MixedEffectsGrowth, NextScanMixedEffects])
def test_mixed_effects_huge_float_labels_are_labels(model_class):
    """Labels near +-1e308 are as good as any: the same fit as labels 0..n-1."""
    labels, inverse = np.unique(X_GROWTH[:, 0], return_inverse=True)
    small = X_GROWTH.copy()
    small[:, 0] = inverse
    huge = X_GROWTH.copy()
    huge[:, 0] = (np.linspace(-1.0, 1.0, len(labels)) * 1e308)[inverse]
    a = model_class().fit(small, Y_GROWTH)
    b = model_class().fit(huge, Y_GROWTH)
    np.testing.assert_allclose(b.predict(huge), a.predict(small), rtol=1e-10)


def test_mdc_thresholds_at_the_edges():
    model = _mdc()
    assert np.all(model.predict_exceedance(X_WIN, 1e308) == 0)
    assert np.all(model.predict_exceedance(X_WIN, -1e308) == 1)
    np.testing.assert_allclose(
        model.predict_exceedance(X_WIN, 1e-320), model.predict_exceedance(X_WIN, 0.0)
    )


@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1e200, 1e300])
def test_mdc_forecaster_is_scale_free(scale):
    """Curves at 1e+-300: the same forecast, interval and exceedance, rescaled."""
    base = _mdc()
    mean, sd = base.predict(X_WIN, return_std=True)
    model = MDCForecaster(Ridge(alpha=1e-3)).fit(X_WIN * scale, Y_WIN * scale)
    m, s = model.predict(X_WIN * scale, return_std=True)
    np.testing.assert_allclose(m / scale, mean, rtol=1e-9)
    np.testing.assert_allclose(s / scale, sd, rtol=1e-9)
    threshold = float(np.median(base.predict_scale(X_WIN)))
    np.testing.assert_allclose(
        model.predict_exceedance(X_WIN * scale, threshold * scale),
        base.predict_exceedance(X_WIN, threshold),
        rtol=1e-7,
        atol=1e-12,
    )


def test_mdc_forecaster_fits_targets_far_from_the_inputs():
    """y 1e200 times the inputs: a finite forecast of the same magnitude."""
    model = MDCForecaster(Ridge(alpha=1e-3)).fit(X_WIN, Y_WIN * 1e200)
    pred = model.predict(X_WIN)
    assert np.all(np.isfinite(pred))
    np.testing.assert_allclose(pred / 1e200, Y_WIN, rtol=0.2)


def test_mdc_forecaster_float16_equals_float64_of_the_same_values():
    X16 = X_WIN.astype(np.float16)
    half = MDCForecaster(Ridge(alpha=1e-3)).fit(X16, Y_WIN)
    double = MDCForecaster(Ridge(alpha=1e-3)).fit(X16.astype(np.float64), Y_WIN)
    got = half.predict(X16)
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, double.predict(X16.astype(np.float64)), rtol=1e-12)


def test_pcm_sobol_indices_of_a_known_function():
    """y = 1 + x0 - x1 x2 / 2 on U(-1, 1)^3: V = 13/36, S0 = 12/13, S_T1 = 1/13."""
    first, total = _pcm().sobol_indices()
    np.testing.assert_allclose(first, [12 / 13, 0, 0], atol=1e-12)
    np.testing.assert_allclose(total, [12 / 13, 1 / 13, 1 / 13], atol=1e-12)
    np.testing.assert_allclose(_pcm().predict([[1e-320, 0.0, 0.0]]), [1.0], atol=1e-12)


def test_point_cloud_diameter_of_a_cylinder():
    assert point_cloud_max_diameter(_ring(), slab=1.0) == pytest.approx(4.0, rel=1e-6)


def test_surface_distances_far_from_the_origin():
    """Points near 1.7e308 one apart, and points 1e-320 apart: exact distances."""
    a, b = [[1.7e308, 0.0, 0.0]], [[1.7e308, 1.0, 0.0]]
    assert hausdorff_distance(a, b) == 1.0
    assert mean_surface_distance(a, b) == 1.0
    assert hausdorff_distance([[0.0, 0.0, 0.0]], [[1e-320, 0.0, 0.0]]) == 1e-320


@needs_trimesh
def test_diameter_curve_of_a_tiny_tube_is_bounded():
    """The default smoothing (mm) on a 1e-12 tube: a warning and a bounded filter."""
    with pytest.warns(UserWarning, match="smoothing=1.0 is more than a quarter"):
        d = maximum_diameter_curve(_tube(1e-12), n_points=11)
    assert d.shape == (11,) and np.all(np.isfinite(d)) and np.all(d < 1e-10)
    # with the parameters in the mesh's unit: the millimetre curve, rescaled
    ends = {"source": [0, 0, -15], "target": [0, 0, 15]}
    mm = maximum_diameter_curve(_tube(), n_points=11, **ends)
    scaled = maximum_diameter_curve(
        _tube(1e-12),
        n_points=11,
        spacing=0.3e-12,
        smoothing=1e-12,
        **{k: np.multiply(v, 1e-12) for k, v in ends.items()},
    )
    np.testing.assert_allclose(scaled / 1e-12, mm, rtol=1e-3)


@needs_torch
def test_dbn_thread_count_is_capped_and_restored():
    import torch

    before = torch.get_num_threads()
    model = _fit_dbn(n_jobs=10**6)
    assert model.n_jobs_ == os.cpu_count()
    assert torch.get_num_threads() == before
    np.testing.assert_allclose(
        model.predict(X_WIN), _fit_dbn(n_jobs=os.cpu_count()).predict(X_WIN)
    )
    assert torch.get_num_threads() == before


# --------------------------------------------------------------------------- #
# displays                                                                    #
# --------------------------------------------------------------------------- #


def _section(**params):
    from sklearn_predmodels.plotting import SurfaceSectionDisplay

    g = np.linspace(-2, 2, 21)
    r = np.hypot(*np.meshgrid(g, g))
    return SurfaceSectionDisplay(
        **{"grid_u": g, "grid_v": g, "mean": r - 1.0, "std": 0.05 + 0 * r, **params}
    )


def _sobol(first, total):
    from sklearn_predmodels.plotting import SobolDisplay

    return SobolDisplay(first_order=first, total=total)


def _forecast_display(**params):
    from sklearn_predmodels.plotting import DiameterForecastDisplay

    x = np.linspace(0, 1, 5)
    return DiameterForecastDisplay(**{"x": x, "y_pred": 3 + x, **params})


DISPLAY_ERRORS = [
    ("section level nan", lambda: _section(level=np.nan).plot(), ValueError, "level"),
    ("section level inf", lambda: _section(level=np.inf).plot(), ValueError, "level"),
    ("section level bool", lambda: _section(level=True).plot(), TypeError, "level"),
    ("section n_std nan", lambda: _section().plot(n_std=np.nan), ValueError, "n_std"),
    (
        "section std nan",
        lambda: _section(std=np.full((21, 21), np.nan)).plot(),
        ValueError,
        "std",
    ),
    (
        "section slice_value nan",
        lambda: _section_from_estimator(slice_value=np.nan),
        ValueError,
        "slice_value",
    ),
    (
        "section slice_value bool",
        lambda: _section_from_estimator(slice_value=True),
        TypeError,
        "slice_value",
    ),
    ("section t nan", lambda: _section_from_estimator(t=np.nan), ValueError, r"\bt\b"),
    (
        "sobol first above total",
        lambda: _sobol([0.5, 0.2], [0.4, 0.3]).plot(),
        ValueError,
        r"first_order\[0\].*exceeds total\[0\]",
    ),
    (
        "sobol index above 1",
        lambda: _sobol([0.5, 0.2], [1.5, 0.3]).plot(),
        ValueError,
        "total must hold Sobol indices",
    ),
    (
        "sobol negative index",
        lambda: _sobol([-0.5, 0.2], [0.5, 0.3]).plot(),
        ValueError,
        "first_order must hold Sobol indices",
    ),
    (
        "sobol NaN in one only",
        lambda: _sobol([np.nan, 0.2], [0.5, 0.3]).plot(),
        ValueError,
        "NaN at the same inputs",
    ),
    (
        "sobol inf",
        lambda: _sobol([np.inf, 0.2], [0.5, 0.3]).plot(),
        ValueError,
        "first_order",
    ),
    (
        "forecast y_std nan",
        lambda: _forecast_display(y_std=np.full(5, np.nan)).plot(),
        ValueError,
        "y_std",
    ),
    (
        "forecast y_std negative",
        lambda: _forecast_display(y_std=-np.ones(5)).plot(),
        ValueError,
        "y_std",
    ),
    (
        "forecast y_pred inf",
        lambda: _forecast_display(y_pred=np.full(5, np.inf)).plot(),
        ValueError,
        "y_pred",
    ),
    (
        "forecast n_std bool",
        lambda: _forecast_display().plot(n_std=True),
        TypeError,
        "n_std",
    ),
    (
        "forecast n_std inf",
        lambda: _forecast_display().plot(n_std=np.inf),
        ValueError,
        "n_std",
    ),
]


def _section_from_estimator(t=2.0, **params):
    from sklearn_predmodels.plotting import SurfaceSectionDisplay

    return SurfaceSectionDisplay.from_estimator(_dgpis(), t, **params)


@pytest.mark.parametrize(("fn", "exc", "match"), _params(DISPLAY_ERRORS))
def test_display_values_are_named(fn, exc, match):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    try:
        with pytest.raises(exc, match=match):
            fn()
    finally:
        plt.close("all")


def test_sobol_display_draws_valid_indices_and_zero_variance():
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first, total = _pcm().sobol_indices()
    disp = _sobol(first, total).plot()
    assert [b.get_height() for b in disp.bars_total_] == pytest.approx(total)
    _sobol([np.nan, np.nan], [np.nan, np.nan]).plot()  # an output of zero variance
    plt.close("all")


# --------------------------------------------------------------------------- #
# set_params after fit changes nothing until the next fit                      #
# --------------------------------------------------------------------------- #


def _mixed_outputs(model):
    X_h, y_h = _history()
    mean, sd = model.forecast(X_h, y_h, X_GROWTH[:8], return_std=True)
    return {
        "predict": model.predict(X_GROWTH),
        "forecast": mean,
        "forecast std": sd,
        "forecast_exceedance": model.forecast_exceedance(X_h, y_h, X_GROWTH[:8], 45.0),
    }


@pytest.mark.parametrize(
    "model_class, one_term, all_terms",
    [
        (MixedEffectsGrowth, "intercept", "intercept+slope+quadratic"),
        (NextScanMixedEffects, "offset", "offset+rate+rate_x"),
    ],
)
def test_mixed_effects_set_params_after_fit_changes_nothing(
    model_class, one_term, all_terms
):
    model = copy.deepcopy(_mixed(model_class))
    before = _mixed_outputs(model)
    for params in (
        {"degree": 1, "random_effects": one_term},
        {"degree": 3, "random_effects": all_terms},
        {"reml": True, "max_iter": 1},
    ):
        model.set_params(**params)
        for name, value in _mixed_outputs(model).items():
            np.testing.assert_array_equal(
                value, before[name], err_msg=f"{name} {params}"
            )


def test_mdc_set_params_after_fit_changes_nothing():
    model = copy.deepcopy(_mdc())
    mean, sd = model.predict(X_WIN, return_std=True)
    proba = model.predict_exceedance(X_WIN, 3.0)
    for params in ({"shape_blend": None}, {"shape_target": "residual"}):
        model.set_params(**params)
        m, s = model.predict(X_WIN, return_std=True)
        np.testing.assert_array_equal(m, mean)
        np.testing.assert_array_equal(s, sd)
        np.testing.assert_array_equal(model.predict_exceedance(X_WIN, 3.0), proba)


def test_dgpis_set_params_after_fit_changes_nothing():
    model = copy.deepcopy(_dgpis())
    before = (
        model.predict(X_SPHERE),
        model.predict_point_cloud(3.0),
        model.predict_field(3.0),
    )
    model.set_params(
        test_threshold="jaccard", slice_axis=0, chunk_size=1, n_thresholds=3
    )
    after = (
        model.predict(X_SPHERE),
        model.predict_point_cloud(3.0),
        model.predict_field(3.0),
    )
    for a, b in zip(after, before):
        np.testing.assert_array_equal(a, b)


@needs_torch
def test_dbn_set_params_after_fit_changes_nothing():
    model = copy.deepcopy(_dbn())
    before = model.predict(X_WIN)
    model.set_params(n_jobs=None, dropout=0.5, hidden_layer_sizes=(3,))
    np.testing.assert_array_equal(model.predict(X_WIN), before)


# --------------------------------------------------------------------------- #
# group ids are labels                                                         #
# --------------------------------------------------------------------------- #

IDS = [2**60, 2**60 + 1, 7, 8]  # 2**60 and 2**60 + 1 are one float64


def _large_id_data():
    rng = np.random.default_rng(0)
    t = np.tile(np.arange(5.0), 4)
    y = 40 + np.repeat([5.0, -5.0, 1.0, -1.0], 5) + 2 * t + 0.1 * t**2
    y = y + rng.normal(0, 0.1, 20)
    groups = np.repeat(np.array(IDS, dtype=object), 5)
    small = np.repeat(np.array([2.0, 3.0, 0.0, 1.0]), 5)  # the same order
    return t, y, groups, small


@pytest.mark.parametrize("model_class", [MixedEffectsGrowth, NextScanMixedEffects])
@pytest.mark.parametrize("layout", ["groups", "object X", "int64 X", "pandas X"])
def test_large_integer_ids_are_distinct_patients(model_class, layout):
    t, y, groups, small = _large_id_data()
    ref = model_class().fit(np.c_[small, t], y)
    expected = ref.predict(np.c_[small, t])
    forecast = ref.forecast(np.c_[small, t][:8], y[:8], np.c_[small, t][8:])
    if layout == "groups":
        model = model_class().fit(t[:, None], y, groups=groups)
        pred = model.predict(t[:, None], groups=groups)
        fc = model.forecast(
            t[:8, None],
            y[:8],
            t[8:, None],
            groups_history=groups[:8],
            groups=groups[8:],
        )
    else:
        if layout == "object X":
            X = np.empty((20, 2), dtype=object)
            X[:, 0], X[:, 1] = groups, t
        elif layout == "int64 X":
            X = np.c_[groups.astype(np.int64), t.astype(np.int64)]
        else:
            pd = pytest.importorskip("pandas")
            X = pd.DataFrame({"patient": groups.astype(np.int64), "t": t})
        model = model_class().fit(X, y)
        pred = model.predict(X)
        fc = model.forecast(X[:8], y[:8], X[8:])
    assert len(model.groups_) == 4
    assert set(model.groups_.tolist()) == set(IDS)
    np.testing.assert_allclose(pred, expected, rtol=1e-9)
    np.testing.assert_allclose(fc, forecast, rtol=1e-9)


def test_large_integer_ids_seen_and_unseen_in_predict():
    """An id one above a fitted one is a new patient: the population curve."""
    t, y, groups, _ = _large_id_data()
    model = MixedEffectsGrowth().fit(t[:, None], y, groups=groups)
    new = np.array([2**60 + 2] * 5, dtype=object)
    np.testing.assert_allclose(
        model.predict(t[:5, None], groups=new),
        model.predict(t[:5, None], groups=groups[:5], random_effects=False),
    )


# --------------------------------------------------------------------------- #
# global state and inputs                                                     #
# --------------------------------------------------------------------------- #


def _block_fit():
    return _fit_dgpis(covariance="block", block_size=1)


def test_block_covariance_fit_restores_blas_limits_in_threads():
    """Block fits serially, in four threads at once and under a threading backend."""
    from joblib import parallel_backend

    before = global_state()
    _block_fit()
    assert_unchanged(before)
    threads = [threading.Thread(target=_block_fit) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert_unchanged(before)
    with parallel_backend("threading", n_jobs=2):
        _fit_dgpis(covariance="block", block_size=1, n_jobs=2)
    assert_unchanged(before)


def _dgpis_calls():
    model = _dgpis()
    model.predict_field(3.0)
    model.predict_gp_field(3.0)
    model.predict_point_cloud(3.0)
    model.sample_fields(3.0, 3, random_state=0)
    model.sample_surfaces(3.0, 2, random_state=0)
    model.surface_velocity(3.0)
    if HAS_SKIMAGE:
        model.predict_mesh(2.0)
    evaluate_surface_forecast(model, 3.0, X_SPHERE[80:, :3], X_SPHERE[40:80, :3])
    _fit_dgpis(verbose=2, random_state=1)


def _mixed_calls():
    for model_class in (MixedEffectsGrowth, NextScanMixedEffects):
        model = _mixed(model_class)
        X_h, y_h = _history()
        model.forecast(X_h, y_h, X_GROWTH[:4], return_std=True)
        model.forecast_exceedance(X_h, y_h, X_GROWTH[:4], 55.0)
    MixedEffectsGrowth(verbose=1).fit(X_GROWTH, Y_GROWTH)


def _mdc_calls():
    model = _mdc()
    model.predict(X_WIN, return_std=True)
    model.predict_scale(X_WIN, return_std=True)
    model.predict_exceedance(X_WIN, 3.0)
    MDCForecaster(Ridge(), verbose=1).fit(X_WIN, Y_WIN)


def _pcm_calls():
    _pcm().sobol_indices()
    _pcm().predict(X3)
    PCMSurrogate(U3, order=2, verbose=1).fit(X3, Y3).collocation_points()


def _dbn_calls():
    _dbn().predict(X_WIN)
    pickle.loads(pickle.dumps(_dbn())).predict(X_WIN)
    _fit_dbn(verbose=1, n_jobs=1)


CALLS = [
    pytest.param(_dgpis_calls, id="DGPISRegressor"),
    pytest.param(_mixed_calls, id="MixedEffectsGrowth"),
    pytest.param(_mdc_calls, id="MDCForecaster"),
    pytest.param(_pcm_calls, id="PCMSurrogate"),
    pytest.param(_dbn_calls, id="DBNRegressor", marks=needs_torch),
]


@pytest.mark.parametrize("calls", CALLS)
def test_output_methods_leave_global_state_unchanged(calls, capsys):
    calls()  # models built, libraries loaded
    np.random.seed(3)  # noqa: NPY002 (the state under test)
    before = global_state()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        calls()
    assert_unchanged(before)
    capsys.readouterr()


def test_inputs_are_never_modified():
    arrays = {
        "X_SPHERE": X_SPHERE,
        "Y_SPHERE": Y_SPHERE,
        "X_GROWTH": X_GROWTH,
        "Y_GROWTH": Y_GROWTH,
        "X_WIN": X_WIN,
        "Y_WIN": Y_WIN,
        "X3": X3,
    }
    copies = {name: array.copy() for name, array in arrays.items()}
    t, y, groups, _ = _large_id_data()
    groups_copy, t_copy = groups.copy(), t.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _dgpis_calls()
        _mixed_calls()
        _mdc_calls()
        _pcm_calls()
        model = MixedEffectsGrowth().fit(t[:, None], y, groups=groups)
        model.forecast(t[:, None], y, t[:, None], groups_history=groups, groups=groups)
        hausdorff_distance(X3, X3[::-1])
        point_cloud_max_diameter(X_SPHERE[:40, :3])
    for name, array in arrays.items():
        np.testing.assert_array_equal(array, copies[name], err_msg=name)
    assert groups.tolist() == groups_copy.tolist() and groups.dtype == object
    np.testing.assert_array_equal(t, t_copy)


def test_pickled_fits_predict_identically():
    for model in (_dgpis(), _mixed(), _mixed(NextScanMixedEffects), _mdc(), _pcm()):
        restored = pickle.loads(pickle.dumps(model))
        X = _input_of(model)
        np.testing.assert_array_equal(restored.predict(X), model.predict(X))
    t, y, groups, _ = _large_id_data()
    model = MixedEffectsGrowth().fit(t[:, None], y, groups=groups)
    restored = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(
        restored.predict(t[:, None], groups=groups),
        model.predict(t[:, None], groups=groups),
    )


def _input_of(model):
    if isinstance(model, DGPISRegressor):
        return X_SPHERE
    if isinstance(model, (MixedEffectsGrowth, NextScanMixedEffects)):
        return X_GROWTH
    if isinstance(model, MDCForecaster):
        return X_WIN
    return X3


def test_clone_of_a_fitted_model_is_unfitted():
    from sklearn.exceptions import NotFittedError

    for model in (_dgpis(), _mixed(), _mdc(), _pcm()):
        with pytest.raises(NotFittedError):
            clone(model).predict(_input_of(model))


@pytest.mark.parametrize("value", [1e308, -1e308, 1e200])
def test_mdc_forecast_that_overflows_names_x(value):
    from sklearn_predmodels.utils._test_common import get_spec

    spec = get_spec(MDCForecaster)
    X, y = spec.make_data(0)
    model = MDCForecaster(**spec.init_params).fit(X, y)
    bad = np.array(X, dtype=float)
    bad[1, 0] = value
    with pytest.raises(ValueError, match=r"X's row\(s\) \[1\] overflows"):
        model.predict(bad)
    np.testing.assert_array_equal(model.predict(X[:1]), model.predict(bad[:1]))


@pytest.mark.parametrize("value", [1e308, -1e308, 1e200])
def test_mdc_next_curve_far_beyond_the_others_names_y(value):
    from sklearn_predmodels.utils._test_common import get_spec

    spec = get_spec(MDCForecaster)
    X, y = spec.make_data(0)
    bad = np.array(y, dtype=float)
    bad.flat[1] = value
    with pytest.raises(ValueError, match=r"^y holds values up to"):
        MDCForecaster(**spec.init_params).fit(X, bad)
