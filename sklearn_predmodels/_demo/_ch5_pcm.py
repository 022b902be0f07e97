"""Demo: PCM surrogate of the growth-and-remodeling simulator (dissertation 5.1.2, 5.3)."""

import time

import numpy as np
from scipy import stats


def run(quick=True):
    """Fit a PCM surrogate to simulated MDCs and check it on Ishigami; print headlines.

    Returns
    -------
    results : dict
        ``rmse_mm`` (surrogate vs simulator at random parameter sets),
        ``simulator_s``, ``pcm_predict_s``, ``speedup``, ``ishigami_variance``,
        ``ishigami_S1``.
    """
    from ..datasets import simulate_mdc_growth
    from ..surrogate import PCMSurrogate

    order = 4 if quick else 8
    times = np.arange(1.0, 11.0)
    dists = [stats.uniform(0.2, 0.7), stats.uniform(1.5, 1.5), stats.uniform(9.0, 4.0)]
    pcm = PCMSurrogate(dists, order=order)
    design = pcm.collocation_points()
    start = time.perf_counter()
    curves = simulate_mdc_growth(design, times)
    t_sim = time.perf_counter() - start
    pcm.fit(design, curves.reshape(len(design), -1))
    start = time.perf_counter()
    pcm.predict(design)
    t_pcm = time.perf_counter() - start

    rng = np.random.default_rng(0)
    test = np.column_stack([d.rvs(10, random_state=rng) for d in dists])
    truth = simulate_mdc_growth(test, times)
    rmse_mm = 10 * float(
        np.sqrt(np.mean((pcm.predict(test).reshape(truth.shape) - truth) ** 2))
    )
    print(
        f"PCM order {order} ({len(design)} simulator runs): RMSE {rmse_mm:.4f} mm on 10 random "
        f"parameter sets; {len(design)} runs {t_sim:.2f} s vs PCM {t_pcm:.4f} s "
        f"({t_sim / t_pcm:.0f}x; dissertation: 2 days vs 20 s)"
    )

    ishigami = PCMSurrogate([stats.uniform(-np.pi, 2 * np.pi)] * 3, order=10)
    X = ishigami.collocation_points()
    y = (
        np.sin(X[:, 0])
        + 7 * np.sin(X[:, 1]) ** 2
        + 0.1 * X[:, 2] ** 4 * np.sin(X[:, 0])
    )
    ishigami.fit(X, y)
    first, total = ishigami.sobol_indices()
    print(
        f"Ishigami at order 10: mean {ishigami.mean_:.4f} (3.5), variance "
        f"{ishigami.variance_:.4f} (13.8446), S1 {np.round(first, 4)} "
        f"(0.3139 0.4424 0), ST {np.round(total, 4)} (0.5576 0.4424 0.2437)"
    )
    return {
        "rmse_mm": rmse_mm,
        "simulator_s": t_sim,
        "pcm_predict_s": t_pcm,
        "speedup": t_sim / t_pcm,
        "ishigami_variance": float(ishigami.variance_),
        "ishigami_S1": first.tolist(),
    }
