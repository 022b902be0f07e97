"""The vehicle model of :class:`KalmanSmoother` in its internal length unit.

:class:`~sklearn_predmodels.filtering.KalmanSmoother` divides every length
(positions, ranges, speeds, the wheelbase, the position noises) by a power of
two near their magnitude (:func:`length_unit`) and filters in that unit.
:class:`ScaledVehicle` holds the fitted settings so divided and runs the
pieces every method shares: the prior at row 0 and one EKF pass.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ._ekf import vehicle_ekf_filter
from ._motion_models import dead_reckoning, process_covariances

DEFAULT_HEADING_STD = 0.1  # rad, prior std of the initial heading


def length_unit(*arrays):
    """A power of two near the magnitude of the lengths in ``arrays`` (1 if moderate).

    Positions, ranges, speeds, the wheelbase and the position noises are
    divided by it inside the smoother, so data in any length unit (``1e-300``
    to ``1e300``) is filtered in numbers near 1: every squared length and every
    determinant stays representable. A power of two makes the division exact,
    so moderate data (magnitudes ``2**-16`` to ``2**16``) is left as it is.
    """
    peaks = []
    for a in arrays:
        if a is None:
            continue
        a = np.abs(np.asarray(a, dtype=float))
        a = a[np.isfinite(a) & (a > 0)]
        if a.size:
            peaks.append(float(a.max()))
    if not peaks:
        return 1.0
    peak = max(peaks)
    if 2.0**-16 <= peak <= 2.0**16:
        return 1.0
    return float(2.0 ** round(math.log2(peak)))


def default_initial_covariance(sigma_e):
    """``diag(sigma_e^2, sigma_e^2, 0.1^2)``: the prior covariance when none is given."""
    return np.diag([sigma_e**2, sigma_e**2, DEFAULT_HEADING_STD**2])


def measure_states(states, beacons):
    """Noise-free observations of ``states`` (..., 3): positions or ranges."""
    if beacons is None:
        return states[..., :2]
    d = states[..., None, :2] - beacons
    return np.sqrt(np.sum(d * d, axis=-1))


def _initial_rows(observations, track, beacons, scale):
    """Rows that fix the start pose: the observed ones up to enough motion.

    Enough is ten observations of every component that is observed at all (a
    position with x missing for a while still needs x fixes) and a track that
    has covered ``10 * scale``.
    """
    finite = np.isfinite(observations)
    observed = finite.any(axis=1)
    path = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1))]
    )
    counts = np.cumsum(finite, axis=0)
    needed = np.minimum(10, counts[-1])
    if beacons is None:
        enough = np.all(counts >= needed, axis=1)
    else:
        enough = np.cumsum(observed) >= 10
    ok = np.flatnonzero(enough & (path >= 10.0 * scale))
    end = ok[0] + 1 if len(ok) else len(observations)
    return np.flatnonzero(observed[:end])


def initial_pose(observations, controls, model, wheelbase, beacons, scale):
    """Initial pose fitted to the first observations by the open-loop track.

    The dead-reckoning track from pose ``(p, psi)`` is ``p + R(psi) d_i``, with
    ``d_i`` the track from the origin at heading 0. ``(p, psi)`` minimise the
    squared observation residuals over the first rows, up to the row where at
    least ten rows were observed and the track has covered ``10 * scale``
    (``scale`` is the observation noise): enough motion to fix the heading,
    little enough drift not to bias it.

    Returns
    -------
    x0 : ndarray of shape (3,)
    """
    if not np.isfinite(observations).any():
        raise ValueError(
            "initial_state=None needs observations to place the start; give "
            "initial_state for a sequence with no observations."
        )
    track = dead_reckoning(np.zeros(3), controls, model, wheelbase)
    rows = _initial_rows(observations, track, beacons, scale)
    d, z, mask = track[rows], observations[rows], np.isfinite(observations[rows])

    def residual(theta):
        c, s = np.cos(theta[2]), np.sin(theta[2])
        states = np.empty_like(d)
        states[:, 0] = theta[0] + c * d[:, 0] - s * d[:, 1]
        states[:, 1] = theta[1] + s * d[:, 0] + c * d[:, 1]
        states[:, 2] = theta[2] + d[:, 2]
        return (measure_states(states, beacons) - np.where(mask, z, 0.0))[mask]

    if beacons is None:
        # the first available value of each coordinate (0 for one never observed)
        first = np.argmax(mask, axis=0)
        p_start = np.where(mask.any(axis=0), z[first, [0, 1]], 0.0)
    else:
        p_start = beacons.mean(axis=0)
    best = None
    for psi in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        fit = least_squares(residual, np.r_[p_start, psi])
        if best is None or fit.cost < best.cost:
            best = fit
    x0 = best.x.copy()
    x0[2] = (x0[2] + np.pi) % (2 * np.pi) - np.pi
    return x0


@dataclass(frozen=True, eq=False)
class ScaledVehicle:
    """The fitted vehicle settings with every length divided by ``unit``.

    Parameters
    ----------
    unit : float
        The internal length unit (:func:`length_unit`).
    motion_model : {"unicycle", "bicycle"}
    wheelbase : float
    beacons : ndarray of shape (n_beacons, 2) or None
    initial_state : ndarray of shape (3,) or None
    initial_covariance : ndarray of shape (3, 3) or None
        The given prior, None where it is fitted or defaulted.
    """

    unit: float
    motion_model: str
    wheelbase: float
    beacons: np.ndarray | None
    initial_state: np.ndarray | None
    initial_covariance: np.ndarray | None

    @classmethod
    def from_settings(cls, settings, unit):
        """The settings validated by ``fit`` (in the data's units) divided by ``unit``."""
        x0, P0 = settings.initial_state, settings.initial_covariance
        if unit != 1.0:
            d = np.array([unit, unit, 1.0])
            if x0 is not None:
                x0 = x0 / d
            if P0 is not None:
                P0 = P0 / np.outer(d, d)
        beacons = settings.beacons
        return cls(
            unit=unit,
            motion_model=settings.motion_model,
            wheelbase=settings.wheelbase / unit,
            beacons=None if beacons is None else beacons / unit,
            initial_state=x0,
            initial_covariance=P0,
        )

    def controls(self, C):
        """Controls with the speed ``u`` in the internal length unit."""
        if self.unit == 1.0:
            return C
        C = C.copy()
        C[:, 0] /= self.unit
        return C

    def prior(self, obs, C, sigma_e, positions=False):
        """Prior at row 0; ``positions=True``: fitted to the position track ``obs``."""
        x0, P0 = self.initial_state, self.initial_covariance
        if x0 is None or positions:
            beacons = None if positions else self.beacons
            x0 = initial_pose(
                obs, C, self.motion_model, self.wheelbase, beacons, sigma_e
            )
        if P0 is None:
            P0 = default_initial_covariance(sigma_e)
        return x0, P0

    def ekf(self, obs, C, sigma_e, q, prior=None, positions=False, keep=None):
        """One EKF pass (:func:`~._ekf.vehicle_ekf_filter`) at the noises ``sigma_e``, ``q``.

        ``prior`` is ``(x0, P0)``, None for :meth:`prior`; ``positions=True``
        reads ``obs`` as positions whatever ``beacons``.
        """
        beacons = None if positions else self.beacons
        x0, P0 = self.prior(obs, C, sigma_e, positions) if prior is None else prior
        Q = process_covariances(C, q)
        R = sigma_e**2 * np.eye(obs.shape[1])
        return vehicle_ekf_filter(
            x0, P0, C, self.motion_model, self.wheelbase, obs, Q, R, beacons, keep
        )
