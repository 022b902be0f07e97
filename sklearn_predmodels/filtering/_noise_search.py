"""Maximum-likelihood noise levels of the vehicle EKF: Nelder-Mead over the log-noises.

:func:`fit_noises` estimates the unknown of ``(sigma_e, (q_p, q_psi))`` by
maximising the EKF innovation likelihood of the observations (or of the true
track, ``positions=True``). :class:`NoiseLikelihood` is the objective: it
holds the data, turns the search variables into noises and counts its EKF
passes. Long sequences use :class:`BlockedNoiseLikelihood`, the same
likelihood with blocks of rows filtered in lockstep (linear in the steps).
"""

from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize

from ._ekf import block_layout, block_loglik, block_starts
from ._vehicle import default_initial_covariance


class NoiseSearchResult(NamedTuple):
    """What :func:`fit_noises` found, in the internal length unit."""

    observation_noise: float
    process_noise: np.ndarray
    n_iter: int  # Nelder-Mead iterations (of the last round when blocked)
    n_passes: int  # EKF passes, sequential or blocked
    blocked: bool


def provisional_scale(obs):
    """A first observation-noise scale: RMS successive difference / sqrt(2)."""
    diffs = np.diff(obs, axis=0)
    diffs = diffs[np.isfinite(diffs)]
    scale = float(np.sqrt(np.median(diffs**2) / 2.0)) if diffs.size else 1.0
    finite = obs[np.isfinite(obs)]
    magnitude = float(np.max(np.abs(finite))) if finite.size else 0.0
    return max(scale, 1e-9 * magnitude) or 1.0


def search_start(scale, controls, fit_sigma, fit_q):
    """Start and offset of the search variables ``theta`` (log-noises).

    The log-noises are bounded relative to the data's units (positions in
    units of ``scale``, time in units of the mean step), not in absolute
    terms, so that positions in mm or km give the same estimates; the heading
    noise starts at 0.05 rad/sqrt(s) whatever the time unit.

    Returns
    -------
    start, offset : ndarray of shape (n_fitted,)
        ``theta`` holds ``(log q_p, log q_psi)`` when ``fit_q``, then
        ``log sigma_e`` when ``fit_sigma``.
    """
    n = len(controls)
    dt_mean = max(float(np.mean(controls[1:, 2])) if n > 1 else 1.0, 1e-12)
    log_pos, log_time = np.log(scale), 0.5 * np.log(dt_mean)
    start, offset = [], []
    if fit_q:
        start += [np.log(0.3 * scale) - log_time, np.log(0.05)]
        offset += [log_pos - log_time, -log_time]
    if fit_sigma:
        start += [np.log(scale)]
        offset += [log_pos]
    return np.array(start), np.array(offset)


class NoiseLikelihood:
    """Negative EKF log-likelihood of the log-noises ``theta``; counts its passes.

    Parameters
    ----------
    vehicle : ScaledVehicle
        The model, in the internal length unit.
    observations : ndarray of shape (n, m)
    controls : ndarray of shape (n, 3)
    initial_state : ndarray of shape (3,)
        Prior mean at row 0 (fixed during the search).
    observation_noise : float or None
        ``sigma_e``; None fits it (the last entry of ``theta``).
    process_noise : ndarray of shape (2,) or None
        ``(q_p, q_psi)``; None fits them (the first two entries of ``theta``).
    offset : ndarray
        Centre of the box ``offset + [-15, 8]`` that bounds ``theta``.
    positions : bool
        Read ``observations`` as positions whatever the vehicle's beacons.
    report : VerboseReporter
        Every 20th pass is reported.

    Attributes
    ----------
    n_passes : int
        Likelihood evaluations scored so far.
    """

    def __init__(
        self,
        vehicle,
        observations,
        controls,
        initial_state,
        *,
        observation_noise,
        process_noise,
        offset,
        positions,
        report,
    ):
        self.vehicle = vehicle
        self.observations = observations
        self.controls = controls
        self.initial_state = initial_state
        self.observation_noise = observation_noise
        self.process_noise = process_noise
        self.offset = offset
        self.positions = positions
        self.report = report
        self.n_passes = 0

    def noises(self, theta):
        """``(sigma_e, q)`` at the search variables ``theta`` (clipped to the box)."""
        theta = self.offset + np.clip(theta - self.offset, -15.0, 8.0)
        fit_q, fit_sigma = self.process_noise is None, self.observation_noise is None
        q = np.exp(theta[:2]) if fit_q else self.process_noise
        sigma_e = float(np.exp(theta[-1])) if fit_sigma else self.observation_noise
        return sigma_e, q

    def initial_covariance(self, sigma_e):
        """Prior covariance at row 0: the given one, or the default at ``sigma_e``."""
        P0 = self.vehicle.initial_covariance
        return default_initial_covariance(sigma_e) if P0 is None else P0

    def filter(self, theta, keep=()):
        """One sequential EKF pass at ``theta`` (``keep``: rows whose prediction to return)."""
        sigma_e, q = self.noises(theta)
        prior = (self.initial_state, self.initial_covariance(sigma_e))
        return self.vehicle.ekf(
            self.observations, self.controls, sigma_e, q, prior, self.positions, keep
        )

    def block_priors(self, theta, starts):
        """Predicted states and covariances at the rows ``starts`` (a sequential pass)."""
        result = self.filter(theta, keep=starts)
        return result["x_pred"], result["P_pred"]

    def score(self, log_likelihood):
        """Count one pass and return the negative log-likelihood (inf if not finite)."""
        self.n_passes += 1
        if self.report.enabled() and self.n_passes % 20 == 0:
            what = "true track" if self.positions else "observations"
            self.report(
                f"maximum likelihood ({what}): EKF pass "
                f"{self.n_passes}, log-likelihood {log_likelihood:.4f}"
            )
        return -log_likelihood if np.isfinite(log_likelihood) else np.inf

    def __call__(self, theta):
        try:
            log_likelihood = self.filter(theta)["log_likelihood"]
        except ValueError:  # an innovation covariance that is not positive definite
            return np.inf
        return self.score(log_likelihood)


class BlockedNoiseLikelihood:
    """:class:`NoiseLikelihood` on chosen blocks of rows, filtered in lockstep.

    Block ``b`` starts from the predicted state ``N(x_prior[b], P_prior[b])``
    of its first row (see :func:`~._ekf.vehicle_ekf_block_loglik`); block 0,
    when chosen, from the prior itself.

    Parameters
    ----------
    likelihood : NoiseLikelihood
        The sequential objective: its data, noises and pass counter.
    x_prior, P_prior : ndarray of shape (n_blocks, 3), (n_blocks, 3, 3)
        Predicted states of every block's first row.
    chosen : ndarray of int
        The blocks scored, increasing.
    block_len : int
    """

    def __init__(self, likelihood, x_prior, P_prior, chosen, block_len):
        L = int(block_len)
        obs, C = likelihood.observations, likelihood.controls
        rows = (chosen[:, None] * L + np.arange(L)).ravel()
        rows = rows[rows < len(C)]
        vehicle = likelihood.vehicle
        self.likelihood = likelihood
        self.layout = block_layout(
            C[rows], vehicle.motion_model, vehicle.wheelbase, obs[rows], L
        )
        self.x_prior = x_prior[chosen]
        self.P_prior = P_prior[chosen]
        self.first = chosen[0] == 0

    def __call__(self, theta):
        sigma_e, q = self.likelihood.noises(theta)
        P_first = self.P_prior.copy()
        if self.first:  # block 0 starts from the prior itself
            P_first[0] = self.likelihood.initial_covariance(sigma_e)
        log_likelihood = block_loglik(self.layout, self.x_prior, P_first, q, sigma_e)
        return self.likelihood.score(log_likelihood)


def nelder_mead(func, x_start, step, max_iter):
    """Nelder-Mead from the simplex ``x_start + step e_k`` (``xatol=0.05``, ``fatol=1e-3``)."""
    simplex = [x_start] + [x_start + step * e for e in np.eye(len(x_start))]
    return minimize(
        func,
        x_start,
        method="Nelder-Mead",
        options={
            "initial_simplex": simplex,
            "xatol": 0.05,
            "fatol": 1e-3,
            "maxiter": max_iter,
        },
    )


def blocked_search(likelihood, start, block_len, search_steps):
    """Nelder-Mead on the blocked likelihood, linear in the steps (long sequences).

    Round 1 searches from ``start`` on evenly spread blocks of about
    ``search_steps`` rows in all, their priors read off one sequential pass at
    ``start``; round 2 refines on every block with priors from a sequential
    pass at round 1's optimum (where the blocked likelihood equals the
    sequential one).

    Returns
    -------
    result : scipy.optimize.OptimizeResult
        Round 2's.
    n_passes : int
        Likelihood evaluations of both rounds plus the two sequential passes.
    """
    n = len(likelihood.controls)
    L = int(block_len)
    starts = block_starts(n, L)
    n_blocks = len(starts)
    x_p, P_p = likelihood.block_priors(start, starts)
    stride = max(1, int(round(n_blocks * L / search_steps)))
    subset = np.arange(0, n_blocks, stride)
    round1 = BlockedNoiseLikelihood(likelihood, x_p, P_p, subset, L)
    res1 = nelder_mead(round1, start, 2.0, 60 * len(start))
    x_p, P_p = likelihood.block_priors(res1.x, starts)
    round2 = BlockedNoiseLikelihood(likelihood, x_p, P_p, np.arange(n_blocks), L)
    res2 = nelder_mead(round2, res1.x, 0.3, 20 * len(start))
    return res2, res1.nfev + res2.nfev + 2


def fit_noises(
    vehicle,
    obs,
    C,
    observation_noise,
    process_noise,
    *,
    positions,
    blocked,
    block_len,
    search_steps,
    report,
):
    """Maximum-likelihood ``sigma_e`` and ``q`` (the ones given as None).

    Parameters
    ----------
    vehicle : ScaledVehicle
    obs : ndarray of shape (n, m)
        Observations (NaN where missing), in the internal length unit.
    C : ndarray of shape (n, 3)
        Controls, in the internal length unit.
    observation_noise : float or None
        ``sigma_e``, None to estimate it.
    process_noise : ndarray of shape (2,) or None
        ``(q_p, q_psi)``, None to estimate them.
    positions : bool
        Score ``obs`` as positions whatever the beacons (the true track).
    blocked : bool
        Search on the blocked likelihood (:func:`blocked_search`).
    block_len, search_steps : int
        Rows per block, and rows of the first blocked round.
    report : VerboseReporter

    Returns
    -------
    result : NoiseSearchResult
    """
    fit_sigma, fit_q = observation_noise is None, process_noise is None
    scale = provisional_scale(obs) if fit_sigma else observation_noise
    x0, _ = vehicle.prior(obs, C, scale, positions)
    start, offset = search_start(scale, C, fit_sigma, fit_q)
    likelihood = NoiseLikelihood(
        vehicle,
        obs,
        C,
        x0,
        observation_noise=observation_noise,
        process_noise=process_noise,
        offset=offset,
        positions=positions,
        report=report,
    )
    if blocked:
        res, n_passes = blocked_search(likelihood, start, block_len, search_steps)
    else:
        res = nelder_mead(likelihood, start, 2.0, 60 * len(start))
        n_passes = res.nfev
    sigma_e, q = likelihood.noises(res.x)
    return NoiseSearchResult(sigma_e, q, res.nit, n_passes, blocked)
