"""The memory guard: estimate first, refuse above a configurable budget."""

import threading

import pytest

from sklearn_predmodels.utils import (
    MemoryBudgetError,
    check_memory,
    get_memory_budget,
    memory_budget,
)
from sklearn_predmodels.utils._memory import DEFAULT_MEMORY_BUDGET


def test_default_budget_is_4_gib(monkeypatch):
    monkeypatch.delenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", raising=False)
    assert get_memory_budget() == DEFAULT_MEMORY_BUDGET == 4 * 1024**3
    check_memory(4 * 1024**3, "exactly the budget")  # at the budget: allowed
    with pytest.raises(MemoryBudgetError, match="4 GiB"):
        check_memory(4 * 1024**3 + 1, "one byte more")


def test_above_budget_raises_a_value_error_that_says_what_to_change(monkeypatch):
    monkeypatch.delenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", raising=False)
    with pytest.raises(ValueError, match=r"the \(n, n\) kernel for n=10\^6") as info:
        check_memory(8e12, "the (n, n) kernel for n=10^6", "subsample with max_points")
    message = str(info.value)
    assert "7.28 TiB" in message and "4 GiB" in message
    assert "max_points" in message and "memory_budget" in message
    assert isinstance(info.value, MemoryError)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("1000", 1000),
        ("8G", 8 * 1024**3),
        ("512M", 512 * 1024**2),
        ("2gib", 2 * 1024**3),
    ],
)
def test_environment_variable(monkeypatch, text, expected):
    monkeypatch.setenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", text)
    assert get_memory_budget() == expected


def test_environment_variable_zero_switches_off_and_garbage_is_named(monkeypatch):
    monkeypatch.setenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", "0")
    assert get_memory_budget() is None
    check_memory(1e30, "anything")
    monkeypatch.setenv("SKLEARN_PREDMODELS_MEMORY_BUDGET", "lots")
    with pytest.raises(ValueError, match="SKLEARN_PREDMODELS_MEMORY_BUDGET='lots'"):
        get_memory_budget()


def test_context_manager_nests_restores_and_is_per_thread():
    seen = {}
    with memory_budget(1000):
        with pytest.raises(MemoryBudgetError):
            check_memory(1001, "x")
        with pytest.raises(MemoryBudgetError) as info:
            check_memory(8e3, "an (n, 1000) work array for n=1", "lower n")
        message = str(info.value)
        assert "an (n, 1000) work array for n=1 needs about 8000 bytes" in message
        assert "lower n" in message and "memory_budget(n_bytes)" in message
        with memory_budget(None):
            check_memory(1e30, "x")
            assert get_memory_budget() is None
        assert get_memory_budget() == 1000
        thread = threading.Thread(target=lambda: seen.update(b=get_memory_budget()))
        thread.start()
        thread.join()
    assert seen["b"] != 1000  # another thread keeps its own budget
    assert get_memory_budget() != 1000


@pytest.mark.parametrize("bad", [0, -5, "1G", True])
def test_context_manager_rejects_bad_budgets(bad):
    with pytest.raises((ValueError, TypeError), match="n_bytes"):
        with memory_budget(bad):
            pass
