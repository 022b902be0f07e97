"""Demo: group lasso localization filtered by the unicycle kinematics (dissertation chapter 3)."""

import time

import numpy as np


def _rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def run(quick=True):
    """Indoor experiment of the dissertation's section 3.5.1 on a simulated route, in seconds.

    A unicycle route through the simulated room; FFT + histogram features
    (60); a random 75/25 split of the rows, the localizer choosing its penalty
    on a third of the training rows; the filters run along the whole route
    with observations only at the test rows.

    Returns
    -------
    results : dict
        ``rmse_open_loop``, ``rmse_group_lasso``, ``rmse_ekf``, ``rmse_rts``,
        ``rmse_pf`` (metres, at the test rows), ``n_selected``, ``n_features``.
    """
    from ..datasets import make_panoramic_world
    from ..feature_extraction import PanoramaFeatures
    from ..filtering import KalmanSmoother
    from ..linear_model import GroupLassoLocalizer

    n, size = (100, 200) if quick else (400, 480)
    start = time.perf_counter()
    world = make_panoramic_world(
        layout="route",
        motion_model="unicycle",
        n_steps=n,
        image_size=size,
        random_state=0,
    )
    F = PanoramaFeatures(
        ("fft", "hist"),
        n_fft=15,
        n_bins=30,
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    ).fit_transform(world.images)
    C = np.r_[[[0.0, 0.0, 0.0]], world.controls[:-1]]  # controls into each row
    y = world.positions
    test = np.zeros(n, bool)
    test[np.random.default_rng(0).permutation(n)[: n // 4]] = True
    F_fit, F_test = F.copy(), F.copy()
    F_fit[test], F_test[~test] = np.nan, np.nan
    start_pose = np.r_[y[0], world.headings[0]]

    localizer = GroupLassoLocalizer(
        alphas=30, validation_fraction=1 / 3, random_state=0
    )
    ekf = KalmanSmoother(
        localizer, method="ekf", initial_state=start_pose, random_state=0
    )
    ekf.fit(np.c_[F_fit, C], y)
    X_test = np.c_[F_test, C]
    gl = ekf.estimator_
    results = {
        "rmse_group_lasso": _rmse(gl.predict(F[test]), y[test]),
        "rmse_ekf": _rmse(ekf.predict(X_test)[test], y[test]),
    }
    noises = dict(
        process_noise=ekf.process_noise_,
        observation_noise=ekf.observation_noise_,
        initial_state=start_pose,
        random_state=0,
    )
    for method, extra in (("open_loop", {}), ("rts", {}), ("pf", {"n_runs": 10})):
        model = KalmanSmoother(localizer, method=method, **extra, **noises)
        pred = model.fit(np.c_[F_fit, C], y).predict(X_test)
        results[f"rmse_{method}"] = _rmse(pred[test], y[test])
    results.update(n_selected=gl.n_selected_, n_features=F.shape[1])
    print(
        f"{n} images on a unicycle route; group lasso keeps "
        f"{gl.n_selected_}/{F.shape[1]} features (dissertation: 27/60)"
    )
    print(
        "RMSE at the test rows [m]: open loop {rmse_open_loop:.3f}, group lasso "
        "{rmse_group_lasso:.3f}, +EKF {rmse_ekf:.3f}, +RTS {rmse_rts:.3f}, "
        "+PF {rmse_pf:.3f} (dissertation: 0.704, 0.499, 0.316, 0.39)".format(**results)
    )
    print(f"({time.perf_counter() - start:.1f} s)")
    return results
