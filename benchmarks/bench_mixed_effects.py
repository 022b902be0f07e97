"""MixedEffectsGrowth against statsmodels MixedLM: fit time on dietox, ratio.

Also times a curve of many sites (the seed applies the model per centerline
site): our one vectorised fit against a loop of MixedLM fits.

Run: python benchmarks/bench_mixed_effects.py
"""

import os
import platform
import time
import warnings

import numpy as np
import pandas as pd
import statsmodels
import statsmodels.formula.api as smf
from _timing import best_of

from sklearn_predmodels import MixedEffectsGrowth


def statsmodels_fit(frame, formula, re_formula, reml):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = smf.mixedlm(formula, frame, groups=frame["Pig"], re_formula=re_formula)
        return model.fit(reml=reml)


def main():
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
        f" load {os.getloadavg()[0]:.2f}"
    )
    path = os.path.join(
        os.path.dirname(statsmodels.__file__), "regression/tests/results/dietox.csv"
    )
    frame = pd.read_csv(path)
    X = frame[["Pig", "Time"]].to_numpy(float)
    y = frame["Weight"].to_numpy(float)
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
            "ML, seed t+t^2 effects",
            dict(random_effects="slope+quadratic"),
            "Weight ~ Time + I(Time**2)",
            "0 + Time + I(Time**2)",
        ),
    ]
    print(f"dietox: {len(y)} rows, {len(np.unique(X[:, 0]))} pigs")
    print(
        f"{'model':<26} {'ours [ms]':>10} {'MixedLM [ms]':>13} {'ratio':>7} {'|d logL|':>9}"
    )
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
        print(
            f"{name:<26} {1e3 * ours:10.1f} {1e3 * anchor:13.1f} {anchor / ours:7.1f} "
            f"{abs(llf_ours - llf_ref):9.1e}"
        )

    # many sites: one vectorised fit against a MixedLM loop
    rng = np.random.default_rng(0)
    n_sites = 221
    Y = y[:, None] * rng.uniform(0.5, 1.5, n_sites) + rng.normal(size=(len(y), n_sites))
    n_loop = 20
    ours, _ = best_of(lambda: MixedEffectsGrowth().fit(X, Y), repeat=3)
    start = time.perf_counter()
    for j in range(n_loop):
        site = frame.assign(Weight=Y[:, j])
        statsmodels_fit(site, "Weight ~ Time + I(Time**2)", "~Time", False)
    per_site = (time.perf_counter() - start) / n_loop
    print(
        f"{n_sites} sites: ours one fit {ours:.2f} s; MixedLM {per_site * 1e3:.0f} ms/site "
        f"x {n_sites} = {per_site * n_sites:.1f} s (timed on {n_loop} sites); ratio "
        f"{per_site * n_sites / ours:.1f}"
    )


if __name__ == "__main__":
    main()
