"""Vehicle kinematics of the dissertation's section 3.4: unicycle and bicycle models, state (x, y, psi).

Conventions used throughout :mod:`sklearn_predmodels.filtering._kalman_smoother`:
``controls[i] = (u_i, eta_i, dt_i)`` drives the state from row ``i - 1`` to row
``i`` (``dt_i`` is the time elapsed since the previous row; ``controls[0]`` is
not used). All functions are vectorised over leading axes.
"""

import numpy as np

MOTION_MODELS = ("unicycle", "bicycle")


def heading_rate(u, eta, model, wheelbase):
    """Turn rate: ``eta`` (unicycle) or ``u tan(eta) / L`` (bicycle, the dissertation's eq. (3.9))."""
    if model == "unicycle":
        return eta
    return u * np.tan(eta) / wheelbase


def transition(states, controls, model, wheelbase=1.0):
    """One Euler step of the dissertation's eq. (3.9) (bicycle) or its two-wheel variant (unicycle).

    Parameters
    ----------
    states : ndarray of shape (..., 3)
        ``(x, y, psi)``.
    controls : ndarray of shape (..., 3)
        ``(u, eta, dt)``; broadcast against ``states``.
    model : {"unicycle", "bicycle"}
    wheelbase : float, default=1.0
        ``L`` of the bicycle model.

    Returns
    -------
    next_states : ndarray of shape (..., 3)
    """
    states = np.asarray(states, dtype=float)
    controls = np.asarray(controls, dtype=float)
    u, eta, dt = controls[..., 0], controls[..., 1], controls[..., 2]
    psi = states[..., 2]
    step = dt * u
    out = np.empty(np.broadcast_shapes(states.shape, controls.shape))
    out[..., 0] = states[..., 0] + step * np.cos(psi)
    out[..., 1] = states[..., 1] + step * np.sin(psi)
    out[..., 2] = psi + dt * heading_rate(u, eta, model, wheelbase)
    return out


def process_covariances(controls, process_noise):
    """``Q_i = dt_i diag(q_p^2, q_p^2, q_psi^2)``: white noise of density ``q``.

    Parameters
    ----------
    controls : ndarray of shape (n, 3)
    process_noise : array-like of shape (2,)
        ``(q_p, q_psi)`` in units per square-root second.

    Returns
    -------
    Q : ndarray of shape (n, 3, 3)
    """
    q_p, q_h = np.asarray(process_noise, dtype=float)
    dt = np.asarray(controls, dtype=float)[:, 2]
    Q = np.zeros((len(dt), 3, 3))
    Q[:, 0, 0] = Q[:, 1, 1] = dt * q_p**2
    Q[:, 2, 2] = dt * q_h**2
    return Q


def dead_reckoning(initial_state, controls, model, wheelbase=1.0):
    """Open-loop trajectory from ``initial_state`` at row 0 (the dissertation's baseline).

    Vectorised over time: the headings are a cumulative sum and the positions a
    cumulative sum of the Euler steps of (3.9).

    Parameters
    ----------
    initial_state : ndarray of shape (3,) or (..., 3)
    controls : ndarray of shape (n, 3)

    Returns
    -------
    states : ndarray of shape (..., n, 3)
    """
    x0 = np.asarray(initial_state, dtype=float)
    controls = np.asarray(controls, dtype=float)
    u, eta, dt = controls[:, 0], controls[:, 1], controls[:, 2]
    dpsi = dt * heading_rate(u, eta, model, wheelbase)
    dpsi[0] = 0.0
    rel_psi = np.cumsum(dpsi)  # heading at row i relative to psi_0
    psi = x0[..., 2:3] + rel_psi  # (..., n)
    step = dt * u
    step[0] = 0.0
    # the step into row i uses the heading of row i - 1
    psi_prev = np.concatenate([psi[..., :1], psi[..., :-1]], axis=-1)
    out = np.empty(psi.shape + (3,))
    out[..., 0] = x0[..., 0:1] + np.cumsum(step * np.cos(psi_prev), axis=-1)
    out[..., 1] = x0[..., 1:2] + np.cumsum(step * np.sin(psi_prev), axis=-1)
    out[..., 2] = psi
    return out
