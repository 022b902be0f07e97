"""Forecasting maximum diameter curves with a deep belief network (chapter 5).
===========================================================================

Reproduces, on a simulated six-patient cohort, the experiment of section 5.5 of
the dissertation:

1. a growth-and-remodeling simulator (``simulate_mdc_growth``) run at the
   collocation points of a probabilistic collocation surrogate (``PCMSurrogate``,
   Algorithm 3) on a time grid, which then generates artificial curves (51,200
   training windows ``[f_{t-2}, f_{t-1}, f_t, intervals] -> f_{t+1}`` in full mode,
   5,000 in quick mode; section 5.2), augmented by translation and second-peak
   merging (section 5.3.4) and read off on irregular scan schedules drawn like the
   Chichester screening trial's (``make_scan_schedules``), with measurement noise;
2. six "patients" with the scan times of the dissertation's Table 5.1,
   patient-specific damage parameters (two with a second enlargement, like its
   P2 and P5) and measurement noise; each patient's last scan is forecast from
   the three before;
3. the Fig. 5.2 pipeline (``MDCForecaster``: a DBN shape model and a scale model
   that knows the scan intervals, both given the intervals), pre-trained and
   fine-tuned on the artificial windows. The forecaster (``shape_blend="ridge"``)
   blends the DBN with a ridge shape model; the 8 patient windows that do not
   contain a last scan go to the warm fit, which keeps the first stage unless
   they are evidence against it (a shrunk growth-rate correction, a re-selected
   blend only on a clear held-out win). The dissertation's design
   (``shape_blend=None``) fine-tunes the DBN on those 8 windows instead;
4. Table 5.2 (number of layers), Table 5.3 (nodes per layer), Fig. 5.5 (epochs of
   real fine-tuning), all for the dissertation's design, and Table 5.4
   (per-patient RMSE and normalised error of the forecaster with a DBN, with
   dropout, without pre-training, the dissertation's fine-tuned DBN, the
   mixed-effects growth model with the dissertation's random effects and with a
   random intercept, the per-site linear extrapolation, a pooled ridge on
   ``[f_t, gap, f_t gap]`` and persistence), plus the 90% predictive-interval
   coverage.

The normalised error is the RMSE divided by the RMSE of the persistence forecast
(the last observed curve), so values below 1 beat "no growth"; the dissertation
does not define its normalisation. ``examples/ch5_cohort_seeds.py`` repeats the
evaluation on ten cohorts.

Run with ``SKLEARN_PREDMODELS_QUICK=1`` for a small, fast version.
"""

import os
import time
import warnings
from pathlib import Path

import numpy as np
from sklearn.linear_model import Ridge

from sklearn_predmodels._demo._ch5_dbn import (
    N_SITES,
    cohort_windows,
    fine_tune_cv,
    interaction_ridge_forecast,
    linear_extrapolation_forecast,
    make_artificial_windows,
    make_cohort,
    mixed_effects_forecast,
    rmse_rows,
    two_stage_forecaster,
)
from sklearn_predmodels.neural_network import (
    DBNRegressor,
    MDCForecaster,
    gp_scale_estimator,
)

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURE_DIR = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
SEED = 0  # the cohort; examples/ch5_cohort_seeds.py repeats the claims on ten more

# ----------------------------------------------------------------------------
# settings (full: the dissertation's sizes; quick: about a minute of CPU). DBNRegressor
# stops the artificial-data fine-tuning early on 10% held-out windows (its
# early_stopping="auto" above 1,000 rows), so ART_EPOCHS is a cap.
# ----------------------------------------------------------------------------
if QUICK:
    PCM_ORDER, N_ARTIFICIAL = 4, 5_000
    BEST = (256, 128)
    LAYER_SWEEP, NODE_SWEEP = [BEST], [BEST]
    ART_EPOCHS, REAL_EPOCHS, LEARNING_RATE = 60, 50, 3e-3
    EPOCH_CHECKPOINTS = [25, 50]
else:
    PCM_ORDER, N_ARTIFICIAL = 8, 51_200  # 512 simulator runs, 51,200 windows
    LAYER_SWEEP = [(100,) * n for n in range(1, 6)]
    NODE_SWEEP = [(900, 36), (400, 100), (100, 100), (100, 400), (36, 900)]
    BEST = (400, 100)
    ART_EPOCHS, REAL_EPOCHS, LEARNING_RATE = 100, 500, 3e-3
    EPOCH_CHECKPOINTS = [1, 10, 50, 100, 200, 300, 400, 500, 600, 700, 800, 900]


def run_dbn(
    hidden, data, *, dropout=0.0, pretrain=True, checkpoints=None, shape_blend=None
):
    """Train the Fig. 5.2 pipeline in two stages; RMSE at fine-tuning checkpoints.

    ``shape_blend="ridge"``: the forecaster (the real windows select the blend;
    no fine-tuning, so no checkpoints); None: the dissertation's fine-tuned DBN.
    """
    X_art, y_art, X_train, y_train, X_test, y_test = data
    dbn = DBNRegressor(
        hidden,
        pretrain=pretrain,
        dropout=dropout,
        max_iter=ART_EPOCHS,
        batch_size=32,
        learning_rate_init=LEARNING_RATE,
        warm_start=True,
        random_state=SEED,
        n_jobs=1,  # small nets: one torch thread is fastest on a shared CPU
    )
    checkpoints = [REAL_EPOCHS] if shape_blend or not checkpoints else checkpoints
    model, t_stage1, first = two_stage_forecaster(
        dbn,
        (X_art, y_art),
        (X_train, y_train),
        checkpoints[0],
        shape_blend=shape_blend,
        return_first_stage=True,
    )
    pred = model.predict(X_test)
    rows = [(checkpoints[0], 0.0, rmse_rows(pred, y_test), pred)]
    done, t_stage2 = checkpoints[0], 0.0
    for epochs in checkpoints[1:]:
        model.shape_estimator_.set_params(max_iter=epochs - done)
        start = time.perf_counter()
        model.fit(X_train, y_train)  # stage 2 continued: more real fine-tuning
        t_stage2 += time.perf_counter() - start
        done = epochs
        pred = model.predict(X_test)
        rows.append((epochs, t_stage2, rmse_rows(pred, y_test), pred))
    n_weights = sum(p.numel() for p in model.shape_estimator_.net_.module_.parameters())
    return dict(
        model=model, first=first, t_stage1=t_stage1, rows=rows, n_weights=n_weights
    )


def main():
    # the dissertation GP's hyperparameters often sit at a bound with 8 training windows
    warnings.filterwarnings("ignore", module="sklearn.gaussian_process")
    rng = np.random.default_rng(SEED)
    t0 = time.perf_counter()
    cohort, scan_times = make_cohort(rng)
    names = list(cohort)
    X_train, y_train, X_test, y_test, train_groups = cohort_windows(
        cohort, scan_times, return_groups=True
    )
    last_curve = X_test[:, 2 * N_SITES : 3 * N_SITES]
    persistence = rmse_rows(last_curve, y_test)
    start = time.perf_counter()
    X_art, y_art, info = make_artificial_windows(N_ARTIFICIAL, rng, order=PCM_ORDER)
    print(
        f"Cohort: {len(names)} patients, {len(X_train) + len(X_test)} windows "
        f"({len(X_train)} to fine-tune, {len(X_test)} last scans to forecast); "
        f"forecast gaps {np.round(X_test[:, -1], 2).tolist()} years."
    )
    print(
        f"Artificial data: {info['n_runs']} simulator runs in {info['t_sim']:.1f} s, "
        f"PCM made {len(X_art):,} windows ({X_art.shape[1]} -> {y_art.shape[1]}: "
        f"3 x {N_SITES} sites + 3 intervals) in {time.perf_counter() - start:.1f} s; "
        f"scan intervals {info['gap_range'][0]:.2f}-{info['gap_range'][1]:.2f} years."
    )
    data = (X_art, y_art, X_train, y_train, X_test, y_test)

    # ---------------- Table 5.2: number of layers
    results = {}
    print("\nTable 5.2  Effect of the number of hidden layers")
    print(f"{'layers':>6} {'weights':>9} {'time (s)':>9} {'RMSE (cm)':>10}")
    for hidden in LAYER_SWEEP:
        checkpoints = EPOCH_CHECKPOINTS if hidden == BEST else None
        res = results.setdefault(hidden, run_dbn(hidden, data, checkpoints=checkpoints))
        row = next(r for r in res["rows"] if r[0] == REAL_EPOCHS)
        print(
            f"{len(hidden):>6} {res['n_weights']:>9,} {res['t_stage1'] + row[1]:>9.1f} "
            f"{row[2].mean():>10.3f}"
        )

    # ---------------- Table 5.3: nodes per layer
    print("\nTable 5.3  Effect of the nodes of a 2-layer DBN")
    print(f"{'RBM-1':>6} {'RBM-2':>6} {'weights':>9} {'time (s)':>9} {'RMSE (cm)':>10}")
    for hidden in NODE_SWEEP:
        checkpoints = EPOCH_CHECKPOINTS if hidden == BEST else None
        res = results.setdefault(hidden, run_dbn(hidden, data, checkpoints=checkpoints))
        row = next(r for r in res["rows"] if r[0] == REAL_EPOCHS)
        print(
            f"{hidden[0]:>6} {hidden[1]:>6} {res['n_weights']:>9,} "
            f"{res['t_stage1'] + row[1]:>9.1f} {row[2].mean():>10.3f}"
        )
    best_by_nodes = min(
        NODE_SWEEP,
        key=lambda h: next(r for r in results[h]["rows"] if r[0] == REAL_EPOCHS)[
            2
        ].mean(),
    )

    # ---------------- Fig. 5.5: epochs of real fine-tuning
    best = results[BEST]
    print(f"\nFig. 5.5  Epochs of fine-tuning on the real windows ({BEST})")
    print(f"{'epochs':>6} {'time (s)':>9} {'RMSE (cm)':>10}")
    for epochs, t2, rmse, _ in best["rows"]:
        print(f"{epochs:>6} {t2:>9.1f} {rmse.mean():>10.3f}")
    best_epochs = min(best["rows"], key=lambda r: r[2].mean())[0]

    # ---------------- Table 5.4: the forecaster (DBN, DBN+DO, plain NN), the
    # dissertation's fine-tuned DBN, mixed effects
    diss_rmse = next(r[2] for r in best["rows"] if r[0] == REAL_EPOCHS)
    ours = run_dbn(BEST, data, shape_blend="ridge")
    model = ours["model"]
    dbn_rmse = ours["rows"][-1][2]
    do_rmse = run_dbn(BEST, data, dropout=0.1, shape_blend="ridge")["rows"][-1][2]
    nn = run_dbn(BEST, data, pretrain=False, shape_blend="ridge")
    nn_rmse = nn["rows"][-1][2]
    me_pred = mixed_effects_forecast(cohort, "slope+quadratic")
    me_rmse = {
        "diss": rmse_rows(me_pred, y_test),
        "+intercept": rmse_rows(
            mixed_effects_forecast(cohort, "intercept+slope"), y_test
        ),
    }
    # the simplest baselines that use the gap: per-site linear extrapolation, and a
    # pooled ridge on [f_t, gap, f_t * gap] over the surrogate and patient windows
    linex_rmse = rmse_rows(linear_extrapolation_forecast(X_test), y_test)
    ridge_rmse = rmse_rows(
        interaction_ridge_forecast(
            np.vstack([X_art, X_train]), np.vstack([y_art, y_train]), X_test
        ),
        y_test,
    )

    print("\nTable 5.4  RMSE (cm) and normalised error (RMSE / persistence RMSE)")
    print(
        "  DBN, DBN+DO, NN: the forecaster (blend of the network and a ridge, chosen "
        "on the 8 patient windows); diss: the dissertation's design (DBN fine-tuned on them)"
    )
    print("  lin.ex: per-site linear extrapolation; i.ridge: pooled interaction ridge")
    header = [
        "DBN",
        "DBN+DO",
        "NN",
        "diss",
        "ME",
        "ME+int",
        "lin.ex",
        "i.ridge",
        "last",
    ]
    print(
        f"{'':>4} "
        + " ".join(f"{h:>7}" for h in header)
        + "   |  "
        + " ".join(f"{h:>7}" for h in header[:-1])
    )
    cols = [
        dbn_rmse,
        do_rmse,
        nn_rmse,
        diss_rmse,
        me_rmse["diss"],
        me_rmse["+intercept"],
        linex_rmse,
        ridge_rmse,
    ]
    for i, name in enumerate(names):
        values = [c[i] for c in cols] + [persistence[i]]
        normalised = [c[i] / persistence[i] for c in cols]
        print(
            f"{name:>4} "
            + " ".join(f"{v:>7.3f}" for v in values)
            + "   |  "
            + " ".join(f"{v:>7.2f}" for v in normalised)
        )
    means = [c.mean() for c in cols] + [persistence.mean()]
    print(f"{'mean':>4} " + " ".join(f"{v:>7.3f}" for v in means))
    print(
        f"Blend chosen on the 8 patient windows: ridge penalty {model.blend_alpha_:g}, "
        f"DBN weight {model.blend_weight_:g} (without pre-training: "
        f"{nn['model'].blend_weight_:g})."
    )

    mean, sd = model.predict(X_test, return_std=True)
    coverage = np.mean(np.abs(mean - y_test) <= 1.645 * sd)

    # the second stage chosen on the patient windows alone (no last scan)
    cv = fine_tune_cv(ours["first"], X_train, y_train, train_groups)
    print(
        "\nSecond stage, leave-one-patient-out RMSE (cm) over the 8 patient windows: "
        f"blend selected on the other patients {cv['blend']:.3f}; DBN alone "
        + ", ".join(f"{e} epochs {v:.3f}" for e, v in cv.items() if e != "blend")
    )
    # scale model: with the intervals (ours) against the dissertation's GP on 8 windows
    gp = MDCForecaster(Ridge(1.0), gp_scale_estimator(), shape_target="curve")
    gp.fit(X_train[:, :-3], y_train)
    true_scale = y_test.max(axis=1)
    ours_scale = model.predict_scale(X_test)
    gp_scale = gp.predict_scale(X_test[:, :-3])
    print(
        "\nNext maximum diameter (cm), true / ours (intervals) / dissertation's GP (no time):"
    )
    for i, name in enumerate(names):
        print(
            f"  {name} gap {X_test[i, -1]:.2f} y: {true_scale[i]:.3f} / "
            f"{ours_scale[i]:.3f} / {gp_scale[i]:.3f}"
        )
    print(
        f"  mean absolute error: ours {np.abs(ours_scale - true_scale).mean():.3f} cm, "
        f"dissertation's GP {np.abs(gp_scale - true_scale).mean():.3f} cm"
    )
    X_check, y_check = X_art[-500:], y_art[-500:]
    mean_a, sd_a = model.predict(X_check, return_std=True)
    coverage_art = np.mean(np.abs(mean_a - y_check) <= 1.645 * sd_a)
    print(
        f"90% predictive interval: covers {100 * coverage:.0f}% of the patients' "
        f"last-scan sites, {100 * coverage_art:.0f}% on the last 500 artificial "
        "windows (held out of the shape models' training)."
    )

    wins_last = int(np.sum(dbn_rmse < persistence))
    wins_me = int(np.sum(dbn_rmse < me_rmse["diss"]))
    wins_int = int(np.sum(dbn_rmse < me_rmse["+intercept"]))
    reduction = 1.0 - dbn_rmse / me_rmse["diss"]
    print(
        f"\nForecaster vs mixed effects (the dissertation's model): mean per-patient RMSE reduction "
        f"{100 * reduction.mean():.0f}% (dissertation: 45%); better for "
        f"{wins_me}/{len(names)} patients; better than the last curve for "
        f"{wins_last}/{len(names)}."
    )
    print(
        f"Forecaster vs mixed effects with a random intercept: "
        f"{100 * (1 - dbn_rmse / me_rmse['+intercept']).mean():.0f}% reduction; "
        f"better for {wins_int}/{len(names)} patients. The dissertation's fine-tuned DBN: "
        f"{diss_rmse.mean():.3f} cm."
    )
    print(
        f"Forecaster vs the pooled interaction ridge: mean RMSE "
        f"{dbn_rmse.mean():.3f} vs {ridge_rmse.mean():.3f} cm "
        f"({'forecaster' if dbn_rmse.mean() < ridge_rmse.mean() else 'ridge'} wins), "
        f"better for {int(np.sum(dbn_rmse < ridge_rmse))}/{len(names)} patients; "
        f"vs the linear extrapolation {linex_rmse.mean():.3f} cm, better for "
        f"{int(np.sum(dbn_rmse < linex_rmse))}/{len(names)}."
    )
    baselines = [persistence, me_rmse["diss"], me_rmse["+intercept"]]
    beats_mean = all(dbn_rmse.mean() < b.mean() for b in baselines)
    print(
        f"Claims: the forecaster beats persistence and both mixed-effects models on "
        f"average: {'holds' if beats_mean else 'does not hold'}; "
        f"on >= 4 of 6 patients each: "
        f"{'holds' if min(wins_last, wins_me, wins_int) >= 4 else 'does not hold'}; "
        f"its 90% interval covers 85-95% of the sites: "
        f"{'holds' if 0.85 <= coverage <= 0.95 else 'does not hold'}; "
        f"{BEST} is the best node layout (Table 5.3): "
        f"{'holds' if best_by_nodes == BEST else f'does not hold ({best_by_nodes} is)'}; "
        f"RMSE is lowest near {REAL_EPOCHS} epochs (Fig. 5.5): best at {best_epochs}; "
        f"pre-training helps the forecaster (DBN {dbn_rmse.mean():.3f} vs NN "
        f"{nn_rmse.mean():.3f} cm): "
        f"{'holds' if dbn_rmse.mean() < nn_rmse.mean() else 'does not hold'}."
    )

    print(
        "\nThe same evaluation on the ten cohort seeds 100-109, with the pooled "
        "interaction ridge and the linear extrapolation: examples/ch5_cohort_seeds.py."
    )

    try:
        import matplotlib.pyplot as plt

        from sklearn_predmodels.plotting import DiameterForecastDisplay
    except ImportError:  # pragma: no cover
        plt = None
    if plt is not None:
        FIGURE_DIR.mkdir(parents=True, exist_ok=True)
        fig, ax1 = plt.subplots(figsize=(6, 4))
        e = [r[0] for r in best["rows"]]
        ax1.plot(e, [r[2].mean() for r in best["rows"]], "b-o", label="RMSE")
        ax1.set_xlabel("fine-tuning epochs (real windows)")
        ax1.set_ylabel("RMSE (cm)")
        ax2 = ax1.twinx()
        ax2.plot(e, [r[1] for r in best["rows"]], "r--", label="time")
        ax2.set_ylabel("fine-tuning time (s)")
        ax1.set_title("Fig. 5.5: effect of the number of epochs")
        fig.tight_layout()
        fig.savefig(FIGURE_DIR / "ch5_fig5_5_epochs.png", dpi=100)
        plt.close(fig)
        fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
        s = np.linspace(0, 22, N_SITES)
        for ax, i in zip(axes.ravel(), range(len(names))):
            # the forecaster's mean with its 90% interval (1.645 sd) and the true curve
            DiameterForecastDisplay.from_predictions(
                s,
                mean[i],
                y_std=sd[i],
                n_std=1.645,
                y_true=y_test[i],
                name="forecast (90% interval)",
                true_kwargs={"color": "k", "linestyle": "-", "label": "true"},
                xlabel="",
                ylabel="",
                ax=ax,
                linestyle="--",
                color="b",
            )
            ax.plot(s, me_pred[i], "r-.", label="ME prediction")
            ax.set_title(names[i])
        axes[0, 0].legend()
        fig.supxlabel("centerline (cm)")
        fig.supylabel("maximum diameter (cm)")
        fig.tight_layout()
        fig.savefig(FIGURE_DIR / "ch5_fig5_6_predictions.png", dpi=100)
        plt.close(fig)
        print(f"Figures saved to {FIGURE_DIR}/")
    print(f"Total time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
