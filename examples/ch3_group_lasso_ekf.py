"""Chapter 3: group lasso localization filtered by vehicle kinematics (Table 3.1).
===============================================================================

Reproduces the dissertation's experiment on simulated omnidirectional images
(``make_panoramic_world``), with the dissertation's protocol:

* indoor: a unicycle robot on one route; the rows are split at random into
  50 % training, 25 % validation and 25 % test; the filters run over the whole
  route with observations only at the test rows (missing elsewhere, dissertation section 3.5.1);
  FFT + histogram features (60 in all, as in the dissertation);
* outdoor: a car (bicycle model) in a larger area; the first half of the route
  trains (50-50 training/validation), the second half is the separate test path;
  FFT + histogram + steerable-pyramid features (200 in all, as in the dissertation).

Methods: open loop (dead reckoning from the true start), group lasso, group
lasso + EKF, + RTS (beyond the dissertation) and + PF (800 particles, Monte Carlo runs,
"(mean, std)"). Prints Table 3.1 and whether the dissertation's ordering holds, and
draws Figures 3.3, 3.4, 3.5/3.8 and 3.10.
"""

import os
import time
from pathlib import Path

import numpy as np

from sklearn_predmodels.datasets import make_panoramic_world
from sklearn_predmodels.feature_extraction import PanoramaFeatures
from sklearn_predmodels.filtering import KalmanSmoother
from sklearn_predmodels.linear_model import GroupLassoLocalizer

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURES = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
SEED = 0
N_PARTICLES = 300 if QUICK else 800
N_RUNS = 5 if QUICK else 100


def rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def controls_into_rows(world):
    """The world's controls drive row i -> i + 1; KalmanSmoother's drive i - 1 -> i."""
    c = np.empty_like(world.controls)
    c[0] = (0.0, 0.0, 0.0)
    c[1:] = world.controls[:-1]
    return c


def features_of(world, **kwargs):
    pf = PanoramaFeatures(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
        **kwargs,
    )
    return pf.fit_transform(world.images)


def run_methods(F_fit, C_fit, y_fit, F_test, C_test, y_test, scored, start, model):
    """Table 3.1 rows for one experiment.

    ``F_*`` hold NaN rows where there is no image; ``scored`` marks the test
    rows whose RMSE is reported; ``start`` is the true initial pose of the test
    sequence.
    """
    common = dict(
        motion_model=model["motion_model"],
        wheelbase=model["wheelbase"],
        initial_state=start,
        random_state=SEED,
    )
    localizer = GroupLassoLocalizer(
        alphas=30 if QUICK else 60,
        validation_fraction=model["validation_fraction"],
        max_iter=5000,
        random_state=SEED,
    )
    X_fit, X_test = np.c_[F_fit, C_fit], np.c_[F_test, C_test]

    t0 = time.perf_counter()
    ekf = KalmanSmoother(localizer, method="ekf", **common).fit(X_fit, y_fit)
    train_time = time.perf_counter() - t0
    gl = ekf.estimator_
    out = {"localizer": gl, "ekf_model": ekf}
    q, s = ekf.process_noise_, ekf.observation_noise_
    rows = {}

    ol_pred, rows["Open-loop"] = _open_loop(C_test, y_test, scored, q, s, common)

    t0 = time.perf_counter()
    gl_pred = gl.predict(F_test[scored])
    gl_time = time.perf_counter() - t0
    rows["Group LASSO"] = (rmse(gl_pred, y_test[scored]), None, gl_time)

    t0 = time.perf_counter()
    ekf_pred = ekf.predict(X_test)
    rows["Group LASSO+EKF"] = (
        rmse(ekf_pred[scored], y_test[scored]),
        None,
        time.perf_counter() - t0,
    )

    # the same observations (the localizer's positions at the test rows) for
    # the other filters, through the standalone interface
    obs = np.full((len(C_test), 2), np.nan)
    obs[scored] = gl_pred
    X_obs = np.c_[obs, C_test]
    noises = dict(process_noise=q, observation_noise=s)
    filtered = _standalone_filters(X_obs, y_test, scored, gl_time, noises, common)
    rows.update(filtered["rows"])

    out.update(
        rows=rows,
        train_time=train_time,
        pred={"ol": ol_pred, "gl": gl_pred, "ekf": ekf_pred, "rts": filtered["rts"]},
        best_run=filtered["best_run"],
        pf_model=filtered["pf_model"],
        X_test=X_test,
        X_obs=X_obs,
        sigma_e=s,
        q=q,
    )
    return out


def _open_loop(C_test, y_test, scored, q, s, common):
    """Dead reckoning over the test sequence: its positions and Table 3.1 row."""
    ol = KalmanSmoother(
        method="open_loop", process_noise=q, observation_noise=s, **common
    )
    ol.fit(np.c_[np.full((len(C_test), 2), np.nan), C_test])
    t0 = time.perf_counter()
    ol_pred = ol.predict(np.c_[np.full((len(C_test), 2), np.nan), C_test])
    row = (rmse(ol_pred[scored], y_test[scored]), None, time.perf_counter() - t0)
    return ol_pred, row


def _standalone_filters(X_obs, y_test, scored, gl_time, noises, common):
    """RTS and particle-filter rows on the localizer's positions ``X_obs``."""
    rows = {}
    rts = KalmanSmoother(method="rts", **noises, **common).fit(X_obs)
    t0 = time.perf_counter()
    rts_pred = rts.predict(X_obs)
    rows["Group LASSO+RTS"] = (
        rmse(rts_pred[scored], y_test[scored]),
        None,
        gl_time + time.perf_counter() - t0,
    )

    pf = KalmanSmoother(
        method="pf", n_particles=N_PARTICLES, n_runs=N_RUNS, **noises, **common
    ).fit(X_obs)
    t0 = time.perf_counter()
    runs = pf.predict_runs(X_obs)
    pf_time = gl_time + (time.perf_counter() - t0) / N_RUNS
    run_rmse = np.array([rmse(r[scored], y_test[scored]) for r in runs])
    rows["Group LASSO+PF (MC)"] = (run_rmse.mean(), run_rmse.std(), pf_time)
    return {
        "rows": rows,
        "rts": rts_pred,
        "best_run": runs[int(np.argmin(run_rmse))],
        "pf_model": pf,
    }


def print_table(name, res, n_features):
    gl = res["localizer"]
    print(
        f"\n{name}: sigma_e={res['sigma_e']:.3f} m, process noise={np.round(res['q'], 4)}"
    )
    print(
        f"{'method':<22}{'RMSE (m)':>16}{'features':>11}{'train (s)':>11}{'test (s)':>10}"
    )
    for method, (value, std, t_test) in res["rows"].items():
        cell = f"({value:.3f}, {std:.3f})" if std is not None else f"{value:.4f}"
        feats = "-" if method == "Open-loop" else f"{gl.n_selected_}/{n_features}"
        train = "-" if method == "Open-loop" else f"{res['train_time']:.1f}"
        print(f"{method:<22}{cell:>16}{feats:>11}{train:>11}{t_test:>10.3f}")


def ordering(res, outdoor):
    r = {k: v[0] for k, v in res["rows"].items()}
    claims = {
        "GL+EKF below open loop": r["Group LASSO+EKF"] < r["Open-loop"],
        "GL+EKF below group lasso": r["Group LASSO+EKF"] < r["Group LASSO"],
        "GL+EKF below GL+PF": r["Group LASSO+EKF"] < r["Group LASSO+PF (MC)"],
    }
    if not outdoor:
        claims["group lasso below open loop"] = r["Group LASSO"] < r["Open-loop"]
    reduction = 100 * (1 - r["Group LASSO+EKF"] / r["Open-loop"])
    for claim, holds in claims.items():
        print(
            f"  dissertation claim '{claim}': {'holds' if holds else 'does NOT hold'}"
        )
    print(
        f"  GL+EKF reduces the open-loop RMSE by {reduction:.1f}% "
        f"(dissertation: {'30.6' if outdoor else '55'}%)"
    )
    return claims


def indoor():
    n = 120 if QUICK else 400
    world = make_panoramic_world(
        layout="route",
        motion_model="unicycle",
        n_steps=n,
        dt=0.5,
        image_size=240 if QUICK else 480,
        random_state=SEED,
    )
    F = features_of(world, features=("fft", "hist"), n_fft=15, n_bins=30)
    C, y = controls_into_rows(world), world.positions
    rng = np.random.default_rng(SEED)
    perm = rng.permutation(n)
    test = np.zeros(n, bool)
    test[perm[: n // 4]] = True  # 25 % test; the rest is 50 % train + 25 % validation
    F_fit, F_test = F.copy(), F.copy()
    F_fit[test] = np.nan
    F_test[~test] = np.nan
    start = np.r_[y[0], world.headings[0]]
    res = run_methods(
        F_fit,
        C,
        y,
        F_test,
        C,
        y,
        test,
        start,
        dict(motion_model="unicycle", wheelbase=1.0, validation_fraction=1 / 3),
    )
    res.update(world=world, y=y, scored=test, n_features=F.shape[1])
    return res


def outdoor():
    n = 160 if QUICK else 600
    world = make_panoramic_world(
        layout="route",
        motion_model="bicycle",
        n_steps=n,
        dt=1.0,
        room_size=(60.0, 40.0),
        margin=6.0,
        speed=2.0,
        wheelbase=2.0,
        image_size=240 if QUICK else 480,
        random_state=SEED + 1,
    )
    F = features_of(world, features=("fft", "hist", "sp"), n_fft=32, n_bins=64)
    C, y = controls_into_rows(world), world.positions
    half = n // 2
    train, test = slice(0, half), slice(half, n)
    C_test = C[test].copy()
    C_test[0] = 0.0
    start = np.r_[y[half], world.headings[half]]
    res = run_methods(
        F[train],
        C[train],
        y[train],
        F[test],
        C_test,
        y[test],
        np.ones(n - half, bool),
        start,
        dict(
            motion_model="bicycle", wheelbase=world.wheelbase, validation_fraction=0.5
        ),
    )
    res.update(
        world=world, y=y[test], scored=np.ones(n - half, bool), n_features=F.shape[1]
    )
    return res


def figures(ind, out):
    import matplotlib.pyplot as plt

    from sklearn_predmodels.plotting import TrajectoryDisplay

    FIGURES.mkdir(parents=True, exist_ok=True)
    # Figure 3.3: P[1,1] and P[2,2] of the indoor EKF, iterations 20-80
    _, P = ind["ekf_model"].predict_states(ind["X_test"])
    lo, hi = 20, min(80, len(P))
    fig, ax = plt.subplots(figsize=(7, 3))
    it = np.arange(lo, hi)
    ax.plot(it, P[lo:hi, 0, 0], "--", label="P[1,1]")
    ax.plot(it, P[lo:hi, 1, 1], "-", label="P[2,2]")
    for i in np.flatnonzero(ind["scored"][lo:hi]) + lo:
        ax.axvline(i, color="grey", ls=":", lw=0.8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("variance (m$^2$)")
    ax.legend()
    fig.savefig(FIGURES / "ch3_fig3_3_ekf_covariance.png", dpi=120, bbox_inches="tight")
    plt.close(fig)

    # Figure 3.4: coefficient path of the indoor group lasso
    gl = ind["localizer"]
    fig, ax = plt.subplots(figsize=(7, 4))
    colors = plt.cm.tab20(np.linspace(0, 1, gl.coef_path_.shape[2]))
    for j in range(gl.coef_path_.shape[2]):
        for k in range(gl.coef_path_.shape[1]):
            ax.semilogx(gl.alphas_, gl.coef_path_[:, k, j], color=colors[j], lw=0.8)
    ax.axvline(gl.alpha_, color="k", ls="--")
    ax.set_xlabel("penalty $\\lambda$")
    ax.set_ylabel("entries of B")
    fig.savefig(FIGURES / "ch3_fig3_4_coef_path.png", dpi=120, bbox_inches="tight")
    plt.close(fig)

    # Figures 3.5 / 3.8: trajectories
    for res, name in ((ind, "ch3_fig3_5_indoor"), (out, "ch3_fig3_8_outdoor")):
        fig, ax = plt.subplots(figsize=(6, 5))
        ax.plot(*res["best_run"].T, "k:", label="+PF (best run)")
        TrajectoryDisplay.from_estimator(
            res["ekf_model"],
            res["X_test"],
            res["y"],
            ax=ax,
            name="+EKF",
            observation_kwargs={"label": "group lasso", "s": 9},
        )
        ax.legend(fontsize=8)
        fig.savefig(FIGURES / f"{name}_trajectories.png", dpi=120, bbox_inches="tight")
        plt.close(fig)

    # Figure 3.10: particle snapshot at t = 50 of the outdoor test path
    step = min(50, len(out["y"]) - 1)
    particles, weights = out["pf_model"].predict_particles(out["X_obs"], [step])[step]
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.scatter(*particles[:, :2].T, c=weights, cmap="gray_r", s=6)
    ax.plot(*out["y"][: step + 1].T, "r-", label="true")
    ax.plot(*out["pred"]["gl"][: step + 1].T, "gs", ms=3, label="group lasso")
    ax.plot(*out["best_run"][: step + 1].T, "b--", label="+PF")
    ax.legend(fontsize=8)
    fig.savefig(FIGURES / "ch3_fig3_10_particles.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def main():
    t0 = time.perf_counter()
    ind = indoor()
    print_table(
        "Indoor (unicycle, random 50/25/25 split, missing observations)",
        ind,
        ind["n_features"],
    )
    claims_in = ordering(ind, outdoor=False)
    out = outdoor()
    print_table(
        "Outdoor (bicycle, separate training and test paths)", out, out["n_features"]
    )
    claims_out = ordering(out, outdoor=True)
    figures(ind, out)
    print(
        "\ndissertation Table 3.1 for reference: indoor OL 0.7039, GL 0.4993, +EKF 0.3158, "
        "+PF (0.39, 0.01), 27/60 features; outdoor OL 7.32, GL 22.13, +EKF 5.08, "
        "+PF (11.87, 2.93), 49/200 features; training 2061.7 s and 1861.8 s (Matlab)"
    )
    held = sum(claims_in.values()) + sum(claims_out.values())
    print(
        f"{held}/{len(claims_in) + len(claims_out)} of the dissertation's ordering claims hold; "
        f"figures in {FIGURES}; total {time.perf_counter() - t0:.1f} s"
    )


if __name__ == "__main__":
    main()
