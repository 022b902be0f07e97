"""Fault matrix of the simulators and the memory guard's settings.

Every public function of ``sklearn_predmodels.datasets``' simulators (AAA scans,
the panoramic world, the G&R MDC simulator and its augmentations, the scan
schedules and the MDC windows) against NaN, infinite, huge, subnormal, negative
and zero values of each numeric argument, absurd sizes, wrong types and bools
where numbers are expected. Each case expects a ``ValueError``/``TypeError``
whose message names the argument, a :class:`MemoryBudgetError` (a
``ValueError``) before anything large is allocated, or a documented result
checked by numbers. Every call leaves numpy's global random state and its
inputs unchanged.
"""

import copy
import math
import warnings

import numpy as np
import pytest

from sklearn_predmodels.datasets import (
    draw_scan_intervals,
    elastin_damage,
    make_aaa_cohort,
    make_aaa_scans,
    make_mdc_windows,
    make_panoramic_world,
    make_scan_schedules,
    merge_second_peak,
    resample_mdc_times,
    simulate_mdc_growth,
    translate_mdc,
)
from sklearn_predmodels.utils import (
    MemoryBudgetError,
    check_memory,
    get_memory_budget,
    memory_budget,
)

pytest.importorskip("skimage")

ENV = "SKLEARN_PREDMODELS_MEMORY_BUDGET"
SUBNORMAL = 5e-324
S = np.linspace(0.0, 22.0, 23)
CURVE = 2.0 + np.exp(-((np.arange(12) - 4.0) ** 2) / 4.0)
GRID = np.arange(4.0)
GRID_CURVES = 2.0 + 0.1 * GRID[None, :, None] ** 2 * np.ones((2, 1, 3))
WINDOW_CURVES = np.cumsum(np.ones((2, 6, 5)), axis=1)

# the smallest valid call of each function; a case replaces some arguments
BASE = {
    make_aaa_scans: dict(
        scan_times=[0.0, 1.0], n_points=20, resolution=3.0, random_state=0
    ),
    make_aaa_cohort: dict(
        scan_times={"A": [0.0, 1.0]}, n_points=20, resolution=3.0, random_state=0
    ),
    make_panoramic_world: dict(grid_shape=(2, 1), image_size=32, random_state=0),
    simulate_mdc_growth: dict(
        parameters=[[0.5, 2.0, 11.0]], times=[0.0, 1.0], n_sites=21
    ),
    translate_mdc: dict(curves=CURVE, shift=1.5),
    merge_second_peak: dict(first=CURVE, second=CURVE[::-1]),
    elastin_damage: dict(s=S, k_d=0.5, sigma_d=2.0, mu_d=11.0),
    resample_mdc_times: dict(curves=GRID_CURVES, grid=GRID, times=[[0.5], [2.5]]),
    draw_scan_intervals: dict(size=3, random_state=0),
    make_scan_schedules: dict(n_series=2, n_scans=3, random_state=0),
    make_mdc_windows: dict(curves=WINDOW_CURVES),
}
ROUTE = dict(layout="route", n_steps=3, image_size=32, random_state=0)
BICYCLE = dict(ROUTE, motion_model="bicycle")


def _call(fn, base=None, **kwargs):
    return fn(**{**(BASE[fn] if base is None else base), **kwargs})


# ---------------------------------------------------------------------------
# the table: (function, kwargs, exception, pattern naming the argument[, base])
# ---------------------------------------------------------------------------


def _real_cases(fn, name, kind, base=None):
    """Bad values of a real argument: ``kind`` "positive", "nonneg" or "real"."""
    cases = [
        ("nan", np.nan, ValueError),
        ("inf", np.inf, ValueError),
        ("-inf", -np.inf, ValueError),
        ("bool", True, TypeError),
        ("str", "1.0", TypeError),
        ("array", np.array([1.0, 2.0]), TypeError),
    ]
    if kind in ("positive", "nonneg"):
        cases.append(("negative", -1.0, ValueError))
    if kind == "positive":
        cases += [("zero", 0.0, ValueError), ("subnormal", SUBNORMAL, ValueError)]
    return [
        (fn, {name: v}, exc, name, base, f"{name}={label}") for label, v, exc in cases
    ]


def _int_cases(fn, name, low, base=None, none_ok=False):
    """Bad values of an int argument whose smallest valid value is ``low``."""
    cases = [
        ("float", float(low) + 1.0, TypeError),
        ("nan", np.nan, TypeError),
        ("bool", True, TypeError),
        ("str", "3", TypeError),
        ("below", low - 1, ValueError),
    ]
    if not none_ok:
        cases.append(("none", None, TypeError))
    return [
        (fn, {name: v}, exc, name, base, f"{name}={label}") for label, v, exc in cases
    ]


def _array_cases(fn, name, base=None, template=(1.0, 2.0), none_ok=False):
    """Bad values of an array argument, built from a valid ``template``."""
    good = np.asarray(template, dtype=float)
    nan, inf = good.copy(), good.copy()
    nan.flat[0], inf.flat[-1] = np.nan, np.inf
    cases = [
        ("nan", nan, ValueError),
        ("inf", inf, ValueError),
        ("strings", np.full(good.shape, "a"), TypeError),
        ("bools", np.ones(good.shape, dtype=bool), TypeError),
        ("complex", good + 1j, TypeError),
    ]
    if not none_ok:
        cases.append(("none", None, TypeError))
    return [
        (fn, {name: v}, exc, name, base, f"{name}={label}") for label, v, exc in cases
    ]


def _rng_cases(fn, base=None):
    return [
        (fn, {"random_state": v}, exc, "random_state", base, f"random_state={label}")
        for label, v, exc in (
            ("bool", True, TypeError),
            ("float", 2.5, TypeError),
            ("str", "0", TypeError),
            ("negative", -1, ValueError),
            ("too large", 2**40, ValueError),
        )
    ]


_P = [[0.5, 2.0, 11.0]]
CASES = [
    # ------------------------------------------------------------ make_aaa_scans
    *_int_cases(make_aaa_scans, "n_points", 1),
    *_real_cases(make_aaa_scans, "noise", "nonneg"),
    *_real_cases(make_aaa_scans, "resolution", "positive"),
    *_real_cases(make_aaa_scans, "growth_scale", "real"),
    *_array_cases(make_aaa_scans, "scan_times", template=(0.0, 1.0), none_ok=True),
    *_rng_cases(make_aaa_scans),
    (make_aaa_scans, {"noise": None}, TypeError, "noise", None, "noise=None"),
    (make_aaa_scans, {"resolution": 7.0}, ValueError, "resolution", None, "coarse"),
    (
        make_aaa_scans,
        {"n_points": 10**12},
        MemoryBudgetError,
        "n_points=1000000000000",
        None,
        "n_points absurd",
    ),
    (
        make_aaa_scans,
        {"resolution": 1e-3},
        MemoryBudgetError,
        "resolution=0.001",
        None,
        "resolution absurd",
    ),
    (
        make_aaa_scans,
        {"scan_times": [0.0, 1e300]},
        ValueError,
        "scan_times up to 1e.300",
        None,
        "scan_times huge",
    ),
    (
        make_aaa_scans,
        {"growth_scale": 1e300},
        ValueError,
        "growth_scale=1e.300",
        None,
        "growth_scale huge",
    ),
    (make_aaa_scans, {"noise": 1e308}, ValueError, "noise=1e.308", None, "noise huge"),
    (
        make_aaa_scans,
        {
            "growth_parameters": {
                **dict.fromkeys(["beta0", "beta1_per_year"], 1.0),
                "sigma0": 0.1,
                "sigma1": 0.1,
                "rho": True,
            }
        },
        TypeError,
        r"growth_parameters\['rho'\]",
        None,
        "growth_parameters bool",
    ),
    (
        make_aaa_scans,
        {
            "growth_parameters": {
                "beta0": 1.0,
                "beta1_per_year": 0.05,
                "sigma0": 1e200,
                "sigma1": 0.1,
                "rho": 0.0,
            }
        },
        ValueError,
        r"growth_parameters\['sigma0'\]",
        None,
        "growth_parameters huge",
    ),
    (
        make_aaa_scans,
        {"scan_times": [1.0, 1.0]},
        ValueError,
        "scan_times must be strictly increasing",
        None,
        "scan_times repeated",
    ),
    # ----------------------------------------------------------- make_aaa_cohort
    (
        make_aaa_cohort,
        {"growth_scale": {"A": 2.0, "B": 3.0}},
        ValueError,
        r"growth_scale names patients \['B'\]",
        None,
        "growth_scale unknown patient",
    ),
    (
        make_aaa_cohort,
        {"growth_scale": {"A": np.nan}},
        ValueError,
        "growth_scale",
        None,
        "growth_scale nan",
    ),
    (
        make_aaa_cohort,
        {"scan_times": {"A": [0.0, np.nan]}},
        ValueError,
        "scan_times",
        None,
        "scan_times nan",
    ),
    (
        make_aaa_cohort,
        {"scan_times": {"A": [0.0, 1.0]}, "n_points": 10**11},
        MemoryBudgetError,
        "n_points",
        None,
        "n_points absurd",
    ),
    (
        make_aaa_cohort,
        {"scan_times": {f"P{i}": np.arange(50.0) * 0.1 for i in range(400)}},
        MemoryBudgetError,
        "400 patients",
        None,
        "patients absurd",
    ),
    *_rng_cases(make_aaa_cohort),
    # ------------------------------------------------------ make_panoramic_world
    *_int_cases(make_panoramic_world, "image_size", 16),
    *_int_cases(make_panoramic_world, "occluders", 0),
    *_int_cases(make_panoramic_world, "n_obstacles", 0),
    *_int_cases(make_panoramic_world, "n_positions", 1, {"image_size": 32}, True),
    *_int_cases(make_panoramic_world, "n_steps", 1, ROUTE),
    *_real_cases(make_panoramic_world, "sensor_noise", "nonneg"),
    *_real_cases(make_panoramic_world, "illumination_change", "nonneg"),
    *_real_cases(make_panoramic_world, "position_noise", "nonneg"),
    *_real_cases(make_panoramic_world, "margin", "positive"),
    *_real_cases(make_panoramic_world, "camera_height", "positive"),
    *_real_cases(make_panoramic_world, "ceiling_height", "positive"),
    *_real_cases(make_panoramic_world, "dt", "positive"),
    *_real_cases(make_panoramic_world, "dt", "positive", ROUTE),
    *_real_cases(make_panoramic_world, "speed", "positive", ROUTE),
    *_real_cases(make_panoramic_world, "wheelbase", "positive", BICYCLE),
    *_array_cases(make_panoramic_world, "motion_noise", ROUTE, (0.1, 0.1, 0.1)),
    *_rng_cases(make_panoramic_world),
    (make_panoramic_world, {"yaw": np.nan}, ValueError, "yaw", None, "yaw=nan"),
    (make_panoramic_world, {"yaw": np.inf}, ValueError, "yaw", None, "yaw=inf"),
    (make_panoramic_world, {"yaw": True}, TypeError, "yaw", None, "yaw=bool"),
    (
        make_panoramic_world,
        {"illumination_change": 1.5},
        ValueError,
        "illumination_change",
        None,
        "illumination_change above 1",
    ),
    (
        make_panoramic_world,
        {"room_size": (7.0, SUBNORMAL)},
        ValueError,
        "room_size",
        None,
        "room_size subnormal",
    ),
    (
        make_panoramic_world,
        {"room_size": (7.0, np.nan)},
        ValueError,
        "room_size",
        None,
        "room_size nan",
    ),
    (
        make_panoramic_world,
        {"room_size": (True, 2.0)},
        TypeError,
        "room_size",
        None,
        "room_size bool",
    ),
    (
        make_panoramic_world,
        {"room_size": (1000.0, 0.01), "n_obstacles": 0},
        ValueError,
        "room_size=.*too long",
        None,
        "room_size too long",
    ),
    (
        make_panoramic_world,
        {"margin": 1e300},
        ValueError,
        "margin=1e.300",
        None,
        "margin huge",
    ),
    (
        make_panoramic_world,
        {"ceiling_height": 300.0},
        ValueError,
        "ceiling_height=300.0",
        None,
        "ceiling_height huge",
    ),
    (
        make_panoramic_world,
        {"elevation_range": (np.nan, 40.0)},
        ValueError,
        "elevation_range",
        None,
        "elevation_range nan",
    ),
    (
        make_panoramic_world,
        {"grid_shape": (2, 10**400)},
        ValueError,
        "grid_shape",
        None,
        "grid_shape beyond float",
    ),
    (
        make_panoramic_world,
        {"render_shape": (8, 32766)},
        ValueError,
        "render_shape",
        None,
        "render_shape wrap-around beyond OpenCV",
    ),
    (
        make_panoramic_world,
        {"render_shape": (8000, 8000)},
        MemoryBudgetError,
        "8000 x 8000 panoramas",
        None,
        "render_shape absurd",
    ),
    (
        make_panoramic_world,
        {"occluders": 10**12},
        ValueError,
        "occluders=1000000000000",
        None,
        "occluders absurd",
    ),
    (
        make_panoramic_world,
        {"room_size": (0.1, 0.1), "occluders": 1, "n_obstacles": 0},
        ValueError,
        "occluders=1",
        None,
        "occluders in a tiny room",
    ),
    (
        make_panoramic_world,
        {"n_positions": 10**12},
        MemoryBudgetError,
        "n_positions=1000000000000",
        {"image_size": 32},
        "n_positions absurd",
    ),
    (
        make_panoramic_world,
        {"n_positions": 6, "grid_shape": (4, 4)},
        ValueError,
        "n_positions=6 contradicts grid_shape",
        {"image_size": 32},
        "n_positions and grid_shape",
    ),
    (
        make_panoramic_world,
        {"grid_shape": (2, 2)},
        ValueError,
        "grid_shape set the sites of layout='grid'",
        ROUTE,
        "route with grid_shape",
    ),
    (
        make_panoramic_world,
        {"n_positions": 4},
        ValueError,
        "n_positions",
        ROUTE,
        "route with n_positions",
    ),
    (
        make_panoramic_world,
        {"speed": 1.0},
        ValueError,
        "speed drive layout='route'",
        None,
        "grid with speed",
    ),
    (
        make_panoramic_world,
        {"wheelbase": 1.0},
        ValueError,
        "wheelbase",
        ROUTE,
        "unicycle with wheelbase",
    ),
    (
        make_panoramic_world,
        {"dt": 1e307, "n_steps": 100},
        ValueError,
        "dt=1e.307",
        ROUTE,
        "dt huge",
    ),
    (
        make_panoramic_world,
        {"position_noise": 1.7e308, "grid_shape": (10, 1)},
        ValueError,
        "position_noise=1.7e.308",
        None,
        "position_noise huge",
    ),
    # ------------------------------------------------------- simulate_mdc_growth
    *[
        case
        for name in (
            "centerline_length",
            "healthy_diameter",
            "damage_time",
            "turnover_time",
            "dt",
            "alpha",
        )
        for case in _real_cases(simulate_mdc_growth, name, "positive")
    ],
    *_real_cases(simulate_mdc_growth, "k_sigma", "nonneg"),
    *_real_cases(simulate_mdc_growth, "axial_force", "nonneg"),
    *_int_cases(simulate_mdc_growth, "n_sites", 2),
    *_int_cases(simulate_mdc_growth, "verbose", 0)[:2],
    *_array_cases(simulate_mdc_growth, "parameters", template=_P),
    *_array_cases(simulate_mdc_growth, "times", template=(0.0, 1.0)),
    (
        simulate_mdc_growth,
        {"axial_coupling": 1},
        TypeError,
        "axial_coupling",
        None,
        "axial_coupling=1",
    ),
    (
        simulate_mdc_growth,
        {"n_sites": 10**9},
        MemoryBudgetError,
        "n_sites=1000000000",
        None,
        "n_sites absurd",
    ),
    (
        simulate_mdc_growth,
        {"parameters": np.tile(_P, (10**5, 1)), "n_sites": 2000},
        MemoryBudgetError,
        "n_sets=100000",
        None,
        "parameter sets absurd",
    ),
    (
        simulate_mdc_growth,
        {"times": [0.0, 1e9]},
        ValueError,
        "times reach 1e.09 years",
        None,
        "times absurd",
    ),
    (
        simulate_mdc_growth,
        {"dt": 1e-300},
        ValueError,
        "dt=1e-300",
        None,
        "dt tiny",
    ),
    (
        simulate_mdc_growth,
        {"turnover_time": 1e-300},
        ValueError,
        "turnover_time",
        None,
        "turnover_time tiny",
    ),
    (
        simulate_mdc_growth,
        {"k_sigma": 1e300},
        ValueError,
        "k_sigma",
        None,
        "k_sigma huge",
    ),
    (
        simulate_mdc_growth,
        {"axial_force": 1e300},
        ValueError,
        "axial_force=1e.300",
        None,
        "axial_force huge",
    ),
    (
        simulate_mdc_growth,
        {"healthy_diameter": 1e300},
        ValueError,
        "healthy_diameter=1e.300",
        None,
        "healthy_diameter huge",
    ),
    (
        simulate_mdc_growth,
        {"parameters": [[0.5, 2.0, 0.0]], "centerline_length": 1e-300},
        ValueError,
        "centerline_length=1e-300",
        None,
        "centerline_length tiny",
    ),
    (
        simulate_mdc_growth,
        {
            "parameters": [[1.0, 10.0, 11.0]],
            "times": [0.0, 40.0],
            "turnover_time": 0.5,
            "k_sigma": 0.0,
        },
        ValueError,
        r"parameter set\(s\) 0 dilates without bound.*turnover_time",
        None,
        "runaway growth",
    ),
    # -------------------------------------------------------------- translate_mdc
    *_array_cases(translate_mdc, "curves", template=CURVE),
    *_array_cases(translate_mdc, "shift", template=(1.0,)),
    *_array_cases(translate_mdc, "offset", template=(1.0,)),
    (translate_mdc, {"shift": True}, TypeError, "shift", None, "shift=bool"),
    (
        translate_mdc,
        {"curves": np.full(12, 1e308), "offset": 1e308},
        ValueError,
        "offset overflow",
        None,
        "offset overflow",
    ),
    (
        translate_mdc,
        {"curves": np.ones((2, 12)), "shift": np.ones(3)},
        ValueError,
        "shift",
        None,
        "shift does not broadcast",
    ),
    (
        translate_mdc,
        {"curves": np.ones((3000, 1, 100)), "shift": np.ones((1, 3000))},
        MemoryBudgetError,
        r"curves \(3000, 1, 100\), shift \(1, 3000\)",
        None,
        "broadcast absurd",
    ),
    # ---------------------------------------------------------- merge_second_peak
    *_array_cases(merge_second_peak, "first", template=CURVE),
    *_array_cases(merge_second_peak, "second", template=CURVE),
    *_real_cases(merge_second_peak, "shift", "real"),
    *_int_cases(merge_second_peak, "split", 0, none_ok=True),
    *_int_cases(merge_second_peak, "blend", 0),
    (merge_second_peak, {"split": 13}, ValueError, "split", None, "split=13"),
    (
        merge_second_peak,
        {"first": np.ones((3000, 1, 100)), "second": np.ones((1, 3000, 100))},
        MemoryBudgetError,
        r"first \(3000, 1, 100\), second \(1, 3000, 100\)",
        None,
        "broadcast absurd",
    ),
    # ------------------------------------------------------------- elastin_damage
    *_array_cases(elastin_damage, "s", template=S),
    *_array_cases(elastin_damage, "k_d", template=(0.5,)),
    *_array_cases(elastin_damage, "sigma_d", template=(2.0,)),
    *_array_cases(elastin_damage, "mu_d", template=(11.0,)),
    *_real_cases(elastin_damage, "alpha", "positive"),
    (elastin_damage, {"k_d": 1.5}, ValueError, "k_d", None, "k_d=1.5"),
    (elastin_damage, {"k_d": -0.1}, ValueError, "k_d", None, "k_d=-0.1"),
    (elastin_damage, {"sigma_d": 0.0}, ValueError, "sigma_d", None, "sigma_d=0"),
    (
        elastin_damage,
        {"k_d": [0.1, 0.2]},
        ValueError,
        "s, k_d, sigma_d and mu_d do not broadcast",
        None,
        "shapes",
    ),
    (
        elastin_damage,
        {"s": np.ones((10**5, 1)), "k_d": np.full((1, 10**5), 0.5)},
        MemoryBudgetError,
        "damage profile of shape",
        None,
        "broadcast absurd",
    ),
    # --------------------------------------------------------- resample_mdc_times
    *_array_cases(resample_mdc_times, "curves", template=GRID_CURVES),
    *_array_cases(resample_mdc_times, "grid", template=GRID),
    *_array_cases(resample_mdc_times, "times", template=[[0.5], [2.5]]),
    (
        resample_mdc_times,
        {"grid": [3.0, 2.0, 1.0, 0.0]},
        ValueError,
        "grid",
        None,
        "grid decreasing",
    ),
    (
        resample_mdc_times,
        {"grid": [-1e308, 0.0, 1.0, 1e308]},
        ValueError,
        "grid spans",
        None,
        "grid span overflows",
    ),
    (
        resample_mdc_times,
        {
            "curves": np.random.default_rng(0).random((2, 4, 3)),
            "grid": [0.0, 1e-300, 1.0, 2.0],
            "times": [[0.5], [1.5]],
        },
        ValueError,
        "grid",
        None,
        "grid spacings extreme",
    ),
    (
        resample_mdc_times,
        {"times": [[0.5], [4.0]]},
        ValueError,
        "inside the grid",
        None,
        "times outside",
    ),
    (
        resample_mdc_times,
        {"times": np.linspace(0.0, 3.0, 10**6)},
        MemoryBudgetError,
        "to 1000000 times",
        {"curves": np.ones((2, 4, 3000)), "grid": GRID},
        "times absurd",
    ),
    # -------------------------------------------------------- draw_scan_intervals
    *[
        (draw_scan_intervals, {"size": v}, exc, "size", None, f"size={label}")
        for label, v, exc in (
            ("float", 3.0, TypeError),
            ("bool", True, TypeError),
            ("none", None, TypeError),
            ("str", "3", TypeError),
            ("float in tuple", (2, 3.0), TypeError),
            ("negative", -1, ValueError),
            ("negative in tuple", (2, -1), ValueError),
            ("absurd", 10**12, MemoryBudgetError),
            ("absurd tuple", (10**6, 10**6), MemoryBudgetError),
        )
    ],
    (
        draw_scan_intervals,
        {"random_state": True},
        TypeError,
        "random_state",
        None,
        "random_state=bool",
    ),
    (
        draw_scan_intervals,
        {"random_state": 2.5},
        TypeError,
        "random_state",
        None,
        "random_state=float",
    ),
    # -------------------------------------------------------- make_scan_schedules
    *_int_cases(make_scan_schedules, "n_series", 1),
    *_int_cases(make_scan_schedules, "n_scans", 1),
    *_array_cases(make_scan_schedules, "start", template=(0.0, 1.0)),
    *_rng_cases(make_scan_schedules),
    (
        make_scan_schedules,
        {"n_series": 10**12},
        MemoryBudgetError,
        "n_series=1000000000000",
        None,
        "n_series absurd",
    ),
    (
        make_scan_schedules,
        {"n_scans": 10**12},
        MemoryBudgetError,
        "n_scans=1000000000000",
        None,
        "n_scans absurd",
    ),
    (
        make_scan_schedules,
        {"start": 1e300},
        ValueError,
        "start of magnitude 1e.300",
        None,
        "start huge",
    ),
    (
        make_scan_schedules,
        {"start": [0.0, 1.0, 2.0]},
        ValueError,
        "start",
        None,
        "start wrong shape",
    ),
    # ----------------------------------------------------------- make_mdc_windows
    *_array_cases(make_mdc_windows, "curves", template=WINDOW_CURVES),
    *_array_cases(
        make_mdc_windows,
        "times",
        template=np.tile(np.arange(6.0), (2, 1)),
        none_ok=True,
    ),
    *_int_cases(make_mdc_windows, "n_lags", 1),
    *_int_cases(make_mdc_windows, "horizon", 1),
    (
        make_mdc_windows,
        {"return_groups": 1},
        TypeError,
        "return_groups",
        None,
        "return_groups=1",
    ),
    (
        make_mdc_windows,
        {"return_groups": "yes"},
        TypeError,
        "return_groups",
        None,
        "return_groups=str",
    ),
    (
        make_mdc_windows,
        {"n_lags": 10**12},
        ValueError,
        "n_lags",
        None,
        "n_lags absurd",
    ),
    (
        make_mdc_windows,
        {"times": [[-1e308, 1e308, 1.1e308, 1.2e308, 1.3e308, 1.4e308]] * 2},
        ValueError,
        "intervals overflow",
        None,
        "times overflow",
    ),
    (
        make_mdc_windows,
        {"curves": np.ones((1, 5000, 100)), "n_lags": 2000},
        MemoryBudgetError,
        "n_lags=2000",
        None,
        "n_lags absurd memory",
    ),
]


def _case_id(case):
    return f"{case[0].__name__}: {case[5]}"


@pytest.mark.parametrize(
    ("fn", "kwargs", "exc", "match", "base"),
    [pytest.param(*case[:5], id=_case_id(case)) for case in CASES],
)
def test_bad_arguments_are_named(fn, kwargs, exc, match, base):
    state = np.random.get_state()  # noqa: NPY002 (the state under test)
    snapshot = copy.deepcopy(kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(exc, match=match):
            _call(fn, base, **kwargs)
    # the global RNG is never drawn
    assert _same(np.random.get_state(), state)  # noqa: NPY002
    assert _same(kwargs, snapshot)  # nor are the inputs modified


def test_type_errors_are_value_errors_too():
    """Wrong types raise a TypeError that is also a ValueError (callers catch either)."""
    with pytest.raises(TypeError, match="n_sites") as info:
        simulate_mdc_growth([[0.5, 2.0, 11.0]], [1.0], n_sites=21.5)
    assert isinstance(info.value, ValueError)


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(
            np.asarray(a), np.asarray(b), equal_nan=a.dtype.kind == "f"
        )
    return a == b or (a != a and b != b)


# ---------------------------------------------------------------------------
# documented results at the extremes (checked by numbers)
# ---------------------------------------------------------------------------


def test_damage_profile_at_extreme_scales():
    """Widths and distances beyond the float range: evaluated through logarithms."""
    ref = elastin_damage(S, 0.5, 2.0, 11.0)
    np.testing.assert_allclose(ref, 0.5 * np.exp(-((S - 11.0) ** 2) / 8.0), rtol=1e-14)
    # a vanishing width: damage only at the centre (0 / 0 there before)
    tiny = elastin_damage(S, 0.5, 1e-300, 11.0)
    assert tiny[11] == 0.5 and np.all(np.delete(tiny, 11) == 0.0)
    np.testing.assert_array_equal(elastin_damage(S, 0.5, 1e300, 11.0), 0.5)
    # distance and width both at 1e300: (1e300 / 1e300)**2 / 2 = 1/2
    assert elastin_damage(1e300, 0.5, 1e300, 0.0) == pytest.approx(0.5 * np.exp(-0.5))
    assert elastin_damage(1e-200, 0.5, 1e-200, 0.0) == pytest.approx(0.5 * np.exp(-0.5))
    # a huge exponent: a box of half-width 1 (|s - mu| = 1 gives exp(-1/8))
    box = elastin_damage(np.array([10.5, 12.0, 13.0]), 0.5, 2.0, 11.0, alpha=1e300)
    np.testing.assert_allclose(box, [0.5, 0.5 * np.exp(-1 / 8), 0.0])


def test_translate_and_merge_at_extreme_values():
    np.testing.assert_array_equal(translate_mdc(CURVE, 1e300), CURVE[0])
    np.testing.assert_allclose(translate_mdc(CURVE, -1e300), CURVE[-1], rtol=1e-15)
    huge = translate_mdc(CURVE * 1e300, 0.0, offset=1e300)
    np.testing.assert_allclose(huge, CURVE * 1e300 + 1e300, rtol=1e-15)
    # a cross-fade wider than the float range weighs both curves by one half
    flat = merge_second_peak(CURVE, CURVE[::-1], blend=10**400, split=6)
    np.testing.assert_allclose(flat, 0.5 * (CURVE + CURVE[::-1]), rtol=1e-15)
    hard = merge_second_peak(CURVE, CURVE[::-1], blend=0, split=0)
    np.testing.assert_array_equal(hard, CURVE[::-1])


@pytest.mark.parametrize("scale", [1e-300, 1e-6, 1e6, 1e300])
def test_resampling_is_unit_free(scale):
    """A grid in any time unit gives the same curves: the spline runs on [0, 1]."""
    rng = np.random.default_rng(0)
    curves = 2.0 + rng.random((2, 6, 3))
    grid = np.array([0.0, 0.5, 1.5, 2.0, 3.5, 5.0])
    times = rng.uniform(0.0, 5.0, (2, 4))
    ref = resample_mdc_times(curves, grid, times)
    np.testing.assert_allclose(
        resample_mdc_times(curves, grid * scale, times * scale), ref, rtol=1e-12
    )


def test_simulator_steps_stay_stable_for_a_strong_stress_feedback():
    """k_sigma = 30: the steps shrink to 1 / k_sigma, where dt = 0.25 is unstable."""
    kw = dict(n_sites=21, k_sigma=30.0)
    coarse = simulate_mdc_growth([[0.8, 2.0, 11.0]], [0.0, 3.0], **kw)
    fine = simulate_mdc_growth([[0.8, 2.0, 11.0]], [0.0, 3.0], dt=0.01, **kw)
    np.testing.assert_allclose(coarse, fine, rtol=1e-6)
    assert 2.0 < coarse.max() < 2.01


def test_simulator_at_extreme_lengths_and_exponents():
    # a centerline of 1e300 cm: one site near the damage, all of them healthy
    D = simulate_mdc_growth([[0.5, 2.0, 11.0]], [0.0, 1.0], centerline_length=1e300)
    np.testing.assert_allclose(D, 2.0, atol=1e-6)
    # alpha = 1e300: a box of damage where |s - mu_d| < 1 cm, none outside
    D = simulate_mdc_growth(
        [[0.5, 2.0, 11.0]], [4.0], alpha=1e300, axial_coupling=False
    )[0, 0]
    s = np.linspace(0.0, 22.0, 221)
    inside = np.abs(s - 11.0) < 0.999
    assert np.all(D[inside] > 2.01) and np.ptp(D[inside]) < 1e-12
    np.testing.assert_array_equal(D[np.abs(s - 11.0) > 1.001], 2.0)
    # a subnormal exponent: |s - mu|**alpha = 1 off the centre, the damage flat
    flat = simulate_mdc_growth(
        [[0.5, 2.0, 11.0]], [4.0], alpha=1e-300, axial_coupling=False
    )[0, 0]
    assert np.ptp(np.delete(flat, 110)) < 1e-12


def test_windows_schedules_and_intervals_at_extreme_values():
    big = WINDOW_CURVES * 1e300
    X, y = make_mdc_windows(big)
    np.testing.assert_array_equal(X[0], big[0, :3].ravel())
    assert draw_scan_intervals(0, random_state=0).shape == (0,)
    assert draw_scan_intervals((2, 0), random_state=0).shape == (2, 0)
    times = make_scan_schedules(2, 4, start=1e12, random_state=0)
    assert np.all(np.diff(times, axis=1) > 0.05) and np.all(times[:, 0] == 1e12)


def test_aaa_scans_at_extreme_noise_and_growth():
    base = dict(scan_times=[0.0, 1.0], n_points=200, resolution=3.0, random_state=0)
    exact = make_aaa_scans(noise=0.0, **base)
    huge = make_aaa_scans(noise=1e300, **base)
    assert np.all(np.isfinite(huge.points))
    assert 0.5 < np.std(huge.points[:, :3] / 1e300) < 2.0
    # a subnormal noise is no noise at all
    np.testing.assert_array_equal(
        make_aaa_scans(noise=SUBNORMAL, **base).points, exact.points
    )
    # a shrinking aneurysm (negative growth_scale) is the MASS curve run backwards
    shrink = make_aaa_scans(growth_scale=-1.0, **base)
    np.testing.assert_allclose(
        np.log(shrink.max_diameters[1] / shrink.max_diameters[0]),
        -np.log(exact.max_diameters[1] / exact.max_diameters[0]),
    )


def test_panoramic_world_at_extreme_values():
    base = dict(grid_shape=(2, 1), image_size=32, random_state=0)
    # noise beyond the grey range saturates every pixel of the ring
    loud = make_panoramic_world(sensor_noise=1e300, **base)
    assert set(np.unique(loud.images)) == {0, 255}
    radius = np.hypot(
        *(np.mgrid[0:32, 0:32][::-1] - np.array(loud.center)[:, None, None])
    )
    assert np.all(loud.images[:, radius > loud.outer_radius + 1] == 0)
    # a yaw of 1e300 rad is rendered at its angle, not at a rounded-away one
    turn = math.fmod(1e300, 2 * np.pi)
    far = make_panoramic_world(yaw=1e300, **base)
    near = make_panoramic_world(yaw=turn, **base)
    np.testing.assert_array_equal(far.images, near.images)
    assert np.all(far.camera_yaws == 1e300)
    # a consistent n_positions and grid_shape are accepted
    both = make_panoramic_world(n_positions=2, grid_shape=(2, 1), image_size=32)
    assert both.images.shape == (2, 32, 32)


def test_valid_calls_leave_the_global_rng_and_the_inputs_alone():
    arrays = {
        "curves": np.array(CURVE),
        "grid_curves": np.array(GRID_CURVES),
        "window": np.array(WINDOW_CURVES),
        "start": np.array([1.0, 2.0]),
        "params": np.array([[0.5, 2.0, 11.0]]),
        "times": np.array([0.0, 1.0]),
        "cohort": {"A": np.array([0.0, 1.0])},
        "growth": {
            "beta0": 1.3,
            "beta1_per_year": 0.05,
            "sigma0": 0.1,
            "sigma1": 0.03,
            "rho": 0.4,
        },
        "textures": [np.full((4, 4), 200, np.uint8)],
    }
    snapshot = copy.deepcopy(arrays)
    np.random.seed(12345)  # noqa: NPY002 (the state under test)
    state = np.random.get_state()  # noqa: NPY002
    make_aaa_scans(
        arrays["times"],
        n_points=20,
        resolution=3.0,
        random_state=0,
        growth_parameters=arrays["growth"],
    )
    make_aaa_cohort(arrays["cohort"], n_points=20, resolution=3.0, random_state=0)
    make_panoramic_world(
        grid_shape=(2, 1),
        image_size=32,
        random_state=0,
        textures=arrays["textures"],
        occluders=2,
    )
    make_panoramic_world("route", n_steps=3, image_size=32, random_state=0)
    simulate_mdc_growth(arrays["params"], arrays["times"], n_sites=21)
    translate_mdc(arrays["curves"], 1.5, offset=0.1)
    merge_second_peak(arrays["curves"], arrays["curves"][::-1], shift=2.0)
    elastin_damage(S, 0.5, 2.0, 11.0)
    resample_mdc_times(arrays["grid_curves"], GRID, [[0.5], [2.5]])
    draw_scan_intervals(5, random_state=0)
    draw_scan_intervals(5, random_state=np.random.default_rng(0))
    make_scan_schedules(2, 3, start=arrays["start"], random_state=0)
    make_mdc_windows(arrays["window"], times=np.tile(np.arange(6.0), (2, 1)))
    assert _same(np.random.get_state(), state)  # noqa: NPY002
    assert _same(arrays, snapshot)


# ---------------------------------------------------------------------------
# the memory guard's settings
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("0.5", 1),  # a fraction of a byte rounds up: the guard stays on
        ("1.5K", 1536),
        ("0.1G", math.ceil(0.1 * 1024**3)),
        ("2e3", 2000),
        ("0", None),
        ("0.0", None),
        ("none", None),
        (" None ", None),
    ],
)
def test_budget_variable_rounds_up_and_only_zero_or_none_switch_off(
    monkeypatch, text, expected
):
    monkeypatch.setenv(ENV, text)
    assert get_memory_budget() == expected
    if expected is not None:
        with pytest.raises(MemoryBudgetError):
            check_memory(expected + 1, "one byte more")


@pytest.mark.parametrize("text", ["1e999", "inf", "-inf", "nan", "-1", "1.5X", "G"])
def test_budget_variable_refuses_non_finite_and_negative_values(monkeypatch, text):
    monkeypatch.setenv(ENV, text)
    with pytest.raises(ValueError, match=ENV):
        get_memory_budget()
    with pytest.raises(ValueError, match=ENV):
        check_memory(1.0, "anything")


@pytest.mark.parametrize(
    "value, exc",
    [
        (math.inf, ValueError),
        (math.nan, ValueError),
        (-1.0, ValueError),
        (0, ValueError),
        (-3, ValueError),
        (True, TypeError),
        ("1G", TypeError),
        (np.array([1000]), TypeError),
    ],
)
def test_budget_context_manager_refuses_like_the_variable(value, exc):
    with pytest.raises(exc, match="n_bytes"):
        with memory_budget(value):
            pass


def test_budget_context_manager_accepts_numpy_numbers_and_rounds_up():
    with memory_budget(np.int64(1000)):
        assert get_memory_budget() == 1000
    with memory_budget(np.float32(0.25)):
        assert get_memory_budget() == 1  # a fraction rounds up, never off
        with pytest.raises(MemoryBudgetError):
            check_memory(2, "two bytes")
    with memory_budget(10**400):
        assert get_memory_budget() == 10**400
        check_memory(1e300, "a huge estimate under a huger budget")


def test_nan_and_infinite_estimates_are_above_every_budget():
    with pytest.raises(MemoryBudgetError, match="nan bytes"):
        check_memory(math.nan, "an estimate from 0 * inf")
    with pytest.raises(MemoryBudgetError, match="inf"):
        check_memory(math.inf, "an infinite estimate")
    with pytest.raises(MemoryBudgetError):
        check_memory(10**400, "an int estimate beyond the float range")
    with memory_budget(None):
        check_memory(math.nan, "the guard is off")


def test_two_hundred_closely_spaced_scans_are_built_in_blocks():
    """200 scans 0.05 years apart: one grid per scan, built in float32 blocks."""
    times = list(np.arange(200) * 0.05)
    data = make_aaa_scans(times, n_points=40, random_state=0)
    np.testing.assert_allclose(data.times, times)
    np.testing.assert_array_equal(np.bincount(data.scan_index, minlength=200), 40)
    assert np.all(np.isfinite(data.points))
    # the scans grow: the last maximum diameter exceeds the first
    assert data.max_diameters[-1] > data.max_diameters[0]
