"""Metrics for localization, surfaces and diameter curves."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_localization": [
            "localization_rmse",
            "max_position_error",
            "max_error",
            "compression_ratio",
        ],
        "_surface": [
            "hausdorff_distance",
            "directed_hausdorff_distance",
            "mean_surface_distance",
        ],
        "_diameter": ["maximum_diameter_curve"],
    },
)
