"""Panoramic image features (seed sections 2.1 and 3.1)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_panorama": ["PanoramaFeatures"],
        "_unwrap": ["unwrap_panorama", "wrap_panorama", "estimate_mirror_geometry"],
        "_steerable_pyramid": ["steerable_pyramid", "reconstruct_steerable_pyramid"],
    },
)
