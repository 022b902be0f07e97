"""Global appearance features of panoramic images (dissertation sections 2.1 and 3.1)."""

import math
import time
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
from joblib import Parallel, delayed, effective_n_jobs
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import StrOptions
from sklearn.utils.validation import _check_feature_names_in, check_is_fitted

from ..utils._fit import FittedSettingsMixin, fit_context
from ..utils._memory import check_memory
from ..utils._optional import cv2
from ..utils._param_checks import N_JOBS_CONSTRAINT, NumberInterval
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._steerable_pyramid import _analysis, check_pyramid_memory
from ._unwrap import (
    _as_int,
    _check_geometry,
    _check_ring_inside,
    _check_shape2,
    _unwrap_maps,
)

FEATURE_FAMILIES = ("fft", "hist", "sp", "bow")
_THIRDS = ("top", "mid", "bot")
_LUMA = np.array([0.299, 0.587, 0.114])


# --------------------------------------------------------------------------- #
# Pure functions on batches of grey panoramas (n, H, W) float64 in [0, 1]      #
# --------------------------------------------------------------------------- #


def _resize_batch(grey, shape):
    """Resize each image to ``shape`` (area averaging when shrinking)."""
    h, w = shape
    n, gh, gw = grey.shape
    if (gh, gw) == (h, w):
        return grey
    interp = cv2.INTER_AREA if (h <= gh and w <= gw) else cv2.INTER_LINEAR
    out = np.empty((n, h, w), dtype=np.float64)
    for i in range(n):
        out[i] = cv2.resize(grey[i], (w, h), interpolation=interp)
    return out


def _resized_axis_magnitudes(profile, n_other, size, n_fft):
    """``|DFT|`` at ``1..n_fft`` of one axis of the image resized spectrally to ``size``.

    ``profile`` (n_images, L) is the image summed over the other axis (of
    length ``n_other``). Resizing by truncating or zero-padding the 2-D DFT
    (band-limited, periodic interpolation) multiplies each kept coefficient by
    ``size**2 / (L n_other)``, so the feature is ``|P(k)| size**2 / (L n_other)``.
    Coefficients above the original Nyquist frequency
    are zero (upsampling), the original Nyquist bin is split in two halves
    (upsampling an even length), and ``k > size / 2`` mirrors ``size - k`` (the
    DFT of a real image).
    """
    length = profile.shape[1]
    spectrum = np.abs(np.fft.rfft(profile, axis=1))  # k = 0 .. length // 2
    k = np.arange(1, n_fft + 1)
    k = np.where(k <= size // 2, k, size - k)  # |F(k)| = |F(size - k)|
    out = np.zeros((profile.shape[0], n_fft))
    if length >= size:  # downsampling: keep |k| <= size / 2
        out[:] = spectrum[:, k]
    else:  # upsampling: the original's coefficients, nothing above its Nyquist
        kept = k <= length // 2
        out[:, kept] = spectrum[:, k[kept]]
        if length % 2 == 0:
            out[:, k == length // 2] *= 0.5
    return out * (float(size) ** 2 / (length * n_other))


def fft_features(grey, fft_size=128, n_fft=64):
    """FFT magnitudes ``|F(1,0)|..|F(n_fft,0)|, |F(0,1)|..|F(0,n_fft)|`` (dissertation 2.1).

    Each image is resized to ``fft_size x fft_size`` and the magnitudes of the
    axis components of its (unnormalised) 2-D DFT are read off, as in the
    dissertation. The resize is spectral (band-limited, periodic:
    the 2-D DFT truncated or zero-padded), so the axis components are the 1-D
    DFTs of the full-resolution row sums (``F(rho, 0)``) and column sums
    (``F(0, l)``), rescaled: no image is resampled and no 2-D transform is
    needed. A circular shift of the columns by any number of pixels (a yaw
    rotation) multiplies each ``F(0, l)`` by a phase and leaves ``F(rho, 0)``
    unchanged, so every feature is exactly invariant to yaw. On a
    ``fft_size x fft_size`` image the features are exactly
    ``|numpy.fft.fft2(image)|`` on the axes.
    """
    n_images, height, width = grey.shape
    rows = _resized_axis_magnitudes(grey.sum(axis=2), width, fft_size, n_fft)
    cols = _resized_axis_magnitudes(grey.sum(axis=1), height, fft_size, n_fft)
    return np.hstack([rows, cols])


def hist_features(grey, n_bins=156):
    """Normalised grey-level histogram over ``[0, 1]`` in ``n_bins`` equal bins.

    Values outside ``[0, 1]`` fall in the end bins. Each row sums to 1.
    """
    n = grey.shape[0]
    out = np.empty((n, n_bins))
    buf = np.empty(grey.shape[1:], np.float64)
    for i in range(n):  # one image at a time stays in cache
        with np.errstate(over="ignore"):  # beyond the top bin either way
            np.multiply(grey[i], n_bins, out=buf)
        np.clip(buf, 0, n_bins - 1, out=buf)
        out[i] = np.bincount(buf.astype(np.intp).ravel(), minlength=n_bins)
    return out / float(buf.size)


def sp_features(grey, sp_shape=(64, 256), n_scales=4, n_orientations=6, chunk=2):
    """Steerable-pyramid features: mean |response| over row thirds (dissertation 2.1).

    Each image is resized to ``sp_shape`` and decomposed by
    :func:`steerable_pyramid` into ``n_scales x n_orientations`` subbands;
    each subband gives the mean absolute response over its top, middle and
    bottom thirds (``np.array_split`` of its rows), ordered scale, orientation,
    third.
    """
    small = _resize_batch(grey, sp_shape)
    n = small.shape[0]
    out = np.empty((n, n_scales, n_orientations, 3))
    for start in range(0, n, chunk):
        part = small[start : start + chunk]
        pyr = _analysis(part, n_scales, n_orientations, with_highpass=False)
        for s, band in enumerate(pyr["bands"]):
            mag = np.abs(band).mean(axis=-1)  # (m, K, rows)
            for t, block in enumerate(np.array_split(mag, 3, axis=-1)):
                out[start : start + chunk, s, :, t] = block.mean(axis=-1)
    return out.reshape(n, -1)


def _make_detector(descriptor):
    if descriptor == "orb":
        return cv2.ORB_create(nfeatures=500, edgeThreshold=15, patchSize=15)
    return cv2.SIFT_create(nfeatures=500)


def _descriptors(grey, descriptor):
    """Local descriptors per image, as float arrays (ORB bits unpacked to 0/1)."""
    detector = _make_detector(descriptor)
    result = []
    for image in grey:
        img8 = np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)
        _, desc = detector.detectAndCompute(img8, None)
        if desc is None:
            dim = 256 if descriptor == "orb" else 128
            result.append(np.zeros((0, dim)))
        elif descriptor == "orb":
            result.append(np.unpackbits(desc, axis=1).astype(np.float64))
        else:
            result.append(desc.astype(np.float64))
    return result


def bow_features(grey, codebook, descriptor="orb"):
    """Normalised histogram of visual words (nearest codeword per descriptor).

    An image without any descriptor gets an all-zero row.
    """
    k = codebook.shape[0]
    c2 = np.sum(codebook**2, axis=1)
    out = np.zeros((grey.shape[0], k))
    for i, desc in enumerate(_descriptors(grey, descriptor)):
        if desc.shape[0] == 0:
            continue
        d2 = c2[None, :] - 2.0 * desc @ codebook.T
        words = np.argmin(d2, axis=1)
        out[i] = np.bincount(words, minlength=k) / desc.shape[0]
    return out


# --------------------------------------------------------------------------- #
# The estimator                                                                #
# --------------------------------------------------------------------------- #


def _validate_features(features):
    if isinstance(features, str):
        features = (features,)
    features = tuple(features)
    if not features:
        raise ValueError("features must name at least one feature family")
    bad = [f for f in features if f not in FEATURE_FAMILIES]
    if bad:
        raise ValueError(
            f"unknown feature families {bad}; choose from {list(FEATURE_FAMILIES)}"
        )
    if len(set(features)) != len(features):
        raise ValueError(f"features has duplicates: {features}")
    return features


def _input_shape(X):
    """Shape of ``X`` before validation; a clear error for ragged image lists."""
    if isinstance(X, (list, tuple)) and len(X) > 1:
        try:
            shapes = sorted({np.shape(x) for x in X})
        except ValueError:  # an element is itself ragged
            shapes = None
        if shapes is None or len(shapes) > 1:
            raise ValueError(
                "the images must all have the same shape"
                + (f"; got shapes {shapes}" if shapes else "")
                + ": resize them to one size first (e.g. with cv2.resize)"
            )
        return (len(X),) + tuple(shapes[0])
    return np.shape(X) if hasattr(X, "shape") else None


@dataclass(frozen=True)
class _Settings:
    """What ``fit`` decided: the validated parameters that shape the features."""

    features: tuple
    geometry: tuple | None  # (cx, cy, inner, outer) or None: no unwrapping
    panorama_shape: tuple | None  # (rows, columns) of the unwrapped panorama
    fft_size: int
    n_fft: int
    n_bins: int
    sp_scales: int
    sp_orientations: int
    sp_shape: tuple
    descriptor: str
    n_words: int

    def n_out(self):
        """Number of output features (no list built)."""
        sizes = {
            "fft": 2 * self.n_fft,
            "hist": self.n_bins,
            "sp": self.sp_scales * self.sp_orientations * 3,
            "bow": self.n_words,
        }
        return sum(float(sizes[f]) for f in self.features)

    def names(self):
        names = []
        for family in self.features:
            if family == "fft":
                names += [f"fft_row_{k}" for k in range(1, self.n_fft + 1)]
                names += [f"fft_col_{k}" for k in range(1, self.n_fft + 1)]
            elif family == "hist":
                names += [f"hist_{k}" for k in range(1, self.n_bins + 1)]
            elif family == "sp":
                names += [
                    f"sp_s{s}_o{o}_{t}"
                    for s in range(1, self.sp_scales + 1)
                    for o in range(1, self.sp_orientations + 1)
                    for t in _THIRDS
                ]
            else:
                names += [f"bow_{k}" for k in range(1, self.n_words + 1)]
        return names


class PanoramaFeatures(
    FittedSettingsMixin, DocLinkMixin, TransformerMixin, BaseEstimator
):
    """Unwrap omnidirectional images and extract global appearance features.

    The image front end of chapters 2 and 3 of [1]_: an optional inverse
    polar unwrapping of the donut image ([1]_ Fig. 2.1 (a) -> (b)), grey
    scale, then any subset of four feature families, concatenated in the
    order given by ``features``:

    * ``"fft"`` ([1]_ section 2.1, "FFT (128)"): the grey panorama resized to
      ``fft_size x fft_size``; magnitudes of the first ``n_fft`` DFT
      components on each axis ``|F(1,0)|..|F(n_fft,0)|, |F(0,1)|..|F(0,n_fft)|``
      (``2 n_fft`` features, invariant to yaw);
    * ``"hist"`` ("Histogram (156)"): the normalised grey-level histogram in
      ``n_bins`` bins;
    * ``"sp"`` ("SP (72)"): a steerable pyramid of ``sp_scales x
      sp_orientations`` subbands, each summarised by its mean absolute
      response over the top, middle and bottom thirds;
    * ``"bow"`` ([1]_ Table 2.3): a bag of visual words: ORB or SIFT
      descriptors, a k-means codebook of ``n_words`` learned in ``fit``, the
      normalised word histogram of each image.

    Parameters
    ----------
    features : tuple of {"fft", "hist", "sp", "bow"}, default=("fft", "hist", "sp")
        Feature families, in output order.
    image_shape : tuple of int or None, default=None
        ``(H, W)`` or ``(H, W, C)`` to reshape 2-D input rows into images.
        None with 2-D input takes each row as a ``1 x n_features`` image.
        Ignored for 3-D ``(n, H, W)`` and 4-D ``(n, H, W, C)`` input.
    center : (float, float) or None, default=None
        Mirror centre ``(cx, cy)`` in pixels. None: the images are panoramas
        already; otherwise they are unwrapped with
        :func:`~sklearn_predmodels.feature_extraction.unwrap_panorama`.
    inner_radius, outer_radius : float or None, default=None
        Ring radii in pixels, required with ``center``.
    panorama_shape : (int, int), default=(128, 512)
        Size of the unwrapped panorama (used only with ``center``; checked
        always).
    fft_size : int, default=128
        Side of the square image the FFT is taken of.
    n_fft : int, default=64
        FFT components per axis; must be below ``fft_size``.
    n_bins : int, default=156
        Histogram bins.
    sp_scales : int, default=4
        Steerable-pyramid scales.
    sp_orientations : int, default=6
        Steerable-pyramid orientations.
    sp_shape : (int, int), default=(64, 256)
        Size the grey panorama is resized to before the pyramid; every scale
        must keep at least 3 rows.
    descriptor : {"orb", "sift"}, default="orb"
        Local descriptor of the ``"bow"`` family (SURF, which [1]_ used,
        is patented and not in OpenCV's free build).
    n_words : int, default=50
        Size of the visual-word codebook.
    n_jobs : int or None, default=None
        Parallel jobs over chunks of ``batch_size`` images, through
        ``joblib.Parallel(prefer="threads")``, so the active joblib backend
        receives them; None is serial unless a ``joblib.parallel_backend``
        context sets the number of workers; negative values count as in
        joblib (-1: all CPUs); 0 is refused.
    batch_size : int, default=256
        Images per chunk: bounds the memory of a transform.
    random_state : int, RandomState instance or None, default=None
        Seeds the k-means codebook of ``"bow"`` (the only randomness).
    verbose : int, default=0
        ``1``: one line per call with the images, chunks and time; ``2``: one line
        per chunk, through the ``"sklearn_predmodels"`` logger (printed when logging
        is not configured).

    Attributes
    ----------
    n_features_in_ : int
        ``X.shape[1]`` seen in ``fit`` (the image height for 3-D and 4-D input).
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Column names of a DataFrame ``X`` (2-D input only).
    image_shape_ : tuple of int
        Shape of one input image.
    codebook_ : ndarray of shape (n_words, descriptor_dim)
        Visual words (only with ``"bow"``).
    n_features_out_ : int
        Number of output features.

    See Also
    --------
    sklearn_predmodels.feature_extraction.unwrap_panorama : the unwrapping.
    sklearn_predmodels.feature_extraction.steerable_pyramid : the pyramid.
    sklearn_predmodels.datasets.make_panoramic_world : simulated donut images.

    Notes
    -----
    Input scale: integer images are taken on the 0-255 scale, float images on
    ``[0, 1]``; colour is converted to grey by ``0.299 R + 0.587 G + 0.114 B``
    (RGB order). The FFT magnitudes are the raw ``|F|`` of [1]_ on the
    ``fft_size x fft_size`` image (unnormalised DFT, as ``numpy.fft.fft2``).
    The resize is spectral, so each axis is computed from the 1-D transform of
    the full-resolution row (column) sums, and a yaw rotation by any number of
    columns leaves the features unchanged.

    ``fit`` fixes every parameter that shapes the features (the families,
    the unwrapping geometry and the sizes): ``set_params`` on a fitted model
    changes ``transform`` only after the next ``fit``. ``n_jobs``,
    ``batch_size`` and ``verbose`` change how, not what, is computed, and are
    read by each call.

    Limits: images must be at least 1 x 1 (a height or width of 0 raises a
    ``ValueError`` naming the shape); a ``center`` and radii whose ring misses
    the images altogether raise a ``ValueError`` naming them and the image
    shape (every panorama would be 0); ``sp_scales`` can be at most
    ``1 + floor(log2(sp_shape[0] / 3))``. The memory guard
    (:func:`sklearn_predmodels.utils.memory_budget`, 4 GiB by default) refuses
    settings whose allocations exceed the budget before anything is computed:
    the output names (about 100 bytes per feature), the ``(n, n_features_out_)``
    result, the pyramid of two ``sp_shape`` images (about
    ``16 (4/3 sp_orientations + 3)`` bytes per pixel) and the unwrapping maps of
    ``panorama_shape``.

    The ``"sp"`` and ``"fft"`` families resize the panorama to a fixed size,
    so any image (even a ``1 x d`` row) gives the same number of features.
    Feature names (1-based counts): ``fft_row_1`` .. ``fft_row_{n_fft}``
    (``|F(rho, 0)|``), ``fft_col_1`` .. (``|F(0, l)|``), ``hist_1`` ..
    ``hist_{n_bins}``, ``sp_s{scale}_o{orientation}_{top|mid|bot}``,
    ``bow_1`` .. ``bow_{n_words}``.

    *Sample weights.* ``fit`` takes no ``sample_weight``: the features of an
    image do not depend on the other images; only the ``"bow"`` codebook is
    learned, by k-means on the descriptors pooled over the images, where image
    weights could weight each image's descriptors (``KMeans`` accepts
    ``sample_weight``); not implemented.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation: section 2.1 (FFT, histogram, steerable pyramid and SURF
       features; the FFT equation) and section 3.1 (unwrapping, concatenated
       feature types).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.feature_extraction import PanoramaFeatures
    >>> rng = np.random.default_rng(0)
    >>> panoramas = rng.random((5, 64, 256))
    >>> pf = PanoramaFeatures().fit(panoramas)
    >>> pf.transform(panoramas).shape
    (5, 356)
    >>> pf.get_feature_names_out()[[0, 128, 284]].tolist()
    ['fft_row_1', 'hist_1', 'sp_s1_o1_top']
    """

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {"_settings_": lambda self: self._check_settings()}

    _parameter_constraints: dict = {
        "features": [tuple, list, str],
        "image_shape": [None, tuple, list],
        "center": [None, tuple, list, np.ndarray],
        "inner_radius": [None, NumberInterval(Real, 0, None, closed="left")],
        "outer_radius": [None, NumberInterval(Real, 0, None, closed="neither")],
        "panorama_shape": [tuple, list],
        "fft_size": [NumberInterval(Integral, 2, None, closed="left")],
        "n_fft": [NumberInterval(Integral, 1, None, closed="left")],
        "n_bins": [NumberInterval(Integral, 1, None, closed="left")],
        "sp_scales": [NumberInterval(Integral, 1, None, closed="left")],
        "sp_orientations": [NumberInterval(Integral, 1, None, closed="left")],
        "sp_shape": [tuple, list],
        "descriptor": [StrOptions({"orb", "sift"})],
        "n_words": [NumberInterval(Integral, 1, None, closed="left")],
        "n_jobs": N_JOBS_CONSTRAINT,
        "batch_size": [NumberInterval(Integral, 1, None, closed="left")],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        features=("fft", "hist", "sp"),
        *,
        image_shape=None,
        center=None,
        inner_radius=None,
        outer_radius=None,
        panorama_shape=(128, 512),
        fft_size=128,
        n_fft=64,
        n_bins=156,
        sp_scales=4,
        sp_orientations=6,
        sp_shape=(64, 256),
        descriptor="orb",
        n_words=50,
        n_jobs=None,
        batch_size=256,
        random_state=None,
        verbose=0,
    ):
        self.features = features
        self.image_shape = image_shape
        self.center = center
        self.inner_radius = inner_radius
        self.outer_radius = outer_radius
        self.panorama_shape = panorama_shape
        self.fft_size = fft_size
        self.n_fft = n_fft
        self.n_bins = n_bins
        self.sp_scales = sp_scales
        self.sp_orientations = sp_orientations
        self.sp_shape = sp_shape
        self.descriptor = descriptor
        self.n_words = n_words
        self.n_jobs = n_jobs
        self.batch_size = batch_size
        self.verbose = verbose
        self.random_state = random_state

    # -- validation ---------------------------------------------------------- #

    def _check_settings(self):
        """The validated parameters, as the record ``fit`` keeps for ``transform``."""
        features = _validate_features(self.features)
        if self.n_fft >= self.fft_size:
            raise ValueError(
                f"n_fft={self.n_fft} must be smaller than fft_size={self.fft_size}"
            )
        sp_h, sp_w = _check_shape2(self.sp_shape, "sp_shape")
        if "sp" in features:
            # compare in logarithms first: 2 ** (sp_scales - 1) of a huge
            # sp_scales would be an endless big-integer computation
            if self.sp_scales - 1 > math.log2(max(sp_h / 3.0, sp_w, 1.0)):
                raise ValueError(
                    f"sp_scales={self.sp_scales} is too large for "
                    f"sp_shape={tuple(self.sp_shape)}: every scale halves the "
                    "image and needs at least 3 rows, so at most "
                    f"{1 + int(math.floor(math.log2(max(sp_h / 3.0, 1.0))))} "
                    "scales fit"
                )
            min_side = 3 * 2 ** (self.sp_scales - 1)
            if sp_h < min_side or sp_w < 2 ** (self.sp_scales - 1):
                raise ValueError(
                    f"sp_shape={tuple(self.sp_shape)} is too small for "
                    f"sp_scales={self.sp_scales}: need at least {min_side} rows "
                    f"(so every scale has 3 rows) and {2 ** (self.sp_scales - 1)} "
                    "columns"
                )
        geometry = None
        panorama_shape = _check_shape2(self.panorama_shape, "panorama_shape")
        if self.image_shape is not None:
            self._check_image_shape_param()
        if self.center is not None:
            if self.inner_radius is None or self.outer_radius is None:
                raise ValueError("center needs both inner_radius and outer_radius")
            geometry = _check_geometry(
                self.center, self.inner_radius, self.outer_radius
            )
        elif self.inner_radius is not None or self.outer_radius is not None:
            raise ValueError("inner_radius/outer_radius need center")
        settings = _Settings(
            features=features,
            geometry=geometry,
            panorama_shape=panorama_shape,
            fft_size=int(self.fft_size),
            n_fft=int(self.n_fft),
            n_bins=int(self.n_bins),
            sp_scales=int(self.sp_scales),
            sp_orientations=int(self.sp_orientations),
            sp_shape=(sp_h, sp_w),
            descriptor=self.descriptor,
            n_words=int(self.n_words),
        )
        self._check_sizes(settings)
        return settings

    def _check_sizes(self, settings, n_images=None):
        """Memory guard on what the settings (and ``n_images``) would allocate."""
        n_out = settings.n_out()
        check_memory(
            100.0 * n_out,
            f"the {n_out:.3g} feature names (n_fft={settings.n_fft}, "
            f"n_bins={settings.n_bins}, sp_scales x sp_orientations="
            f"{settings.sp_scales} x {settings.sp_orientations}, "
            f"n_words={settings.n_words})",
            "lower the parameter that sets the number of features",
        )
        if n_images is not None:
            check_memory(
                2.0 * 8.0 * n_out * n_images,
                f"the ({n_images}, {n_out:.3g}) feature matrix",
                "transform fewer images at a time or choose fewer features",
            )
        if "sp" in settings.features:
            check_pyramid_memory(
                (2, *settings.sp_shape),
                settings.sp_orientations,
                "PanoramaFeatures",
                "sp_orientations",
            )
        if settings.geometry is not None:
            ph, pw = (float(v) for v in settings.panorama_shape)
            check_memory(
                8.0 * ph * pw * (2 + min(self.batch_size, 4)),
                f"the unwrapping maps and panoramas of panorama_shape="
                f"{tuple(settings.panorama_shape)}",
                "lower panorama_shape",
            )

    @staticmethod
    def _images(X, shape):
        """Reshape validated ``X`` into images ``(n, H, W[, C])``."""
        if X.ndim == 2:
            if shape is None:
                return X[:, None, :]
            if math.prod(shape) != X.shape[1]:
                raise ValueError(
                    f"X has {X.shape[1]} columns but fit saw images of shape "
                    f"{tuple(shape)} ({math.prod(shape)} pixels)"
                )
            return X.reshape((X.shape[0],) + tuple(shape))
        return X

    @staticmethod
    def _check_image_dims(X):
        if X.ndim > 2 and min(X.shape[1:3]) == 0:
            raise ValueError(
                f"images must be at least 1 x 1 pixels; X has shape {X.shape} "
                "(height or width 0)"
            )
        if X.ndim > 4 or (X.ndim == 4 and X.shape[-1] not in (1, 3, 4)):
            raise ValueError(
                "images must be (n, H, W) or (n, H, W, C) with C = 1, 3 or 4 "
                f"channels; got shape {X.shape}"
            )

    def _check_image_shape_param(self):
        """``image_shape`` as a tuple of ints, or an error naming it."""
        try:
            shape = tuple(_as_int(s) for s in self.image_shape)
        except TypeError:  # an entry is itself a sequence
            shape = (None,)
        if None in shape:
            raise TypeError(f"image_shape must hold ints, got {self.image_shape!r}")
        if len(shape) not in (2, 3) or min(shape) < 1:
            raise ValueError(f"image_shape must be (H, W) or (H, W, C), got {shape}")
        if len(shape) == 3 and shape[-1] not in (1, 3, 4):
            raise ValueError(f"image_shape channels must be 1, 3 or 4, got {shape}")
        return shape

    def _image_shape(self, X):
        """Shape of one image of validated ``X`` by the ``image_shape`` parameter."""
        self._check_image_dims(X)
        if X.ndim > 2:
            return tuple(X.shape[1:])
        if self.image_shape is None:
            return None
        shape = self._check_image_shape_param()
        if math.prod(shape) != X.shape[1]:
            raise ValueError(
                f"image_shape {shape} has {math.prod(shape)} pixels but X has "
                f"{X.shape[1]} features"
            )
        return shape

    # -- computation --------------------------------------------------------- #

    @staticmethod
    def _grey_panoramas(images, settings, scale):
        """Grey float64 panoramas in [0, 1] of one chunk."""
        n = images.shape[0]
        if settings.geometry is None:
            grey = images.astype(np.float64)
            if grey.ndim == 4:
                c = min(grey.shape[-1], 3)
                grey = grey[..., :c] @ (_LUMA[:c] / _LUMA[:c].sum())
            return grey * scale
        ph, pw = settings.panorama_shape
        map_x, map_y = _unwrap_maps(*settings.geometry, ph, pw)
        out = np.empty((n, ph, pw), dtype=np.float64)
        native = images.dtype == np.uint8 and images.ndim == 3
        for i in range(n):
            # uint8 grey donuts are remapped as they are (like unwrap_panorama)
            img = images[i] if native else images[i].astype(np.float32)
            if img.ndim == 3:
                c = min(img.shape[-1], 3)
                img = img[..., :c] @ (_LUMA[:c] / _LUMA[:c].sum()).astype(np.float32)
            out[i] = cv2.remap(
                np.ascontiguousarray(img),
                map_x,
                map_y,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
            )
        return out * scale

    def _chunk_features(self, images, settings, scale):
        # a few images at a time keep the temporaries in cache
        return np.vstack(
            [
                self._mini_batch_features(images[s : s + 4], settings, scale)
                for s in range(0, images.shape[0], 4)
            ]
        )

    def _mini_batch_features(self, images, settings, scale):
        grey = self._grey_panoramas(images, settings, scale)
        parts = []
        for family in settings.features:
            if family == "fft":
                parts.append(fft_features(grey, settings.fft_size, settings.n_fft))
            elif family == "hist":
                parts.append(hist_features(grey, settings.n_bins))
            elif family == "sp":
                parts.append(
                    sp_features(
                        grey,
                        settings.sp_shape,
                        settings.sp_scales,
                        settings.sp_orientations,
                    )
                )
            else:
                parts.append(bow_features(grey, self.codebook_, settings.descriptor))
        return np.hstack(parts)

    def _run(self, images, settings, scale, func, families):
        n = images.shape[0]
        starts = range(0, n, self.batch_size)
        chunks = [images[s : s + self.batch_size] for s in starts]
        report = VerboseReporter(type(self).__name__, self.verbose)
        start = time.perf_counter()

        def run_chunk(k, chunk):
            out = func(chunk, settings, scale)
            report(f"chunk {k + 1}/{len(chunks)}: {len(chunk)} images", level=2)
            return out

        if len(chunks) == 1 or effective_n_jobs(self.n_jobs) == 1:
            out = [run_chunk(k, c) for k, c in enumerate(chunks)]
        else:
            out = Parallel(n_jobs=self.n_jobs, prefer="threads")(
                delayed(run_chunk)(k, c) for k, c in enumerate(chunks)
            )
        report(
            f"{n} images in {len(chunks)} chunks ({', '.join(families)}): "
            f"{time.perf_counter() - start:.2f} s"
        )
        return out

    @staticmethod
    def _check_magnitude(images, settings):
        """Refuse float images whose FFT or pyramid sums would overflow.

        Float images are read on ``[0, 1]``; the ``"fft"`` and ``"sp"``
        features sum a whole image (or its resized copy), so values above
        about ``1e308`` divided by the number of pixels summed overflow.
        """
        if not np.issubdtype(images.dtype, np.floating) or not (
            {"fft", "sp"} & set(settings.features)
        ):
            return
        peak = float(np.max(np.abs(images))) if images.size else 0.0
        shape = settings.panorama_shape if settings.geometry else images.shape[1:3]
        summed = max(
            float(shape[0]) * float(shape[1]),
            float(settings.fft_size) ** 2,
            float(settings.sp_shape[0]) * float(settings.sp_shape[1]),
        )
        if peak * summed > 1e300:
            raise ValueError(
                f"X holds pixel values up to {peak:.3g}: float images are read on "
                "the [0, 1] scale (integers on 0-255), and the FFT and pyramid "
                f"features sum {summed:.3g} of them, which overflows double "
                "precision; rescale X to [0, 1]."
            )

    @staticmethod
    def _scale(X):
        return 1.0 / 255.0 if np.issubdtype(X.dtype, np.integer) else 1.0

    @staticmethod
    def _output_dtype(X):
        """float32 for float32 (or float16) and 8-bit images, else float64.

        As scikit-learn's transformers preserve float32; 8-bit images carry
        under 8 significant bits, which float32 features hold with room to
        spare. The features are computed in float64 and cast at the end.
        """
        small = (np.float16, np.float32, np.uint8, np.int8, np.bool_)
        return np.float32 if X.dtype.type in small else np.float64

    # -- public API ---------------------------------------------------------- #

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Check the input and, with ``"bow"``, learn the visual-word codebook.

        Parameters
        ----------
        X : array-like of shape (n, H, W), (n, H, W, C) or (n, n_features)
            Images (see ``image_shape``).
        y : None
            Ignored.

        Returns
        -------
        self : PanoramaFeatures
        """
        settings = self._check_settings()
        _input_shape(X)
        X = validate_data(self, X, allow_nd=True, dtype="numeric")
        shape = self._image_shape(X)
        images = self._images(X, shape)
        self.image_shape_ = tuple(images.shape[1:])
        if settings.geometry is not None:
            _check_ring_inside(
                settings.geometry, settings.panorama_shape, self.image_shape_
            )
        scale = self._scale(X)
        if "bow" in settings.features:
            rng = check_random_state(self.random_state)
            descs = []
            for grey in self._run(images, settings, scale, self._grey_panoramas, ()):
                descs.extend(_descriptors(grey, settings.descriptor))
            pool = np.vstack(descs)
            if pool.shape[0] < settings.n_words:
                raise ValueError(
                    f"only {pool.shape[0]} local descriptors were found in X, fewer "
                    f"than n_words={settings.n_words}; use larger images or fewer "
                    "words"
                )
            if pool.shape[0] > 10000:
                pool = pool[np.sort(rng.choice(pool.shape[0], 10000, replace=False))]
            from sklearn.cluster import KMeans

            km = KMeans(settings.n_words, n_init=1, random_state=rng)
            km.fit(pool.astype(np.float32))
            self.codebook_ = km.cluster_centers_.astype(np.float64)
        self._settings_ = settings
        self.n_features_out_ = len(settings.names())
        return self

    def transform(self, X):
        """Feature vectors of the images.

        Parameters
        ----------
        X : array-like of shape (n, H, W), (n, H, W, C) or (n, n_features)
            Images of the shape seen in ``fit``.

        Returns
        -------
        features : ndarray of shape (n, `n_features_out_`)
            float32 for float32, float16 and 8-bit (``uint8``, ``int8``, bool)
            images, float64 otherwise (computed in float64 either way).
        """
        check_is_fitted(self)
        settings = self._settings_
        in_shape = _input_shape(X)
        if (
            in_shape is not None
            and len(in_shape) > 2
            and tuple(in_shape[1:]) != tuple(self.image_shape_)
        ):
            raise ValueError(
                f"images of shape {tuple(in_shape[1:])} but fit saw "
                f"{tuple(self.image_shape_)}"
            )
        X = validate_data(self, X, allow_nd=True, dtype="numeric", reset=False)
        self._check_sizes(settings, X.shape[0])
        self._check_image_dims(X)
        images = self._images(X, self.image_shape_)
        if images.shape[1:] != tuple(self.image_shape_):
            raise ValueError(
                f"images of shape {images.shape[1:]} but fit saw {self.image_shape_}"
            )
        self._check_magnitude(images, settings)
        parts = self._run(
            images, settings, self._scale(X), self._chunk_features, settings.features
        )
        return np.vstack(parts).astype(self._output_dtype(X), copy=False)

    def get_feature_names_out(self, input_features=None):
        """Names of the output features (``fft_row_1``, ``hist_17``, ...).

        Parameters
        ----------
        input_features : array-like of str or None, default=None
            Only checked against ``feature_names_in_``.

        Returns
        -------
        feature_names_out : ndarray of str objects
        """
        check_is_fitted(self, "n_features_out_")
        _check_feature_names_in(self, input_features, generate_names=False)
        return np.asarray(self._settings_.names(), dtype=object)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.three_d_array = True
        tags.transformer_tags.preserves_dtype = ["float64", "float32"]
        return tags
