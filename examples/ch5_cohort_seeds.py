"""The chapter-5 forecaster on ten cohorts: every seed, not a selection.
=====================================================================

The chapter's evaluation (``examples/ch5_dbn_forecasting.py``) forecasts six
simulated patients' last maximum diameter curves. One cohort is six patients: a
win there can be luck. This script repeats the whole evaluation on the cohorts
drawn with the seeds fixed up front, 100 to 109 (each seed draws the patients'
measurement noise and the surrogate training windows), with the chapter's quick
protocol (PCM order 4, 5,000 surrogate windows, a 256-128 DBN blended with a
ridge; ``sklearn_predmodels._demo._ch5_dbn.evaluate_cohort``), and reports, per
seed and over the ten:

- the mean RMSE over the six patients of the forecaster (the two-stage fit: the
  8 patient windows without a last scan go to the warm fit), its first stage
  alone, and the simplest baselines: the last curve, the per-site
  linear extrapolation ``f_t + d_f (f_t - f_{t-1}) / d_t``, a pooled ridge on
  ``[f_t, d_f, f_t d_f]`` fitted on the surrogate and patient windows, and the
  mixed-effects growth model per site (the dissertation's random slope +
  quadratic, and a random intercept + slope);
- the patients on which the forecaster wins against each;
- the 90% interval's coverage of the patients' last-scan sites and of 500
  simulated windows that no fit has seen;
- Brier scores for "the next maximum exceeds the threshold" at each cohort's
  median next maximum and at 4.5 cm, for the forecaster's probability
  (``predict_exceedance``), the hard rule "predicted maximum > threshold" and
  the rule "last maximum > threshold".

Run with ``SKLEARN_PREDMODELS_QUICK=1`` for a small, fast version (two seeds, a
32-unit network on 1,000 windows): it checks that the script runs, its numbers
are not the chapter's.
"""

import os
import time
import warnings

import numpy as np

from sklearn_predmodels._demo._ch5_dbn import evaluate_cohort, quick_dbn
from sklearn_predmodels.neural_network import DBNRegressor

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
SEEDS = [100, 101] if QUICK else list(range(100, 110))
METHODS = [
    "forecaster",
    "first stage",
    "last curve",
    "linear extrapolation",
    "interaction ridge",
    "mixed effects",
    "ME + intercept",
]
SHORT = ["ours", "stage1", "last", "lin.ex", "i.ridge", "ME", "ME+int"]


def shape_network():
    if not QUICK:
        return quick_dbn()
    return DBNRegressor(
        (32,),
        max_iter=15,
        batch_size=32,
        learning_rate_init=3e-3,
        warm_start=True,
        random_state=0,
        n_jobs=1,
    )


def main():
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    settings = dict(n_artificial=1_000, order=3) if QUICK else {}
    results = {}
    start = time.perf_counter()
    print(f"{'seed':>4} " + " ".join(f"{s:>7}" for s in SHORT) + "  cov.pat cov.sim")
    for seed in SEEDS:
        res = evaluate_cohort(seed, shape=shape_network(), **settings)
        results[seed] = res
        means = [res["rmse"][m].mean() for m in METHODS]
        print(
            f"{seed:>4} "
            + " ".join(f"{v:>7.3f}" for v in means)
            + f"  {res['coverage']:>7.2f} {res['coverage_simulated']:>7.2f}",
            flush=True,
        )
    table = {
        m: np.array([results[s]["rmse"][m].mean() for s in SEEDS]) for m in METHODS
    }
    print(f"{'mean':>4} " + " ".join(f"{table[m].mean():>7.3f}" for m in METHODS))
    print(f"{'max':>4} " + " ".join(f"{table[m].max():>7.3f}" for m in METHODS))

    print(f"\nThe forecaster against each method over {len(SEEDS)} cohort seeds:")
    ours = table["forecaster"]
    for m in METHODS[1:]:
        seeds_won = int(np.sum(ours < table[m]))
        patients = sum(
            int(np.sum(results[s]["rmse"]["forecaster"] < results[s]["rmse"][m]))
            for s in SEEDS
        )
        print(
            f"  {m:<21} lower mean RMSE on {seeds_won}/{len(SEEDS)} seeds, "
            f"lower RMSE for {patients}/{6 * len(SEEDS)} patients"
        )
    cov = np.array([results[s]["coverage"] for s in SEEDS])
    cov_sim = np.array([results[s]["coverage_simulated"] for s in SEEDS])
    print(
        f"90% interval coverage: patients' sites {cov.min():.2f}-{cov.max():.2f} "
        f"(mean {cov.mean():.2f}), never-fitted simulated windows' sites "
        f"{cov_sim.min():.2f}-{cov_sim.max():.2f}; within 0.85-0.95 on "
        f"{int(np.sum((cov >= 0.85) & (cov <= 0.95)))}/{len(SEEDS)} seeds (patients) "
        f"and {int(np.sum((cov_sim >= 0.85) & (cov_sim <= 0.95)))}/{len(SEEDS)} "
        "(simulated)."
    )

    print("\nExceedance of the next maximum, Brier score over all patients:")
    for index, label in ((0, "each cohort's median next maximum"), (1, "4.5 cm")):
        scores = {}
        for s in SEEDS:
            exceed = results[s]["exceedance"]
            threshold = list(exceed)[index]
            for rule, values in exceed[threshold].items():
                scores.setdefault(rule, []).append(values)
        pooled = {k: float(np.mean(np.concatenate(v))) for k, v in scores.items()}
        n_events = int(round(pooled["events"] * 6 * len(SEEDS)))
        verdict = (
            "the probability beats the hard rule"
            if pooled["probability"] < pooled["hard"]
            else "the probability does not beat the hard rule"
        )
        print(
            f"  at {label}: {n_events}/{6 * len(SEEDS)} patients exceed it; "
            f"probability {pooled['probability']:.3f}, hard rule "
            f"{pooled['hard']:.3f}, last maximum {pooled['last']:.3f}: {verdict}"
            + (" (no events: nothing to score)" if n_events == 0 else "")
        )
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
