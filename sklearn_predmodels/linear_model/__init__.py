"""Linear models: group (multi-task) lasso localization (ch. 3) and mixed-effects growth (ch. 5)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_group_lasso": ["GroupLassoLocalizer"],
        "_mixed_effects": ["MixedEffectsGrowth"],
        "_next_scan": ["NextScanMixedEffects"],
    },
)
