"""Common-test settings for GroupLassoLocalizer and KalmanSmoother (dissertation chapter 3)."""

import numpy as np
from sklearn.model_selection import TimeSeriesSplit

from ._spec import EstimatorSpec

_SEQUENCE = (
    "a sequence model: each row is a time step filtered with its neighbours, so "
    "predictions depend on the other rows and their order"
)


def make_feature_positions(random_state=0, n_samples=80, n_features=12):
    """Features that depend linearly on a planar position, plus noise features."""
    rng = np.random.default_rng(random_state)
    Y = rng.uniform(0.0, 10.0, size=(n_samples, 2))
    W = np.zeros((2, n_features))
    W[:, :4] = rng.normal(size=(2, 4))
    X = Y @ W + 0.2 * rng.normal(size=(n_samples, n_features))
    return X, Y


def make_noisy_track(random_state=0, n_samples=90):
    """A unicycle track: X = [obs_x, obs_y, u, eta, dt] (some rows missing), y = positions."""
    rng = np.random.default_rng(random_state)
    dt = np.full(n_samples, 0.5)
    u = 1.0 + 0.2 * np.sin(np.arange(n_samples) / 10.0)
    eta = 0.3 * np.cos(np.arange(n_samples) / 15.0)
    psi = 0.2 + np.cumsum(np.r_[0.0, (dt * eta)[1:]])
    step = np.r_[0.0, (dt * u)[1:]]
    psi_prev = np.r_[psi[0], psi[:-1]]
    y = np.c_[np.cumsum(step * np.cos(psi_prev)), np.cumsum(step * np.sin(psi_prev))]
    obs = y + 0.3 * rng.normal(size=y.shape)
    obs[rng.random(n_samples) < 0.2] = np.nan
    return np.c_[obs, u, eta, dt], y


_LAYOUT = (
    "the check fits generic data; KalmanSmoother reads X as one time-ordered "
    "sequence [obs_x, obs_y, u, eta, dt] (dt >= 0) and y as planar positions "
    "(n_samples, 2), so fit rightly raises ValueError on the check's data"
)
_LAYOUT_CHECKS = (
    "check_dataframe_column_names_consistency",
    "check_dict_unchanged",
    "check_dont_overwrite_parameters",
    "check_dtype_object",
    "check_estimators_dtypes",
    "check_estimators_fit_returns_self",
    "check_estimators_overwrite_params",
    "check_estimators_pickle",
    "check_f_contiguous_array_estimator",
    "check_fit2d_1sample",
    "check_fit2d_predict1d",
    "check_fit_check_is_fitted",
    "check_fit_idempotent",
    "check_fit_score_takes_y",
    "check_n_features_in",
    "check_n_features_in_after_fitting",
    "check_pipeline_consistency",
    "check_readonly_memmap_input",
    "check_regressor_data_not_an_array",
    "check_regressor_multioutput",
    "check_regressors_int",
    "check_regressors_no_decision_function",
    "check_regressors_train",
)

SPECS = {
    "GroupLassoLocalizer": EstimatorSpec(
        init_params={"alphas": 10, "random_state": 0},
        grid={"alpha": [0.01, 0.1]},
        make_data=make_feature_positions,
    ),
    "KalmanSmoother": EstimatorSpec(
        init_params={"process_noise": (0.05, 0.02), "random_state": 0},
        expected_failed_checks={
            "check_methods_subset_invariance": _SEQUENCE,
            "check_methods_sample_order_invariance": _SEQUENCE,
            "check_positive_only_tag_during_fit": (
                "the last column dt must be >= 0 while the observations may be "
                "negative, so no positive_only tag describes X; fit raises on "
                "negative dt"
            ),
            **dict.fromkeys(_LAYOUT_CHECKS, _LAYOUT),
        },
        grid={"method": ["ekf", "rts"]},
        make_data=make_noisy_track,
        cv=TimeSeriesSplit(3),
    ),
}
