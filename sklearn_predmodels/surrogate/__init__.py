"""Probabilistic collocation (polynomial chaos) surrogates (dissertation section 5.3)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={"_pcm": ["PCMSurrogate"]},
)
