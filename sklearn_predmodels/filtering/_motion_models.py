"""Vehicle kinematics of seed ch. 3.4: unicycle and bicycle models, state (x, y, psi).

Conventions used throughout :mod:`sklearn_predmodels.filtering._kalman_smoother`:
``controls[i] = (u_i, eta_i, dt_i)`` drives the state from row ``i - 1`` to row
``i`` (``dt_i`` is the time elapsed since the previous row; ``controls[0]`` is
not used). All functions are vectorised over leading axes.
"""

import math

import numpy as np

MOTION_MODELS = ("unicycle", "bicycle")


def heading_rate(u, eta, model, wheelbase):
    """Turn rate: ``eta`` (unicycle) or ``u tan(eta) / L`` (bicycle, seed eq. (3.9))."""
    if model == "unicycle":
        return eta
    return u * np.tan(eta) / wheelbase


def transition(states, controls, model, wheelbase=1.0):
    """One Euler step of seed eq. (3.9) (bicycle) or its two-wheel variant (unicycle).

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


def transition_jacobian(states, controls):
    """Jacobian of :func:`transition` with respect to the state, seed eq. (3.12).

    The heading increment does not depend on the state in either model, so the
    Jacobian is the same for both.

    Returns
    -------
    F : ndarray of shape (..., 3, 3)
    """
    states = np.asarray(states, dtype=float)
    controls = np.asarray(controls, dtype=float)
    psi = states[..., 2]
    step = controls[..., 2] * controls[..., 0]
    shape = np.broadcast_shapes(psi.shape, step.shape)
    F = np.zeros(shape + (3, 3))
    F[..., 0, 0] = F[..., 1, 1] = F[..., 2, 2] = 1.0
    F[..., 0, 2] = -step * np.sin(psi)
    F[..., 1, 2] = step * np.cos(psi)
    return F


def dead_reckoning(initial_state, controls, model, wheelbase=1.0):
    """Open-loop trajectory from ``initial_state`` at row 0 (the seed's baseline).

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


def make_step_function(controls, model, wheelbase):
    """A scalar transition for the EKF loop: ``step(x, i) -> (f(x), F)``.

    Pure-Python arithmetic on the three state components keeps the per-step
    cost of the sequential filter low; the result equals :func:`transition` and
    :func:`transition_jacobian`.
    """
    controls = np.asarray(controls, dtype=float)
    step_len = (controls[:, 2] * controls[:, 0]).tolist()
    dpsi = (
        controls[:, 2] * heading_rate(controls[:, 0], controls[:, 1], model, wheelbase)
    ).tolist()
    cos, sin = math.cos, math.sin

    def step(x, i):
        s, psi = step_len[i], x[2]
        c, sn = cos(psi), sin(psi)
        fx = np.array([x[0] + s * c, x[1] + s * sn, psi + dpsi[i]])
        F = np.array([[1.0, 0.0, -s * sn], [0.0, 1.0, s * c], [0.0, 0.0, 1.0]])
        return fx, F

    return step
