"""Dynamic Gaussian-process implicit surfaces (dissertation chapter 4, Appendices A and B)."""

import itertools
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import FittedSettingsMixin, fit_context
from ..utils._memory import check_memory
from ..utils._param_checks import N_JOBS_CONSTRAINT
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._dgpis_path import (
    BLOCK_BATCH,
    MAX_EXTENT,
    GrowthSettings,
    ScanSurfaces,
    fit_field_hyperparameters,
    grid_sites,
    joint_gp,
    joint_observations,
    make_grid,
    n_workers,
    scan_box,
    select_scans,
)
from ._dgpis_pipelines import field_pipeline
from ._spatiotemporal import unpack

__all__ = ["DGPISRegressor"]

_MAX_SITES = 5_000_000
# field values, the prior mean and the scan times: their squares, variances and
# squared horizons must stay representable through the Kalman smoother
_MAX_VALUE = 1e100
_MAX_TIME_SPAN = 1e100
_MIN_TIME_GAP = 1e-100


def _check_real(value, name, *, allow_none=False):
    """``value`` as a float: TypeError unless a real number (not a bool),
    ValueError unless finite; None passes when ``allow_none``."""
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real):
        raise TypeError(f"{name} must be a finite real number; got {value!r}.")
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name} must be a finite real number; got {value!r}.")
    return value


class DGPISRegressor(FittedSettingsMixin, DocLinkMixin, RegressorMixin, BaseEstimator):
    """Dynamic Gaussian-process implicit surfaces for shape growth ([1]_ chapter 4).

    Surface points ``(x_1..x_d, t)`` observe an implicit field ``f(x, t)``:
    zero on the surface, and (``field="signed"``, the default) ``+-offset`` at
    pseudo-points along the outward normals, so that ``f`` is negative inside
    and positive outside as eq. (4.7) states. Each scan's field is the GP
    posterior (4.5) given its own points with kernel (4.6), whose
    hyperparameters are fitted by maximum likelihood; its evolution on a grid
    follows the linear growth model (4.8)-(4.9), fitted by a Kalman smoother
    with EM (Appendix A, Algorithm 4), with the growth rate ``A(x)`` shrunk
    by its posterior uncertainty (prior variance chosen by likelihood); a
    future field is predicted by (4.10) and its zero level set is extracted
    to sub-voxel precision. ``field="unsigned", growth="em",
    forecast_origin="smoothed"`` is the pipeline of [1]_ as written (prior mean
    1, zero-value observations only, Appendix B extraction).

    The two pipelines share one interface: ``fit`` picks one from ``field``
    and every field-specific step goes through it (private classes of
    ``gaussian_process/_dgpis_pipelines.py``).

    * Signed pipeline (``field="signed"``): the observations with their
      pseudo-observations ([1]_ eq. (4.7)), prior mean 0 and wide default
      bounds; one GP field per scan, whose continuous mean ``predict``,
      :meth:`predict_point_cloud` (the sub-voxel zero level set, clamped to
      the nearest scan's axial extent), :meth:`predict_mesh` with
      ``refine > 1`` and :meth:`sample_surfaces` (one Newton step per draw)
      add to the growth model's grid correction; ``threshold_`` is 0.
    * Unsigned pipeline (``field="unsigned"``): the zero-value observations
      of [1]_, prior mean 1 and narrow default bounds; the grid fields are the
      joint spatio-temporal GP ([1]_ eqs. (4.5)-(4.6)); a surface is the
      boundary of ``{f <= lambda}`` with Appendix B's training threshold
      ``threshold_`` (or the ``test_threshold`` rule) and per-slice
      post-processing, for point clouds, meshes and sampled surfaces alike.

    Parameters
    ----------
    field : {"signed", "unsigned"}, default="signed"
        ``"signed"``: on-surface zeros plus off-surface pseudo-observations
        (eq. (4.7)), prior mean 0, sub-voxel zero level set. ``"unsigned"``:
        the zero-value observations of [1]_ with prior mean 1 and Appendix B's
        threshold extraction.
    growth : {"shrunk", "em", "none"}, default="shrunk"
        Growth rate used by the forecast: ``"shrunk"``, the posterior mean of
        ``A`` under a prior ``N(0, tau^2)`` with ``tau^2`` chosen per site by
        the marginal likelihood pooled over neighbouring sites (see Notes);
        ``"em"``, the EM estimate of Appendix A; ``"none"``, ``A = 0``.
    forecast_origin : {"scan", "smoothed"}, default="scan"
        State that (4.10) extrapolates from: ``"scan"``, each scan's own GP
        field (the last one for forecasts); ``"smoothed"``, the Kalman
        smoothed states (as in [1]_).
    offset : float or None, default=None
        Distance (data units) of the pseudo-observations along the normals
        (``field="signed"``); None uses twice the median nearest-neighbour
        spacing of the scans' points.
    grid_shape : int, tuple of int or None, default=None
        Grid sites per spatial axis: one int for every axis, or one per axis
        (a tuple or a list). None chooses the spacing from the data: half the
        shortest fitted length scale, with at most about 64,000 sites.
    padding : float, default=0.1
        Fraction of the data extent added on each side of the bounding box.
    prior_mean : float or None, default=None
        Constant prior mean of the field (section 4.2.2); None gives 0 for
        the signed field and the 1 of [1]_ for the unsigned one.
    covariance : {"diag", "block"}, default="diag"
        ``"diag"``: independent sites, one vectorised smoother over the whole
        grid; ``"block"``: full covariances inside contiguous sub-grid blocks
        (the distributed scheme of [1]_), with the GP posterior covariance of the
        block as ``Sigma_v(t)`` and its prior covariance as ``Sigma_0``.
    block_size : int or tuple of int, default=5
        Sites per block side for ``covariance="block"`` (5 gives 8^3 blocks
        on a 40^3 grid).
    n_jobs : int or None, default=None
        Parallel jobs, as joblib counts them: None is 1 unless a
        :func:`joblib.parallel_config` context says otherwise, a negative
        count is counted back from the CPUs (-1: all of them), 0 is refused.
        Threads run over the scans' fields (signed field), processes over
        block batches (``covariance="block"``); at most ``os.cpu_count()``
        workers run, and no more than there are tasks.
    last_k_scans : int or None, default=None
        Train on the last ``k`` scans only (the "Last-3" of [1]_); None uses all.
    n_time_bins : int or None, default=None
        None: every distinct value of the last column is a scan. An int groups
        the rows into that many time-quantile bins (for continuous times); with
        at least as many bins as rows every distinct time is a scan, as with
        None.
    subsample : int or None, default=400
        At most this many observations (a random subsample) are used to fit
        the hyperparameters by maximum likelihood; None uses all of them.
    max_points : int, default=1000
        Signed field: on-surface points per scan conditioned on (a random
        subsample when there are more; with their pseudo-observations up to
        three times as many observations): up to 3,000 observations a scan's
        field is an exact GP posterior, above that a local one (a partition of
        unity of exact or inducing-point GPs, ``_dgpis_local_field``). Also
        the observations of the joint spatio-temporal GP (all scans;
        :meth:`predict_gp_field`, and the grid fields of the unsigned
        pipeline), at most 2,000 of them with the signed field.
    hyperparameters : dict or None, default=None
        Starting hyperparameters in data units: ``signal_std``, ``time_scale``,
        ``length_scales`` (one per spatial axis) and ``noise_std``; missing keys
        start inside the bounds. With ``optimizer=None`` they are used as given.
    optimizer : {"fmin_l_bfgs_b"} or None, default="fmin_l_bfgs_b"
        Maximum-likelihood optimiser (bounded L-BFGS-B), or None to keep the
        starting hyperparameters.
    n_restarts_optimizer : int, default=0
        Extra random starts of the optimiser.
    signal_std_bounds : tuple of float or None, default=None
        Bounds on ``sigma_f`` (field units). None: ``(1e-2, 1e3)`` (signed),
        ``(0.1, 3.0)`` (unsigned).
    time_scale_bounds : tuple of float or None, default=None
        Bounds on ``sigma_t`` as multiples of the median gap between scans.
        None: ``(1e-2, 1e3)`` (signed), ``(0.05, 0.5)`` (unsigned, so that
        each scan's field is mostly its own).
    length_scale_bounds : tuple of float or None, default=None
        Bounds on ``sigma_1..sigma_d`` as fractions of the padded extent per
        axis. None: ``(1e-3, 2.0)`` (signed), ``(0.01, 0.1)`` (unsigned).
    noise_std_bounds : tuple of float or None, default=None
        Bounds on ``sigma_eps`` (field units). None: ``(1e-4, 1e2)``
        (signed), ``(1e-3, 0.3)`` (unsigned). A hyperparameter that ends at a
        bound raises a :class:`~sklearn.exceptions.ConvergenceWarning` naming
        it.
    max_iter : int, default=20
        EM iterations ([1]_ Fig. 4.3 converges in about 10).
    tol : float, default=1e-6
        EM stops when the mean per-site log-likelihood gains less than this.
    n_thresholds : int, default=40
        Candidate thresholds for the surface extraction (Appendix B).
    test_threshold : {"train", "jaccard"}, default="train"
        Threshold of a predicted field: ``"train"`` keeps the training
        threshold (the level set then moves with ``A``); ``"jaccard"`` is the
        Appendix B rule of [1]_, matching the training site pattern (see Notes).
    initial_var_factor : float, default=100.0
        ``Sigma_0`` of the growth model is this factor times the GP prior
        covariance at the first scan (``mu_0`` is the prior mean); see Notes.
    slice_axis : int or None, default=None
        Axis of the slices in the point-cloud post-processing; None takes the
        axis of largest extent (the vessel's long axis).
    chunk_size : int, default=4096
        Grid sites per chunk in the GP posterior (memory ~ ``chunk_size * max_points``
        floats).
    random_state : int, RandomState instance or None, default=None
        Seeds the subsamples, the optimiser restarts and k-means.
    verbose : int, default=0
        Progress messages.

    Attributes
    ----------
    hyperparameters_ : ndarray of shape (`n_features_in_` + 2,)
        Fitted ``(sigma_f, sigma_t, sigma_1, ..., sigma_d, sigma_eps)`` in data
        units, in the order of [1]_ (section 4.2.2; Table 4.2 column ``Phi_i``):
        signal std, time scale, one length scale per spatial axis
        (``d = n_features_in_ - 1``), noise std. The keys of the
        ``hyperparameters`` parameter name them: ``signal_std``,
        ``time_scale``, ``length_scales``, ``noise_std``.
    log_marginal_likelihood_value_ : float
        Log marginal likelihood of the subsample at the fitted hyperparameters.
    grid_ : tuple of ndarray
        Coordinates of the grid along each spatial axis.
    scan_times_ : ndarray of shape (n_scans,)
        Training scan times.
    scan_fields_ : ndarray of shape (n_scans, ``*grid_shape``)
        GP posterior mean at each scan time: the observations ``y(x, t)`` (4.9).
    scan_variances_ : ndarray of shape (n_scans, ``*grid_shape``)
        GP posterior variances: ``Sigma_v(t)`` (diagonal).
    growth_rate_ : ndarray of shape grid_shape
        The growth-rate field ``A(x)`` (4.8) used by the forecasts, field
        units per time unit (the posterior mean with ``growth="shrunk"``).
    growth_rate_var_ : ndarray of shape grid_shape
        Posterior variance of ``A`` (0 unless ``growth="shrunk"``); added to
        the predictive variance after the last scan.
    em_growth_rate_ : ndarray of shape grid_shape
        The EM estimate of ``A`` (Appendix A).
    offset_ : float or None
        Distance of the pseudo-observations (None for the unsigned field).
    process_var_ : ndarray of shape grid_shape
        Diagonal of ``Sigma_w``.
    em_log_likelihood_ : list of float
        Log-likelihood of the grid observations before each EM step and after
        the last one (never decreasing).
    n_iter_ : int
        EM iterations run.
    threshold_ : float
        Surface level: 0 for the signed field; Appendix B's training
        threshold ``lambda`` at the last scan for the unsigned one.
    n_features_in_ : int
        Number of columns of ``X`` (spatial axes + time).

    See Also
    --------
    sklearn_predmodels.filtering.em_diagonal : The vectorised EM behind ``"diag"``.
    sklearn_predmodels.metrics.hausdorff_distance : Appendix B eq. (6).
    sklearn.gaussian_process.GaussianProcessRegressor : A GP without dynamics.

    Notes
    -----
    * Signed field (default): each scan's field is conditioned on that scan
      alone (the observation errors of (4.9) must be independent across
      scans); its mean is continuous, and surfaces, ``predict`` and the
      forecast use it plus the growth model's multilinear grid correction.
      Surfaces are points on the zero level set reached by Newton steps
      along the gradient, within reach of the nearest scan's points and where
      the gradient agrees with its outward normals, clamped to that scan's
      axial extent (``clip=True``: the ends of a scanned vessel segment are
      cuts of the field of view, beyond which the level set domes).
    * Hyperparameters: L-BFGS-B from a start scaled to the observations and
      one in the middle of the bounds, the higher optimum kept (the
      likelihood has a plateau where ``sigma_t`` is below the scan gaps and
      an all-noise optimum with tiny length scales).
    * ``growth="shrunk"``: with the differences ``d_k = y_k - y_{k-1}``,
      ``d = Delta A + e``; ``a = Delta' C^-1 Delta`` and ``b = Delta' C^-1 d``
      per site (pooled over 1.5 sites), ``A | d ~ N(tau^2 b / (1 + tau^2 a),
      tau^2 / (1 + tau^2 a))`` and ``tau^2`` maximises the pooled marginal
      likelihood ``-(log(1 + tau^2 a) - tau^2 b^2 / (1 + tau^2 a)) / 2``.
      ``tau^2 -> inf`` is the EM/GLS rate, ``tau^2 = 0`` no growth.
    * Unsigned field: hyperparameters are fitted on at most ``subsample`` points with bounds relative
      to the data extent: with zero-value observations and free bounds the
      signal variance and the length scales run away and spurious surfaces
      appear; the prior mean 1 and bounded length scales prevent it.
    * The M-step uses the exact maximiser ``A = mean_t E[f_t - f_{t-1}] / Delta_t``
      ([1]_ eq. (5a) weights by ``Delta_t^4``, a slip in its derivation; they
      agree for equal gaps).
    * ``Sigma_0`` is diffuse by default (100 times the GP prior): the first
      observation ``y(x, t_1)`` is a GP posterior that already contains the
      prior, so the ``Sigma_0 = K`` of [1]_ counts the prior twice and pulls
      the first state towards 1 far from the data, which inflates the fitted
      surface speed.
    * Test threshold: the Jaccard matching of [1]_ picks the threshold whose
      site pattern is most like the last training one, which undoes the
      predicted growth (the predicted surface stays at the last scan's);
      ``test_threshold="train"`` keeps the training threshold and follows
      the growth.
    * Between scans the field is the linear interpolation of the smoothed
      states (exact under (4.8), where one noise draw acts per gap); after the
      last scan (4.10) applies, so the variance grows with the horizon squared;
      before the first scan the same extrapolation runs backwards.
    * ``predict`` interpolates the grid multilinearly (std: the square root of
      the interpolated variance); points outside the grid are clamped to it.
    * Appendix B: the field is negative inside the object ([1]_ Fig. 4.2), so
      ``{f <= lambda}`` is a solid and its boundary sites are the surface. The
      training threshold minimises the Hausdorff distance of that boundary to
      the last scan's points (without the slice post-processing, for speed);
      with ``test_threshold="jaccard"`` the test threshold maximises the
      Jaccard index with the training pattern ([1]_ writes "lowest", but
      the index is a similarity). Post-processing keeps, per slice, the convex-hull boundary
      of one or two k-means clusters (two only when they are apart).
    * ``sample_fields`` in ``"diag"`` mode correlates the per-site marginals
      with the kernel's spatial correlation (a Gaussian copula on the grid, by
      its Kronecker structure); in ``"block"`` mode after the last scan it
      draws from the full block covariances.

    Sample weights: ``fit`` takes no ``sample_weight``. Per-point weights would
    enter the GP as per-observation noise variances ``sigma_eps^2 / w_i`` (eq. (4.1)),
    and the off-surface pseudo-observations and the subsampling would have to carry
    them; not implemented.

    **Limits.** The cost is set by ``max_points`` and by the grid. A scan's field
    is exact (cubic in its observations) up to 3,000 observations and local above
    (cells of at most 2,000 observations, or inducing points on a grid of half a
    length scale where the length scales are long), so memory stays bounded; the
    time grows as the length scales shrink (more exact cells per scan). Timings
    are in the user guide (``docs/user_guide/dgpis.md``) and
    ``docs/benchmarks.md``. The sizes the parameters set (the grid's fields,
    the blocks' covariances, the likelihood subsample, the joint GP, the
    candidate thresholds, and the draws of :meth:`sample_fields`) are
    estimated first and refused above the
    memory budget (:func:`sklearn_predmodels.utils.memory_budget`) with a
    :class:`~sklearn_predmodels.utils.MemoryBudgetError`. Coordinates must span at
    most 1e150, field values and the prior mean stay within 1e100 in magnitude,
    and the scan times span at most 1e100 with gaps of at least 1e-100 (their
    squares and rates must be representable); outside, ``fit`` raises a
    ValueError naming the input. Output methods use what ``fit`` fixed
    (``test_threshold``, ``n_thresholds``, ``slice_axis``, ``chunk_size``):
    ``set_params`` changes them at the next fit.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation; chapter 4: eqs. (4.5), (4.6), (4.8)-(4.11),
       Fig. 4.1, Table 4.2; Appendix A (Algorithm 4, (5a)-(5b)); Appendix B.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.gaussian_process import DGPISRegressor
    >>> rng = np.random.default_rng(0)
    >>> times = [0.0, 1.0, 2.0]
    >>> rows = []
    >>> for t in times:
    ...     u = rng.normal(size=(150, 3))
    ...     u /= np.linalg.norm(u, axis=1, keepdims=True)
    ...     rows.append(np.column_stack([(1.0 + 0.1 * t) * u, np.full(150, t)]))
    >>> X = np.vstack(rows)
    >>> model = DGPISRegressor(grid_shape=12, max_iter=5, subsample=100,
    ...                        max_points=300, random_state=0).fit(X)
    >>> mean, std = model.predict_field(3.0, return_std=True)
    >>> mean.shape
    (12, 12, 12)
    >>> bool(std.mean() > model.predict_field(2.0, return_std=True)[1].mean())
    True
    """

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {
        "_options": lambda self: {
            "test_threshold": self.test_threshold,
            "n_thresholds": int(self.n_thresholds),
            "slice_axis": self.slice_axis,
            "chunk_size": int(self.chunk_size),
        },
        # a model fitted before the pipelines were objects stored ``_signed``
        "_pipeline": lambda self: field_pipeline(
            "signed"
            if self.__dict__.get("_signed", self.field == "signed")
            else "unsigned"
        ),
    }

    _parameter_constraints: dict = {
        "field": [StrOptions({"signed", "unsigned"})],
        "growth": [StrOptions({"shrunk", "em", "none"})],
        "forecast_origin": [StrOptions({"scan", "smoothed"})],
        "offset": [Interval(Real, 0, None, closed="neither"), None],
        "grid_shape": [Interval(Integral, 2, None, closed="left"), tuple, list, None],
        "padding": [Interval(Real, 0, None, closed="left")],
        "prior_mean": [Real, None],
        "covariance": [StrOptions({"diag", "block"})],
        "block_size": [Interval(Integral, 1, None, closed="left"), tuple, list],
        "n_jobs": N_JOBS_CONSTRAINT,
        "last_k_scans": [Interval(Integral, 2, None, closed="left"), None],
        "n_time_bins": [Interval(Integral, 1, None, closed="left"), None],
        "subsample": [Interval(Integral, 1, None, closed="left"), None],
        "max_points": [Interval(Integral, 1, None, closed="left")],
        "hyperparameters": [dict, None],
        "optimizer": [StrOptions({"fmin_l_bfgs_b"}), None],
        "n_restarts_optimizer": [Interval(Integral, 0, None, closed="left")],
        "signal_std_bounds": [tuple, None],
        "time_scale_bounds": [tuple, None],
        "length_scale_bounds": [tuple, None],
        "noise_std_bounds": [tuple, None],
        "max_iter": [Interval(Integral, 0, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="left")],
        "n_thresholds": [Interval(Integral, 1, None, closed="left")],
        "test_threshold": [StrOptions({"jaccard", "train"})],
        "initial_var_factor": [Interval(Real, 0, None, closed="neither")],
        "slice_axis": [Interval(Integral, 0, None, closed="left"), None],
        "chunk_size": [Interval(Integral, 1, None, closed="left")],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        *,
        field="signed",
        growth="shrunk",
        forecast_origin="scan",
        offset=None,
        grid_shape=None,
        padding=0.1,
        prior_mean=None,
        covariance="diag",
        block_size=5,
        n_jobs=None,
        last_k_scans=None,
        n_time_bins=None,
        subsample=400,
        max_points=1000,
        hyperparameters=None,
        optimizer="fmin_l_bfgs_b",
        n_restarts_optimizer=0,
        signal_std_bounds=None,
        time_scale_bounds=None,
        length_scale_bounds=None,
        noise_std_bounds=None,
        max_iter=20,
        tol=1e-6,
        n_thresholds=40,
        test_threshold="train",
        initial_var_factor=100.0,
        slice_axis=None,
        chunk_size=4096,
        random_state=None,
        verbose=0,
    ):
        self.field = field
        self.growth = growth
        self.forecast_origin = forecast_origin
        self.offset = offset
        self.grid_shape = grid_shape
        self.padding = padding
        self.prior_mean = prior_mean
        self.covariance = covariance
        self.block_size = block_size
        self.n_jobs = n_jobs
        self.last_k_scans = last_k_scans
        self.n_time_bins = n_time_bins
        self.subsample = subsample
        self.max_points = max_points
        self.hyperparameters = hyperparameters
        self.optimizer = optimizer
        self.n_restarts_optimizer = n_restarts_optimizer
        self.signal_std_bounds = signal_std_bounds
        self.time_scale_bounds = time_scale_bounds
        self.length_scale_bounds = length_scale_bounds
        self.noise_std_bounds = noise_std_bounds
        self.max_iter = max_iter
        self.tol = tol
        self.n_thresholds = n_thresholds
        self.test_threshold = test_threshold
        self.initial_var_factor = initial_var_factor
        self.slice_axis = slice_axis
        self.chunk_size = chunk_size
        self.random_state = random_state
        self.verbose = verbose

    # ------------------------------------------------------------------ #
    # validation helpers                                                   #
    # ------------------------------------------------------------------ #

    def _per_axis(self, value, name, n_dims, minimum):
        if isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{name} must be an int or a tuple of ints; got {value!r}.")
        if isinstance(value, (tuple, list)):
            if len(value) != n_dims or not all(
                isinstance(v, Integral)
                and not isinstance(v, (bool, np.bool_))
                and v >= minimum
                for v in value
            ):
                raise ValueError(
                    f"{name} must be an int >= {minimum} or a tuple of {n_dims} such "
                    f"ints (one per spatial axis); got {value!r}."
                )
            return tuple(int(v) for v in value)
        return (int(value),) * n_dims

    @staticmethod
    def _bounds(value, name):
        ok = (
            len(value) == 2
            and all(
                isinstance(v, Real) and not isinstance(v, (bool, np.bool_))
                for v in value
            )
            and 0 < value[0] <= value[1] < np.inf
        )
        if not ok:
            raise ValueError(
                f"{name} must be a tuple (low, high) of finite numbers with "
                f"0 < low <= high; got {value!r}."
            )
        return np.log(np.asarray(value, dtype=float))

    def _log(self, msg):
        """Progress through the ``"sklearn_predmodels"`` logger (see ``utils._progress``)."""
        VerboseReporter("DGPISRegressor", self.verbose)(msg)

    # ------------------------------------------------------------------ #
    # fit                                                                  #
    # ------------------------------------------------------------------ #

    def _check_scalar_parameters(self):
        """Errors naming the parameter for values the constraints let through."""
        for name in (
            "subsample",
            "max_points",
            "last_k_scans",
            "n_time_bins",
            "n_restarts_optimizer",
            "max_iter",
            "n_thresholds",
            "slice_axis",
            "chunk_size",
        ):
            if isinstance(getattr(self, name), (bool, np.bool_)):
                raise TypeError(f"{name} must be an int, got {getattr(self, name)!r}.")
        for name in ("offset", "padding", "prior_mean", "tol", "initial_var_factor"):
            if isinstance(getattr(self, name), (bool, np.bool_)):
                raise TypeError(
                    f"{name} must be a real number, got {getattr(self, name)!r}."
                )
        if self.prior_mean is not None and not np.isfinite(self.prior_mean):
            raise ValueError(
                f"prior_mean must be finite or None, got {self.prior_mean!r}."
            )
        if self.prior_mean is not None and abs(self.prior_mean) > _MAX_VALUE:
            raise ValueError(
                f"prior_mean={self.prior_mean!r} is out of range: the field's "
                f"variances must be representable, which needs |prior_mean| <= "
                f"{_MAX_VALUE:g}."
            )

    @staticmethod
    def _check_data_range(X, y):
        """ValueError naming ``X`` or ``y`` when their scale leaves float64's range."""
        space = X[:, :-1]
        with np.errstate(over="ignore", invalid="ignore"):
            extent = space.max(axis=0) - space.min(axis=0)
        bad = ~(extent <= MAX_EXTENT)
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"X[:, {j}] spans {extent[j]:.3g}: squared distances between the "
                "points must be finite in float64, which needs the spatial columns "
                f"of X to span at most {MAX_EXTENT:g}; rescale the coordinates "
                "(e.g. to millimetres)."
            )
        peak = float(np.max(np.abs(y), initial=0.0))
        if peak > _MAX_VALUE:
            raise ValueError(
                f"y is out of range: max |y| = {peak:.3g}, but the field's variances "
                f"must be representable, which needs max |y| <= {_MAX_VALUE:g}; "
                "rescale y."
            )

    @staticmethod
    def _check_scan_times(scan_times):
        """ValueError naming X's time column when its gaps or span are not usable."""
        span = float(scan_times[-1] - scan_times[0])
        gaps = np.diff(scan_times)
        if not span <= _MAX_TIME_SPAN or (
            len(gaps) and float(gaps.min()) < _MIN_TIME_GAP
        ):
            raise ValueError(
                f"the scan times (the last column of X) span {span:.3g} with gaps "
                f"down to {float(gaps.min()) if len(gaps) else 0.0:.3g}: the growth "
                "model's rates and variances must be representable, which needs a "
                f"span of at most {_MAX_TIME_SPAN:g} and gaps of at least "
                f"{_MIN_TIME_GAP:g}; rescale the times (e.g. to years)."
            )

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Fit the GP, reconstruct the field at each scan and fit the growth model.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows ``(x_1, ..., x_d, t)``: surface points and their scan time
            (the last column); ``n_features >= 2``.
        y : array-like of shape (n_samples,) or None, default=None
            Field values; None means every row is on the surface (zero-value
            observations, section 4.2.4). With ``field="signed"`` the rows with
            value 0 get off-surface pseudo-observations along their normals.

        Returns
        -------
        self : object
            The fitted estimator.
        """
        X, y = self._validate_fit_data(X, y)
        rng = check_random_state(self.random_state)
        report = VerboseReporter(type(self).__name__, self.verbose)
        # the field-specific steps (see the class docstring), fixed at fit
        self._pipeline = pipeline = field_pipeline(self.field)
        self._prior = self._prior_mean()
        # what the output methods use, fixed at fit (set_params changes nothing
        # until the next fit)
        self._options = self._fitted_settings["_options"](self)
        log_bounds, grid_shape = self._check_fit_settings(X.shape[1] - 1)

        scans = select_scans(X, y, self.n_time_bins, self.last_k_scans)
        self._check_scan_times(scans.scan_times)
        box = scan_box(scans.space, scans.scan_times, self.padding, self.offset)
        n_scans = len(scans.scan_times)
        report(f"{len(scans.y)} observations, {n_scans} scans")
        obs = pipeline.observations(
            scans,
            box,
            offset=self.offset,
            max_points=self.max_points,
            rng=rng,
        )
        hyper = fit_field_hyperparameters(
            obs,
            box,
            log_bounds,
            prior_mean=self._prior,
            hyperparameters=self.hyperparameters,
            optimizer=self.optimizer,
            n_restarts_optimizer=self.n_restarts_optimizer,
            subsample=self.subsample,
            rng=rng,
        )
        report(f"hyperparameters {hyper.values}")
        sf, _, ls, _ = unpack(hyper.theta, len(box.extent))
        grid = make_grid(box, ls, grid_shape)
        n_joint = self._joint_points(len(obs.y))
        self._check_grid_memory(grid.shape, n_scans, n_joint)
        joint = joint_observations(obs, n_joint, rng)
        fields = pipeline.scan_fields(
            obs,
            hyper.theta,
            n_scans,
            joint=joint,
            prior_mean=self._prior,
            n_jobs=self.n_jobs,
        )
        growth = pipeline.growth(
            fields,
            grid,
            scans.scan_times,
            (scans.scan_times - box.t0) / box.span,
            settings=self._growth_settings(len(grid.shape)),
            signal_std=sf,
            prior_mean=self._prior,
            report=report,
        )
        self._seed = int(rng.randint(np.iinfo(np.int32).max))
        threshold = pipeline.fit_level(
            scans,
            growth.state.means[-1],
            grid,
            prior_mean=self._prior,
            n_thresholds=self.n_thresholds,
            rng=np.random.default_rng(self._seed),
        )
        self._store_fit(scans, box, obs, hyper, grid, joint, fields, growth)
        self.threshold_ = threshold
        return self

    # ------------------------------------------------------------------ #
    # fit steps                                                            #
    # ------------------------------------------------------------------ #

    def _validate_fit_data(self, X, y):
        """``X`` and ``y`` as float arrays (``y`` zeros when None), range-checked."""
        self._check_scalar_parameters()
        if y is None:
            X = validate_data(self, X, ensure_min_features=2, dtype=np.float64)
            y = np.zeros(X.shape[0])
        else:
            X, y = validate_data(
                self, X, y, ensure_min_features=2, dtype=np.float64, y_numeric=True
            )
            y = np.asarray(y, dtype=float)
        self._check_data_range(X, y)
        return X, y

    def _check_fit_settings(self, n_dims):
        """Log-bounds of the hyperparameters and ``grid_shape`` as a tuple (or None)."""
        check_memory(
            8.0 * 4 * self.n_thresholds,
            f"the n_thresholds={self.n_thresholds} candidate thresholds",
            "lower n_thresholds (the default is 40)",
        )
        log_bounds = self._log_bounds(n_dims)
        if self.grid_shape is None:
            return log_bounds, None
        shape = self._per_axis(self.grid_shape, "grid_shape", n_dims, 2)
        n_sites = int(np.prod(shape, dtype=float))
        if n_sites > _MAX_SITES:
            raise ValueError(
                f"the grid has {n_sites} sites (grid_shape={shape}); reduce "
                f"grid_shape to at most {_MAX_SITES} sites."
            )
        return log_bounds, shape

    def _growth_settings(self, n_dims):
        """The parameters :func:`fit_growth` reads, ``block_size`` per axis."""
        block_size = (
            self._per_axis(self.block_size, "block_size", n_dims, 1)
            if self.covariance == "block"
            else None
        )
        return GrowthSettings(
            covariance=self.covariance,
            block_size=block_size,
            growth=self.growth,
            forecast_origin=self.forecast_origin,
            max_iter=self.max_iter,
            tol=self.tol,
            initial_var_factor=self.initial_var_factor,
            chunk_size=self.chunk_size,
            n_jobs=self.n_jobs,
            verbose=self.verbose,
        )

    def _store_fit(self, scans, box, obs, hyper, grid, joint, fields, growth):
        """The fitted attributes, from the named results of the fit's steps."""
        shape = grid.shape
        em = growth.em
        n_scans = len(scans.scan_times)
        self.scan_times_ = scans.scan_times
        self.offset_ = obs.offset
        self.hyperparameters_ = hyper.values
        self.log_marginal_likelihood_value_ = hyper.log_marginal_likelihood
        self.grid_ = grid.axes
        self.scan_fields_ = em.scan_means.reshape((n_scans,) + shape)
        self.scan_variances_ = em.scan_variances.reshape((n_scans,) + shape)
        self.em_log_likelihood_ = [float(v) for v in em.log_likelihood]
        self.n_iter_ = int(em.n_iter)
        self.em_growth_rate_ = em.growth_rate.reshape(shape)
        self.growth_rate_ = growth.growth_rate.reshape(shape)
        self.growth_rate_var_ = growth.growth_rate_var.reshape(shape)
        self.process_var_ = em.process_var.reshape(shape)
        # what the output methods read
        self._box, self._grid, self._theta = box, grid, hyper.theta
        self._surfaces = ScanSurfaces(obs.points, obs.normals, obs.n_points)
        self._joint = joint
        self._scan_gp = fields.scan_gps
        self._state = growth.state
        self._blocks = em.blocks

    def _joint_points(self, n_obs):
        """Observations of the joint spatio-temporal GP."""
        return int(min(n_obs, self._pipeline.joint_points(self.max_points)))

    def _joint_gp(self):
        """The joint spatio-temporal GP (4.5)-(4.6), built from the fitted observations."""
        return joint_gp(self._joint, self._theta, self._prior)

    def _check_grid_memory(self, shape, n_scans, p):
        """Refuse grid, block, chunk and joint-GP sizes above the memory budget."""
        n_sites = int(np.prod(shape))
        check_memory(
            8.0 * n_sites * (16.0 * n_scans + 8.0),
            f"the fields of {n_scans} scans on the grid of {n_sites:.3g} sites "
            f"(grid_shape={shape})",
            "use a coarser grid_shape, or fewer scans (last_k_scans)",
        )
        check_memory(
            8.0 * 6.0 * p * p,
            f"the joint spatio-temporal GP of {p} observations (max_points="
            f"{self.max_points})",
            "lower max_points",
        )
        self._pipeline.check_chunk_memory(self, n_sites, p)
        if self.covariance == "block":
            size = self._per_axis(self.block_size, "block_size", len(shape), 1)
            m = float(np.prod([min(b, n) for b, n in zip(size, shape)]))
            n_blocks = float(np.prod([-(-n // min(b, n)) for b, n in zip(size, shape)]))
            workers = n_workers(self.n_jobs, -(-n_blocks // BLOCK_BATCH))
            batch = min(float(BLOCK_BATCH), n_blocks)
            check_memory(
                8.0 * m * m * (8.0 * n_scans * batch * workers + 2.0 * n_blocks),
                f"the block covariances of {m:.3g} sites per block "
                f"(block_size={self.block_size}, {n_scans} scans)",
                "lower block_size (covariances grow with its square)",
            )

    def _prior_mean(self):
        if self.prior_mean is not None:
            return float(self.prior_mean)
        return self._pipeline.prior_mean

    def _log_bounds(self, n_dims):
        defaults = self._pipeline.default_bounds
        names = ["signal_std_bounds", "time_scale_bounds"]
        names += ["length_scale_bounds"] * n_dims + ["noise_std_bounds"]
        params = self.get_params(deep=False)
        return np.vstack(
            [
                self._bounds(defaults[n] if params[n] is None else params[n], n)
                for n in names
            ]
        )

    # ------------------------------------------------------------------ #
    # field at arbitrary times                                             #
    # ------------------------------------------------------------------ #

    def _sites(self):
        """The grid's sites in data units, shape (n_sites, d)."""
        return grid_sites(self.grid_)

    def _spacing(self):
        return np.array([ax[1] - ax[0] for ax in self.grid_])

    def _moments(self, sites, t):
        """Mean and variance of ``f(site, t)`` for paired flat sites and times."""
        times = self.scan_times_
        t = np.broadcast_to(np.asarray(t, dtype=float), sites.shape)
        a = self.growth_rate_.ravel()[sites]
        q = self.process_var_.ravel()[sites]
        mean, var = np.empty(sites.shape), np.empty(sites.shape)
        after = t >= times[-1]
        before = (t < times[0]) & ~after
        inside = ~(after | before)
        if np.any(after):  # (4.10)
            d = t[after] - times[-1]
            s = sites[after]
            mean[after] = self._state.means[-1, s] + d * a[after]
            # (4.10), plus the posterior variance of the (shrunk) growth rate
            qa = q[after] + self.growth_rate_var_.ravel()[s]
            var[after] = self._state.variances[-1, s] + d**2 * qa
        if np.any(before):
            d = times[0] - t[before]
            s = sites[before]
            mean[before] = self._state.means[0, s] - d * a[before]
            qb = q[before] + self.growth_rate_var_.ravel()[s]
            var[before] = self._state.variances[0, s] + d**2 * qb
        if np.any(inside):
            s, ti = sites[inside], t[inside]
            k = np.clip(np.searchsorted(times, ti, side="right") - 1, 0, len(times) - 2)
            w = (ti - times[k]) / (times[k + 1] - times[k])
            mean[inside] = (1 - w) * self._state.means[k, s] + w * self._state.means[
                k + 1, s
            ]
            var[inside] = (
                (1 - w) ** 2 * self._state.variances[k, s]
                + w**2 * self._state.variances[k + 1, s]
                + 2 * w * (1 - w) * self._state.pairwise[k + 1, s]
            )
        return mean, np.maximum(var, 0.0)

    def _check_time(self, t):
        return _check_real(t, "t")

    @staticmethod
    def _check_moments(mean, var, name):
        """ValueError naming ``name`` when the moments overflowed (a far horizon)."""
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var))):
            raise ValueError(
                f"{name} is too far from the training scans: the predictive mean or "
                "variance (which grows with the horizon squared) is not "
                "representable in float64."
            )

    def _field_moments(self, t):
        """Mean and variance grids of the growth model's field at time ``t``."""
        t = self._check_time(t)
        sites = np.arange(int(np.prod(self._grid.shape)))
        with np.errstate(over="ignore", invalid="ignore"):
            mean, var = self._moments(sites, t)
        self._check_moments(mean, var, f"t={t!r}")
        return mean.reshape(self._grid.shape), var.reshape(self._grid.shape)

    def predict_field(self, t, return_std=False):
        """Mean (and standard deviation) of the field on the grid at time ``t``.

        Between scans the smoothed states are interpolated; after the last
        scan (4.10) extrapolates them, so the standard deviation grows with
        the horizon.

        Parameters
        ----------
        t : float
            Time (in the units of the last column of ``X``).
        return_std : bool, default=False
            Also return the predictive standard deviation (field units).

        Returns
        -------
        mean : ndarray of shape grid_shape
        std : ndarray of shape grid_shape
            Only when ``return_std`` is True.
        """
        check_is_fitted(self)
        mean, var = self._field_moments(t)
        if return_std:
            return mean, np.sqrt(var)
        return mean

    def predict_gp_field(self, t, return_std=False):
        """The spatio-temporal GP alone (no dynamics) on the grid at time ``t``.

        The baseline the growth model is compared with ([1]_ section 4.2.5):
        its standard deviation is bounded by the prior's and its mean relaxes
        to the prior mean away from the scans.

        Parameters
        ----------
        t : float
            Time (in the units of the last column of ``X``).
        return_std : bool, default=False
            Also return the GP's posterior standard deviation (field units);
            the mean alone costs less.

        Returns
        -------
        mean : ndarray of shape grid_shape
        std : ndarray of shape grid_shape
            Only when ``return_std`` is True.

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications",
           doctoral dissertation.
        """
        check_is_fitted(self)
        t = self._check_time(t)
        tau = (t - self._box.t0) / self._box.span
        chunk = self._options["chunk_size"]
        axes, shape = self._grid.axes_unit, self._grid.shape
        if not return_std:
            return self._joint_gp().grid_mean(axes, tau, chunk).reshape(shape)
        check_memory(
            8.0 * 4.0 * min(chunk, self.scan_fields_[0].size) * len(self._joint.y),
            f"the GP posterior in chunks of chunk_size={chunk} sites",
            "fit with a lower chunk_size",
        )
        mean, var = self._joint_gp().grid_moments(axes, np.array([tau]), chunk)
        return mean.reshape(self._grid.shape), np.sqrt(var).reshape(self._grid.shape)

    def predict(self, X, return_std=False):
        """Field mean at rows ``(x_1..x_d, t)`` (multilinear on the grid).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Query positions and times (last column).
        return_std : bool, default=False
            Also return the predictive standard deviation.

        Returns
        -------
        mean : ndarray of shape (n_samples,)
        std : ndarray of shape (n_samples,)
            Only when ``return_std`` is True.
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        space, t = X[:, :-1], X[:, -1]
        with np.errstate(over="ignore", invalid="ignore"):
            u = np.clip((space - self._box.lo) / self._box.extent, 0.0, 1.0)
            mean, var = self._grid_interp(u, t)
        self._check_moments(mean, var, "a time in X (its last column)")
        mean = self._pipeline.predict_mean(self, mean, u, t)
        if return_std:
            return mean, np.sqrt(var)
        return mean

    def _grid_interp(self, u, t):
        """Multilinear interpolation of the field moments at rows ``u`` and times ``t``."""
        shape = np.array(self._grid.shape)
        g = u * (shape - 1)
        i0 = np.minimum(np.floor(g).astype(np.int64), shape - 2)
        w = g - i0
        mean = np.zeros(len(u))
        var = np.zeros(len(u))
        for corner in itertools.product((0, 1), repeat=len(shape)):
            c = np.array(corner)
            weight = np.prod(np.where(c == 1, w, 1.0 - w), axis=1)
            flat = np.ravel_multi_index((i0 + c).T, self._grid.shape)
            m, v = self._moments(flat, t)
            mean += weight * m
            var += weight * v
        return mean, var

    def _ref_scan(self, t):
        """Index of the training scan nearest to each time."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.argmin(np.abs(t[:, None] - self.scan_times_[None, :]), axis=1)

    # ------------------------------------------------------------------ #
    # surfaces                                                             #
    # ------------------------------------------------------------------ #

    def _check_grid_field(self, field):
        """``field`` as a finite float array of the grid's shape."""
        field = np.asarray(field, dtype=float)
        if field.shape != self._grid.shape:
            raise ValueError(
                f"field must have the grid's shape {self._grid.shape}; got {field.shape}."
            )
        if not np.all(np.isfinite(field)):
            raise ValueError("field contains NaN or infinity.")
        return field

    def _surface_level(self, field):
        """Level of the surface in a grid field: ``threshold_`` or the test rule."""
        return self._pipeline.surface_level(self, field)

    def _check_n_points(self, n_points):
        if n_points is None:
            return self._surfaces.n_points
        if (
            isinstance(n_points, (bool, np.bool_))
            or not isinstance(n_points, Integral)
            or n_points < 1
        ):
            raise ValueError(f"n_points must be a positive int; got {n_points!r}.")
        return int(n_points)

    def predict_point_cloud(
        self,
        t=None,
        *,
        n_points=None,
        threshold=None,
        postprocess=True,
        field=None,
        clip=True,
    ):
        """Predicted surface points at time ``t`` ([1]_ section 4.3, Appendix B).

        ``field="signed"``: ``n_points`` points on the zero level set of the
        predicted field, found to sub-voxel precision by Newton projection
        along the gradient of the continuous field (the nearest scan's GP
        mean plus the growth model's grid correction) from seeds in the grid
        cells where the field changes sign, then spread evenly over the
        surface. ``field="unsigned"``: the boundary sites of Appendix B.

        Parameters
        ----------
        t : float or None, default=None
            Time; with ``field`` given, only picks the scan whose points bound
            the search (None: the last one).
        n_points : int or None, default=None
            Number of points (signed field); None gives the median number of
            points per training scan.
        threshold : float or None, default=None
            On-surface level ``lambda``; None uses 0 (signed field) or the
            ``test_threshold`` rule (unsigned).
        postprocess : bool, default=True
            Per-slice k-means + convex hull to drop inner points (unsigned
            field, 3-D only; the signed field's level set has none).
        field : ndarray of shape grid_shape or None, default=None
            Extract from this grid field instead (e.g. :meth:`predict_gp_field`'s
            mean or one of :meth:`sample_fields`), interpolated multilinearly.
        clip : bool, default=True
            Signed field: move points beyond the axial extent of the nearest
            scan's points (along ``slice_axis``, or the axis of largest
            extent) onto its end planes. The ends of a scanned vessel segment
            are the cuts of the field of view; beyond them no surface is
            observed and the level set domes over each cap.

        Returns
        -------
        points : ndarray of shape (n_points, n_features - 1)

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications",
           doctoral dissertation.
        """
        check_is_fitted(self)
        threshold = _check_real(threshold, "threshold", allow_none=True)
        given = field is not None
        if not given:
            if t is None:
                raise TypeError("give a time t or a field.")
            t = self._check_time(t)
            field = self._field_moments(t)[0]
        field = self._check_grid_field(field)
        return self._pipeline.point_cloud(
            self,
            field,
            t,
            n_points=n_points,
            threshold=threshold,
            postprocess=postprocess,
            clip=clip,
            base=not given,
        )

    def predict_mesh(
        self, t=None, *, field=None, level=None, refine=1, largest_component=False
    ):
        """Surface mesh at time ``t`` by marching cubes on the predicted mean field.

        The field is padded by one grid cell of "outside" values before
        marching cubes, so the mesh is closed (watertight up to the
        zero-area faces marching cubes makes) even where the surface meets
        the grid's edge.

        Parameters
        ----------
        t : float or None, default=None
            Time; None only with ``field`` given.
        field : ndarray of shape grid_shape or None, default=None
            March on this grid field instead of the predicted one (e.g.
            :meth:`predict_gp_field`'s mean or one of :meth:`sample_fields`);
            ``refine`` must then be 1.
        level : float or None, default=None
            Iso-level; None uses 0 (signed field) or the ``test_threshold``
            rule applied to the field (unsigned, Appendix B of [1]_).
        refine : int, default=1
            Signed field: march on a grid ``refine`` times finer per axis,
            where the field is the continuous one of :meth:`predict` (the
            nearest scan's GP mean plus the growth model's multilinear grid
            correction) rather than the grid field interpolated linearly.
            Ignored for the unsigned field.
        largest_component : bool, default=False
            Keep only the connected part with the most faces (drops the
            small closed pieces that the field makes far from the data, where
            it relaxes to its prior).

        Returns
        -------
        mesh : trimesh.Trimesh
            In data units (vertices are shifted by the grid origin).

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications",
           doctoral dissertation.
        """
        from importlib.util import find_spec

        if find_spec("skimage") is None:  # pragma: no cover - depends on the install
            raise ImportError(
                "predict_mesh needs scikit-image; install the 'aaa' extra: "
                "pip install 'sklearn_predmodels[aaa]'."
            )
        check_is_fitted(self)
        if len(self._grid.shape) != 3:
            raise ValueError("predict_mesh needs 3 spatial axes (X with 4 columns).")
        if isinstance(refine, bool) or not isinstance(refine, Integral) or refine < 1:
            raise ValueError(f"refine must be an int >= 1; got {refine!r}.")
        level = _check_real(level, "level", allow_none=True)
        if field is not None and refine != 1:
            raise ValueError("refine must be 1 when a field is given.")
        self._pipeline.check_refine(self, refine)
        if field is None:
            if t is None:
                raise TypeError("give a time t or a field.")
            t = self._check_time(t)
            mean = self._field_moments(t)[0]
        else:
            mean = self._check_grid_field(field)
        lam = self._surface_level(mean) if level is None else level
        if not mean.min() < lam < mean.max():
            raise ValueError(
                f"level {lam} is outside the field's range [{mean.min()}, {mean.max()}]."
            )
        mean, spacing = self._pipeline.mesh_field(
            self, mean, t, refine, self._spacing()
        )
        return self._mesh(mean, lam, spacing, largest_component)

    def _mesh(self, field, level, spacing=None, largest_component=False):
        """Closed marching-cubes mesh of ``{field = level}`` in data units."""
        import trimesh

        from ..utils._optional import optional_import

        marching_cubes = optional_import("skimage.measure").marching_cubes
        spacing = self._spacing() if spacing is None else spacing
        # the field rises outwards: one cell of "outside" around the grid closes it
        outside = max(float(field.max()), level) + 1.0
        padded = np.pad(field, 1, constant_values=outside)
        verts, faces, _, _ = marching_cubes(padded, level=level, spacing=spacing)
        mesh = trimesh.Trimesh(verts - spacing + self._box.lo, faces)
        if largest_component:
            parts = mesh.split(only_watertight=False)
            if len(parts) > 1:
                mesh = max(parts, key=lambda m: len(m.faces))
        return mesh

    def sample_fields(self, t, n_samples=100, *, random_state=None):
        """Draw fields at time ``t`` from the predictive distribution (section 4.4.2).

        Parameters
        ----------
        t : float
            Time.
        n_samples : int, default=100
            Number of realisations ([1]_ uses 100); their memory is checked
            against the memory budget
            (:func:`sklearn_predmodels.utils.memory_budget`) first.
        random_state : int, RandomState instance or None, default=None
            Seed of the draws.

        Returns
        -------
        fields : ndarray of shape (n_samples, ``*grid_shape``)

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications",
           doctoral dissertation.
        """
        check_is_fitted(self)
        t = self._check_time(t)
        if (
            isinstance(n_samples, (bool, np.bool_))
            or not isinstance(n_samples, Integral)
            or n_samples < 1
        ):
            raise ValueError(f"n_samples must be a positive int; got {n_samples!r}.")
        n_sites = self.scan_fields_[0].size
        # the draws, their correlated copy and the result: three (n_samples,
        # n_sites) arrays at the peak
        check_memory(
            8.0 * 3.0 * n_samples * n_sites,
            f"n_samples={n_samples} fields of {n_sites} sites",
            "draw fewer n_samples at a time",
        )
        rng = check_random_state(random_state)
        mean, var = self._field_moments(t)
        if self._blocks is not None and t >= self.scan_times_[-1]:
            d = t - self.scan_times_[-1]
            out = np.broadcast_to(mean.ravel(), (n_samples, mean.size)).copy()
            for idx, (p_last, q) in zip(self._blocks.index, self._blocks.cov):
                cov = p_last + d**2 * q
                w, v = np.linalg.eigh(0.5 * (cov + cov.T))
                root = v * np.sqrt(np.clip(w, 0.0, None))
                out[:, idx] += rng.standard_normal((n_samples, len(idx))) @ root.T
            return out.reshape((n_samples,) + self._grid.shape)
        z = rng.standard_normal((n_samples,) + self._grid.shape)
        length_scales = unpack(self._theta, len(self._grid.shape))[2]
        for r, ax in enumerate(self._grid.axes_unit):
            corr = np.exp(-0.5 * (np.subtract.outer(ax, ax) / length_scales[r]) ** 2)
            w, v = np.linalg.eigh(corr)
            root = v * np.sqrt(np.clip(w, 0.0, None))
            root /= np.linalg.norm(root, axis=1, keepdims=True)
            z = np.moveaxis(np.tensordot(root, z, axes=([1], [r + 1])), 0, r + 1)
        return mean + np.sqrt(var) * z

    def sample_surfaces(
        self, t, n_samples=100, *, n_points=None, random_state=None, postprocess=True
    ):
        """Surface point clouds of sampled fields: the confidence region of Fig. 4.6.

        Signed field: the points of the mean surface at ``t`` moved along the
        field's gradient by each draw's deviation from the mean field there
        (one Newton step from the mean surface, the linearisation of the
        level set). Unsigned field: Appendix B's extraction of each draw.

        Parameters
        ----------
        t : float
            Time.
        n_samples : int, default=100
            Number of realisations.
        n_points : int or None, default=None
            Points per surface (signed field), as in :meth:`predict_point_cloud`.
        random_state : int, RandomState instance or None, default=None
            Seed of the draws.
        postprocess : bool, default=True
            Apply the per-slice post-processing of Appendix B (unsigned field).

        Returns
        -------
        surfaces : list of ndarray of shape (n_points_i, n_features - 1)
        """
        fields = self.sample_fields(t, n_samples, random_state=random_state)
        return self._pipeline.sample_surfaces(self, t, fields, n_points, postprocess)

    def surface_velocity(self, t, *, eps=1e-3):
        """Velocity of the moving surface ``dx/dt`` on the grid by (4.11).

        ``dx/dt = -A(x) grad f / (|grad f|^2 + (eps max|grad f|)^2)``: the
        minimum-norm solution of ``grad f . dx/dt + A = 0``, regularised where
        the gradient vanishes.

        Parameters
        ----------
        t : float
            Time.
        eps : float, default=1e-3
            Relative regularisation of the gradient norm (finite, >= 0).

        Returns
        -------
        velocity : ndarray of shape (``*grid_shape``, n_features - 1)
        """
        if isinstance(eps, (bool, np.bool_)) or not isinstance(eps, Real):
            raise TypeError(f"eps must be a finite number >= 0; got {eps!r}.")
        if not (np.isfinite(eps) and eps >= 0):
            raise ValueError(f"eps must be a finite number >= 0; got {eps!r}.")
        mean = self._field_moments(t)[0]
        grads = np.gradient(mean, *self._spacing())
        if len(self._grid.shape) == 1:
            grads = [grads]
        grad = np.stack(grads, axis=-1)
        norm2 = np.sum(grad**2, axis=-1)
        with np.errstate(over="ignore"):
            reg = (eps * np.sqrt(norm2.max())) ** 2 + 1e-300
        return -(self.growth_rate_ / (norm2 + reg))[..., None] * grad

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = False
        # the field lives on a coarse grid of the data's bounding box: arbitrary
        # regression targets in many dimensions are not what it is built for
        tags.regressor_tags.poor_score = True
        return tags
