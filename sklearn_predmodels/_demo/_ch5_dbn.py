"""Chapter 5 demo: forecasting maximum diameter curves with a DBN (the dissertation's Fig. 5.2).

Also the simulated cohort and artificial-data pipeline shared with
``examples/ch5_dbn_forecasting.py``: six patients with the scan times of the
dissertation's Table 5.1, and surrogate training windows on irregular schedules drawn like the
Chichester screening trial's (``make_scan_schedules``).
"""

import time
import warnings

import numpy as np

N_SITES = 221
NOISE_CM = 0.05  # measurement noise of a reconstructed diameter (cm)
GRID = np.arange(0.0, 14.01, 0.25)  # simulator / surrogate time grid (years)

# the dissertation's Table 5.1: scan times (years) of the six patients
SCAN_TIMES = {
    "P1": [0, 1.07, 5.76, 6.70, 7.68, 8.64, 9.10],
    "P2": [0, 1.02, 2.04, 2.94, 3.94, 5.85],
    "P3": [0, 1.06, 2.07, 3.07, 3.54],
    "P4": [0, 0.27, 0.74, 1.57],
    "P5": [0, 2.12, 2.58, 3.28, 3.99, 4.31],
    "P6": [0, 1.11, 2.15, 3.20],
}
# (k_d, sigma_d, mu_d), years from damage onset to the first scan, optional second
# enlargement (k_d, sigma_d, mu_d) merged into the distal half (dissertation section 5.3.4, P2, P5)
PATIENTS = {
    "P1": ((0.70, 2.2, 10.5), 2.5, None),
    "P2": ((0.78, 1.6, 9.5), 5.0, (0.72, 1.2, 14.0)),
    "P3": ((0.85, 2.6, 11.5), 6.0, None),
    "P4": ((0.88, 1.8, 12.0), 8.5, None),
    "P5": ((0.75, 2.0, 10.0), 6.5, (0.80, 1.4, 14.5)),
    "P6": ((0.82, 1.3, 11.0), 7.0, None),
}


def damage_distributions():
    """Input PDFs of the damage parameters ``(k_d, sigma_d [cm], mu_d [cm])``."""
    from scipy import stats

    return [stats.uniform(0.6, 0.3), stats.uniform(1.0, 2.0), stats.uniform(9.0, 4.0)]


def make_cohort(rng):
    """The six patients: noisy curves ``(n_scans, 221)`` and scan times since onset."""
    from ..datasets import merge_second_peak, simulate_mdc_growth

    curves, times = {}, {}
    for name, (params, onset, second) in PATIENTS.items():
        t = onset + np.asarray(SCAN_TIMES[name], dtype=float)
        c = simulate_mdc_growth(np.array([params]), t)[0]
        if second is not None:
            other = simulate_mdc_growth(np.array([second]), t)[0]
            c = merge_second_peak(c, other, split=125, blend=20)
        curves[name] = c + NOISE_CM * rng.standard_normal(c.shape)
        times[name] = t
    return curves, times


def cohort_windows(curves, times, *, return_groups=False):
    """Windows with intervals; the last window of each patient is its test row.

    ``return_groups=True`` also returns the patient index of each training row.
    """
    from ..datasets import make_mdc_windows

    names = list(curves)
    X, y, groups, t_index = make_mdc_windows(
        [curves[n] for n in names], times=[times[n] for n in names], return_groups=True
    )
    last = np.array([t == t_index[groups == g].max() for g, t in zip(groups, t_index)])
    if return_groups:
        return X[~last], y[~last], X[last], y[last], groups[~last]
    return X[~last], y[~last], X[last], y[last]


def fine_tune_cv(stage1, X, y, groups, epochs=(0, 5, 20, 50), *, batch_size=8):
    """Leave-one-patient-out RMSE of the second stage on the patient windows.

    ``stage1`` is an ``MDCForecaster(..., shape_blend="ridge", warm_start=True)``
    fitted on the artificial windows. For each patient, the other patients'
    windows either select the blend (``"blend"``) or fine-tune the network
    alone for ``e`` epochs (the dissertation's design; 0: the first-stage network
    unchanged), and the held-out patient's windows are forecast. Returns
    ``{design: RMSE over the held-out windows}``.
    """
    import copy

    errors = {d: [] for d in ("blend", *epochs)}
    for g in np.unique(groups):
        train, test = groups != g, groups == g
        for design in errors:
            model = copy.deepcopy(stage1)
            if design != "blend":
                model.set_params(shape_blend=None)
            if design == "blend" or design > 0:
                if design != "blend":
                    model.shape_estimator_.set_params(
                        max_iter=design, batch_size=batch_size
                    )
                model.fit(X[train], y[train])
            else:
                # the first-stage network unchanged, alone: the blend's weight on it 1
                model.blend_weight_ = 1.0
            errors[design].append((model.predict(X[test]) - y[test]) ** 2)
    return {d: float(np.sqrt(np.mean(np.vstack(e)))) for d, e in errors.items()}


def make_artificial_windows(n_windows, rng, *, order=4, n_scans=8):
    """Surrogate windows on irregular schedules (dissertation sections 5.3 and 5.3.4).

    The simulator runs at the PCM collocation points on ``GRID``; the surrogate
    then makes curves for random damage parameters, a third translated and a
    third merged with a second enlargement (section 5.3.4), read off at scan times
    drawn like the Chichester trial's (first scan 1-8 years after onset, scans
    after ``GRID[-1]`` dropped) and given the cohort's measurement noise.
    """
    from ..datasets import (
        make_mdc_windows,
        make_scan_schedules,
        merge_second_peak,
        resample_mdc_times,
        simulate_mdc_growth,
        translate_mdc,
    )
    from ..surrogate import PCMSurrogate

    dists = damage_distributions()
    pcm = PCMSurrogate(dists, order=order)
    nodes = pcm.collocation_points()
    start = time.perf_counter()
    with warnings.catch_warnings():
        # a few collocation points dilate past rupture sizes late in the grid
        warnings.simplefilter("ignore", RuntimeWarning)
        runs = simulate_mdc_growth(nodes, GRID)
    t_sim = time.perf_counter() - start
    pcm.fit(nodes, runs.reshape(len(nodes), -1))
    n_sets = int(np.ceil(n_windows / 3.0)) + 20
    gammas = np.column_stack([d.rvs(size=n_sets, random_state=rng) for d in dists])
    curves = pcm.predict(gammas).reshape(n_sets, GRID.size, N_SITES)
    kind = rng.integers(0, 3, size=n_sets)
    shifted = kind == 1
    shifts = rng.uniform(-25, 25, size=n_sets)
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
    schedules = make_scan_schedules(
        n_sets, n_scans, start=rng.uniform(1.0, 8.0, n_sets), random_state=rng
    )
    curves = resample_mdc_times(curves, GRID, np.minimum(schedules, GRID[-1]))
    series, series_times = [], []
    for c, t in zip(curves, schedules):
        keep = t <= GRID[-1]
        if keep.sum() >= 4:
            series.append(c[keep] + NOISE_CM * rng.standard_normal(c[keep].shape))
            series_times.append(t[keep])
    X, y = make_mdc_windows(series, times=series_times)
    gaps = np.concatenate([np.diff(t) for t in series_times])
    info = dict(n_runs=len(nodes), t_sim=t_sim, gap_range=(gaps.min(), gaps.max()))
    return X[:n_windows], y[:n_windows], info


def mixed_effects_forecast(curves, random_effects):
    """Per-site mixed-effects forecast of each patient's last curve (dissertation section 5.5.1)."""
    from ..linear_model import MixedEffectsGrowth

    X_hist, y_hist, X_last = [], [], []
    for g, name in enumerate(curves):
        t = np.asarray(SCAN_TIMES[name], dtype=float)
        X_hist += [[g, tj] for tj in t[:-1]]
        y_hist.append(curves[name][:-1])
        X_last.append([g, t[-1]])
    X_hist, X_last = np.asarray(X_hist), np.asarray(X_last)
    model = MixedEffectsGrowth(random_effects=random_effects)
    model.fit(X_hist, np.vstack(y_hist))
    return model.predict(X_last)


def two_stage_forecaster(
    shape,
    artificial,
    real,
    real_epochs,
    *,
    real_batch=8,
    shape_blend="ridge",
    return_first_stage=False,
):
    """Fit MDCForecaster on the artificial windows, then on the real ones.

    ``shape_blend="ridge"``: the real windows select the blend of a ridge and
    the network and re-scale the interval (the network is not refitted);
    None: the dissertation's design, the network is fine-tuned on them for
    ``real_epochs`` epochs in batches of ``real_batch``. Returns the model and
    the first stage's seconds, and with ``return_first_stage`` a copy of the
    model after the first stage.
    """
    import copy

    from ..neural_network import MDCForecaster

    model = MDCForecaster(
        shape, shape_target="curve", shape_blend=shape_blend, warm_start=True
    )
    start = time.perf_counter()
    model.fit(*artificial)
    t_art = time.perf_counter() - start
    first = copy.deepcopy(model) if return_first_stage else None
    model.shape_estimator_.set_params(max_iter=real_epochs, batch_size=real_batch)
    model.fit(*real)
    return (model, t_art, first) if return_first_stage else (model, t_art)


def rmse_rows(pred, true):
    return np.sqrt(np.mean((pred - true) ** 2, axis=1))


def interaction_ridge_forecast(X_fit, y_fit, X):
    """Pooled ridge of the next curve on ``[f_t, d_f, f_t d_f]``.

    One multi-output ``RidgeCV`` (standardised inputs, penalty by efficient
    leave-one-out) on the last curve ``f_t``, the forecast gap ``d_f`` and
    their products, fitted on every window given (surrogate and patient
    windows pooled): the linear baseline that knows the gap.
    """
    from sklearn.linear_model import RidgeCV
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    def features(W):
        last, gap = W[:, 2 * N_SITES : 3 * N_SITES], W[:, -1:]
        return np.hstack([last, gap, last * gap])

    model = make_pipeline(StandardScaler(), RidgeCV(alphas=np.logspace(-3, 4, 15)))
    return model.fit(features(X_fit), y_fit).predict(features(X))


def linear_extrapolation_forecast(X):
    """Per-site linear extrapolation ``f_t + d_f (f_t - f_{t-1}) / d_t``."""
    prev, last = X[:, N_SITES : 2 * N_SITES], X[:, 2 * N_SITES : 3 * N_SITES]
    d_t, d_f = X[:, -2:-1], X[:, -1:]
    return last + d_f * (last - prev) / d_t


def exceedance_brier(model, X, y, thresholds):
    """Brier scores of three rules for "the next maximum exceeds the threshold".

    ``probability``: :meth:`MDCForecaster.predict_exceedance`; ``hard``: 1 when
    the predicted maximum exceeds it, else 0; ``last``: 1 when the last observed
    maximum does. Returns ``{threshold: {rule: squared errors per row}}`` and
    the number of rows that exceed each threshold.
    """
    true_max = y.max(axis=1)
    pred_max = model.predict_scale(X)
    last_max = X[:, 2 * N_SITES : 3 * N_SITES].max(axis=1)
    out = {}
    for threshold in thresholds:
        event = (true_max > threshold).astype(float)
        rules = {
            "probability": model.predict_exceedance(X, threshold),
            "hard": (pred_max > threshold).astype(float),
            "last": (last_max > threshold).astype(float),
        }
        out[threshold] = {k: (v - event) ** 2 for k, v in rules.items()}
        out[threshold]["events"] = event
    return out


def quick_dbn(random_state=0):
    """The quick protocol's shape network: a 256-128 DBN (the full one: 400-100)."""
    from ..neural_network import DBNRegressor

    return DBNRegressor(
        (256, 128),
        max_iter=60,  # DBNRegressor stops early on 10% held out
        batch_size=32,
        learning_rate_init=3e-3,
        warm_start=True,
        random_state=random_state,
        n_jobs=1,
    )


def evaluate_cohort(seed=0, *, n_artificial=5_000, order=4, shape=None, n_check=500):
    """The chapter's evaluation on the cohort drawn with ``seed``.

    The cohort (six patients, noise) and the surrogate windows are drawn from
    ``np.random.default_rng(seed)``; ``n_artificial`` windows train the first
    stage and ``n_check`` further surrogate windows, never used in a fit,
    check the interval. The forecaster's first stage, the two-stage forecaster
    (the 8 patient windows that contain no last scan go to the warm fit) and
    the baselines forecast each patient's last curve.

    Returns
    -------
    result : dict
        ``rmse``: ``{method: per-patient RMSE (cm)}`` for ``"forecaster"``,
        ``"first stage"``, ``"last curve"``, ``"linear extrapolation"``,
        ``"interaction ridge"``, ``"mixed effects"`` (the dissertation's random
        slope + quadratic) and ``"ME + intercept"``; ``coverage``
        (the 90% interval's coverage of the patients' last-scan sites) and
        ``coverage_simulated`` (of the check windows' sites); ``exceedance``
        (:func:`exceedance_brier` at the cohort's median next maximum and at
        4.5 cm); ``model`` and ``blend_weight``.
    """
    import copy

    rng = np.random.default_rng(seed)
    curves, times = make_cohort(rng)
    X_train, y_train, X_test, y_test = cohort_windows(curves, times)
    X_all, y_all, _ = make_artificial_windows(n_artificial + n_check, rng, order=order)
    X_art, y_art = X_all[:n_artificial], y_all[:n_artificial]
    X_check, y_check = X_all[n_artificial:], y_all[n_artificial:]
    shape = quick_dbn() if shape is None else shape
    model, _, first = two_stage_forecaster(
        shape, (X_art, y_art), (X_train, y_train), 50, return_first_stage=True
    )
    pred, sd = model.predict(X_test, return_std=True)
    pooled_X, pooled_y = np.vstack([X_art, X_train]), np.vstack([y_art, y_train])
    forecasts = {
        "forecaster": pred,
        "first stage": first.predict(X_test),
        "last curve": X_test[:, 2 * N_SITES : 3 * N_SITES],
        "linear extrapolation": linear_extrapolation_forecast(X_test),
        "interaction ridge": interaction_ridge_forecast(pooled_X, pooled_y, X_test),
        "mixed effects": mixed_effects_forecast(curves, "slope+quadratic"),
        "ME + intercept": mixed_effects_forecast(curves, "intercept+slope"),
    }
    check_mean, check_sd = model.predict(X_check, return_std=True)
    thresholds = (float(np.median(y_test.max(axis=1))), 4.5)
    return {
        "rmse": {k: rmse_rows(v, y_test) for k, v in forecasts.items()},
        "coverage": float(np.mean(np.abs(pred - y_test) <= 1.645 * sd)),
        "coverage_simulated": float(
            np.mean(np.abs(check_mean - y_check) <= 1.645 * check_sd)
        ),
        "exceedance": exceedance_brier(model, X_test, y_test, thresholds),
        "model": model,
        "first_stage": copy.deepcopy(first),
        "blend_weight": model.blend_weight_,
    }


def run(quick=True):
    """Forecast six simulated patients' last curves, beside the baselines.

    The Fig. 5.2 pipeline (``MDCForecaster``: a ``DBNRegressor`` blended with a
    ridge shape model, and the time-aware scale model) is trained on surrogate
    windows on irregular schedules (5,000 quick, 20,000 full); the cohort's
    earlier windows go to the warm fit, which keeps the first stage unless they
    show a clear win. Each patient's last scan (the dissertation's Table 5.1
    times) is forecast and compared with the last curve (persistence), the
    per-site linear extrapolation, the pooled interaction ridge, the
    dissertation's mixed-effects model (random slope + quadratic) and the
    mixed-effects model with a random intercept (and slope).

    Parameters
    ----------
    quick : bool, default=True
        A 256-128 network on 5,000 windows, PCM order 4 (the configuration of
        the README's table); False: 400-100 on 20,000, order 6.

    Returns
    -------
    results : dict
        What :func:`evaluate_cohort` returns for cohort seed 0, with
        ``seconds``.
    """
    from ..neural_network import DBNRegressor

    start = time.perf_counter()
    if quick:
        result = evaluate_cohort(0)
    else:
        dbn = DBNRegressor(
            (400, 100),
            max_iter=100,
            batch_size=32,
            learning_rate_init=3e-3,
            warm_start=True,
            random_state=0,
            n_jobs=1,
        )
        result = evaluate_cohort(0, n_artificial=20_000, order=6, shape=dbn)
    result["seconds"] = time.perf_counter() - start
    rmse = result["rmse"]
    print(
        "ch5 forecast of each patient's last maximum diameter curve (MDCForecaster: "
        f"DBN blended with a ridge, network weight {result['blend_weight']:g}, x "
        "time-aware scale; "
        + ("quick: 256-128 DBN, 5,000" if quick else "full: 400-100 DBN, 20,000")
        + " surrogate windows on Chichester-like schedules, cohort seed 0):"
    )
    for name, values in rmse.items():
        print(f"  {name:<22} mean RMSE {values.mean():.3f} cm")
    ours = rmse["forecaster"]
    wins = ", ".join(
        f"{k} {int(np.sum(ours < v))}/{ours.size}"
        for k, v in rmse.items()
        if k not in ("forecaster", "first stage")
    )
    print(
        f"  the forecaster beats, per patient: {wins}; its 90% interval covers "
        f"{100 * result['coverage']:.0f}% of the patients' sites and "
        f"{100 * result['coverage_simulated']:.0f}% of held-out simulated sites "
        f"({result['seconds']:.1f} s)"
    )
    return result
