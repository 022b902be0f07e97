"""PCM surrogate of the growth-and-remodeling simulator (dissertation 5.1.2, 5.3, Figs. 5.1, 5.3).
===============================================================================================

The dissertation trains a probabilistic-collocation (PCM) surrogate on 512 runs of a
growth-and-remodeling (G&R) code over the damage parameters (k_d, sigma_d, mu_d)
of eq. (5.1) and uses it to generate a large set of artificial maximum-diameter
curves (MDCs) for pre-training a deep network: "the G&R takes 2 days to run 512
sets of parameters, while PCM takes 20 seconds to produce the same results".

This script:

1. builds the order-8 tensor collocation design in the three parameters (512
   sets, Algorithm 3) and runs :func:`~sklearn_predmodels.datasets.simulate_mdc_growth` at it (MDCs at
   years 1-10, 221 sites each);
2. fits :class:`~sklearn_predmodels.surrogate.PCMSurrogate` (5.11) to the 512 x 2,210 outputs and measures
   its RMSE against fresh simulator runs at random parameter sets;
3. times 512 simulator runs against the surrogate's 512 predictions and
   generates 51,200 artificial curves;
4. reports Sobol indices of the peak diameter at 10 years (from the coefficients);
5. draws figures like 5.1 (simulated vs PCM curves) and 5.3 (translated and
   merged second-peak curves, section 5.3.4).

Quick mode (``SKLEARN_PREDMODELS_QUICK=1``): order 4 (64 runs), 5,120 curves.
"""

import os
import time
from pathlib import Path

import numpy as np
from scipy import stats

from sklearn_predmodels.datasets import (
    merge_second_peak,
    simulate_mdc_growth,
    translate_mdc,
)
from sklearn_predmodels.surrogate import PCMSurrogate

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURES = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))

ORDER = 4 if QUICK else 8
N_TEST = 20 if QUICK else 100
N_CURVES = 5_120 if QUICK else 51_200
TIMES = np.arange(1.0, 11.0)  # yearly MDCs, years 1-10 after damage onset
N_SITES = 221
SITES = np.linspace(0.0, 22.0, N_SITES)  # cm along the centerline

# input PDFs of (k_d, sigma_d [cm], mu_d [cm])
DISTRIBUTIONS = [
    stats.uniform(0.2, 0.7),
    stats.uniform(1.5, 1.5),
    stats.uniform(9.0, 4.0),
]
NAMES = ["k_d", "sigma_d", "mu_d"]


def main():
    rng = np.random.default_rng(0)
    pcm = PCMSurrogate(DISTRIBUTIONS, order=ORDER)
    design = pcm.collocation_points()
    print(
        f"PCM order {ORDER}: {len(design)} collocation parameter sets (k_d, sigma_d, mu_d)"
    )

    start = time.perf_counter()
    curves = simulate_mdc_growth(design, TIMES, n_sites=N_SITES)
    t_sim = time.perf_counter() - start
    print(
        f"G&R simulator at the design: {t_sim:.2f} s ({curves.shape[0]} runs x "
        f"{len(TIMES)} years x {N_SITES} sites)"
    )

    start = time.perf_counter()
    pcm.fit(design, curves.reshape(len(design), -1))
    t_fit = time.perf_counter() - start
    print(f"PCM fit ({pcm.fit_method_}, {pcm.coef_.shape[1]} outputs): {t_fit:.3f} s")

    # accuracy at random parameter sets (fresh simulator runs)
    test = np.column_stack([d.rvs(N_TEST, random_state=rng) for d in DISTRIBUTIONS])
    truth = simulate_mdc_growth(test, TIMES, n_sites=N_SITES)
    pred = pcm.predict(test).reshape(truth.shape)
    err = pred - truth
    rmse = float(np.sqrt(np.mean(err**2)))
    rmse_10 = float(np.sqrt(np.mean(err[:, -1] ** 2)))
    peak_err = np.abs(pred[:, -1].max(axis=1) - truth[:, -1].max(axis=1))
    print(
        f"RMSE over {N_TEST} random parameter sets, all years: {10 * rmse:.4f} mm "
        f"(year 10: {10 * rmse_10:.4f} mm; max |error| {10 * np.abs(err).max():.3f} mm); "
        f"mean |peak-diameter error| at year 10: {10 * peak_err.mean():.4f} mm"
    )

    # 512 (design-size) runs: simulator vs surrogate
    start = time.perf_counter()
    pcm.predict(design)
    t_pcm_same = time.perf_counter() - start
    print(
        f"{len(design)} curve sets: simulator {t_sim:.2f} s vs PCM {t_pcm_same:.4f} s "
        f"({t_sim / t_pcm_same:.0f}x); dissertation: 2 days vs 20 s (8,640x)"
    )

    # a large artificial data set: N_CURVES curves = sets x years
    n_sets = N_CURVES // len(TIMES)
    params = np.column_stack([d.rvs(n_sets, random_state=rng) for d in DISTRIBUTIONS])
    start = time.perf_counter()
    artificial = pcm.predict(params).reshape(n_sets, len(TIMES), N_SITES)
    t_gen = time.perf_counter() - start
    print(
        f"generated {artificial.shape[0] * artificial.shape[1]:,} artificial MDCs "
        f"({n_sets} parameter sets x {len(TIMES)} years) in {t_gen:.2f} s; "
        f"diameters {artificial.min():.2f}-{artificial.max():.2f} cm"
    )

    # Sobol indices of the year-10 peak diameter: a scalar surrogate of the same runs
    peak = PCMSurrogate(DISTRIBUTIONS, order=ORDER).fit(
        design, curves[:, -1].max(axis=1)
    )
    first, total = peak.sobol_indices()
    print(
        f"year-10 peak diameter: mean {peak.mean_:.3f} cm, sd {np.sqrt(peak.variance_):.3f} cm"
    )
    for name, s1, st in zip(NAMES, first, total):
        print(f"  Sobol {name:8s} first order {s1:.3f}  total {st:.3f}")

    faster = t_sim / t_pcm_same > 10
    print(
        f"dissertation's claim 'PCM produces the same curves far faster than G&R': "
        f"{'holds' if faster else 'does not hold'} ({t_sim / t_pcm_same:.0f}x here, "
        f"our simulator being a vectorised 1-D model rather than a FEM code); "
        f"surrogate RMSE {10 * rmse:.3f} mm"
    )

    _figures(design, curves, pcm, test, truth, pred, peak)


def _figures(design, curves, pcm, test, truth, pred, peak):
    try:
        import matplotlib.pyplot as plt
    except ImportError:  # plotting is optional
        print("matplotlib not installed: no figures")
        return
    FIGURES.mkdir(parents=True, exist_ok=True)

    # Figure 5.1 (b), (c): one parameter set over time, simulator and PCM
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for k, ax in enumerate(axes):
        source = truth[0] if k == 0 else pred[0]
        for j, t in enumerate(TIMES):
            ax.plot(
                SITES,
                source[j],
                color=plt.cm.viridis(j / len(TIMES)),
                label=f"{t:.0f} y",
            )
        ax.set_xlabel("centerline position s (cm)")
        ax.set_title(["(b) G&R simulator", "(c) PCM approximation"][k])
    axes[0].set_ylabel("maximum diameter (cm)")
    axes[1].legend(fontsize=7, ncol=2)
    k_d, sigma_d, mu_d = test[0]
    fig.suptitle(f"k_d={k_d:.2f}, sigma_d={sigma_d:.2f} cm, mu_d={mu_d:.2f} cm")
    fig.tight_layout()
    fig.savefig(FIGURES / "ch5_fig5_1_gr_vs_pcm.png", dpi=120)
    plt.close(fig)

    # Figure 5.3: translated and merged second-peak curves
    original = truth[0, -1]
    second = simulate_mdc_growth([[0.6, 1.5, 17.0]], [TIMES[-1]])[0, 0]
    translated = translate_mdc(original, -70)  # as if the first 7 cm were cut off
    merged = merge_second_peak(original, second)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(SITES, original, "b-", label="original")
    ax.plot(SITES, translated, "r--", label="translated")
    ax.plot(SITES, merged, "k:", label="second peak")
    ax.set_xlabel("centerline position s (cm)")
    ax.set_ylabel("maximum diameter (cm)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(FIGURES / "ch5_fig5_3_augmentation.png", dpi=120)
    plt.close(fig)
    # Sobol indices of the year-10 peak diameter, and of the whole year-10 curve
    from sklearn_predmodels.plotting import SobolDisplay

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    SobolDisplay.from_estimator(peak, feature_names=NAMES, ax=axes[0])
    axes[0].set_title("year-10 peak diameter")
    year10 = PCMSurrogate(DISTRIBUTIONS, order=ORDER).fit(design, curves[:, -1])
    SobolDisplay.from_estimator(year10, feature_names=NAMES, ax=axes[1])
    axes[1].set_title("year-10 curve (variance-weighted)")
    fig.tight_layout()
    fig.savefig(FIGURES / "ch5_sobol_indices.png", dpi=120)
    plt.close(fig)
    print(f"figures saved to {FIGURES}/")


if __name__ == "__main__":
    main()
