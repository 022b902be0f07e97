"""Demo: panoramic image features on the simulated world (dissertation 2.1, 3.1)."""

import time

import numpy as np


def run(quick=True):
    """Render a small world, extract FFT/histogram/SP features, localise by 3-NN.

    Returns the headline numbers: images, feature count, render and feature
    throughput (images/s), the FFT yaw-invariance error and the 3-NN RMSE [m].
    """
    from sklearn.model_selection import train_test_split
    from sklearn.neighbors import KNeighborsRegressor
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from ..datasets import make_panoramic_world
    from ..feature_extraction import PanoramaFeatures, unwrap_panorama

    grid, size = ((10, 4), 200) if quick else ((23, 9), 480)
    start = time.perf_counter()
    world = make_panoramic_world(grid_shape=grid, image_size=size, random_state=0)
    render_rate = len(world.images) / (time.perf_counter() - start)
    geometry = dict(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    )
    pf = PanoramaFeatures(**geometry)
    start = time.perf_counter()
    feats = pf.fit_transform(world.images)
    feature_rate = len(feats) / (time.perf_counter() - start)
    panos = unwrap_panorama(world.images[:4], panorama_shape=(128, 512), **geometry)
    fft = PanoramaFeatures(("fft",)).fit(panos)
    yaw_error = float(
        np.abs(fft.transform(np.roll(panos, 64, axis=2)) - fft.transform(panos)).max()
    )
    train, test = train_test_split(np.arange(len(feats)), test_size=0.5, random_state=0)
    model = make_pipeline(StandardScaler(), KNeighborsRegressor(3))
    model.fit(feats[train], world.positions[train])
    err = np.linalg.norm(model.predict(feats[test]) - world.positions[test], axis=1)
    rmse = float(np.sqrt(np.mean(err**2)))
    print(
        f"{len(world.images)} donuts {size}x{size} rendered at {render_rate:.0f} images/s; "
        f"{feats.shape[1]} features (fft+hist+sp) at {feature_rate:.0f} images/s"
    )
    print(f"FFT features under a yaw rotation change by at most {yaw_error:.1e}")
    print(f"3-NN localisation from all features: RMSE {rmse:.2f} m (50% held out)")
    return {
        "n_images": len(world.images),
        "n_features": int(feats.shape[1]),
        "render_images_per_s": render_rate,
        "feature_images_per_s": feature_rate,
        "fft_yaw_error": yaw_error,
        "knn_rmse_m": rmse,
    }
