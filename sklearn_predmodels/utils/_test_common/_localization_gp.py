"""Common-test settings for GPFieldLocalizer and BackwardElimination (dissertation ch. 2).

``smooth_fields`` and ``sklearn_gp_loop`` are shared by ``tests/gaussian_process/test_gp_field.py``
and ``benchmarks/bench_gp_field.py``, so that the tests check the family of fields
the benchmark times.
"""

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, WhiteKernel
from sklearn.gaussian_process.kernels import ConstantKernel as C

from ._spec import EstimatorSpec


def smooth_fields(n, m, random_state=0, scales=(1, 6), noise=(0.05, 0.5)):
    """``m`` random smooth fields (random Fourier features) over ``n`` positions.

    Positions uniform on a 10 x 10 area; each field has a length scale drawn
    from ``scales``, an amplitude in [0.2, 1] and a noise SD drawn from
    ``noise``. Returns the standardised fields ``Z`` (n, m) and positions ``S``.
    """
    rng = np.random.default_rng(random_state)
    S = rng.uniform(0, 10, size=(n, 2))
    Z = np.empty((n, m))
    for j in range(m):
        scale = rng.uniform(*scales)
        w = rng.normal(size=(50, 2)) / scale
        b = rng.uniform(0, 2 * np.pi, 50)
        signal = np.sqrt(2 / 50) * np.cos(S @ w.T + b).sum(axis=1)
        Z[:, j] = rng.uniform(0.2, 1) * signal + rng.uniform(*noise) * rng.normal(
            size=n
        )
    return (Z - Z.mean(0)) / Z.std(0), S


def sklearn_gp_loop(Z, S):
    """Log marginal likelihood of one sklearn GPR per feature.

    The kernel, bounds and starting point are GPFieldLocalizer's defaults
    (signal SD 0.8 std in [1e-3, 1e2] std, noise SD 0.4 std in [1e-3, 1e1] std,
    length scales 0.25 extent in [1e-2, 1e2] extent).
    """
    std = Z.std(axis=0)
    extent = np.ptp(S, axis=0)
    lml = np.empty(Z.shape[1])
    for j in range(Z.shape[1]):
        kernel = C(
            (0.8 * std[j]) ** 2, ((1e-3 * std[j]) ** 2, (1e2 * std[j]) ** 2)
        ) * RBF(0.25 * extent, np.c_[1e-2 * extent, 1e2 * extent]) + WhiteKernel(
            (0.4 * std[j]) ** 2, ((1e-3 * std[j]) ** 2, (1e1 * std[j]) ** 2)
        )
        gpr = GaussianProcessRegressor(kernel).fit(S, Z[:, j])
        lml[j] = gpr.log_marginal_likelihood_value_
    return lml


def make_gp_field_data(random_state=0, n_samples=60):
    """Features that are smooth fields over 2-D positions: ``(Z, S)``.

    Two informative, unambiguous fields (monotone in each coordinate), one
    field of both coordinates and one pure-noise feature, as after whitening.
    """
    rng = np.random.default_rng(random_state)
    S = rng.uniform(0.0, 3.0, size=(n_samples, 2))
    Z = np.column_stack(
        [
            np.cos(S[:, 0]),
            np.cos(S[:, 1]),
            np.sin(S[:, 0] + 0.5 * S[:, 1]),
            rng.normal(size=n_samples),
        ]
    )
    Z[:, :3] += 0.05 * rng.normal(size=(n_samples, 3))
    return Z, S


def _gp():
    from sklearn_predmodels.gaussian_process import GPFieldLocalizer

    return GPFieldLocalizer(grid_resolution=15)


SPECS = {
    "GPFieldLocalizer": EstimatorSpec(
        init_params={"grid_resolution": 15},
        grid={"grid_resolution": [10, 15]},
        make_data=make_gp_field_data,
    ),
    "BackwardElimination": EstimatorSpec(
        init_params={"estimator": _gp(), "random_state": 0},
        grid={"n_features_to_select": [2, 3]},
        make_data=make_gp_field_data,
    ),
}
