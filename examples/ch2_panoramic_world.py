"""Omnidirectional images and their global features (dissertation secs. 2.1, 2.4.1, 3.1).
======================================================================================

The dissertation unwraps donut-shaped omnidirectional images into panoramas (its Fig.
2.1 (a) -> (b)) and describes each by FFT magnitudes (128), a grey-level
histogram (156) and steerable-pyramid responses (72). It claims that

* the FFT magnitudes are not affected by the yaw angle (a column shift), and
* the features vary over the surveillance region, so that a position can be
  learned from them (Case 1: 207 images on a 7 x 2.7 m lattice, Table 2.1,
  where the SP features localise best).

This script:

1. renders the dissertation's Case 1 with :func:`~sklearn_predmodels.datasets.make_panoramic_world` (207 positions,
   480 x 480 donuts) and shows a donut, its panorama and the three feature
   families (Fig. ``ch2_panoramic_world.png``);
2. extracts the features with :class:`~sklearn_predmodels.feature_extraction.PanoramaFeatures` and checks the yaw
   invariance of the FFT family on rotated panoramas;
3. shows that the feature distance grows with the spatial distance, and
   localises held-out images by k-nearest neighbours in each feature space
   (a simple baseline: the GP maps of chapter 2 live in ``gaussian_process``);
4. unwraps the real omnidirectional photograph in
   ``../shared/data/localization/omni_example`` with its OCamCalib centre and
   estimated radii, re-wraps it and reports the PSNR of the ring
   (Fig. ``ch2_real_omni_unwrap.png``).

Quick mode (``SKLEARN_PREDMODELS_QUICK=1``): a 12 x 5 lattice of 240 x 240 donuts.
"""

import os
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.distance import pdist
from sklearn.model_selection import train_test_split
from sklearn.neighbors import KNeighborsRegressor
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from sklearn_predmodels.datasets import make_panoramic_world
from sklearn_predmodels.feature_extraction import (
    PanoramaFeatures,
    estimate_mirror_geometry,
    read_ocam_calib,
    steerable_pyramid,
    unwrap_panorama,
    wrap_panorama,
)

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURES = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))
# the real data folder: SKLEARN_PREDMODELS_DATA, else ../shared/data beside the checkout
OMNI = (
    Path(
        os.environ.get("SKLEARN_PREDMODELS_DATA")
        or Path(__file__).resolve().parents[2] / "shared" / "data"
    )
    / "localization"
)
OMNI = OMNI / "omni_example"

GRID = (12, 5) if QUICK else (23, 9)
IMAGE_SIZE = 240 if QUICK else 480
PANORAMA = (128, 512)
FAMILIES = ("fft", "hist", "sp")


def render_world():
    start = time.perf_counter()
    world = make_panoramic_world(grid_shape=GRID, image_size=IMAGE_SIZE, random_state=0)
    seconds = time.perf_counter() - start
    n = len(world.images)
    print(
        f"rendered {n} donuts of {IMAGE_SIZE}x{IMAGE_SIZE} on a {GRID[0]}x{GRID[1]} "
        f"lattice over {world.room_size[0]} x {world.room_size[1]} m "
        f"in {seconds:.1f} s ({n / seconds:.0f} images/s)"
    )
    return world


def extract(world):
    geometry = dict(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    )
    pf = PanoramaFeatures(FAMILIES, panorama_shape=PANORAMA, **geometry)
    start = time.perf_counter()
    feats = pf.fit_transform(world.images)
    seconds = time.perf_counter() - start
    names = pf.get_feature_names_out()
    print(
        f"features: {feats.shape[1]} per image "
        + ", ".join(f"{f} {sum(n.startswith(f) for n in names)}" for f in FAMILIES)
        + f" ({len(feats) / seconds:.0f} images/s)"
    )
    return pf, feats, names


def yaw_invariance(world):
    panos = unwrap_panorama(
        world.images[:10],
        world.center,
        world.inner_radius,
        world.outer_radius,
        PANORAMA,
    )
    pf = PanoramaFeatures(("fft",)).fit(panos)
    base = pf.transform(panos)
    worst = 0.0
    for shift in (4, 64, 256, 380):  # multiples of 512 / 128 columns
        rotated = np.roll(panos, shift, axis=2)
        worst = max(worst, np.abs(pf.transform(rotated) - base).max())
    scale = np.abs(base).max()
    print(
        f"FFT yaw invariance: max |change| {worst:.1e} (features up to {scale:.2f}) "
        f"-> dissertation's claim holds: {worst < 1e-9}"
    )
    return worst


def smoothness_and_localisation(world, feats, names):
    d_pos = pdist(world.positions)
    edges = [0.0, 0.75, 1.5, 2.5, 3.5, 5.0]
    print("mean standardised feature distance by spatial distance [m]:")
    print(
        "  family "
        + " ".join(f"{lo:.2f}-{hi:.2f}".rjust(9) for lo, hi in zip(edges, edges[1:]))
    )
    results = {}
    for family in FAMILIES:
        cols = np.array([n.startswith(family) for n in names])
        z = StandardScaler().fit_transform(feats[:, cols])
        d_feat = pdist(z) / np.sqrt(cols.sum())
        means = [
            d_feat[(d_pos >= lo) & (d_pos < hi)].mean()
            for lo, hi in zip(edges, edges[1:])
        ]
        print(f"  {family:6s} " + " ".join(f"{m:9.3f}" for m in means))
        results[family] = means
    print("localisation by 3-NN on 50% train / 50% test (RMSE [m], max error [m]):")
    idx = np.arange(len(feats))
    train, test = train_test_split(idx, test_size=0.5, random_state=0)
    rmse = {}
    for family in FAMILIES + ("all",):
        cols = np.array([family == "all" or n.startswith(family) for n in names])
        model = make_pipeline(StandardScaler(), KNeighborsRegressor(3))
        model.fit(feats[train][:, cols], world.positions[train])
        err = np.linalg.norm(
            model.predict(feats[test][:, cols]) - world.positions[test], axis=1
        )
        rmse[family] = float(np.sqrt(np.mean(err**2)))
        print(
            f"  {family:6s} {cols.sum():4d} features  RMSE {rmse[family]:.3f}  max {err.max():.3f}"
        )
    chance = np.linalg.norm(
        world.positions[test] - world.positions[train].mean(0), axis=1
    )
    print(f"  (predicting the mean position: RMSE {np.sqrt(np.mean(chance**2)):.3f})")
    best = min(FAMILIES, key=rmse.get)
    print(
        f"best single family: {best}; dissertation Table 2.1 (Case 1) found SP best -> "
        f"{'holds' if best == 'sp' else 'does not hold here'}"
    )
    return results, rmse


def figure_world(world, feats, names):
    import matplotlib.pyplot as plt

    i = len(world.images) // 2
    donut = world.images[i]
    pano = unwrap_panorama(
        donut, world.center, world.inner_radius, world.outer_radius, PANORAMA
    )
    fig = plt.figure(figsize=(13, 8))
    grid = fig.add_gridspec(3, 4)
    ax = fig.add_subplot(grid[0, 0])
    bounds = world.world["bounds"]
    ax.add_patch(
        plt.Rectangle(
            bounds[:2], bounds[2] - bounds[0], bounds[3] - bounds[1], fill=False
        )
    )
    for c, h, a in zip(
        world.world["box_center"],
        world.world["box_half_size"],
        world.world["box_angle"],
    ):
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * h
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        ax.fill(*(corners @ rot.T + c).T, color="0.6")
    ax.plot(*world.positions.T, ".", ms=3)
    ax.plot(*world.positions[i], "r*", ms=10)
    ax.set_aspect("equal")
    ax.set_title("floor plan and sites [m]")
    ax = fig.add_subplot(grid[0, 1])
    ax.imshow(donut, cmap="gray")
    ax.set_title("(a) donut image")
    ax.axis("off")
    ax = fig.add_subplot(grid[0, 2:])
    ax.imshow(pano, cmap="gray", aspect="auto")
    ax.set_title("(b) unwrapped panorama")
    ax.axis("off")
    small = cv2.resize(
        pano.astype(np.float64) / 255, (128, 128), interpolation=cv2.INTER_AREA
    )
    ax = fig.add_subplot(grid[1, 0])
    ax.imshow(small, cmap="gray")
    ax.set_title("(c) 128 x 128 grey")
    ax.axis("off")
    ax = fig.add_subplot(grid[1, 1])
    ax.imshow(np.log1p(np.abs(np.fft.fftshift(np.fft.fft2(small)))), cmap="magma")
    ax.set_title("(d) |FFT| (log)")
    ax.axis("off")
    pyr = steerable_pyramid(cv2.resize(small, (256, 64)), 4, 6)
    ax = fig.add_subplot(grid[1, 2:])
    ax.imshow(np.abs(pyr["bands"][1][2]), cmap="gray", aspect="auto")
    ax.set_title("steerable pyramid: |band| at scale 2, orientation 3")
    ax.axis("off")
    for k, family in enumerate(FAMILIES):
        cols = np.array([n.startswith(family) for n in names])
        ax = fig.add_subplot(grid[2, k])
        ax.plot(feats[i, cols])
        ax.set_title(f"{family} features ({cols.sum()})")
    ax = fig.add_subplot(grid[2, 3])
    ax.set_title("hist_60 over the sites")
    col = list(names).index("hist_60")
    ax.scatter(*world.positions.T, c=feats[:, col], s=12)
    ax.set_aspect("equal")
    fig.tight_layout()
    FIGURES.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURES / "ch2_panoramic_world.png", dpi=80)
    plt.close(fig)


def real_photograph():
    if not (OMNI / "example.jpg").exists():
        print(f"real photograph not found under {OMNI}: skipped")
        return None
    import matplotlib.pyplot as plt

    calib = read_ocam_calib(OMNI / "calib_results.txt")
    image = cv2.imread(str(OMNI / "example.jpg"))
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    cx, cy = calib["center"]
    center = (cx + calib["crop"][0], cy)  # calibrated on the photo cropped left/right
    _, inner, outer = estimate_mirror_geometry(grey, center=center)
    roi_outer, roi_inner = calib["roi_radii"]
    print(
        f"real photo {grey.shape[1]}x{grey.shape[0]}: centre from OCamCalib "
        f"({center[0]:.1f}, {center[1]:.1f}); estimated radii {inner:.0f} / {outer:.0f} px "
        f"(calibration ROI {roi_inner:.0f} / {roi_outer:.0f})"
    )
    shape = (int(outer - inner) + 1, int(2 * np.pi * outer))
    pano = unwrap_panorama(image[..., ::-1], center, inner, outer, shape)
    pano_grey = unwrap_panorama(grey, center, inner, outer, shape)
    back, ring = wrap_panorama(
        pano_grey, center, inner, outer, grey.shape, return_mask=True
    )
    err = back[ring].astype(float) - grey[ring]
    psnr = 10 * np.log10(255.0**2 / np.mean(err**2))
    print(f"unwrap -> re-wrap of the ring: PSNR {psnr:.1f} dB (target >= 25 dB)")
    fig, axes = plt.subplots(2, 1, figsize=(12, 7), height_ratios=[2, 1])
    axes[0].imshow(image[..., ::-1])
    for r in (inner, outer):
        axes[0].add_patch(plt.Circle(center, r, fill=False, color="r"))
    axes[0].set_title("real omnidirectional photograph (pyomniunwarp example)")
    axes[1].imshow(pano)
    axes[1].set_title("unwrapped panorama")
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    FIGURES.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURES / "ch2_real_omni_unwrap.png", dpi=70)
    plt.close(fig)
    return psnr


def main():
    world = render_world()
    _, feats, names = extract(world)
    yaw_invariance(world)
    smoothness_and_localisation(world, feats, names)
    figure_world(world, feats, names)
    real_photograph()
    print(f"figures in {FIGURES.resolve()}")


if __name__ == "__main__":
    main()
