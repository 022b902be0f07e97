"""Omnidirectional image <-> panorama by inverse polar mapping (dissertation 2.1).

Conventions shared by every function here and by
:func:`sklearn_predmodels.datasets.make_panoramic_world`:

* ``center = (cx, cy)`` is in pixel coordinates, ``cx`` the column and ``cy``
  the row of the mirror's axis in the donut image (OpenCV order);
* panorama row 0 is the outer radius and the last row the inner radius (for a
  camera looking up into a mirror the outer ring is the top of the scene);
* panorama column ``j`` looks along the azimuth ``theta_j = 2 pi j / W``
  measured from the image's +x axis towards +y (counter-clockwise on screen is
  clockwise in the world: a yaw rotation of the camera is a circular shift of
  the panorama's columns).
"""

import math
from functools import lru_cache
from numbers import Integral, Real

import numpy as np

from ..utils._optional import cv2

# OpenCV's flag of each interpolation, looked up when used (cv2 loads lazily)
_INTERPOLATIONS = {
    "nearest": "INTER_NEAREST",
    "linear": "INTER_LINEAR",
    "cubic": "INTER_CUBIC",
}


# OpenCV's remap addresses pixels with 16-bit signed integers
_MAX_SIDE = 32766


def _check_geometry(center, inner_radius, outer_radius):
    try:
        cx, cy = (float(c) for c in center)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"center must be a pair (cx, cy), got {center!r}") from exc
    if not all(
        isinstance(r, Real) and not isinstance(r, (bool, np.bool_))
        for r in (inner_radius, outer_radius)
    ):
        raise TypeError(
            "inner_radius and outer_radius must be real numbers, got "
            f"{inner_radius!r} and {outer_radius!r}"
        )
    inner, outer = float(inner_radius), float(outer_radius)
    if not (np.isfinite([cx, cy, inner, outer]).all()):
        raise ValueError(
            "center, inner_radius and outer_radius must be finite; got "
            f"center={center!r}, inner_radius={inner_radius!r}, "
            f"outer_radius={outer_radius!r}"
        )
    if inner < 0 or outer <= inner:
        raise ValueError(
            f"need 0 <= inner_radius < outer_radius, got inner_radius={inner}, "
            f"outer_radius={outer}"
        )
    return cx, cy, inner, outer


def _as_int(value):
    """``value`` as an int if it is a whole number (not a bool), else ``None``."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, Integral):
        return int(value)
    if isinstance(value, Real) and math.isfinite(value) and float(value).is_integer():
        return int(value)
    return None


def _check_shape2(shape, name, max_side=None):
    try:
        values = [_as_int(s) for s in shape]
    except TypeError:
        values = []
    if len(values) != 2 or None in values:
        raise TypeError(f"{name} must be a pair of ints, got {shape!r}")
    h, w = values
    if h < 1 or w < 1:
        raise ValueError(f"{name} must be positive, got {shape!r}")
    if max_side is not None and max(h, w) > max_side:
        raise ValueError(
            f"{name}={shape!r} is too large: OpenCV's remap handles at most "
            f"{max_side} pixels a side"
        )
    return h, w


def _check_ring_inside(geometry, panorama_shape, image_shape):
    """Refuse a ring that misses the images: every panorama pixel would be 0."""
    cx, cy, inner, outer = geometry
    height, width = image_shape[:2]
    map_x, map_y = _unwrap_maps(cx, cy, inner, outer, *panorama_shape)
    inside = (map_x >= -0.5) & (map_x <= width - 0.5)
    inside &= (map_y >= -0.5) & (map_y <= height - 0.5)
    if not inside.any():
        raise ValueError(
            f"center=({cx:g}, {cy:g}), inner_radius={inner:g} and outer_radius="
            f"{outer:g} put the unwrapping ring outside the images of shape "
            f"{tuple(image_shape)} (height x width; cx is a column, cy a row): "
            "every panorama pixel would be 0 and all images would look the same. "
            "Estimate the geometry with estimate_mirror_geometry."
        )


@lru_cache(maxsize=16)
def _unwrap_maps(cx, cy, inner, outer, height, width):
    """``(map_x, map_y)`` float32 of shape ``(height, width)``: panorama -> donut."""
    # radius sampled at row centres, outer radius at row 0
    if height == 1:
        radius = np.array([(inner + outer) / 2.0])
    else:
        radius = outer - (outer - inner) * np.arange(height) / (height - 1)
    theta = 2.0 * np.pi * np.arange(width) / width
    map_x = cx + radius[:, None] * np.cos(theta)[None, :]
    map_y = cy + radius[:, None] * np.sin(theta)[None, :]
    with np.errstate(over="ignore"):  # beyond float32: outside any image
        map_x, map_y = map_x.astype(np.float32), map_y.astype(np.float32)
    map_x.flags.writeable = False
    map_y.flags.writeable = False
    return map_x, map_y


@lru_cache(maxsize=16)
def _wrap_maps(cx, cy, inner, outer, pano_h, pano_w, img_h, img_w):
    """Maps donut pixel -> panorama coordinates, and the ring mask."""
    yy, xx = np.mgrid[0:img_h, 0:img_w].astype(np.float64)
    dx, dy = xx - cx, yy - cy
    radius = np.hypot(dx, dy)
    theta = np.mod(np.arctan2(dy, dx), 2.0 * np.pi)
    col = theta * pano_w / (2.0 * np.pi)  # in [0, pano_w]; column pano_w wraps
    if pano_h == 1:
        row = np.zeros_like(radius)
    else:
        row = (outer - radius) * (pano_h - 1) / (outer - inner)
    mask = (radius >= inner) & (radius <= outer)
    row = np.clip(row, 0, pano_h - 1)
    maps = (col.astype(np.float32), row.astype(np.float32))
    for m in maps:
        m.flags.writeable = False
    mask.flags.writeable = False
    return maps[0], maps[1], mask


def unwrap_maps(center, inner_radius, outer_radius, panorama_shape):
    """Sampling maps of the inverse polar mapping: panorama pixel -> donut pixel.

    Panorama pixel ``(i, j)`` reads the donut at column ``map_x[i, j]`` and row
    ``map_y[i, j]``: radius ``r_i = outer - (outer - inner) i / (H - 1)`` (the
    mid radius when ``H == 1``) and azimuth ``theta_j = 2 pi j / W`` about
    ``center``. These are the maps :func:`unwrap_panorama` hands to OpenCV's
    ``remap``; the maps of one geometry are computed once and cached.

    Parameters
    ----------
    center : (float, float)
        Mirror axis ``(cx, cy)`` in pixels (column, row).
    inner_radius, outer_radius : float
        Radii of the ring in pixels, ``0 <= inner_radius < outer_radius``.
    panorama_shape : (int, int)
        ``(rows, columns)`` of the panorama.

    Returns
    -------
    map_x, map_y : ndarray of shape panorama_shape, dtype float32
        Donut column and row of each panorama pixel. The arrays are shared by
        every call with the same arguments and are read-only; copy them to
        modify.

    See Also
    --------
    wrap_maps : the maps of the forward (panorama -> donut) mapping.
    unwrap_panorama : unwrap images with these maps.

    Examples
    --------
    >>> from sklearn_predmodels.feature_extraction import unwrap_maps
    >>> map_x, map_y = unwrap_maps((50.0, 40.0), 10, 30, (3, 4))
    >>> map_x[0].tolist(), map_y[:, 1].tolist()
    ([80.0, 50.0, 20.0, 50.0], [70.0, 60.0, 50.0])
    """
    cx, cy, inner, outer = _check_geometry(center, inner_radius, outer_radius)
    height, width = _check_shape2(panorama_shape, "panorama_shape")
    return _unwrap_maps(cx, cy, inner, outer, height, width)


def wrap_maps(center, inner_radius, outer_radius, panorama_shape, image_shape):
    """Sampling maps of the forward polar mapping: donut pixel -> panorama pixel.

    Donut pixel ``(y, x)`` at radius ``r`` and azimuth ``theta`` (in
    ``[0, 2 pi)``, from the image's +x axis towards +y) about ``center`` reads
    the panorama at column ``theta W / (2 pi)`` and row
    ``(outer - r) (H - 1) / (outer - inner)``, clipped to ``[0, H - 1]`` (row 0
    when ``H == 1``). These are the maps of :func:`wrap_panorama`; the maps of
    one geometry are computed once and cached.

    Parameters
    ----------
    center : (float, float)
        Mirror axis ``(cx, cy)`` in pixels (column, row).
    inner_radius, outer_radius : float
        Radii of the ring in pixels, ``0 <= inner_radius < outer_radius``.
    panorama_shape : (int, int)
        ``(rows, columns)`` of the panorama.
    image_shape : (int, int)
        ``(rows, columns)`` of the donut image.

    Returns
    -------
    map_x : ndarray of shape image_shape, dtype float32
        Panorama column of each donut pixel, in ``[0, W]``; column ``W`` is
        column 0 again (the 0/360 degree seam), so a remap must pad the
        panorama circularly.
    map_y : ndarray of shape image_shape, dtype float32
        Panorama row of each donut pixel.
    mask : ndarray of shape image_shape, dtype bool
        True for the donut pixels inside the ring
        (``inner_radius <= r <= outer_radius``).

    The three arrays are shared by every call with the same arguments and are
    read-only; copy them to modify.

    See Also
    --------
    unwrap_maps : the maps of the inverse (donut -> panorama) mapping.
    wrap_panorama : wrap panoramas with these maps.

    Examples
    --------
    >>> from sklearn_predmodels.feature_extraction import wrap_maps
    >>> map_x, map_y, mask = wrap_maps((2.0, 2.0), 1, 2, (3, 8), (5, 5))
    >>> float(map_x[2, 4]), float(map_y[2, 4]), bool(mask[2, 4]), bool(mask[2, 2])
    (0.0, 0.0, True, False)
    """
    cx, cy, inner, outer = _check_geometry(center, inner_radius, outer_radius)
    pano_h, pano_w = _check_shape2(panorama_shape, "panorama_shape")
    img_h, img_w = _check_shape2(image_shape, "image_shape")
    return _wrap_maps(cx, cy, inner, outer, pano_h, pano_w, img_h, img_w)


def _check_interpolation(interpolation):
    if not isinstance(interpolation, str) or interpolation not in _INTERPOLATIONS:
        raise ValueError(
            f"interpolation must be one of {sorted(_INTERPOLATIONS)}, "
            f"got {interpolation!r}"
        )


def _as_image_batch(images, name="images"):
    """Return ``(batch, single)``: a ``(n, H, W[, C])`` array and whether one was given."""
    try:
        arr = np.asarray(images)
    except ValueError:
        raise ValueError(
            f"{name} must be a rectangular array of numbers; got a ragged sequence "
            "(images or rows of different sizes)"
        ) from None
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.number) or arr.dtype == bool
    ):
        raise TypeError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    if arr.ndim == 2:
        batch, single = arr[None], True
    elif arr.ndim == 3:
        batch, single = (arr[None], True) if arr.shape[-1] in (3, 4) else (arr, False)
    elif arr.ndim == 4:
        batch, single = arr, False
    else:
        raise ValueError(
            f"{name} must be (H, W), (H, W, 3), (n, H, W) or (n, H, W, 3); "
            f"got shape {arr.shape}"
        )
    if batch.size == 0:
        raise ValueError(f"{name} is empty: got shape {arr.shape}")
    if np.issubdtype(batch.dtype, np.inexact) and not np.all(np.isfinite(batch)):
        raise ValueError(f"{name} contains NaN or infinity")
    if max(batch.shape[1:3]) > _MAX_SIDE:
        raise ValueError(
            f"{name} of {batch.shape[1]} x {batch.shape[2]} pixels is too large: "
            f"OpenCV's remap handles at most {_MAX_SIDE} pixels a side"
        )
    return batch, single


def _cv_ready(image):
    """OpenCV's remap needs float32/float64/uint8/uint16/int16 contiguous arrays."""
    if image.dtype in (np.uint8, np.uint16, np.int16, np.float32, np.float64):
        return np.ascontiguousarray(image)
    return np.ascontiguousarray(image, dtype=np.float64)


def unwrap_panorama(
    images,
    center,
    inner_radius,
    outer_radius,
    panorama_shape=(128, 512),
    *,
    interpolation="linear",
):
    """Unwrap donut-shaped omnidirectional images into panoramas ([1]_ section 2.1).

    The inverse polar mapping of [1]_ Fig. 2.1 (a) -> (b): panorama pixel
    ``(i, j)`` takes the donut's value at radius
    ``r_i = outer - (outer - inner) i / (H - 1)`` and azimuth
    ``theta_j = 2 pi j / W`` about ``center`` (bilinear by default, OpenCV
    ``remap``; the maps are computed once per geometry and cached).

    Parameters
    ----------
    images : array-like of shape (H, W), (H, W, C), (n, H, W) or (n, H, W, C)
        One image or a batch (``C`` is 3 or 4; a 3-D array whose last axis is
        3 or 4 is taken as one colour image).
    center : (float, float)
        Mirror axis ``(cx, cy)`` in pixels (column, row).
    inner_radius, outer_radius : float
        Radii of the ring in pixels.
    panorama_shape : (int, int), default=(128, 512)
        ``(rows, columns)`` of the panorama.
    interpolation : {"linear", "nearest", "cubic"}, default="linear"
        OpenCV interpolation.

    Returns
    -------
    panoramas : ndarray of shape (n, rows, columns[, C]) or (rows, columns[, C])
        Same dtype as ``images``; pixels that fall outside the image are 0.

    Raises
    ------
    ValueError
        When the ring of ``center`` and the radii misses the images
        altogether (every panorama pixel would be 0), naming them and the
        image shape.

    See Also
    --------
    wrap_panorama : the forward (panorama -> donut) mapping.
    estimate_mirror_geometry : estimate ``center`` and the radii.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.feature_extraction import unwrap_panorama
    >>> donut = np.zeros((100, 100), dtype=np.uint8)
    >>> unwrap_panorama(donut, (49.5, 49.5), 10, 45, (16, 64)).shape
    (16, 64)
    """
    cx, cy, inner, outer = _check_geometry(center, inner_radius, outer_radius)
    height, width = _check_shape2(panorama_shape, "panorama_shape", _MAX_SIDE)
    _check_interpolation(interpolation)
    batch, single = _as_image_batch(images)
    _check_ring_inside((cx, cy, inner, outer), (height, width), batch.shape[1:3])
    map_x, map_y = _unwrap_maps(cx, cy, inner, outer, height, width)
    flag = getattr(cv2, _INTERPOLATIONS[interpolation])
    dtype = batch.dtype
    out = []
    for image in batch:
        src = _cv_ready(image)
        if src.ndim == 3 and src.shape[-1] > 4:
            raise ValueError(f"too many channels: {src.shape[-1]}")
        res = cv2.remap(src, map_x, map_y, flag, borderMode=cv2.BORDER_CONSTANT)
        out.append(res)
    result = np.stack(out).astype(dtype, copy=False)
    return result[0] if single else result


def wrap_panorama(
    panoramas,
    center,
    inner_radius,
    outer_radius,
    image_shape,
    *,
    fill=0,
    interpolation="linear",
    return_mask=False,
):
    """Map panoramas back onto the donut of an omnidirectional image.

    The forward model of :func:`unwrap_panorama`: donut pixel ``(x, y)`` at
    radius ``r`` and azimuth ``theta`` takes the panorama's value at row
    ``(outer - r) (H - 1) / (outer - inner)`` and column ``theta W / (2 pi)``,
    interpolated circularly across the 0/360 degree seam. Pixels outside the
    ring get ``fill``.

    Parameters
    ----------
    panoramas : array-like of shape (H, W), (H, W, C), (n, H, W) or (n, H, W, C)
        One panorama or a batch.
    center : (float, float)
        Mirror axis ``(cx, cy)`` in pixels.
    inner_radius, outer_radius : float
        Ring radii in pixels.
    image_shape : (int, int)
        ``(rows, columns)`` of the donut image.
    fill : float, default=0
        Value outside the ring; it must fit the panoramas' dtype (0..255 for
        uint8; NaN only for float panoramas), else a ``ValueError``.
    interpolation : {"linear", "nearest", "cubic"}, default="linear"
        OpenCV interpolation.
    return_mask : bool, default=False
        Also return the boolean ring mask of shape ``image_shape``.

    Returns
    -------
    images : ndarray of shape (n, rows, columns[, C]) or (rows, columns[, C])
        Same dtype as ``panoramas``.
    mask : ndarray of shape image_shape
        Only when ``return_mask``: True inside the ring.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.feature_extraction import wrap_panorama
    >>> pano = np.full((16, 64), 200, dtype=np.uint8)
    >>> donut = wrap_panorama(pano, (49.5, 49.5), 10, 45, (100, 100))
    >>> int(donut[50, 80]), int(donut[50, 50]), int(donut[0, 0])
    (200, 0, 0)
    """
    cx, cy, inner, outer = _check_geometry(center, inner_radius, outer_radius)
    img_h, img_w = _check_shape2(image_shape, "image_shape", _MAX_SIDE)
    _check_interpolation(interpolation)
    batch, single = _as_image_batch(panoramas, "panoramas")
    _check_fill(fill, batch.dtype)
    pano_h, pano_w = batch.shape[1:3]
    map_x, map_y, mask = _wrap_maps(cx, cy, inner, outer, pano_h, pano_w, img_h, img_w)
    flag = getattr(cv2, _INTERPOLATIONS[interpolation])
    dtype = batch.dtype
    out = []
    for pano in batch:
        src = _cv_ready(pano)
        # one wrapped column on each side makes the 0/360 seam continuous
        src = np.concatenate([src[:, -1:], src, src[:, :2]], axis=1)
        res = cv2.remap(src, map_x + 1.0, map_y, flag, borderMode=cv2.BORDER_REPLICATE)
        res = np.array(res, dtype=dtype)
        res[~mask] = fill
        out.append(res)
    result = np.stack(out)
    result = result[0] if single else result
    return (result, mask.copy()) if return_mask else result


def _check_fill(fill, dtype):
    """``fill`` must be a real number that ``dtype`` can hold."""
    if isinstance(fill, (bool, np.bool_)) or not isinstance(fill, Real):
        raise TypeError(f"fill must be a real number, got {fill!r}")
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        if not (math.isfinite(fill) and info.min <= fill <= info.max):
            raise ValueError(
                f"fill={fill!r} does not fit the panoramas' dtype {dtype} "
                f"(range {info.min} .. {info.max})"
            )
    elif np.issubdtype(dtype, np.bool_) and fill not in (0, 1):
        raise ValueError(f"fill={fill!r} does not fit boolean panoramas (0 or 1)")


def _grey_mean(images):
    batch, _ = _as_image_batch(images)
    batch = batch.astype(np.float64)
    if batch.ndim == 4:
        batch = batch[..., :3] @ np.array([0.299, 0.587, 0.114])[: batch.shape[-1]]
    return batch.mean(axis=0)


def _radial_profile(image, cx, cy, max_radius):
    """Mean over azimuth of ``image`` at integer radii 0..max_radius (valid pixels)."""
    n_r = int(math.ceil(max_radius)) + 1
    n_theta = max(64, int(2 * np.pi * max_radius))
    radius = np.arange(n_r, dtype=np.float64)
    theta = 2 * np.pi * np.arange(n_theta) / n_theta
    xs = cx + radius[:, None] * np.cos(theta)
    ys = cy + radius[:, None] * np.sin(theta)
    h, w = image.shape
    valid = (xs >= 0) & (xs <= w - 1) & (ys >= 0) & (ys <= h - 1)
    vals = cv2.remap(
        np.ascontiguousarray(image, dtype=np.float32),
        xs.astype(np.float32),
        ys.astype(np.float32),
        cv2.INTER_LINEAR,
    ).astype(np.float64)
    count = valid.sum(axis=1)
    prof = np.where(
        count > 0, (vals * valid).sum(axis=1) / np.maximum(count, 1), np.nan
    )
    return prof, count


def estimate_mirror_geometry(images, center=None, *, smooth=3.0):
    """Estimate the centre and the inner and outer radii of the mirror's ring.

    Works on the mean grey image of the batch (moving content averages out):

    1. centre (when not given): Otsu threshold of the mean image, the largest
       bright connected region, its holes filled; the centre of its minimum
       enclosing circle;
    2. radii: the azimuthal mean profile ``m(r)`` over the pixels inside the
       image, smoothed by a Gaussian of ``smooth`` pixels; the outer radius is
       the steepest fall ``min dm/dr`` (bright mirror to dark housing), the
       inner radius the steepest rise ``max dm/dr`` inside it (dark camera
       hole to the bright ring).

    Parameters
    ----------
    images : array-like of shape (H, W), (H, W, 3), (n, H, W) or (n, H, W, 3)
        One donut image or several from the same camera.
    center : (float, float) or None, default=None
        Known centre ``(cx, cy)`` (e.g. from a calibration); estimated if None.
        It must lie inside the image.
    smooth : float, default=3.0
        Gaussian smoothing (pixels) of the radial profile; 0 for none.

    Returns
    -------
    center : (float, float)
        ``(cx, cy)`` in pixels.
    inner_radius, outer_radius : float
        In pixels.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.feature_extraction import (
    ...     estimate_mirror_geometry, wrap_panorama)
    >>> rng = np.random.default_rng(0)
    >>> pano = rng.integers(100, 255, size=(40, 200)).astype(np.uint8)
    >>> donut = wrap_panorama(pano, (100.0, 90.0), 25, 80, (180, 200))
    >>> (cx, cy), r0, r1 = estimate_mirror_geometry(donut)
    >>> bool(abs(cx - 100) < 2 and abs(cy - 90) < 2)
    True
    >>> bool(abs(r0 - 25) < 3 and abs(r1 - 80) < 3)
    True
    """
    if (
        isinstance(smooth, (bool, np.bool_))
        or not isinstance(smooth, Real)
        or not (math.isfinite(smooth) and smooth >= 0)
    ):
        raise ValueError(f"smooth must be a finite number >= 0, got {smooth!r}")
    mean = _grey_mean(images)
    if not np.all(np.isfinite(mean)):
        raise ValueError("images contain NaN or infinity")
    h, w = mean.shape
    if smooth > max(h, w):
        raise ValueError(
            f"smooth={smooth!r} exceeds the image size ({h} x {w}): a Gaussian that "
            "wide flattens the radial profile; use a few pixels"
        )
    if center is not None:
        cx, cy = _check_geometry(center, 0.0, 1.0)[:2]
        if not (0 <= cx <= w - 1 and 0 <= cy <= h - 1):
            raise ValueError(
                f"center={center!r} lies outside the {h} x {w} image "
                "(cx is a column, cy a row)"
            )
    if center is None:
        lo, hi = mean.min(), mean.max()
        if hi <= lo:
            raise ValueError("the images are constant: no ring to find")
        scaled = np.round(255 * (mean - lo) / (hi - lo)).astype(np.uint8)
        _, binary = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            raise ValueError("no bright ring found in the images")
        largest = max(contours, key=cv2.contourArea)
        (cx, cy), _ = cv2.minEnclosingCircle(largest)
        cx, cy = float(cx), float(cy)
    corners = np.array([[0, 0], [0, h - 1], [w - 1, 0], [w - 1, h - 1]], float)
    max_radius = float(np.max(np.hypot(corners[:, 0] - cx, corners[:, 1] - cy)))
    prof, count = _radial_profile(mean, cx, cy, max_radius)
    # ignore radii seen by too few pixels (the corners)
    keep = count >= 0.25 * count.max()
    last = int(np.nonzero(keep)[0].max())
    prof = prof[: last + 1]
    prof = np.where(np.isnan(prof), np.nanmean(prof), prof)
    if smooth > 0:
        half = int(3 * smooth) + 1
        kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / smooth) ** 2)
        kernel /= kernel.sum()
        padded = np.pad(prof, half, mode="edge")
        prof = np.convolve(padded, kernel, mode="same")[half:-half]
    grad = np.gradient(prof)
    outer = int(np.argmin(grad))
    if outer < 2:
        raise ValueError("could not find the ring's outer edge")
    inner = int(np.argmax(grad[: max(outer - 1, 1)]))
    return (cx, cy), float(inner), float(outer)


def read_ocam_calib(path):
    r"""Read an OCamCalib ``calib_results.txt`` (Scaramuzza's toolbox).

    The file holds, after ``#`` comment lines, one line per item: the direct
    polynomial (its length first, then the coefficients in ascending order),
    the inverse polynomial (likewise), the centre as ``row column``, the
    affine parameters ``c d e``, the image size ``height width`` and, in some
    files, the radii of the region of interest and a crop.

    Parameters
    ----------
    path : str or path-like
        The ``calib_results.txt`` file.

    Returns
    -------
    calib : dict
        ``pol`` (ndarray, the direct polynomial, ascending), ``invpol``
        (ndarray), ``center`` as ``(cx, cy)`` in the *calibrated* image (column,
        row: the file's order swapped), ``affine`` ``(c, d, e)``,
        ``image_shape`` ``(height, width)``, and, when present, ``roi_radii``
        ``(max, min)`` and ``crop`` ``(left, right)``.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from sklearn_predmodels.feature_extraction import read_ocam_calib
    >>> text = "#pol\n3 -100 0 0.002\n#invpol\n2 80 10\n#center\n240 320\n"
    >>> text += "#affine\n1 0 0\n#size\n480 640\n"
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = Path(folder) / "calib_results.txt"
    ...     _ = path.write_text(text)
    ...     calib = read_ocam_calib(path)
    >>> calib["center"], calib["image_shape"], calib["pol"].tolist()
    ((320.0, 240.0), (480, 640), [-100.0, 0.0, 0.002])
    """
    with open(path) as fh:
        lines = [ln.strip() for ln in fh if ln.strip()]
    values = [ln for ln in lines if not ln.startswith("#")]
    nums = [np.array(v.split(), dtype=float) for v in values]
    out = {
        "pol": nums[0][1 : 1 + int(nums[0][0])],
        "invpol": nums[1][1 : 1 + int(nums[1][0])],
        "center": (float(nums[2][1]), float(nums[2][0])),
        "affine": tuple(float(v) for v in nums[3]),
        "image_shape": (int(nums[4][0]), int(nums[4][1])),
    }
    if len(nums) > 5:
        out["roi_radii"] = (float(nums[5][0]), float(nums[5][1]))
    if len(nums) > 6:
        out["crop"] = (int(nums[6][0]), int(nums[6][1]))
    return out
