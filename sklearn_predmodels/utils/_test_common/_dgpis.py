"""Common-test settings for DGPISRegressor (dissertation chapter 4)."""

import numpy as np

from ._spec import EstimatorSpec


def make_growing_sphere(random_state=0, n_per_scan=40):
    """Rows ``(x, y, z, t)`` near a sphere of radius ``1 + 0.1 t`` and their signed distance.

    Half the points lie on the surface (value 0), half off it (value = signed
    distance), so that ``score`` (R^2) is defined.
    """
    rng = np.random.default_rng(random_state)
    rows, values = [], []
    for t in (0.0, 1.0, 2.0):
        u = rng.normal(size=(n_per_scan, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        radius = 1.0 + 0.1 * t
        r = radius + np.where(
            np.arange(n_per_scan) % 2 == 0, 0.0, rng.uniform(-0.4, 0.4, n_per_scan)
        )
        rows.append(np.column_stack([r[:, None] * u, np.full(n_per_scan, t)]))
        values.append(r - radius)
    return np.vstack(rows), np.concatenate(values)


SPECS = {
    "DGPISRegressor": EstimatorSpec(
        init_params={
            "grid_shape": 3,
            "n_time_bins": 3,
            "subsample": 40,
            "max_points": 60,
            "max_iter": 3,
            "n_thresholds": 5,
            # maximum likelihood is tested in tests/gaussian_process/test_dgpis*.py; here it
            # would be 40x the cost of the rest of a fit
            "optimizer": None,
            "random_state": 0,
        },
        expected_failed_checks={},
        grid={"covariance": ["diag", "block"]},
        make_data=make_growing_sphere,
        cv=3,
    ),
}
