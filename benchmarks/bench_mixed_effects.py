"""MixedEffectsGrowth against statsmodels MixedLM: fit time on dietox, ratio.

Also times a curve of many sites (the dissertation applies the model per
centerline site): our one vectorised fit against a loop of MixedLM fits; and
NextScanMixedEffects on the whole Chichester trial against MixedLM fitted to the
same consecutive-pair design.

Run: python benchmarks/bench_mixed_effects.py [--write]
"""

import os
import time
import warnings

import numpy as np
import pandas as pd
import statsmodels
import statsmodels.formula.api as smf
from _timing import Report, best_of

from sklearn_predmodels.linear_model import MixedEffectsGrowth, NextScanMixedEffects


def statsmodels_fit(frame, formula, re_formula, reml):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = smf.mixedlm(formula, frame, groups=frame["Pig"], re_formula=re_formula)
        return model.fit(reml=reml)


def dietox_rows(frame, X, y):
    """Rows of the table for the dietox fits: ours against MixedLM."""
    cases = [
        (
            "ML, int+slope, quad",
            dict(reml=False),
            "Weight ~ Time + I(Time**2)",
            "~Time",
        ),
        (
            "REML, int+slope, quad",
            dict(reml=True),
            "Weight ~ Time + I(Time**2)",
            "~Time",
        ),
        (
            "REML, intercept, linear",
            dict(reml=True, degree=1, random_effects="intercept"),
            "Weight ~ Time",
            None,
        ),
        (
            "ML, dissertation's t+t^2 effects",
            dict(random_effects="slope+quadratic"),
            "Weight ~ Time + I(Time**2)",
            "0 + Time + I(Time**2)",
        ),
    ]
    rows = []
    for name, params, formula, re_formula in cases:
        ours, _ = best_of(lambda p=params: MixedEffectsGrowth(**p).fit(X, y), repeat=5)
        anchor, _ = best_of(
            lambda f=formula, r=re_formula, p=params: statsmodels_fit(
                frame, f, r, p.get("reml", False)
            ),
            repeat=3,
        )
        llf_ours = MixedEffectsGrowth(**params).fit(X, y).log_likelihood_
        llf_ref = statsmodels_fit(
            frame, formula, re_formula, params.get("reml", False)
        ).llf
        rows.append(
            [
                name,
                f"{1e3 * ours:.1f}",
                f"{1e3 * anchor:.1f}",
                f"{anchor / ours:.1f}",
                f"{abs(llf_ours - llf_ref):.1e}",
            ]
        )
    return rows


def many_sites_row(frame, X, y):
    """One vectorised fit of 221 sites against a loop of MixedLM fits."""
    rng = np.random.default_rng(0)
    n_sites = 221
    Y = y[:, None] * rng.uniform(0.5, 1.5, n_sites) + rng.normal(size=(len(y), n_sites))
    n_loop = 10
    ours, _ = best_of(lambda: MixedEffectsGrowth().fit(X, Y), repeat=3)
    start = time.perf_counter()
    for j in range(n_loop):
        site = frame.assign(Weight=Y[:, j])
        statsmodels_fit(site, "Weight ~ Time + I(Time**2)", "~Time", False)
    per_site = (time.perf_counter() - start) / n_loop
    return [
        f"{n_sites} curve sites, ML, int+slope, quad",
        f"{1e3 * ours:.0f} (one vectorised fit)",
        f"{1e3 * per_site * n_sites:.0f} ({1e3 * per_site:.0f} per site, "
        f"timed on {n_loop})",
        f"{per_site * n_sites / ours:.0f}",
        "",
    ]


def main():
    report = Report("mixed_effects", "MixedEffectsGrowth vs statsmodels `MixedLM`")
    path = os.path.join(
        os.path.dirname(statsmodels.__file__), "regression/tests/results/dietox.csv"
    )
    frame = pd.read_csv(path)
    X = frame[["Pig", "Time"]].to_numpy(float)
    y = frame["Weight"].to_numpy(float)
    report.text(
        f"Fit time on statsmodels' dietox data ({len(y)} rows, "
        f"{len(np.unique(X[:, 0]))} pigs); best of 5 (ours) and of 3 (MixedLM) fits; "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')} (on a loaded "
        "machine, BLAS threads contending for the cores slow our many small "
        "per-group solves far more than MixedLM; run with OMP_NUM_THREADS=1 there)."
    )
    rows = dietox_rows(frame, X, y)
    rows.append(many_sites_row(frame, X, y))
    rows.append(chichester_next_scan())
    report.table(
        ["model", "ours [ms]", "MixedLM [ms]", "MixedLM / ours", "abs. diff. log L"],
        rows,
    )
    report.text(
        "The profiled deviance needs only per-group moment sums, computed once, and has "
        "an analytic gradient; the sites are optimised together in one L-BFGS-B "
        "problem. NextScanMixedEffects (Chichester whole trial, artificial first "
        "rows removed) is compared with MixedLM fitted to the same consecutive-pair "
        "design (`inc ~ x + dt + dt:x + dt:I(x**2) + delta`, random slope on `dt`); "
        "its random-slope variance is on the boundary (ML estimate 0), where "
        "MixedLM's default L-BFGS returns an infinite log-likelihood, so it runs "
        "Nelder-Mead then L-BFGS."
    )
    report.finish()


def chichester_next_scan():
    """NextScanMixedEffects on the whole trial against MixedLM on the pair design."""
    from pathlib import Path

    from sklearn_predmodels.datasets import load_aneurysm_screening

    folder = (
        Path(__file__).resolve().parents[2] / "shared" / "data" / "aaa" / "msm_aneur"
    )
    if not folder.is_dir():
        return ["NextScanMixedEffects: Chichester data not found", "", "", "", ""]
    full = load_aneurysm_screening(folder).full
    keep = ~full.artificial
    X = np.column_stack([full.patient[keep], full.age[keep]]).astype(float)
    y = full.target[keep]
    ours, model = best_of(lambda: NextScanMixedEffects().fit(X, y), repeat=5)
    frame = pd.DataFrame({"g": X[:, 0], "t": X[:, 1], "y": y})
    frame["last"] = frame.groupby("g")["y"].shift(1)
    frame["prev"] = frame.groupby("g")["y"].shift(2)
    frame["dt"] = frame["t"] - frame.groupby("g")["t"].shift(1)
    pairs = frame.dropna(subset=["last"]).copy()
    pairs["x"] = pairs["last"] - pairs["last"].mean()
    pairs["delta"] = (pairs["prev"] - pairs["last"]).fillna(0.0)
    pairs["inc"] = pairs["y"] - pairs["last"]

    def anchor_fit():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return smf.mixedlm(
                "inc ~ x + dt + dt:x + dt:I(x**2) + delta",
                pairs,
                groups=pairs["g"],
                re_formula="0 + dt",
            ).fit(reml=False, method=["nm", "lbfgs"], maxiter=5000)

    anchor, ref = best_of(anchor_fit, repeat=3)
    return [
        f"NextScanMixedEffects, Chichester ({len(pairs)} pairs, "
        f"{pairs['g'].nunique()} men)",
        f"{1e3 * ours:.1f}",
        f"{1e3 * anchor:.1f}",
        f"{anchor / ours:.1f}",
        f"{abs(model.log_likelihood_ - ref.llf):.1e}",
    ]


if __name__ == "__main__":
    main()
