"""The :class:`EstimatorSpec` record and the default test data."""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def make_regression_data(random_state=0, n_samples=60, n_features=4, n_targets=1):
    """Smooth regression data: ``y`` depends nonlinearly on every column."""
    rng = np.random.default_rng(random_state)
    X = rng.uniform(-1.0, 1.0, size=(n_samples, n_features))
    W = rng.normal(size=(n_features, n_targets))
    y = np.sin(X @ W) + 0.05 * rng.normal(size=(n_samples, n_targets))
    return X, (y[:, 0] if n_targets == 1 else y)


@dataclass(frozen=True)
class EstimatorSpec:
    """How the common tests build and exercise one estimator.

    Parameters
    ----------
    init_params : dict
        Fast constructor settings used by every common test.
    expected_failed_checks : dict of str to str
        ``check_estimator`` checks that genuinely fail, each with the reason.
        With ``xfail_strict=True`` a listed check that passes is an error.
    grid : dict or None
        A ``param_grid`` over the estimator's own parameters (two values or more)
        for the GridSearchCV test. ``None`` means none was given: that test fails.
    make_data : callable
        ``make_data(random_state) -> (X, y)``; ``y`` may be None for unsupervised
        estimators. Used by the Pipeline, GridSearchCV, clone and pickle tests.
    cv : int or cross-validation generator
        Splitter for the GridSearchCV test (time-ordered for sequence models).
    scoring : str, callable or None
        Scoring for the GridSearchCV test; None uses the estimator's ``score``
        (a transformer without ``score`` is followed by a Ridge regressor).
    """

    init_params: dict = field(default_factory=dict)
    expected_failed_checks: dict = field(default_factory=dict)
    grid: Any = None
    make_data: Callable = make_regression_data
    cv: Any = 3
    scoring: Any = None


DEFAULT_SPEC = EstimatorSpec()
