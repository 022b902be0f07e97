"""Bad-input and fault matrix of the surrogate, the metrics and the AAA simulators.

One parametrised test per input class (NaN, inf, empty, one sample, wrong
width, wrong dtype, extreme scales, absurd sizes, out-of-range arguments). Each
case expects either a ``ValueError``/``TypeError`` whose message names the
argument (``match=``), or a correct documented result (checked by numbers).
Cases that could allocate without bound run under a small memory budget
(:func:`sklearn_predmodels.utils.memory_budget`) so that a missing guard fails
fast instead of exhausting the machine.
"""

import warnings

import numpy as np
import pytest
from scipy import stats

from sklearn_predmodels.datasets import (
    make_aaa_cohort,
    make_aaa_scans,
    make_mdc_windows,
    simulate_mdc_growth,
)
from sklearn_predmodels.metrics import (
    compression_ratio,
    hausdorff_distance,
    localization_rmse,
    max_position_error,
    maximum_diameter_curve,
)
from sklearn_predmodels.surrogate import PCMSurrogate
from sklearn_predmodels.surrogate._pcm import UnderdeterminedFitWarning
from sklearn_predmodels.utils import MemoryBudgetError, memory_budget

trimesh = pytest.importorskip("trimesh")

U3 = [stats.uniform(-1, 2)] * 3
RNG = np.random.default_rng(0)
X3 = RNG.uniform(-1, 1, (40, 3))
Y3 = 1 + X3[:, 0] - 0.5 * X3[:, 1] * X3[:, 2]


def _with(array, index, value):
    out = np.array(array, dtype=float)
    out[index] = value
    return out


def _fit(X=X3, y=Y3, **params):
    return PCMSurrogate(**{"distributions": U3, "order": 3, **params}).fit(X, y)


def _tube():
    return trimesh.creation.cylinder(radius=5.0, height=30.0, sections=24)


PARAMS = np.array([[0.5, 2.0, 11.0], [0.3, 1.5, 9.0]])


def _sim(parameters=PARAMS, times=(0.0, 1.0, 2.0), **kw):
    return simulate_mdc_growth(parameters, times, **{"n_sites": 21, **kw})


CURVES = np.cumsum(np.ones((2, 6, 5)), axis=1)  # 2 series, 6 times, 5 sites


# ---------------------------------------------------------------------------
# expected errors: (case id, call, exception, message pattern naming the argument)
# ---------------------------------------------------------------------------

ERRORS = {
    "nan": [
        ("pcm X", lambda: _fit(X=_with(X3, (0, 0), np.nan)), ValueError, "X.*NaN"),
        ("pcm y", lambda: _fit(y=_with(Y3, 0, np.nan)), ValueError, "y.*NaN"),
        (
            "pcm predict X",
            lambda: _fit().predict(_with(X3, (1, 1), np.nan)),
            ValueError,
            "X.*NaN",
        ),
        (
            "hausdorff P",
            lambda: hausdorff_distance(_with(X3, (0, 0), np.nan), X3),
            ValueError,
            "P must contain only finite",
        ),
        (
            "hausdorff O",
            lambda: hausdorff_distance(X3, _with(X3, (0, 0), np.nan)),
            ValueError,
            "O must contain only finite",
        ),
        (
            "mdc vertices",
            lambda: maximum_diameter_curve(
                (_with(_tube().vertices, (0, 0), np.nan), _tube().faces)
            ),
            ValueError,
            "vertices contain NaN",
        ),
        (
            "rmse y_pred",
            lambda: localization_rmse(X3[:, :2], _with(X3[:, :2], (0, 0), np.nan)),
            ValueError,
            "y_pred",
        ),
        (
            "aaa scan_times",
            lambda: make_aaa_scans([0.0, np.nan], n_points=10, random_state=0),
            ValueError,
            "scan_times",
        ),
        (
            "sim parameters",
            lambda: _sim(_with(PARAMS, (0, 0), np.nan)),
            ValueError,
            "parameters|k_d",
        ),
        ("sim times", lambda: _sim(times=[0.0, np.nan]), ValueError, "times"),
        (
            "windows curves",
            lambda: make_mdc_windows(_with(CURVES, (0, 0, 0), np.nan)),
            ValueError,
            "curves",
        ),
    ],
    "inf": [
        ("pcm X", lambda: _fit(X=_with(X3, (0, 0), np.inf)), ValueError, "X.*infinity"),
        ("pcm y", lambda: _fit(y=_with(Y3, 0, -np.inf)), ValueError, "y.*infinity"),
        (
            "hausdorff P",
            lambda: hausdorff_distance(_with(X3, (0, 0), np.inf), X3),
            ValueError,
            "P must contain only finite",
        ),
        (
            "mdc source",
            lambda: maximum_diameter_curve(
                _tube(), source=[0, 0, np.inf], target=[0, 0, 1]
            ),
            ValueError,
            "source must be a finite point",
        ),
        (
            "aaa scan_times",
            lambda: make_aaa_scans([0.0, np.inf], n_points=10, random_state=0),
            ValueError,
            "scan_times",
        ),
        ("sim times", lambda: _sim(times=[0.0, np.inf]), ValueError, "times"),
        (
            "windows curves",
            lambda: make_mdc_windows(_with(CURVES, (1, 2, 3), np.inf)),
            ValueError,
            "curves",
        ),
    ],
    "empty": [
        ("pcm X", lambda: _fit(X=X3[:0], y=Y3[:0]), ValueError, "0 sample"),
        (
            "pcm distributions",
            lambda: _fit(distributions=[]),
            ValueError,
            "distributions",
        ),
        (
            "hausdorff P",
            lambda: hausdorff_distance(X3[:0], X3),
            ValueError,
            "P must be a non-empty",
        ),
        (
            "mdc faces",
            lambda: maximum_diameter_curve((_tube().vertices, _tube().faces[:0])),
            ValueError,
            "faces",
        ),
        (
            "aaa scan_times",
            lambda: make_aaa_scans([], n_points=10, random_state=0),
            ValueError,
            "scan_times",
        ),
        ("sim parameters", lambda: _sim(np.zeros((0, 3))), ValueError, "parameters"),
        ("sim times", lambda: _sim(times=[]), ValueError, "times"),
        (
            "windows curves",
            lambda: make_mdc_windows(np.zeros((1, 0, 5))),
            ValueError,
            "curves|n_times|windows",
        ),
        (
            "cohort scan_times",
            lambda: make_aaa_cohort({}, n_points=10, random_state=0),
            (ValueError, TypeError),
            "scan_times",
        ),
    ],
    "wrong width": [
        (
            "pcm distributions",
            lambda: _fit(X=X3[:, :2]),
            ValueError,
            "distributions has 3",
        ),
        (
            "pcm predict X",
            lambda: _fit().predict(X3[:, :2]),
            ValueError,
            "X has 2 features",
        ),
        (
            "pcm order",
            lambda: _fit(order=[2, 3]),
            ValueError,
            "order must be an int or hold one",
        ),
        (
            "mdc vertices",
            lambda: maximum_diameter_curve((_tube().vertices[:, :2], _tube().faces)),
            ValueError,
            "vertices must have shape",
        ),
        (
            "mdc faces",
            lambda: maximum_diameter_curve((_tube().vertices, _tube().faces[:, :2])),
            ValueError,
            "faces must be integers of shape",
        ),
        (
            "rmse dimensions",
            lambda: localization_rmse(X3[:, :2], X3[:, :3]),
            ValueError,
            "different position dimensions",
        ),
        ("sim parameters", lambda: _sim(PARAMS[:, :2]), ValueError, "parameters"),
        (
            "sim times",
            lambda: _sim(times=np.zeros((3, 2))),
            ValueError,
            "times",
        ),
        (
            "aaa scan_times",
            lambda: make_aaa_scans([[0.0, 1.0]], n_points=10, random_state=0),
            ValueError,
            "scan_times",
        ),
    ],
    "wrong dtype": [
        (
            "pcm X",
            lambda: _fit(X=np.full((40, 3), "a")),
            ValueError,
            "Convert your data to numeric",
        ),
        ("pcm X complex", lambda: _fit(X=X3 + 1j), ValueError, "Complex"),
        (
            "pcm distributions",
            lambda: _fit(distributions=[stats.poisson(3)] * 3),
            TypeError,
            "distributions must be a frozen scipy.stats continuous",
        ),
        ("pcm order", lambda: _fit(order=2.5), ValueError, "order"),
        (
            "mdc faces",
            lambda: maximum_diameter_curve(
                (_tube().vertices, _tube().faces.astype(float))
            ),
            ValueError,
            "faces must be integers",
        ),
        (
            "mdc mesh",
            lambda: maximum_diameter_curve("tube.stl"),
            TypeError,
            "mesh must be",
        ),
        (
            "mdc n_points",
            lambda: maximum_diameter_curve(_tube(), n_points=10.0),
            ValueError,
            "n_points",
        ),
        (
            "mdc spacing",
            lambda: maximum_diameter_curve(_tube(), spacing="0.3"),
            TypeError,
            "spacing",
        ),
        (
            "rmse y_true",
            lambda: localization_rmse(["a", "b"], [1.0, 2.0]),
            TypeError,
            "y_true",
        ),
        (
            "aaa n_points",
            lambda: make_aaa_scans([0.0], n_points=10.0),
            ValueError,
            "n_points",
        ),
        (
            "aaa scan_times",
            lambda: make_aaa_scans(["a", "b"], n_points=10, random_state=0),
            ValueError,
            "scan_times",
        ),
        ("sim n_sites", lambda: _sim(n_sites=21.5), ValueError, "n_sites"),
        (
            "windows n_lags",
            lambda: make_mdc_windows(CURVES, n_lags=2.0),
            TypeError,
            "n_lags",
        ),
    ],
    "extreme scales": [
        (
            "pcm y huge",
            lambda: _fit(y=Y3 * 1e200),
            ValueError,
            r"y \(output 0\) has magnitude",
        ),
        (
            "pcm y tiny",
            lambda: _fit(y=Y3 * 1e-200),
            ValueError,
            r"y \(output 0\) has magnitude",
        ),
        (
            "pcm X beyond float64 range",
            lambda: PCMSurrogate(order=2).fit(
                np.column_stack([np.r_[-1.5e308, 1.5e308, X3[2:, 0]], X3[:, 1]]), Y3
            ),
            ValueError,
            "column 0 of X spans",
        ),
        (
            "mdc spacing in mm on a micrometre mesh",
            lambda: maximum_diameter_curve((_tube().vertices * 1e3, _tube().faces)),
            ValueError,
            "spacing=0.3 would sample",
        ),
        (
            "aaa scan_times in days",
            lambda: make_aaa_scans([0.0, 3650.0], n_points=10, random_state=0),
            ValueError,
            "scan",
        ),
        (
            "sim k_d",
            lambda: _sim(_with(PARAMS, (0, 0), 1e300)),
            ValueError,
            "k_d|parameters",
        ),
    ],
    "absurd sizes": [
        ("pcm order", lambda: _fit(order=[200, 200, 200]), ValueError, "tensor terms"),
        (
            "pcm coefficients over the budget",
            lambda: _guarded(
                lambda: _fit(y=np.tile(Y3[:, None], (1, 5000)), order=[8, 8, 8]), 1e7
            ),
            MemoryBudgetError,
            "coefficient matrix",
        ),
        (
            "pcm Gram matrix over the budget",
            lambda: _guarded(
                lambda: PCMSurrogate([stats.uniform(-1, 2)] * 6, order=4).fit(
                    RNG.uniform(-1, 1, (5000, 6)), RNG.normal(size=5000)
                ),
                1e7,
            ),
            MemoryBudgetError,
            "Gram matrix",
        ),
        (
            "mdc n_points",
            lambda: _guarded(
                lambda: maximum_diameter_curve(_tube(), n_points=10**10), 1e9
            ),
            MemoryBudgetError,
            "n_points",
        ),
        (
            "aaa n_points",
            lambda: _guarded(lambda: make_aaa_scans([0.0], n_points=10**11), 1e9),
            ValueError,
            "n_points",
        ),
        (
            "sim n_sites",
            lambda: _guarded(lambda: _sim(n_sites=10**10), 1e9),
            ValueError,
            "n_sites",
        ),
        (
            "sim times",
            lambda: _guarded(lambda: _sim(times=[0.0, 1e9]), 1e9),
            ValueError,
            "times|dt",
        ),
    ],
    "out of range": [
        ("pcm order 0", lambda: _fit(order=0), ValueError, "order"),
        ("pcm orders", lambda: _fit(order=[2, 0, 2]), ValueError, "every order"),
        (
            "pcm heavy tails",
            lambda: PCMSurrogate([stats.cauchy()], order=3).collocation_points(),
            ValueError,
            "tails are too heavy",
        ),
        (
            "mdc n_points",
            lambda: maximum_diameter_curve(_tube(), n_points=1),
            ValueError,
            "n_points",
        ),
        (
            "mdc spacing",
            lambda: maximum_diameter_curve(_tube(), spacing=-1.0),
            ValueError,
            "spacing",
        ),
        (
            "mdc smoothing",
            lambda: maximum_diameter_curve(_tube(), smoothing=-1.0),
            ValueError,
            "smoothing",
        ),
        (
            "mdc max_edge",
            lambda: maximum_diameter_curve(_tube(), max_edge=0.0),
            ValueError,
            "max_edge",
        ),
        (
            "mdc open mesh",
            lambda: maximum_diameter_curve((_tube().vertices, _tube().faces[1:])),
            ValueError,
            "not a closed",
        ),
        (
            "mdc source only",
            lambda: maximum_diameter_curve(_tube(), source=[0, 0, 0]),
            ValueError,
            "both source and target",
        ),
        ("ratio", lambda: compression_ratio(5, 10), ValueError, "n_selected"),
        (
            "aaa n_points",
            lambda: make_aaa_scans([0.0], n_points=0),
            ValueError,
            "n_points",
        ),
        ("aaa noise", lambda: make_aaa_scans([0.0], noise=-1.0), ValueError, "noise"),
        (
            "aaa resolution",
            lambda: make_aaa_scans([0.0], resolution=0.0),
            ValueError,
            "resolution",
        ),
        (
            "aaa decreasing times",
            lambda: make_aaa_scans([1.0, 0.0], n_points=10),
            ValueError,
            "scan_times must be strictly increasing",
        ),
        (
            "sim k_d above 1",
            lambda: _sim(_with(PARAMS, (0, 0), 2.0)),
            ValueError,
            "k_d",
        ),
        (
            "sim sigma_d 0",
            lambda: _sim(_with(PARAMS, (0, 1), 0.0)),
            ValueError,
            "sigma_d",
        ),
        (
            "sim mu_d outside",
            lambda: _sim(_with(PARAMS, (0, 2), 99.0)),
            ValueError,
            "mu_d",
        ),
        ("sim negative time", lambda: _sim(times=[-1.0, 1.0]), ValueError, "times"),
        ("sim dt", lambda: _sim(dt=0.0), ValueError, "dt"),
        (
            "windows n_lags",
            lambda: make_mdc_windows(CURVES, n_lags=0),
            ValueError,
            "n_lags",
        ),
        (
            "windows horizon",
            lambda: make_mdc_windows(CURVES, horizon=0),
            ValueError,
            "horizon",
        ),
        (
            "windows too short",
            lambda: make_mdc_windows(CURVES, n_lags=6),
            ValueError,
            "n_lags|short|window",
        ),
        (
            "windows times decreasing",
            lambda: make_mdc_windows(
                CURVES, times=np.tile([5.0, 4, 3, 2, 1, 0], (2, 1))
            ),
            ValueError,
            "times",
        ),
    ],
}


def _guarded(fn, budget):
    with memory_budget(int(budget)):
        return fn()


# known failures in files this suite does not own: (input class, case id) -> reason
# known failures (input class, case id) -> reason, strict xfails; empty when none
KNOWN = {}


def _params(kind):
    out = []
    for case, fn, exc, match in ERRORS[kind]:
        marks = ()
        if (kind, case) in KNOWN:
            marks = pytest.mark.xfail(strict=True, reason=KNOWN[kind, case])
        out.append(pytest.param(fn, exc, match, id=case, marks=marks))
    return out


def _expect(fn, exc, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(exc, match=match):
            fn()


@pytest.mark.parametrize(("fn", "exc", "match"), _params("nan"))
def test_nan(fn, exc, match):
    _expect(fn, exc, match)


@pytest.mark.parametrize(("fn", "exc", "match"), _params("inf"))
def test_inf(fn, exc, match):
    _expect(fn, exc, match)


@pytest.mark.parametrize(("fn", "exc", "match"), _params("empty"))
def test_empty(fn, exc, match):
    _expect(fn, exc, match)


@pytest.mark.parametrize(("fn", "exc", "match"), _params("wrong width"))
def test_wrong_width(fn, exc, match):
    _expect(fn, exc, match)


@pytest.mark.parametrize(("fn", "exc", "match"), _params("wrong dtype"))
def test_wrong_dtype(fn, exc, match):
    _expect(fn, exc, match)


@pytest.mark.parametrize(("fn", "exc", "match"), _params("extreme scales"))
def test_extreme_scales(fn, exc, match):
    _expect(fn, exc, match)


@pytest.mark.parametrize(("fn", "exc", "match"), _params("absurd sizes"))
def test_absurd_sizes(fn, exc, match):
    _expect(fn, exc, match)


@pytest.mark.parametrize(("fn", "exc", "match"), _params("out of range"))
def test_out_of_range(fn, exc, match):
    _expect(fn, exc, match)


# ---------------------------------------------------------------------------
# documented results
# ---------------------------------------------------------------------------


def test_one_sample():
    # PCM: one sample, three terms -> the minimum-norm fit, with the warning
    with pytest.warns(UnderdeterminedFitWarning, match="rank 1 < 3"):
        pcm = PCMSurrogate([stats.uniform(-1, 2)], order=3).fit([[0.3]], [2.0])
    assert pcm.predict([[0.3]])[0] == pytest.approx(2.0)
    # metrics of a single point pair
    assert localization_rmse([[0.0, 0.0]], [[3.0, 4.0]]) == pytest.approx(5.0)
    assert max_position_error([[0.0, 0.0]], [[3.0, 4.0]]) == pytest.approx(5.0)
    assert hausdorff_distance([[0.0, 0.0, 0.0]], [[1.0, 2.0, 2.0]]) == pytest.approx(
        3.0
    )
    # one scan of one patient, one parameter set, one window
    scans = make_aaa_scans([0.0], n_points=50, random_state=0)
    assert scans.points.shape == (50, 4) and np.all(scans.points[:, 3] == 0)
    curves = _sim(PARAMS[0], times=[0.0])
    assert curves.shape[-1] == 21
    np.testing.assert_allclose(np.squeeze(curves), 2.0, atol=1e-6)  # healthy at t=0
    X, y = make_mdc_windows(CURVES[:1, :4])
    assert X.shape == (1, 15) and y.shape == (1, 5)
    np.testing.assert_array_equal(y[0], CURVES[0, 3])


def test_extreme_input_scales_are_scale_free():
    """PCM on inputs at 1e+-300 and outputs at 1e+-150: the same expansion, rescaled."""
    ref = _fit(distributions=None)
    for sx in (1e-300, 1e-200, 1e200, 1e300):
        for sy in (1e-149, 1.0, 1e149):
            pcm = _fit(X=X3 * sx, y=Y3 * sy, distributions=None)
            np.testing.assert_allclose(pcm.coef_ / sy, ref.coef_, rtol=1e-9, atol=1e-12)
            assert pcm.variance_ / sy**2 == pytest.approx(ref.variance_, rel=1e-9)
            np.testing.assert_allclose(
                pcm.predict(X3 * sx) / sy, ref.predict(X3), rtol=1e-9
            )
            first, total = pcm.sobol_indices()
            np.testing.assert_allclose(
                first, ref.sobol_indices()[0], rtol=1e-9, atol=1e-12
            )
    # maximum diameter curve of the same tube in metres and in micrometres
    tube = _tube()
    mm = maximum_diameter_curve(
        tube, n_points=21, source=[0, 0, -15], target=[0, 0, 15]
    )
    for unit in (1e-3, 1e3):
        d = maximum_diameter_curve(
            (tube.vertices * unit, tube.faces),
            n_points=21,
            spacing=0.3 * unit,
            smoothing=unit,
            source=[0, 0, -15 * unit],
            target=[0, 0, 15 * unit],
        )
        np.testing.assert_allclose(d / unit, mm, rtol=1e-3)


@pytest.mark.parametrize(
    "scale",
    [
        1e-300,
        1.0,
        1e300,
    ],
)
def test_hausdorff_distance_at_extreme_scales(scale):
    P = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]) * scale
    O = np.array([[3.0, 4.0, 0.0]]) * scale  # noqa: E741
    assert hausdorff_distance(P, O) == pytest.approx(5 * scale, rel=1e-12)


def test_aaa_scans_over_a_century_stay_bounded():
    """scan_times=[0, 100] once grew to 23 GB: now a bounded result or a clear error."""
    with memory_budget(10**9):
        try:
            data = make_aaa_scans([0.0, 100.0], n_points=100, random_state=0)
        except ValueError as exc:
            assert "scan" in str(exc)
            return
    assert data.points.shape == (200, 4)
    assert np.all(np.isfinite(data.points))
    assert data.max_diameters[1] > data.max_diameters[0]
