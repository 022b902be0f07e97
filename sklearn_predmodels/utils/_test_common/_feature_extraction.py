"""Common-test settings for the panoramic feature extractor (dissertation secs. 2.1, 3.1)."""

import numpy as np

from ._spec import EstimatorSpec


def make_panorama_rows(random_state=0, n_samples=40):
    """Small smooth panoramas (12 x 48) as rows, with a target that they encode.

    A bright vertical bar at an elevation that depends on ``y`` over a noisy
    background: the histogram and pyramid features see ``y``.
    """
    rng = np.random.default_rng(random_state)
    y = rng.uniform(0.0, 1.0, n_samples)
    rows = np.arange(12)[None, :, None]
    centre = 2.0 + 8.0 * y[:, None, None]
    images = np.exp(-0.5 * ((rows - centre) / 1.5) ** 2) * np.ones((1, 1, 48))
    images = 0.2 + 0.6 * images + 0.02 * rng.normal(size=images.shape)
    return images.reshape(n_samples, -1), y


# small settings keep the ~40 checks fast; the families and their sizes are the
# same code as the defaults
_FAST = {
    "image_shape": None,
    "fft_size": 16,
    "n_fft": 6,
    "n_bins": 12,
    "sp_scales": 2,
    "sp_orientations": 4,
    "sp_shape": (12, 32),
}

SPECS = {
    "PanoramaFeatures": EstimatorSpec(
        init_params=_FAST,
        grid={"n_bins": [8, 12]},
        make_data=make_panorama_rows,
    ),
}
