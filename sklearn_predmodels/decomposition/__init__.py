"""Whitening of feature vectors (dissertation eq. (2.1))."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={"_whitening": ["WhiteningSVD"]},
)
