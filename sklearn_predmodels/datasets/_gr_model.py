"""A homogenised constrained-mixture growth-and-remodeling (G&R) membrane model.

Private numerics behind :func:`~sklearn_predmodels.datasets.simulate_mdc_growth`.
Every function works elementwise on arrays of any shape (one entry per site of
every parameter set), so a whole batch of simulations advances in one pass.

The model, per site (dimensionless radius ``x = r / r_h``):

* equilibrium of a thin axisymmetric membrane, quasi-static: the circumferential
  tension is ``sum_k T_k``, ``T_k = A_k sigma_k / (2 pi rho r)`` (``A_k`` mass per
  unit axial length); over ``P r_h`` and times ``x`` it is
  ``load(x) = sum_k phi_k (A_k / A_k0) (sigma_k / sigma_kh)``, ``phi_k`` the share of
  the load constituent ``k`` bears at homeostasis. A cylinder obeys Laplace's law
  ``load(x) = x**2`` (:func:`equilibrium_radius`); with the meridional curvature
  and the axial force balance, sites are coupled (:func:`coupled_residual`);
* elastin: neo-Hookean, ``sigma_e ~ lam**2 - lam**-2`` with deposition stretch
  ``G_e`` (``lam = G_e x``); never produced, its mass lost by the damage (5.1);
* smooth muscle: constant mass, passive neo-Hookean plus a vasoactive
  (Rachev-Hayashi) tone;
* collagen: exponential fibres ``sigma_c ~ (lam**2 - 1) exp(c (lam**2 - 1)**2)``,
  stretched ``lam = x / rho_c`` from its own natural radius ``rho_c``, continually
  produced and removed (Cyron and Humphrey 2014; Cyron, Wilson and Humphrey 2016):
  mass ``dmu/dt = mu (k_p - 1/T)`` with stress-mediated production
  ``k_p = max(1/T + k_sigma (sigma_c / sigma_h - 1), 0)``, and the natural
  configuration remodelled at the production rate toward the homeostatic stress,
  ``d ln rho_c / dt = k_p ln(lam / G_c)`` (the homogenised form of depositing new
  fibres at the homeostatic stretch ``G_c`` while old ones are removed).
"""

import warnings

import numpy as np

# homeostatic load shares (elastin, smooth muscle, collagen): sum to one
PHI_ELASTIN = 0.35
PHI_MUSCLE = 0.15
PHI_COLLAGEN = 0.50
# deposition (pre)stretches
G_ELASTIN = 1.25
G_MUSCLE = 1.10
G_COLLAGEN = 1.07
# collagen exponential stiffness
C_COLLAGEN = 12.0
# share of the smooth-muscle stress that is active tone, and its length-tension curve
ACTIVE_SHARE = 0.5
LAM_ACTIVE_MAX = 1.3
LAM_ACTIVE_MIN = 0.7


def _neo_hookean(lam):
    return lam**2 - lam**-2


def _collagen(lam):
    e = np.maximum(lam**2 - 1.0, 0.0)
    return e * np.exp(C_COLLAGEN * e**2)


def _active(lam):
    """Rachev-Hayashi active stress, zero outside its length range."""
    q = (LAM_ACTIVE_MAX - lam) / (LAM_ACTIVE_MAX - LAM_ACTIVE_MIN)
    return np.maximum(lam * (1.0 - q**2), 0.0)


# homeostatic stresses (normalisers)
_SE_H = _neo_hookean(G_ELASTIN)
_SC_H = _collagen(G_COLLAGEN)
_SM_PASSIVE_H = _neo_hookean(G_MUSCLE)
_SM_ACTIVE_H = _active(1.0)


def load_ratio(x, elastin, mu, rho_c):
    """``sum_k phi_k (A_k / A_k0)(sigma_k / sigma_kh)`` and its derivative in ``x``.

    Parameters
    ----------
    x : ndarray
        Dimensionless radius ``r / r_h``.
    elastin : ndarray
        Remaining elastin mass fraction ``1 - D``.
    mu : ndarray
        Collagen mass over its homeostatic value.
    rho_c : ndarray
        Collagen natural radius over ``r_h`` (``1 / G_collagen`` at homeostasis).
    """
    # elastin and passive muscle are both neo-Hookean in x: a x**2 - b x**-2
    ce = PHI_ELASTIN * elastin / _SE_H
    cm = PHI_MUSCLE * (1.0 - ACTIVE_SHARE) / _SM_PASSIVE_H
    a = ce * G_ELASTIN**2 + cm * G_MUSCLE**2
    b = ce * G_ELASTIN**-2 + cm * G_MUSCLE**-2
    x2 = x * x
    inv_x2 = 1.0 / x2
    value = a * x2 - b * inv_x2
    slope = 2.0 * (a * x + b * inv_x2 / x)
    # active muscle tone (Rachev-Hayashi), zero outside its length range
    width = LAM_ACTIVE_MAX - LAM_ACTIVE_MIN
    q = (LAM_ACTIVE_MAX - x) / width
    on = q * q < 1.0
    ca = PHI_MUSCLE * ACTIVE_SHARE / _SM_ACTIVE_H
    value += np.where(on, ca * x * (1.0 - q * q), 0.0)
    slope += np.where(on, ca * (1.0 - q * q + 2.0 * x * q / width), 0.0)
    # collagen: exponential fibres stretched from their own natural radius
    inv_rho = 1.0 / rho_c
    lam = x * inv_rho
    e = np.maximum(lam * lam - 1.0, 0.0)
    e2 = e * e
    cc = (PHI_COLLAGEN / _SC_H) * mu * np.exp(C_COLLAGEN * e2)
    value += cc * e
    slope += cc * (2.0 * lam * inv_rho) * (1.0 + 2.0 * C_COLLAGEN * e2)
    return value, slope


def equilibrium_radius(x0, elastin, mu, rho_c, *, tol=1e-8, max_iter=50):
    """Solve Laplace's law ``x**2 = load_ratio(x)`` by safeguarded Newton.

    Starts from ``x0`` (the previous step's radius) and never steps by more than
    20 %, so the iteration stays on the physical branch.
    """
    x = np.array(x0, dtype=float, copy=True)
    for _ in range(max_iter):
        value, slope = load_ratio(x, elastin, mu, rho_c)
        residual = x**2 - value
        derivative = 2.0 * x - slope
        # on the physical branch the wall stiffens faster than the load grows:
        # derivative < 0; guard against a flat or wrong-signed slope
        derivative = np.where(
            derivative < -1e-12, derivative, -1e-12 - np.abs(derivative)
        )
        step = np.clip(-residual / derivative, -0.2 * x, 0.2 * x)
        x = x + step
        if np.max(np.abs(step) / x) < tol:
            return x
    # user -> simulate_mdc_growth -> _simulate -> advance -> here -> the warning
    _warn_not_converged(stacklevel=6)
    return x


def _warn_not_converged(stacklevel):
    warnings.warn(
        "simulate_mdc_growth: the membrane equilibrium did not converge in a time "
        "step (extreme dilation?); the diameters may be inaccurate.",
        RuntimeWarning,
        stacklevel=stacklevel,
    )


def coupled_residual(x, elastin, mu, rho_c, ds, axial_force, *, jacobian=False):
    """Membrane equilibrium along the centerline, with the meridional curvature.

    Normal equilibrium of an axisymmetric membrane, ``T_theta cos(phi) / r +
    T_s kappa_s = P``, with the meridional tension fixed by the axial force balance
    of a closed, tethered tube, ``2 pi r cos(phi) T_s = P pi r**2 + F``, divided by
    ``P r_h`` (``x = r / r_h``, ``s`` in units of ``r_h``, ``f = F / (2 pi P r_h**2)``):

    ``R = load(x) - x**2 q - x (x**2 / 2 + f) x'' / q = 0``, ``q = sqrt(1 + x'**2)``.

    Central differences on the sites of each row, zero slope at both ends.

    Parameters
    ----------
    x, elastin, mu, rho_c : ndarray of shape (n_sets, n_sites)
    ds : float
        Site spacing over ``r_h``.
    axial_force : float
        ``f``, the axial tethering force over ``2 pi P r_h**2``.
    jacobian : bool, default=False
        Also return the tridiagonal Jacobian ``(sub, diag, sup)`` of each row.
    """
    xp = np.concatenate([x[:, 1:2], x, x[:, -2:-1]], axis=1)
    d1 = (xp[:, 2:] - xp[:, :-2]) / (2.0 * ds)
    d2 = (xp[:, 2:] - 2.0 * x + xp[:, :-2]) / ds**2
    q = np.sqrt(1.0 + d1 * d1)
    g = x * (0.5 * x * x + axial_force)
    load, slope = load_ratio(x, elastin, mu, rho_c)
    residual = load - x * x * q - g * d2 / q
    if not jacobian:
        return residual
    diag = (
        slope
        - 2.0 * x * q
        - (1.5 * x * x + axial_force) * d2 / q
        + 2.0 * g / (ds**2 * q)
    )
    a = x * x * d1 / (2.0 * ds * q)
    b = g / (ds**2 * q)
    c = g * d2 * d1 / (2.0 * ds * q**3)
    sup = -a - b + c  # d R_j / d x_{j+1}
    sub = a - b - c  # d R_j / d x_{j-1}
    # zero slope at the ends: the ghost value is the mirrored neighbour
    sup[:, 0] = -2.0 * b[:, 0]
    sub[:, -1] = -2.0 * b[:, -1]
    return residual, (sub, diag, sup)


def coupled_equilibrium(
    x0, elastin, mu, rho_c, ds, axial_force, *, tol=1e-8, max_iter=50
):
    """Solve :func:`coupled_residual` ``= 0`` by damped Newton, one banded solve per step.

    All rows (parameter sets) are stacked in one tridiagonal system with no coupling
    between rows, solved by LAPACK in ``O(n_sets n_sites)``.

    Raises
    ------
    numpy.linalg.LinAlgError
        If the system is singular or leaves the float range (a wall dilated far
        beyond what double precision resolves).
    """
    from numpy.linalg import LinAlgError
    from scipy.linalg import solve_banded

    x = np.array(x0, dtype=float, copy=True)
    n_sets, n_sites = x.shape
    for _ in range(max_iter):
        residual, (sub, diag, sup) = coupled_residual(
            x, elastin, mu, rho_c, ds, axial_force, jacobian=True
        )
        ab = np.zeros((3, x.size))
        sup = sup.copy()
        sub = sub.copy()
        sup[:, -1] = 0.0  # no coupling across rows
        sub[:, 0] = 0.0
        ab[0, 1:] = sup.ravel()[:-1]
        ab[1] = diag.ravel()
        ab[2, :-1] = sub.ravel()[1:]
        if not (np.all(np.isfinite(ab)) and np.all(np.isfinite(residual))):
            raise LinAlgError("the membrane equilibrium left the float range")
        step = solve_banded((1, 1), ab, -residual.ravel()).reshape(n_sets, n_sites)
        step = np.clip(step, -0.2 * x, 0.2 * x)
        x = x + step
        if np.max(np.abs(step) / x) < tol:
            return x
    # user -> simulate_mdc_growth -> _simulate -> advance -> solve -> here
    _warn_not_converged(stacklevel=7)
    return x


def collagen_rates(x, mu, rho_c, *, turnover_time, k_sigma):
    """Rates ``(d ln mu / dt, d ln rho_c / dt)`` of the collagen turnover model.

    ``k_p = max(1/T + k_sigma (sigma_c / sigma_h - 1), 0)`` is the production rate
    per unit mass; the mass changes at ``k_p - 1/T`` and the log natural radius at
    ``k_p ln(lam / G_c)`` (fibres are deposited at the homeostatic stretch ``G_c``
    while old ones are removed), well defined for slack fibres too.
    """
    lam = x / rho_c
    ratio = _collagen(lam) / _SC_H
    k_p = np.maximum(1.0 / turnover_time + k_sigma * (ratio - 1.0), 0.0)
    return k_p - 1.0 / turnover_time, k_p * np.log(lam / G_COLLAGEN)


def advance(
    x, log_mu, log_rho, t, h, elastin_at, *, turnover_time, k_sigma, solve=None
):
    """One classical Runge-Kutta (RK4) step of the collagen state over ``[t, t + h]``.

    The state is ``(ln mu, ln rho_c)``; at every stage the radius is the
    equilibrium of Laplace's law for that stage's state and elastin content
    (``elastin_at(t)``), so the differential-algebraic system is integrated at
    fourth order. ``solve(x0, elastin, mu, rho_c)`` finds that equilibrium
    (default: :func:`equilibrium_radius`, each site on its own).

    Returns
    -------
    x, log_mu, log_rho : ndarray
        Radius (in equilibrium) and state at ``t + h``.
    """
    rates = {"turnover_time": turnover_time, "k_sigma": k_sigma}
    solve = equilibrium_radius if solve is None else solve
    k1 = collagen_rates(x, np.exp(log_mu), np.exp(log_rho), **rates)
    stages = []
    x_stage = x
    for c, k_prev in ((0.5, k1), (0.5, None), (1.0, None)):
        k_use = k_prev if k_prev is not None else stages[-1]
        lm = log_mu + c * h * k_use[0]
        lr = log_rho + c * h * k_use[1]
        mu, rho = np.exp(lm), np.exp(lr)
        x_stage = solve(x_stage, elastin_at(t + c * h), mu, rho)
        stages.append(collagen_rates(x_stage, mu, rho, **rates))
    k2, k3, k4 = stages
    log_mu = log_mu + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    log_rho = log_rho + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    x = solve(x_stage, elastin_at(t + h), np.exp(log_mu), np.exp(log_rho))
    return x, log_mu, log_rho
