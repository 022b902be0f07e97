"""Panoramic image features (sections 2.1 and 3.1 of the dissertation)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_panorama": ["PanoramaFeatures"],
        "_unwrap": [
            "unwrap_panorama",
            "wrap_panorama",
            "unwrap_maps",
            "wrap_maps",
            "estimate_mirror_geometry",
            "read_ocam_calib",
        ],
        "_steerable_pyramid": ["steerable_pyramid", "reconstruct_steerable_pyramid"],
    },
)
