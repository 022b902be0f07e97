"""Common-test settings for the mixed-effects estimators.

:class:`~sklearn_predmodels.MixedEffectsGrowth` and
:class:`~sklearn_predmodels.NextScanMixedEffects`.
"""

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


# NextScanMixedEffects learns from consecutive scans of a group; the checks' X has
# a distinct float in X[:, 0] on every row, so each row is its own group
_ONE_SCAN_PER_GROUP = (
    "the check fits generic data; NextScanMixedEffects reads X[:, 0] as the group "
    "and learns from consecutive scans of a group, and the check's X[:, 0] gives "
    "every row its own group, so there is no pair of scans and fit rightly raises "
    "a ValueError"
)
_ONE_SCAN_PER_GROUP_CHECKS = (
    "check_dataframe_column_names_consistency",
    "check_dict_unchanged",
    "check_dont_overwrite_parameters",
    "check_dtype_object",
    "check_estimators_dtypes",
    "check_estimators_fit_returns_self",
    "check_estimators_nan_inf",
    "check_estimators_overwrite_params",
    "check_estimators_pickle",
    "check_f_contiguous_array_estimator",
    "check_fit2d_1sample",
    "check_fit2d_predict1d",
    "check_fit_check_is_fitted",
    "check_fit_idempotent",
    "check_fit_score_takes_y",
    "check_methods_sample_order_invariance",
    "check_methods_subset_invariance",
    "check_n_features_in",
    "check_n_features_in_after_fitting",
    "check_pipeline_consistency",
    "check_readonly_memmap_input",
    "check_regressor_data_not_an_array",
    "check_regressors_int",
    "check_regressors_no_decision_function",
    "check_regressors_train",
    "check_supervised_y_2d",
)

SPECS = {
    "MixedEffectsGrowth": EstimatorSpec(
        expected_failed_checks={
            "check_regressor_multioutput": (
                "the check fits 11 samples with 10 features: the fixed-effects "
                "design [1, t, t^2, 8 covariates] has 11 columns, so no residual "
                "degree of freedom is left and the fit raises a ValueError"
            ),
        },
        grid={"random_effects": ["intercept", "intercept+slope"], "degree": [1, 2]},
        make_data=make_growth_data,
    ),
    "NextScanMixedEffects": EstimatorSpec(
        expected_failed_checks=dict.fromkeys(
            _ONE_SCAN_PER_GROUP_CHECKS, _ONE_SCAN_PER_GROUP
        ),
        grid={"random_effects": ["rate", "offset+rate"], "degree": [1, 2]},
        make_data=make_growth_data,
    ),
}
