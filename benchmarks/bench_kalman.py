"""KalmanSmoother's EKF + extended RTS and particle filter against plain filterpy loops.

1. EKF + RTS over all 61,945 Victoria Park steps (bicycle model, GPS fixes at
   their 40 Hz rows; target < 3 s) against a filterpy ``ExtendedKalmanFilter``
   predict/update loop (filterpy has no batch EKF and no extended RTS).
2. Particle filter, 800 particles x 100 Monte Carlo runs on 400 steps (target
   < 10 s) against a per-run loop with numpy particles and filterpy's
   ``systematic_resample`` (timed on 5 runs, scaled to 100).
3. Noise estimation on long sequences (target: 1e6 steps < 60 s, linear in
   the steps): ``KalmanSmoother.fit`` with and without ``y`` at 1e5 and 1e6
   steps, the former sequential Nelder-Mead search at 1e5 (forced by raising
   the blocked-search threshold), the extended RTS smoother at 1e6 against
   the row loop, and the anchor: pykalman's EM (``KalmanFilter.em``, a linear
   constant-velocity model with the same observations) per iteration at 1e5.

Run from the repository root: ``python benchmarks/bench_kalman.py`` (all three)
or ``python benchmarks/bench_kalman.py --long`` (part 3 only).
"""

import os
import platform
import time
from pathlib import Path

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from filterpy.monte_carlo import systematic_resample

from sklearn_predmodels.datasets import load_victoria_park
from sklearn_predmodels.filtering import KalmanSmoother
from sklearn_predmodels.filtering._ekf import rts_smooth, vehicle_ekf_filter
from sklearn_predmodels.filtering._motion_models import process_covariances, transition

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "localization"


def victoria_park():
    d = load_victoria_park(DATA / "victoria_park")
    return d.X, d.wheelbase


def _transition_jacobian(x, controls):
    """The anchor's Jacobian of the bicycle step at ``x`` (the dissertation's eq. (3.12))."""
    step = controls[2] * controls[0]
    return np.array(
        [
            [1.0, 0.0, -step * np.sin(x[2])],
            [0.0, 1.0, step * np.cos(x[2])],
            [0.0, 0.0, 1.0],
        ]
    )


class _EKF(ExtendedKalmanFilter):
    def __init__(self, wheelbase):
        super().__init__(dim_x=3, dim_z=2)
        self.wheelbase = wheelbase

    def predict_x(self, u=0):
        self.x = transition(self.x, u, "bicycle", self.wheelbase)


def filterpy_ekf(X, x0, P0, Q, R, wheelbase):
    ekf = _EKF(wheelbase)
    ekf.x, ekf.P, ekf.R = x0.copy(), P0.copy(), R
    H = np.eye(2, 3)
    out = np.empty((len(X), 3))
    for i in range(len(X)):
        if i > 0:
            ekf.F = _transition_jacobian(ekf.x, X[i, 2:])
            ekf.Q = Q[i]
            ekf.predict(u=X[i, 2:])
        if np.isfinite(X[i, 0]):
            ekf.update(X[i, :2], lambda x: H, lambda x: H @ x)
        out[i] = ekf.x
    return out


def filterpy_style_pf(X, x0, P0, Q, R, n_particles, n_runs, seed=0):
    """The usual per-run loop: numpy over particles, filterpy's resampling."""
    np.random.seed(seed)  # noqa: NPY002 (filterpy's resampling uses the global state)
    rng = np.random.default_rng(seed)
    Ri = np.linalg.inv(R)
    est = np.empty((n_runs, len(X), 3))
    L0 = np.linalg.cholesky(P0)
    for r in range(n_runs):
        p = x0 + rng.standard_normal((n_particles, 3)) @ L0.T
        for i in range(len(X)):
            if i > 0:
                p = transition(p, X[i, 2:], "unicycle")
                p += rng.standard_normal((n_particles, 3)) * np.sqrt(np.diag(Q[i]))
            if np.isfinite(X[i, 0]):
                d = X[i, :2] - p[:, :2]
                logw = -0.5 * np.einsum("pi,ij,pj->p", d, Ri, d)
                w = np.exp(logw - logw.max())
                w /= w.sum()
                est[r, i] = w @ p
                p = p[systematic_resample(w)]
            else:
                est[r, i] = p.mean(0)
    return est


def main():
    print(f"{platform.platform()}, {os.cpu_count()} CPUs, load {os.getloadavg()}")
    bench_victoria_park()
    bench_particle_filter()


def bench_victoria_park():
    """Part 1: EKF + RTS on Victoria Park against filterpy's EKF loop."""
    X, L = victoria_park()
    q, sigma = (0.5, 0.05), 2.0
    C = X[:, 2:]
    Q, R = process_covariances(C, q), sigma**2 * np.eye(2)
    x0, P0 = np.array([-67.6, -41.5, 0.64]), np.diag([4.0, 4.0, 0.01])
    t0 = time.perf_counter()
    res = vehicle_ekf_filter(x0, P0, C, "bicycle", L, X[:, :2], Q, R)
    t_ekf = time.perf_counter() - t0
    t0 = time.perf_counter()
    rts_smooth(res)
    t_rts = time.perf_counter() - t0
    model = KalmanSmoother(
        method="rts",
        motion_model="bicycle",
        wheelbase=L,
        observation_noise=sigma,
        process_noise=q,
        initial_state=x0,
        initial_covariance=P0,
    ).fit(X)
    t0 = time.perf_counter()
    model.predict(X)
    t_est = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = filterpy_ekf(X, x0, P0, Q, R, L)
    t_fp = time.perf_counter() - t0
    err = np.abs(ref - res["x_filt"]).max()
    print(f"Victoria Park, {len(X)} steps, {np.isfinite(X[:, 0]).sum()} GPS updates")
    print(
        f"  ours EKF {t_ekf:.2f} s + RTS {t_rts:.2f} s = {t_ekf + t_rts:.2f} s "
        f"(KalmanSmoother.predict, method='rts': {t_est:.2f} s; target < 3 s)"
    )
    print(
        f"  filterpy EKF loop {t_fp:.2f} s ({1e6 * t_fp / len(X):.1f} us/step); "
        f"ratio filterpy/ours (EKF) {t_fp / t_ekf:.1f}x; max |diff| {err:.1e}"
    )


def bench_particle_filter():
    """Part 2: particle filter, 800 particles x 100 runs x 400 steps."""
    rng = np.random.default_rng(0)
    n = 400
    Cp = np.c_[np.full(n, 1.0), 0.2 * np.sin(np.arange(n) / 30), np.full(n, 0.5)]
    truth = (
        KalmanSmoother(
            method="open_loop",
            initial_state=[0, 0, 0],
            observation_noise=1.0,
            process_noise=(0, 0),
        )
        .fit(np.c_[np.full((n, 2), np.nan), Cp])
        .predict(np.c_[np.full((n, 2), np.nan), Cp])
    )
    obs = truth + 0.5 * rng.normal(size=truth.shape)
    obs[rng.random(n) < 0.5] = np.nan
    Xp = np.c_[obs, Cp]
    pf = KalmanSmoother(
        method="pf",
        n_particles=800,
        n_runs=100,
        random_state=0,
        observation_noise=0.5,
        process_noise=(0.05, 0.02),
        initial_state=[0, 0, 0],
    ).fit(Xp)
    t0 = time.perf_counter()
    runs = pf.predict_runs(Xp)
    t_pf = time.perf_counter() - t0
    Qp = process_covariances(Cp, (0.05, 0.02))
    t0 = time.perf_counter()
    filterpy_style_pf(
        Xp, np.zeros(3), np.diag([0.25, 0.25, 0.01]), Qp, 0.25 * np.eye(2), 800, 5
    )
    t_ref = (time.perf_counter() - t0) * 20
    rmse = np.sqrt(np.mean(np.sum((runs - truth) ** 2, axis=2), axis=1))
    print(
        f"Particle filter, 800 particles x 100 runs x {n} steps "
        f"(RMSE {rmse.mean():.3f} +- {rmse.std():.3f} m)"
    )
    print(
        f"  ours {t_pf:.2f} s (target < 10 s); per-run loop with filterpy resampling "
        f"{t_ref:.1f} s (5 runs x 20); ratio {t_ref / t_pf:.1f}x"
    )


def _long_track(n, seed=0):
    """A unicycle run of ``n`` steps (0.5 s), noisy controls, fixes at 70 % of rows."""
    from sklearn_predmodels.filtering._motion_models import dead_reckoning

    rng = np.random.default_rng(seed)
    t = np.arange(n)
    C = np.c_[1.0 + 0.2 * np.sin(t / 50), 0.1 * np.sin(t / 300), np.full(n, 0.5)]
    driven = C.copy()
    driven[:, 0] += 0.05 * rng.normal(size=n)
    driven[:, 1] += 0.01 * rng.normal(size=n)
    truth = dead_reckoning(np.zeros(3), driven, "unicycle", 1.0)[:, :2]
    obs = truth + 0.5 * rng.normal(size=truth.shape)
    obs[rng.random(n) < 0.3] = np.nan
    return np.c_[obs, C], truth


def _rts_row_loop(res):
    x_s, P_s = res["x_filt"].copy(), res["P_filt"].copy()
    Gt = np.linalg.solve(res["P_pred"][1:], res["F"][1:] @ res["P_filt"][:-1])
    for i in range(len(x_s) - 2, -1, -1):
        g = Gt[i].T
        x_s[i] = res["x_filt"][i] + g @ (x_s[i + 1] - res["x_pred"][i + 1])
        P_s[i] = res["P_filt"][i] + g @ (P_s[i + 1] - res["P_pred"][i + 1]) @ Gt[i]
    return x_s, P_s


def _pykalman_em_iteration(X):
    """Seconds of one pykalman EM iteration (constant velocity, Q and R estimated)."""
    from pykalman import KalmanFilter

    dt = 0.5
    F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    H = np.eye(2, 4)
    obs = np.ma.masked_invalid(X[:, :2])
    kf = KalmanFilter(
        transition_matrices=F,
        observation_matrices=H,
        initial_state_mean=np.r_[X[0, :2], 0, 0],
        em_vars=["transition_covariance", "observation_covariance"],
    )
    t0 = time.perf_counter()
    kf.em(obs, n_iter=1)
    return time.perf_counter() - t0


def long_sequences():
    """Part 3: noise estimation and smoothing at 1e5 and 1e6 steps."""
    from sklearn_predmodels.filtering import _kalman_smoother as ks

    print(f"{platform.platform()}, {os.cpu_count()} CPUs, load {os.getloadavg()}")
    rmse = lambda a, b: float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))  # noqa: E731
    for n in (100_000, 1_000_000):
        X, truth = _long_track(n)
        for with_y in (True, False):
            t0 = time.perf_counter()
            model = KalmanSmoother().fit(X, truth if with_y else None)
            t_fit = time.perf_counter() - t0
            t0 = time.perf_counter()
            pred = model.predict(X)
            t_pred = time.perf_counter() - t0
            print(
                f"  n={n:>9,} fit({'X, y' if with_y else 'X'}): {t_fit:6.1f} s, "
                f"predict (EKF + RTS) {t_pred:5.1f} s; sigma_e "
                f"{model.observation_noise_:.4f} (true 0.5), q {model.process_noise_}, "
                f"RMSE {rmse(pred, truth):.4f} m (fixes: {0.5 * np.sqrt(2):.3f} m)"
            )
        if n == 100_000:
            threshold = ks._BLOCK_MIN_STEPS
            ks._BLOCK_MIN_STEPS = 10**12  # the former sequential search
            try:
                t0 = time.perf_counter()
                seq = KalmanSmoother().fit(X, truth)
                t_seq = time.perf_counter() - t0
            finally:
                ks._BLOCK_MIN_STEPS = threshold
            print(
                f"  n={n:>9,} sequential Nelder-Mead search (before): fit(X, y) "
                f"{t_seq:6.1f} s; q {seq.process_noise_}"
            )
            t_em = _pykalman_em_iteration(X)
            print(
                f"  anchor pykalman EM (constant velocity), n={n:,}: {t_em:.1f} s per "
                f"iteration ({10 * t_em:.0f} s for 10 iterations; x10 at 1e6 steps)"
            )
        else:
            res = vehicle_ekf_filter(
                np.zeros(3),
                np.diag([0.25, 0.25, 0.01]),
                X[:, 2:],
                "unicycle",
                1.0,
                X[:, :2],
                process_covariances(X[:, 2:], model.process_noise_),
                model.observation_noise_**2 * np.eye(2),
            )
            t0 = time.perf_counter()
            rts_smooth(res)
            t_blk = time.perf_counter() - t0
            t0 = time.perf_counter()
            _rts_row_loop(res)
            t_loop = time.perf_counter() - t0
            print(
                f"  n={n:>9,} extended RTS: blocked {t_blk:.1f} s, row loop (before) "
                f"{t_loop:.1f} s ({t_loop / t_blk:.1f}x)"
            )
    print(f"load at the end {os.getloadavg()}")


if __name__ == "__main__":
    import sys

    if "--long" in sys.argv:
        long_sequences()
    else:
        main()
        long_sequences()
