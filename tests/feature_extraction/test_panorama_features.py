"""PanoramaFeatures: the dissertation's FFT, histogram, steerable-pyramid and BoW features."""

import pickle

import numpy as np
import pytest

from sklearn_predmodels.datasets import make_panoramic_world
from sklearn_predmodels.feature_extraction import (
    PanoramaFeatures,
    steerable_pyramid,
    unwrap_panorama,
)


@pytest.fixture(scope="module")
def world():
    return make_panoramic_world(grid_shape=(4, 3), image_size=200, random_state=0)


def _panoramas(n=4, shape=(128, 512), seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((n,) + shape)


def test_fft_equals_numpy_fft2_axes():
    pano = _panoramas(3, (128, 128))
    feats = PanoramaFeatures(features=("fft",)).fit_transform(pano)
    F = np.abs(np.fft.fft2(pano))
    expected = np.hstack([F[:, 1:65, 0], F[:, 0, 1:65]])
    np.testing.assert_allclose(feats, expected, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize(
    "shape", [(128, 128), (128, 512), (64, 256), (50, 301), (40, 90)]
)
def test_fft_is_invariant_to_yaw(shape):
    """Any circular column shift, also not a multiple of width / fft_size."""
    pano = _panoramas(2, shape, seed=1)
    pf = PanoramaFeatures(features=("fft",)).fit(pano)
    base = pf.transform(pano)
    for shift in (1, 3, 7, shape[1] // 2, shape[1] - 1):
        rotated = np.roll(pano, shift, axis=2)
        np.testing.assert_allclose(pf.transform(rotated), base, rtol=0, atol=1e-9)


@pytest.mark.parametrize("shape", [(128, 512), (256, 128), (64, 64)])
def test_fft_of_band_limited_images_gives_the_amplitudes(shape):
    """Spectral resize: a cosine of amplitude a gives |F| = a fft_size**2 / 2 at any size."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w]
    pano = (
        0.5
        + 0.2 * np.cos(2 * np.pi * 3 * x / w + 0.4)
        + 0.1 * np.cos(2 * np.pi * 5 * y / h)
    )[None]
    feats = PanoramaFeatures(features=("fft",)).fit_transform(pano)[0]
    expected = np.zeros(128)
    expected[5 - 1] = 0.05 * 128**2  # |F(5, 0)|
    expected[64 + 3 - 1] = 0.1 * 128**2  # |F(0, 3)|
    np.testing.assert_allclose(feats, expected, atol=1e-8)


def test_hist_equals_numpy_histogram():
    pano = _panoramas(3, (40, 90), seed=2)
    feats = PanoramaFeatures(features=("hist",)).fit_transform(pano)
    for row, image in zip(feats, pano):
        counts, _ = np.histogram(image, bins=156, range=(0.0, 1.0))
        np.testing.assert_allclose(row, counts / image.size)
    np.testing.assert_allclose(feats.sum(axis=1), 1.0)


def test_uint8_images_are_on_the_255_scale():
    rng = np.random.default_rng(3)
    img8 = rng.integers(0, 256, (2, 30, 60)).astype(np.uint8)
    pf = PanoramaFeatures(features=("hist", "fft"), fft_size=32, n_fft=8)
    a = pf.fit_transform(img8)
    b = pf.fit_transform(img8 / 255.0)
    # uint8 images give float32 features (computed in float64, then cast)
    assert a.dtype == np.float32 and b.dtype == np.float64
    np.testing.assert_array_equal(a, b.astype(np.float32))


def test_sp_features_are_thirds_of_the_pyramid_bands():
    pano = _panoramas(2, (64, 256), seed=4)
    feats = PanoramaFeatures(features=("sp",)).fit_transform(pano)
    assert feats.shape == (2, 72)
    pyr = steerable_pyramid(pano[1], 4, 6)
    band = pyr["bands"][1][3]  # scale 2, orientation 4
    rows = np.array_split(np.abs(band), 3, axis=0)
    expected = [r.mean() for r in rows]
    names = list(PanoramaFeatures(features=("sp",)).fit(pano).get_feature_names_out())
    idx = [names.index(f"sp_s2_o4_{t}") for t in ("top", "mid", "bot")]
    np.testing.assert_allclose(feats[1, idx], expected, rtol=1e-12)


def test_feature_names_and_order():
    pano = _panoramas(2, (64, 128))
    pf = PanoramaFeatures(features=("hist", "fft", "sp")).fit(pano)
    names = pf.get_feature_names_out()
    assert len(names) == 156 + 128 + 72 == pf.transform(pano).shape[1]
    assert names[0] == "hist_1" and names[16] == "hist_17"
    assert names[156] == "fft_row_1" and names[156 + 64] == "fft_col_1"
    assert "sp_s2_o4_top" in names


def test_unwrap_inside_equals_unwrap_outside(world):
    geo = dict(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    )
    inside = PanoramaFeatures(**geo).fit_transform(world.images)
    panos = unwrap_panorama(world.images, panorama_shape=(128, 512), **geo)
    outside = PanoramaFeatures().fit_transform(panos)
    np.testing.assert_allclose(inside, outside, atol=1e-12)


def test_rows_with_image_shape_colour_and_batches_agree():
    rng = np.random.default_rng(5)
    rgb = rng.random((5, 24, 48, 3))
    grey = rgb @ np.array([0.299, 0.587, 0.114])
    kw = dict(fft_size=16, n_fft=6, sp_shape=(24, 48), sp_scales=3)
    a = PanoramaFeatures(**kw).fit_transform(rgb)
    b = PanoramaFeatures(**kw).fit_transform(grey)
    c = PanoramaFeatures(image_shape=(24, 48, 3), **kw).fit_transform(
        rgb.reshape(5, -1)
    )
    d = PanoramaFeatures(n_jobs=2, batch_size=2, **kw).fit_transform(rgb)
    np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(a, c, atol=1e-12)
    np.testing.assert_array_equal(a, d)


def test_tiny_rows_work_and_input_is_not_modified():
    X = np.random.default_rng(6).normal(size=(7, 3))
    before = X.copy()
    out = PanoramaFeatures().fit_transform(X)
    assert out.shape == (7, 356) and np.all(np.isfinite(out))
    np.testing.assert_array_equal(X, before)


def test_bow_codebook_is_learned_and_reproducible(world):
    geo = dict(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    )
    geo["panorama_shape"] = (64, 256)
    pf = PanoramaFeatures(features=("bow",), n_words=12, random_state=0, **geo)
    a = pf.fit_transform(world.images)
    assert pf.codebook_.shape == (12, 256)
    # uint8 images: float32 histograms of visual words
    assert a.dtype == np.float32
    np.testing.assert_allclose(a.sum(axis=1), 1.0, rtol=1e-6)
    b = PanoramaFeatures(features=("bow",), n_words=12, random_state=0, **geo)
    np.testing.assert_array_equal(b.fit_transform(world.images), a)
    restored = pickle.loads(pickle.dumps(pf))
    np.testing.assert_array_equal(restored.transform(world.images), a)
    assert pf.get_feature_names_out()[8] == "bow_9"


def test_bow_with_sift_descriptors(world):
    """descriptor="sift" (OpenCV's free SIFT, 128-D): codebook and word histograms."""
    geo = dict(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
        panorama_shape=(64, 256),
    )
    kw = dict(features=("bow",), n_words=8, random_state=0, **geo)
    sift = PanoramaFeatures(descriptor="sift", **kw)
    a = sift.fit_transform(world.images)
    assert sift.codebook_.shape == (8, 128)
    np.testing.assert_allclose(a.sum(axis=1), 1.0)
    # reproducible, and a different vocabulary from ORB's binary descriptors
    again = PanoramaFeatures(descriptor="sift", **kw).fit_transform(world.images)
    np.testing.assert_array_equal(again, a)
    orb = PanoramaFeatures(descriptor="orb", **kw).fit(world.images)
    assert orb.codebook_.shape == (8, 256)


def test_bow_with_too_few_descriptors_raises():
    with pytest.raises(ValueError, match="descriptors"):
        PanoramaFeatures(features=("bow",), n_words=5).fit(np.zeros((3, 20, 20)))


@pytest.mark.parametrize(
    "params, match",
    [
        ({"features": ("fft", "colour")}, "unknown feature"),
        ({"features": ("fft", "fft")}, "duplicates"),
        ({"features": ()}, "at least one"),
        ({"n_fft": 128}, "smaller than fft_size"),
        ({"center": (10, 10)}, "inner_radius"),
        ({"inner_radius": 3}, "need center"),
        ({"sp_shape": (8, 8)}, "too small"),
        ({"image_shape": (5, 5)}, "pixels"),
    ],
)
def test_bad_settings_raise(params, match):
    with pytest.raises(ValueError, match=match):
        PanoramaFeatures(**params).fit(np.zeros((2, 30)))


def test_transform_checks_the_image_shape():
    pf = PanoramaFeatures(fft_size=16, n_fft=4).fit(np.zeros((2, 20, 30)))
    with pytest.raises(ValueError, match=r"images of shape \(20, 31\) but fit saw"):
        pf.transform(np.zeros((2, 20, 31)))
    # a different height used to be reported as "X has 10 features"
    with pytest.raises(ValueError, match=r"images of shape \(10, 30\) but fit saw"):
        pf.transform(np.zeros((2, 10, 30)))
    with pytest.raises(ValueError, match=r"images of shape \(20, 30, 3\)"):
        pf.transform(np.zeros((2, 20, 30, 3)))


def test_a_list_of_images_of_mixed_sizes_raises_clearly():
    small, large = np.zeros((20, 30)), np.zeros((20, 40))
    pf = PanoramaFeatures(fft_size=16, n_fft=4, sp_shape=(24, 32), sp_scales=2)
    with pytest.raises(ValueError, match="must all have the same shape"):
        pf.fit([small, large])
    same = pf.fit_transform([small, small + 0.5])
    np.testing.assert_array_equal(same, pf.transform(np.stack([small, small + 0.5])))
    with pytest.raises(ValueError, match="must all have the same shape"):
        pf.transform([small, large])


@pytest.mark.parametrize(
    "image_shape, match",
    [((5.5, 6), "must hold ints"), (("5", 6), "must hold ints"), ((5, 6, 2), "1, 3")],
)
def test_image_shape_must_be_ints(image_shape, match):
    with pytest.raises((TypeError, ValueError), match=match):
        PanoramaFeatures(image_shape=image_shape).fit(np.zeros((2, 60)))


def test_two_channel_images_are_named_in_the_error():
    with pytest.raises(ValueError, match="C = 1, 3 or 4 channels"):
        PanoramaFeatures().fit(np.zeros((2, 8, 8, 2)))


def test_tiny_images_and_many_bins_keep_the_feature_count():
    # every family resizes or bins a fixed number of values, so a 2 x 3 image
    # still gives n_features_out_ features, named consistently
    tiny = np.random.default_rng(7).random((3, 2, 3))
    pf = PanoramaFeatures(features=("hist", "sp", "fft"), n_bins=500).fit(tiny)
    out = pf.transform(tiny)
    names = pf.get_feature_names_out()
    assert out.shape == (3, 500 + 72 + 128) == (3, pf.n_features_out_)
    assert len(names) == pf.n_features_out_ and names[-1] == "fft_col_64"
    np.testing.assert_allclose(out[:, :500].sum(axis=1), 1.0)
    assert np.all(np.count_nonzero(out[:, :500], axis=1) <= 6)


def test_uint8_grey_and_float_colour_give_the_same_features():
    rng = np.random.default_rng(8)
    grey8 = rng.integers(0, 256, size=(2, 24, 64)).astype(np.uint8)
    rgb = np.repeat(grey8[..., None] / 255.0, 3, axis=-1).astype(np.float32)
    kw = dict(fft_size=16, n_fft=6, sp_shape=(24, 64), sp_scales=3, n_bins=32)
    a = PanoramaFeatures(**kw).fit_transform(grey8)
    b = PanoramaFeatures(**kw).fit_transform(rgb)
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_sp_shape_too_narrow_names_the_columns():
    with pytest.raises(ValueError, match="and 8 columns"):
        PanoramaFeatures(sp_shape=(24, 4)).fit(np.zeros((2, 30)))
