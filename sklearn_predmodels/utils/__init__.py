"""Utilities: estimator discovery, the memory guard and shared validation helpers."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_discovery": ["all_estimators"],
        "_estimator_checks": ["expected_failed_checks"],
        "_memory": [
            "MemoryBudgetError",
            "check_memory",
            "get_memory_budget",
            "memory_budget",
        ],
    },
)
