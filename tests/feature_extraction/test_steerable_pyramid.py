"""Frequency-domain steerable pyramid: tight frame and orientation selectivity."""

import numpy as np
import pytest

from sklearn_predmodels.feature_extraction import (
    reconstruct_steerable_pyramid,
    steerable_pyramid,
)


def _energy(pyr):
    return (
        np.sum(pyr["highpass"] ** 2)
        + sum(np.sum(b**2) for b in pyr["bands"])
        + np.sum(pyr["lowpass"] ** 2)
    )


@pytest.mark.parametrize(
    "shape, height, n_orientations",
    [
        ((128, 128), 4, 6),
        ((64, 256), 4, 6),
        ((33, 47), 3, 4),
        ((5, 7), 2, 2),
        ((2, 2), 1, 1),
    ],
)
def test_tight_frame_reconstruction_and_parseval(shape, height, n_orientations):
    rng = np.random.default_rng(0)
    image = rng.random(shape)
    pyr = steerable_pyramid(image, height, n_orientations)
    rec = reconstruct_steerable_pyramid(pyr)
    assert np.abs(rec - image).max() < 1e-10
    assert abs(_energy(pyr) - np.sum(image**2)) < 1e-10 * np.sum(image**2)


def test_random_shapes_are_tight():
    rng = np.random.default_rng(1)
    for _ in range(40):
        shape = tuple(int(v) for v in rng.integers(2, 70, 2))
        image = rng.normal(size=shape)
        pyr = steerable_pyramid(image, int(rng.integers(0, 5)), int(rng.integers(1, 8)))
        assert np.abs(reconstruct_steerable_pyramid(pyr) - image).max() < 1e-10


def test_batch_equals_one_by_one_and_shapes():
    images = np.random.default_rng(2).random((3, 32, 64))
    pyr = steerable_pyramid(images, 3, 6)
    assert [b.shape for b in pyr["bands"]] == [
        (3, 6, 32, 64),
        (3, 6, 16, 32),
        (3, 6, 8, 16),
    ]
    single = steerable_pyramid(images[1], 3, 6)
    for b_all, b_one in zip(pyr["bands"], single["bands"]):
        np.testing.assert_allclose(b_all[1], b_one, atol=1e-13)


def test_orientation_selectivity_on_gratings():
    # a grating whose wave vector points along orientation k peaks in band k
    n, K = 64, 6
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    for k in range(K):
        ang = np.pi * k / K
        image = np.cos(2 * np.pi * 0.18 * (xx * np.cos(ang) + yy * np.sin(ang)))
        pyr = steerable_pyramid(image, 2, K)
        energy = [np.sum(band**2) for band in pyr["bands"][0]]
        assert int(np.argmax(energy)) == k


def test_constant_image_lives_in_the_lowpass():
    pyr = steerable_pyramid(np.full((32, 32), 3.0), 3, 4)
    assert max(np.abs(b).max() for b in pyr["bands"]) < 1e-12
    assert np.abs(pyr["highpass"]).max() < 1e-12


def test_bad_input():
    with pytest.raises(ValueError, match="2 x 2"):
        steerable_pyramid(np.zeros((1, 5)))
    with pytest.raises(ValueError, match="NaN"):
        steerable_pyramid(np.full((4, 4), np.nan))
    with pytest.raises(TypeError):
        steerable_pyramid(np.zeros((4, 4), dtype=complex))
    pyr = steerable_pyramid(np.zeros((16, 16)), 2, 3)
    pyr["bands"][0] = pyr["bands"][0][:, :4]
    with pytest.raises(ValueError, match="does not fit"):
        reconstruct_steerable_pyramid(pyr)


def test_scales_and_orientations_must_be_ints():
    img = np.random.default_rng(0).random((16, 16))
    for kwargs in ({"height": 2.5}, {"height": "2"}, {"n_orientations": 3.0}):
        with pytest.raises(TypeError, match="must be an int"):
            steerable_pyramid(img, **kwargs)
    pyr = steerable_pyramid(img, np.int64(2), np.int32(3))
    assert [b.shape for b in pyr["bands"]] == [(3, 16, 16), (3, 8, 8)]


def test_boolean_images_are_taken_as_zero_one():
    mask = np.random.default_rng(1).random((16, 16)) > 0.5
    got = steerable_pyramid(mask, 2, 3)
    want = steerable_pyramid(mask.astype(float), 2, 3)
    np.testing.assert_array_equal(got["bands"][1], want["bands"][1])
    np.testing.assert_allclose(reconstruct_steerable_pyramid(got), mask, atol=1e-12)


def test_max_pyramid_height_matches_pyrtools_and_is_never_negative():
    from sklearn_predmodels.feature_extraction._steerable_pyramid import (
        max_pyramid_height,
    )

    assert max_pyramid_height((64, 256)) == 4  # the dissertation's 4 scales
    assert max_pyramid_height((8, 100)) == 1
    assert max_pyramid_height((4, 4)) == 0 and max_pyramid_height((2, 3)) == 0
