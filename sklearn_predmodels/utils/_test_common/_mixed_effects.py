"""Common-test settings for :class:`~sklearn_predmodels.MixedEffectsGrowth`."""

import numpy as np

from ._spec import EstimatorSpec


def make_growth_data(random_state=0, n_groups=12, n_obs=5):
    """Grouped quadratic growth: ``X = [group, t]`` with float group labels."""
    rng = np.random.default_rng(random_state)
    labels = rng.uniform(0.0, 1000.0, size=n_groups)  # generic float labels
    groups = np.repeat(labels, n_obs)
    t = np.sort(rng.uniform(0.0, 5.0, size=(n_groups, n_obs)), axis=1).ravel()
    b = rng.normal(0.0, [3.0, 0.4], size=(n_groups, 2)).repeat(n_obs, axis=0)
    y = 40.0 + b[:, 0] + (2.0 + b[:, 1]) * t + 0.15 * t**2
    y += rng.normal(0.0, 0.5, size=len(t))
    return np.column_stack([groups, t]), y


SPECS = {
    "MixedEffectsGrowth": EstimatorSpec(
        expected_failed_checks={
            "check_regressor_multioutput": (
                "the check fits 11 samples with 10 features: the fixed-effects "
                "design [1, t, t^2, 8 covariates] has 11 columns, so no residual "
                "degree of freedom is left and the fit raises a ValueError"
            ),
        },
        grid={
            "random_effects": ["intercept", "intercept+slope"],
            "design": ["curve", "conditional"],
        },
        make_data=make_growth_data,
    ),
}
