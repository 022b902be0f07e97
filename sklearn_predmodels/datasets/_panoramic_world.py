"""Simulated omnidirectional-camera data sets (dissertation 2.4, 3.5; eq. (3.9))."""

import math
import warnings
from numbers import Real
from typing import NamedTuple

import numpy as np
from sklearn.utils import Bunch

from ..feature_extraction import wrap_maps
from ..utils._memory import check_memory
from ._validation import (
    _TINY,
    _ArgumentTypeError,
    _check_array,
    _check_random_state,
    _check_scalar,
    _is_bool,
)
from ._world_render import (
    MAX_ATLAS_SIDE,
    PIXELS_PER_METRE,
    atlas_shape,
    build_world,
    render_panorama,
)

# the floor and ceiling textures are (Lx + 2 margin) (Ly + 2 margin) ppm^2 pixels
_MAX_TEXTURE_PIXELS = 16e6

_DESCR = """Simulated panoramic world (sklearn_predmodels.datasets.make_panoramic_world)

Donut images of a 360-degree mirror camera in a 2.5-D room: four textured
walls, textured box obstacles, floor and ceiling, ray-cast per azimuth and
elevation and mapped onto the mirror's ring. Positions are in metres in the
surveillance area [0, Lx] x [0, Ly]; the walls stand `margin` metres outside it.
"""


def _as_float(value):
    """``float(value)``; infinity for an int beyond the float range."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _check_positive(value, name, allow_zero=False):
    """A finite real > 0 (``allow_zero``: >= 0), as float."""
    return _check_scalar(value, name, low=0, low_open=not allow_zero)


def _check_int(value, name, low):
    return _check_scalar(value, name, low=low, integer=True)


def _check_pair(values, name, kind=float):
    """A pair of finite reals (``kind=float``) or of whole numbers (``kind=int``)."""
    try:
        pair = tuple(values)
    except TypeError:
        pair = ()
    ok = len(pair) == 2 and all(
        isinstance(v, Real) and not isinstance(v, (bool, np.bool_)) for v in pair
    )
    if ok and not all(math.isfinite(_as_float(v)) for v in pair):
        raise ValueError(f"{name} must be finite, got {values!r}")
    if not ok or (kind is int and not all(float(v).is_integer() for v in pair)):
        what = "ints" if kind is int else "real numbers"
        raise _ArgumentTypeError(f"{name} must be a pair of {what}, got {values!r}")
    return tuple(kind(v) for v in pair)


def obstacle_capacity(room_size, margin):
    """Upper bound on the boxes that fit in the margin without overlapping.

    Boxes have half sizes of at least 0.15 m and keep ``r_1 + r_2 + 0.05`` m
    between centres (``r = hypot(hx, hy) >= 0.212``), so disjoint discs of
    radius 0.237 m around them tile the margin ring, which is the room less the
    area and its 0.3 m clearance.
    """
    lx, ly = room_size
    ring = (lx + 2 * margin + 0.1) * (ly + 2 * margin + 0.1) - (lx + 0.6) * (ly + 0.6)
    disc = math.pi * (math.hypot(0.15, 0.15) + 0.025) ** 2
    return max(int(ring / disc), 0)


def occluder_capacity(room_size):
    """Upper bound on the people (0.4 x 0.4 m) that walk in the area clear of the camera.

    They are drawn in the area widened by 0.3 m, at least 0.6 m from the camera.
    """
    lx, ly = room_size
    area = (lx + 0.6) * (ly + 0.6) - math.pi * 0.6**2
    return max(int(area / 0.4**2), 0)


def _given(**arguments):
    return [name for name, value in arguments.items() if value is not None]


def _check_layout_arguments(
    layout, motion_model, n_positions, grid_shape, speed, wheelbase
):
    """Refuse the arguments of one layout (or motion model) given to the other."""
    if layout == "route":
        given = _given(n_positions=n_positions, grid_shape=grid_shape)
        if given:
            raise ValueError(
                f"{' and '.join(given)} set the sites of layout='grid'; "
                "layout='route' takes n_steps instead"
            )
        if motion_model == "unicycle" and wheelbase is not None:
            raise ValueError(
                "wheelbase is the bicycle model's; motion_model='unicycle' has none"
            )
    else:
        given = _given(speed=speed, wheelbase=wheelbase)
        if given:
            raise ValueError(
                f"{' and '.join(given)} drive layout='route'; layout='grid' has no "
                "motion"
            )


def _check_motion_noise(motion_noise):
    noise = _check_array(motion_noise, "motion_noise")
    try:
        noise = np.broadcast_to(noise, (3,))
    except ValueError as exc:
        raise ValueError(
            "motion_noise must be a number or 3 numbers (x, y, psi), got "
            f"{motion_noise!r}"
        ) from exc
    if np.any(noise < 0):
        raise ValueError(f"motion_noise must be finite and >= 0, got {motion_noise!r}")
    return noise


def _check_image_memory(n_images, image_size, what):
    """Memory guard: the (n, image_size, image_size) uint8 images and work arrays."""
    size2 = _as_float(image_size) ** 2
    n_images = _as_float(n_images)
    check_memory(
        n_images * (size2 + 64.0) + 40.0 * size2,
        f"{what}: {n_images:.3g} images of {image_size} x {image_size} pixels",
        "render fewer positions or smaller images (image_size)",
    )


# bytes per pixel of the donut's square while the camera geometry is set up (the
# polar maps' float64 work arrays, then the float32 noise bank of 4 donuts' area,
# drawn in float64) and while the images are rendered (the maps, the noise bank,
# the ring mask and one donut); per pixel of a panorama: the work arrays of one
# ray casting; per (column, box): its slab intersections; per pixel of the
# texture atlas: the atlas, its clipped copy and the textures' work arrays while
# it is built, the float32 atlas afterwards. Measured with tracemalloc.
_BYTES_PER_DONUT_PIXEL_SETUP = 75.0
_BYTES_PER_DONUT_PIXEL_RENDER = 40.0
_BYTES_PER_PANORAMA_PIXEL = 110.0
_BYTES_PER_COLUMN_BOX = 130.0
_BYTES_PER_ATLAS_PIXEL_BUILT = 13.0
_BYTES_PER_ATLAS_PIXEL = 4.0
# noise beyond 8 (in [0, 1] grey units, 2040 grey levels) saturates every pixel
_NOISE_CLIP = 8.0


def _world_bytes(n_images, image_size, render_shape, n_boxes, atlas_pixels):
    """Peak bytes of the images and the texture atlas, then of the camera geometry
    or one panorama's rendering."""
    size2 = float(image_size) ** 2
    pano = float(render_shape[0]) * float(render_shape[1])
    rendering = (
        _BYTES_PER_DONUT_PIXEL_RENDER * size2
        + _BYTES_PER_PANORAMA_PIXEL * pano
        + _BYTES_PER_COLUMN_BOX * float(render_shape[1]) * (n_boxes + 1)
    )
    return float(n_images) * (size2 + 64.0) + max(
        _BYTES_PER_ATLAS_PIXEL_BUILT * float(atlas_pixels),
        _BYTES_PER_ATLAS_PIXEL * float(atlas_pixels)
        + max(_BYTES_PER_DONUT_PIXEL_SETUP * size2, rendering),
    )


def _grid_shape(room_size, grid_shape, n_positions):
    """The lattice ``(nx, ny)`` and the number of its sites visited."""
    lx, ly = room_size
    if n_positions is not None:
        n_positions = _check_int(n_positions, "n_positions", 1)
    if grid_shape is not None:
        nx, ny = _check_pair(grid_shape, "grid_shape", int)
        if nx < 1 or ny < 1:
            raise ValueError(f"grid_shape must be positive, got {grid_shape!r}")
        if n_positions is not None and n_positions != nx * ny:
            raise ValueError(
                f"n_positions={n_positions} contradicts grid_shape={grid_shape!r} "
                f"({nx * ny} sites): give one of them (n_positions alone picks a "
                "lattice with the area's aspect)"
            )
        return (nx, ny), nx * ny
    if n_positions is None:
        return (23, 9), 207  # the dissertation's Case 1: 207 sites on 7 x 2.7 m
    _check_image_memory(n_positions, 16, f"n_positions={n_positions}")
    nx = max(1, int(round(math.sqrt(n_positions * lx / ly))))
    ny = max(1, int(math.ceil(n_positions / nx)))
    return (nx, ny), n_positions


def _grid_positions(room_size, grid_shape, n_sites):
    """The first ``n_sites`` lattice sites in serpentine (boustrophedon) order."""
    lx, ly = room_size
    nx, ny = grid_shape
    xs = np.linspace(0.0, lx, nx) if nx > 1 else np.array([lx / 2])
    ys = np.linspace(0.0, ly, ny) if ny > 1 else np.array([ly / 2])
    # as a person carrying the camera walks it: every other column backwards
    columns = np.tile(ys, (nx, 1))
    columns[1::2] = columns[1::2, ::-1]
    return np.column_stack([np.repeat(xs, ny), columns.ravel()])[:n_sites]


def simulate_route(
    rng,
    room_size,
    n_steps,
    dt,
    motion_model="unicycle",
    *,
    speed,
    wheelbase,
    motion_noise=(0.0, 0.0, 0.0),
    max_turn_rate=1.0,
    max_steering=0.6,
):
    """Drive the kinematics of the dissertation's eq. (3.9) through random waypoints.

    Returns ``states (n, 3)`` = ``(x, y, psi)`` and ``controls (n, 3)`` =
    ``(u, eta, dt)``: ``states[i + 1] = f(states[i], u_i, eta_i) + omega_i``
    with ``f`` the bicycle model ``psi += dt u tan(eta) / L`` or the unicycle
    ``psi += dt eta``, and ``omega_i ~ N(0, diag(motion_noise)^2)``. The
    driver steers the true state towards waypoints drawn uniformly inside the
    area (inset by 10 %).
    """
    lx, ly = room_size
    inset = 0.1 * np.array([lx, ly])
    lo, hi = inset, np.array([lx, ly]) - inset
    state = np.array([*rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)])
    waypoint = rng.uniform(lo, hi)
    states = np.empty((n_steps, 3))
    controls = np.empty((n_steps, 3))
    sigma = np.asarray(motion_noise, dtype=float)
    reach = max(2.0 * speed * dt, 0.05 * min(lx, ly))
    for i in range(n_steps):
        states[i] = state
        vec = waypoint - state[:2]
        if np.hypot(*vec) < reach:
            waypoint = rng.uniform(lo, hi)
            vec = waypoint - state[:2]
        err = math.atan2(vec[1], vec[0]) - state[2]
        err = (err + np.pi) % (2 * np.pi) - np.pi
        u = speed * (0.6 + 0.4 * math.cos(err))
        if motion_model == "unicycle":
            eta = float(
                np.clip(2.0 * err / max(dt, 1e-9) * 0.5, -max_turn_rate, max_turn_rate)
            )
            dpsi = dt * eta
        else:
            eta = float(np.clip(1.5 * err, -max_steering, max_steering))
            dpsi = dt * u * math.tan(eta) / wheelbase
        controls[i] = (u, eta, dt)
        state = state + np.array(
            [dt * u * math.cos(state[2]), dt * u * math.sin(state[2]), dpsi]
        )
        state = state + sigma * rng.standard_normal(3)
        # the walls are `margin` away; the driver never leaves the area by much
        state[:2] = np.clip(state[:2], -0.25, np.array([lx, ly]) + 0.25)
        state[2] = (state[2] + np.pi) % (2 * np.pi) - np.pi
    return states, controls


def make_panoramic_world(
    layout="grid",
    *,
    n_positions=None,
    grid_shape=None,
    room_size=(7.0, 2.7),
    image_size=480,
    motion_model="unicycle",
    n_steps=200,
    dt=0.5,
    speed=None,
    wheelbase=None,
    motion_noise=(0.02, 0.02, 0.02),
    sensor_noise=2.0,
    illumination_change=0.0,
    occluders=0,
    yaw=None,
    position_noise=0.0,
    textures=None,
    n_obstacles=8,
    margin=1.5,
    camera_height=1.0,
    ceiling_height=2.5,
    elevation_range=(-50.0, 40.0),
    render_shape=None,
    random_state=None,
):
    """Render what a 360-degree mirror camera sees in a simulated room.

    The library's embedded data set for chapters 2 and 3 of [1]_: a 2.5-D
    world (a rectangular room of textured walls, textured box obstacles,
    floor and ceiling) is ray-cast per azimuth column and elevation row into a
    panorama, which is mapped onto the donut of an omnidirectional image
    (:func:`~sklearn_predmodels.feature_extraction.wrap_panorama`'s geometry),
    so that unwrapping is exercised. Nearby positions look alike and distant
    ones differ, because the world is fixed and only the camera moves.

    Parameters
    ----------
    layout : {"grid", "route"}, default="grid"
        ``"grid"``: a regular lattice over the area, like the indoor
        Case 1 of [1]_ (207 sites on 7 x 2.7 m); ``"route"``: a trajectory of
        ``n_steps`` driven by the kinematics of [1]_ eq. (3.9), like the
        outdoor Case 2 and the experiments of chapter 3.
    n_positions : int or None, default=None
        Grid only: number of sites (a lattice with the area's aspect, visited
        in serpentine order, truncated to ``n_positions``). With
        ``grid_shape`` it must equal ``nx * ny``; ``"route"`` refuses it (use
        ``n_steps``).
    grid_shape : (int, int) or None, default=None
        Grid only: ``(nx, ny)`` sites; ``(23, 9)`` = 207 sites by default
        (spacing 0.318 x 0.338 m, about the 1 ft of [1]_); ``"route"`` refuses
        it.
    room_size : (float, float), default=(7.0, 2.7)
        ``(Lx, Ly)`` of the surveillance area in metres; positions lie in
        ``[0, Lx] x [0, Ly]`` and the walls ``margin`` metres outside. The
        textures are drawn at 40 px/m, so the room with its margins is limited
        to 1.6e7 px^2 (about 100 x 100 m); larger rooms raise a ``ValueError``.
    image_size : int, default=480
        Side of the square donut images. The images (``n * image_size**2``
        bytes) and work arrays must fit the memory budget of
        :func:`sklearn_predmodels.utils.memory_budget` (4 GiB by default),
        checked before anything is rendered.
    motion_model : {"unicycle", "bicycle"}, default="unicycle"
        Route only: the two-wheel robot (``eta`` is the turn rate) or the
        front-wheel-driven car (``eta`` the steering angle, wheelbase ``L``)
        of [1]_ eq. (3.9).
    n_steps : int, default=200
        Route only: number of images along the route.
    dt : float, default=0.5
        Route only: sampling period in seconds.
    speed : float or None, default=None
        Route only (refused by grid): nominal speed in m/s; None gives ``0.3 * max(1,
        min(room_size) / 2.7)`` clipped to 5 m/s.
    wheelbase : float or None, default=None
        Bicycle only (refused otherwise): ``L`` in metres; None gives
        ``min(0.1 * min(room_size), 2.83)`` (2.83 m is the Victoria Park car).
    motion_noise : float or (float, float, float), default=(0.02, 0.02, 0.02)
        Route only: standard deviations of the process noise ``omega_i`` on
        ``(x, y, psi)`` per step (m, m, rad), so that dead reckoning from the
        recorded controls drifts as in chapter 3.
    sensor_noise : float, default=2.0
        Standard deviation of additive Gaussian pixel noise (grey levels).
    illumination_change : float, default=0.0
        Per image: a global gain ``1 + c U(-1, 1)`` and a directional light
        ``1 + c/2 cos(azimuth - a)`` with a random ``a``; ``c`` in [0, 1], so
        that the light stays positive.
    occluders : int, default=0
        Number of moving occluders (people: 0.4 x 0.4 x 1.7 m boxes of a
        uniform grey) that walk about the area, at least 0.6 m from the camera;
        at most as many as fit there side by side (the area widened by 0.3 m,
        less the camera's 0.6 m disc, over 0.4 x 0.4 m: 149 for the default
        room).
    yaw : {"fixed", "random", "heading"}, float or None, default=None
        Camera yaw: ``"fixed"`` (0), ``"random"`` (uniform per image),
        ``"heading"`` (the vehicle's heading, route only) or a constant in
        radians. None: ``"fixed"`` for grid, ``"heading"`` for route.
    position_noise : float, default=0.0
        Standard deviation (m) of the noise added to ``recorded_positions``
        (the noisy case of [1]_ uses 0.3048 m).
    textures : list of array-like or None, default=None
        Images (2-D or 3-D, uint8 on 0-255 or float on [0, 1]) stretched onto
        the walls and box faces in turn; None: procedural textures.
    n_obstacles : int, default=8
        Box obstacles placed against the walls, in the margin; a
        ``UserWarning`` says so when fewer fit (``world["box_height"]`` holds
        those placed). More than an upper bound on what the margin can hold
        (its area over the footprint of the smallest box, about 182 for the
        default room) raises a ``ValueError``.
    margin : float, default=1.5
        Distance from the surveillance area to the walls (m).
    camera_height, ceiling_height : float, default=1.0, 2.5
        In metres.
    elevation_range : (float, float), default=(-50.0, 40.0)
        Elevations (degrees) at the inner and the outer radius.
    render_shape : (int, int) or None, default=None
        Internal panorama ``(rows, columns)``, at most 32766 rows and 32763
        columns (OpenCV's limit); None: ``(ring width / 1.4, 4 * rows)``.
    random_state : int, RandomState instance or None, default=None
        Seeds the world, the route and every noise.

    Returns
    -------
    data : Bunch
        ``images`` (n, image_size, image_size) uint8 donuts; ``positions``
        (n, 2) true positions [m]; ``recorded_positions`` (n, 2), noisy when
        ``position_noise > 0``; ``headings`` (n,) vehicle heading (grid: the
        camera yaw) [rad]; ``camera_yaws`` (n,) [rad]; ``controls`` (n, 3)
        ``(u, eta, dt)`` (grid: zeros and ``dt``); ``times`` (n,) [s];
        ``center`` ``(cx, cy)``, ``inner_radius``, ``outer_radius`` [px];
        ``elevation_range`` [rad]; ``wheelbase`` (bicycle, else None);
        ``layout``, ``motion_model``, ``room_size``, ``grid_shape`` (grid),
        ``world`` (the floor plan: ``bounds`` and the boxes) and ``DESCR``.

    Raises
    ------
    TypeError
        If a number is of the wrong type (bools included), e.g. a float
        ``image_size``.
    ValueError
        If a number is NaN, infinite or out of range, arguments contradict each
        other (``n_positions`` and ``grid_shape``, or an argument of the other
        layout or motion model), the room is too large for the renderer's
        textures, or too many obstacles or occluders are asked for.
    MemoryBudgetError
        If the images and the rendering's work arrays exceed the memory budget
        (:func:`sklearn_predmodels.utils.memory_budget`), checked before
        anything is rendered.

    See Also
    --------
    sklearn_predmodels.feature_extraction.PanoramaFeatures : features of these images.
    sklearn_predmodels.feature_extraction.unwrap_panorama : donut -> panorama.

    Notes
    -----
    The mirror is modelled as a linear map from elevation to radius (an
    equiangular mirror): the inner radius ``0.1 image_size`` sees
    ``elevation_range[0]`` (the floor), the outer radius ``0.47 image_size``
    ``elevation_range[1]``, and the azimuth is the polar angle about the
    image centre. For a route the recorded controls reproduce the positions
    exactly through eq. (3.9) when ``motion_noise=0``.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation: section 2.4.1 (Case 1: 207 sites on a 7 x 2.7 m lattice;
       Case 2: a driven route), section 2.4 "Effect of localization noise"
       (0.3048 m), section 3.4 eq. (3.9) (bicycle and unicycle kinematics),
       section 3.5.1 (recorded controls ``{u_i, eta_i, Delta_i}``).

    Examples
    --------
    >>> from sklearn_predmodels.datasets import make_panoramic_world
    >>> world = make_panoramic_world(grid_shape=(3, 2), image_size=120, random_state=0)
    >>> world.images.shape, world.positions.shape
    ((6, 120, 120), (6, 2))
    >>> route = make_panoramic_world("route", n_steps=5, image_size=96, random_state=0)
    >>> route.controls.shape
    (5, 3)
    """
    scene = _check_scene(
        layout,
        motion_model,
        n_positions=n_positions,
        grid_shape=grid_shape,
        speed=speed,
        wheelbase=wheelbase,
        room_size=room_size,
        image_size=image_size,
        occluders=occluders,
        n_obstacles=n_obstacles,
        sensor_noise=sensor_noise,
        illumination_change=illumination_change,
        position_noise=position_noise,
        margin=margin,
        camera_height=camera_height,
        ceiling_height=ceiling_height,
        elevation_range=elevation_range,
    )
    yaw = _check_yaw(yaw, layout)
    _check_textures(textures)
    render_shape = _check_render_shape(render_shape)
    capacity = _check_renderer_limits(scene, room_size)
    rng = _check_random_state(random_state)
    plan = _camera_plan(
        scene,
        layout,
        grid_shape=grid_shape,
        n_positions=n_positions,
        n_steps=n_steps,
        dt=dt,
        render_shape=render_shape,
        capacity=capacity,
    )

    gen = np.random.default_rng(rng.randint(0, 2**31 - 1))
    world = _checked_world(gen, scene, textures)
    track = _vehicle_track(
        gen,
        scene,
        plan,
        layout,
        motion_model,
        speed=speed,
        wheelbase=wheelbase,
        motion_noise=motion_noise,
    )
    with np.errstate(over="ignore"):
        times = plan.dt * np.arange(plan.n)
    if not np.isfinite(times[-1]):
        raise ValueError(
            f"dt={plan.dt} s times {plan.n} images overflows the float range"
        )
    cam_yaw = _camera_yaws(gen, yaw, track.headings, plan.n)
    headings = cam_yaw.copy() if layout == "grid" else track.headings
    images = _render_donuts(gen, world, scene, plan, track.positions, cam_yaw)
    recorded = _recorded_positions(gen, track.positions, scene.position_noise)
    return _world_bunch(
        images=images,
        track=track,
        recorded=recorded,
        headings=headings,
        cam_yaw=cam_yaw,
        times=times,
        plan=plan,
        scene=scene,
        world=world,
        layout=layout,
        motion_model=motion_model,
    )


def _checked_world(gen, scene, textures):
    """Build the room; refuse an atlas OpenCV cannot read, warn of boxes left out."""
    world = build_world(
        gen,
        scene.room,
        margin=scene.margin,
        n_obstacles=scene.n_obstacles,
        ceiling_height=scene.ceiling_height,
        camera_height=scene.camera_height,
        textures=textures,
    )
    if world.atlas.shape[0] > MAX_ATLAS_SIDE:
        raise ValueError(
            f"the textures of the room and its {len(world.box_height)} boxes "
            f"(n_obstacles={scene.n_obstacles}) need a texture atlas of "
            f"{world.atlas.shape[0]} rows, beyond OpenCV's {MAX_ATLAS_SIDE}: use "
            "fewer obstacles or a lower ceiling_height"
        )
    if len(world.box_height) < scene.n_obstacles:
        warnings.warn(
            f"only {len(world.box_height)} of the n_obstacles={scene.n_obstacles} "
            f"boxes fit in the {scene.margin} m margin without overlapping; use a "
            "wider margin or fewer obstacles",
            UserWarning,
            stacklevel=3,
        )
    return world


def _world_bunch(
    *,
    images,
    track,
    recorded,
    headings,
    cam_yaw,
    times,
    plan,
    scene,
    world,
    layout,
    motion_model,
):
    """The data set returned by :func:`make_panoramic_world`."""
    return Bunch(
        images=images,
        positions=track.positions,
        recorded_positions=recorded,
        headings=headings,
        camera_yaws=cam_yaw,
        controls=track.controls,
        times=times,
        center=plan.center,
        inner_radius=plan.inner,
        outer_radius=plan.outer,
        elevation_range=scene.elevation,
        wheelbase=track.wheelbase,
        layout=layout,
        motion_model=motion_model if layout == "route" else None,
        room_size=scene.room,
        grid_shape=plan.grid_shape,
        world={
            "bounds": world.bounds,
            "box_center": world.box_center,
            "box_half_size": world.box_half,
            "box_angle": world.box_angle,
            "box_height": world.box_height,
            "camera_height": world.camera_height,
            "ceiling_height": world.ceiling_height,
        },
        DESCR=_DESCR,
    )


class _Scene(NamedTuple):
    """The validated scene and sensor arguments of :func:`make_panoramic_world`."""

    room: tuple  # (Lx, Ly) of the surveillance area [m]
    image_size: int
    occluders: int
    n_obstacles: int
    sensor_noise: float
    illumination_change: float
    position_noise: float
    margin: float
    camera_height: float
    ceiling_height: float
    elevation: tuple  # (low, high) [rad]


def _check_scene(
    layout,
    motion_model,
    *,
    n_positions,
    grid_shape,
    speed,
    wheelbase,
    room_size,
    image_size,
    occluders,
    n_obstacles,
    sensor_noise,
    illumination_change,
    position_noise,
    margin,
    camera_height,
    ceiling_height,
    elevation_range,
):
    """Validate the layout, the room, the sensor and the camera's arguments."""
    if layout not in ("grid", "route"):
        raise ValueError(f"layout must be 'grid' or 'route', got {layout!r}")
    if motion_model not in ("unicycle", "bicycle"):
        raise ValueError(
            f"motion_model must be 'unicycle' or 'bicycle', got {motion_model!r}"
        )
    _check_layout_arguments(
        layout, motion_model, n_positions, grid_shape, speed, wheelbase
    )
    lx, ly = _check_pair(room_size, "room_size")
    if not (lx >= _TINY and ly >= _TINY):
        raise ValueError(f"room_size must be positive, got {room_size!r}")
    image_size = _check_int(image_size, "image_size", 16)
    _check_image_memory(1, image_size, f"image_size={image_size}")
    occluders = _check_int(occluders, "occluders", 0)
    n_obstacles = _check_int(n_obstacles, "n_obstacles", 0)
    sensor_noise = _check_positive(sensor_noise, "sensor_noise", allow_zero=True)
    illumination_change = _check_scalar(
        illumination_change, "illumination_change", low=0.0, high=1.0
    )
    position_noise = _check_positive(position_noise, "position_noise", allow_zero=True)
    margin = _check_positive(margin, "margin")
    camera_height = _check_positive(camera_height, "camera_height")
    ceiling_height = _check_positive(ceiling_height, "ceiling_height")
    if camera_height >= ceiling_height:
        raise ValueError("camera_height must be below ceiling_height")
    e_lo, e_hi = _check_pair(elevation_range, "elevation_range")
    if not (-90 < e_lo < e_hi < 90):
        raise ValueError(
            f"elevation_range must satisfy -90 < low < high < 90, got {elevation_range}"
        )
    return _Scene(
        room=(lx, ly),
        image_size=image_size,
        occluders=occluders,
        n_obstacles=n_obstacles,
        sensor_noise=sensor_noise,
        illumination_change=illumination_change,
        position_noise=position_noise,
        margin=margin,
        camera_height=camera_height,
        ceiling_height=ceiling_height,
        elevation=(np.deg2rad(e_lo), np.deg2rad(e_hi)),
    )


def _check_yaw(yaw, layout):
    """``yaw`` as ``"fixed"``, ``"random"``, ``"heading"`` or a finite float."""
    if yaw is None:
        yaw = "fixed" if layout == "grid" else "heading"
    if isinstance(yaw, str):
        if yaw not in ("fixed", "random", "heading"):
            raise ValueError(
                f"yaw must be 'fixed', 'random', 'heading' or a number, got {yaw!r}"
            )
        if yaw == "heading" and layout == "grid":
            raise ValueError("yaw='heading' needs layout='route'")
        return yaw
    if _is_bool(yaw) or not isinstance(yaw, Real):
        raise _ArgumentTypeError(
            f"yaw must be a string or a finite number, got {yaw!r}"
        )
    return _check_scalar(yaw, "yaw")


def _check_textures(textures):
    if textures is not None:
        if isinstance(textures, np.ndarray) or not hasattr(textures, "__len__"):
            raise _ArgumentTypeError(
                "textures must be None or a list of images (wrap a single image "
                "in a list)"
            )
        if len(textures) == 0:
            raise ValueError("textures must be None or a non-empty list of images")


def _check_render_shape(render_shape):
    if render_shape is None:
        return None
    rows_, cols_ = _check_pair(render_shape, "render_shape", int)
    if not (1 <= rows_ <= MAX_ATLAS_SIDE and 1 <= cols_ <= MAX_ATLAS_SIDE - 3):
        raise ValueError(
            f"render_shape must be positive, with at most {MAX_ATLAS_SIDE} rows "
            f"and {MAX_ATLAS_SIDE - 3} columns (OpenCV's limit on the panorama "
            f"and its 3 wrap-around columns), got {render_shape!r}"
        )
    return (rows_, cols_)


def _check_renderer_limits(scene, room_size):
    """Refuse rooms, obstacles and occluders the renderer cannot hold.

    Returns the number of obstacles the margin can hold at most.
    """
    (lx, ly), margin = scene.room, scene.margin
    extent = (lx + 2 * margin) * (ly + 2 * margin) * PIXELS_PER_METRE**2
    if extent > _MAX_TEXTURE_PIXELS:
        raise ValueError(
            f"room_size={room_size!r} with margin={margin} m is too large for the "
            f"renderer: its floor texture would have {extent:.3g} pixels at "
            f"{PIXELS_PER_METRE:g} px/m (at most {_MAX_TEXTURE_PIXELS:.3g}, about "
            "100 x 100 m). Sizes are in metres."
        )
    capacity = obstacle_capacity((lx, ly), margin)
    if scene.n_obstacles > capacity:
        raise ValueError(
            f"n_obstacles={scene.n_obstacles} boxes cannot fit in the {margin} m "
            f"margin around a {lx} x {ly} m area: at most {capacity} boxes of the "
            "smallest size fit without overlapping; use fewer obstacles or a wider "
            "margin"
        )
    room_capacity = occluder_capacity((lx, ly))
    if scene.occluders > room_capacity:
        raise ValueError(
            f"occluders={scene.occluders} people (0.4 x 0.4 m) cannot walk in the "
            f"{lx} x {ly} m area, 0.6 m clear of the camera: at most {room_capacity} "
            "fit; use fewer occluders or a larger room_size"
        )
    atlas_rows, atlas_cols = atlas_shape((lx, ly), margin, scene.ceiling_height, 0)
    if atlas_cols > MAX_ATLAS_SIDE:
        raise ValueError(
            f"room_size={room_size!r} with margin={margin} m is too long for the "
            f"renderer: its longest wall's texture would have {atlas_cols} columns "
            f"at {PIXELS_PER_METRE:g} px/m, beyond OpenCV's {MAX_ATLAS_SIDE}. Sizes "
            "are in metres."
        )
    if atlas_rows > MAX_ATLAS_SIDE:
        raise ValueError(
            f"ceiling_height={scene.ceiling_height} m with room_size={room_size!r} "
            f"and margin={margin} m is too large for the renderer: its walls, floor "
            f"and ceiling need a texture atlas of {atlas_rows} rows at "
            f"{PIXELS_PER_METRE:g} px/m, beyond OpenCV's {MAX_ATLAS_SIDE}. Sizes "
            "are in metres."
        )
    return capacity


class _CameraPlan(NamedTuple):
    """How many images, when, and the camera's donut and panorama geometry."""

    n: int  # number of images
    dt: float  # sampling period [s]
    grid_shape: tuple | None  # the lattice (grid layout), else None
    center: tuple  # (cx, cy) of the donut [px]
    inner: float  # inner radius of the ring [px]
    outer: float  # outer radius of the ring [px]
    render_shape: tuple  # (rows, columns) of the rendered panorama


def _camera_plan(
    scene, layout, *, grid_shape, n_positions, n_steps, dt, render_shape, capacity
):
    """The images to render and their geometry, refused above the memory budget."""
    if layout == "grid":
        grid_used, n = _grid_shape(scene.room, grid_shape, n_positions)
        _check_image_memory(
            n,
            scene.image_size,
            f"grid_shape={grid_used!r}"
            if n_positions is None
            else f"n_positions={n_positions}",
        )
        dt_ = _check_positive(dt, "dt")
    else:
        grid_used = None
        n = _check_int(n_steps, "n_steps", 1)
        dt_ = _check_positive(dt, "dt")
        _check_image_memory(n, scene.image_size, f"n_steps={n_steps}")
    size = scene.image_size
    center = ((size - 1) / 2.0, (size - 1) / 2.0)
    inner, outer = 0.1 * size, 0.47 * size
    if render_shape is None:
        rows = max(8, int(round((outer - inner) / 1.4)))
        render_shape = (rows, 4 * rows)
    r_rows, r_cols = render_shape
    n_placed = min(scene.n_obstacles, capacity)
    n_boxes = n_placed + scene.occluders
    atlas_pixels = np.prod(
        atlas_shape(scene.room, scene.margin, scene.ceiling_height, n_placed),
        dtype=float,
    )
    check_memory(
        _world_bytes(n, size, render_shape, n_boxes, atlas_pixels),
        f"make_panoramic_world: {n} images of {size} x {size} pixels rendered from "
        f"{r_rows} x {r_cols} panoramas with {n_boxes} boxes (n_obstacles="
        f"{scene.n_obstacles}, occluders={scene.occluders})",
        "render fewer positions, smaller images (image_size) or panoramas "
        "(render_shape), or fewer occluders",
    )
    return _CameraPlan(n, dt_, grid_used, center, inner, outer, render_shape)


class _Track(NamedTuple):
    """The true poses of the camera's carrier and its recorded controls."""

    positions: np.ndarray  # (n, 2) [m]
    headings: np.ndarray  # (n,) [rad]
    controls: np.ndarray  # (n, 3): (u, eta, dt)
    wheelbase: float | None  # bicycle only


def _vehicle_track(
    gen, scene, plan, layout, motion_model, *, speed, wheelbase, motion_noise
):
    """The lattice in serpentine order, or a route driven by eq. (3.9)."""
    n, dt_ = plan.n, plan.dt
    lx, ly = scene.room
    if layout == "grid":
        positions = _grid_positions(scene.room, plan.grid_shape, n)
        controls = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, dt_)])
        return _Track(positions, np.zeros(n), controls, None)
    wheelbase_used = None
    if speed is None:
        speed = min(0.3 * max(1.0, min(lx, ly) / 2.7), 5.0)
    speed = _check_positive(speed, "speed")
    if motion_model == "bicycle":
        wheelbase_used = (
            min(0.1 * min(lx, ly), 2.83) if wheelbase is None else wheelbase
        )
        wheelbase_used = _check_positive(wheelbase_used, "wheelbase")
    noise = _check_motion_noise(motion_noise)
    states, controls = simulate_route(
        gen,
        scene.room,
        n,
        dt_,
        motion_model,
        speed=speed,
        wheelbase=wheelbase_used,
        motion_noise=noise,
    )
    if not (np.all(np.isfinite(states)) and np.all(np.isfinite(controls))):
        raise ValueError(
            f"the route leaves the float range: speed={speed} m/s, dt={dt_} s"
            + (f", wheelbase={wheelbase_used} m" if wheelbase_used else "")
            + f" and motion_noise={motion_noise!r} are too extreme for the "
            "kinematics of eq. (3.9)"
        )
    return _Track(states[:, :2], states[:, 2], controls, wheelbase_used)


def _camera_yaws(gen, yaw, headings, n):
    """The camera's yaw per image (``yaw`` checked by :func:`_check_yaw`)."""
    if not isinstance(yaw, str):
        return np.full(n, float(yaw))
    if yaw == "fixed":
        return np.zeros(n)
    if yaw == "random":
        return gen.uniform(0.0, 2 * np.pi, n)
    return headings.copy()


def _walk_occluders(gen, occ_pos, position, room):
    """One random step of every occluder, kept 0.6 m clear of the camera."""
    lx, ly = room
    occ_pos += gen.normal(0.0, 0.3, occ_pos.shape)
    occ_pos = np.clip(occ_pos, [-0.5, -0.5], [lx + 0.5, ly + 0.5])
    near = np.hypot(*(occ_pos - position).T) < 0.6
    while near.any():
        occ_pos[near] = gen.uniform(
            [-0.3, -0.3], [lx + 0.3, ly + 0.3], size=(int(near.sum()), 2)
        )
        near = np.hypot(*(occ_pos - position).T) < 0.6
    return occ_pos


def _occluder_boxes(occ_pos):
    """The occluders as extra boxes: centres, half sizes, angles, heights, grey."""
    k = len(occ_pos)
    return (
        occ_pos.copy(),
        np.full((k, 2), 0.2),
        np.zeros(k),
        np.full(k, 1.7),
        np.full(k, 0.25),
    )


def _render_donuts(gen, world, scene, plan, positions, cam_yaw):
    """Ray-cast each panorama, wrap it onto the donut, add light and pixel noise."""
    from ..utils._optional import optional_import

    cv2 = optional_import("cv2")
    size, (lx, ly) = scene.image_size, scene.room
    r_rows, r_cols = plan.render_shape
    n = len(positions)
    # rendered at the yaw reduced to one turn: a yaw of 1e300 rad keeps its angle
    render_yaw = np.where(
        np.abs(cam_yaw) > 2 * np.pi, np.fmod(cam_yaw, 2 * np.pi), cam_yaw
    )
    map_x, map_y, mask = wrap_maps(
        plan.center, plan.inner, plan.outer, (r_rows, r_cols), (size, size)
    )
    map_x = map_x + 1.0
    # a bank of pixel noise, read at a random offset per image (in [0, 1] units);
    # beyond 8 (2040 grey levels) every pixel saturates, so the bank is clipped
    # there, which keeps it finite for any sensor_noise
    noise_bank = gen.standard_normal((2 * size, 2 * size)).astype(np.float32)
    noise_bank *= np.float32(min(scene.sensor_noise / 255.0, 1e30))
    np.clip(noise_bank, -_NOISE_CLIP, _NOISE_CLIP, out=noise_bank)
    ring255 = (mask * 255.0).astype(np.float32)
    occ_pos = gen.uniform([-0.3, -0.3], [lx + 0.3, ly + 0.3], size=(scene.occluders, 2))
    images = np.empty((n, size, size), np.uint8)
    azimuths = 2 * np.pi * np.arange(r_cols) / r_cols
    change = scene.illumination_change
    for i in range(n):
        extra = None
        if scene.occluders:
            occ_pos = _walk_occluders(gen, occ_pos, positions[i], scene.room)
            extra = _occluder_boxes(occ_pos)
        columns = None
        if change > 0:
            gain = 1.0 + change * gen.uniform(-1.0, 1.0)
            phase = gen.uniform(0.0, 2 * np.pi)
            columns = gain * (
                1.0 + 0.5 * change * np.cos(cam_yaw[i] + azimuths - phase)
            )
        pano = render_panorama(
            world,
            positions[i],
            render_yaw[i],
            (r_rows, r_cols),
            scene.elevation,
            extra_boxes=extra,
            shade_columns=columns,
        )
        pano = np.concatenate([pano[:, -1:], pano, pano[:, :2]], axis=1)
        donut = cv2.remap(
            pano, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        if scene.sensor_noise > 0:
            oy, ox = gen.integers(0, size, 2)
            donut += noise_bank[oy : oy + size, ox : ox + size]
        np.multiply(donut, ring255, out=donut)
        np.clip(donut, 0.0, 255.0, out=donut)
        images[i] = donut
    return images


def _recorded_positions(gen, positions, position_noise):
    """``positions`` plus Gaussian noise of ``position_noise`` metres."""
    with np.errstate(over="ignore", invalid="ignore"):
        recorded = positions + (
            gen.normal(0.0, position_noise, positions.shape)
            if position_noise > 0
            else 0.0
        )
    if not np.all(np.isfinite(recorded)):
        raise ValueError(
            f"position_noise={position_noise} m takes the recorded positions beyond "
            "the float range"
        )
    return recorded
