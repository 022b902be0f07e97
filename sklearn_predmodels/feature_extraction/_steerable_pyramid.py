"""Frequency-domain steerable pyramid (Simoncelli & Freeman 1995; dissertation 2.1).

The real-valued pyramid of Portilla & Simoncelli (the construction behind
``pyrtools.pyramids.SteerablePyramidFreq``), written on batches with numpy's
orthonormal FFT so that the analysis operator is a tight frame: the sum of the
squared coefficients equals the image's energy and the adjoint
(:func:`reconstruct_steerable_pyramid`) inverts it exactly.

With ``r`` the radial frequency (Nyquist = 1) and ``theta`` its angle:

* high-pass residual ``H0(r) = cos(pi/2 * log2(r / 2))`` clipped to [0, 1] at
  ``r = 1/2 .. 1``, low-pass ``L0 = sqrt(1 - H0^2)``;
* at every scale the band mask ``H(r) = cos(pi/2 * log2(r))`` (``r`` relative to
  the scale) and the low-pass ``L = sqrt(1 - H^2)``, then the low-pass image is
  subsampled by two by cropping its spectrum;
* ``K`` orientations ``A_k(theta) = sqrt(c) cos(theta - pi k / K)^(K - 1)``
  times ``(-i)^(K-1)`` so the bands are real, with
  ``c = 2^(2(K-1)) ((K-1)!)^2 / (K (2(K-1))!)`` which makes
  ``sum_k |A_k|^2 = 1``.
"""

import math
import threading
from collections import OrderedDict
from numbers import Integral

import numpy as np
import scipy.fft as sfft

from ..utils._memory import check_memory

# the transforms sum every pixel: values above this over the pixel count overflow
_MAX_SUM = 1e300


def _check_image(image, name="image"):
    try:
        arr = np.asarray(image)
    except ValueError:
        raise ValueError(
            f"{name} must be a rectangular array of numbers; got a ragged sequence "
            "(rows of different lengths)"
        ) from None
    if arr.dtype == bool:
        arr = arr.astype(np.float64)
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number):
        raise TypeError(f"{name} must be numeric, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise TypeError(f"{name} must be real")
    if arr.ndim < 2:
        raise ValueError(f"{name} must be at least 2-D (H, W), got shape {arr.shape}")
    if min(arr.shape[-2:]) < 2:
        raise ValueError(f"{name} must be at least 2 x 2 pixels, got {arr.shape[-2:]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinity")
    peak = float(np.max(np.abs(arr))) if arr.size else 0.0
    n_pixels = float(arr.shape[-2]) * float(arr.shape[-1])
    if peak * n_pixels > _MAX_SUM:
        raise ValueError(
            f"{name} holds values up to {peak:.3g}: its Fourier transform sums "
            f"{n_pixels:.3g} pixels and overflows double precision; rescale it"
        )
    return arr.astype(np.float64, copy=False)


def max_pyramid_height(shape):
    """Number of scales an image of ``shape`` supports (each level halves it).

    ``floor(log2(min(shape))) - 2`` as in pyrtools, and 0 (not negative) for
    images under 8 pixels a side.
    """
    return max(int(math.floor(math.log2(min(shape)))) - 2, 0)


def lowpass_shape(shape, height):
    """Shape of the low-pass residual after ``height`` halvings."""
    h, w = shape
    for _ in range(height):
        h, w = math.ceil((h - 0.5) / 2), math.ceil((w - 0.5) / 2)
    return (h, w)


def _polar_grid(shape):
    """``log2`` radius and angle of the fftshifted frequency grid (pyrtools' layout)."""
    h, w = shape
    ctr_h, ctr_w = math.ceil((h + 0.5) / 2), math.ceil((w + 0.5) / 2)
    yr = (np.arange(1, h + 1) - ctr_h) / (h / 2.0)
    xr = (np.arange(1, w + 1) - ctr_w) / (w / 2.0)
    xramp, yramp = np.meshgrid(xr, yr)
    angle = np.arctan2(yramp, xramp)
    rad = np.sqrt(xramp**2 + yramp**2)
    # the DC belongs to the low-pass residual only (pyrtools copies a neighbour's
    # radius, which leaks the DC into the bands of images smaller than ~8 px)
    rad[ctr_h - 1, ctr_w - 1] = 2.0**-64
    return np.log2(rad), angle


def _high(log_rad, shift):
    """Raised-cosine high-pass ``cos(pi/2 * (log2 r - shift))``, 0 below, 1 above."""
    t = np.clip(log_rad - shift + 1.0, 0.0, 1.0)
    return np.sin(0.5 * np.pi * t)


def _half(mask):
    """fftshifted full-plane mask -> unshifted half plane (``rfft2`` layout)."""
    w = mask.shape[-1]
    return np.ascontiguousarray(
        np.fft.ifftshift(mask, axes=(-2, -1))[..., : w // 2 + 1]
    )


def _plan_bytes(shape, n_orientations):
    """Peak bytes of building one :func:`_plan`: the largest scale's complex
    filters (full plane) beside their half-plane copies, and a few real grids."""
    pixels = float(np.prod([float(v) for v in shape[-2:]]))
    return pixels * (24.0 * float(n_orientations) + 48.0)


_PLANS = OrderedDict()  # (shape, height, n_orientations) -> plan, least recent first
_MAX_PLANS = 32
_PLANS_LOCK = threading.Lock()


def _plan_is_cached(shape, height, n_orientations):
    with _PLANS_LOCK:
        return (tuple(shape), height, n_orientations) in _PLANS


def _plan(shape, height, n_orientations):
    """The cached :func:`_build_plan` of one image shape (the 32 most recent)."""
    key = (tuple(shape), height, n_orientations)
    with _PLANS_LOCK:
        if key in _PLANS:
            _PLANS.move_to_end(key)
            return _PLANS[key]
    plan = _build_plan(*key)
    with _PLANS_LOCK:
        _PLANS[key] = plan
        while len(_PLANS) > _MAX_PLANS:
            _PLANS.popitem(last=False)
    return plan


def _build_plan(shape, height, n_orientations):
    """Masks and crop indices for one image shape.

    Built on the fftshifted full plane exactly as pyrtools does, then stored
    in the unshifted half plane of ``rfft2``: the filters are Hermitian, so
    the bands are ``irfft2`` of half-plane products (half the work).
    """
    log_rad, angle = _polar_grid(shape)
    hi0 = _high(log_rad, 0.0)
    lo0 = np.sqrt(1.0 - hi0**2)
    order = n_orientations - 1
    if order <= 80:
        const = (
            2.0 ** (2 * order)
            * math.factorial(order) ** 2
            / (n_orientations * math.factorial(2 * order))
        )
    else:  # the factorials overflow a float: the same constant through lgamma
        const = math.exp(
            2 * order * math.log(2.0)
            + 2.0 * math.lgamma(order + 1)
            - math.log(n_orientations)
            - math.lgamma(2 * order + 1)
        )
    levels = []
    dims = np.array(shape)
    for level in range(height):
        hi = _high(log_rad, -1.0 - level)
        # filled in place: a list then a stack would hold every band twice
        filters = np.empty((n_orientations, *hi.shape), dtype=complex)
        for k in range(n_orientations):
            a = np.cos(angle - np.pi * k / n_orientations) ** order
            filters[k] = np.sqrt(const) * a * hi * (-1j) ** order
        ctr = np.ceil((dims + 0.5) / 2).astype(int)
        lodims = np.ceil((dims - 0.5) / 2).astype(int)
        loctr = np.ceil((lodims + 0.5) / 2).astype(int)
        lostart = ctr - loctr
        loend = lostart + lodims
        crop = (slice(lostart[0], loend[0]), slice(lostart[1], loend[1]))
        log_rad = log_rad[crop]
        angle = angle[crop]
        lo = np.sqrt(np.clip(1.0 - _high(log_rad, -1.0 - level) ** 2, 0.0, 1.0))
        # the crop in the unshifted half plane: the signed frequencies of the
        # smaller grid, read from the larger one
        rows = (np.fft.fftfreq(lodims[0]) * lodims[0]).round().astype(int) % dims[0]
        cols = np.arange(lodims[1] // 2 + 1)
        levels.append(
            (_half(filters), (rows[:, None], cols[None, :]), _half(lo), tuple(dims))
        )
        dims = lodims
    return _half(hi0), _half(lo0), levels


def _fft(x):
    return sfft.rfft2(x, norm="ortho")


def _ifft(x, shape):
    return sfft.irfft2(x, s=shape, norm="ortho")


def steerable_pyramid(image, height=4, n_orientations=6):
    """Decompose images into a real steerable pyramid ([1]_ section 2.1, [2]_).

    Parameters
    ----------
    image : array-like of shape (..., H, W)
        One image or a batch (leading axes are kept), at least 2 x 2.
    height : int, default=4
        Number of scales (``max_pyramid_height(shape)`` at most is sensible;
        larger values keep halving down to 1 x 1, and more than
        ``ceil(log2(max(H, W))) + 1``, where the image is 1 x 1 already, raise
        a ``ValueError``). The bands must fit the memory budget of
        :func:`sklearn_predmodels.utils.memory_budget` (about
        ``16 (4/3 n_orientations + 3)`` bytes per pixel of the batch).
    n_orientations : int, default=6
        Orientations per scale.

    Returns
    -------
    pyramid : dict
        ``"highpass"``: residual of shape (..., H, W); ``"bands"``: a list of
        ``height`` arrays, scale ``s`` of shape
        (..., n_orientations, H_s, W_s) with ``H_s ~ H / 2^s``; ``"lowpass"``:
        the low-pass residual (..., H_height, W_height). All real.

    See Also
    --------
    reconstruct_steerable_pyramid : the inverse (adjoint) transform.

    Notes
    -----
    A tight frame: ``||image||^2`` equals the sum of squares of every
    coefficient, and reconstruction is exact to rounding. The masks follow
    ``pyrtools.pyramids.SteerablePyramidFreq`` (real bands, ``twidth=1``)
    computed analytically rather than from lookup tables, and the FFT is the
    orthonormal one, so the coefficients match pyrtools' up to its table
    interpolation and a per-level factor of 2 (pyrtools' unnormalised FFT).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, section 2.1 ("SP (72)": 4 scales x 6 orientations = 24
       subbands).
    .. [2] E. P. Simoncelli and W. T. Freeman, "The steerable pyramid: a flexible
       architecture for multi-scale derivative computation", ICIP 1995.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.feature_extraction import (
    ...     steerable_pyramid, reconstruct_steerable_pyramid)
    >>> img = np.random.default_rng(0).random((32, 64))
    >>> pyr = steerable_pyramid(img, height=3, n_orientations=4)
    >>> [b.shape for b in pyr["bands"]]
    [(4, 32, 64), (4, 16, 32), (4, 8, 16)]
    >>> bool(np.allclose(reconstruct_steerable_pyramid(pyr), img, atol=1e-12))
    True
    """
    x = _check_image(image)
    for name, value in (("height", height), ("n_orientations", n_orientations)):
        if not isinstance(value, Integral) or isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{name} must be an int, got {value!r}")
    height, n_orientations = int(height), int(n_orientations)
    if height < 0:
        raise ValueError(f"height must be >= 0, got {height}")
    if n_orientations < 1:
        raise ValueError(f"n_orientations must be >= 1, got {n_orientations}")
    shape = x.shape[-2:]
    limit = max_useful_height(shape)
    if height > limit:
        raise ValueError(
            f"height={height} exceeds {limit}, the number of halvings after which "
            f"a {shape[0]} x {shape[1]} image is 1 x 1 (further scales would "
            "repeat it)"
        )
    check_pyramid_memory(
        x.shape, n_orientations, "steerable_pyramid", "n_orientations", height=height
    )
    return _analysis(x, height, n_orientations, with_highpass=True)


def max_useful_height(shape):
    """Halvings until a ``shape`` image is 1 x 1: the largest accepted ``height``."""
    return int(math.ceil(math.log2(max(max(shape), 1)))) + 1


def check_pyramid_memory(shape, n_orientations, what, hint_param, height=None):
    """Refuse (memory guard) a pyramid whose subbands would not fit the budget.

    The bands of all scales hold about ``4/3 n_orientations`` complex copies of
    the batch ``shape`` while they are computed, plus the image's DFT; with
    ``height`` given, building the filters of a shape not yet cached adds
    their peak (:func:`_plan_bytes`).
    """
    pixels = float(np.prod([float(v) for v in shape]))
    n_bytes = 16.0 * pixels * (4.0 / 3.0 * float(n_orientations) + 3.0)
    image_shape = tuple(int(v) for v in shape[-2:])
    if height is not None and not _plan_is_cached(image_shape, height, n_orientations):
        n_bytes += _plan_bytes(image_shape, n_orientations)
    check_memory(
        n_bytes,
        f"{what}: the subbands of {n_orientations} orientation(s) of images of "
        f"shape {tuple(int(v) for v in shape)}",
        f"lower {hint_param} or the image size",
    )


def _analysis(x, height, n_orientations, with_highpass=True):
    shape = tuple(int(s) for s in x.shape[-2:])
    hi0, lo0, levels = _plan(shape, height, n_orientations)
    dft = _fft(x)
    highpass = _ifft(dft * hi0, shape) if with_highpass else None
    lodft = dft * lo0
    bands = []
    for filters, crop, lo, dims in levels:
        banddft = lodft[..., None, :, :] * filters
        bands.append(_ifft(banddft, dims))
        lodft = lodft[(Ellipsis, *crop)] * lo
    lowpass = _ifft(lodft, tuple(lowpass_shape(shape, height)))
    return {"highpass": highpass, "bands": bands, "lowpass": lowpass}


def reconstruct_steerable_pyramid(pyramid):
    """Rebuild the images from :func:`steerable_pyramid` coefficients.

    The adjoint of the analysis operator, which is its inverse because the
    pyramid is a tight frame.

    Parameters
    ----------
    pyramid : dict
        As returned by :func:`steerable_pyramid` (``"highpass"``, ``"bands"``,
        ``"lowpass"``), possibly modified.

    Returns
    -------
    image : ndarray of shape (..., H, W)

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.feature_extraction import (
    ...     steerable_pyramid, reconstruct_steerable_pyramid)
    >>> img = np.random.default_rng(1).random((20, 20))
    >>> rec = reconstruct_steerable_pyramid(steerable_pyramid(img, 2, 3))
    >>> float(np.abs(rec - img).max()) < 1e-12
    True
    """
    try:
        highpass = np.asarray(pyramid["highpass"], dtype=np.float64)
        bands = [np.asarray(b, dtype=np.float64) for b in pyramid["bands"]]
        lowpass = np.asarray(pyramid["lowpass"], dtype=np.float64)
    except (KeyError, TypeError) as exc:
        raise TypeError(
            "pyramid must be a dict with 'highpass', 'bands' and 'lowpass'"
        ) from exc
    except ValueError as exc:
        raise ValueError(
            "pyramid's 'highpass', 'bands' and 'lowpass' must be rectangular arrays "
            f"of numbers: {exc}"
        ) from None
    if not all(np.all(np.isfinite(a)) for a in (highpass, lowpass, *bands)):
        raise ValueError("pyramid contains NaN or infinity")
    if highpass.ndim < 2:
        raise ValueError("pyramid['highpass'] must be at least 2-D")
    shape = tuple(highpass.shape[-2:])
    height = len(bands)
    n_orientations = bands[0].shape[-3] if height else 1
    hi0, lo0, levels = _plan(shape, height, n_orientations)
    for (_, _, _, dims), band in zip(levels, bands):
        if band.shape[-3:] != (n_orientations,) + dims:
            raise ValueError(
                f"band of shape {band.shape} does not fit an image of shape {shape}"
            )
    if lowpass.shape[-2:] != lowpass_shape(shape, height):
        raise ValueError(f"lowpass of shape {lowpass.shape} does not fit {shape}")
    lodft = _fft(lowpass)
    for (filters, crop, lo, _), band in zip(reversed(levels), reversed(bands)):
        lodft = lodft * lo
        up = np.zeros(band.shape[:-3] + filters.shape[-2:], dtype=complex)
        up[(Ellipsis, *crop)] = lodft
        lodft = up + np.sum(_fft(band) * np.conj(filters), axis=-3)
    dft = lodft * lo0 + _fft(highpass) * hi0
    return _ifft(dft, shape)
