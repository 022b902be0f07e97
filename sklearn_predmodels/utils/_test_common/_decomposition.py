"""Common-test settings for :mod:`sklearn_predmodels.decomposition`."""

from ._spec import EstimatorSpec

SPECS = {
    # passes check_estimator with no expected failure
    "WhiteningSVD": EstimatorSpec(grid={"n_components": [2, 3]}),
}
