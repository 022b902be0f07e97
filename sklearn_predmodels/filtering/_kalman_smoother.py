"""KalmanSmoother: vehicle-kinematics filtering of noisy positions (dissertation sections 3.4-3.5)."""

import math
import time
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.model_selection import KFold, cross_val_predict
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import HasMethods, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import FittedSettingsMixin, fit_context
from ..utils._memory import check_memory
from ..utils._param_checks import NumberInterval, float_parameter
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._ekf import rts_smooth
from ._motion_models import MOTION_MODELS, dead_reckoning, process_covariances
from ._noise_search import fit_noises
from ._particle_filter import RESAMPLING_SCHEMES, particle_filter
from ._vehicle import ScaledVehicle, length_unit, measure_states

__all__ = ["KalmanSmoother"]

CONTROL_NAMES = ("u", "eta", "dt")
# noise estimation on sequences of at least this many steps uses the blocked
# likelihood (blocks of _BLOCK_LEN rows filtered in lockstep), its first round
# on about _BLOCK_SEARCH_STEPS rows
_BLOCK_MIN_STEPS = 20_000
_BLOCK_LEN = 250
_BLOCK_SEARCH_STEPS = 100_000
# bytes per row of one EKF pass and RTS smoothing (states, covariances,
# Jacobians, gains and the per-row tuples of the scalar recursion)
_BYTES_PER_STEP = 1800.0


# --------------------------------------------------------------------------- #
# Pure helpers                                                                #
# --------------------------------------------------------------------------- #


def _check_steps(steps):
    """``steps`` as a list of ints (row numbers), or an error naming it."""
    try:
        values = list(steps)
    except TypeError:
        raise TypeError(f"steps must be an iterable of ints; got {steps!r}.") from None
    out = []
    for value in values:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, Integral):
            raise TypeError(f"steps must hold ints (row numbers); got {value!r}.")
        out.append(int(value))
    return out


def _positive_definite(P):
    """Whether the symmetric matrix ``P`` is positive definite (Cholesky succeeds)."""
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True


@dataclass(frozen=True, eq=False)
class _Settings:
    """The parameters ``predict`` uses, validated and fixed by ``fit``."""

    composed: bool
    method: str
    motion_model: str
    wheelbase: float
    beacons: np.ndarray | None  # (n_beacons, 2), in the data's units
    initial_state: np.ndarray | None  # (3,), in the data's units
    initial_covariance: np.ndarray | None  # (3, 3), in the data's units
    n_particles: int
    n_runs: int
    resampling: object


# --------------------------------------------------------------------------- #
# Estimator                                                                   #
# --------------------------------------------------------------------------- #


class KalmanSmoother(FittedSettingsMixin, DocLinkMixin, RegressorMixin, BaseEstimator):
    """Filter or smooth noisy positions with unicycle or bicycle kinematics.

    Post-processes a time-ordered sequence of noisy position observations (or
    ranges to known beacons) with the vehicle's control inputs, as [1]_ does
    with the group lasso positions (section 3.4): the extended Kalman filter
    (3.11)-(3.15), the EKF followed by extended Rauch-Tung-Striebel smoothing
    [2]_, a particle filter, or open-loop dead reckoning.

    Rows are time steps. ``X`` holds ``[obs_x, obs_y, u, eta, dt]`` (positions),
    ``[r_1, ..., r_B, u, eta, dt]`` (``beacons`` given) or, with ``estimator``,
    ``[features..., u, eta, dt]``. The controls of row ``i`` drive the state
    from row ``i - 1`` to row ``i``; ``dt`` is the time since the previous row.
    A NaN observation (any NaN feature in composed mode) is missing: that row is
    only predicted ([1]_ section 3.5.1). A DataFrame whose columns are named ``u``,
    ``eta`` and ``dt`` may hold them in any position. The controls must be
    finite and ``dt >= 0`` (``dt = 0``: no motion, no process noise). ``X`` is
    one sequence (do not stack several: the filter would link them); call
    ``predict`` once per sequence, they share the fitted noises.

    Parameters
    ----------
    estimator : regressor or None, default=None
        A localizer from features to positions (e.g.
        :class:`~sklearn_predmodels.linear_model.GroupLassoLocalizer`), fitted on
        the rows that have features; its predictions are the observations
        ("Group LASSO + EKF").
    method : {"rts", "ekf", "pf", "open_loop"}, default="rts"
        Smoother, filter, particle filter, or dead reckoning.
    motion_model : {"unicycle", "bicycle"}, default="unicycle"
        ``eta`` is the turn rate (unicycle) or the front-wheel angle
        (bicycle, [1]_ eq. (3.9)).
    wheelbase : float, default=1.0
        ``L`` of the bicycle model (metres).
    beacons : array-like of shape (n_beacons, 2) or None, default=None
        Known beacon positions: the observations are ranges to them.
    observation_noise : float or None, default=None
        ``sigma_e`` of (3.13) (per axis, or per range). None estimates it in
        ``fit`` from ``y`` as the RMS observation error (the rule of [1]_; in
        composed mode from out-of-fold predictions of ``estimator``), or, when
        ``fit`` gets no ``y``, by maximising the EKF likelihood.
    process_noise : array-like of shape (2,) or None, default=None
        ``(q_p, q_psi)``: ``Sigma_omega = dt diag(q_p^2, q_p^2, q_psi^2)``.
        None estimates them in ``fit`` by maximum likelihood: of the true
        track ``y`` through the controls when ``y`` is given, otherwise of the
        observations.
    initial_state : array-like of shape (3,) or None, default=None
        ``(x, y, psi)`` at row 0 of the sequences given to ``predict`` (and to
        ``fit`` without ``y``; with ``y`` the training start is fitted to the
        true track). None fits it to the first observations of each sequence
        (see Notes).
    initial_covariance : array-like of shape (3, 3) or (3,), or None, default=None
        Prior covariance at row 0 (a diagonal if 1-D). None uses
        ``diag(sigma_e^2, sigma_e^2, 0.1^2)`` (ranges: the squared range noise).
    n_particles : int, default=800
        Particles of ``method="pf"`` (800 in [1]_).
    n_runs : int, default=1
        Independent particle-filter runs; ``predict`` averages them,
        ``predict_runs`` returns each and ``run_rmse`` the mean and standard
        deviation of their RMSEs ([1]_ Table 3.1, "(mu, sigma)").
    resampling : {"systematic", "stratified", "residual", "multinomial"} or callable, \
            default="systematic"
        Resampling scheme of ``method="pf"``: the schemes of
        ``filterpy.monte_carlo``, batched over runs and drawn from the
        generator seeded by ``random_state`` (equal to filterpy's functions on
        the same uniform draws; ``"residual"`` forms the residuals as
        ``N w - floor(N w)``, see
        :func:`~sklearn_predmodels.filtering._particle_filter.residual_resample`).
        A callable ``f(weights) -> indexes`` is applied to each run's weights,
        e.g. ``filterpy.monte_carlo.systematic_resample`` itself; filterpy's
        functions draw from NumPy's global generator, which ``random_state``
        does not seed. Its output must be ``n_particles`` integer indexes in
        ``[0, n_particles)`` (else a ``TypeError`` or ``ValueError`` naming
        ``resampling``).
    random_state : int, RandomState instance or None, default=None
        Seeds the particle filter and the composed-mode folds.
    verbose : int, default=0
        Progress lines through the ``"sklearn_predmodels"`` logger (printed
        when logging is not configured; see
        :mod:`sklearn_predmodels.utils._progress`): the estimated noises and
        likelihood; while noises are fitted by maximum likelihood, also every
        20th EKF pass (long sequences); each particle-filter run (particles,
        rows, scheme, seconds). 0 is silent.

    Attributes
    ----------
    estimator_ : regressor
        Fitted localizer (composed mode only).
    observation_noise_ : float
        ``sigma_e`` used (given, or estimated in ``fit``).
    process_noise_ : ndarray of shape (2,)
        ``(q_p, q_psi)`` used (given, or estimated in ``fit``).
    log_likelihood_ : float
        EKF log-likelihood of the training observations.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Defined when X has string column names.

    See Also
    --------
    sklearn_predmodels.linear_model.GroupLassoLocalizer : The localizer of [1]_.
    sklearn_predmodels.filtering.kalman_smooth_diagonal : Linear-Gaussian
        smoother for independent sites (chapter 4).

    Notes
    -----
    ``Sigma_omega`` of (3.9) is scaled with ``dt`` (a white-noise density), so
    sequences with varying sampling periods, or missing rows, share one
    ``process_noise``. The EKF updates with ``P = P^- - K S K^T``, which equals
    (3.14). The extended RTS smoother reuses the forward Jacobians. The
    particle filter is a bootstrap filter that resamples (``resampling``,
    systematic by default) at every observed row; rows without observations
    keep uniform weights ([1]_ section 3.5.1).

    Parameters. ``fit`` validates and fixes every parameter the output
    methods use (``method``, the motion model, ``beacons``, the prior, the
    particle-filter settings): ``set_params`` on a fitted model changes
    ``predict``, ``predict_states``, ``predict_runs`` and ``predict_particles``
    only after the next ``fit``. ``verbose`` is read by each call.

    Noise estimation. ``sigma_e`` follows [1]_ (the RMS error of the
    observations against ``y``). [1]_ leaves ``Sigma_omega`` open; here it
    is a maximum-likelihood estimate, by Nelder-Mead on the EKF innovation
    likelihood. With ``y`` the likelihood is that of the true track (the
    motion noise is a property of the vehicle and its controls); scoring the
    observations instead would read the time-correlated errors of an
    appearance-based localizer (nearby images look alike) as motion. Without
    ``y`` the observations are all there is.

    With ``initial_state=None`` the start pose is the rigid placement of the
    open-loop track that best fits the first observations (at least ten of
    each observed coordinate, over a distance that scales with ``sigma_e``;
    the search starts from the first available value of each coordinate, so
    ``obs_x`` may be missing for a while when ``obs_y`` is not); open loop
    uses the same start. Give ``initial_state`` when the start is known.

    Long sequences. From 20,000 rows on, the noise search (positions, or the
    true track ``y``; not ranges) evaluates a blocked likelihood: the rows are
    cut into blocks of 250 that are filtered in lockstep, each from the
    predicted state of a sequential pass ([1]_ eqs. (3.11)-(3.15) unchanged).
    A first Nelder-Mead round runs on evenly spread blocks of about 100,000
    rows in all, a second on every block with priors from a sequential pass
    at the first round's optimum, where the blocked and sequential
    likelihoods agree (the filter is Markov). The estimate is linear in the
    steps (timings in the user guide). The extended RTS smoother solves its
    affine backward recursions in blocks of about ``sqrt(n)`` rows, also
    linear.

    Limits. Lengths (positions, ranges, speeds, the wheelbase, the position
    noises) are divided internally by a power of two near their magnitude,
    so data in any length unit from ``1e-300`` to ``1e300`` gives the same
    estimates in that unit (tested); a given ``observation_noise`` or
    ``process_noise[0]`` more than a factor ``1e150`` away from the data's
    lengths raises a ``ValueError`` naming it. Memory: about 1.8 kB per row
    (the filter and smoother passes) and ``24 n_runs (6 n_particles + n)``
    bytes for the particle filter; the memory guard
    (:func:`sklearn_predmodels.utils.memory_budget`, 4 GiB by default, about
    2.4 million rows) refuses larger inputs before any pass.

    *Sample weights.* ``fit`` takes no ``sample_weight``. The rows are the
    time steps of one sequence linked by the motion model (3.9); a weight per
    row can only mean a scaled observation noise ``sigma_e^2 / w_i`` in the
    update (3.13)-(3.15), which is possible but not implemented. A missing
    observation (NaN) is the supported way to leave a row out of the update.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.
       Chapter 3: eqs. (3.9)-(3.15), section 3.5, Table 3.1, Figures 3.3, 3.5,
       3.8, 3.10.
    .. [2] H. Rauch, F. Tung, C. Striebel, "Maximum likelihood estimates of
       linear dynamic systems", AIAA J., 1965.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.filtering import KalmanSmoother
    >>> rng = np.random.default_rng(0)
    >>> n = 200
    >>> controls = np.c_[np.full(n, 1.0), np.full(n, 0.1), np.full(n, 0.5)]
    >>> psi = 0.05 * np.arange(n)
    >>> truth = np.c_[np.cumsum(0.5 * np.cos(psi)), np.cumsum(0.5 * np.sin(psi))]
    >>> obs = truth + 0.5 * rng.normal(size=truth.shape)
    >>> X = np.c_[obs, controls]
    >>> model = KalmanSmoother(process_noise=(0.05, 0.01)).fit(X, truth)
    >>> rmse = lambda p: np.sqrt(np.mean(np.sum((p - truth) ** 2, axis=1)))
    >>> bool(rmse(model.predict(X)) < rmse(obs))
    True
    """

    # a model pickled before fit stored its settings (see FittedSettingsMixin)
    _fitted_settings = {"_settings_": lambda self: self._settings()}

    _parameter_constraints: dict = {
        "estimator": [HasMethods(["fit", "predict"]), None],
        "method": [StrOptions({"rts", "ekf", "pf", "open_loop"})],
        "motion_model": [StrOptions(set(MOTION_MODELS))],
        "wheelbase": [NumberInterval(Real, 0, None, closed="neither")],
        "beacons": ["array-like", None],
        "observation_noise": [NumberInterval(Real, 0, None, closed="neither"), None],
        "process_noise": ["array-like", None],
        "initial_state": ["array-like", None],
        "initial_covariance": ["array-like", None],
        "n_particles": [NumberInterval(Integral, 1, None, closed="left")],
        "n_runs": [NumberInterval(Integral, 1, None, closed="left")],
        "resampling": [StrOptions(set(RESAMPLING_SCHEMES)), callable],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        estimator=None,
        *,
        method="rts",
        motion_model="unicycle",
        wheelbase=1.0,
        beacons=None,
        observation_noise=None,
        process_noise=None,
        initial_state=None,
        initial_covariance=None,
        n_particles=800,
        n_runs=1,
        resampling="systematic",
        random_state=None,
        verbose=0,
    ):
        self.estimator = estimator
        self.method = method
        self.motion_model = motion_model
        self.wheelbase = wheelbase
        self.beacons = beacons
        self.observation_noise = observation_noise
        self.process_noise = process_noise
        self.initial_state = initial_state
        self.initial_covariance = initial_covariance
        self.n_particles = n_particles
        self.n_runs = n_runs
        self.resampling = resampling
        self.random_state = random_state
        self.verbose = verbose

    # ---------------------------------------------------------------- input
    def _settings(self):
        """The validated parameters that ``predict`` reads (after ``fit``)."""
        beacons = x0 = P0 = None
        if self.beacons is not None:
            beacons = float_parameter(self.beacons, "beacons", finite=False)
            if beacons.ndim != 2 or beacons.shape[1] != 2 or len(beacons) == 0:
                raise ValueError(
                    f"beacons must have shape (n_beacons, 2); got {beacons.shape}."
                )
            if not np.all(np.isfinite(beacons)):
                raise ValueError("beacons must be finite.")
        if self.initial_state is not None:
            x0 = float_parameter(self.initial_state, "initial_state", finite=False)
            x0 = x0.reshape(-1)
            if x0.shape != (3,) or not np.all(np.isfinite(x0)):
                raise ValueError("initial_state must be 3 finite numbers (x, y, psi).")
        if self.initial_covariance is not None:
            P0 = float_parameter(
                self.initial_covariance, "initial_covariance", finite=False
            )
            if P0.shape == (3,):
                P0 = np.diag(P0)
            if P0.shape != (3, 3) or not np.all(np.isfinite(P0)):
                raise ValueError(
                    "initial_covariance must be finite, of shape (3,) or (3, 3); "
                    f"got shape {P0.shape}."
                )
            if not np.allclose(P0, P0.T, rtol=1e-10, atol=0.0):
                raise ValueError("initial_covariance must be symmetric.")
            if not _positive_definite(P0):
                raise ValueError("initial_covariance must be positive definite.")
        return _Settings(
            composed=self.estimator is not None,
            method=self.method,
            motion_model=self.motion_model,
            wheelbase=float(self.wheelbase),
            beacons=beacons,
            initial_state=x0,
            initial_covariance=P0,
            n_particles=int(self.n_particles),
            n_runs=int(self.n_runs),
            resampling=self.resampling,
        )

    def _check_sizes(self, n, method=None):
        """Memory guard: the EKF/RTS passes over ``n`` rows and the particles."""
        settings = self._settings_
        check_memory(
            _BYTES_PER_STEP * float(n),
            f"the filter and smoother passes over n_samples={n} rows",
            "filter the sequence in shorter pieces",
        )
        if (method or settings.method) == "pf":
            runs, parts = float(settings.n_runs), float(settings.n_particles)
            check_memory(
                8.0 * 3 * runs * (6.0 * parts + float(n)),
                f"the particle filter's n_runs={settings.n_runs} x "
                f"n_particles={settings.n_particles} particles over {n} rows",
                "lower n_particles or n_runs",
            )

    def _split(self, X):
        """Observation part and controls of validated ``X``."""
        names = getattr(self, "feature_names_in_", None)
        if names is not None and set(CONTROL_NAMES) <= set(names):
            names = list(names)
            ctrl_idx = [names.index(c) for c in CONTROL_NAMES]
            where = "the columns named u, eta, dt"
        else:
            ctrl_idx = [X.shape[1] - 3, X.shape[1] - 2, X.shape[1] - 1]
            where = "the last three columns of X"
        rest = [j for j in range(X.shape[1]) if j not in ctrl_idx]
        Z, C = X[:, rest], X[:, ctrl_idx]
        bad = ~np.isfinite(C)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(
                f"the control columns (u, eta, dt: {where}) must be finite; "
                f"{CONTROL_NAMES[j]} is {C[i, j]} at row {i} "
                f"({int(bad.any(axis=1).sum())} row(s) affected). NaN marks a "
                "missing observation only in the observation columns."
            )
        if np.any(C[:, 2] < 0):
            i = int(np.flatnonzero(C[:, 2] < 0)[0])
            raise ValueError(
                f"the time steps dt (time since the previous row; u, eta, dt: "
                f"{where}) must be >= 0; dt is {C[i, 2]} at row {i}."
            )
        return Z, C

    def _check_width(self, n_obs_cols):
        beacons = self._settings_.beacons
        if self._settings_.composed:
            if n_obs_cols < 1:
                raise ValueError(
                    "composed mode needs X = [features..., u, eta, dt] with at "
                    f"least one feature; got {n_obs_cols + 3} columns."
                )
            if beacons is not None:
                raise ValueError("beacons cannot be combined with estimator.")
            return
        expected = 2 if beacons is None else len(beacons)
        if n_obs_cols != expected:
            if beacons is None:
                layout = "[obs_x, obs_y, u, eta, dt]"
            elif expected == 1:
                layout = "[r_1, u, eta, dt] (one range per beacon)"
            else:
                layout = f"[r_1, ..., r_{expected}, u, eta, dt] (one range per beacon)"
            raise ValueError(
                f"X must have {expected + 3} columns {layout}; got {n_obs_cols + 3}."
            )

    def _observations(self, Z):
        """Observation matrix (NaN where missing) from the observation columns."""
        if not self._settings_.composed:
            return Z
        obs = np.full((len(Z), 2), np.nan)
        rows = np.isfinite(Z).all(axis=1)
        if rows.any():
            obs[rows] = np.asarray(self.estimator_.predict(Z[rows])).reshape(-1, 2)
        return obs

    @staticmethod
    def _check_y(y, n):
        y = float_parameter(y, "y", finite=False)
        if y.ndim != 2 or y.shape != (n, 2):
            raise ValueError(
                "y must hold the true planar positions, shape (n_samples, 2); "
                f"got shape {y.shape}."
            )
        return y

    # ------------------------------------------------------------- the model
    def _vehicle(self):
        """The fitted settings in the internal length unit chosen by ``fit``."""
        return ScaledVehicle.from_settings(self._settings_, self._unit)

    def _check_noise_scale(self, q, lengths, unit):
        """Given noises within 1e150 of the data's length unit (squares representable).

        ``lengths`` maps the inputs that set the unit to their values; the
        message names the largest.
        """
        peaks = {
            key: float(np.max(np.abs(v[np.isfinite(v)]), initial=0.0))
            for key, v in lengths.items()
            if v is not None
        }
        largest = max(peaks, key=peaks.get) if peaks else "the data"
        for name, value in (
            ("observation_noise", self.observation_noise),
            ("process_noise[0] (q_position)", None if q is None else q[0]),
        ):
            if value is None or value == 0:
                continue
            ratio = float(value) / unit
            if not 1e-150 <= ratio <= 1e150:
                raise ValueError(
                    f"{name}={float(value):.3g} is out of range for data whose "
                    f"lengths are of magnitude {unit:.3g} (the largest in "
                    f"{largest}): the noise must lie "
                    "within a factor 1e150 of them (its square would overflow or "
                    "underflow double precision); check the units."
                )
        if q is not None and q[1] > 1e150:
            raise ValueError(
                f"process_noise[1] (q_heading)={q[1]:.3g} rad/sqrt(s) is out of range "
                "(at most 1e150: its square would overflow double precision)."
            )

    def _process_noise(self, noise):
        q = float_parameter(noise, "process_noise", finite=False).reshape(-1)
        if q.shape != (2,) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise ValueError(
                "process_noise must be two non-negative numbers (q_position, "
                f"q_heading); got {noise!r}."
            )
        return q

    def _max_likelihood(self, vehicle, obs, C, sigma_e, q, positions=False):
        """Maximum-likelihood noises where ``sigma_e`` or ``q`` is None (:func:`fit_noises`).

        ``positions=True`` scores position observations whatever ``beacons``
        (used for the true track ``y``).
        """
        ranges = vehicle.beacons is not None
        blocked = (positions or not ranges) and len(C) >= _BLOCK_MIN_STEPS
        report = VerboseReporter(type(self).__name__, self.verbose)
        result = fit_noises(
            vehicle,
            obs,
            C,
            sigma_e,
            q,
            positions=positions,
            blocked=blocked,
            block_len=_BLOCK_LEN,
            search_steps=_BLOCK_SEARCH_STEPS,
            report=report,
        )
        report(
            f"maximum likelihood: {result.n_iter} iterations, "
            f"{result.n_passes} EKF passes" + (" (blocked)" if blocked else "")
        )
        return result.observation_noise, result.process_noise

    def _validate_fit_data(self, X, y):
        """``X`` (and ``y``) validated; ``y`` as true positions of shape (n, 2)."""
        if y is None:
            X = validate_data(
                self,
                X,
                ensure_all_finite="allow-nan",
                dtype=float,
                ensure_min_features=4,
            )
            return X, None
        X, y = validate_data(
            self,
            X,
            y,
            ensure_all_finite="allow-nan",
            dtype=float,
            ensure_min_features=4,
            multi_output=True,
            y_numeric=True,
        )
        return X, y

    def _fit_unit(self, Z, C, y, q_given):
        """The internal length unit of the training data; checks the given noises."""
        x0_given = self._settings_.initial_state
        lengths = {
            "the observations in X": None if self.estimator is not None else Z,
            "y": y,
            "beacons": self._settings_.beacons,
            "the steps u * dt": C[:, 0] * C[:, 2],
            "initial_state": None if x0_given is None else x0_given[:2],
        }
        unit = length_unit(*lengths.values())
        self._check_noise_scale(q_given, lengths, unit)
        return unit

    def _fit_localizer(self, Z, y, unit, rng):
        """Fit ``estimator_`` (composed mode).

        Returns the RMS out-of-fold error of its positions, in the internal
        unit, when ``observation_noise`` is None (else None).
        """
        if y is None:
            raise ValueError("composed mode (estimator given) needs y to fit it.")
        rows = np.isfinite(Z).all(axis=1)
        if rows.sum() < 2:
            raise ValueError("composed mode needs at least 2 rows with features.")
        self.estimator_ = clone(self.estimator).fit(Z[rows], y[rows])
        if self.observation_noise is not None:
            return None
        n_folds = min(5, int(rows.sum()))
        oof = cross_val_predict(
            clone(self.estimator),
            Z[rows],
            y[rows],
            cv=KFold(n_folds, shuffle=True, random_state=rng.randint(2**31)),
        )
        return float(np.sqrt(np.mean(((oof - y[rows]) / unit) ** 2)))

    def _observation_noise(self, vehicle, obs, y, sigma_oof):
        """``sigma_e`` in the internal unit: given, the RMS error against ``y``, or None."""
        if self.observation_noise is not None:
            return float(self.observation_noise) / vehicle.unit
        if self.estimator is not None:
            return max(sigma_oof, 1e-9)
        if y is None:
            return None  # estimated by maximum likelihood
        resid = obs - measure_states(np.c_[y, np.zeros(len(y))], vehicle.beacons)
        if not np.isfinite(resid).any():
            raise ValueError(
                "no observations to estimate observation_noise from (every "
                "observation is NaN); give observation_noise."
            )
        return max(float(np.sqrt(np.nanmean(resid**2))), 1e-9)

    def _fit_noises(self, vehicle, obs, C, y, sigma_e, q):
        """The noises left unknown (None), by maximum likelihood."""
        if q is None and y is not None:
            # the vehicle's motion noise from its true track: EKF likelihood of
            # y (whose own small noise level is fitted alongside, a nuisance)
            _, q = self._max_likelihood(vehicle, y, C, None, None, positions=True)
        if q is None or sigma_e is None:
            if not np.isfinite(obs).any():
                raise ValueError(
                    "observation_noise and process_noise default to maximum-likelihood "
                    "estimates from the observations; there are none. Give them."
                )
            sigma_e, q = self._max_likelihood(vehicle, obs, C, sigma_e, q)
        return sigma_e, q

    @fit_context(prefer_skip_nested_validation=False)
    def fit(self, X, y=None):
        """Fit the localizer (composed mode) and the noise levels.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_columns)
            One time-ordered sequence (see the class docstring for the layout).
        y : array-like of shape (n_samples, 2) or None, default=None
            True positions. Needed to fit ``estimator``; without it the
            unknown noises are maximum-likelihood estimates from the
            observations alone.

        Returns
        -------
        self : KalmanSmoother
        """
        X, y = self._validate_fit_data(X, y)
        # the parameters predict reads, fixed here (set_params waits for a refit)
        self._settings_ = self._settings()
        self._check_sizes(len(X))
        Z, C = self._split(X)
        self._check_width(Z.shape[1])
        q_given = (
            None
            if self.process_noise is None
            else self._process_noise(self.process_noise)
        )
        rng = check_random_state(self.random_state)
        if y is not None:
            y = self._check_y(y, len(X))
            if not np.all(np.isfinite(y)):
                raise ValueError("y must be finite.")
        self._unit = unit = self._fit_unit(Z, C, y, q_given)
        vehicle = ScaledVehicle.from_settings(self._settings_, unit)
        sigma_oof = None
        if self.estimator is not None:
            sigma_oof = self._fit_localizer(Z, y, unit, rng)
        obs = self._observations(Z) / unit
        C = vehicle.controls(C)
        if y is not None:
            y = y / unit
        q = None if q_given is None else q_given / np.array([unit, 1.0])
        sigma_e = self._observation_noise(vehicle, obs, y, sigma_oof)
        sigma_e, q = self._fit_noises(vehicle, obs, C, y, sigma_e, q)

        self._sigma, self._q = sigma_e, np.asarray(q, dtype=float)
        self.observation_noise_ = sigma_e * unit
        self.process_noise_ = self._q * np.array([unit, 1.0])
        # with y the training start is read off the true track
        train_prior = (
            None if y is None else vehicle.prior(y, C, sigma_e, positions=True)
        )
        # the density of the observations in their own units: each observed
        # component divided by the unit contributes -log(unit)
        self.log_likelihood_ = float(
            vehicle.ekf(obs, C, sigma_e, q, train_prior, keep=())["log_likelihood"]
        ) - float(np.isfinite(obs).sum()) * math.log(unit)
        self._pf_seed = int(rng.randint(2**31 - 1))
        VerboseReporter(type(self).__name__, self.verbose)(
            f"sigma_e={self.observation_noise_:.4g} "
            f"q_position={self.process_noise_[0]:.4g} "
            f"q_heading={q[1]:.4g} log-likelihood={self.log_likelihood_:.4f}"
        )
        return self

    # ------------------------------------------------------------ prediction
    def _prepare(self, X, method=None):
        check_is_fitted(self)
        X = validate_data(
            self, X, reset=False, ensure_all_finite="allow-nan", dtype=float
        )
        self._check_sizes(len(X), method)
        Z, C = self._split(X)
        self._check_width(Z.shape[1])
        vehicle = self._vehicle()
        obs = self._observations(Z) / vehicle.unit
        C = vehicle.controls(C)
        self._check_prediction_scale(obs, C)
        return obs, C, vehicle

    def _check_prediction_scale(self, obs, C):
        """Refuse lengths far outside the fitted unit (their squares overflow).

        ``fit`` chose the internal length unit from its data; observations or
        steps ``u * dt`` more than ``1e150`` times larger in that unit would
        overflow the covariances (the noises are within ``1e150`` of it).
        """
        for what, values in (
            ("observations", obs),
            ("steps u * dt", C[:, 0] * C[:, 2]),
        ):
            finite = np.abs(values[np.isfinite(values)])
            peak = float(finite.max()) if finite.size else 0.0
            if peak > 1e150:
                raise ValueError(
                    f"X holds {what} up to {peak * self._unit:.3g}, more than 1e150 "
                    f"times the lengths the model was fitted on (magnitude "
                    f"{self._unit:.3g}): their squares overflow double precision. "
                    "Give X in the units of the training data, or fit on data in "
                    "these units."
                )

    def _to_units(self, states, covariances=None):
        """States (and covariances) from the internal length unit to the data's."""
        if self._unit == 1.0:
            return states if covariances is None else (states, covariances)
        d = np.array([self._unit, self._unit, 1.0])
        states = states * d
        if covariances is None:
            return states
        return states, covariances * np.outer(d, d)

    def _run_pf(self, vehicle, obs, C, snapshot_steps=()):
        settings = self._settings_
        x0, P0 = vehicle.prior(obs, C, self._sigma)
        m = obs.shape[1]
        scheme = getattr(settings.resampling, "__name__", settings.resampling)
        report = VerboseReporter(type(self).__name__, self.verbose)
        report(
            f"particle filter: {settings.n_runs} run(s) x {settings.n_particles} "
            "particles "
            f"over {len(obs)} rows ({int(np.isfinite(obs).any(axis=1).sum())} "
            f"observed), {scheme} resampling"
        )
        start = time.perf_counter()
        result = particle_filter(
            x0,
            P0,
            C,
            obs,
            process_covariances(C, self._q),
            self._sigma**2 * np.eye(m),
            model=settings.motion_model,
            wheelbase=vehicle.wheelbase,
            beacons=vehicle.beacons,
            n_particles=settings.n_particles,
            n_runs=settings.n_runs,
            rng=np.random.default_rng(self._pf_seed),
            snapshot_steps=snapshot_steps,
            resampling=settings.resampling,
        )
        report(f"particle filter: done in {time.perf_counter() - start:.2f} s")
        return result

    def predict_states(self, X):
        """States and covariances ``P_i`` of every row ([1]_ Figure 3.3).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_columns)

        Returns
        -------
        states : ndarray of shape (n_samples, 3)
            ``(x, y, psi)``: filtered (ekf), smoothed (rts), particle means
            averaged over runs (pf) or dead reckoning (open_loop).
        covariances : ndarray of shape (n_samples, 3, 3)
            Their covariances (open loop: propagated by (3.11) without updates;
            pf: the spread of the run means, zero for one run).

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.
        """
        check_is_fitted(self)
        return self._states(X, self._settings_.method)

    def _states(self, X, method):
        """:meth:`predict_states` by ``method`` (the fitted one, or another)."""
        obs, C, vehicle = self._prepare(X, method)
        if method == "pf":
            est, _ = self._run_pf(vehicle, obs, C)
            dev = est - est.mean(axis=0)
            cov = np.einsum("rni,rnj->nij", dev, dev) / max(len(est) - 1, 1)
            return self._to_units(est.mean(axis=0), cov)
        if method == "open_loop":
            prior = vehicle.prior(obs, C, self._sigma)
            result = vehicle.ekf(
                np.full_like(obs, np.nan), C, self._sigma, self._q, prior
            )
            return self._to_units(result["x_filt"], result["P_filt"])
        result = vehicle.ekf(obs, C, self._sigma, self._q)
        if method == "ekf":
            return self._to_units(result["x_filt"], result["P_filt"])
        return self._to_units(*rts_smooth(result))

    def predict_runs(self, X):
        """Positions of each Monte Carlo run (one run for deterministic methods).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_columns)

        Returns
        -------
        positions : ndarray of shape (n_runs, n_samples, 2)
        """
        obs, C, vehicle = self._prepare(X)
        if self._settings_.method == "pf":
            return self._run_pf(vehicle, obs, C)[0][..., :2] * self._unit
        return self.predict(X)[None]

    def run_rmse(self, X, y):
        """Mean and standard deviation over the runs of the RMSE (2.12) against ``y``.

        Table 3.1 of [1]_ reports the particle filter as ``(mu, sigma)`` of
        the localization RMSE over independent Monte Carlo runs: this is that
        pair for the ``n_runs`` runs of :meth:`predict_runs` (a deterministic
        method has one run and ``sigma = 0``).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_columns)
        y : array-like of shape (n_samples, 2)
            True positions.

        Returns
        -------
        mean, std : float
            Of the per-run RMSEs (``std`` with ``ddof=0``).

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.
        """
        runs = self.predict_runs(X)
        y = self._check_y(y, runs.shape[1])
        if not np.all(np.isfinite(y)):
            raise ValueError("y must be finite.")
        err = runs - y[None]
        # divided by the largest error first: positions in any units square
        # without overflow
        peak = float(np.max(np.abs(err))) if err.size else 0.0
        peak = peak if 0 < peak < np.inf else 1.0
        if not np.isfinite(np.max(np.abs(err), initial=0.0)):
            raise ValueError(
                "the errors runs - y overflow double precision: y is far from the "
                "predicted positions (check its units)."
            )
        rmse = peak * np.sqrt(np.mean(np.sum((err / peak) ** 2, axis=2), axis=1))
        return float(rmse.mean()), float(rmse.std())

    def predict_particles(self, X, steps):
        """Run 0's particles and weights at the given rows ([1]_ Figure 3.10).

        Runs the particle filter of ``method="pf"`` (with ``n_particles`` and
        the fitted noises) whatever ``method`` is.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_columns)
        steps : iterable of int

        Returns
        -------
        snapshots : dict of int to (particles (n_particles, 3), weights (n_particles,))

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral dissertation.
        """
        obs, C, vehicle = self._prepare(X, "pf")
        steps = _check_steps(steps)
        if any(s < 0 or s >= len(obs) for s in steps):
            raise ValueError(f"steps must lie in [0, {len(obs)}); got {steps}.")
        snapshots = self._run_pf(vehicle, obs, C, snapshot_steps=steps)[1]
        return {
            step: (self._to_units(particles), weights)
            for step, (particles, weights) in snapshots.items()
        }

    def predict(self, X):
        """Filtered, smoothed, particle or open-loop positions of every row.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_columns)

        Returns
        -------
        positions : ndarray of shape (n_samples, 2)
        """
        check_is_fitted(self)
        return self._positions(X, self._settings_.method)

    def _positions(self, X, method):
        """:meth:`predict` by ``method`` (the fitted one, or another)."""
        if method == "open_loop":
            obs, C, vehicle = self._prepare(X, method)
            x0, _ = vehicle.prior(obs, C, self._sigma)
            track = dead_reckoning(x0, C, vehicle.motion_model, vehicle.wheelbase)
            return track[:, :2] * self._unit
        return self._states(X, method)[0][:, :2]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False
        tags.target_tags.required = False
        return tags
