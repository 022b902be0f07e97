"""Gaussian-process models: feature maps over position (ch. 2) and dynamic implicit surfaces (ch. 4)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_gp_field": ["GPFieldLocalizer"],
        "_dgpis": ["DGPISRegressor"],
        "_dgpis_evaluation": ["evaluate_surface_forecast", "point_cloud_max_diameter"],
    },
)
