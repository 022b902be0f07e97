"""Chapter 5 demo: forecasting maximum diameter curves with a DBN (seed Fig. 5.2)."""

import time

import numpy as np


def run(quick=True):
    """Fit the Fig. 5.2 pipeline on simulated aneurysms and forecast unseen ones.

    Simulates growing maximum-diameter curves, makes windows
    ``[f_{t-2}, f_{t-1}, f_t] -> f_{t+1}``, fits ``MDCForecaster`` (a small
    ``DBNRegressor`` for the shape, a Gaussian process for the scale) and compares
    its forecasts on new parameter sets with the persistence forecast ``f_t``.

    Parameters
    ----------
    quick : bool, default=True
        Small network and few epochs (a few seconds).

    Returns
    -------
    results : dict
        ``rmse_dbn`` and ``rmse_persistence`` (cm), ``pretrain_error`` (the first
        RBM's reconstruction error after pre-training) and ``seconds``.
    """
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import (
        RBF,
        ConstantKernel,
        DotProduct,
        WhiteKernel,
    )

    from ..datasets import make_mdc_windows, simulate_mdc_growth
    from ..neural_network import DBNRegressor, MDCForecaster

    start = time.perf_counter()
    rng = np.random.default_rng(0)
    n_train, n_test = (16, 6) if quick else (200, 40)
    params = np.column_stack(
        [
            rng.uniform(0.6, 0.9, n_train + n_test),
            rng.uniform(1.0, 3.0, n_train + n_test),
            rng.uniform(9.0, 13.0, n_train + n_test),
        ]
    )
    curves = simulate_mdc_growth(params, np.arange(2.0, 10.0))
    curves += 0.03 * rng.standard_normal(curves.shape)
    X, y = make_mdc_windows(curves[:n_train])
    X_new, y_new = make_mdc_windows(curves[n_train:])
    dbn = DBNRegressor(
        (32, 16) if quick else (400, 100),
        max_epochs=40 if quick else 500,
        learning_rate=1e-2 if quick else 3e-3,
        pretrain_epochs=2,
        random_state=0,
        n_threads=1 if quick else None,
    )
    kernel = ConstantKernel() * RBF(3.0) + DotProduct() + WhiteKernel(1e-2)
    scale = GaussianProcessRegressor(kernel, normalize_y=True, random_state=0)
    model = MDCForecaster(dbn, scale).fit(X, y)
    rmse = float(np.sqrt(np.mean((model.predict(X_new) - y_new) ** 2)))
    persistence = float(np.sqrt(np.mean((X_new[:, -y_new.shape[1] :] - y_new) ** 2)))
    results = {
        "rmse_dbn": rmse,
        "rmse_persistence": persistence,
        "pretrain_error": float(model.shape_estimator_.pretrain_errors_[0][-1]),
        "seconds": time.perf_counter() - start,
    }
    print(
        f"ch5 DBN forecast of the next maximum diameter curve ({len(X)} training "
        f"windows, {len(X_new)} unseen): RMSE {rmse:.3f} cm vs persistence "
        f"{persistence:.3f} cm ({results['seconds']:.1f} s)"
    )
    return results
