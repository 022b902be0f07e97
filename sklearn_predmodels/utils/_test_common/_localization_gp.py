"""Common-test settings for GPFieldLocalizer and BackwardElimination (seed ch. 2)."""

import numpy as np

from ._spec import EstimatorSpec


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
