"""Backward sequential feature elimination (dissertation section 2.3)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={"_backward": ["BackwardElimination"]},
)
