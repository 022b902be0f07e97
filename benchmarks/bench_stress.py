"""Stress/scale table: size -> fit and predict time, peak memory, for every estimator.

Each (estimator, size) runs in a fresh subprocess, so that the peak resident set
size (``ru_maxrss``, which includes the interpreter and the imported libraries:
about 0.2 GB with torch absent, 0.5 GB with it) and the peak of traced
allocations (``tracemalloc``: numpy buffers and Python objects, not torch's
allocator) belong to that case alone. Each case has a wall-clock limit; a case
that exceeds it is listed as such. The data are the small generators of
``sklearn_predmodels/utils/_test_common`` at larger sizes; the settings are the
estimator's defaults except where the "settings" column says otherwise.

Run: python benchmarks/bench_stress.py [--quick] [--only NAME,NAME] [--out FILE.md]
(``--quick``: the first size of each estimator only; ``--only``: those estimators.) The default run takes
about 5-10 minutes on 2 cores.
"""

import datetime
import json
import os
import platform
import signal
import subprocess
import sys
import time

LIMIT_S = 120
TRACE_LIMIT_S = 20


def _cases():
    """name -> (settings text, sizes, builder(size) -> (estimator, X, y, method))."""
    import numpy as np
    from scipy import stats
    from sklearn.linear_model import Ridge

    import sklearn_predmodels as sp
    from sklearn_predmodels.utils._test_common import get_spec
    from sklearn_predmodels.utils._test_common._dgpis import make_growing_sphere
    from sklearn_predmodels.utils._test_common._feature_extraction import (
        make_panorama_rows,
    )
    from sklearn_predmodels.utils._test_common._localization_filtering import (
        make_feature_positions,
        make_noisy_track,
    )
    from sklearn_predmodels.utils._test_common._localization_gp import (
        make_gp_field_data,
    )
    from sklearn_predmodels.utils._test_common._mixed_effects import make_growth_data
    from sklearn_predmodels.utils._test_common._neural_network import (
        make_curve_windows,
    )

    def whitening(n):
        X = np.random.default_rng(0).normal(size=(n, 50)) @ np.diag(
            np.linspace(1, 5, 50)
        )
        return sp.WhiteningSVD(), X, None, "transform"

    def panorama(n):
        X, _ = make_panorama_rows(0, n)
        params = {**get_spec("PanoramaFeatures").init_params, "image_shape": (12, 48)}
        return sp.PanoramaFeatures(**params), X, None, "transform"

    def gp_field(n):
        Z, S = make_gp_field_data(0, n)
        return sp.GPFieldLocalizer(), Z, S, "predict"

    def backward(n):
        Z, S = make_gp_field_data(0, n)
        return (
            sp.BackwardElimination(
                sp.GPFieldLocalizer(grid_resolution=15), random_state=0
            ),
            Z,
            S,
            "predict",
        )

    def group_lasso(n):
        X, Y = make_feature_positions(0, n, n_features=24)
        return sp.GroupLassoLocalizer(random_state=0), X, Y, "predict"

    def kalman(n):
        X, y = make_noisy_track(0, n)
        return sp.KalmanSmoother(random_state=0), X, y, "predict"

    def kalman_given(n):
        X, y = make_noisy_track(0, n)
        model = sp.KalmanSmoother(
            process_noise=(0.05, 0.02), observation_noise=0.3, random_state=0
        )
        return model, X, y, "predict"

    def dgpis(n):
        X, y = make_growing_sphere(0, n_per_scan=n)
        return sp.DGPISRegressor(random_state=0), X, y, "predict"

    def pcm(n_inputs):
        order = {3: 8, 5: 5, 7: 4}[n_inputs]
        model = sp.PCMSurrogate([stats.uniform(-1, 2)] * n_inputs, order=order)
        X = model.collocation_points()
        s = np.linspace(0.0, 1.0, 221)
        Y = 1 + X[:, :1] * s + 0.3 * X[:, 1:2] * X[:, -1:] ** 2 * s**2
        return model, X, Y, "predict"

    def dbn(n):
        X, y = make_curve_windows(0, n, n_sites=20)
        return sp.DBNRegressor(random_state=0, n_jobs=1), X, y, "predict"

    def mdc(n):
        X, y = make_curve_windows(0, n, n_sites=20)
        return sp.MDCForecaster(), X, y, "predict"

    def mdc_ridge(n):
        X, y = make_curve_windows(0, n, n_sites=20)
        return sp.MDCForecaster(shape_estimator=Ridge(alpha=1e-3)), X, y, "predict"

    def mixed(n_groups):
        X, y = make_growth_data(0, n_groups=n_groups, n_obs=5)
        return sp.MixedEffectsGrowth(), X, y, "predict"

    return {
        "WhiteningSVD": ("defaults; n x 50", [1_000, 10_000, 100_000], whitening),
        "PanoramaFeatures": (
            "test settings, 12 x 48 images",
            [100, 1_000, 5_000],
            panorama,
        ),
        "GPFieldLocalizer": (
            "defaults; 4 features, 2-D positions",
            [100, 300, 1_000],
            gp_field,
        ),
        "BackwardElimination": (
            "GPFieldLocalizer(grid_resolution=15)",
            [60, 150],
            backward,
        ),
        "GroupLassoLocalizer": (
            "defaults; 24 features",
            [1_000, 10_000, 100_000],
            group_lasso,
        ),
        "KalmanSmoother": ("defaults (noises estimated)", [300, 1_000], kalman),
        "KalmanSmoother (noise given)": (
            "process_noise=(0.05, 0.02), observation_noise=0.3",
            [1_000, 10_000, 100_000],
            kalman_given,
        ),
        "DGPISRegressor": ("defaults; 3 scans x n points", [40, 200, 1_000], dgpis),
        "PCMSurrogate": (
            "collocation; n inputs (order 8 / 5 / 4), 221 outputs",
            [3, 5, 7],
            pcm,
        ),
        "DBNRegressor": ("defaults; 60 -> 20 outputs", [100, 300], dbn),
        "MDCForecaster": ("defaults; 60 -> 20 outputs", [100, 300], mdc),
        "MDCForecaster (Ridge shape)": (
            "shape_estimator=Ridge(1e-3); 60 -> 20 outputs",
            [1_000, 10_000],
            mdc_ridge,
        ),
        "MixedEffectsGrowth": ("defaults; n groups x 5 scans", [12, 100, 1_000], mixed),
    }


def run_one(name, size):
    """Child process: build, fit and predict one case; print a JSON line.

    Times come from an untraced pass: tracemalloc hooks every Python allocation
    and slows Python-level loops (the EKF's row loop) by up to 100x. The traced
    peak comes from a second pass on a fresh clone, run only when the first took
    under ``TRACE_LIMIT_S`` and given that long itself (so the table stays within
    its time budget).
    """
    import resource
    import tracemalloc
    import warnings

    import numpy as np
    from sklearn.base import clone

    warnings.simplefilter("ignore")
    _, _, build = _cases()[name]
    estimator, X, y, method = build(size)
    fresh = clone(estimator)

    def fit_predict(model):
        start = time.perf_counter()
        model.fit(X) if y is None else model.fit(X, y)
        t_fit = time.perf_counter() - start
        start = time.perf_counter()
        out = np.asarray(getattr(model, method)(X))
        return t_fit, time.perf_counter() - start, out

    t_fit, t_predict, out = fit_predict(estimator)
    traced = None
    if t_fit + t_predict < TRACE_LIMIT_S:
        # the traced pass gets its own budget (SIGALRM interrupts Python-level loops)
        def give_up(signum, frame):
            raise TimeoutError

        signal.signal(signal.SIGALRM, give_up)
        signal.setitimer(signal.ITIMER_REAL, TRACE_LIMIT_S)
        tracemalloc.start()
        try:
            fit_predict(fresh)
            traced = tracemalloc.get_traced_memory()[1]
        except TimeoutError:
            traced = None
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(
        json.dumps(
            {
                "fit": t_fit,
                "predict": t_predict,
                "traced": traced,
                "rss": rss,
                "rows": int(X.shape[0]),
                "finite": bool(np.all(np.isfinite(out))),
            }
        )
    )


def main():
    quick = "--quick" in sys.argv
    out_path = None
    if "--out" in sys.argv:
        out_path = sys.argv[sys.argv.index("--out") + 1]
    cases = _cases()
    if "--only" in sys.argv:
        keep = sys.argv[sys.argv.index("--only") + 1].split(",")
        cases = {name: case for name, case in cases.items() if name in keep}
    started = datetime.datetime.now(datetime.timezone.utc)
    load_start = os.getloadavg()[0]
    rows = []
    for name, (settings, sizes, _) in cases.items():
        for size in sizes[:1] if quick else sizes:
            t0 = time.perf_counter()
            try:
                proc = subprocess.run(
                    [sys.executable, __file__, "--one", name, str(size)],
                    capture_output=True,
                    text=True,
                    timeout=LIMIT_S,
                )
                if proc.returncode != 0:
                    tail = (proc.stderr.strip().splitlines() or ["?"])[-1][:120]
                    result = {"error": tail}
                else:
                    result = json.loads(proc.stdout.strip().splitlines()[-1])
            except subprocess.TimeoutExpired:
                result = {"error": f"> {LIMIT_S} s (killed)"}
            result["wall"] = time.perf_counter() - t0
            rows.append((name, settings, size, result))
            _print_row(rows[-1])
    load_end = os.getloadavg()[0]
    if out_path:
        _write(out_path, rows, started, load_start, load_end, quick)


def _fmt_row(row):
    name, settings, size, r = row
    if "error" in r:
        return f"| {name} | {settings} | {size:,} | {r['error']} | | | |"
    return (
        f"| {name} | {settings} | {size:,} ({r['rows']:,} rows) | {r['fit']:.2f} s | "
        f"{r['predict']:.2f} s | {_traced(r)} | {r['rss'] / 2**30:.2f} GiB |"
    )


def _traced(result):
    if result.get("traced") is None:
        return f"not traced (> {TRACE_LIMIT_S} s under tracing)"
    return f"{result['traced'] / 2**20:.0f} MiB"


def _print_row(row):
    print(_fmt_row(row), flush=True)


def _write(path, rows, started, load_start, load_end, quick):
    lines = [
        "## Stress and scale table (`benchmarks/bench_stress.py`)",
        "",
        f"Command: `python benchmarks/bench_stress.py{' --quick' if quick else ''} --out {path}`; "
        f"{started:%Y-%m-%d %H:%M} UTC; machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"load average {load_start:.1f} at the start and {load_end:.1f} at the end. Each case "
        f"runs in a fresh process with a {LIMIT_S} s limit; fit and predict are timed "
        "without tracing. *traced*: peak of tracemalloc (numpy buffers, not torch's "
        f"allocator) during a second fit + predict, given {TRACE_LIMIT_S} s (tracing slows "
        "Python-level loops up to 100x); *RSS*: peak resident set size of the process, "
        "imports included.",
        "",
        "| estimator | settings | size | fit | predict | traced peak | RSS peak |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [_fmt_row(row) for row in rows]
    lines.append("")
    with open(path, "w") as fh:
        fh.write("\n".join(lines))


if __name__ == "__main__":
    if "--one" in sys.argv:
        i = sys.argv.index("--one")
        run_one(sys.argv[i + 1], int(sys.argv[i + 2]))
    else:
        main()
