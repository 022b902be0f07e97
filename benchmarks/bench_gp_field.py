"""GPFieldLocalizer fit against a loop of sklearn GaussianProcessRegressor fits.

Fits 128 independent GPs (SE-ARD + white noise) on 200 positions, ours in lockstep
(projected Newton, exact Hessian) and sklearn's one per feature (L-BFGS-B) with the
same kernel, bounds and starting point; prints both times, the ratio and the total
log marginal likelihoods. Then a family of random smooth fields (length scales 0.5-6
over a 10 x 10 area, noise 0.05-0.5, 24-128 features, 150-400 positions, several seeds):
the default fit's total and per-feature log marginal likelihood against the sklearn loop's.
Then 2,000 positions x 128 features (hyperparameters on a space-filling subset) with the
subset optimum's likelihood on all positions against sklearn's full-data optimum for 4
features, and localizing 500 queries on a 100 x 100 grid.

Run: python benchmarks/bench_gp_field.py [--quick] [--write] [--part fit,family,large,localization]
"""

import sys
import time
import warnings

import numpy as np
from _timing import Report
from sklearn.exceptions import ConvergenceWarning
from threadpoolctl import threadpool_limits

from sklearn_predmodels import GPFieldLocalizer
from sklearn_predmodels.utils._test_common._localization_gp import (  # noqa: F401
    sklearn_gp_loop,
    smooth_fields,
)


def sklearn_loop(Z, S):
    """One sklearn GPR per feature, the GPFieldLocalizer's bounds and start.

    BLAS runs single-threaded, as in GPFieldLocalizer's fit. With its default
    BLAS threads on the shared 2 cores of the benchmark machine sklearn's loop
    was 10x slower (254 s against 24 s for 128 GPs x 200 positions at load
    6-7.5), which would flatter the ratio.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return sklearn_gp_loop(Z, S)


def fit_128(report, n, m):
    """The headline: m GPs on n positions, ours (1 and 2 threads) and the sklearn loop."""
    Z, S = smooth_fields(n, m)
    start = time.perf_counter()
    ours = GPFieldLocalizer(grid_resolution=2).fit(Z, S)
    t_ours = time.perf_counter() - start
    start = time.perf_counter()
    ours_2 = GPFieldLocalizer(grid_resolution=2, n_jobs=2).fit(Z, S)
    t_ours_2 = time.perf_counter() - start
    same = np.allclose(ours_2.hyperparameters_, ours.hyperparameters_, atol=1e-12)
    start = time.perf_counter()
    single = GPFieldLocalizer(grid_resolution=2, n_screened_starts=0).fit(Z, S)
    t_single = time.perf_counter() - start
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        start = time.perf_counter()
        lml_sk = sklearn_loop(Z, S)
        t_sk = time.perf_counter() - start
    lml = ours.log_marginal_likelihood_
    report.table(
        ["fit", "time [s]", "total LML", "sklearn / ours"],
        [
            [
                f"ours, {m} GPs x {n} positions",
                f"{t_ours:.2f}",
                f"{lml.sum():.3f}",
                f"**{t_sk / t_ours:.2f}x**",
            ],
            [
                "ours, `n_jobs=2`",
                f"{t_ours_2:.2f}",
                f"same optimum: {same}",
                f"{t_sk / t_ours_2:.2f}x",
            ],
            [
                "ours, default start only (`n_screened_starts=0`)",
                f"{t_single:.2f}",
                f"{single.log_marginal_likelihood_.sum():.3f}",
                f"{t_sk / t_single:.2f}x",
            ],
            [
                "sklearn `GaussianProcessRegressor` loop (BLAS single-threaded)",
                f"{t_sk:.2f}",
                f"{lml_sk.sum():.3f}",
                "1",
            ],
        ],
    )
    report.text(
        f"Per feature, ours is higher by more than 1e-6 on "
        f"{int(np.sum(lml > lml_sk + 1e-6))} and lower on "
        f"{int(np.sum(lml < lml_sk - 1e-6))} of {m} (different local optima)."
    )
    return Z, S


def field_family(report, quick):
    """Random smooth fields over several seeds: default fit vs the sklearn loop."""
    cases = (
        [(150, 24, 0), (200, 48, 1)]
        if quick
        else [(150, 24, 0), (150, 24, 1), (200, 64, 2), (300, 96, 3), (400, 128, 4)]
    )
    rows, all_met = [], True
    for n, m, seed in cases:
        Z, S = smooth_fields(n, m, random_state=100 + seed, scales=(0.5, 6))
        start = time.perf_counter()
        ours = GPFieldLocalizer(grid_resolution=2).fit(Z, S)
        t_ours = time.perf_counter() - start
        single = GPFieldLocalizer(grid_resolution=2, n_screened_starts=0).fit(Z, S)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            start = time.perf_counter()
            lml_sk = sklearn_loop(Z, S)
            t_sk = time.perf_counter() - start
        lml = ours.log_marginal_likelihood_
        rel = (lml_sk - lml) / np.abs(lml_sk)
        rel_single = (lml_sk - single.log_marginal_likelihood_) / np.abs(lml_sk)
        met = lml.sum() >= lml_sk.sum() and rel.max() <= 1e-3 and t_sk / t_ours >= 3
        all_met &= bool(met)
        rows.append(
            [
                f"{n} x {m} (seed {seed})",
                f"{lml.sum():.2f}",
                f"{lml_sk.sum():.2f}",
                str(int(np.sum(rel > 1e-3))),
                f"{rel.max():.1e}",
                f"{rel_single.max():.1e}",
                f"{t_ours:.2f} / {t_sk:.2f}",
                f"{t_sk / t_ours:.1f}x",
                "**pass**" if met else "**FAIL**",
            ]
        )
    report.table(
        [
            "positions x features",
            "total LML ours",
            "total LML sklearn",
            "features worse by > 1e-3 rel.",
            "worst relative shortfall",
            "same, default start only",
            "time ours / sklearn [s]",
            "speed-up",
            "target",
        ],
        rows,
    )
    report.text(
        "Fields: random Fourier features with length scales 0.5-6 over a 10 x 10 area, "
        "noise SD 0.05-0.5. Ours: the default fit (the default start, then the best "
        "screened start where it is away from the default start's optimum, "
        "`n_screened_starts=1`); 'default start only' is `n_screened_starts=0`, "
        "sklearn's start; both with BLAS single-threaded. Target: total LML >= the sklearn loop's "
        "on every seed, no feature worse by more than 1e-3 relative, >= 3x faster: "
        + ("**met on every case**." if all_met else "**not met on every case**.")
    )
    report.text(
        "The sklearn loop runs with BLAS limited to one thread, as ours does: with "
        "its default BLAS threads on 2 shared cores under load the loop's time is "
        "dominated by spinning threads (the 128 x 200 loop once took 254 s instead "
        "of 19-24 s), which would flatter the ratio. Per Newton iteration ours "
        "costs one Cholesky factorisation, one inverse (a blocked triangular "
        "inverse in `trmm` and `lauum`, about 60% of LAPACK `potri`'s time at "
        "n = 300) and, only where the next step uses it, the Hessian's "
        "`d` products `R^-1 (K o D_l)` (skipped at rejected trial points and "
        "where a problem stops: 19% of the Hessians on 300 x 96)."
    )


def large(report, quick):
    """Many positions: the default fit (hyperparameters on a subset) against the
    exact optimum on all positions (sklearn, a few features)."""
    n, m, n_check = (1200, 8, 1) if quick else (2000, 128, 4)
    Z, S = smooth_fields(n, m, random_state=7)
    start = time.perf_counter()
    ours = GPFieldLocalizer(grid_resolution=2, random_state=0).fit(Z, S)
    t = time.perf_counter() - start
    k = ours.optimization_samples_.size
    report.text(
        f'Fit {m} GPs on {n} positions (default `subsample="auto"`: '
        f"hyperparameters on a space-filling subset of {k} positions, then one "
        f"factorisation per feature on all {n}): **{t:.1f} s** (target < 60 s at "
        "2,000 x 128: " + ("**met**" if t < 60 else "**not met**") + ")."
    )
    # the cost of the subset: LML on all positions at the subset optimum
    # against the exact full-data optimum (sklearn, same kernel, bounds, start)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        start = time.perf_counter()
        lml_sk = sklearn_loop(Z[:, :n_check], S)
        t_sk = time.perf_counter() - start
    lml = ours.log_marginal_likelihood_[:n_check]
    report.table(
        [
            "feature",
            f"LML on all {n}, ours (subset optimum)",
            f"LML on all {n}, sklearn (full optimum)",
            "ours - sklearn",
            "relative",
        ],
        [
            [
                str(j),
                f"{lml[j]:.3f}",
                f"{lml_sk[j]:.3f}",
                f"{lml[j] - lml_sk[j]:.3f}",
                f"{(lml[j] - lml_sk[j]) / abs(lml_sk[j]):.1e}",
            ]
            for j in range(n_check)
        ],
    )
    report.text(
        f"sklearn fits of {n_check} features on all {n} positions: {t_sk:.1f} s. "
        "A negative difference is the likelihood the subset optimum gives up."
    )


def localization(report, Z, S, quick):
    n = len(Z)
    res = 30 if quick else 100
    start = time.perf_counter()
    model = GPFieldLocalizer(grid_resolution=res).fit(Z, S)
    t_fit = time.perf_counter() - start
    Zq = Z[np.random.default_rng(1).integers(0, n, 500)]
    model.predict(Zq)  # warm-up
    times = []
    for _ in range(5):
        start = time.perf_counter()
        model.predict(Zq)
        times.append(time.perf_counter() - start)
    model.set_params(refine=True)
    start = time.perf_counter()
    model.predict(Zq[:100])
    t_refine = time.perf_counter() - start
    report.table(
        ["task", "time [s]", "target"],
        [
            [f"fit + mean/variance maps on a {res} x {res} grid", f"{t_fit:.2f}", "-"],
            ["localize 500 queries", f"{min(times):.3f}", "< 0.5 s"],
            ["localize 100 queries with `refine=True`", f"{t_refine:.2f}", "-"],
        ],
    )


def main():
    quick = "--quick" in sys.argv
    report = Report("gp_field", "GPFieldLocalizer against a loop of sklearn GP fits")
    parts = {"fit", "family", "large", "localization"}
    if "--part" in sys.argv:
        parts = set(sys.argv[sys.argv.index("--part") + 1].split(","))
    n, m = (100, 16) if quick else (200, 128)
    if "fit" in parts:
        Z, S = fit_128(report, n, m)
    else:
        Z, S = smooth_fields(n, m)
    if "family" in parts:
        field_family(report, quick)
    if "large" in parts:
        large(report, quick)
    else:
        report.text(
            "2,000 positions x 128 features: not run (`--part` without `large`)."
        )
    if "localization" in parts:
        localization(report, Z, S, quick)
    report.finish()


if __name__ == "__main__":
    main()
