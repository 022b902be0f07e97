"""The omnidirectional-camera world simulator (dissertation secs. 2.4, 3.4-3.5)."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist
from sklearn.preprocessing import StandardScaler

from sklearn_predmodels.datasets import make_panoramic_world
from sklearn_predmodels.datasets._world_render import build_world, render_panorama
from sklearn_predmodels.feature_extraction import (
    PanoramaFeatures,
    estimate_mirror_geometry,
)


def test_default_grid_is_the_case_1_lattice():
    # image_size small for speed; the lattice is the default one
    data = make_panoramic_world(image_size=32, sensor_noise=0.0, random_state=0)
    assert data.positions.shape == (207, 2) and data.grid_shape == (23, 9)
    assert data.images.shape == (207, 32, 32) and data.images.dtype == np.uint8
    np.testing.assert_allclose(data.positions.min(axis=0), [0.0, 0.0])
    np.testing.assert_allclose(data.positions.max(axis=0), [7.0, 2.7])
    steps = np.diff(np.unique(data.positions[:, 0]))
    np.testing.assert_allclose(steps, 7.0 / 22)
    np.testing.assert_array_equal(data.recorded_positions, data.positions)
    assert data.controls.shape == (207, 3) and data.times.shape == (207,)


def test_n_positions_truncates_a_lattice():
    data = make_panoramic_world(n_positions=10, image_size=32, random_state=0)
    assert len(data.images) == 10


def test_deterministic_and_seed_dependent():
    kw = dict(grid_shape=(3, 2), image_size=64, occluders=2, illumination_change=0.2)
    a = make_panoramic_world(random_state=5, **kw)
    b = make_panoramic_world(random_state=5, **kw)
    c = make_panoramic_world(random_state=6, **kw)
    np.testing.assert_array_equal(a.images, b.images)
    assert np.abs(a.images.astype(int) - c.images).mean() > 5


def test_donut_geometry_is_recoverable():
    data = make_panoramic_world(grid_shape=(3, 2), image_size=240, random_state=1)
    ring = np.hypot(
        *(np.mgrid[0:240, 0:240][::-1] - np.array(data.center)[:, None, None])
    )
    outside = (ring > data.outer_radius + 1) | (ring < data.inner_radius - 1)
    assert np.all(data.images[:, outside] == 0)
    (cx, cy), r0, r1 = estimate_mirror_geometry(data.images)
    assert abs(cx - data.center[0]) < 1.5 and abs(cy - data.center[1]) < 1.5
    assert abs(r0 - data.inner_radius) < 2.5 and abs(r1 - data.outer_radius) < 2.5


def _integrate(x0, controls, model, wheelbase=None):
    states = [np.asarray(x0, float)]
    for u, eta, dt in controls[:-1]:
        x, y, psi = states[-1]
        dpsi = dt * (eta if model == "unicycle" else u * np.tan(eta) / wheelbase)
        states.append(
            np.array([x + dt * u * np.cos(psi), y + dt * u * np.sin(psi), psi + dpsi])
        )
    return np.array(states)


@pytest.mark.parametrize("model", ["unicycle", "bicycle"])
def test_route_controls_reproduce_the_positions_by_eq_3_9(model):
    data = make_panoramic_world(
        "route",
        motion_model=model,
        n_steps=60,
        image_size=32,
        motion_noise=0.0,
        random_state=2,
    )
    x0 = [*data.positions[0], data.headings[0]]
    states = _integrate(x0, data.controls, model, data.wheelbase)
    np.testing.assert_allclose(states[:, :2], data.positions, atol=1e-9)
    assert (data.wheelbase is not None) == (model == "bicycle")
    np.testing.assert_allclose(data.times, 0.5 * np.arange(60))
    # the route stays in (or just around) the surveillance area and moves
    assert np.all(data.positions > -0.3) and np.all(
        data.positions < np.array([7.3, 3.0])
    )
    assert np.linalg.norm(np.diff(data.positions, axis=0), axis=1).sum() > 5


def test_motion_noise_makes_dead_reckoning_drift():
    data = make_panoramic_world("route", n_steps=80, image_size=32, random_state=3)
    states = _integrate(
        [*data.positions[0], data.headings[0]], data.controls, "unicycle"
    )
    drift = np.linalg.norm(states[:, :2] - data.positions, axis=1)
    assert drift[-1] > 0.1 and drift[:5].max() < drift[-20:].mean()


def test_position_noise_is_the_requested_sd():
    data = make_panoramic_world(image_size=32, position_noise=0.3048, random_state=4)
    err = data.recorded_positions - data.positions
    assert abs(err.std() - 0.3048) < 0.04
    assert abs(err.mean()) < 0.05


def test_yaw_rotation_is_a_column_shift():
    rng = np.random.default_rng(0)
    world = build_world(rng, (7.0, 2.7))
    shape, elev = (40, 160), (np.deg2rad(-50), np.deg2rad(40))
    base = render_panorama(world, (2.0, 1.0), 0.0, shape, elev)
    turned = render_panorama(world, (2.0, 1.0), 2 * np.pi * 13 / 160, shape, elev)
    np.testing.assert_allclose(turned, np.roll(base, -13, axis=1), atol=1e-5)


def test_yaw_modes_and_textures():
    kw = dict(grid_shape=(2, 2), image_size=64, random_state=0)
    fixed = make_panoramic_world(yaw="fixed", **kw)
    rand = make_panoramic_world(yaw="random", **kw)
    assert np.all(fixed.camera_yaws == 0) and np.ptp(rand.camera_yaws) > 0
    white = make_panoramic_world(textures=[np.full((8, 8), 255, np.uint8)], **kw)
    assert white.images.mean() > fixed.images.mean()


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"layout": "spiral"}, ValueError),
        ({"motion_model": "tank"}, ValueError),
        ({"image_size": 8}, ValueError),
        ({"image_size": 64.0}, TypeError),
        ({"yaw": "heading"}, ValueError),
        ({"yaw": "sideways"}, ValueError),
        ({"sensor_noise": -1.0}, ValueError),
        ({"room_size": (7.0, -1.0)}, ValueError),
        ({"textures": []}, ValueError),
        ({"grid_shape": (2, 2), "n_positions": 5}, ValueError),
    ],
)
def test_bad_arguments(kwargs, error):
    with pytest.raises(error):
        make_panoramic_world(**kwargs)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"n_positions": 0}, ValueError, "n_positions must be >= 1"),
        ({"n_positions": -3}, ValueError, "n_positions must be >= 1"),
        ({"n_positions": 2.5}, TypeError, "n_positions must be an int"),
        ({"grid_shape": (2.5, 2)}, TypeError, "grid_shape must be a pair of ints"),
        ({"room_size": (np.inf, 2.0)}, ValueError, "room_size must be finite"),
        ({"room_size": (7000.0, 2700.0)}, ValueError, "too large for the renderer"),
        ({"elevation_range": (-50, 0, 40)}, TypeError, "elevation_range"),
        ({"render_shape": (0, 8)}, ValueError, "render_shape must be positive"),
        ({"render_shape": (8, 4.5)}, TypeError, "render_shape must be a pair"),
        ({"yaw": True}, TypeError, "yaw must be"),
        ({"textures": [np.full((8, 8), np.nan)]}, ValueError, "NaN"),
        ({"textures": [np.array([["a"]])]}, TypeError, "numeric image"),
        ({"textures": np.zeros((8, 8))}, TypeError, "list of images"),
        ({"layout": "route", "n_steps": True}, ValueError, "n_steps"),
        ({"layout": "route", "motion_noise": (0.1, 0.1)}, ValueError, "3 numbers"),
    ],
)
def test_bad_arguments_are_named(kwargs, error, match):
    # each used to pass silently, or fail with a numpy / OpenCV / MemoryError
    sites = {} if kwargs.get("layout") == "route" else {"grid_shape": (2, 2)}
    with pytest.raises(error, match=match):
        make_panoramic_world(**{"image_size": 32, **sites, **kwargs})


def test_a_room_of_tens_of_metres_still_renders():
    data = make_panoramic_world(
        room_size=(60.0, 25.0), grid_shape=(2, 1), image_size=32, random_state=0
    )
    assert data.images.shape == (2, 32, 32) and data.images.max() > 0


def test_features_vary_smoothly_with_position():
    """Nearby sites look alike, distant ones differ (the premise of ch. 2-3)."""
    data = make_panoramic_world(grid_shape=(12, 5), image_size=160, random_state=0)
    pf = PanoramaFeatures(
        features=("hist", "sp"),
        center=data.center,
        inner_radius=data.inner_radius,
        outer_radius=data.outer_radius,
        panorama_shape=(64, 256),
    )
    feats = StandardScaler().fit_transform(pf.fit_transform(data.images))
    d_feat, d_pos = pdist(feats), pdist(data.positions)
    means = [
        d_feat[(d_pos >= lo) & (d_pos < lo + 0.75)].mean()
        for lo in (0.0, 0.75, 1.5, 2.25, 3.0)
    ]
    assert all(np.diff(means) > 0), means
    assert means[0] < 0.75 * means[-1]
    assert np.corrcoef(d_pos[d_pos < 3], d_feat[d_pos < 3])[0, 1] > 0.4


def test_occluders_and_illumination_change_the_images_only_partly():
    kw = dict(grid_shape=(3, 2), image_size=96, sensor_noise=0.0, random_state=7)
    clean = make_panoramic_world(**kw)
    people = make_panoramic_world(occluders=3, **kw)
    np.testing.assert_array_equal(clean.positions, people.positions)
    changed = np.mean(clean.images != people.images)
    assert 0.005 < changed < 0.5
    lit = make_panoramic_world(illumination_change=0.4, **kw)
    spread = lit.images.reshape(6, -1).mean(1).std()
    assert spread > 2 * clean.images.reshape(6, -1).mean(1).std()


def test_obstacles_that_do_not_fit_are_reported():
    with pytest.warns(UserWarning, match="only 0 of the n_obstacles=3 boxes fit"):
        data = make_panoramic_world(
            grid_shape=(1, 1), image_size=32, n_obstacles=3, margin=0.3, random_state=0
        )
    assert len(data.world["box_height"]) == 0
