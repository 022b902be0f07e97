"""Property tests: random shapes and values never crash an estimator or a metric.

For every public estimator (``all_estimators()``) and the metrics, hypothesis
draws data of random shape (one sample included), random magnitudes (columns
and targets scaled by ``10**k``), constant columns, duplicated rows and
overwritten entries. The property: ``fit`` then ``predict``/``transform``
either succeeds with no NaN in the output (the input is finite), or raises one
of the documented exceptions, ``ValueError``/``TypeError``, with a message.

The runs are seeded (``derandomize=True``), 200 examples per estimator, on
tiny sizes with the cheap constructor settings of
``sklearn_predmodels/utils/_test_common``.
"""

import os
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from sklearn.linear_model import Ridge

from sklearn_predmodels import metrics
from sklearn_predmodels.utils import all_estimators
from sklearn_predmodels.utils._test_common import get_spec
from sklearn_predmodels.utils._test_common._dgpis import make_growing_sphere
from sklearn_predmodels.utils._test_common._feature_extraction import (
    make_panorama_rows,
)
from sklearn_predmodels.utils._test_common._localization_filtering import (
    make_feature_positions,
    make_noisy_track,
)
from sklearn_predmodels.utils._test_common._localization_gp import make_gp_field_data
from sklearn_predmodels.utils._test_common._mixed_effects import make_growth_data
from sklearn_predmodels.utils._test_common._neural_network import make_curve_windows
from sklearn_predmodels.utils._test_common._spec import make_regression_data

N_EXAMPLES = int(os.environ.get("SKLEARN_PREDMODELS_PROPERTY_EXAMPLES", 200))
PROPERTY = settings(
    max_examples=N_EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
DOCUMENTED = (ValueError, TypeError)

# ---------------------------------------------------------------------------
# data strategies
# ---------------------------------------------------------------------------

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def perturbed(draw, make, sizes, scale_x=True, scale_y=True, overwrite=True):
    """Data from ``make(seed, size)``, then random rows, magnitudes and entries.

    ``sizes`` bounds the generator's size argument; the rows kept are a random
    subset (one row included) in the original order.
    """
    seed = draw(st.integers(0, 2**16))
    X, y = make(seed, draw(st.integers(*sizes)))
    X = np.array(X, dtype=float)
    y = None if y is None else np.array(y, dtype=float)
    n = X.shape[0]
    n_keep = draw(st.one_of(st.just(n), st.integers(1, n)))
    keep = np.sort(np.random.default_rng(seed).permutation(n)[:n_keep])
    X = X[keep]
    y = None if y is None else y[keep]
    if scale_x:
        k = draw(st.lists(st.integers(-6, 6), min_size=X.shape[1], max_size=X.shape[1]))
        X = X * 10.0 ** np.array(k)
    if scale_y and y is not None:
        y = y * 10.0 ** draw(st.integers(-6, 6))
    if overwrite and draw(st.booleans()):
        i = draw(st.integers(0, X.shape[0] - 1))
        j = draw(st.integers(0, X.shape[1] - 1))
        X[i, j] = draw(finite)
    if draw(st.booleans()) and X.shape[0] > 1:  # a duplicated row
        X[-1] = X[0]
        if y is not None:
            y[-1] = y[0]
    return X, y


@st.composite
def tabular(draw, n_rows=(1, 30), n_cols=(1, 6), n_targets=(1, 2)):
    """Arrays of random shape: features and (multi-output) targets."""
    n = draw(st.integers(*n_rows))
    d = draw(st.integers(*n_cols))
    q = draw(st.integers(*n_targets))
    X = draw(hnp.arrays(np.float64, (n, d), elements=finite))
    y = draw(hnp.arrays(np.float64, (n, q), elements=finite))
    X = X * 10.0 ** draw(st.integers(-6, 3))
    if draw(st.booleans()):
        X[:, 0] = X[0, 0]  # a constant column
    return X, (y[:, 0] if q == 1 else y)


def either(*strategies):
    return st.one_of(*strategies)


# ---------------------------------------------------------------------------
# the estimators, each with cheap settings and its data
# ---------------------------------------------------------------------------


def _panorama(seed, n):
    X, _ = make_panorama_rows(seed, n)
    return X, None


def _gp_field(seed, n):
    return make_gp_field_data(seed, n)


CASES = {
    "PanoramaFeatures": (
        {**get_spec("PanoramaFeatures").init_params, "image_shape": (12, 48)},
        "transform",
        perturbed(_panorama, (1, 6), scale_x=False),
    ),
    "WhiteningSVD": (
        {},
        "transform",
        either(tabular(), perturbed(make_regression_data, (1, 30))),
    ),
    "GPFieldLocalizer": (
        {"grid_resolution": 6},
        "predict",
        either(
            tabular(n_rows=(1, 20), n_cols=(1, 4), n_targets=(2, 2)),
            perturbed(_gp_field, (1, 20)),
        ),
    ),
    "BackwardElimination": (
        {"estimator": Ridge(alpha=1e-3), "random_state": 0},
        "predict",
        either(
            tabular(n_rows=(1, 20), n_cols=(1, 5), n_targets=(1, 2)),
            perturbed(make_feature_positions, (1, 30)),
        ),
    ),
    "GroupLassoLocalizer": (
        {"alphas": 5, "random_state": 0},
        "predict",
        either(
            tabular(n_rows=(1, 30), n_cols=(1, 6), n_targets=(1, 2)),
            perturbed(make_feature_positions, (1, 40)),
        ),
    ),
    "KalmanSmoother": (
        get_spec("KalmanSmoother").init_params,
        "predict",
        perturbed(make_noisy_track, (2, 12), scale_x=False, overwrite=False),
    ),
    "DGPISRegressor": (
        {
            "grid_shape": 2,
            "n_time_bins": 2,
            "subsample": 12,
            "max_points": 12,
            "max_iter": 1,
            "n_thresholds": 3,
            "optimizer": None,
            "random_state": 0,
        },
        "predict",
        perturbed(make_growing_sphere, (1, 8), scale_x=False),
    ),
    "PCMSurrogate": (
        {"order": 2},
        "predict",
        either(
            tabular(n_rows=(1, 20), n_cols=(1, 3)),
            perturbed(make_regression_data, (1, 30)),
        ),
    ),
    "DBNRegressor": (
        {
            "hidden_layer_sizes": (4,),
            "max_iter": 2,
            "pretrain_epochs": 1,
            "random_state": 0,
            "n_jobs": 1,
        },
        "predict",
        either(
            tabular(n_rows=(1, 12), n_cols=(1, 4)),
            perturbed(make_curve_windows, (1, 12)),
        ),
    ),
    "MDCForecaster": (
        {"shape_estimator": Ridge(alpha=1e-3)},
        "predict",
        perturbed(make_curve_windows, (1, 20), scale_x=False),
    ),
    "MixedEffectsGrowth": (
        {"max_iter": 20},
        "predict",
        perturbed(
            lambda s, n: make_growth_data(s, n_groups=n, n_obs=3), (2, 5), scale_x=False
        ),
    ),
    "NextScanMixedEffects": (
        {"max_iter": 20},
        "predict",
        perturbed(
            lambda s, n: make_growth_data(s, n_groups=n, n_obs=4), (3, 6), scale_x=False
        ),
    ),
}


def test_every_public_estimator_is_covered():
    assert {name for name, _ in all_estimators()} == set(CASES)


def _outcome(estimator, X, y, method):
    """Fit and predict/transform; None for a documented error, else the output."""
    Xc = X.copy()
    yc = None if y is None else y.copy()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            estimator.fit(X, y) if y is not None else estimator.fit(X)
            out = getattr(estimator, method)(X)
    except DOCUMENTED as exc:
        # numpy's LinAlgError subclasses ValueError, but it is a crash from inside
        # a solver ("Singular matrix"), not an error naming an argument
        assert not isinstance(exc, np.linalg.LinAlgError), f"LinAlgError: {exc}"
        assert str(exc).strip(), f"{type(exc).__name__} without a message"
        event(f"documented {type(exc).__name__}")
        return None
    finally:  # inputs are never modified
        np.testing.assert_array_equal(X, Xc)
        if y is not None:
            np.testing.assert_array_equal(y, yc)
    out = np.asarray(out, dtype=float)
    assert not np.isnan(out).any(), f"NaN in {method} output from finite input"
    event("fitted")
    return out


_CLASSES = dict(all_estimators())


# real, reproducible failures in estimators this suite does not own (reported)
# estimators with a known, reproducible failure on some input (strict xfail, with the
# reason); empty when none is known
KNOWN_FAILURES = {}


# each example fits the smoother's noise levels by maximum likelihood: these get
# half the examples (the fault tests cover their bad inputs case by case)
SLOW_FITS = {"KalmanSmoother"}


def _estimator_params(slow=False):
    return [
        pytest.param(
            name,
            marks=[pytest.mark.xfail(strict=True, reason=KNOWN_FAILURES[name])]
            if name in KNOWN_FAILURES
            else [],
        )
        for name in sorted(CASES)
        if (name in SLOW_FITS) == slow
    ]


def test_mixed_effects_singular_design_is_a_named_error():
    """A shrunk hypothesis example: a clear ValueError, never numpy's LinAlgError."""
    X = np.array(
        [
            [511.821625, 1.55915726],
            [511.821625, 62775.0],
            [950.463696, 2.74796844],
            [144.159613, 2.69071657],
        ]
    )
    y = np.array([40.78104284, 42.42939774, 46.48755462, 45.32731889])
    # 4 rows, 3 fixed effects, one time 2e4 times the others: whether a Cholesky
    # factor inside the deviance breaks down is decided by rounding (it does on
    # some BLAS kernels, not on others). Guaranteed on every machine: the named
    # ValueError, or a fit whose predictions are finite.
    model = _CLASSES["MixedEffectsGrowth"]()
    try:
        model.fit(X, y)
    except ValueError as error:
        assert not isinstance(error, np.linalg.LinAlgError)
        assert "fixed-effect design is singular" in str(error)
    else:
        assert np.all(np.isfinite(model.predict(X)))


@pytest.mark.slow
@pytest.mark.parametrize("name", _estimator_params())
@PROPERTY
@given(data=st.data())
def test_random_data_gives_a_result_or_a_documented_error(name, data):
    params, method, strategy = CASES[name]
    X, y = data.draw(strategy)
    _outcome(_CLASSES[name](**params), X, y, method)


@pytest.mark.slow
@pytest.mark.parametrize("name", _estimator_params(slow=True))
@settings(PROPERTY, max_examples=max(1, N_EXAMPLES // 2))
@given(data=st.data())
def test_random_sequences_give_a_result_or_a_documented_error(name, data):
    params, method, strategy = CASES[name]
    X, y = data.draw(strategy)
    _outcome(_CLASSES[name](**params), X, y, method)


# ---------------------------------------------------------------------------
# metrics
# ---------------------------------------------------------------------------


@st.composite
def position_pairs(draw):
    n = draw(st.integers(0, 20))
    d = draw(st.integers(1, 3))
    scale = 10.0 ** draw(st.integers(-300, 300))
    a = draw(hnp.arrays(np.float64, (n, d), elements=finite)) * scale
    b = draw(hnp.arrays(np.float64, (n, d), elements=finite)) * scale
    return a, b


def _metric_outcome(fn, *args):
    try:
        value = fn(*args)
    except DOCUMENTED as exc:
        assert str(exc).strip()
        return None
    value = np.asarray(value, dtype=float)
    assert not np.isnan(value).any(), f"{fn.__name__} returned NaN from finite input"
    return value


@PROPERTY
@given(pair=position_pairs())
def test_localization_metrics(pair):
    a, b = pair
    for fn in (metrics.localization_rmse, metrics.max_position_error):
        value = _metric_outcome(fn, a, b)
        if value is not None:
            assert value >= 0
            if np.all(np.isfinite(a - b)) and len(a):
                with np.errstate(over="ignore", under="ignore"):
                    ref = np.sqrt(((a - b) ** 2).sum(axis=1))
                if np.all(np.isfinite(ref)) and ref.max() > 1e-290:
                    expected = (
                        np.sqrt(np.mean(ref**2))
                        if fn is metrics.localization_rmse
                        else ref.max()
                    )
                    if np.isfinite(expected):
                        assert value == pytest.approx(expected, rel=1e-9)


@PROPERTY
@given(
    n_features=st.integers(-3, 50),
    n_selected=st.one_of(st.none(), st.integers(-3, 60)),
)
def test_compression_ratio(n_features, n_selected):
    value = _metric_outcome(metrics.compression_ratio, n_features, n_selected)
    if value is not None:  # original over selected features (seed section 2.4.4)
        assert 1 <= n_selected <= n_features
        assert value == pytest.approx(n_features / n_selected)


@st.composite
def point_clouds(draw):
    scale = 10.0 ** draw(st.integers(-300, 300))
    P = draw(hnp.arrays(np.float64, (draw(st.integers(0, 15)), 3), elements=finite))
    O = draw(hnp.arrays(np.float64, (draw(st.integers(0, 15)), 3), elements=finite))  # noqa: E741
    return P * scale, O * scale


@PROPERTY
@given(clouds=point_clouds())
def test_hausdorff_distance(clouds):
    P, O = clouds  # noqa: E741
    value = _metric_outcome(metrics.hausdorff_distance, P, O)
    if value is not None and len(P) and len(O):
        assert value >= 0
        assert _metric_outcome(metrics.hausdorff_distance, O, P) == pytest.approx(value)


@settings(max_examples=6, derandomize=True, deadline=None, database=None)
@given(
    aspect=st.floats(3.0, 6.0),
    sections=st.integers(12, 32),
    exponent=st.integers(-3, 3),
)
def test_maximum_diameter_curve_on_random_cylinders(aspect, sections, exponent):
    """Cylinders of random proportions and units: the interior diameter is the polygon's."""
    trimesh = pytest.importorskip("trimesh")
    radius, height = 5.0, 5.0 * aspect
    tube = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    unit = 10.0**exponent  # the same tube in another length unit
    d, points, _ = metrics.maximum_diameter_curve(
        (tube.vertices * unit, tube.faces),
        n_points=41,
        spacing=0.3 * unit,
        smoothing=unit,
        source=[0, 0, -height / 2 * unit],
        target=[0, 0, height / 2 * unit],
        return_centerline=True,
    )
    interior = np.abs(points[:, 2] / unit) < height / 2 - 1.2 * radius
    inscribed = 2 * radius * np.cos(np.pi / sections) * unit
    assert interior.sum() >= 5
    np.testing.assert_allclose(d[interior], inscribed, rtol=0.02)
