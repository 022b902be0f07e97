"""Forecasting maximum diameter curves with a deep belief network (seed chapter 5).

Reproduces, on a simulated six-patient cohort, the experiment of seed section 5.5:

1. a growth-and-remodeling simulator (``simulate_mdc_growth``) run at the
   collocation points of a probabilistic collocation surrogate (``PCMSurrogate``,
   Algorithm 3), which then generates 51,200 artificial training windows
   ``[f_{t-2}, f_{t-1}, f_t] -> f_{t+1}`` (section 5.2), augmented by translation and
   second-peak merging (section 5.3.4);
2. six "patients" with the scan times of seed Table 5.1, patient-specific damage
   parameters (two with a second enlargement, like the seed's P2 and P5) and
   measurement noise; each patient's last scan is forecast from the three before;
3. the Fig. 5.2 pipeline (``MDCForecaster``: GP scale model, DBN shape model),
   pre-trained (1 epoch of CD-1) and fine-tuned on the artificial windows, then
   fine-tuned on the 8 real windows that do not contain a last scan;
4. Table 5.2 (number of layers), Table 5.3 (nodes per layer), Fig. 5.5 (epochs of
   real fine-tuning) and Table 5.4 (per-patient RMSE and normalised error of DBN,
   DBN with dropout and the mixed-effects growth model).

The normalised error is the RMSE divided by the RMSE of the persistence forecast
(the last observed curve), so values below 1 beat "no growth"; the seed does not
define its normalisation.

Run with ``SKLEARN_PREDMODELS_QUICK=1`` for a small, fast version.
"""

import os
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import stats
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import (
    RBF,
    ConstantKernel,
    DotProduct,
    WhiteKernel,
)
from sklearn.linear_model import LinearRegression

from sklearn_predmodels.datasets import (
    make_mdc_windows,
    merge_second_peak,
    simulate_mdc_growth,
    translate_mdc,
)
from sklearn_predmodels.linear_model import MixedEffectsGrowth
from sklearn_predmodels.neural_network import DBNRegressor, MDCForecaster
from sklearn_predmodels.surrogate import PCMSurrogate

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURE_DIR = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
SEED = 0
N_SITES = 221
NOISE_CM = 0.05  # measurement noise of a reconstructed diameter (cm)

# ----------------------------------------------------------------------------
# settings (full: the seed's sizes; quick: a few seconds)
# ----------------------------------------------------------------------------
if QUICK:
    PCM_ORDER, N_ARTIFICIAL = 3, 1_000
    LAYER_SWEEP = [(32,), (32, 32)]
    NODE_SWEEP = [(64, 8), (32, 32), (8, 64)]
    BEST = (32, 32)
    ART_EPOCHS, REAL_EPOCHS = 1, 100
    EPOCH_CHECKPOINTS = [1, 25, 50, 100]
else:
    PCM_ORDER, N_ARTIFICIAL = 8, 51_200  # 512 simulator runs, 51,200 windows
    LAYER_SWEEP = [(100,) * n for n in range(1, 6)]
    NODE_SWEEP = [(900, 36), (400, 100), (100, 100), (100, 400), (36, 900)]
    BEST = (400, 100)
    ART_EPOCHS, REAL_EPOCHS = 2, 500
    EPOCH_CHECKPOINTS = [1, 10, 50, 100, 200, 300, 400, 500, 600, 700, 800, 900]

ART_TIMES = np.arange(0.0, 13.0)  # yearly artificial scans, 10 windows per set
# the input PDFs of the damage parameters (k_d, sigma_d [cm], mu_d [cm])
DISTRIBUTIONS = [
    stats.uniform(0.6, 0.3),
    stats.uniform(1.0, 2.0),
    stats.uniform(9.0, 4.0),
]

# seed Table 5.1: scan times (years) of the six patients
SCAN_TIMES = {
    "P1": [0, 1.07, 5.76, 6.70, 7.68, 8.64, 9.10],
    "P2": [0, 1.02, 2.04, 2.94, 3.94, 5.85],
    "P3": [0, 1.06, 2.07, 3.07, 3.54],
    "P4": [0, 0.27, 0.74, 1.57],
    "P5": [0, 2.12, 2.58, 3.28, 3.99, 4.31],
    "P6": [0, 1.11, 2.15, 3.20],
}
# (k_d, sigma_d, mu_d), years from damage onset to the first scan, optional second
# enlargement (k_d, sigma_d, mu_d) merged into the distal half (seed 5.3.4, P2, P5)
PATIENTS = {
    "P1": ((0.70, 2.2, 10.5), 2.5, None),
    "P2": ((0.78, 1.6, 9.5), 5.0, (0.72, 1.2, 14.0)),
    "P3": ((0.85, 2.6, 11.5), 6.0, None),
    "P4": ((0.88, 1.8, 12.0), 8.5, None),
    "P5": ((0.75, 2.0, 10.0), 6.5, (0.80, 1.4, 14.5)),
    "P6": ((0.82, 1.3, 11.0), 7.0, None),
}


def make_cohort(rng):
    """The six patients' noisy curves, shape (n_scans, 221) each."""
    cohort = {}
    for name, (params, onset, second) in PATIENTS.items():
        times = onset + np.asarray(SCAN_TIMES[name])
        curves = simulate_mdc_growth(np.array([params]), times)[0]
        if second is not None:
            other = simulate_mdc_growth(np.array([second]), times)[0]
            curves = merge_second_peak(curves, other, split=125, blend=20)
        cohort[name] = curves + NOISE_CM * rng.standard_normal(curves.shape)
    return cohort


def make_artificial(rng):
    """PCM surrogate of the simulator, then augmented artificial curves."""
    pcm = PCMSurrogate(DISTRIBUTIONS, order=PCM_ORDER)
    nodes = pcm.collocation_points()
    start = time.perf_counter()
    runs = simulate_mdc_growth(nodes, ART_TIMES)
    t_sim = time.perf_counter() - start
    pcm.fit(nodes, runs.reshape(len(nodes), -1))
    windows_per_set = len(ART_TIMES) - 3
    n_sets = int(np.ceil(N_ARTIFICIAL / windows_per_set))
    gammas = np.column_stack(
        [d.rvs(size=n_sets, random_state=rng) for d in DISTRIBUTIONS]
    )
    start = time.perf_counter()
    curves = pcm.predict(gammas).reshape(n_sets, len(ART_TIMES), N_SITES)
    t_pcm = time.perf_counter() - start
    # check the surrogate against the simulator on a few fresh parameter sets
    check = simulate_mdc_growth(gammas[:20], ART_TIMES)
    pcm_rmse = float(np.sqrt(np.mean((curves[:20] - check) ** 2)))
    # augmentation (seed 5.3.4): a third translated, a third with a second peak
    kind = rng.integers(0, 3, size=n_sets)
    shifts = rng.uniform(-25, 25, size=n_sets)
    shifted = kind == 1
    curves[shifted] = translate_mdc(curves[shifted], shifts[shifted, None])
    merged = np.flatnonzero(kind == 2)
    partners = rng.integers(0, n_sets, size=merged.size)
    curves[merged] = merge_second_peak(
        curves[merged],
        curves[partners],
        split=125,
        blend=20,
        shift=float(rng.uniform(20, 40)),
    )
    X, y = make_mdc_windows(curves)
    info = dict(n_runs=len(nodes), t_sim=t_sim, t_pcm=t_pcm, pcm_rmse=pcm_rmse)
    return X[:N_ARTIFICIAL], y[:N_ARTIFICIAL], info


def scale_gp():
    """GP of the next maximum diameter; the linear kernel lets it extrapolate growth."""
    kernel = (
        ConstantKernel(1.0, (1e-3, 1e3)) * RBF(3.0, (1e-1, 1e3))
        + DotProduct(1.0, (1e-3, 1e3))
        + WhiteKernel(1e-2, (1e-6, 1e1))
    )
    return GaussianProcessRegressor(kernel, normalize_y=True, random_state=SEED)


def rmse_per_patient(pred, true):
    return np.sqrt(np.mean((pred - true) ** 2, axis=1))


def run_dbn(hidden, data, *, dropout=0.0, pretrain=True, checkpoints=None):
    """Train the Fig. 5.2 pipeline in the seed's two stages; RMSE at checkpoints."""
    X_art, y_art, X_train, y_train, X_test, y_test = data
    dbn = DBNRegressor(
        hidden,
        pretrain=pretrain,
        dropout=dropout,
        max_epochs=ART_EPOCHS,
        batch_size=128,
        learning_rate=1e-3,
        warm_start=True,
        random_state=SEED,
        n_threads=1,  # small nets: one torch thread is fastest on a shared CPU
    )
    # stage 1 trains the shape model on the artificial curves; its scale model is
    # a throw-away linear fit (a GP on 51,200 rows would not fit in memory)
    model = MDCForecaster(dbn, LinearRegression(), warm_start=True)
    start = time.perf_counter()
    model.fit(X_art, y_art)  # stage 1: pre-train + fine-tune on artificial curves
    t_stage1 = time.perf_counter() - start
    model.set_params(scale_estimator=scale_gp())  # stage 2: the GP of Fig. 5.2
    checkpoints = checkpoints or [REAL_EPOCHS]
    rows, done, t_stage2 = [], 0, 0.0
    for epochs in checkpoints:
        model.shape_estimator_.set_params(max_epochs=epochs - done, batch_size=16)
        start = time.perf_counter()
        model.fit(X_train, y_train)  # stage 2: fine-tune on the real windows
        t_stage2 += time.perf_counter() - start
        done = epochs
        pred = model.predict(X_test)
        rows.append((epochs, t_stage2, rmse_per_patient(pred, y_test), pred))
    n_weights = sum(p.numel() for p in model.shape_estimator_.net_.module_.parameters())
    return dict(model=model, t_stage1=t_stage1, rows=rows, n_weights=n_weights)


def main():
    # the GP's hyperparameters often sit at a bound with 8 training windows
    warnings.filterwarnings("ignore", module="sklearn.gaussian_process")
    rng = np.random.default_rng(SEED)
    t0 = time.perf_counter()
    cohort = make_cohort(rng)
    names = list(cohort)
    X_real, y_real, groups, times = make_mdc_windows(
        [cohort[n] for n in names], return_groups=True
    )
    last = np.array([t == times[groups == g].max() for g, t in zip(groups, times)])
    X_train, y_train = X_real[~last], y_real[~last]
    X_test, y_test = X_real[last], y_real[last]
    persistence = rmse_per_patient(X_test[:, -N_SITES:], y_test)
    X_art, y_art, info = make_artificial(rng)
    print(
        f"Cohort: {len(names)} patients, {len(X_real)} windows "
        f"({len(X_train)} to fine-tune, {len(X_test)} last scans to forecast)."
    )
    print(
        f"Artificial data: {info['n_runs']} simulator runs in {info['t_sim']:.1f} s, "
        f"PCM made {len(X_art):,} windows ({X_art.shape[1]} -> {y_art.shape[1]}) in "
        f"{info['t_pcm']:.2f} s; PCM vs simulator RMSE {info['pcm_rmse']:.3f} cm."
    )
    data = (X_art, y_art, X_train, y_train, X_test, y_test)

    # ---------------- Table 5.2: number of layers
    results = {}
    print("\nTable 5.2  Effect of the number of hidden layers")
    print(f"{'layers':>6} {'weights':>9} {'time (s)':>9} {'RMSE (cm)':>10}")
    for hidden in LAYER_SWEEP:
        res = results.setdefault(hidden, run_dbn(hidden, data))
        epochs, t2, rmse, _ = res["rows"][-1]
        print(
            f"{len(hidden):>6} {res['n_weights']:>9,} {res['t_stage1'] + t2:>9.1f} "
            f"{rmse.mean():>10.3f}"
        )

    # ---------------- Table 5.3: nodes per layer
    print("\nTable 5.3  Effect of the nodes of a 2-layer DBN")
    print(f"{'RBM-1':>6} {'RBM-2':>6} {'weights':>9} {'time (s)':>9} {'RMSE (cm)':>10}")
    for hidden in NODE_SWEEP:
        if hidden == BEST:
            res = results[hidden] = run_dbn(hidden, data, checkpoints=EPOCH_CHECKPOINTS)
        else:
            res = results.setdefault(hidden, run_dbn(hidden, data))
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

    # ---------------- Table 5.4: DBN, DBN+DO, plain NN, mixed effects
    dbn_rmse, dbn_pred = next((r[2], r[3]) for r in best["rows"] if r[0] == REAL_EPOCHS)
    do_run = run_dbn(BEST, data, dropout=0.1)
    do_rmse, _ = do_run["rows"][-1][2], do_run["rows"][-1][3]
    nn_run = run_dbn(BEST, data, pretrain=False)
    nn_rmse = nn_run["rows"][-1][2]

    # mixed effects per site, fitted on every scan except the forecast ones
    scans_X, scans_y, target_rows = [], [], []
    for g, name in enumerate(names):
        t = np.asarray(SCAN_TIMES[name], dtype=float)
        for j in range(len(t)):
            row = [g, t[j]]
            (target_rows if j == len(t) - 1 else scans_X).append(row)
            if j < len(t) - 1:
                scans_y.append(cohort[name][j])
    scans_X, scans_y, target_rows = map(np.asarray, (scans_X, scans_y, target_rows))
    me_rmse = {}
    for label, re in (("seed", "slope+quadratic"), ("+intercept", "intercept+slope")):
        me = MixedEffectsGrowth(random_effects=re).fit(scans_X, scans_y)
        me_rmse[label] = rmse_per_patient(me.predict(target_rows), y_test)
        if label == "seed":
            me_pred = me.predict(target_rows)

    print("\nTable 5.4  RMSE (cm) and normalised error (RMSE / persistence RMSE)")
    header = ["DBN", "DBN+DO", "NN", "ME", "ME+int", "last"]
    print(
        f"{'':>4} "
        + " ".join(f"{h:>7}" for h in header)
        + "   |  "
        + " ".join(f"{h:>7}" for h in header[:5])
    )
    cols = [dbn_rmse, do_rmse, nn_rmse, me_rmse["seed"], me_rmse["+intercept"]]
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

    reduction = 1.0 - dbn_rmse / me_rmse["seed"]
    print(
        f"\nDBN vs mixed effects (seed model): mean per-patient RMSE reduction "
        f"{100 * reduction.mean():.0f}% (seed: 45%); DBN better for "
        f"{int(np.sum(reduction > 0))}/{len(names)} patients."
    )
    print(
        f"DBN vs mixed effects with a random intercept: "
        f"{100 * (1 - dbn_rmse / me_rmse['+intercept']).mean():.0f}% reduction."
    )
    print(
        f"Claims: DBN beats mixed effects on average: "
        f"{'holds' if reduction.mean() > 0 else 'does not hold'}; "
        f"{BEST} is the best node layout (Table 5.3): "
        f"{'holds' if best_by_nodes == BEST else f'does not hold ({best_by_nodes} is)'}; "
        f"RMSE is lowest near {REAL_EPOCHS} epochs (Fig. 5.5): best at {best_epochs}; "
        f"pre-training helps (DBN {dbn_rmse.mean():.3f} vs NN {nn_rmse.mean():.3f} cm): "
        f"{'holds' if dbn_rmse.mean() < nn_rmse.mean() else 'does not hold'}."
    )

    try:
        import matplotlib.pyplot as plt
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
            ax.plot(s, y_test[i], "k-", label="true")
            ax.plot(s, dbn_pred[i], "b--", label="DL prediction")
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
