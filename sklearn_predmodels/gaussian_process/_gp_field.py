"""Per-feature Gaussian-process maps over position and maximum-likelihood localization.

The dissertation's chapter 2, sections 2.2-2.3, Algorithms 1 and 2.
"""

import warnings
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import fit_context
from ..utils._memory import check_memory
from ..utils._param_checks import N_JOBS_CONSTRAINT, NumberInterval, float_parameter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._gp_field_starts import (
    default_start,
    needs_screened_start,
    screened_starts,
    space_filling_subset,
)
from ._se_ard import (
    LOG_2PI,
    ThrottledReporter,
    batched_minimize,
    factorize_se_ard,
    field_log_likelihood,
    field_negative_log_likelihood,
    fit_se_ard,
    inverse_covariances,
    se_ard_log_marginal_likelihood,
    se_ard_predict,
    single_threaded_blas,
)

_JITTER = 1e-10  # scikit-learn's default ``alpha`` of GaussianProcessRegressor
_SCALE_MESSAGE = (
    "the GP fits broke down numerically (largest |feature| {0[0]:.3g}, largest "
    "extent of the positions {0[1]:.3g}): squared distances and their products "
    "overflow or underflow in double precision. Rescale the positions (e.g. to "
    "metres or kilometres) and the features (e.g. WhiteningSVD or StandardScaler)."
)
# magnitudes of features and position extents in which the fits are tested
# scale-free (squared distances, their products and the gradients stay normal)
_MAX_SCALE = 1e60
# subsample="auto": every position up to _AUTO_ALL_SAMPLES,
# beyond that a space-filling subset of _AUTO_SUBSET_SAMPLES
_AUTO_ALL_SAMPLES = 1000
_AUTO_SUBSET_SAMPLES = 400
# |log hyperparameter| beyond which exp(2 theta) leaves double precision
_MAX_LOG = 300.0
# bytes of one (features, queries, n_samples) temporary in the refinement
_REFINE_BLOCK_BYTES = 2 * 2**20


def _as_float_array(value, name):
    """``value`` as a float array (NaN kept), with errors naming ``name``."""
    return float_parameter(value, name, finite=False)


def _check_scales(Z, S):
    """Refuse features or positions outside the range the fits are exact in."""
    peak = np.max(np.abs(Z), axis=0)
    spread = np.ptp(Z, axis=0)
    bad = (peak > _MAX_SCALE) | ((spread > 0) & (peak < 1.0 / _MAX_SCALE))
    if np.any(bad):
        j = int(np.argmax(bad))
        raise ValueError(
            f"feature X[:, {j}] has magnitude {peak[j]:.3g}, outside "
            f"[{1 / _MAX_SCALE:g}, {_MAX_SCALE:g}] where the GP fits are computed "
            "reliably in double precision (beyond it they broke down numerically); "
            "rescale the features (e.g. WhiteningSVD or StandardScaler)."
        )
    extent = np.ptp(S, axis=0)
    reach = np.max(np.abs(S), axis=0)
    bad = (reach > _MAX_SCALE) | ((extent > 0) & (extent < 1.0 / _MAX_SCALE))
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(
            f"positions y[:, {k}] span {extent[k]:.3g} (largest |y| {reach[k]:.3g}), "
            f"outside [{1 / _MAX_SCALE:g}, {_MAX_SCALE:g}] where the GP fits are "
            "computed reliably in double precision (beyond it they broke down "
            "numerically); rescale the positions (e.g. to metres or kilometres)."
        )


def _check_query_scales(Z):
    """Refuse query features beyond the range of the fits (their squares overflow)."""
    peak = np.max(np.abs(Z), axis=0) if Z.size else np.zeros(Z.shape[1])
    bad = peak > _MAX_SCALE
    if np.any(bad):
        j = int(np.argmax(bad))
        raise ValueError(
            f"feature X[:, {j}] has magnitude {peak[j]:.3g}, above {_MAX_SCALE:g}: "
            "its squared residuals (2.10) overflow double precision, so every "
            "candidate position would score -inf; give X in the units of the "
            "training features."
        )
    return Z


def _bounds_or_auto(value, name):
    if isinstance(value, str):
        return None
    value = _as_float_array(value, name)
    if (
        value.shape != (2,)
        or not np.all(np.isfinite(value))
        or not 0 < value[0] <= value[1]
    ):
        raise ValueError(
            f"{name} must be 'auto' or a pair (low, high) with 0 < low <= high; got {value!r}."
        )
    return value


def _as_subset(feature_subset, n_features):
    """Indices ``Omega`` from None, a boolean mask or integer indices."""
    if feature_subset is None:
        return np.arange(n_features)
    try:
        subset = np.asarray(feature_subset)
    except ValueError:
        raise ValueError(
            "feature_subset must be a 1-D boolean mask or 1-D integer indices; got "
            f"a ragged sequence: {feature_subset!r:.100}."
        ) from None
    if subset.ndim == 1 and subset.size == 0:
        raise ValueError(
            "feature_subset selects no feature; at least one is needed to localize."
        )
    if subset.dtype == bool:
        if subset.shape != (n_features,):
            raise ValueError(
                f"feature_subset as a boolean mask needs {n_features} entries; got shape {subset.shape}."
            )
        subset = np.flatnonzero(subset)
    else:
        if subset.ndim != 1 or not np.issubdtype(subset.dtype, np.integer):
            raise TypeError(
                "feature_subset must be None, a boolean mask or a 1-D array of integer indices."
            )
        if subset.size and (subset.min() < -n_features or subset.max() >= n_features):
            raise ValueError(
                f"feature_subset has indices out of range for {n_features} features "
                f"(from {int(subset.min())} to {int(subset.max())})."
            )
        subset = np.unique(np.mod(subset, n_features))
    if subset.size == 0:
        raise ValueError(
            "feature_subset selects no feature; at least one is needed to localize."
        )
    return subset


class GPFieldLocalizer(DocLinkMixin, RegressorMixin, BaseEstimator):
    """Localize from features by per-feature Gaussian-process maps ([1]_ chapter 2).

    Each of the ``m`` features (typically whitened by
    :class:`~sklearn_predmodels.decomposition.WhiteningSVD`, [1]_ eq. (2.1)) is an
    independent scalar GP over position with the squared exponential ARD
    covariance (2.2) plus white noise (2.3). ``fit(Z, S)`` learns the
    hyperparameters ``(sigma_f, sigma_eps, l_1, ..., l_d)`` of every feature by
    type-II maximum likelihood (2.4)-(2.5) ([2]_ chapter 5) and precomputes the
    predictive mean and variance maps (2.6) on a grid of candidate positions
    (Algorithm 1).
    ``predict(Z_new)`` returns the maximum-likelihood position (2.9)-(2.11) of each
    query (Algorithm 2), optionally refined off the grid.

    Parameters
    ----------
    grid_resolution : int or array-like of int, default=50
        Candidate positions per dimension of the regular grid over the bounding
        box of the training positions (ignored when ``grid`` is given).
    grid : array-like of shape (n_grid, d) or None, default=None
        Explicit candidate positions ``S`` of (2.9).
    refine : bool, default=False
        Refine each grid maximiser by a bounded continuous maximisation of (2.11)
        (analytic gradients) inside the bounding box of the candidates. A
        prediction-time option (see *Parameters* in the Notes).
    feature_subset : array-like of int or bool, or None, default=None
        The subset ``Omega`` of features used by ``predict``, ``score``,
        ``predict_log_likelihood`` and ``bic``. A prediction-time option:
        ``fit`` checks it against the features of ``X`` and fits every
        feature, and ``set_params(feature_subset=...)`` on a fitted model needs
        no refit (see *Parameters* in the Notes). None uses every feature.
    signal_std_bounds : "auto" or (float, float), default="auto"
        Bounds on ``sigma_f``; "auto" is ``(1e-3, 1e2)`` times the feature's
        standard deviation.
    noise_std_bounds : "auto" or (float, float), default="auto"
        Bounds on ``sigma_eps``; "auto" is ``(1e-3, 1e1)`` times the feature's
        standard deviation.
    length_scale_bounds : "auto" or (float, float), default="auto"
        Bounds on every ``l_l``; "auto" is ``(1e-2, 1e2)`` times the extent of the
        training positions along that dimension.
    n_screened_starts : int, default=1
        How many of the best screened candidate starts of every feature (see
        *Starts* in the Notes) Newton also runs from, after the default start,
        for the features where one of them is away from the default start's
        optimum; the best optimum per feature is kept. Values above 35 (the
        number of candidates) use them all; 0 runs from the default start alone.
    n_restarts_optimizer : int, default=0
        Extra starting points per feature, drawn log-uniformly within the bounds
        by ``random_state``, run with the default start (before the screened
        starts); the best optimum per feature is kept.
    subsample : "auto", int or None, default="auto"
        Optimise the hyperparameters on at most this many positions, a
        space-filling subset (greedy maximin in coordinates scaled by the
        extent, first position drawn by ``random_state``) when there are more;
        the predictive maps and ``log_marginal_likelihood_`` then use all
        positions at the hyperparameters found on the subset. "auto" is every
        position up to 1,000 and a subset of 400 beyond (see *Large data* in
        the Notes); None always uses every position.
    max_iter : int, default=100
        Newton iterations per start.
    tol : float, default=1e-6
        Stop when the infinity norm of the projected gradient of the log marginal
        likelihood with respect to the log hyperparameters is below ``tol`` (a
        fit also stops when its relative decrease falls below ``1e-10``, or when
        its line search finds no decrease left at working precision).
    n_jobs : int or None, default=None
        Workers for the hyperparameter search and the predictive maps, each
        handling a contiguous group of features, through
        ``joblib.Parallel(n_jobs=n_jobs, prefer="threads")``: the active joblib
        backend (``joblib.parallel_backend``: threading, loky, dask, ...)
        receives the work. None means 1 (serial, in the calling thread) unless
        a backend context sets the number of workers; -1 all cores; 0 is
        refused. The result does not depend on it (the features' problems are
        independent). BLAS runs single-threaded during the fit (a
        ``threadpoolctl.threadpool_limits`` block shared by concurrent fits:
        the last one to return restores the limits the first one found).
    random_state : int, RandomState instance or None, default=None
        Draws the restarts and the first position of the optimisation subset
        (the screened starts are deterministic).
    verbose : int, default=0
        Progress lines through the ``"sklearn_predmodels"`` logger (printed
        when logging is not configured; see
        :mod:`sklearn_predmodels.utils._progress`): 1 per fit stage (with the
        number of GPs converged), and within a long stage (the Newton
        iterations, the factorisations on all positions, the predictive maps)
        one line whenever 5 s of work have passed since the last; 2 also per
        Newton iteration of the hyperparameter search (GPs converged and
        running), 3 also per batched evaluation. 0 is silent.

    Attributes
    ----------
    hyperparameters_ : ndarray of shape (`n_features_in_`, d + 2)
        ``(sigma_f, sigma_eps, l_1, ..., l_d)`` of every feature.
    log_marginal_likelihood_ : ndarray of shape (`n_features_in_`,)
        The log marginal likelihood (2.4) of every feature on all training
        positions at ``hyperparameters_``: the maximised one, unless the search
        ran on a subset (``subsample``).
    n_iter_ : ndarray of shape (`n_features_in_`,)
        Newton iterations of the retained start.
    optimization_samples_ : ndarray of shape (n_opt,)
        Indices of the training positions the hyperparameters were optimised
        on (all of them, ``arange(n_samples)``, without a subset).
    grid_ : ndarray of shape (n_grid, d)
        Candidate positions.
    mean_map_ : ndarray of shape (`n_features_in_`, n_grid)
        Predictive means ``mu_rho(s)`` (2.6) on ``grid_``.
    variance_map_ : ndarray of shape (`n_features_in_`, n_grid)
        Latent predictive variances ``sigma_rho^2(s)`` (2.6) on ``grid_``; the
        likelihood (2.10) uses ``sigma_eps^2 + sigma_rho^2(s)``.
    positions_ : ndarray of shape (n_samples, d)
        Training positions.
    X_train_ : ndarray of shape (n_samples, `n_features_in_`)
        Training features.
    alpha_ : ndarray of shape (`n_features_in_`, n_samples)
        ``R_rho^{-1} z_rho``.
    L_ : ndarray of shape (`n_features_in_`, n_samples, n_samples)
        Cholesky factors of ``R_rho``.
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Defined only when ``Z`` has string column names.

    See Also
    --------
    sklearn.gaussian_process.GaussianProcessRegressor : one GP, one shared kernel.
    sklearn_predmodels.feature_selection.BackwardElimination : selects ``Omega``
        by (2.12)-(2.14), reusing the maps of this model without refitting.

    Notes
    -----
    *Parameters.* ``fit`` reads every parameter except ``refine`` and
    ``feature_subset``, which only choose how the fitted maps are used: which
    features' terms (2.10) enter the sum (2.11), and whether its grid
    maximiser is refined ([1]_ section 2.3 compares subsets of one fitted
    model). The output methods read those two at each call, after checking
    ``feature_subset`` against ``n_features_in_``; every other parameter
    changes the output only after the next ``fit``.

    *Limits.* The fits are equivariant in the units of the positions (the
    length-scale bounds and starts scale with them) for position extents in
    ``[1e-60, 1e60]``, and in the units of the features for feature standard
    deviations from ``1e-4`` to magnitudes of ``1e60``. Outside
    ``[1e-60, 1e60]`` ``fit`` raises a ``ValueError`` naming
    the column of ``X`` or ``y``; features with variance below ``1e-8`` (within
    a factor 100 of the absolute ``1e-10`` jitter) warn: their fits are
    dominated by the jitter, so standardise them first.

    *Memory.* The fitted model keeps the ``(m, n, n)`` Cholesky factors and the
    ``(m, n_grid)`` mean and variance maps; ``fit`` estimates both (and the
    restarts) first and the memory guard
    (:func:`sklearn_predmodels.utils.memory_budget`, 4 GiB by default) refuses
    a fit above the budget, naming ``grid_resolution`` or the data size. Memory: ``O(m n^2)`` for the
    Cholesky factors of ``m`` features on ``n`` positions.

    *Fitting.* A projected Newton method with the exact Hessian of (2.4)
    (absolute-eigenvalue modification, Armijo line search, active bounds) runs
    every feature's optimisation from every start in lockstep, each with its
    own step and stopping test; an evaluation costs one Cholesky factorisation
    and inverse plus one ``n x n`` product per length scale, in work arrays
    reused across the fit. The hyperparameters of a feature therefore do not
    depend on which other features are fitted with it (without restarts; up to
    rounding, which the optimiser's tolerance bounds). On at most 16 positions
    the GPs of all features are evaluated together in batched array
    operations (a LAPACK call per feature would cost more in interpreter
    overhead than in arithmetic there), and so are their predictive maps:
    many features on few positions cost time in proportion to the features.

    *Starts.* (2.4) has local maxima (typically a long-length-scale, mostly
    noise optimum beside a shorter-length-scale one), and a single start finds
    the one whose basin holds it. Every feature starts from the default
    ``(0.8 std, 0.4 std, 0.25 extent_l)`` (the start of the scikit-learn
    reference fit in the tests and benchmarks), with any
    ``n_restarts_optimizer``. A grid of candidates is then screened: the 7 length scales
    ``(0.03, 0.06, 0.12, 0.25, 0.5, 1, 2) x extent_l`` (one fraction for every
    axis) times the 5 noise-to-signal variance ratios
    ``(0.01, 0.1, 0.5, 2, 10)``, each with its signal variance profiled out of
    (2.4). A candidate's covariance then does not depend on the feature, so one
    Cholesky factorisation and one triangular solve with all the features rank
    it for every feature, a small cost beside one Newton iteration. A second
    Newton round, in lockstep, runs from the ``n_screened_starts`` best
    candidates of the features where one of them is away from the default
    start's optimum (length scales beyond a factor ``sqrt(2)`` or noise ratio
    beyond a factor ``sqrt(5)`` of it: half the grid's spacing; elsewhere it
    would start in the same basin) and whose candidate's log marginal
    likelihood is within 2 nats of that optimum or above it (one Cholesky
    factorisation each). The user guide
    (``docs/user_guide/gaussian_process_localization.md``) reports how close
    the optima come to scikit-learn's on random smooth fields.

    *Large data.* The search costs ``O(n^3)`` per Newton evaluation and
    feature, the prediction one factorisation per feature. Above
    ``subsample`` positions the hyperparameters are fitted on a
    space-filling subset and each feature is factorised once on all positions
    (no Newton step on all positions: one would cost about 15 factorisations).
    On ``n`` positions and a subset of ``k``, each Newton evaluation costs
    ``(n / k)^3`` times less than on all of them; the subset optimum gives up
    some of the likelihood on all positions (the user guide gives the sizes
    measured).

    *Localization.* With ``v = sigma_eps^2 + sigma^2(s)``, (2.10) summed over
    ``Omega`` (2.11) expands into ``(z**2) @ (1/v) - 2 z @ (mu/v) + const``: scoring
    a batch of queries on the grid is two matrix products. [1]_ states (2.8)
    as a MAP estimate with uniform priors, i.e. a maximum-likelihood estimate; the
    search region is the candidate grid (the dissertation's surveillance region).

    *BIC.* ``bic(Z, S) = -2 sum_{rho in Omega} L_theta_rho + |Omega| (d + 2) log n``,
    the marginal likelihood (2.4) of ``(Z, S)`` under the fitted hyperparameters
    with the usual penalty; [1]_ reports it for all and for selected features
    (Tables 2.1-2.2) without giving the formula, this is the standard one.

    *Scale.* The prior mean is zero ([1]_: ``z_rho ~ N(0, R_rho)``), so features
    are expected centred, as whitening (2.1) leaves them; centre raw features
    first (e.g. ``StandardScaler`` in a ``Pipeline``). The "auto" bounds and
    the starts scale with each feature's standard deviation and the positions'
    extent, so units do not matter, except for the fixed diagonal jitter
    ``1e-10`` (scikit-learn's default ``alpha``, kept for equality with it): a
    feature whose variance is below ``1e-8`` gets a warning. Explicit bounds
    are in the units of the data. Positions whose extent leaves about
    ``[1e-75, 1e75]`` overflow double precision in the derivatives: ``fit``
    raises a ``ValueError``, as it does when a feature's covariance is not
    positive definite at any start (duplicate positions with a noise bound
    near zero).

    *Sample weights.* ``fit`` takes no ``sample_weight``. In the likelihood
    (2.4) a weight has one consistent reading, a per-position noise scaling
    (``sigma_eps^2 / w_i`` on the diagonal of ``R``, heteroscedastic noise, as
    an array ``alpha`` does in scikit-learn's ``GaussianProcessRegressor``). That
    is possible but not implemented; a ``TypeError`` is raised rather than the
    weights being ignored.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2: eqs. (2.2)-(2.11), Algorithms 1 and 2.
    .. [2] C. E. Rasmussen and C. K. I. Williams, "Gaussian Processes for
       Machine Learning", MIT Press, 2006, chapter 5.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.gaussian_process import GPFieldLocalizer
    >>> rng = np.random.default_rng(0)
    >>> S = rng.uniform(0, 3, size=(80, 2))
    >>> Z = np.column_stack([np.cos(S[:, 0]), np.cos(S[:, 1]), np.sin(S.sum(1))])
    >>> model = GPFieldLocalizer(grid_resolution=41).fit(Z, S)
    >>> model.hyperparameters_.shape
    (3, 4)
    >>> S_hat = model.predict(Z[:5])
    >>> bool(np.all(np.linalg.norm(S_hat - S[:5], axis=1) < 0.2))
    True
    """

    _parameter_constraints: dict = {
        "grid_resolution": [
            NumberInterval(Integral, 2, None, closed="left"),
            "array-like",
        ],
        "grid": ["array-like", None],
        "refine": ["boolean"],
        "feature_subset": ["array-like", None],
        "signal_std_bounds": [StrOptions({"auto"}), "array-like"],
        "noise_std_bounds": [StrOptions({"auto"}), "array-like"],
        "length_scale_bounds": [StrOptions({"auto"}), "array-like"],
        "n_screened_starts": [NumberInterval(Integral, 0, None, closed="left")],
        "n_restarts_optimizer": [NumberInterval(Integral, 0, None, closed="left")],
        "subsample": [
            StrOptions({"auto"}),
            NumberInterval(Integral, 2, None, closed="left"),
            None,
        ],
        "max_iter": [NumberInterval(Integral, 1, None, closed="left")],
        "tol": [NumberInterval(Real, 0, None, closed="left")],
        "n_jobs": N_JOBS_CONSTRAINT,
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        *,
        grid_resolution=50,
        grid=None,
        refine=False,
        feature_subset=None,
        signal_std_bounds="auto",
        noise_std_bounds="auto",
        length_scale_bounds="auto",
        n_screened_starts=1,
        n_restarts_optimizer=0,
        subsample="auto",
        max_iter=100,
        tol=1e-6,
        n_jobs=None,
        random_state=None,
        verbose=0,
    ):
        self.grid_resolution = grid_resolution
        self.grid = grid
        self.refine = refine
        self.feature_subset = feature_subset
        self.signal_std_bounds = signal_std_bounds
        self.noise_std_bounds = noise_std_bounds
        self.length_scale_bounds = length_scale_bounds
        self.n_screened_starts = n_screened_starts
        self.n_restarts_optimizer = n_restarts_optimizer
        self.subsample = subsample
        self.max_iter = max_iter
        self.tol = tol
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    # ------------------------------------------------------------------ fit
    def _log_bounds(self, Z, S):
        """Bounds ``(m, d + 2)`` on the log hyperparameters."""
        m = Z.shape[1]
        d = S.shape[1]
        std = Z.std(axis=0)
        std = np.where(std > 0, std, 1.0)
        extent = np.ptp(S, axis=0)
        extent = np.where(extent > 0, extent, 1.0)
        lower = np.empty((m, d + 2))
        upper = np.empty((m, d + 2))
        for col, param, default, scale in (
            (0, self.signal_std_bounds, (1e-3, 1e2), std),
            (1, self.noise_std_bounds, (1e-3, 1e1), std),
        ):
            given = _bounds_or_auto(
                param, ("signal_std_bounds", "noise_std_bounds")[col]
            )
            lo, hi = (
                (default[0] * scale, default[1] * scale) if given is None else given
            )
            lower[:, col], upper[:, col] = np.log(lo), np.log(hi)
        given = _bounds_or_auto(self.length_scale_bounds, "length_scale_bounds")
        lo, hi = (1e-2 * extent, 1e2 * extent) if given is None else given
        lower[:, 2:] = np.log(lo)
        upper[:, 2:] = np.log(hi)
        return lower, upper

    def _make_grid(self, S, n_features=1):
        d = S.shape[1]
        if self.grid is not None:
            grid = _as_float_array(self.grid, "grid")
            if grid.ndim == 1 and d == 1:
                grid = grid[:, None]
            if grid.ndim != 2 or grid.shape[1] != d or grid.shape[0] < 1:
                raise ValueError(
                    f"grid must have shape (n_grid, {d}) to match the positions; got {grid.shape}."
                )
            if not np.all(np.isfinite(grid)):
                raise ValueError("grid contains NaN or infinity.")
            return grid.copy(), None
        try:
            res = np.asarray(self.grid_resolution)
        except ValueError:  # a ragged sequence
            res = np.asarray(self.grid_resolution, dtype=object)
        if res.ndim == 0:
            res = np.full(d, res)
        if (
            res.shape != (d,)
            or not np.issubdtype(res.dtype, np.integer)
            or np.any(res < 2)
        ):
            raise ValueError(
                f"grid_resolution must be an int >= 2 or {d} ints >= 2 (one per position dimension); got {self.grid_resolution!r}."
            )
        n_grid = float(np.prod(res.astype(float)))
        check_memory(
            8.0 * n_grid * (d + 2 * n_features),
            f"the grid of grid_resolution={self.grid_resolution!r} ({n_grid:.3g} "
            f"candidate positions) and the mean and variance maps of "
            f"{n_features} features on it",
            "lower grid_resolution or pass an explicit grid",
        )
        axes = [
            np.linspace(lo, hi, r)
            for lo, hi, r in zip(S.min(axis=0), S.max(axis=0), res)
        ]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([a.ravel() for a in mesh]), axes

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Learn one GP map per feature ([1]_ Algorithm 1, steps 3-4).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Features ``Z`` (whitened by [1]_ eq. (2.1) or not).
        y : array-like of shape (n_samples, d) or (n_samples,)
            Known positions ``S``.

        Returns
        -------
        self : object

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications",
           doctoral dissertation.
        """
        Z, S = validate_data(
            self, X, y, multi_output=True, y_numeric=True, dtype=np.float64
        )
        S = np.asarray(S, dtype=float)
        self._y_1d = S.ndim == 1
        if S.ndim == 1:
            S = S[:, None]
        self._check_training_data(Z, S)
        rng = check_random_state(self.random_state)
        lower, upper = self._log_bounds(Z, S)
        # a bad grid fails here, before the hyperparameter search
        grid, axes = self._make_grid(S, Z.shape[1])
        self.optimization_samples_ = self._optimization_samples(S, rng)
        report = ThrottledReporter(type(self).__name__, self.verbose)
        theta, lml, self.n_iter_ = self._search(Z, S, lower, upper, rng, report)
        self.hyperparameters_ = np.exp(theta)
        self.positions_ = S.copy()
        self.X_train_ = Z.copy()
        self._factorize(theta, lml, Z, S, report)
        self.grid_ = grid
        report(f"predictive maps on {self.grid_.shape[0]} candidate positions")
        # the regular grid is a Cartesian product: factorised kernel evaluation
        self.mean_map_, self.variance_map_ = se_ard_predict(
            theta,
            S,
            self.L_,
            self.alpha_,
            None if axes else self.grid_,
            axes=axes,
            n_jobs=self.n_jobs,
            report=report,
        )
        if not (
            np.all(np.isfinite(self.mean_map_))
            and np.all(np.isfinite(self.variance_map_))
        ):
            raise ValueError(_SCALE_MESSAGE.format(self._scales(Z, S)))
        return self

    def _check_training_data(self, Z, S):
        """Refuse (or warn about) training data the fits cannot handle, before any work."""
        n, m = Z.shape
        if n < 2:
            raise ValueError(
                f"GPFieldLocalizer needs at least 2 samples; got n_samples={n}."
            )
        d = S.shape[1]
        # read again by predict (a prediction-time option), refused here already
        _as_subset(self.feature_subset, m)
        _check_scales(Z, S)
        variance = Z.var(axis=0)
        tiny = (variance > 0) & (variance < 100 * _JITTER)
        if np.any(tiny):
            warnings.warn(
                f"{int(tiny.sum())} feature(s) (first: column {int(np.argmax(tiny))}) "
                f"have variance below {100 * _JITTER:g}, within a factor 100 of the "
                f"diagonal jitter {_JITTER:g}; their fits are dominated by it. Scale "
                "the features (e.g. WhiteningSVD or StandardScaler) first.",
                UserWarning,
                stacklevel=3,
            )
        n_starts = 1 + self.n_screened_starts + self.n_restarts_optimizer
        check_memory(
            8.0 * n_starts * m * (d + 2) + 8.0 * m * n * n,
            f"the Cholesky factors of {m} GPs on n_samples={n} positions and "
            f"{n_starts} starts each",
            "use fewer positions or features, or fewer n_restarts_optimizer",
        )

    def _factorize(self, theta, lml, Z, S, report):
        """``L_``, ``alpha_`` and ``log_marginal_likelihood_`` on all positions.

        ``lml`` is the likelihood on ``optimization_samples_``, kept when those
        are all the positions.
        """
        self.L_, self.alpha_, factorised, full_lml = factorize_se_ard(
            theta, S, Z, jitter=_JITTER, report=report
        )
        if not np.all(factorised):  # on all positions, when fitted on a subset
            raise ValueError(
                "the covariance of some features is not positive definite at the "
                "fitted hyperparameters on all positions; raise the lower bound of "
                "noise_std_bounds (or set subsample=None)."
            )
        # on a subset, the likelihood (2.4) of all positions at its optimum
        subset = self.optimization_samples_.size < S.shape[0]
        self.log_marginal_likelihood_ = full_lml if subset else lml

    def _optimization_samples(self, S, rng):
        """Indices of the positions the hyperparameters are optimised on."""
        n = S.shape[0]
        k = self.subsample
        if k == "auto":
            k = n if n <= _AUTO_ALL_SAMPLES else _AUTO_SUBSET_SAMPLES
        if k is None or k >= n:
            return np.arange(n)
        return space_filling_subset(S, int(k), rng)

    def _search(self, Z, S, lower, upper, rng, report):
        """Type-II ML (2.5) of every feature from all its starts: ``theta, lml, n_iter``.

        On ``optimization_samples_`` only; ``lml`` is the likelihood there.
        """
        idx = self.optimization_samples_
        m = Z.shape[1]
        S_opt, Z_opt = (S, Z) if idx.size == S.shape[0] else (S[idx], Z[idx])
        # the default start and the bounds come from all positions
        starts = [default_start(Z, S, lower, upper)]
        for _ in range(self.n_restarts_optimizer):
            starts.append(rng.uniform(lower, upper))
        extra = None
        if self.n_screened_starts:
            with single_threaded_blas():
                extra = screened_starts(
                    S_opt, Z_opt, lower, upper, self.n_screened_starts
                )
        where = (
            f"{S.shape[0]} positions"
            if idx.size == S.shape[0]
            else f"a space-filling subset of {idx.size} of {S.shape[0]} positions"
        )
        report(
            f"fitting {m} GPs on {where} ({len(starts)} start(s) each"
            + ("" if extra is None else f", then {len(extra)} screened where needed")
            + ")"
        )
        try:
            theta, lml, n_iter, converged = fit_se_ard(
                S_opt,
                Z_opt,
                np.stack(starts),
                lower,
                upper,
                jitter=_JITTER,
                max_iter=self.max_iter,
                gtol=self.tol,
                n_jobs=self.n_jobs,
                verbose=self.verbose,
                report=report,
                extra_starts=extra,
                extra_needed=needs_screened_start,
            )
        except np.linalg.LinAlgError as exc:
            # the derivatives overflow (e.g. squared distances beyond 1e300)
            raise ValueError(_SCALE_MESSAGE.format(self._scales(Z, S))) from exc
        if not np.all(np.isfinite(theta)):
            raise ValueError(_SCALE_MESSAGE.format(self._scales(Z, S)))
        if not np.all(np.isfinite(lml)):
            raise ValueError(
                "the covariance of some features is not positive definite at every start; "
                "raise the lower bound of noise_std_bounds."
            )
        if not np.all(converged):
            warnings.warn(
                f"{int(np.sum(~converged))} of {m} GP fits did not reach tol={self.tol} in "
                f"max_iter={self.max_iter} iterations.",
                ConvergenceWarning,
                stacklevel=4,
            )
        report(
            f"hyperparameter search: {int(converged.sum())} of {m} GPs converged, "
            f"{int(n_iter.max())} iterations at most, total log marginal "
            f"likelihood {float(lml.sum()):.6g}"
        )
        return theta, lml, n_iter

    @staticmethod
    def _scales(Z, S):
        return float(np.max(np.abs(Z))), float(np.max(np.ptp(S, axis=0)))

    # ------------------------------------------------------------ helpers
    def _subset(self):
        return _as_subset(self.feature_subset, self.n_features_in_)

    def _total_variance(self, subset):
        noise = self.hyperparameters_[subset, 1] ** 2 + _JITTER
        return self.variance_map_[subset] + noise[:, None]

    def log_marginal_likelihood(self, theta=None, eval_gradient=False):
        """Log marginal likelihood (2.4) of every feature's training data.

        Parameters
        ----------
        theta : array-like of shape (`n_features_in_`, d + 2) or None, default=None
            ``log(sigma_f, sigma_eps, l_1, ..., l_d)`` per feature; None uses the
            fitted values and returns ``log_marginal_likelihood_``.
        eval_gradient : bool, default=False
            Also return the gradient with respect to ``theta``.

        Returns
        -------
        lml : ndarray of shape (`n_features_in_`,)
        grad : ndarray of shape (`n_features_in_`, d + 2), optional
        """
        check_is_fitted(self)
        if theta is None:
            if not eval_gradient:
                return self.log_marginal_likelihood_.copy()
            theta = np.log(self.hyperparameters_)
        theta = _as_float_array(theta, "theta")
        if theta.shape != self.hyperparameters_.shape:
            raise ValueError(
                f"theta must have shape {self.hyperparameters_.shape}; got {theta.shape}."
            )
        if not np.all(np.isfinite(theta)):
            raise ValueError("theta contains NaN or infinity.")
        if np.max(np.abs(theta)) > _MAX_LOG:
            raise ValueError(
                f"theta holds log hyperparameters up to {np.max(np.abs(theta)):.3g} "
                f"in magnitude, beyond {_MAX_LOG:g}: their exponentials overflow "
                "or underflow double precision."
            )
        Z = self.X_train_
        return se_ard_log_marginal_likelihood(
            theta, self.positions_, Z, jitter=_JITTER, eval_gradient=eval_gradient
        )

    def predict_field(self, S):
        """Predictive mean and latent variance (2.6) of every feature at positions.

        Parameters
        ----------
        S : array-like of shape (n_positions, d) or (n_positions,) when d = 1

        Returns
        -------
        mean : ndarray of shape (n_positions, `n_features_in_`)
        var : ndarray of shape (n_positions, `n_features_in_`)
            ``sigma_f^2 - C^T R^-1 C``, without the observation noise.
        """
        check_is_fitted(self)
        S = self._check_positions(S)
        mean, var = se_ard_predict(
            np.log(self.hyperparameters_), self.positions_, self.L_, self.alpha_, S
        )
        return mean.T, var.T

    def _check_positions(self, S, name="positions"):
        S = _as_float_array(S, name)
        d = self.positions_.shape[1]
        if S.ndim == 1 and d == 1:
            S = S[:, None]
        if S.ndim != 2 or S.shape[1] != d:
            raise ValueError(f"{name} must have shape (n, {d}); got {S.shape}.")
        if S.shape[0] == 0:
            raise ValueError(f"{name} must have at least one row; got shape {S.shape}.")
        if not np.all(np.isfinite(S)):
            raise ValueError(f"{name} contains NaN or infinity.")
        return S

    def predict_log_likelihood(self, X):
        """The summed log-likelihood (2.11) of each query over the candidate grid.

        Parameters
        ----------
        X : array-like of shape (n_queries, `n_features_in_`)

        Returns
        -------
        ll : ndarray of shape (n_queries, n_grid)
            ``sum_{rho in Omega} L_rho(s)`` ([1]_ eqs. (2.10)-(2.11)) at each row of
            ``grid_``.

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications",
           doctoral dissertation.
        """
        check_is_fitted(self)
        Z = _check_query_scales(validate_data(self, X, reset=False, dtype=np.float64))
        subset = self._subset()
        return field_log_likelihood(
            Z[:, subset], self.mean_map_[subset], self._total_variance(subset)
        )

    def predict(self, X):
        """Maximum-likelihood positions (2.9)-(2.11) of the queries (Algorithm 2).

        Parameters
        ----------
        X : array-like of shape (n_queries, `n_features_in_`)

        Returns
        -------
        S_hat : ndarray of shape (n_queries, d) or (n_queries,) when fitted on 1-D y
        """
        check_is_fitted(self)
        Z = _check_query_scales(validate_data(self, X, reset=False, dtype=np.float64))
        subset = self._subset()
        mean, var = self.mean_map_[subset], self._total_variance(subset)
        n_grid = self.grid_.shape[0]
        best = np.empty(Z.shape[0], dtype=int)
        rows = max(1, int(2**24 // max(n_grid, 1)))
        for start in range(0, Z.shape[0], rows):
            block = Z[start : start + rows, subset]
            best[start : start + rows] = np.argmax(
                field_log_likelihood(block, mean, var), axis=1
            )
        S_hat = self.grid_[best].copy()
        if self.refine and Z.shape[0]:
            # many small products: BLAS threads would only spin between them
            with single_threaded_blas():
                S_hat = self._refine(Z[:, subset], subset, S_hat)
        return S_hat[:, 0] if self._y_1d else S_hat

    def _refine(self, Zs, subset, S0):
        """Continuous maximisation of (2.11) from the best grid cells."""
        theta = np.log(self.hyperparameters_[subset])
        R_inv = inverse_covariances(self.L_, subset)
        alpha = self.alpha_[subset]
        noise = self.hyperparameters_[subset, 1] ** 2 + _JITTER
        lo = np.broadcast_to(self.grid_.min(axis=0), S0.shape)
        hi = np.broadcast_to(self.grid_.max(axis=0), S0.shape)

        # queries in blocks: the (features, queries, n) temporaries stay small
        block = max(1, _REFINE_BLOCK_BYTES // (8 * alpha.size))

        scale = np.maximum(np.ptp(self.grid_, axis=0), 1e-12)

        def objective(u, index, eval_gradient):
            """-(2.11) (and its gradient) at the scaled positions ``u``."""
            s = u * scale
            f = np.empty(index.size)
            g = np.empty_like(s)
            for start in range(0, index.size, block):
                rows = slice(start, start + block)
                out = field_negative_log_likelihood(
                    theta,
                    self.positions_,
                    R_inv,
                    alpha,
                    noise,
                    Zs[index[rows]],
                    s[rows],
                    eval_gradient=eval_gradient,
                )
                if eval_gradient:
                    f[rows], g[rows] = out
                else:
                    f[rows] = out
            return f, g * scale

        def scaled(u, index, need_hessian):
            f, g = objective(u, index, True)
            return f, g, None

        def scaled_value(u, index):
            return objective(u, index, False)[0]

        u, _, _, _ = batched_minimize(
            scaled,
            S0 / scale,
            lo / scale,
            hi / scale,
            hessian=False,
            max_iter=50,
            gtol=1e-6,
            max_step=0.1,
            value=scaled_value,
        )
        return u * scale

    def bic(self, X, y):
        """Bayesian information criterion of the features ``Omega`` on ``(X, y)``.

        ``-2 sum_{rho in Omega} L_theta_rho + |Omega| (d + 2) log n`` with the
        marginal likelihood (2.4) under the fitted hyperparameters (no refit).
        Lower is better.

        Parameters
        ----------
        X : array-like of shape (n_samples, `n_features_in_`)
        y : array-like of shape (n_samples, d), or (n_samples,) when d = 1

        Returns
        -------
        bic : float

        Raises
        ------
        ValueError
            If a feature's covariance at the positions ``y`` is not positive
            definite (duplicate positions with a tiny fitted noise), where the
            criterion is undefined.
        """
        check_is_fitted(self)
        Z = _check_query_scales(validate_data(self, X, reset=False, dtype=np.float64))
        S = self._check_positions(y, "y")
        if S.shape[0] != Z.shape[0]:
            raise ValueError(
                f"X and y have different numbers of samples: {Z.shape[0]} and {S.shape[0]}."
            )
        subset = self._subset()
        lml = se_ard_log_marginal_likelihood(
            np.log(self.hyperparameters_[subset]), S, Z[:, subset], jitter=_JITTER
        )
        if not np.all(np.isfinite(lml)):
            bad = subset[~np.isfinite(lml)]
            raise ValueError(
                f"the covariance (2.4) of feature(s) {bad.tolist()[:10]} at these "
                "positions is not positive definite (duplicate or nearly duplicate "
                "positions with a tiny fitted noise sigma_eps); the BIC is undefined."
            )
        k = subset.size * self.hyperparameters_.shape[1]
        return float(-2.0 * np.sum(lml) + k * np.log(Z.shape[0]))

    # ------------------------------ per-feature terms, for feature selection
    def _check_features(self, features):
        """``features`` as 1-D integer indices into the fitted features (order kept)."""
        if features is None:
            return np.arange(self.n_features_in_)
        features = np.asarray(features)
        if features.dtype == bool:
            if features.shape != (self.n_features_in_,):
                raise ValueError(
                    f"features as a boolean mask needs {self.n_features_in_} "
                    f"entries; got shape {features.shape}."
                )
            return np.flatnonzero(features)
        if features.ndim != 1 or not np.issubdtype(features.dtype, np.integer):
            raise TypeError(
                "features must be None, a boolean mask or a 1-D array of integer "
                f"indices; got {features!r:.100}."
            )
        if features.size and (
            features.min() < 0 or features.max() >= self.n_features_in_
        ):
            raise ValueError(
                f"features has indices out of range for {self.n_features_in_} "
                f"features (from {int(features.min())} to {int(features.max())})."
            )
        return features

    def feature_log_likelihoods(self, X, features=None):
        """Per-feature log-likelihood terms (2.10) of each query on the candidate grid.

        ``predict_log_likelihood`` is the sum of these terms over the features
        ``Omega`` (2.11). Each feature's term depends on that feature's fitted
        map alone, so the terms of a subset of the features are those of the
        fitted model: :class:`~sklearn_predmodels.feature_selection.BackwardElimination`
        scores the removal of a feature by subtracting its term, without
        refitting. ``feature_subset`` is not read.

        Parameters
        ----------
        X : array-like of shape (n_queries, `n_features_in_`)
            Query features.
        features : array-like of int or bool, or None, default=None
            The features whose terms are returned, as integer indices (in the
            order given) or a boolean mask over `n_features_in_`; None returns
            every feature's.

        Returns
        -------
        terms : ndarray of shape (n_selected, n_queries, n_grid)
            ``terms[i, q, g]`` is ``L_rho(s)`` of feature ``rho = features[i]``
            for query ``q`` at the candidate position ``grid_[g]``.

        See Also
        --------
        predict_log_likelihood : the sum of the terms over ``feature_subset``.
        select_features : the fitted model restricted to some features.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_predmodels.gaussian_process import GPFieldLocalizer
        >>> rng = np.random.default_rng(0)
        >>> S = rng.uniform(0, 3, size=(40, 2))
        >>> Z = np.column_stack([np.cos(S[:, 0]), np.cos(S[:, 1])])
        >>> model = GPFieldLocalizer(grid_resolution=11).fit(Z, S)
        >>> model.feature_log_likelihoods(Z[:3]).shape
        (2, 3, 121)
        """
        check_is_fitted(self)
        Z = _check_query_scales(validate_data(self, X, reset=False, dtype=np.float64))
        features = self._check_features(features)
        mean = self.mean_map_[features]
        var = self._total_variance(features)
        r = Z[:, features].T[:, :, None] - mean[:, None, :]
        return -0.5 * (r**2 / var[:, None, :] + np.log(var)[:, None, :] + LOG_2PI)

    def select_features(self, features):
        """A fitted copy of the model restricted to some of its features, without refit.

        The copy's features are the columns ``features`` of the training
        features, with their fitted hyperparameters, Cholesky factors and maps.
        Each feature's fit is independent of the others' (the screened starts
        too), so the copy equals a refit on ``X[:, features]`` up to the
        optimiser's tolerance when ``n_restarts_optimizer=0`` (random restarts
        are drawn per fit). The copy's ``feature_subset`` is None.

        Parameters
        ----------
        features : array-like of int or bool
            The features kept, as integer indices (the copy's columns, in the
            order given) or a boolean mask over `n_features_in_`.

        Returns
        -------
        model : GPFieldLocalizer
            A fitted model with ``n_features_in_`` equal to the number of
            features kept; it predicts from ``X[:, features]``.

        See Also
        --------
        feature_log_likelihoods : the per-feature terms a selection adds up.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_predmodels.gaussian_process import GPFieldLocalizer
        >>> rng = np.random.default_rng(0)
        >>> S = rng.uniform(0, 3, size=(40, 2))
        >>> Z = np.column_stack([np.cos(S[:, 0]), np.cos(S[:, 1]), rng.normal(size=40)])
        >>> model = GPFieldLocalizer(grid_resolution=11).fit(Z, S)
        >>> model.select_features([0, 1]).predict(Z[:3, :2]).shape
        (3, 2)
        """
        check_is_fitted(self)
        features = self._check_features(features)
        new = type(self)(**{**self.get_params(deep=False), "feature_subset": None})
        for name in (
            "hyperparameters_",
            "log_marginal_likelihood_",
            "n_iter_",
            "mean_map_",
            "variance_map_",
            "alpha_",
            "L_",
        ):
            setattr(new, name, getattr(self, name)[features].copy())
        new.positions_ = self.positions_.copy()
        new.optimization_samples_ = self.optimization_samples_.copy()
        new.X_train_ = self.X_train_[:, features].copy()
        new.grid_ = self.grid_.copy()
        new._y_1d = self._y_1d
        new.n_features_in_ = int(features.size)
        if hasattr(self, "feature_names_in_"):
            new.feature_names_in_ = self.feature_names_in_[features]
        return new

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        return tags
