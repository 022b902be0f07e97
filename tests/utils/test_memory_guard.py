"""The memory guard in use by the localization code (its API: tests/utils/test_utils_memory.py)."""

import numpy as np
import pytest

from sklearn_predmodels.utils import (
    MemoryBudgetError,
    check_memory,
    memory_budget,
)


def test_estimates_do_not_overflow():
    """Estimates from absurd arguments are floats: no integer overflow, no hang."""
    with pytest.raises(MemoryBudgetError, match="TiB"):
        check_memory(float(10**12) * 10**12 * 8, "a huge array")


@pytest.mark.parametrize(
    "call",
    [
        lambda: (
            __import__("sklearn_predmodels.feature_extraction", fromlist=["x"])
            .PanoramaFeatures(sp_shape=(96, 384))
            .fit(np.zeros((2, 8, 8)))
        ),
        lambda: __import__(
            "sklearn_predmodels.datasets", fromlist=["x"]
        ).make_panoramic_world(grid_shape=(3, 3), image_size=64),
        lambda: (
            __import__("sklearn_predmodels.gaussian_process", fromlist=["x"])
            .GPFieldLocalizer(grid_resolution=200)
            .fit(
                np.random.default_rng(0).normal(size=(10, 3)),
                np.random.default_rng(1).uniform(size=(10, 2)),
            )
        ),
        lambda: (
            __import__("sklearn_predmodels.linear_model", fromlist=["x"])
            .GroupLassoLocalizer(alphas=5000)
            .fit(
                np.random.default_rng(0).normal(size=(20, 3)),
                np.random.default_rng(1).normal(size=(20, 2)),
            )
        ),
    ],
)
def test_a_small_budget_refuses_before_allocating(call):
    """Ordinary settings under a 20 kB budget: refused with the budget's name."""
    with memory_budget(20_000), pytest.raises(MemoryBudgetError, match="memory budget"):
        call()
