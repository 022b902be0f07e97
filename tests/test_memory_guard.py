"""The memory guard: budget resolution, messages, and its use by the localization code."""

import threading

import numpy as np
import pytest

from sklearn_predmodels.utils import (
    MemoryBudgetError,
    check_memory,
    get_memory_budget,
    memory_budget,
)
from sklearn_predmodels.utils._memory import DEFAULT_MEMORY_BUDGET


def test_default_budget_and_environment(monkeypatch):
    monkeypatch.delenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", raising=False)
    assert get_memory_budget() == DEFAULT_MEMORY_BUDGET == 4 * 1024**3
    check_memory(4 * 1024**3, "exactly the budget")  # not above: allowed
    with pytest.raises(MemoryBudgetError, match="4 GiB"):
        check_memory(4 * 1024**3 + 1, "one byte more")
    for text, value in (("512M", 512 * 1024**2), ("2G", 2 * 1024**3), ("1000", 1000)):
        monkeypatch.setenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", text)
        assert get_memory_budget() == value
    monkeypatch.setenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", "0")
    assert get_memory_budget() is None
    check_memory(1e30, "anything, the guard is off")
    monkeypatch.setenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", "lots")
    with pytest.raises(ValueError, match="SKLEARN_PREDMODELS_MEMORY_BUDGET='lots'"):
        get_memory_budget()


def test_context_manager_nests_and_is_per_thread():
    with memory_budget(1000):
        assert get_memory_budget() == 1000
        with memory_budget(None):
            check_memory(1e18, "off inside")
        with pytest.raises(MemoryBudgetError) as info:
            check_memory(8e3, "an (n, 1000) work array for n=1", "lower n")
        message = str(info.value)
        assert "an (n, 1000) work array for n=1 needs about 8000 bytes" in message
        assert "lower n" in message and "memory_budget(n_bytes)" in message
        seen = []
        thread = threading.Thread(target=lambda: seen.append(get_memory_budget()))
        thread.start()
        thread.join()
        assert seen[0] != 1000  # another thread keeps its own budget
    assert isinstance(MemoryBudgetError("x"), ValueError)
    with pytest.raises(ValueError, match="n_bytes must be > 0"):
        with memory_budget(0):
            pass
    with pytest.raises(TypeError, match="n_bytes must be a number"):
        with memory_budget("1G"):
            pass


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
