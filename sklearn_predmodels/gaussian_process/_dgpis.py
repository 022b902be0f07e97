"""Dynamic Gaussian-process implicit surfaces (seed chapter 4, Appendices A and B)."""

import itertools
from numbers import Integral, Real

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted, validate_data

from ..filtering._linear_gaussian import em_block, em_diagonal, kalman_smooth_diagonal
from ._spatiotemporal import (
    SpatioTemporalGP,
    fit_hyperparameters,
    log_marginal_likelihood,
    unpack,
)
from ._surface_extraction import (
    boundary_mask,
    candidate_thresholds,
    matching_threshold,
    postprocess_slices,
    training_threshold,
)

__all__ = ["DGPISRegressor"]

_MAX_SITES = 5_000_000


def _is_numeric(value):
    """True for a real number or an array-like of real numbers (bools excluded)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return False
    return arr.dtype.kind in "iuf"


def _assign_scans(time, n_bins):
    """Scan time of each row: its distinct time, or the mean of its time-quantile bin."""
    if n_bins is None:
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


class DGPISRegressor(RegressorMixin, BaseEstimator):
    """Dynamic Gaussian-process implicit surfaces for shape growth (seed chapter 4).

    Surface points ``(x_1..x_d, t)`` are zero-value observations of an implicit
    field ``f(x, t)``. The field is reconstructed by a spatio-temporal GP with the
    separable kernel (4.6) and prior mean 1 on a grid at every scan time (4.5);
    its evolution follows the linear growth model (4.8)-(4.9) whose growth-rate
    field ``A(x)`` and process noise ``Sigma_w`` are fitted by a Kalman smoother
    with EM (Appendix A, Algorithm 4); a future field is predicted by (4.10),
    and surfaces are extracted as in Appendix B.

    Parameters
    ----------
    grid_shape : int or tuple of int, default=40
        Grid sites per spatial axis: one int for every axis (40 gives the
        seed's 40 x 40 x 40 grid for 3-D points), or one int per axis (a tuple
        or a list).
    padding : float, default=0.1
        Fraction of the data extent added on each side of the bounding box.
    prior_mean : float, default=1.0
        Constant prior mean of the field (section 4.2.2).
    covariance : {"diag", "block"}, default="diag"
        ``"diag"``: independent sites, one vectorised smoother over the whole
        grid; ``"block"``: full covariances inside contiguous sub-grid blocks
        (the seed's distributed scheme), with the GP posterior covariance of the
        block as ``Sigma_v(t)`` and its prior covariance as ``Sigma_0``.
    block_size : int or tuple of int, default=5
        Sites per block side for ``covariance="block"`` (5 gives 8^3 blocks
        on a 40^3 grid).
    n_jobs : int or None, default=None
        Parallel jobs over block batches (``covariance="block"``).
    last_k_scans : int or None, default=None
        Train on the last ``k`` scans only (the seed's "Last-3"); None uses all.
    n_time_bins : int or None, default=None
        None: every distinct value of the last column is a scan. An int groups
        the rows into that many time-quantile bins (for continuous times).
    n_subsample : int, default=400
        Observations used to fit the hyperparameters by maximum likelihood.
    max_points : int, default=1000
        Observations conditioned on for the posterior on the grid (a random
        subsample when there are more).
    hyperparameters : dict or None, default=None
        Starting hyperparameters in data units: ``signal_std``, ``time_scale``,
        ``length_scales`` (one per spatial axis) and ``noise_std``; missing keys
        start inside the bounds. With ``optimizer=None`` they are used as given.
    optimizer : {"fmin_l_bfgs_b"} or None, default="fmin_l_bfgs_b"
        Maximum-likelihood optimiser (bounded L-BFGS-B), or None to keep the
        starting hyperparameters.
    n_restarts_optimizer : int, default=0
        Extra random starts of the optimiser.
    signal_std_bounds : tuple of float, default=(0.1, 3.0)
        Bounds on ``sigma_f`` (field units).
    time_scale_bounds : tuple of float, default=(0.05, 0.5)
        Bounds on ``sigma_t`` as multiples of the median gap between scans
        (so that each scan's field is mostly its own; see Notes).
    length_scale_bounds : tuple of float, default=(0.01, 0.1)
        Bounds on ``sigma_1..sigma_d`` as fractions of the padded extent per axis.
    noise_std_bounds : tuple of float, default=(1e-3, 0.3)
        Bounds on ``sigma_eps`` (field units).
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
        The growth-rate field ``A(x)`` (4.8), field units per time unit.
    process_var_ : ndarray of shape grid_shape
        Diagonal of ``Sigma_w``.
    em_log_likelihood_ : list of float
        Log-likelihood of the grid observations before each EM step and after
        the last one (never decreasing).
    n_iter_ : int
        EM iterations run.
    threshold_ : float
        Training threshold ``lambda`` of Appendix B at the last scan.
    n_features_in_ : int
        Number of columns of ``X`` (spatial axes + time).

    See Also
    --------
    sklearn_predmodels.filtering.em_diagonal : The vectorised EM behind ``"diag"``.
    sklearn_predmodels.metrics.hausdorff_distance : Appendix B eq. (6).
    sklearn.gaussian_process.GaussianProcessRegressor : A GP without dynamics.

    Notes
    -----
    * Hyperparameters are fitted on ``n_subsample`` points with bounds relative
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

    _parameter_constraints: dict = {
        "grid_shape": [Interval(Integral, 2, None, closed="left"), tuple, list],
        "padding": [Interval(Real, 0, None, closed="left")],
        "prior_mean": [Real],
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
        "signal_std_bounds": [tuple],
        "time_scale_bounds": [tuple],
        "length_scale_bounds": [tuple],
        "noise_std_bounds": [tuple],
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
        grid_shape=40,
        padding=0.1,
        prior_mean=1.0,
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
        signal_std_bounds=(0.1, 3.0),
        time_scale_bounds=(0.05, 0.5),
        length_scale_bounds=(0.01, 0.1),
        noise_std_bounds=(1e-3, 0.3),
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
        if isinstance(value, (tuple, list)):
            if len(value) != n_dims or not all(
                isinstance(v, Integral) and v >= minimum for v in value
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
            and all(isinstance(v, Real) for v in value)
            and 0 < value[0] <= value[1]
        )
        if not ok:
            raise ValueError(
                f"{name} must be a tuple (low, high) with 0 < low <= high; got {value!r}."
            )
        return np.log(np.asarray(value, dtype=float))

    def _log(self, msg):
        if self.verbose:
            print(f"[DGPISRegressor] {msg}")

    # ------------------------------------------------------------------ #
    # fit                                                                  #
    # ------------------------------------------------------------------ #

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Fit the GP, reconstruct the field at each scan and fit the growth model.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows ``(x_1, ..., x_d, t)``: surface points and their scan time
            (the last column); ``n_features >= 2``.
        y : array-like of shape (n_samples,) or None, default=None
            Field values; None means every row is on the surface (zero-value
            observations, section 4.2.4).

        Returns
        -------
        self : object
            The fitted estimator.
        """
        if y is None:
            X = validate_data(self, X, ensure_min_features=2, dtype=np.float64)
            y = np.zeros(X.shape[0])
        else:
            X, y = validate_data(
                self, X, y, ensure_min_features=2, dtype=np.float64, y_numeric=True
            )
            y = np.asarray(y, dtype=float)
        rng = check_random_state(self.random_state)
        n_dims = X.shape[1] - 1
        shape = self._per_axis(self.grid_shape, "grid_shape", n_dims, 2)
        n_sites = int(np.prod(shape, dtype=float))
        if n_sites > _MAX_SITES:
            raise ValueError(
                f"the grid has {n_sites} sites (grid_shape={shape}); reduce "
                f"grid_shape to at most {_MAX_SITES} sites."
            )
        log_bounds = np.vstack(
            [
                self._bounds(self.signal_std_bounds, "signal_std_bounds"),
                self._bounds(self.time_scale_bounds, "time_scale_bounds"),
            ]
            + [self._bounds(self.length_scale_bounds, "length_scale_bounds")] * n_dims
            + [self._bounds(self.noise_std_bounds, "noise_std_bounds")]
        )

        space, time = X[:, :-1], X[:, -1]
        scan_times, scan_of_row = _assign_scans(time, self.n_time_bins)
        if self.last_k_scans is not None and len(scan_times) > self.last_k_scans:
            first = len(scan_times) - self.last_k_scans
            keep = scan_of_row >= first
            space, time, y = space[keep], time[keep], y[keep]
            scan_of_row = scan_of_row[keep] - first
            scan_times = scan_times[first:]
        n_scans = len(scan_times)
        self.scan_times_ = scan_times
        self._log(f"{len(y)} observations, {n_scans} scans, grid {shape}")

        # grid over the padded bounding box; scaled coordinates live in [0, 1]
        lo, hi = space.min(axis=0), space.max(axis=0)
        extent = np.where(hi - lo > 0, hi - lo, 1.0)
        self._lo = lo - self.padding * extent
        self._extent = extent * (1.0 + 2.0 * self.padding)
        self._shape = shape
        self._t0 = scan_times[0]
        # time unit of the scaled GP: the median gap between scans
        span = float(np.median(np.diff(scan_times))) if n_scans > 1 else 1.0
        self._span = span if span > 0 else 1.0
        self._axes_unit = [np.linspace(0.0, 1.0, n) for n in shape]
        self.grid_ = tuple(
            self._lo[r] + self._axes_unit[r] * self._extent[r] for r in range(n_dims)
        )
        u = (space - self._lo) / self._extent
        tau = (time - self._t0) / self._span
        taus = (scan_times - self._t0) / self._span

        # 1. hyperparameters by bounded maximum likelihood on a subsample
        theta0 = self._initial_theta(log_bounds, n_dims)
        sub = rng.choice(len(y), min(len(y), self.n_subsample), replace=False)
        if self.optimizer is None:
            theta = theta0
        else:
            theta, _ = fit_hyperparameters(
                u[sub],
                tau[sub],
                y[sub],
                self.prior_mean,
                theta0,
                log_bounds,
                self.n_restarts_optimizer,
                rng,
            )
        self.log_marginal_likelihood_value_ = float(
            log_marginal_likelihood(theta, u[sub], tau[sub], y[sub], self.prior_mean)
        )
        sf, st, ls, sn = unpack(theta, n_dims)
        self._theta = theta
        # the seed's order (sigma_f, sigma_t, sigma_1..sigma_d, sigma_eps)
        self.hyperparameters_ = np.r_[
            float(sf), float(st * self._span), ls * self._extent, float(sn)
        ]
        self._log(f"hyperparameters {self.hyperparameters_}")

        # 2. GP posterior (4.5) on the grid at each scan time
        post = rng.choice(len(y), min(len(y), self.max_points), replace=False)
        gp = SpatioTemporalGP(u[post], tau[post], y[post], theta, self.prior_mean)
        self._gp = gp

        # 3. growth model (4.8)-(4.9) by Kalman smoother + EM (Appendix A)
        em_options = dict(n_iter=self.max_iter, tol=self.tol)
        if self.covariance == "diag":
            gp_means, gp_vars = gp.grid_moments(self._axes_unit, taus, self.chunk_size)
            self._log("GP field on the grid done; EM ...")
            if n_scans >= 2:
                res = em_diagonal(
                    gp_means,
                    gp_vars,
                    scan_times,
                    initial_mean=self.prior_mean,
                    initial_var=self.initial_var_factor * sf**2,
                    verbose=max(self.verbose - 1, 0),
                    **em_options,
                )
                s = res.smoother
                growth, qvar = res.growth_rate, res.process_var
                sm, sv, pair = s.smoothed_means, s.smoothed_vars, s.pairwise_covs
                history, n_iter = res.log_likelihood, res.n_iter
            else:
                growth, qvar = np.zeros(n_sites), np.full(n_sites, sf**2)
                s = kalman_smooth_diagonal(
                    gp_means, gp_vars, scan_times, 0.0, qvar, self.prior_mean, sf**2
                )
                sm, sv, pair = s.smoothed_means, s.smoothed_vars, s.pairwise_covs
                history, n_iter = [float(s.log_likelihood.sum())], 0
            self._block_index, self._block_cov = None, None
        else:
            gp_means, gp_vars, growth, qvar, sm, sv, pair, history, n_iter = (
                self._fit_blocks(gp, taus, scan_times, em_options, n_sites)
            )
        self.scan_fields_ = gp_means.reshape((n_scans,) + shape)
        self.scan_variances_ = gp_vars.reshape((n_scans,) + shape)
        self.growth_rate_ = growth.reshape(shape)
        self.process_var_ = qvar.reshape(shape)
        self._sm, self._sv, self._pair = sm, sv, pair
        self.em_log_likelihood_ = [float(v) for v in history]
        self.n_iter_ = int(n_iter)
        self._log(f"EM: {self.n_iter_} iterations")

        # 4. training threshold of Appendix B at the last scan
        last = scan_of_row == n_scans - 1
        on_surface = last & (y == 0)
        pts = space[on_surface] if np.any(on_surface) else space[last]
        field_last = sm[-1]
        cands = candidate_thresholds(field_last, self.prior_mean, self.n_thresholds)
        self.threshold_, _ = training_threshold(
            field_last, self._sites(), shape, pts, cands, rng=np.random.default_rng(0)
        )
        self._seed = int(rng.randint(np.iinfo(np.int32).max))
        return self

    def _initial_theta(self, log_bounds, n_dims):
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
        if "signal_std" in init:
            theta[0] = np.log(init["signal_std"])
        if "time_scale" in init:
            theta[1] = np.log(init["time_scale"] / self._span)
        if "length_scales" in init:
            ls = np.broadcast_to(np.asarray(init["length_scales"], float), (n_dims,))
            theta[2 : 2 + n_dims] = np.log(ls / self._extent)
        if "noise_std" in init:
            theta[-1] = np.log(init["noise_std"])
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
        results = Parallel(n_jobs=self.n_jobs)(
            delayed(_fit_block_batch)(
                gp,
                self._axes_unit,
                batch,
                taus,
                scan_times,
                self.prior_mean,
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
            var[after] = self._sv[-1, s] + d**2 * q[after]
        if np.any(before):
            d = times[0] - t[before]
            s = sites[before]
            mean[before] = self._sm[0, s] - d * a[before]
            var[before] = self._sv[0, s] + d**2 * q[before]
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
        if not isinstance(t, Real) or not np.isfinite(t):
            raise TypeError(f"t must be a finite real number; got {t!r}.")
        return float(t)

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
        mean, var = self._moments(sites, t)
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
        mean, var = self._gp.grid_moments(self._axes_unit, tau, self.chunk_size)
        return mean.reshape(self._shape), var.reshape(self._shape)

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
        shape = np.array(self._shape)
        g = np.clip((space - self._lo) / self._extent, 0.0, 1.0) * (shape - 1)
        i0 = np.minimum(np.floor(g).astype(np.int64), shape - 2)
        w = g - i0
        mean = np.zeros(len(X))
        var = np.zeros(len(X))
        for corner in itertools.product((0, 1), repeat=len(shape)):
            c = np.array(corner)
            weight = np.prod(np.where(c == 1, w, 1.0 - w), axis=1)
            flat = np.ravel_multi_index((i0 + c).T, self._shape)
            m, v = self._moments(flat, t)
            mean += weight * m
            var += weight * v
        if return_std:
            return mean, np.sqrt(var)
        return mean

    # ------------------------------------------------------------------ #
    # surfaces                                                             #
    # ------------------------------------------------------------------ #

    def _test_threshold(self, field_flat):
        if self.test_threshold == "train":
            return self.threshold_
        cands = candidate_thresholds(field_flat, self.prior_mean, self.n_thresholds)
        lam, _ = matching_threshold(self._sm[-1], self.threshold_, field_flat, cands)
        return lam

    def _extract(self, field_flat, threshold, postprocess):
        lam = self._test_threshold(field_flat) if threshold is None else threshold
        sel = boundary_mask(field_flat <= lam, self._shape)
        pts = self._sites()[sel]
        if postprocess and pts.shape[1] == 3 and len(pts):
            axis = (
                int(np.argmax(self._extent))
                if self.slice_axis is None
                else self.slice_axis
            )
            if axis > 2:
                raise ValueError(f"slice_axis must be 0, 1 or 2; got {axis}.")
            pts = postprocess_slices(pts, axis, self._spacing(), self._seed)
        return pts

    def predict_point_cloud(
        self, t=None, *, threshold=None, postprocess=True, field=None
    ):
        """Predicted surface points at time ``t`` (seed section 4.3, Appendix B).

        Parameters
        ----------
        t : float or None, default=None
            Time; ignored when ``field`` is given.
        threshold : float or None, default=None
            On-surface threshold ``lambda``; None uses the ``test_threshold``
            rule.
        postprocess : bool, default=True
            Per-slice k-means + convex hull to drop inner points (3-D only).
        field : ndarray of shape grid_shape or None, default=None
            Extract from this field instead (e.g. :meth:`predict_gp_field`'s
            mean or one of :meth:`sample_fields`).

        Returns
        -------
        points : ndarray of shape (n_points, n_features - 1)
        """
        check_is_fitted(self)
        if field is None:
            if t is None:
                raise TypeError("give a time t or a field.")
            field, _ = self.predict_field(t)
        field = np.asarray(field, dtype=float)
        if field.shape != self._shape:
            raise ValueError(
                f"field must have the grid's shape {self._shape}; got {field.shape}."
            )
        return self._extract(field.ravel(), threshold, postprocess)

    def predict_mesh(self, t, *, level=None):
        """Surface mesh at time ``t`` by marching cubes on the predicted mean field.

        Parameters
        ----------
        t : float
            Time.
        level : float or None, default=None
            Iso-level; None uses the Jaccard-matched threshold of Appendix B.

        Returns
        -------
        mesh : trimesh.Trimesh
            In data units (vertices are shifted by the grid origin).
        """
        try:
            from skimage.measure import marching_cubes
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError(
                "predict_mesh needs scikit-image; install the 'mesh' extra: "
                "pip install 'sklearn_predmodels[mesh]'."
            ) from exc
        import trimesh

        check_is_fitted(self)
        if len(self._shape) != 3:
            raise ValueError("predict_mesh needs 3 spatial axes (X with 4 columns).")
        mean, _ = self.predict_field(t)
        lam = self._test_threshold(mean.ravel()) if level is None else float(level)
        if not mean.min() < lam < mean.max():
            raise ValueError(
                f"level {lam} is outside the field's range [{mean.min()}, {mean.max()}]."
            )
        verts, faces, _, _ = marching_cubes(mean, level=lam, spacing=self._spacing())
        return trimesh.Trimesh(verts + self._lo, faces)

    def sample_fields(self, t, n_samples=100, *, random_state=None):
        """Draw fields at time ``t`` from the predictive distribution (section 4.4.2).

        Parameters
        ----------
        t : float
            Time.
        n_samples : int, default=100
            Number of realisations (the seed uses 100).
        random_state : int, RandomState instance or None, default=None
            Seed of the draws.

        Returns
        -------
        fields : ndarray of shape (n_samples, ``*grid_shape``)
        """
        check_is_fitted(self)
        t = self._check_time(t)
        if not isinstance(n_samples, Integral) or n_samples < 1:
            raise ValueError(f"n_samples must be a positive int; got {n_samples!r}.")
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

    def sample_surfaces(self, t, n_samples=100, *, random_state=None, postprocess=True):
        """Surface point clouds of sampled fields: the confidence region of Fig. 4.6.

        Parameters
        ----------
        t : float
            Time.
        n_samples : int, default=100
            Number of realisations.
        random_state : int, RandomState instance or None, default=None
            Seed of the draws.
        postprocess : bool, default=True
            Apply the per-slice post-processing of Appendix B.

        Returns
        -------
        surfaces : list of ndarray of shape (n_points_i, n_features - 1)
        """
        fields = self.sample_fields(t, n_samples, random_state=random_state)
        return [self._extract(f.ravel(), None, postprocess) for f in fields]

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
            Relative regularisation of the gradient norm.

        Returns
        -------
        velocity : ndarray of shape (``*grid_shape``, n_features - 1)
        """
        mean, _ = self.predict_field(t)
        grads = np.gradient(mean, *self._spacing())
        if len(self._shape) == 1:
            grads = [grads]
        grad = np.stack(grads, axis=-1)
        norm2 = np.sum(grad**2, axis=-1)
        reg = (eps * np.sqrt(norm2.max())) ** 2 + 1e-300
        return -(self.growth_rate_ / (norm2 + reg))[..., None] * grad

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = False
        # the field lives on a coarse grid of the data's bounding box: arbitrary
        # regression targets in many dimensions are not what it is built for
        tags.regressor_tags.poor_score = True
        return tags
