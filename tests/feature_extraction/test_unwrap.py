"""Donut <-> panorama mapping and mirror-geometry estimation (dissertation sec. 2.1)."""

import cv2
import numpy as np
import pytest
from _paths import shared_data

from sklearn_predmodels.feature_extraction import (
    estimate_mirror_geometry,
    read_ocam_calib,
    unwrap_panorama,
    wrap_panorama,
)


def _analytic_donut(shape, center, inner, outer):
    """Donut whose value is an analytic function of (r, theta)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    r = np.hypot(xx - center[0], yy - center[1])
    th = np.arctan2(yy - center[1], xx - center[0])
    img = 100.0 + 40.0 * np.cos(3 * th) + 0.5 * r
    img[(r < inner) | (r > outer)] = 0.0
    return img


def test_unwrap_matches_the_analytic_polar_function():
    center, inner, outer = (80.3, 70.6), 20.0, 65.0
    donut = _analytic_donut((150, 170), center, inner, outer)
    pano = unwrap_panorama(donut, center, inner, outer, (30, 180))
    radius = outer - (outer - inner) * np.arange(30) / 29
    theta = 2 * np.pi * np.arange(180) / 180
    expected = 100.0 + 40.0 * np.cos(3 * theta)[None, :] + 0.5 * radius[:, None]
    # interior rows (the edge rows mix with the zero outside the ring)
    err = np.abs(pano[1:-1] - expected[1:-1])
    assert err.max() < 0.5


def test_unwrap_equals_opencv_warp_polar():
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.random((121, 131)).astype(np.float32), (7, 7), 2)
    center, max_r, n_r, n_a = (64.0, 58.0), 55.0, 40, 200
    polar = cv2.warpPolar(
        img, (n_r, n_a), center, max_r, cv2.INTER_LINEAR + cv2.WARP_FILL_OUTLIERS
    )
    pano = unwrap_panorama(img, center, 0.0, max_r * (n_r - 1) / n_r, (n_r, n_a))
    np.testing.assert_allclose(pano, polar.T[::-1, :], atol=2e-3)


def test_wrap_then_unwrap_round_trip():
    rng = np.random.default_rng(1)
    pano = cv2.GaussianBlur(rng.random((40, 256)), (0, 0), 4.0)
    center, inner, outer = (99.5, 99.5), 30.0, 95.0
    donut = wrap_panorama(pano, center, inner, outer, (200, 200))
    back = unwrap_panorama(donut, center, inner, outer, (40, 256))
    assert np.abs(back[2:-2] - pano[2:-2]).max() < 0.02


def test_batches_colour_and_dtype_are_kept():
    donuts = np.random.default_rng(2).integers(0, 255, (3, 60, 60, 3)).astype(np.uint8)
    pano = unwrap_panorama(donuts, (30, 30), 5, 28, (10, 40))
    assert pano.shape == (3, 10, 40, 3) and pano.dtype == np.uint8
    one = unwrap_panorama(donuts[1], (30, 30), 5, 28, (10, 40))
    np.testing.assert_array_equal(one, pano[1])
    before = donuts.copy()
    wrap_panorama(pano, (30, 30), 5, 28, (60, 60))
    np.testing.assert_array_equal(donuts, before)


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"inner_radius": 10, "outer_radius": 5}, ValueError),
        ({"center": (1,)}, TypeError),
        ({"panorama_shape": (0, 10)}, ValueError),
        ({"interpolation": "area"}, ValueError),
        ({"inner_radius": None}, TypeError),
        ({"outer_radius": "8"}, TypeError),
        ({"panorama_shape": (4.5, 8)}, TypeError),
        ({"panorama_shape": (4, 8, 2)}, TypeError),
        ({"panorama_shape": (40000, 8)}, ValueError),
    ],
)
def test_unwrap_rejects_bad_arguments(kwargs, error):
    args = dict(center=(10, 10), inner_radius=2, outer_radius=8, panorama_shape=(4, 8))
    args.update(kwargs)
    with pytest.raises(error, match="radius|radii|panorama_shape|interpolation|center"):
        unwrap_panorama(np.zeros((20, 20)), **args)


def test_whole_float_shapes_are_accepted():
    out = unwrap_panorama(np.ones((20, 20)), (10, 10), 2, 8, (4.0, np.int64(8)))
    assert out.shape == (4, 8)


def test_empty_batches_and_bad_fill_raise_clearly():
    with pytest.raises(ValueError, match="images is empty"):
        unwrap_panorama(np.zeros((0, 20, 20)), (10, 10), 2, 8, (4, 8))
    with pytest.raises(ValueError, match="panoramas is empty"):
        wrap_panorama(np.zeros((0, 4, 8)), (10, 10), 2, 8, (20, 20))
    pano = np.full((4, 8), 9, dtype=np.uint8)
    for fill in (300, -1, np.nan):
        with pytest.raises(ValueError, match="does not fit the panoramas' dtype uint8"):
            wrap_panorama(pano, (10, 10), 2, 8, (20, 20), fill=fill)
    with pytest.raises(TypeError, match="fill must be a real number"):
        wrap_panorama(pano, (10, 10), 2, 8, (20, 20), fill="0")
    # a float fill on float panoramas is fine, NaN included
    out = wrap_panorama(pano.astype(float), (10, 10), 2, 8, (20, 20), fill=np.nan)
    assert np.isnan(out[0, 0]) and out[10, 15] == 9.0


def test_estimate_geometry_rejects_bad_input():
    donut = wrap_panorama(np.full((8, 64), 200, np.uint8), (30, 30), 8, 25, (60, 60))
    with pytest.raises(ValueError, match="NaN or infinity"):
        estimate_mirror_geometry(np.where(donut > 0, np.nan, 0.0))
    with pytest.raises(ValueError, match="lies outside the 60 x 60 image"):
        estimate_mirror_geometry(donut, center=(500, 30))
    with pytest.raises(ValueError, match="images is empty"):
        estimate_mirror_geometry(np.zeros((0, 60, 60)))
    with pytest.raises(ValueError, match="smooth must be"):
        estimate_mirror_geometry(donut, smooth=-1.0)
    (cx, cy), r0, r1 = estimate_mirror_geometry(donut, center=(30, 30))
    assert (cx, cy) == (30.0, 30.0) and abs(r1 - 25) <= 2


def test_estimate_geometry_of_a_synthetic_donut():
    rng = np.random.default_rng(3)
    pano = rng.integers(90, 255, size=(3, 50, 300)).astype(np.uint8)
    donuts = wrap_panorama(pano, (110.0, 95.0), 30, 88, (200, 220))
    (cx, cy), r0, r1 = estimate_mirror_geometry(donuts)
    assert abs(cx - 110) < 1.5 and abs(cy - 95) < 1.5
    assert abs(r0 - 30) < 2.5 and abs(r1 - 88) < 2.5


def _real_photo():
    folder = shared_data("localization", "omni_example")
    calib = read_ocam_calib(folder / "calib_results.txt")
    img = cv2.imread(str(folder / "example.jpg"), cv2.IMREAD_GRAYSCALE)
    cx, cy = calib["center"]
    cx += calib["crop"][0]  # the calibration image is the photo cropped left/right
    return img, (cx, cy), calib


def test_real_photo_radii_match_the_calibration_roi():
    img, center, calib = _real_photo()
    outer_ref, inner_ref = calib["roi_radii"]
    _, inner, outer = estimate_mirror_geometry(img, center=center)
    assert abs(outer - outer_ref) / outer_ref < 0.03
    assert abs(inner - inner_ref) / inner_ref < 0.05
    (cx, cy), _, _ = estimate_mirror_geometry(img)
    assert np.hypot(cx - center[0], cy - center[1]) < 15


def test_real_photo_unwrap_rewrap_psnr():
    img, center, calib = _real_photo()
    outer, inner = calib["roi_radii"]
    n_cols = int(2 * np.pi * outer)
    pano = unwrap_panorama(img, center, inner, outer, (int(outer - inner) + 1, n_cols))
    back, ring = wrap_panorama(pano, center, inner, outer, img.shape, return_mask=True)
    err = back[ring].astype(float) - img[ring]
    psnr = 10 * np.log10(255.0**2 / np.mean(err**2))
    assert psnr >= 25.0
