"""2.5-D ray-cast renderer behind :func:`make_panoramic_world` (private).

A floor plan of a rectangular room (four full-height walls) and oriented box
obstacles with textured faces and tops, a textured floor and ceiling. For
every panorama column (an azimuth) the ray is intersected with the walls and
the boxes once (slab method); every pixel row (an elevation) then picks the
nearest surface its ray meets at the right height. The surface coordinates
index one texture atlas, sampled by a single OpenCV ``remap``.
"""

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from ..utils._optional import cv2

PIXELS_PER_METRE = 40.0
# OpenCV's remap reads images of at most SHRT_MAX - 1 pixels a side
MAX_ATLAS_SIDE = 32766
# largest box faces (m): heights up to 2.0, half sizes up to 0.55
_BOX_FACE_MAX = (2.0, 1.1)


@dataclass
class Region:
    """A rectangle of the texture atlas: ``(row0, col0, rows, cols)``."""

    row0: int
    col0: int
    rows: int
    cols: int


@dataclass
class World:
    """Floor plan, textures and camera constants of a rendered world."""

    bounds: tuple  # (x0, y0, x1, y1) of the room's walls
    ceiling_height: float
    camera_height: float
    box_center: np.ndarray  # (B, 2)
    box_half: np.ndarray  # (B, 2)
    box_angle: np.ndarray  # (B,)
    box_height: np.ndarray  # (B,)
    atlas: np.ndarray = field(repr=False)  # float32 texture atlas in [0, 1]
    wall_regions: list = field(repr=False)  # 4 walls: S, E, N, W
    box_face_regions: list = field(repr=False)  # per box: 4 faces (+x, +y, -x, -y)
    box_top_regions: list = field(repr=False)
    floor_region: Region = None
    ceiling_region: Region = None
    wall_shade: np.ndarray = None  # (4,)
    box_shade: np.ndarray = None  # (B, 5): 4 faces and top

    @cached_property
    def tables(self):
        """Per (box, face) atlas regions and shades, ``(B, 5)`` arrays (face 4: top)."""
        n = len(self.box_height)
        r0, c0, nr, nc = (np.zeros((n, 5)) for _ in range(4))
        for b in range(n):
            for f, reg in enumerate(
                list(self.box_face_regions[b]) + [self.box_top_regions[b]]
            ):
                r0[b, f], c0[b, f], nr[b, f], nc[b, f] = (
                    reg.row0,
                    reg.col0,
                    reg.rows,
                    reg.cols,
                )
        return r0, c0, nr, nc, self.box_shade.reshape(n, 5)


# --------------------------------------------------------------------------- #
# Procedural textures                                                          #
# --------------------------------------------------------------------------- #


def _smooth_noise(rng, shape, scale_px, amplitude):
    field_ = rng.standard_normal(shape).astype(np.float32)
    k = max(3, int(2 * round(2 * scale_px) + 1))
    field_ = cv2.GaussianBlur(field_, (k, k), scale_px)
    std = float(field_.std()) or 1.0
    return amplitude * field_ / std


def _wall_texture(rng, rows, cols):
    base = rng.uniform(0.45, 0.8)
    tex = base + _smooth_noise(rng, (rows, cols), 6.0, 0.04)
    tex += _smooth_noise(rng, (rows, cols), 1.0, 0.02)
    # posters, doors and windows: rectangles of distinct grey levels
    for _ in range(rng.integers(3, 8)):
        w = int(rng.uniform(0.3, 1.4) * PIXELS_PER_METRE)
        h = int(rng.uniform(0.3, 1.6) * PIXELS_PER_METRE)
        c0 = int(rng.integers(0, max(cols - w, 1)))
        r0 = int(rng.integers(0, max(rows - h, 1)))
        level = rng.uniform(0.05, 0.95)
        tex[r0 : r0 + h, c0 : c0 + w] = level
        if rng.random() < 0.5:  # a pattern inside it
            yy, xx = np.mgrid[
                0 : tex[r0 : r0 + h, c0 : c0 + w].shape[0],
                0 : tex[r0 : r0 + h, c0 : c0 + w].shape[1],
            ]
            period = rng.uniform(4, 16)
            ang = rng.uniform(0, np.pi)
            wave = np.sin(2 * np.pi * (xx * np.cos(ang) + yy * np.sin(ang)) / period)
            tex[r0 : r0 + h, c0 : c0 + w] += 0.15 * wave
    tex[-4:, :] = 0.15  # skirting board
    return tex


def _box_texture(rng, rows, cols):
    kind = rng.integers(0, 3)
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
    base = rng.uniform(0.2, 0.85)
    if kind == 0:  # stripes
        period = rng.uniform(5, 20)
        ang = rng.uniform(0, np.pi)
        tex = base + 0.2 * np.sign(
            np.sin(2 * np.pi * (xx * np.cos(ang) + yy * np.sin(ang)) / period)
        )
    elif kind == 1:  # checker
        period = rng.integers(6, 20)
        tex = base + 0.2 * (((xx // period) + (yy // period)) % 2 - 0.5)
    else:  # blotches
        tex = base + _smooth_noise(rng, (rows, cols), 4.0, 0.15)
    tex = tex + _smooth_noise(rng, (rows, cols), 1.0, 0.02)
    return cv2.GaussianBlur(tex.astype(np.float32), (3, 3), 0.7)


def _floor_texture(rng, rows, cols):
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
    tile = int(0.5 * PIXELS_PER_METRE)
    tex = 0.35 + 0.05 * (((xx // tile) + (yy // tile)) % 2)
    tex += _smooth_noise(rng, (rows, cols), 8.0, 0.05)
    tex += _smooth_noise(rng, (rows, cols), 1.0, 0.02)
    return tex


def _ceiling_texture(rng, rows, cols):
    tex = np.full((rows, cols), 0.7, np.float32)
    tex += _smooth_noise(rng, (rows, cols), 6.0, 0.02)
    step = int(1.2 * PIXELS_PER_METRE)
    size = int(0.5 * PIXELS_PER_METRE)
    off_r, off_c = rng.integers(0, step, 2)
    for r in range(int(off_r), rows - size, step):
        for c in range(int(off_c), cols - size, step):
            tex[r : r + size, c : c + size] = 0.97  # light panels
    return tex


def _user_texture(texture, rows, cols):
    arr = np.asarray(texture)
    if arr.dtype == bool:
        arr = arr.astype(np.float64)
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise TypeError(f"a texture must be a numeric image, got dtype {arr.dtype}")
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError("a texture contains NaN or infinity")
    if arr.ndim == 3:
        arr = (
            arr[..., :3].astype(np.float64)
            @ np.array([0.299, 0.587, 0.114])[: arr.shape[-1]]
        )
    if arr.ndim != 2 or min(arr.shape) < 1:
        raise ValueError(f"a texture must be a 2-D or 3-D image, got shape {arr.shape}")
    arr = arr.astype(np.float64)
    if np.issubdtype(np.asarray(texture).dtype, np.integer):
        arr = arr / 255.0
    arr = cv2.resize(arr.astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA)
    return np.clip(arr, 0.0, 1.0)


# --------------------------------------------------------------------------- #
# World construction                                                           #
# --------------------------------------------------------------------------- #


class _AtlasBuilder:
    """Packs textures in rows of a fixed-width atlas (shelf packing), 2 px apart."""

    def __init__(self, width):
        self.width = width
        self.blocks = []  # (row0, col0, tex)
        self.row = 0
        self.col = 0
        self.shelf = 0

    def add(self, tex):
        tex = np.asarray(tex, np.float32)
        rows, cols = tex.shape
        cols = min(cols, self.width - 4)
        tex = tex[:, :cols]
        if self.col + cols + 4 > self.width:
            self.row += self.shelf + 4
            self.col, self.shelf = 0, 0
        r0, c0 = self.row + 2, self.col + 2
        self.blocks.append((r0, c0, tex))
        self.col += cols + 4
        self.shelf = max(self.shelf, rows)
        return Region(r0, c0, rows, cols)

    def build(self):
        height = self.row + self.shelf + 4
        atlas = np.zeros((height, self.width), np.float32)
        for r0, c0, tex in self.blocks:
            rows, cols = tex.shape
            # replicate the edges into the 2-px gutter so bilinear reads stay clean
            padded = cv2.copyMakeBorder(tex, 2, 2, 2, 2, cv2.BORDER_REPLICATE)
            atlas[r0 - 2 : r0 + rows + 2, c0 - 2 : c0 + cols + 2] = padded
        return np.clip(atlas, 0.0, 1.0)


def atlas_shape(room_size, margin, ceiling_height, n_boxes):
    """An upper bound on the ``(rows, cols)`` of :func:`build_world`'s texture atlas.

    The shelf packer puts each wall on its own shelf (the atlas is as wide as the
    longest wall), the box faces and tops on shelves of at most the tallest face,
    then the floor and the ceiling.
    """
    lx, ly = room_size
    ppm = PIXELS_PER_METRE
    wall_len = (lx + 2 * margin, ly + 2 * margin)
    cols = round(max(wall_len) * ppm) + 8
    wall_rows = round(ceiling_height * ppm)
    face_rows = round(_BOX_FACE_MAX[0] * ppm)
    face_cols = round(_BOX_FACE_MAX[1] * ppm) + 4
    per_shelf = max((cols - 4) // face_cols, 1)
    box_shelves = -(-5 * int(n_boxes) // per_shelf) + 1
    floor_rows = round(wall_len[1] * ppm)
    rows = (
        4 * (wall_rows + 4) + box_shelves * (face_rows + 4) + 2 * (floor_rows + 4) + 4
    )
    return rows, cols


class _Boxes(NamedTuple):
    """Box obstacles: centres (B, 2), half sizes (B, 2), angles (B,), heights (B,)."""

    center: np.ndarray
    half: np.ndarray
    angle: np.ndarray
    height: np.ndarray


def _place_boxes(rng, room_size, margin, n_obstacles):
    """Random boxes against the walls, in the margin, clear of each other.

    Draws until ``n_obstacles`` boxes are placed, ``200 n_obstacles`` draws are
    spent or 2,000 consecutive draws miss (the margin is then nearly full).
    """
    lx, ly = room_size
    x0, y0, x1, y1 = -margin, -margin, lx + margin, ly + margin
    centers, halves, angles, heights = [], [], [], []
    placed_c = np.empty((0, 2))
    placed_r = np.empty(0)
    tries = misses = 0
    while (
        len(centers) < n_obstacles
        and tries < 200 * max(n_obstacles, 1)
        and misses < 2000
    ):
        tries += 1
        misses += 1
        hx, hy = rng.uniform(0.15, 0.55, 2)
        side = rng.integers(0, 4)
        depth = 0.05 + rng.uniform(0.0, max(margin - 0.35 - 2 * max(hx, hy), 0.0))
        if side == 0:
            c = (rng.uniform(x0 + 0.6, x1 - 0.6), y0 + depth + hy)
        elif side == 1:
            c = (x1 - depth - hx, rng.uniform(y0 + 0.6, y1 - 0.6))
        elif side == 2:
            c = (rng.uniform(x0 + 0.6, x1 - 0.6), y1 - depth - hy)
        else:
            c = (x0 + depth + hx, rng.uniform(y0 + 0.6, y1 - 0.6))
        c = np.array(c)
        ang = rng.uniform(-0.3, 0.3)
        r = np.hypot(hx, hy)
        # keep clear of the surveillance area (0.3 m) and of the other boxes
        if (-0.3 - r < c[0] < lx + 0.3 + r) and (-0.3 - r < c[1] < ly + 0.3 + r):
            continue
        if len(placed_r) and np.any(np.hypot(*(placed_c - c).T) < r + placed_r + 0.05):
            continue
        misses = 0
        placed_c = np.vstack([placed_c, c])
        placed_r = np.append(placed_r, r)
        centers.append(c)
        halves.append(np.array([hx, hy]))
        angles.append(ang)
        heights.append(rng.uniform(0.5, 2.0))
    return _Boxes(
        center=np.array(centers).reshape(-1, 2),
        half=np.array(halves).reshape(-1, 2),
        angle=np.array(angles, dtype=float),
        height=np.array(heights, dtype=float),
    )


class _TextureSource:
    """The user's textures in turn, or procedural ones drawn from ``rng``."""

    def __init__(self, rng, textures):
        self.rng = rng
        self.user = list(textures) if textures is not None else []
        self.n_used = 0

    def __call__(self, make, rows, cols):
        if not self.user:
            return make(self.rng, rows, cols)
        tex = _user_texture(self.user[self.n_used % len(self.user)], rows, cols)
        self.n_used += 1
        return tex


class _AtlasLayout(NamedTuple):
    """The texture atlas and the region of every surface in it."""

    atlas: np.ndarray
    wall_regions: list
    box_face_regions: list
    box_top_regions: list
    floor_region: Region
    ceiling_region: Region


def _texture_atlas(rng, bounds, ceiling_height, boxes, textures):
    """Texture the walls, the box faces and tops, the floor and the ceiling."""
    x0, y0, x1, y1 = bounds
    ppm = PIXELS_PER_METRE
    wall_len = [x1 - x0, y1 - y0, x1 - x0, y1 - y0]
    wall_rows = int(round(ceiling_height * ppm))
    builder = _AtlasBuilder(int(round(max(wall_len) * ppm)) + 8)
    texture = _TextureSource(rng, textures)
    wall_regions = [
        builder.add(texture(_wall_texture, wall_rows, int(round(L * ppm))))
        for L in wall_len
    ]
    box_face_regions, box_top_regions = [], []
    for (hx, hy), h in zip(boxes.half, boxes.height):
        faces = []
        for k in range(4):
            width = 2 * (hy if k % 2 == 0 else hx)
            faces.append(
                builder.add(
                    texture(
                        _box_texture,
                        max(int(round(h * ppm)), 2),
                        max(int(round(width * ppm)), 2),
                    )
                )
            )
        box_face_regions.append(faces)
        box_top_regions.append(
            builder.add(
                _box_texture(
                    rng,
                    max(int(round(2 * hy * ppm)), 2),
                    max(int(round(2 * hx * ppm)), 2),
                )
            )
        )
    frows, fcols = int(round((y1 - y0) * ppm)), int(round((x1 - x0) * ppm))
    floor_region = builder.add(_floor_texture(rng, frows, fcols))
    ceiling_region = builder.add(_ceiling_texture(rng, frows, fcols))
    return _AtlasLayout(
        builder.build(),
        wall_regions,
        box_face_regions,
        box_top_regions,
        floor_region,
        ceiling_region,
    )


def _surface_shades(box_angle):
    """Lambertian-like shading from a fixed light direction, per face normal.

    Returns the shade of the four walls (S, E, N, W) and a ``(B, 5)`` array of
    the boxes' four faces and top.
    """
    light = np.array([np.cos(0.7), np.sin(0.7)])
    wall_normals = np.array([[0, 1], [-1, 0], [0, -1], [1, 0]], float)
    wall_shade = 0.85 + 0.15 * wall_normals @ light
    box_shade = np.empty((len(box_angle), 5))
    for b, ang in enumerate(box_angle):
        for k in range(4):
            phi = ang + k * np.pi / 2
            box_shade[b, k] = 0.75 + 0.25 * (
                np.cos(phi) * light[0] + np.sin(phi) * light[1]
            )
        box_shade[b, 4] = 1.05
    return wall_shade, box_shade


def build_world(
    rng,
    room_size,
    *,
    margin=1.5,
    n_obstacles=8,
    ceiling_height=2.5,
    camera_height=1.0,
    textures=None,
):
    """A random room around the surveillance area ``[0, Lx] x [0, Ly]``.

    The walls stand ``margin`` metres outside the area; the box obstacles lie in
    that margin (never in the area the camera visits), against the walls.
    """
    lx, ly = room_size
    bounds = (-margin, -margin, lx + margin, ly + margin)
    boxes = _place_boxes(rng, room_size, margin, n_obstacles)
    layout = _texture_atlas(rng, bounds, ceiling_height, boxes, textures)
    wall_shade, box_shade = _surface_shades(boxes.angle)
    return World(
        bounds=bounds,
        ceiling_height=float(ceiling_height),
        camera_height=float(camera_height),
        box_center=boxes.center,
        box_half=boxes.half,
        box_angle=boxes.angle,
        box_height=boxes.height,
        atlas=layout.atlas,
        wall_regions=layout.wall_regions,
        box_face_regions=layout.box_face_regions,
        box_top_regions=layout.box_top_regions,
        floor_region=layout.floor_region,
        ceiling_region=layout.ceiling_region,
        wall_shade=wall_shade,
        box_shade=box_shade,
    )


# --------------------------------------------------------------------------- #
# Rendering                                                                    #
# --------------------------------------------------------------------------- #


def _clip_to(coord, start, size):
    return np.clip(coord, start, start + size - 1.0)


def render_panorama(
    world,
    position,
    yaw,
    shape,
    elevation_range,
    *,
    extra_boxes=None,
    shade_columns=None,
):
    """Grey panorama (float32 in ~[0, 1]) seen from ``position`` with camera ``yaw``.

    Row 0 looks up at ``elevation_range[1]``, the last row down at
    ``elevation_range[0]`` (radians); column ``j`` looks along the world
    azimuth ``yaw + 2 pi j / W``.

    ``extra_boxes``: ``(center (k, 2), half (k, 2), angle (k,), height (k,),
    level (k,))`` uniformly textured boxes (moving occluders).
    """
    rows, cols = shape
    rays = _camera_rays(world, position, yaw, shape, elevation_range)
    canvas = _paint_background(world, rays)
    boxes = _scene_boxes(world, extra_boxes)
    if len(boxes.height):
        _paint_boxes(boxes, rays, canvas)
    map_x = np.empty((rows, cols), np.float32)
    map_y = np.empty((rows, cols), np.float32)
    map_x[:] = canvas.mx
    map_y[:] = canvas.my
    pano = cv2.remap(
        world.atlas, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    occ = canvas.const >= 0
    if occ.any():
        pano[occ] = canvas.const[occ]
    pano *= canvas.shade
    if shade_columns is not None:
        pano *= shade_columns[None, :].astype(np.float32)
    return pano


class _Rays(NamedTuple):
    """The camera's rays: one azimuth per column, one elevation per row."""

    px: float  # camera position [m]
    py: float
    dx: np.ndarray  # (C,) horizontal direction of each column
    dy: np.ndarray
    tan_e: np.ndarray  # (R, 1) tangent of each row's elevation
    t_wall: np.ndarray  # (C,) horizontal distance to the wall hit
    wall_id: np.ndarray  # (C,) 0: south (y0), 1: east (x1), 2: north (y1), 3: west
    wall_u: np.ndarray  # (C,) coordinate along that wall [m]
    t_plane: np.ndarray  # (R, 1) horizontal distance to the floor or the ceiling
    on_plane: np.ndarray  # (R, C) the floor or ceiling is met before the wall
    cam_h: float  # camera height [m]
    ceil_h: float  # ceiling height [m]


def _camera_rays(world, position, yaw, shape, elevation_range):
    """Intersect every column's ray with the walls, every row's with the planes."""
    rows, cols = shape
    px, py = float(position[0]), float(position[1])
    x0, y0, x1, y1 = world.bounds
    cam_h, ceil_h = world.camera_height, world.ceiling_height

    az = yaw + 2.0 * np.pi * np.arange(cols) / cols
    dx, dy = np.cos(az), np.sin(az)
    if rows == 1:
        elev = np.array([np.mean(elevation_range)])
    else:
        elev = np.linspace(elevation_range[1], elevation_range[0], rows)
    tan_e = np.tan(elev)[:, None]  # (R, 1)

    # walls: the exit of the room's slab
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (x1 - px) / dx, np.where(dx < 0, (x0 - px) / dx, np.inf))
        ty = np.where(dy > 0, (y1 - py) / dy, np.where(dy < 0, (y0 - py) / dy, np.inf))
    t_wall = np.minimum(tx, ty)
    hx_, hy_ = px + t_wall * dx, py + t_wall * dy
    wall_id = np.where(tx < ty, np.where(dx > 0, 1, 3), np.where(dy > 0, 2, 0))
    wall_u = np.select(
        [wall_id == 0, wall_id == 1, wall_id == 2],
        [hx_ - x0, hy_ - y0, x1 - hx_],
        default=y1 - hy_,
    )
    # floor / ceiling / wall per pixel
    with np.errstate(divide="ignore"):
        t_plane = np.where(
            tan_e < 0,
            cam_h / -tan_e,
            np.where(tan_e > 0, (ceil_h - cam_h) / tan_e, np.inf),
        )  # (R, 1)
    on_plane = t_plane < t_wall[None, :]  # (R, C)
    return _Rays(
        px, py, dx, dy, tan_e, t_wall, wall_id, wall_u, t_plane, on_plane, cam_h, ceil_h
    )


@dataclass
class _Canvas:
    """Per pixel: atlas coordinates, shade, occluder level and nearest distance."""

    mx: np.ndarray  # (R, C) atlas column
    my: np.ndarray  # (R, C) atlas row
    shade: np.ndarray  # (R, C) float32
    const: np.ndarray  # (R, C) float32 uniform occluder level, -1 for none
    t_best: np.ndarray  # (R, C) horizontal distance of the surface painted


def _paint_background(world, rays):
    """Paint the walls, the floor and the ceiling every pixel's ray meets."""
    rows, cols = rays.on_plane.shape
    x0, y0 = world.bounds[:2]
    ppm = PIXELS_PER_METRE
    t_bg = np.where(rays.on_plane, rays.t_plane, rays.t_wall[None, :])
    shade = np.ones((rows, cols), np.float32)
    const = np.full((rows, cols), -1.0, np.float32)  # uniform occluder level

    # walls
    z = rays.cam_h + rays.t_wall[None, :] * rays.tan_e
    mx = np.empty((rows, cols))
    my = np.empty((rows, cols))
    for k, reg in enumerate(world.wall_regions):
        sel = rays.wall_id == k
        if not sel.any():
            continue
        mx[:, sel] = _clip_to(reg.col0 + rays.wall_u[sel] * ppm, reg.col0, reg.cols)[
            None, :
        ]
        my[:, sel] = _clip_to(
            reg.row0 + (rays.ceil_h - z[:, sel]) * ppm, reg.row0, reg.rows
        )
        shade[:, sel] = world.wall_shade[k]
    # floor and ceiling
    fx = rays.px + rays.t_plane * rays.dx[None, :]
    fy = rays.py + rays.t_plane * rays.dy[None, :]
    up = np.broadcast_to(rays.tan_e > 0, (rows, cols))
    for reg, sel, s in (
        (world.floor_region, rays.on_plane & ~up, 0.9),
        (world.ceiling_region, rays.on_plane & up, 1.0),
    ):
        mx[sel] = _clip_to(reg.col0 + (fx[sel] - x0) * ppm, reg.col0, reg.cols)
        my[sel] = _clip_to(reg.row0 + (fy[sel] - y0) * ppm, reg.row0, reg.rows)
        shade[sel] = s
    return _Canvas(mx, my, shade, const, t_bg)


class _SceneBoxes(NamedTuple):
    """The world's boxes and the occluders, with their atlas tables ``(B, 5)``."""

    center: np.ndarray
    half: np.ndarray
    angle: np.ndarray
    height: np.ndarray
    level: np.ndarray  # uniform grey of an occluder, -1 for a textured box
    tab_r0: np.ndarray
    tab_c0: np.ndarray
    tab_nr: np.ndarray
    tab_nc: np.ndarray
    tab_shade: np.ndarray


def _scene_boxes(world, extra_boxes):
    """The world's boxes followed by ``extra_boxes`` (uniform occluders)."""
    centers, halves, angles, heights = (
        world.box_center,
        world.box_half,
        world.box_angle,
        world.box_height,
    )
    n_static = len(heights)
    levels = np.full(n_static, -1.0)
    if extra_boxes is not None and len(extra_boxes[3]):
        centers = np.vstack([centers, extra_boxes[0]])
        halves = np.vstack([halves, extra_boxes[1]])
        angles = np.concatenate([angles, extra_boxes[2]])
        heights = np.concatenate([heights, extra_boxes[3]])
        levels = np.concatenate([levels, extra_boxes[4]])
    n_boxes = len(heights)
    tab_r0, tab_c0, tab_nr, tab_nc, tab_shade = world.tables
    if n_boxes > n_static:
        k_extra = n_boxes - n_static
        face_shade = np.tile([0.8, 0.9, 0.8, 0.9, 1.0], (k_extra, 1))
        tab_r0 = np.vstack([tab_r0, np.zeros((k_extra, 5))])
        tab_c0 = np.vstack([tab_c0, np.zeros((k_extra, 5))])
        tab_nr = np.vstack([tab_nr, np.ones((k_extra, 5))])
        tab_nc = np.vstack([tab_nc, np.ones((k_extra, 5))])
        tab_shade = np.vstack([tab_shade, face_shade])
    return _SceneBoxes(
        centers,
        halves,
        angles,
        heights,
        levels,
        tab_r0,
        tab_c0,
        tab_nr,
        tab_nc,
        tab_shade,
    )


class _Slabs(NamedTuple):
    """Each column's ray against each box, in the box's frame (slab method)."""

    qx: np.ndarray  # (B,) camera in the box frame
    qy: np.ndarray
    ex: np.ndarray  # (C, B) ray direction in the box frame
    ey: np.ndarray
    x_axis: np.ndarray  # (C, B) the ray enters through an x = +-hx face
    t_in: np.ndarray  # (C, B) entry distance
    t_out: np.ndarray  # (C, B) exit distance
    hit: np.ndarray  # (C, B) the ray meets the box before the wall


def _box_slabs(boxes, rays):
    ca, sa = np.cos(boxes.angle), np.sin(boxes.angle)
    rel = np.array([rays.px, rays.py])[None, :] - boxes.center  # (B, 2)
    qx = ca * rel[:, 0] + sa * rel[:, 1]  # camera in box frame
    qy = -sa * rel[:, 0] + ca * rel[:, 1]
    ex = ca[None, :] * rays.dx[:, None] + sa[None, :] * rays.dy[:, None]  # (C, B)
    ey = -sa[None, :] * rays.dx[:, None] + ca[None, :] * rays.dy[:, None]
    halves = boxes.half
    with np.errstate(divide="ignore", invalid="ignore"):
        t1x = (-halves[:, 0] - qx) / ex
        t2x = (halves[:, 0] - qx) / ex
        t1y = (-halves[:, 1] - qy) / ey
        t2y = (halves[:, 1] - qy) / ey
    tminx, tmaxx = np.minimum(t1x, t2x), np.maximum(t1x, t2x)
    tminy, tmaxy = np.minimum(t1y, t2y), np.maximum(t1y, t2y)
    tminx = np.where(np.isnan(tminx), -np.inf, tminx)
    tminy = np.where(np.isnan(tminy), -np.inf, tminy)
    tmaxx = np.where(np.isnan(tmaxx), np.inf, tmaxx)
    tmaxy = np.where(np.isnan(tmaxy), np.inf, tmaxy)
    t_in = np.maximum(tminx, tminy)
    t_out = np.minimum(tmaxx, tmaxy)
    hit = (t_out >= t_in) & (t_in > 1e-6) & (t_in < rays.t_wall[:, None])
    return _Slabs(qx, qy, ex, ey, tminx >= tminy, t_in, t_out, hit)


class _Layer(NamedTuple):
    """The ``k``-th nearest box of every column (``valid``: hit at all)."""

    b: np.ndarray  # (C,) box index
    valid: np.ndarray  # (C,)
    t_in: np.ndarray  # (C,)
    t_out: np.ndarray  # (C,)
    x_axis: np.ndarray  # (C,)
    ex: np.ndarray  # (C,)
    ey: np.ndarray  # (C,)


def _paint_boxes(boxes, rays, canvas):
    """Paint, nearest first, the box faces and tops in front of the background."""
    slabs = _box_slabs(boxes, rays)
    n_hits = slabs.hit.sum(axis=1)
    depth = int(n_hits.max()) if n_hits.size else 0
    if not depth:
        return
    cols = len(rays.dx)
    key = np.where(slabs.hit, slabs.t_in, np.inf)
    order = np.argsort(key, axis=1)[:, :depth]  # (C, K) nearest first
    col_idx = np.arange(cols)[:, None]
    t_in_k = np.take_along_axis(slabs.t_in, order, 1)
    t_out_k = np.take_along_axis(slabs.t_out, order, 1)
    hit_k = np.take_along_axis(slabs.hit, order, 1)
    x_axis_k = np.take_along_axis(slabs.x_axis, order, 1)
    ex_k = slabs.ex[col_idx, order]
    ey_k = slabs.ey[col_idx, order]
    assigned = np.zeros(canvas.shade.shape, bool)
    canvas.t_best = canvas.t_best.copy()
    for k in range(depth):
        layer = _Layer(
            order[:, k],
            hit_k[:, k],
            t_in_k[:, k],
            t_out_k[:, k],
            x_axis_k[:, k],
            ex_k[:, k],
            ey_k[:, k],
        )
        assigned |= _paint_layer(boxes, slabs, rays, layer, canvas, assigned)


def _paint_layer(boxes, slabs, rays, layer, canvas, assigned):
    """Paint one layer's front faces and tops where nothing nearer is painted.

    Returns the mask of the pixels painted.
    """
    cam_h, tan_e = rays.cam_h, rays.tan_e
    b, ti, to = layer.b, layer.t_in, layer.t_out
    hb = boxes.height[b]
    z_in = cam_h + ti[None, :] * tan_e  # (R, C)
    front = layer.valid[None, :] & (z_in >= 0) & (z_in <= hb[None, :])
    with np.errstate(divide="ignore"):
        t_top = np.where(tan_e < 0, (cam_h - hb[None, :]) / -tan_e, np.inf)
    top = (
        layer.valid[None, :]
        & (z_in > hb[None, :])
        & (tan_e < 0)
        & (t_top <= to[None, :])
    )
    new_front = front & ~assigned & (ti[None, :] < canvas.t_best)
    new_top = top & ~assigned & ~new_front & (t_top < canvas.t_best)
    if new_front.any():
        _paint_fronts(boxes, slabs, layer, z_in, new_front, canvas)
    if new_top.any():
        _paint_tops(boxes, slabs, layer, t_top, new_top, canvas)
    return new_front | new_top


def _paint_fronts(boxes, slabs, layer, z_in, new_front, canvas):
    """Paint the front faces: which face and the coordinate along it."""
    ppm = PIXELS_PER_METRE
    b, ti = layer.b, layer.t_in
    hxb, hyb = boxes.half[b, 0], boxes.half[b, 1]
    qxb, qyb = slabs.qx[b], slabs.qy[b]
    # columns whose ray misses this box (t_in infinite, direction 0
    # along an axis) give NaN here; only the hits are read
    with np.errstate(invalid="ignore"):
        lx_hit = qxb + ti * layer.ex
        ly_hit = qyb + ti * layer.ey
    # faces: 0 (+x), 1 (+y), 2 (-x), 3 (-y), walked counter-clockwise
    face = np.where(
        layer.x_axis, np.where(layer.ex < 0, 0, 2), np.where(layer.ey < 0, 1, 3)
    )
    u = np.select(
        [face == 0, face == 1, face == 2],
        [ly_hit + hyb, hxb - lx_hit, hyb - ly_hit],
        default=lx_hit + hxb,
    )
    rr, cc = np.nonzero(new_front)
    bb, ff = b[cc], face[cc]
    zz = z_in[rr, cc]
    r0, c0 = boxes.tab_r0[bb, ff], boxes.tab_c0[bb, ff]
    canvas.mx[rr, cc] = np.clip(c0 + u[cc] * ppm, c0, c0 + boxes.tab_nc[bb, ff] - 1)
    canvas.my[rr, cc] = np.clip(
        r0 + (boxes.height[bb] - zz) * ppm, r0, r0 + boxes.tab_nr[bb, ff] - 1
    )
    canvas.shade[rr, cc] = boxes.tab_shade[bb, ff]
    canvas.const[rr, cc] = boxes.level[bb]
    canvas.t_best[rr, cc] = ti[cc]


def _paint_tops(boxes, slabs, layer, t_top, new_top, canvas):
    """Paint the box tops seen from above."""
    ppm = PIXELS_PER_METRE
    rr, cc = np.nonzero(new_top)
    bb = layer.b[cc]
    tt = t_top[rr, cc]
    lx_t = slabs.qx[bb] + tt * layer.ex[cc]
    ly_t = slabs.qy[bb] + tt * layer.ey[cc]
    r0, c0 = boxes.tab_r0[bb, 4], boxes.tab_c0[bb, 4]
    canvas.mx[rr, cc] = np.clip(
        c0 + (lx_t + boxes.half[bb, 0]) * ppm, c0, c0 + boxes.tab_nc[bb, 4] - 1
    )
    canvas.my[rr, cc] = np.clip(
        r0 + (ly_t + boxes.half[bb, 1]) * ppm, r0, r0 + boxes.tab_nr[bb, 4] - 1
    )
    canvas.shade[rr, cc] = boxes.tab_shade[bb, 4]
    canvas.const[rr, cc] = boxes.level[bb]
    canvas.t_best[rr, cc] = tt
