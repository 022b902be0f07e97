"""Common-test settings for DBNRegressor and MDCForecaster (dissertation sections 5.2, 5.4)."""

import numpy as np
from sklearn.linear_model import Ridge

from ._spec import EstimatorSpec


def make_curve_windows(random_state=0, n_samples=60, n_sites=5):
    """Windows ``[f_{t-2}, f_{t-1}, f_t] -> f_{t+1}`` of smooth positive growing curves."""
    rng = np.random.default_rng(random_state)
    s = np.linspace(0.0, 1.0, n_sites)
    centre = rng.uniform(0.3, 0.7, size=(n_samples, 1))
    rate = rng.uniform(0.05, 0.2, size=(n_samples, 1))
    size = rng.uniform(2.0, 3.0, size=(n_samples, 1))
    curves = [
        2.0 + size * (1 + rate * t) * np.exp(-((s - centre) ** 2) / 0.05)
        for t in range(4)
    ]
    X = np.hstack(curves[:3])
    y = curves[3] + 0.01 * rng.normal(size=curves[3].shape)
    return X, y


_FAST_DBN = {
    "hidden_layer_sizes": (8,),
    "max_iter": 40,
    "learning_rate_init": 0.02,
    "pretrain_batch_size": 32,
    "random_state": 0,
    "n_jobs": 1,
}

SPECS = {
    "DBNRegressor": EstimatorSpec(
        init_params=_FAST_DBN,
        grid={"dropout": [0.0, 0.1]},
        make_data=make_curve_windows,
    ),
    "MDCForecaster": EstimatorSpec(
        init_params={"shape_estimator": Ridge(alpha=1e-3)},
        grid={
            "shape_estimator": [Ridge(alpha=1e-3), Ridge(alpha=1.0)],
            "shape_blend": [None, "ridge"],
        },
        make_data=make_curve_windows,
    ),
}
