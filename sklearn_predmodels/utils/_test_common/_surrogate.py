"""Common-test settings for the surrogate family (PCMSurrogate)."""

from ._spec import EstimatorSpec, make_regression_data


def _pcm_data(random_state=0):
    """Smooth 3-input data with a 2-output target (the surrogate is multi-output)."""
    return make_regression_data(random_state, n_samples=60, n_features=3, n_targets=2)


SPECS = {
    "PCMSurrogate": EstimatorSpec(
        # distributions=None: uniform over each column's range, so every check's
        # data works; order 2 keeps 2**d terms small for the 10-feature checks
        init_params={"order": 2},
        grid={"order": [2, 3]},
        make_data=_pcm_data,
    ),
}
