"""Dynamic Gaussian-process implicit surfaces (seed chapter 4, Appendices A and B)."""

import itertools
import os
import warnings
from numbers import Integral, Real

import numpy as np
from joblib import Parallel, delayed, effective_n_jobs
from scipy.spatial import cKDTree
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..filtering._linear_gaussian import em_block, em_diagonal, kalman_smooth_diagonal
from ..utils._fit import FittedSettingsMixin, fit_context
from ..utils._memory import check_memory
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._threadpool import single_threaded_blas
from ..utils._validation import validate_data
from ._dgpis_field import ScanFields, median_spacing, signed_observations
from ._dgpis_growth import drift_statistics, shrunk_growth_rate
from ._dgpis_local_field import scan_field
from ._spatiotemporal import (
    SpatioTemporalGP,
    fit_hyperparameters,
    log_marginal_likelihood,
    unpack,
)
from ._surface_extraction import (
    boundary_mask,
    candidate_thresholds,
    extract_level_set,
    matching_threshold,
    multilinear,
    postprocess_slices,
    training_threshold,
)

__all__ = ["DGPISRegressor"]

_MAX_SITES = 5_000_000
# the grid chosen from the data has at most about this many sites (40^3)
_AUTO_SITES = 64_000
# the joint spatio-temporal GP (step 2 of fit) is dense; the signed field uses it
# only for predict_gp_field, the "st_gp" baseline and sample_fields
_MAX_JOINT_POINTS = 2000
# spatial extents (data units) whose squares float64 holds with room for sums
_MAX_EXTENT = 1e150
# field values, the prior mean and the scan times: their squares, variances and
# squared horizons must stay representable through the Kalman smoother
_MAX_VALUE = 1e100
_MAX_TIME_SPAN = 1e100
_MIN_TIME_GAP = 1e-100
# hyperparameters in field units and in unit coordinates (squares representable)
_HYPER_RANGE = (1e-150, 1e150)

#: default hyperparameter bounds per field: sigma_f and sigma_eps in field
#: units, sigma_t in median scan gaps, length scales in fractions of the
#: padded extent. The signed field's are wide (the optimum is interior on the
#: simulated cohort); the unsigned field's are the narrow ones it needs.
_DEFAULT_BOUNDS = {
    "signed": {
        "signal_std_bounds": (1e-2, 1e3),
        "time_scale_bounds": (1e-2, 1e3),
        "length_scale_bounds": (1e-3, 2.0),
        "noise_std_bounds": (1e-4, 1e2),
    },
    "unsigned": {
        "signal_std_bounds": (0.1, 3.0),
        "time_scale_bounds": (0.05, 0.5),
        "length_scale_bounds": (0.01, 0.1),
        "noise_std_bounds": (1e-3, 0.3),
    },
}


def _warn_at_bounds(theta, log_bounds, n_dims):
    """ConvergenceWarning naming each hyperparameter that ends at a bound."""
    names = (
        ["signal_std", "time_scale"]
        + [f"length_scales[{r}]" for r in range(n_dims)]
        + ["noise_std"]
    )
    bound_names = (
        ["signal_std_bounds", "time_scale_bounds"]
        + ["length_scale_bounds"] * n_dims
        + ["noise_std_bounds"]
    )
    for name, bname, value, (lo, hi) in zip(names, bound_names, theta, log_bounds):
        for side, edge in (("lower", lo), ("upper", hi)):
            if abs(value - edge) < 1e-2 and hi > lo:
                warnings.warn(
                    f"The optimal value of {name} is close to its {side} bound "
                    f"(log value {value:.3g}); the likelihood optimum lies beyond "
                    f"it. Widen {bname}.",
                    ConvergenceWarning,
                    stacklevel=5,
                )


def _is_numeric(value):
    """True for a real number or an array-like of real numbers (bools excluded)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return False
    return arr.dtype.kind in "iuf"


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


def _robust_std(values):
    """Standard deviation that neither overflows nor underflows (0 for constants)."""
    values = np.asarray(values, dtype=float)
    peak = float(np.max(np.abs(values), initial=0.0))
    if peak == 0.0:
        return 0.0
    return peak * float(np.std(values / peak))


def _n_workers(n_jobs, n_tasks):
    """Workers for ``n_tasks`` tasks: joblib's count, at most the CPUs and the tasks."""
    cap = max(1, min(int(n_tasks), os.cpu_count() or 1))
    return max(1, min(effective_n_jobs(n_jobs), cap))


def _assign_scans(time, n_bins):
    """Scan time of each row: its distinct time, or the mean of its time-quantile bin.

    With at least as many bins as rows every distinct time has a bin of its own
    (the quantile edges then separate consecutive distinct times), so that case
    is the distinct times, without building the edges.
    """
    if n_bins is None or n_bins >= len(time):
        return np.unique(time, return_inverse=True)
    edges = np.quantile(time, np.linspace(0.0, 1.0, n_bins + 1))
    labels = np.clip(np.searchsorted(edges, time, side="right") - 1, 0, n_bins - 1)
    _, inverse = np.unique(labels, return_inverse=True)
    scan_times = np.array([time[inverse == k].mean() for k in range(inverse.max() + 1)])
    return scan_times, inverse


def _blocks(shape, size):
    """Flat site indices of the contiguous sub-grid blocks (sizes may differ at edges)."""
    ranges = [
        [np.arange(s, min(s + b, n)) for s in range(0, n, b)]
        for n, b in zip(shape, size)
    ]
    out = []
    for parts in itertools.product(*ranges):
        mesh = np.meshgrid(*parts, indexing="ij")
        out.append(np.ravel_multi_index([g.ravel() for g in mesh], shape))
    return out


def _fit_block_batch(gp, axes, blocks, taus, times, prior_mean, factor, options):
    """GP moments (4.5) and block EM (Appendix A) for a batch of equal-size blocks."""
    means, covs, priors = [], [], []
    for idx in blocks:
        m, c, p = gp.block_moments(axes, idx, taus)
        means.append(m)
        covs.append(c)
        priors.append(p)
    means, covs, priors = np.array(means), np.array(covs), np.array(priors)
    m = means.shape[-1]
    if len(times) < 2:
        sm = means
        res = None
        a = np.zeros((len(blocks), m))
        q = priors.copy()
        sc = np.diagonal(covs, axis1=-2, axis2=-1)
        pair = np.zeros_like(sc)
        last_cov = covs[:, -1]
        history = [0.0]
    else:
        # the block smoother runs on one BLAS thread; the shared, counted limit
        # restores the process's limits when the last concurrent fit leaves
        with single_threaded_blas():
            res = em_block(
                means,
                covs,
                times,
                initial_mean=np.full((len(blocks), m), prior_mean),
                initial_cov=factor * priors,
                **options,
            )
        s = res.smoother
        a, q, sm = res.growth_rate, res.process_cov, s.smoothed_means
        sc = np.diagonal(s.smoothed_covs, axis1=-2, axis2=-1)
        pair = np.diagonal(s.pairwise_covs, axis1=-2, axis2=-1)
        last_cov = s.smoothed_covs[:, -1]
        history = res.log_likelihood
    return dict(
        gp_means=means,
        gp_vars=np.diagonal(covs, axis1=-2, axis2=-1),
        growth=a,
        process_cov=q,
        smoothed_means=sm,
        smoothed_vars=sc,
        pairwise=pair,
        last_cov=last_cov,
        history=history,
    )


class DGPISRegressor(FittedSettingsMixin, DocLinkMixin, RegressorMixin, BaseEstimator):
    """Dynamic Gaussian-process implicit surfaces for shape growth (seed chapter 4).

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
    forecast_origin="smoothed"`` is the seed's pipeline as written (prior mean
    1, zero-value observations only, Appendix B extraction).

    Parameters
    ----------
    field : {"signed", "unsigned"}, default="signed"
        ``"signed"``: on-surface zeros plus off-surface pseudo-observations
        (eq. (4.7)), prior mean 0, sub-voxel zero level set. ``"unsigned"``:
        the seed's zero-value observations with prior mean 1 and Appendix B's
        threshold extraction.
    growth : {"shrunk", "em", "none"}, default="shrunk"
        Growth rate used by the forecast: ``"shrunk"``, the posterior mean of
        ``A`` under a prior ``N(0, tau^2)`` with ``tau^2`` chosen per site by
        the marginal likelihood pooled over neighbouring sites (see Notes);
        ``"em"``, the EM estimate of Appendix A; ``"none"``, ``A = 0``.
    forecast_origin : {"scan", "smoothed"}, default="scan"
        State that (4.10) extrapolates from: ``"scan"``, each scan's own GP
        field (the last one for forecasts); ``"smoothed"``, the Kalman
        smoothed states (the seed).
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
        the signed field and the seed's 1 for the unsigned one.
    covariance : {"diag", "block"}, default="diag"
        ``"diag"``: independent sites, one vectorised smoother over the whole
        grid; ``"block"``: full covariances inside contiguous sub-grid blocks
        (the seed's distributed scheme), with the GP posterior covariance of the
        block as ``Sigma_v(t)`` and its prior covariance as ``Sigma_0``.
    block_size : int or tuple of int, default=5
        Sites per block side for ``covariance="block"`` (5 gives 8^3 blocks
        on a 40^3 grid).
    n_jobs : int or None, default=None
        Parallel jobs (joblib's convention; None is 1 unless a
        ``parallel_backend`` context says otherwise): threads over the scans'
        fields (signed field), and processes over block batches
        (``covariance="block"``). At most ``os.cpu_count()`` workers run, and
        no more than there are tasks.
    last_k_scans : int or None, default=None
        Train on the last ``k`` scans only (the seed's "Last-3"); None uses all.
    n_time_bins : int or None, default=None
        None: every distinct value of the last column is a scan. An int groups
        the rows into that many time-quantile bins (for continuous times); with
        at least as many bins as rows every distinct time is a scan, as with
        None.
    n_subsample : int, default=400
        Observations used to fit the hyperparameters by maximum likelihood.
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
        EM iterations (the seed's Fig. 4.3 converges in about 10).
    tol : float, default=1e-6
        EM stops when the mean per-site log-likelihood gains less than this.
    n_thresholds : int, default=40
        Candidate thresholds for the surface extraction (Appendix B).
    test_threshold : {"train", "jaccard"}, default="train"
        Threshold of a predicted field: ``"train"`` keeps the training
        threshold (the level set then moves with ``A``); ``"jaccard"`` is the
        seed's Appendix B rule, matching the training site pattern (see Notes).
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
        units, the seed's order (section 4.2.2; Table 4.2 column ``Phi_i``):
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
    * Unsigned field: hyperparameters are fitted on ``n_subsample`` points with bounds relative
      to the data extent: with zero-value observations and free bounds the
      signal variance and the length scales run away and spurious surfaces
      appear; the prior mean 1 and bounded length scales prevent it.
    * The M-step uses the exact maximiser ``A = mean_t E[f_t - f_{t-1}] / Delta_t``
      (the seed's (5a) weights by ``Delta_t^4``, a slip in its derivation; they
      agree for equal gaps).
    * ``Sigma_0`` is diffuse by default (100 times the GP prior): the first
      observation ``y(x, t_1)`` is a GP posterior that already contains the
      prior, so the seed's ``Sigma_0 = K`` counts the prior twice and pulls the
      first state towards 1 far from the data (on a growing sphere this
      inflated the fitted surface speed by 40%; with the diffuse start the
      error was 14%).
    * Test threshold: the seed's Jaccard matching picks the threshold whose
      site pattern is most like the last training one, which undoes the
      predicted growth (on a sphere growing 0.1 per unit time the predicted
      radius stayed at the last scan's); ``test_threshold="train"`` keeps
      the training threshold and follows the growth.
    * Between scans the field is the linear interpolation of the smoothed
      states (exact under (4.8), where one noise draw acts per gap); after the
      last scan (4.10) applies, so the variance grows with the horizon squared;
      before the first scan the same extrapolation runs backwards.
    * ``predict`` interpolates the grid multilinearly (std: the square root of
      the interpolated variance); points outside the grid are clamped to it.
    * Appendix B: the field is negative inside the object (seed Fig. 4.2), so
      ``{f <= lambda}`` is a solid and its boundary sites are the surface. The
      training threshold minimises the Hausdorff distance of that boundary to
      the last scan's points (without the slice post-processing, for speed);
      with ``test_threshold="jaccard"`` the test threshold maximises the
      Jaccard index with the training pattern (the seed writes "lowest", but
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
    length scale where the length scales are long), so memory stays bounded.
    Measured on 2 cores (``docs/benchmarks.md``): 3 scans x 1,000 points with the
    defaults about 2 s; a patient of 6 scans x 2,000 points on a 40^3 grid with
    ``max_points=600`` 16 s; the seed's pipeline on the same data 49 s. With
    10,000 points per scan and ``max_points=10_000``
    (``benchmarks/bench_dgpis_large.py``) the fit and forecast take 11-52 s on
    8 simulated patients with ``n_jobs=2`` (12-66 s with ``n_jobs=None``), the
    longest where the length scales are short (cohort P2 and P6: 50-75 exact
    cells per scan), and are more accurate than ``max_points=600`` on all 8.
    The sizes the parameters set (the grid's fields, the blocks' covariances,
    the likelihood subsample, the joint GP, the candidate thresholds, and the
    draws of :meth:`sample_fields`) are estimated first and refused above the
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
    Seed dissertation, chapter 4: eqs. (4.5), (4.6), (4.8)-(4.11), Fig. 4.1,
    Table 4.2; Appendix A (Algorithm 4, (5a)-(5b)); Appendix B.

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
    >>> model = DGPISRegressor(grid_shape=12, max_iter=5, n_subsample=100,
    ...                        max_points=300, random_state=0).fit(X)
    >>> mean, var = model.predict_field(3.0)
    >>> mean.shape
    (12, 12, 12)
    >>> bool(var.mean() > model.predict_field(2.0)[1].mean())
    True
    """

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {
        "_options": lambda self: {
            "test_threshold": self.test_threshold,
            "n_thresholds": int(self.n_thresholds),
            "slice_axis": self.slice_axis,
            "chunk_size": int(self.chunk_size),
        }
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
        "n_jobs": [Integral, None],
        "last_k_scans": [Interval(Integral, 2, None, closed="left"), None],
        "n_time_bins": [Interval(Integral, 1, None, closed="left"), None],
        "n_subsample": [Interval(Integral, 1, None, closed="left")],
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
        n_subsample=400,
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
        self.n_subsample = n_subsample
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
            "n_subsample",
            "max_points",
            "n_jobs",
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
        bad = ~(extent <= _MAX_EXTENT)
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"X[:, {j}] spans {extent[j]:.3g}: squared distances between the "
                "points must be finite in float64, which needs the spatial columns "
                f"of X to span at most {_MAX_EXTENT:g}; rescale the coordinates "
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
        rng = check_random_state(self.random_state)
        n_dims = X.shape[1] - 1
        self._signed = self.field == "signed"
        self._prior = self._prior_mean()
        # what the output methods use, fixed at fit (set_params changes nothing
        # until the next fit)
        self._options = {
            "test_threshold": self.test_threshold,
            "n_thresholds": int(self.n_thresholds),
            "slice_axis": self.slice_axis,
            "chunk_size": int(self.chunk_size),
        }
        check_memory(
            8.0 * 4 * self.n_thresholds,
            f"the n_thresholds={self.n_thresholds} candidate thresholds",
            "lower n_thresholds (the default is 40)",
        )
        log_bounds = self._log_bounds(n_dims)
        if self.grid_shape is not None:
            shape = self._per_axis(self.grid_shape, "grid_shape", n_dims, 2)
            n_sites = int(np.prod(shape, dtype=float))
            if n_sites > _MAX_SITES:
                raise ValueError(
                    f"the grid has {n_sites} sites (grid_shape={shape}); reduce "
                    f"grid_shape to at most {_MAX_SITES} sites."
                )
        space, time, y, scan_times, scan_of_row = self._select_scans(X, y)
        n_scans = len(scan_times)
        self._check_scan_times(scan_times)
        self.scan_times_ = scan_times
        self._set_box(space, scan_times)
        self._log(f"{len(y)} observations, {n_scans} scans")
        obs = self._observations(space, time, y, scan_of_row, rng)

        # 1. hyperparameters by bounded maximum likelihood on a subsample
        theta = self._fit_theta(obs, log_bounds, n_dims, rng)
        sf, st, ls, sn = unpack(theta, n_dims)
        self._log(f"hyperparameters {self.hyperparameters_}")
        shape = self._grid(n_dims, ls)
        n_sites = int(np.prod(shape))
        self._check_grid_memory(n_sites, n_scans, len(obs[2]))

        # 2. the joint spatio-temporal GP (4.5)-(4.6) on max_points observations
        # choice without replacement permutes all rows whatever the size: the
        # cap leaves every later draw of rng unchanged
        post = rng.choice(len(obs[2]), self._joint_points(len(obs[2])), replace=False)
        gp = SpatioTemporalGP(
            obs[0][post], obs[1][post], obs[2][post], theta, self._prior
        )
        self._gp = gp
        taus = (scan_times - self._t0) / self._span
        if self._signed:
            # one field per scan, independent: threads share the observations,
            # and the Cholesky factorisations release the GIL
            fields = ScanFields(
                Parallel(n_jobs=_n_workers(self.n_jobs, n_scans), prefer="threads")(
                    delayed(scan_field)(
                        obs[0][obs[3] == k], obs[2][obs[3] == k], sf, ls, sn, 0.0
                    )
                    for k in range(n_scans)
                )
            )
            self._scan_gp = fields.fields
        else:
            fields, self._scan_gp = gp, None

        # 3. growth model (4.8)-(4.9) by Kalman smoother + EM (Appendix A)
        em_options = dict(n_iter=self.max_iter, tol=self.tol)
        if self.covariance == "diag":
            gp_means, gp_vars = self._scan_moments(fields, taus)
            self._log("fields on the grid done; EM ...")
            growth, qvar, sm, sv, pair, history, n_iter = self._em_diag(
                gp_means, gp_vars, scan_times, sf, em_options
            )
            self._block_index, self._block_cov = None, None
        else:
            gp_means, gp_vars, growth, qvar, sm, sv, pair, history, n_iter = (
                self._fit_blocks(fields, taus, scan_times, em_options, n_sites)
            )
        self.scan_fields_ = gp_means.reshape((n_scans,) + shape)
        self.scan_variances_ = gp_vars.reshape((n_scans,) + shape)
        self.em_log_likelihood_ = [float(v) for v in history]
        self.n_iter_ = int(n_iter)
        self._log(f"EM: {self.n_iter_} iterations")

        # 4. the growth rate used for forecasts
        self.em_growth_rate_ = growth.reshape(shape)
        growth, gvar, sm, sv, pair = self._growth(
            gp_means, gp_vars, scan_times, growth, qvar, sm, sv, pair, sf
        )
        self.growth_rate_ = growth.reshape(shape)
        self.growth_rate_var_ = gvar.reshape(shape)
        self.process_var_ = qvar.reshape(shape)
        if self.forecast_origin == "scan":
            # each scan's own field is the state: (4.10) starts from the last
            # scan's reconstruction, not from the smoothed state (see Notes)
            sm, sv, pair = gp_means, gp_vars, np.zeros_like(gp_vars)
        self._sm, self._sv, self._pair = sm, sv, pair

        # 5. surface level: 0 for the signed field, Appendix B's threshold otherwise
        last = scan_of_row == n_scans - 1
        on_surface = last & (y == 0)
        pts = space[on_surface] if np.any(on_surface) else space[last]
        if self._signed:
            self.threshold_ = 0.0
        else:
            field_last = sm[-1]
            cands = candidate_thresholds(field_last, self._prior, self.n_thresholds)
            self.threshold_, _ = training_threshold(
                field_last,
                self._sites(),
                shape,
                pts,
                cands,
                rng=np.random.default_rng(0),
            )
        self._seed = int(rng.randint(np.iinfo(np.int32).max))
        return self

    # ------------------------------------------------------------------ #
    # fit steps                                                            #
    # ------------------------------------------------------------------ #

    def _joint_points(self, n_obs):
        """Observations of the joint spatio-temporal GP (step 2 of fit)."""
        cap = (
            min(self.max_points, _MAX_JOINT_POINTS) if self._signed else self.max_points
        )
        return int(min(n_obs, cap))

    def _check_grid_memory(self, n_sites, n_scans, n_obs):
        """Refuse grid, block, chunk and joint-GP sizes above the memory budget."""
        shape = self._shape
        check_memory(
            8.0 * n_sites * (16.0 * n_scans + 8.0),
            f"the fields of {n_scans} scans on the grid of {n_sites:.3g} sites "
            f"(grid_shape={shape})",
            "use a coarser grid_shape, or fewer scans (last_k_scans)",
        )
        p = self._joint_points(n_obs)
        check_memory(
            8.0 * 6.0 * p * p,
            f"the joint spatio-temporal GP of {p} observations (max_points="
            f"{self.max_points})",
            "lower max_points",
        )
        if not self._signed:
            chunk = min(self.chunk_size, n_sites)
            check_memory(
                8.0 * 4.0 * chunk * p,
                f"the GP posterior in chunks of chunk_size={self.chunk_size} sites "
                f"against {p} observations",
                "lower chunk_size",
            )
        if self.covariance == "block":
            size = self._per_axis(self.block_size, "block_size", len(shape), 1)
            m = float(np.prod([min(b, n) for b, n in zip(size, shape)]))
            n_blocks = float(np.prod([-(-n // min(b, n)) for b, n in zip(size, shape)]))
            workers = _n_workers(self.n_jobs, -(-n_blocks // 16))
            batch = min(16.0, n_blocks)
            check_memory(
                8.0 * m * m * (8.0 * n_scans * batch * workers + 2.0 * n_blocks),
                f"the block covariances of {m:.3g} sites per block "
                f"(block_size={self.block_size}, {n_scans} scans)",
                "lower block_size (covariances grow with its square)",
            )

    def _prior_mean(self):
        if self.prior_mean is not None:
            return float(self.prior_mean)
        return 0.0 if self.field == "signed" else 1.0

    def _log_bounds(self, n_dims):
        defaults = _DEFAULT_BOUNDS[self.field]

        def get(name):
            value = getattr(self, name)
            return self._bounds(defaults[name] if value is None else value, name)

        return np.vstack(
            [get("signal_std_bounds"), get("time_scale_bounds")]
            + [get("length_scale_bounds")] * n_dims
            + [get("noise_std_bounds")]
        )

    def _select_scans(self, X, y):
        space, time = X[:, :-1], X[:, -1]
        scan_times, scan_of_row = _assign_scans(time, self.n_time_bins)
        if self.last_k_scans is not None and len(scan_times) > self.last_k_scans:
            first = len(scan_times) - self.last_k_scans
            keep = scan_of_row >= first
            space, time, y = space[keep], time[keep], y[keep]
            scan_of_row = scan_of_row[keep] - first
            scan_times = scan_times[first:]
        return space, time, y, scan_times, scan_of_row

    def _set_box(self, space, scan_times):
        """Padded bounding box (scaled coordinates live in [0, 1]) and time unit."""
        lo, hi = space.min(axis=0), space.max(axis=0)
        extent = np.where(hi - lo > 0, hi - lo, 1.0)
        with np.errstate(over="ignore"):
            padded = extent * (1.0 + 2.0 * self.padding)
        if not np.all(padded <= _MAX_EXTENT):
            raise ValueError(
                f"padding={self.padding!r} makes the grid's box span "
                f"{float(np.max(padded)):.3g}, beyond {_MAX_EXTENT:g} (squared "
                "distances overflow); use a padding of a fraction of the extent "
                "(the default is 0.1)."
            )
        if self.offset is not None and self.offset > np.max(padded):
            raise ValueError(
                f"offset={self.offset!r} exceeds the grid's box (largest side "
                f"{float(np.max(padded)):.3g}): the pseudo-observations would lie "
                "outside it; the offset is a distance in the units of X, a few "
                "point spacings."
            )
        self._lo = lo - self.padding * extent
        self._extent = padded
        self._t0 = scan_times[0]
        # time unit of the scaled GP: the median gap between scans
        gaps = np.diff(scan_times)
        span = float(np.median(gaps)) if len(gaps) else 1.0
        self._span = span if span > 0 else 1.0

    def _observations(self, space, time, y, scan_of_row, rng):
        """Scaled positions, times, values and scan of the GP observations.

        ``field="signed"``: per scan, at most ``max_points`` on-surface rows
        (value 0) with their two pseudo-observations ``+-offset`` along the
        outward normals (eq. (4.7)), plus the rows with given non-zero values.
        """
        n_scans = int(scan_of_row.max()) + 1
        counts = np.bincount(scan_of_row, minlength=n_scans)
        self._n_points = int(np.median(counts))
        self._scan_points, self._scan_normals = [], []
        if not self._signed:
            for k in range(n_scans):
                on = (scan_of_row == k) & (y == 0)
                self._scan_points.append(
                    space[on] if on.any() else space[scan_of_row == k]
                )
            self.offset_ = None
            u = (space - self._lo) / self._extent
            return u, (time - self._t0) / self._span, y, scan_of_row
        offsets = [
            median_spacing(space[(scan_of_row == k) & (y == 0)]) for k in range(n_scans)
        ]
        positive = [o for o in offsets if o > 0]
        if self.offset is not None:
            self.offset_ = float(self.offset)
        else:
            base = float(np.median(positive)) if positive else 0.0
            self.offset_ = (
                2.0 * base if base > 0 else 0.05 * float(np.max(self._extent))
            )
        xs, ts, ys, ks = [], [], [], []
        scan_times = self.scan_times_
        for k in range(n_scans):
            rows = scan_of_row == k
            on = np.flatnonzero(rows & (y == 0))
            off = np.flatnonzero(rows & (y != 0))
            sub = on
            if len(on) > self.max_points:
                sub = np.sort(rng.choice(on, self.max_points, replace=False))
            self._scan_points.append(space[sub] if len(sub) else space[rows])
            # normals from every on-surface point of the scan, then the subsample
            pts, vals, src, normals = signed_observations(space[on], self.offset_)
            self._scan_normals.append(
                None if normals is None else normals[np.searchsorted(on, sub)]
            )
            if len(sub) < len(on):
                keep = np.zeros(len(on), dtype=bool)
                keep[np.searchsorted(on, sub)] = True
                pts, vals = pts[keep[src]], vals[keep[src]]
            pts = np.vstack([pts, space[off]])
            vals = np.concatenate([vals, y[off]])
            xs.append((pts - self._lo) / self._extent)
            ts.append(np.full(len(vals), (scan_times[k] - self._t0) / self._span))
            ys.append(vals)
            ks.append(np.full(len(vals), k))
        return np.vstack(xs), np.concatenate(ts), np.concatenate(ys), np.concatenate(ks)

    def _fit_theta(self, obs, log_bounds, n_dims, rng):
        u, tau, y, _ = obs
        n_sub = min(len(y), self.n_subsample)
        check_memory(
            8.0 * 10.0 * n_sub * n_sub,
            f"the likelihood of n_subsample={n_sub} observations",
            "lower n_subsample",
        )
        sub = rng.choice(len(y), n_sub, replace=False)
        theta0 = self._initial_theta(log_bounds, n_dims, y[sub])
        if self.optimizer is None:
            theta = theta0
        else:
            # a second start in the middle of the bounds: the likelihood has a
            # plateau where the scans decorrelate (sigma_t below the gaps) and
            # an all-noise optimum (tiny length scales); the data-scaled start
            # avoids both, the second guards it (the higher optimum is kept)
            extra = []
            if not self.hyperparameters:
                extra.append(self._initial_theta(log_bounds, n_dims, None))
            theta, _ = fit_hyperparameters(
                u[sub],
                tau[sub],
                y[sub],
                self._prior,
                theta0,
                log_bounds,
                self.n_restarts_optimizer,
                rng,
                extra_starts=extra,
            )
            _warn_at_bounds(theta, log_bounds, n_dims)
        self.log_marginal_likelihood_value_ = float(
            log_marginal_likelihood(theta, u[sub], tau[sub], y[sub], self._prior)
        )
        sf, st, ls, sn = unpack(theta, n_dims)
        self._theta = theta
        # the seed's order (sigma_f, sigma_t, sigma_1..sigma_d, sigma_eps)
        self.hyperparameters_ = np.r_[
            float(sf), float(st * self._span), ls * self._extent, float(sn)
        ]
        return theta

    def _grid(self, n_dims, length_scales):
        """Grid shape: ``grid_shape``, or spacing half the shortest length scale."""
        if self.grid_shape is not None:
            shape = self._per_axis(self.grid_shape, "grid_shape", n_dims, 2)
        else:
            h = 0.5 * float(np.min(length_scales * self._extent))
            h = max(h, float(np.prod(self._extent) / _AUTO_SITES) ** (1.0 / n_dims))
            shape = tuple(int(max(4, np.ceil(e / h) + 1)) for e in self._extent)
        self._shape = shape
        self._axes_unit = [np.linspace(0.0, 1.0, n) for n in shape]
        self.grid_ = tuple(
            self._lo[r] + self._axes_unit[r] * self._extent[r] for r in range(n_dims)
        )
        return shape

    def _scan_moments(self, fields, taus):
        """Field means and variances on the grid at every scan, shape (T, n_sites)."""
        if not self._signed:
            return fields.grid_moments(self._axes_unit, taus, self.chunk_size)
        means = np.array([f.grid_mean(self._axes_unit) for f in fields.fields])
        # the variance varies on the length scales: computed on a grid twice
        # as coarse per axis (where that has >= 4 sites) and interpolated
        coarse = [
            np.linspace(0.0, 1.0, (n + 1) // 2) if n >= 8 else ax
            for n, ax in zip(self._shape, self._axes_unit)
        ]
        mesh = np.meshgrid(*coarse, indexing="ij")
        sites_c = np.column_stack([g.ravel() for g in mesh])
        shape_c = tuple(len(a) for a in coarse)
        sites = self._sites_unit()
        variances = np.array(
            [
                multilinear(f.local_variance(sites_c).reshape(shape_c), sites)
                for f in fields.fields
            ]
        )
        return means, variances

    def _em_diag(self, gp_means, gp_vars, scan_times, sf, em_options):
        n_sites = gp_means.shape[1]
        if len(scan_times) >= 2:
            res = em_diagonal(
                gp_means,
                gp_vars,
                scan_times,
                initial_mean=self._prior,
                initial_var=self.initial_var_factor * sf**2,
                verbose=max(self.verbose - 1, 0),
                **em_options,
            )
            s = res.smoother
            return (
                res.growth_rate,
                res.process_var,
                s.smoothed_means,
                s.smoothed_vars,
                s.pairwise_covs,
                res.log_likelihood,
                res.n_iter,
            )
        qvar = np.full(n_sites, sf**2)
        s = kalman_smooth_diagonal(
            gp_means, gp_vars, scan_times, 0.0, qvar, self._prior, sf**2
        )
        return (
            np.zeros(n_sites),
            qvar,
            s.smoothed_means,
            s.smoothed_vars,
            s.pairwise_covs,
            [float(s.log_likelihood.sum())],
            0,
        )

    def _growth(self, y, r, times, growth, qvar, sm, sv, pair, sf):
        """``A`` for the forecasts: EM's, shrunk by its posterior, or 0."""
        zero = np.zeros_like(growth)
        if self.growth == "em" or len(times) < 2:
            return growth, zero, sm, sv, pair
        if self.growth == "shrunk":
            a, b = drift_statistics(y, r, times, qvar)
            growth, gvar, _ = shrunk_growth_rate(a, b, self._shape)
        else:  # "none"
            growth, gvar = zero, zero
        if self.covariance == "diag":
            s = kalman_smooth_diagonal(
                y, r, times, growth, qvar, self._prior, self.initial_var_factor * sf**2
            )
            sm, sv, pair = s.smoothed_means, s.smoothed_vars, s.pairwise_covs
        return growth, gvar, sm, sv, pair

    def _initial_theta(self, log_bounds, n_dims, y=None):
        """Starting log hyperparameters (clipped to the bounds when optimising).

        With ``y`` (the likelihood subsample) the defaults are scaled to the
        data: ``sigma_f`` the standard deviation of ``y`` about the prior mean,
        ``sigma_eps`` a tenth of it, ``sigma_t`` ten median scan gaps and the
        length scales a tenth of the padded extent. Without ``y`` (or when
        ``y`` is constant, as the unsigned field's zero-value observations
        are): ``sigma_f = 1``, ``sigma_eps = 0.05`` and the middle of the
        bounds.
        """
        init = dict(self.hyperparameters or {})
        unknown = set(init) - {"signal_std", "time_scale", "length_scales", "noise_std"}
        if unknown:
            raise ValueError(f"unknown keys in hyperparameters: {sorted(unknown)}.")
        for key, value in init.items():
            arr = np.asarray(value, dtype=float) if _is_numeric(value) else None
            if arr is None or not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
                raise ValueError(
                    f"hyperparameters[{key!r}] must be positive and finite; "
                    f"got {value!r}."
                )
            if key == "length_scales":
                if arr.ndim > 1 or arr.size not in (1, n_dims):
                    raise ValueError(
                        "hyperparameters['length_scales'] must be a float or hold "
                        f"one value per spatial axis ({n_dims}); got {value!r}."
                    )
            elif arr.ndim != 0:
                raise ValueError(
                    f"hyperparameters[{key!r}] must be a float; got {value!r}."
                )
        mid = log_bounds.mean(axis=1)
        theta = np.array(
            [np.log(1.0), mid[1]] + list(mid[2 : 2 + n_dims]) + [np.log(0.05)]
        )
        spread = 0.0 if y is None else _robust_std(np.asarray(y) - self._prior)
        if spread > 0:
            theta = np.array(
                [np.log(spread), np.log(10.0)]
                + [np.log(0.1)] * n_dims
                + [np.log(0.1 * spread)]
            )
        if "signal_std" in init:
            theta[0] = np.log(init["signal_std"])
        if "time_scale" in init:
            theta[1] = np.log(init["time_scale"] / self._span)
        if "length_scales" in init:
            ls = np.broadcast_to(np.asarray(init["length_scales"], float), (n_dims,))
            theta[2 : 2 + n_dims] = np.log(ls / self._extent)
        if "noise_std" in init:
            theta[-1] = np.log(init["noise_std"])
        lo, hi = np.log(_HYPER_RANGE)
        given = {"signal_std": [0], "time_scale": [1], "noise_std": [len(theta) - 1]}
        given["length_scales"] = list(range(2, 2 + n_dims))
        for key in init:
            if not np.all((theta[given[key]] >= lo) & (theta[given[key]] <= hi)):
                raise ValueError(
                    f"hyperparameters[{key!r}] = {init[key]!r} is out of range: "
                    "its square (for time_scale and length_scales, relative to the "
                    "scan gaps and the padded extent) must be representable, within "
                    f"[{_HYPER_RANGE[0]:g}, {_HYPER_RANGE[1]:g}]."
                )
        if not np.all(np.isfinite(theta)):
            raise ValueError("hyperparameters must be positive and finite.")
        if self.optimizer is not None:
            theta = np.clip(theta, log_bounds[:, 0], log_bounds[:, 1])
        return theta

    def _fit_blocks(self, gp, taus, scan_times, em_options, n_sites):
        shape = self._shape
        size = self._per_axis(self.block_size, "block_size", len(shape), 1)
        blocks = _blocks(shape, size)
        by_size = {}
        for b in blocks:
            by_size.setdefault(len(b), []).append(b)
        batches = []
        for group in by_size.values():
            for start in range(0, len(group), 16):
                batches.append(group[start : start + 16])
        self._log(f"{len(blocks)} blocks in {len(batches)} batches")
        results = Parallel(n_jobs=_n_workers(self.n_jobs, len(batches)))(
            delayed(_fit_block_batch)(
                gp,
                self._axes_unit,
                batch,
                taus,
                scan_times,
                self._prior,
                self.initial_var_factor,
                em_options,
            )
            for batch in batches
        )
        n_scans = len(scan_times)
        gp_means, gp_vars = np.empty((n_scans, n_sites)), np.empty((n_scans, n_sites))
        sm, sv, pair = (np.empty((n_scans, n_sites)) for _ in range(3))
        growth, qvar = np.empty(n_sites), np.empty(n_sites)
        block_index, block_cov = [], []
        n_hist = max(len(r["history"]) for r in results)
        history = np.zeros(n_hist)
        for batch, r in zip(batches, results):
            h = np.asarray(r["history"], dtype=float)
            history += np.concatenate([h, np.full(n_hist - len(h), h[-1])])
            for k, idx in enumerate(batch):
                gp_means[:, idx], gp_vars[:, idx] = r["gp_means"][k], r["gp_vars"][k]
                sm[:, idx], sv[:, idx] = r["smoothed_means"][k], r["smoothed_vars"][k]
                pair[:, idx] = r["pairwise"][k]
                growth[idx] = r["growth"][k]
                qvar[idx] = np.diag(r["process_cov"][k])
                block_index.append(idx)
                block_cov.append((r["last_cov"][k], r["process_cov"][k]))
        self._block_index, self._block_cov = block_index, block_cov
        return gp_means, gp_vars, growth, qvar, sm, sv, pair, history, n_hist - 1

    # ------------------------------------------------------------------ #
    # field at arbitrary times                                             #
    # ------------------------------------------------------------------ #

    def _sites(self):
        mesh = np.meshgrid(*self.grid_, indexing="ij")
        return np.column_stack([g.ravel() for g in mesh])

    def _sites_unit(self):
        mesh = np.meshgrid(*self._axes_unit, indexing="ij")
        return np.column_stack([g.ravel() for g in mesh])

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
            mean[after] = self._sm[-1, s] + d * a[after]
            # (4.10), plus the posterior variance of the (shrunk) growth rate
            qa = q[after] + self.growth_rate_var_.ravel()[s]
            var[after] = self._sv[-1, s] + d**2 * qa
        if np.any(before):
            d = times[0] - t[before]
            s = sites[before]
            mean[before] = self._sm[0, s] - d * a[before]
            qb = q[before] + self.growth_rate_var_.ravel()[s]
            var[before] = self._sv[0, s] + d**2 * qb
        if np.any(inside):
            s, ti = sites[inside], t[inside]
            k = np.clip(np.searchsorted(times, ti, side="right") - 1, 0, len(times) - 2)
            w = (ti - times[k]) / (times[k + 1] - times[k])
            mean[inside] = (1 - w) * self._sm[k, s] + w * self._sm[k + 1, s]
            var[inside] = (
                (1 - w) ** 2 * self._sv[k, s]
                + w**2 * self._sv[k + 1, s]
                + 2 * w * (1 - w) * self._pair[k + 1, s]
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

    def predict_field(self, t):
        """Mean and variance of the field on the grid at time ``t`` ((4.10) after the last scan).

        Parameters
        ----------
        t : float
            Time (in the units of the last column of ``X``).

        Returns
        -------
        mean, var : ndarray of shape grid_shape
        """
        check_is_fitted(self)
        t = self._check_time(t)
        sites = np.arange(int(np.prod(self._shape)))
        with np.errstate(over="ignore", invalid="ignore"):
            mean, var = self._moments(sites, t)
        self._check_moments(mean, var, f"t={t!r}")
        return mean.reshape(self._shape), var.reshape(self._shape)

    def predict_gp_field(self, t):
        """The spatio-temporal GP alone (no dynamics) on the grid at time ``t``.

        The baseline the seed argues against (section 4.2.5): its variance is
        bounded by the prior and its mean relaxes to the prior mean.

        Returns
        -------
        mean, var : ndarray of shape grid_shape
        """
        check_is_fitted(self)
        t = self._check_time(t)
        tau = np.array([(t - self._t0) / self._span])
        chunk = self._options["chunk_size"]
        check_memory(
            8.0 * 4.0 * min(chunk, self.scan_fields_[0].size) * len(self._gp.alpha),
            f"the GP posterior in chunks of chunk_size={chunk} sites",
            "fit with a lower chunk_size",
        )
        mean, var = self._gp.grid_moments(self._axes_unit, tau, chunk)
        return mean.reshape(self._shape), var.reshape(self._shape)

    def _gp_grid_mean(self, t):
        """Mean of :meth:`predict_gp_field` alone (no grid variance)."""
        check_is_fitted(self)
        tau = (self._check_time(t) - self._t0) / self._span
        chunk = self._options["chunk_size"]
        return self._gp.grid_mean(self._axes_unit, tau, chunk).reshape(self._shape)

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
            u = np.clip((space - self._lo) / self._extent, 0.0, 1.0)
            mean, var = self._grid_interp(u, t)
        self._check_moments(mean, var, "a time in X (its last column)")
        if self._signed:
            # the continuous GP mean of the nearest scan plus the grid
            # correction of the growth model (sub-voxel detail of that scan)
            ref = self._ref_scan(t)
            for k in np.unique(ref):
                rows = ref == k
                base = self._scan_gp[k].mean(u[rows])
                grid_base = multilinear(self.scan_fields_[k], u[rows])
                mean[rows] += base - grid_base
        if return_std:
            return mean, np.sqrt(var)
        return mean

    def _grid_interp(self, u, t):
        """Multilinear interpolation of the field moments at rows ``u`` and times ``t``."""
        shape = np.array(self._shape)
        g = u * (shape - 1)
        i0 = np.minimum(np.floor(g).astype(np.int64), shape - 2)
        w = g - i0
        mean = np.zeros(len(u))
        var = np.zeros(len(u))
        for corner in itertools.product((0, 1), repeat=len(shape)):
            c = np.array(corner)
            weight = np.prod(np.where(c == 1, w, 1.0 - w), axis=1)
            flat = np.ravel_multi_index((i0 + c).T, self._shape)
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

    def _test_threshold(self, field_flat):
        if self._options["test_threshold"] == "train":
            return self.threshold_
        cands = candidate_thresholds(
            field_flat, self._prior, self._options["n_thresholds"]
        )
        lam, _ = matching_threshold(self._sm[-1], self.threshold_, field_flat, cands)
        return lam

    def _extract(self, field_flat, threshold, postprocess):
        lam = self._test_threshold(field_flat) if threshold is None else threshold
        sel = boundary_mask(field_flat <= lam, self._shape)
        pts = self._sites()[sel]
        if postprocess and pts.shape[1] == 3 and len(pts):
            slice_axis = self._options["slice_axis"]
            axis = int(np.argmax(self._extent)) if slice_axis is None else slice_axis
            if axis > 2:
                raise ValueError(f"slice_axis must be 0, 1 or 2; got {axis}.")
            pts = postprocess_slices(pts, axis, self._spacing(), self._seed)
        return pts

    def _level_set(self, grid_field, t, n_points, level, *, base=True):
        """Sub-voxel zero level set of ``grid_field - level`` (signed field).

        With ``base`` the field is the continuous GP mean of the scan nearest
        to ``t`` plus the multilinear grid correction ``grid_field - y_k``;
        otherwise ``grid_field`` interpolated alone. Only points within reach
        of that scan's points are kept (``4 * offset_`` plus the largest
        displacement ``|A| * |t - t_k|``): far from the data the field relaxes
        to its prior and its sign carries no information.
        """
        k = int(self._ref_scan(t)[0]) if t is not None else len(self.scan_times_) - 1
        t_ref = self.scan_times_[k] if t is None else t
        corr = grid_field - (self.scan_fields_[k] if base else 0.0)
        scan_gp = self._scan_gp[k]

        def value_fn(u):
            c, gc = multilinear(corr, u, return_grad=True)
            if not base:
                return c - level, gc
            m, g = scan_gp.mean(u, return_grad=True)
            return m + c - level, g + gc

        tree = cKDTree(self._scan_points[k])
        # the largest field speed near the wall (within 2 offsets of the scan)
        near = tree.query(self._sites(), k=1)[0] <= 2.0 * self.offset_
        rate = np.abs(self.growth_rate_.ravel())
        speed = float(np.percentile(rate[near] if near.any() else rate, 99.0))
        reach = 1.5 * self.offset_ + speed * abs(t_ref - self.scan_times_[k])
        normals = self._scan_normals[k]

        def valid(pts, grad):
            # near the scan, and the field rising outwards (not a spurious
            # crossing where the field rings back beyond the data)
            dist, j = tree.query(pts + self._lo, k=1)
            ok = dist <= reach
            if normals is not None:
                ok &= np.einsum("ij,ij->i", grad, normals[j]) > 0
            return ok

        pts, grad = extract_level_set(
            grid_field - level,
            value_fn,
            n_points,
            scale=self._extent,
            valid=valid,
            rng=np.random.default_rng(self._seed),
        )
        return pts + self._lo, grad

    def _check_n_points(self, n_points):
        if n_points is None:
            return self._n_points
        if (
            isinstance(n_points, (bool, np.bool_))
            or not isinstance(n_points, Integral)
            or n_points < 1
        ):
            raise ValueError(f"n_points must be a positive int; got {n_points!r}.")
        return int(n_points)

    def _clip_axial(self, points, t):
        """Clamp points to the axial extent of the scan nearest to ``t`` (signed field).

        Along the long axis (``slice_axis``, or the axis of largest extent) a
        scan covers ``[min, max]`` of its points: a vessel segment's ends are
        where the field of view cuts it, and beyond them the level set is the
        field relaxing to its prior (a dome over each cap). Points beyond are
        moved onto the end planes.
        """
        if len(points) == 0 or points.shape[1] < 2:
            return points
        slice_axis = self._options["slice_axis"]
        axis = int(np.argmax(self._extent)) if slice_axis is None else slice_axis
        if axis >= points.shape[1]:
            raise ValueError(f"slice_axis must be < {points.shape[1]}; got {axis}.")
        k = len(self.scan_times_) - 1 if t is None else int(self._ref_scan(t)[0])
        s = self._scan_points[k][:, axis]
        out = points.copy()
        out[:, axis] = np.clip(out[:, axis], s.min(), s.max())
        return out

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
        """Predicted surface points at time ``t`` (seed section 4.3, Appendix B).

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
        """
        check_is_fitted(self)
        threshold = _check_real(threshold, "threshold", allow_none=True)
        given = field is not None
        if not given:
            if t is None:
                raise TypeError("give a time t or a field.")
            t = self._check_time(t)
            field, _ = self.predict_field(t)
        field = np.asarray(field, dtype=float)
        if field.shape != self._shape:
            raise ValueError(
                f"field must have the grid's shape {self._shape}; got {field.shape}."
            )
        if not np.all(np.isfinite(field)):
            raise ValueError("field contains NaN or infinity.")
        if self._signed:
            n_points = self._check_n_points(n_points)
            level = 0.0 if threshold is None else threshold
            pts = self._level_set(field, t, n_points, level, base=not given)[0]
            return self._clip_axial(pts, t) if clip else pts
        return self._extract(field.ravel(), threshold, postprocess)

    def predict_mesh(self, t, *, level=None, refine=1, largest_component=False):
        """Surface mesh at time ``t`` by marching cubes on the predicted mean field.

        The field is padded by one grid cell of "outside" values before
        marching cubes, so the mesh is closed (watertight up to the
        zero-area faces marching cubes makes) even where the surface meets
        the grid's edge.

        Parameters
        ----------
        t : float
            Time.
        level : float or None, default=None
            Iso-level; None uses 0 (signed field) or the ``test_threshold``
            rule (unsigned, Appendix B).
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
        """
        from importlib.util import find_spec

        if find_spec("skimage") is None:  # pragma: no cover - depends on the install
            raise ImportError(
                "predict_mesh needs scikit-image; install the 'aaa' extra: "
                "pip install 'sklearn_predmodels[aaa]'."
            )
        check_is_fitted(self)
        if len(self._shape) != 3:
            raise ValueError("predict_mesh needs 3 spatial axes (X with 4 columns).")
        if isinstance(refine, bool) or not isinstance(refine, Integral) or refine < 1:
            raise ValueError(f"refine must be an int >= 1; got {refine!r}.")
        level = _check_real(level, "level", allow_none=True)
        if self._signed and refine > 1:
            n_fine = float(np.prod([refine * (n - 1) + 1.0 for n in self._shape]))
            check_memory(
                8.0 * 8.0 * n_fine,
                f"the field on a grid refine={refine} times finer ({n_fine:.3g} sites)",
                "lower refine",
            )
        t = self._check_time(t)
        mean, _ = self.predict_field(t)
        if level is None:
            lam = (
                self.threshold_ if self._signed else self._test_threshold(mean.ravel())
            )
        else:
            lam = level
        if not mean.min() < lam < mean.max():
            raise ValueError(
                f"level {lam} is outside the field's range [{mean.min()}, {mean.max()}]."
            )
        spacing = self._spacing()
        if self._signed and refine > 1:
            mean, spacing = self._fine_field(mean, t, int(refine)), spacing / refine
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
        mesh = trimesh.Trimesh(verts - spacing + self._lo, faces)
        if largest_component:
            parts = mesh.split(only_watertight=False)
            if len(parts) > 1:
                mesh = max(parts, key=lambda m: len(m.faces))
        return mesh

    def _fine_field(self, grid_field, t, refine):
        """The continuous field of :meth:`predict` on a grid ``refine`` times finer."""
        k = int(self._ref_scan(t)[0])
        axes = [np.linspace(0.0, 1.0, refine * (n - 1) + 1) for n in self._shape]
        shape = tuple(len(a) for a in axes)
        base = self._scan_gp[k].grid_mean(axes).reshape(shape)
        corr = grid_field - self.scan_fields_[k]
        # multilinear interpolation of the coarse correction: one linear
        # interpolation matrix (fine x coarse sites) per axis
        for r, ax in enumerate(axes):
            w = np.column_stack(
                [np.interp(ax, self._axes_unit[r], e) for e in np.eye(self._shape[r])]
            )
            corr = np.moveaxis(np.tensordot(w, corr, axes=([1], [r])), 0, r)
        return base + corr

    def sample_fields(self, t, n_samples=100, *, random_state=None):
        """Draw fields at time ``t`` from the predictive distribution (section 4.4.2).

        Parameters
        ----------
        t : float
            Time.
        n_samples : int, default=100
            Number of realisations (the seed uses 100); their memory is checked
            against the memory budget
            (:func:`sklearn_predmodels.utils.memory_budget`) first.
        random_state : int, RandomState instance or None, default=None
            Seed of the draws.

        Returns
        -------
        fields : ndarray of shape (n_samples, ``*grid_shape``)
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
        mean, var = self.predict_field(t)
        if self._block_index is not None and t >= self.scan_times_[-1]:
            d = t - self.scan_times_[-1]
            out = np.broadcast_to(mean.ravel(), (n_samples, mean.size)).copy()
            for idx, (p_last, q) in zip(self._block_index, self._block_cov):
                cov = p_last + d**2 * q
                w, v = np.linalg.eigh(0.5 * (cov + cov.T))
                root = v * np.sqrt(np.clip(w, 0.0, None))
                out[:, idx] += rng.standard_normal((n_samples, len(idx))) @ root.T
            return out.reshape((n_samples,) + self._shape)
        z = rng.standard_normal((n_samples,) + self._shape)
        for r, ax in enumerate(self._axes_unit):
            corr = np.exp(
                -0.5 * (np.subtract.outer(ax, ax) / self._gp.length_scales[r]) ** 2
            )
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
        if not self._signed:
            return [self._extract(f.ravel(), None, postprocess) for f in fields]
        mean, _ = self.predict_field(t)
        pts, grad = self._level_set(mean, t, self._check_n_points(n_points), 0.0)
        u = (pts - self._lo) / self._extent
        g2 = np.maximum(np.sum(grad**2, axis=1), 1e-300)
        out = []
        for f in fields:
            delta = multilinear(f - mean, u)
            out.append(pts - (delta / g2)[:, None] * grad)
        return out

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
        mean, _ = self.predict_field(t)
        grads = np.gradient(mean, *self._spacing())
        if len(self._shape) == 1:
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
