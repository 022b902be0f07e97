"""Maximum-diameter curves (MDCs) from a growth-and-remodeling simulator (dissertation sections 5.1.2, 5.3.4)."""

import functools
import math
import warnings
from numbers import Integral
from typing import NamedTuple

import numpy as np
from scipy.interpolate import CubicSpline

from ..utils._memory import check_memory
from ..utils._progress import VerboseReporter
from ._gr_model import G_COLLAGEN, advance, coupled_equilibrium
from ._validation import (
    _ArgumentTypeError,
    _broadcast_shape,
    _check_array,
    _check_bool,
    _check_scalar,
    _is_bool,
    _n_elements,
)

__all__ = [
    "elastin_damage",
    "simulate_mdc_growth",
    "translate_mdc",
    "merge_second_peak",
    "resample_mdc_times",
]

# a site whose elastin damage is below this never leaves homeostasis by more than
# ~1e-13 cm: it is not integrated (the diameter stays exactly healthy)
_DAMAGE_FLOOR = 1e-13
# diameters beyond this multiple of the healthy one (10 cm by default) are far past
# rupture sizes: a warning says the model is outside its range
_RUPTURE_RATIO = 5.0
# integration steps that simulate_mdc_growth takes at most (1e5 = 25,000 years at
# the default dt; each step of one parameter set costs about a millisecond)
_MAX_STEPS = 1e5
# the explicit Runge-Kutta steps stay within the stability region of the collagen
# turnover: h <= 1.25 turnover_time (the default dt / turnover_time) and
# h <= 1 / k_sigma (the stress feedback's rate is about 1.6 k_sigma)
_STEPS_PER_TURNOVER = 1.25
# (axial_force + 1/2) / spacing**2 above this makes the tridiagonal Jacobian of the
# coupled membrane equilibrium singular in double precision
_MAX_CURVATURE_STIFFNESS = 1e12
_TINY = float(np.finfo(float).tiny)


def elastin_damage(s, k_d, sigma_d, mu_d, alpha=2):
    """Elastin damage profile along the centerline ([1]_ eq. (5.1)).

    ``d(s) = k_d exp(-|s - mu_d|**alpha / (2 sigma_d**2))``, (5.1) as the dissertation
    writes it. For ``alpha = 2`` ``sigma_d`` is the Gaussian width (in the
    units of ``s``); for other ``alpha`` it carries the units ``s**(alpha/2)``
    (the half-width at ``d = k_d / e^(1/2)`` is ``sigma_d**(2/alpha)``).

    Parameters
    ----------
    s : array-like
        Positions along the centerline (cm), finite.
    k_d, sigma_d, mu_d : float or array-like
        Peak damage in [0, 1], width (cm, > 0) and centre (cm); finite, broadcast
        against ``s``.
    alpha : float, default=2
        Shape exponent ([1]_ uses 2 or 4), positive and finite.

    Returns
    -------
    d : ndarray
        Damage in [0, k_d], of the broadcast shape of the arguments.

    Raises
    ------
    TypeError
        If an argument is not real numbers (bools included).
    ValueError
        If an argument is NaN, infinite or out of range, or the arguments do not
        broadcast. Scales beyond the float range (tiny widths, huge distances) are
        evaluated through logarithms, so the result stays in [0, k_d].

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    s = _check_array(s, "s")
    k_d = _check_array(k_d, "k_d", low=0.0, high=1.0)
    sigma_d = _check_array(sigma_d, "sigma_d")
    if not np.all(sigma_d > 0):
        raise ValueError(f"sigma_d must be positive (a width); got {sigma_d!r}.")
    mu_d = _check_array(mu_d, "mu_d")
    alpha = _check_scalar(alpha, "alpha", low=0, low_open=True)
    shape = _broadcast_shape(
        (s.shape, k_d.shape, sigma_d.shape, mu_d.shape), ("s", "k_d", "sigma_d", "mu_d")
    )
    # about five work arrays of the exponent's shape, then the result
    exponent_shape = np.broadcast_shapes(s.shape, sigma_d.shape, mu_d.shape)
    check_memory(
        8.0 * (5.0 * _n_elements(exponent_shape) + _n_elements(shape)),
        f"the damage profile of shape {shape} (the broadcast of s, k_d, sigma_d and "
        "mu_d)",
        "evaluate fewer positions or parameter sets at once",
    )
    return k_d * np.exp(-_damage_exponent(s, sigma_d, mu_d, alpha))


def _damage_exponent(s, sigma_d, mu_d, alpha):
    """``|s - mu_d|**alpha / (2 sigma_d**2)``, in logarithms where it over/underflows."""
    with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
        distance = np.abs(s - mu_d)
        num = distance**alpha
        den = 2.0 * sigma_d**2
        ratio = num / den
        lost = ~np.isfinite(num) | ~(den > 0) | ~np.isfinite(den) | ~np.isfinite(ratio)
        if np.any(lost):
            log_ratio = (
                alpha * np.log(np.broadcast_to(distance, ratio.shape)[lost])
                - math.log(2.0)
                - 2.0 * np.log(np.broadcast_to(sigma_d, ratio.shape)[lost])
            )
            ratio = np.array(ratio, copy=True)
            ratio[lost] = np.exp(log_ratio)  # log(0) = -inf: distance 0 gives 0
    return ratio


def _check_parameters(parameters, centerline_length):
    P = _check_array(parameters, "parameters")
    single = P.ndim == 1
    if single:
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(
            "parameters must have shape (n_sets, 3) with rows (k_d, sigma_d, mu_d); "
            f"got shape {np.shape(parameters)}."
        )
    if P.shape[0] == 0:
        raise ValueError("parameters holds no parameter set.")
    k_d, sigma_d, mu_d = P.T
    if np.any((k_d < 0) | (k_d > 1)):
        raise ValueError(
            f"k_d (column 0) must lie in [0, 1]; got {k_d[(k_d < 0) | (k_d > 1)]}."
        )
    if np.any(sigma_d <= 0):
        raise ValueError("sigma_d (column 1) must be positive (a width in cm).")
    if np.any((mu_d < 0) | (mu_d > centerline_length)):
        raise ValueError(
            f"mu_d (column 2) must lie on the centerline, in [0, {centerline_length}] cm."
        )
    return P, single


def simulate_mdc_growth(
    parameters,
    times,
    *,
    n_sites=221,
    alpha=2,
    centerline_length=22.0,
    healthy_diameter=2.0,
    damage_time=5.0,
    turnover_time=0.2,
    k_sigma=0.1,
    axial_force=0.5,
    axial_coupling=True,
    dt=0.25,
    verbose=0,
):
    """Simulate maximum-diameter curves of growing aneurysms ([1]_ section 5.1.2).

    A simplified growth-and-remodeling (G&R) model stands in for the dissertation's finite-
    element code [27] (not public): each of ``n_sites`` sites along the centerline
    is an axisymmetric membrane under blood pressure, made of elastin, smooth
    muscle and collagen. Elastin is lost by the damage function (5.1) and never
    replaced; collagen turns over with stress-mediated production (the
    homogenised constrained-mixture rate model of Cyron and Humphrey 2014), so the
    wall dilates where elastin is lost. All parameter sets and sites advance
    together in vectorised arrays.

    Parameters
    ----------
    parameters : array-like of shape (n_sets, 3) or (3,)
        Rows ``(k_d, sigma_d, mu_d)`` of (5.1): peak elastin damage ``k_d`` in
        [0, 1] (the dissertation's range is [0, 1); 0 means healthy), the width
        ``sigma_d`` > 0 of the damaged region in cm (about 0.5-4 cm gives
        aneurysm-like curves) and its centre ``mu_d`` in cm along the centerline,
        in ``[0, centerline_length]``.
    times : array-like of shape (n_times,) or (n_sets, n_times)
        Times in years since the onset of the damage (>= 0, any order). A 2-D
        array gives every parameter set its own schedule (irregular scans, e.g.
        from :func:`make_scan_schedules`): the sets are integrated together on
        the grid ``0, dt, 2 dt, ...`` and each set's curves are read off a cubic
        spline in time through its states there (:func:`resample_mdc_times`;
        within about 1e-4 cm of direct integration for the default ``dt``).
    n_sites : int, default=221
        Number of sites, evenly spaced over the centerline (221 as in [1]_).
    alpha : float, default=2
        Exponent of (5.1) ([1]_ uses 2 or 4); see :func:`elastin_damage`.
    centerline_length : float, default=22.0
        Centerline length in cm (0.1 cm between the 221 default sites).
    healthy_diameter : float, default=2.0
        Homeostatic diameter in cm.
    damage_time : float, default=5.0
        Time constant (years) of elastin loss: the elastin mass at site ``s`` is
        ``1 - d(s) (1 - exp(-t / damage_time))``.
    turnover_time : float, default=0.2
        Half-life-like collagen turnover time ``T`` in years (about 70 days).
    k_sigma : float, default=0.1
        Stress-mediated production gain (1/year). A small ``k_sigma *
        turnover_time`` (0.02 by default) gives the sustained, accelerating
        dilation of an aneurysm (about 2 -> 2.4 cm at 5 years and 4.1 cm at 10
        years for ``k_d = 0.9``, ``sigma_d = 2`` cm); values above about 0.1
        stabilise the wall at a small dilation (Cyron and Humphrey's
        mechanobiological stability).
    axial_force : float, default=0.5
        Axial tethering force of the aorta over ``2 pi P r_h**2`` (0.5 makes the
        homeostatic axial tension about equal to the circumferential one).
        Together with the pressure thrust it sets the meridional tension that
        resists a bulge's curvature.
    axial_coupling : bool, default=True
        Include the meridional curvature in the membrane equilibrium, coupling
        neighbouring sites (a narrow bulge is then supported by the axial
        tension and grows less than a wide one). False treats every site as an
        independent cylinder (faster; the peak diameter then depends on ``k_d``
        only).
    dt : float, default=0.25
        Largest time step in years of the fourth-order Runge-Kutta integrator
        (the default is within about 1e-4, relative, of the converged 10-year
        diameters; the production rate's switch-off at zero makes the
        convergence slower than fourth order). The steps are also at most
        ``1.25 turnover_time`` and ``1 / k_sigma`` years, where the explicit
        integrator of the collagen turnover would be unstable; at most 1e5
        steps are taken.
    verbose : int, default=0
        Print progress when positive.

    Returns
    -------
    diameters : ndarray of shape (n_sets, n_times, n_sites)
        Maximum diameters in cm (``(n_times, n_sites)`` for a single parameter
        set of shape (3,) with 1-D ``times``).

    Raises
    ------
    TypeError
        If a number is not a real number (bools included), ``n_sites`` or
        ``verbose`` not an int or ``axial_coupling`` not a bool.
    ValueError
        If a number is NaN, infinite or out of range (lengths and times must be
        positive normal floats), the times need more than 1e5 integration steps,
        the sites are so close (relative to the healthy radius and under the
        axial force) that the coupled equilibrium is numerically singular, or a
        wall dilates beyond what double precision resolves.
    MemoryBudgetError
        If the diameters and work arrays exceed the memory budget
        (:func:`sklearn_predmodels.utils.memory_budget`).

    See Also
    --------
    translate_mdc, merge_second_peak : the augmentations of [1]_ section 5.3.4.
    sklearn_predmodels.surrogate.PCMSurrogate : a fast surrogate of this simulator.

    Notes
    -----
    With ``x = r / r_h`` and ``load(x) = sum_k phi_k (A_k / A_k0)(sigma_k /
    sigma_kh)`` (the circumferential tension over ``P r_h``, times ``x``), the
    quasi-static normal equilibrium of the axisymmetric membrane,
    ``T_theta cos(phi) / r + T_s kappa_s = P`` with the meridional tension from the
    axial force balance ``2 pi r cos(phi) T_s = P pi r**2 + F``, reads
    ``load(x) = x**2 q + x (x**2 / 2 + f) x'' / q``, ``q = sqrt(1 + x'**2)``
    (``s`` in units of ``r_h``, ``f`` = ``axial_force``), solved on the sites by
    central differences with zero slope at both ends; without the coupling it is
    Laplace's law of a cylinder, ``load(x) = x**2``. The load shares are
    ``phi = (0.35, 0.15, 0.50)`` for elastin
    (neo-Hookean, prestretch 1.25), smooth muscle (passive neo-Hookean plus a
    Rachev-Hayashi active tone, constant mass) and collagen (exponential fibres,
    deposition stretch 1.07). Collagen mass follows
    ``dmu/dt = mu (k_p - 1/T)`` with ``k_p = max(1/T + k_sigma (sigma_c /
    sigma_h - 1), 0)``, and its natural configuration is remodelled at the rate
    ``k_p`` toward the deposition stretch. Each step advances the collagen state
    (in logarithms) by classical RK4, solving the equilibrium for the radius at
    every stage (a differential-algebraic system) by damped Newton, with one
    tridiagonal (banded LAPACK) solve per iteration for all parameter sets at once.

    Simplifications (documented choices): a membrane (no bending stiffness);
    collagen turnover and elastin loss act locally at each site; pressure, axial
    force and material constants are fixed; no thrombus; small strains of the
    meridian are not tracked (sites stay at their centerline position). Without
    damage the homeostatic state is an exact equilibrium and the diameter stays
    at ``healthy_diameter``. The curves are symmetric about ``mu_d``, where the
    peak sits. Strong, wide damage over long times grows without bound (an
    aneurysm that would have ruptured); a ``RuntimeWarning`` flags parameter sets
    whose diameter passes 5 times the healthy one, and a ``ValueError`` names those
    whose diameter leaves the range of double precision.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation, section 5.1.2 and eq. (5.1).
    .. [2] Cyron, C. J. and Humphrey, J. D. (2014), Vascular homeostasis and the
       concept of mechanobiological stability, Int. J. Eng. Sci. 85.
    .. [3] Cyron, C. J., Wilson, J. S. and Humphrey, J. D. (2016), Homogenized
       constrained mixture models for anisotropic volumetric growth and
       remodeling, J. R. Soc. Interface 13.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.datasets import simulate_mdc_growth
    >>> params = np.array([[0.0, 2.0, 11.0], [0.8, 2.0, 11.0]])
    >>> D = simulate_mdc_growth(params, [0.0, 5.0, 10.0])
    >>> D.shape
    (2, 3, 221)
    >>> float(D[0].max()), bool(D[1, 2].max() > D[1, 1].max() > 2.0)
    (2.0, True)
    >>> int(D[1, 2].argmax())  # the peak sits at mu_d = 11 cm, site 110
    110
    """
    centerline_length, healthy_diameter, damage_time, turnover_time, dt, alpha = (
        _check_scalar(value, name, low=0, low_open=True)
        for name, value in [
            ("centerline_length", centerline_length),
            ("healthy_diameter", healthy_diameter),
            ("damage_time", damage_time),
            ("turnover_time", turnover_time),
            ("dt", dt),
            ("alpha", alpha),
        ]
    )
    k_sigma = _check_scalar(k_sigma, "k_sigma", low=0)
    axial_force = _check_scalar(axial_force, "axial_force", low=0)
    axial_coupling = _check_bool(axial_coupling, "axial_coupling")
    n_sites = _check_scalar(n_sites, "n_sites", low=2, integer=True)
    verbose = _check_scalar(
        int(verbose) if _is_bool(verbose) else verbose, "verbose", low=0, integer=True
    )
    P, single = _check_parameters(parameters, centerline_length)
    t_out = _check_array(times, "times")
    if t_out.ndim not in (1, 2) or t_out.size == 0:
        raise ValueError(
            "times must be a non-empty 1-D array of years, or 2-D (n_sets, n_times) "
            f"with one schedule per parameter set; got shape {t_out.shape}."
        )
    if np.any(t_out < 0):
        raise ValueError("times must be finite and non-negative (years since onset).")
    if t_out.ndim == 2 and t_out.shape[0] != P.shape[0]:
        raise ValueError(
            f"2-D times has {t_out.shape[0]} schedules but parameters has "
            f"{P.shape[0]} sets; give one row of times per set."
        )
    # the largest stable step of the explicit integrator (see _STEPS_PER_TURNOVER)
    h_max = min(dt, _STEPS_PER_TURNOVER * turnover_time)
    if k_sigma > 0:
        h_max = min(h_max, 1.0 / k_sigma)
    t_max = float(t_out.max())
    n_steps = math.ceil(t_max / h_max) if t_max / h_max < 1e300 else math.inf
    if n_steps > _MAX_STEPS:
        raise ValueError(
            f"times reach {t_max:.4g} years, {n_steps:.3g} integration steps of "
            f"{h_max:.3g} years (the smallest of dt={dt}, 1.25 turnover_time="
            f"{_STEPS_PER_TURNOVER * turnover_time:.3g} and 1 / k_sigma="
            f"{(1.0 / k_sigma) if k_sigma > 0 else math.inf:.3g}, for a stable "
            f"integration); at most {_MAX_STEPS:.0e} steps are integrated (the model "
            "describes decades of growth: give times in years since the damage onset)."
        )
    n_grid = _check_simulation_memory(P.shape[0], n_sites, t_out, t_max, dt)
    if axial_coupling:
        _check_site_spacing(centerline_length, n_sites, healthy_diameter, axial_force)
    options = dict(
        n_sites=n_sites,
        alpha=alpha,
        centerline_length=centerline_length,
        healthy_diameter=healthy_diameter,
        damage_time=damage_time,
        turnover_time=turnover_time,
        k_sigma=k_sigma,
        axial_force=axial_force,
        axial_coupling=axial_coupling,
        dt=dt,
        verbose=verbose,
    )
    if t_out.ndim == 2:
        grid = dt * np.arange(n_grid)
        on_grid = _simulate(P, grid, h_max, options)
        return resample_mdc_times(on_grid, grid, t_out)
    diameters = _simulate(P, t_out, h_max, options)
    return diameters[0] if single else diameters


def _check_simulation_memory(n_sets, n_sites, t_out, t_max, dt):
    """Refuse a simulation above the memory budget; the grid size of 2-D ``times``."""
    n_grid = max(math.ceil(t_max / dt), 1) + 1
    if t_out.ndim == 2:
        # the simulation on the grid, then its result and the spline through it
        n_bytes = max(
            _simulation_bytes(n_sets, n_sites, n_grid, n_grid),
            8.0 * n_sets * n_sites * n_grid
            + _resample_bytes(n_sets, n_grid, n_sites, t_out.shape[1]),
        )
        n_stored = n_grid
    else:
        n_stored = float(np.unique(t_out).size)
        n_bytes = _simulation_bytes(n_sets, n_sites, n_stored, t_out.size)
    check_memory(
        n_bytes,
        f"the (n_times={n_stored:.0f}, n_sets={n_sets}, n_sites={n_sites}) "
        "diameters of simulate_mdc_growth",
        "lower n_sites, the number of parameter sets or of distinct times, or "
        "simulate in batches of parameter sets",
    )
    return n_grid


# float64 work arrays of the integration per integrated site (RK4 stages, Newton
# iterations and the banded Jacobian), measured with tracemalloc
_WORK_ARRAYS_PER_SITE = 50


# float64 arrays per grid time and curve value that CubicSpline holds at its peak
# (the coefficients, the banded solve and the slopes), measured with tracemalloc
_SPLINE_ARRAYS_PER_GRID_TIME = 12


def _simulation_bytes(n_sets, n_sites, n_unique, n_times):
    """Peak bytes of :func:`_simulate`: the stored states, then the work arrays of the
    integration or the result, whichever is larger."""
    per_site = float(n_unique) + max(_WORK_ARRAYS_PER_SITE, float(n_times))
    return 8.0 * float(n_sets) * float(n_sites) * per_site


def _check_site_spacing(centerline_length, n_sites, healthy_diameter, axial_force):
    """Refuse a site spacing that makes the coupled equilibrium singular."""
    spacing = np.float64(centerline_length) / (n_sites - 1) / (0.5 * healthy_diameter)
    with np.errstate(over="ignore", divide="ignore"):
        stiffness = (axial_force + 0.5) / spacing / spacing
    if not stiffness <= _MAX_CURVATURE_STIFFNESS:
        raise ValueError(
            f"the sites are {spacing:.3g} healthy radii apart (centerline_length="
            f"{centerline_length}, n_sites={n_sites}, healthy_diameter="
            f"{healthy_diameter}); with axial_force={axial_force} the curvature "
            f"term (axial_force + 1/2) / spacing**2 = {stiffness:.3g} exceeds "
            f"{_MAX_CURVATURE_STIFFNESS:.0e}, which makes the coupled membrane "
            "equilibrium numerically singular: use fewer sites, a longer centerline, "
            "a smaller healthy_diameter or axial_force, or axial_coupling=False."
        )


def _runaway(set_index, t):
    sets = np.unique(set_index)
    listed = ", ".join(str(int(i)) for i in sets[:5]) + (
        ", ..." if sets.size > 5 else ""
    )
    return ValueError(
        f"simulate_mdc_growth: the wall of parameter set(s) {listed} dilates without "
        f"bound: by t = {t:.4g} years the membrane equilibrium has no solution the "
        "integrator resolves (the model's unbounded growth, far past rupture sizes; "
        "see Notes). Lower k_d (parameters) or the times, raise k_sigma * "
        "turnover_time, or take a smaller dt."
    )


class _DamagedSites(NamedTuple):
    """The sites a simulation integrates, and how their equilibrium is solved."""

    active: np.ndarray  # (n_sets, n_sites) bool: the integrated sites
    damage: np.ndarray  # damage of the integrated sites (flat, or one row per set)
    set_of: np.ndarray  # parameter set of each integrated site
    solve: object  # the coupled equilibrium solver, or None (sites independent)


class _ElastinAt:
    """Remaining elastin ``1 - d (1 - exp(-t / damage_time))`` at time ``t``."""

    def __init__(self, damage, damage_time):
        self.damage, self.damage_time = damage, damage_time

    def __call__(self, time):
        return 1.0 - self.damage * (1.0 - np.exp(-time / self.damage_time))


def _damaged_sites(P, s, options):
    """Sites to integrate: the damaged ones, or every site of a damaged set."""
    damage = elastin_damage(
        s[None, :], P[:, :1], P[:, 1:2], P[:, 2:3], options["alpha"]
    )
    if options["axial_coupling"]:
        # every site of a damaged set takes part (the curvature couples them);
        # undamaged sets stay exactly homeostatic
        rows = np.flatnonzero(damage.max(axis=1) > _DAMAGE_FLOOR)
        active = np.zeros_like(damage, dtype=bool)
        active[rows] = True
        ds = (s[1] - s[0]) / (0.5 * options["healthy_diameter"])
        solve = functools.partial(
            coupled_equilibrium, ds=ds, axial_force=options["axial_force"]
        )
        return _DamagedSites(active, damage[rows], rows[:, None], solve)
    active = damage > _DAMAGE_FLOOR
    return _DamagedSites(active, damage[active], np.nonzero(active)[0], None)


def _integrate(sites, unique_t, n_sets, h_max, options):
    """RK4 steps of the damaged sites' state; the dilation at each of ``unique_t``."""
    from numpy.linalg import LinAlgError

    d, set_of = sites.damage, sites.set_of
    x_at = np.ones((unique_t.size, n_sets, options["n_sites"]))
    x = np.ones_like(d)
    log_mu = np.zeros_like(d)
    log_rho = np.full_like(d, -np.log(G_COLLAGEN))
    elastin_at = _ElastinAt(d, options["damage_time"])
    report = VerboseReporter("simulate_mdc_growth", options["verbose"])
    every = max(max(math.ceil(unique_t[-1] / h_max), 1) // 10, 1)
    t, n_done = 0.0, 0
    for k, t_next in enumerate(unique_t):
        while t < t_next - 1e-12 and d.size:
            h = min(h_max, t_next - t)
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    x, log_mu, log_rho = advance(
                        x,
                        log_mu,
                        log_rho,
                        t,
                        h,
                        elastin_at,
                        turnover_time=options["turnover_time"],
                        k_sigma=options["k_sigma"],
                        solve=sites.solve,
                    )
            except LinAlgError:
                raise _runaway(set_of, t + h) from None
            # a radius below half the healthy one solves no equilibrium of the
            # damaged wall: the Newton iteration lost the physical branch
            sane = (
                (x > 0.5) & np.isfinite(x) & np.isfinite(log_mu) & np.isfinite(log_rho)
            )
            if not np.all(sane):
                raise _runaway(np.broadcast_to(set_of, x.shape)[~sane], t + h)
            t = t_next if h == t_next - t else t + h
            n_done += 1
            if n_done % every == 0:
                report(
                    f"t = {t:.2f} / {unique_t[-1]:.2f} years, max diameter "
                    f"{options['healthy_diameter'] * x.max():.3f} cm"
                )
        x_at[k][sites.active] = x.ravel()
    return x_at


def _simulate(P, t_out, h_max, options):
    """Integrate the parameter sets ``P`` to the 1-D ``t_out``: (n_sets, n_times, n_sites)."""
    healthy_diameter = options["healthy_diameter"]
    s = np.linspace(0.0, options["centerline_length"], options["n_sites"])
    sites = _damaged_sites(P, s, options)
    unique_t, inverse = np.unique(t_out, return_inverse=True)
    x_at = _integrate(sites, unique_t, P.shape[0], h_max, options)
    n_huge = int(np.sum(x_at.max(axis=(0, 2)) > _RUPTURE_RATIO))
    if n_huge:
        warnings.warn(
            f"simulate_mdc_growth: {n_huge} of {P.shape[0]} parameter sets dilate "
            f"beyond {_RUPTURE_RATIO:g}x the healthy diameter, far past rupture sizes; "
            "the membrane model is outside its range there (lower k_d or the time span).",
            RuntimeWarning,
            stacklevel=3,
        )
    diameters = x_at[inverse]
    del x_at
    with np.errstate(over="ignore"):
        diameters *= healthy_diameter
    if not np.all(np.isfinite(diameters)):
        raise ValueError(
            f"healthy_diameter={healthy_diameter} times the dilation of the wall "
            "overflows the float range; give the diameter in cm."
        )
    return np.transpose(diameters, (1, 0, 2))


def resample_mdc_times(curves, grid, times):
    """Read series of curves off at other times by a cubic spline in time.

    Turns curves simulated (or surrogate-predicted) on a common time grid into
    curves on each series' own, irregular scan schedule.

    Parameters
    ----------
    curves : array-like of shape (n_series, n_grid, n_sites)
        Curves of every series at the times ``grid``.
    grid : array-like of shape (n_grid,)
        Strictly increasing times of the curves (>= 2 of them).
    times : array-like of shape (n_series, n_times) or (n_times,)
        Times to read off, per series (1-D: the same for all), inside
        ``[grid[0], grid[-1]]``.

    Returns
    -------
    resampled : ndarray of shape (n_series, n_times, n_sites)

    Raises
    ------
    TypeError
        If an argument is not real numbers (bools included).
    ValueError
        If an argument is NaN, infinite or of the wrong shape, ``grid`` is not
        strictly increasing, ``times`` lie outside it, or the spline leaves the
        float range (grid spacings hundreds of orders of magnitude apart); the
        time axis is scaled to [0, 1] first, so any one time unit works.
    MemoryBudgetError
        If the spline and the result exceed the memory budget.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.datasets import resample_mdc_times
    >>> grid = np.arange(5.0)
    >>> curves = (2.0 + 0.1 * grid**2)[None, :, None] * np.ones((1, 1, 3))
    >>> resample_mdc_times(curves, grid, [[0.5, 2.5]])[0, :, 0].round(6)
    array([2.025, 2.625])
    """
    C = _check_array(curves, "curves")
    grid = _check_array(grid, "grid")
    if C.ndim != 3:
        raise ValueError(
            f"curves must be 3-D (n_series, n_grid, n_sites); got shape {C.shape}."
        )
    if grid.shape != (C.shape[1],) or grid.size < 2:
        raise ValueError(
            f"grid must be 1-D with one time per curve ({C.shape[1]}, at least 2); "
            f"got shape {grid.shape}."
        )
    if np.any(np.diff(grid) <= 0):
        raise ValueError("grid must be finite and strictly increasing.")
    span = grid[-1] - grid[0]
    if not np.isfinite(span):
        raise ValueError(f"grid spans [{grid[0]}, {grid[-1]}], beyond the float range.")
    T = _check_array(times, "times")
    if T.ndim == 1:
        T = np.broadcast_to(T, (C.shape[0], T.size))
    if T.ndim != 2 or T.shape[0] != C.shape[0]:
        raise ValueError(
            f"times must be 1-D or have shape ({C.shape[0]}, n_times); got "
            f"{np.shape(times)}."
        )
    if T.size and (T.min() < grid[0] or T.max() > grid[-1]):
        raise ValueError(
            f"times must be finite and inside the grid [{grid[0]}, {grid[-1]}]."
        )
    check_memory(
        _resample_bytes(C.shape[0], C.shape[1], C.shape[2], T.shape[1]),
        f"resampling {C.shape[0]} series of {C.shape[2]} sites from {C.shape[1]} "
        f"grid times to {T.shape[1]} times (the spline coefficients and the result)",
        "resample fewer series at once",
    )
    # not-a-knot cubic spline of every series and site; each series is evaluated
    # at its own times only (piecewise-polynomial coefficients, Horner's rule). The
    # time axis is scaled to [0, 1]: the coefficients of a grid in seconds or in
    # millennia stay in the float range.
    u_grid = (grid - grid[0]) / span
    u = (T - grid[0]) / span
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            coef = CubicSpline(
                u_grid, C, axis=1
            ).c  # (4, n_grid - 1, n_series, n_sites)
        except ValueError:
            coef = np.full(1, np.nan)
        if not np.all(np.isfinite(coef)):
            raise ValueError(
                "the cubic spline through curves on grid leaves the float range (grid "
                "spacings that differ by hundreds of orders of magnitude, or huge "
                "curves); resample on a more even grid."
            )
        k = np.clip(np.searchsorted(u_grid, u, side="right") - 1, 0, grid.size - 2)
        dx = (u - u_grid[k])[..., None]
        rows = np.arange(C.shape[0])[:, None]
        out = coef[0, k, rows]
        for m in range(1, 4):
            out *= dx
            out += coef[m, k, rows]
    if not np.all(np.isfinite(out)):
        raise ValueError("the resampled curves overflow the float range.")
    return out


def _resample_bytes(n_series, n_grid, n_sites, n_times):
    """Peak bytes of :func:`resample_mdc_times`: spline coefficients and work, result."""
    values = float(n_series) * float(n_sites)
    return 8.0 * values * (_SPLINE_ARRAYS_PER_GRID_TIME * float(n_grid) + 1.5 * n_times)


def translate_mdc(curves, shift, *, offset=0.0):
    """Translate maximum-diameter curves along the centerline ([1]_ section 5.3.4).

    The augmentation of [1]_ Figure 5.3 (dashed red line): real curves that were
    truncated in pre-processing do not start at the healthy diameter, which a
    curve shifted along the centerline reproduces. Sites are moved by ``shift``
    (linear interpolation for fractional shifts); sites uncovered at an end take
    that end's value.

    Parameters
    ----------
    curves : array-like of shape (..., n_sites)
        One or many curves (the last axis runs along the centerline).
    shift : float or array-like broadcastable to ``curves.shape[:-1]``
        Translation in sites; positive moves the curve toward higher site indices
        (a negative shift truncates its start).
    offset : float or array-like, default=0.0
        Added to the diameters afterwards (cm); broadcast like ``shift``.

    Returns
    -------
    translated : ndarray of shape (..., n_sites)

    Raises
    ------
    TypeError
        If an argument is not real numbers (bools included).
    ValueError
        If an argument is NaN or infinite, ``curves`` has fewer than 2 sites,
        the arguments do not broadcast, or ``curves + offset`` overflows.
        A shift beyond the curve leaves the end's value everywhere.
    MemoryBudgetError
        If the broadcast result and its work arrays exceed the memory budget.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.datasets import translate_mdc
    >>> translate_mdc(np.array([2.0, 2.0, 3.0, 4.0, 3.0]), -1)
    array([2., 3., 4., 3., 3.])
    """
    C = _check_array(curves, "curves")
    if C.ndim == 0 or C.shape[-1] < 2:
        raise ValueError("curves must have at least 2 sites on their last axis.")
    shift = _check_array(shift, "shift")
    offset = _check_array(offset, "offset")
    n = C.shape[-1]
    src_shape = shift.shape + (n,)
    shape = _broadcast_shape(
        (C.shape, src_shape, offset.shape + (1,)),
        ("curves", "shift (with the sites axis)", "offset (with the sites axis)"),
    )
    check_memory(
        _translate_bytes(src_shape, shape),
        f"the translated curves of shape {shape} (curves {C.shape}, shift "
        f"{shift.shape}, offset {offset.shape})",
        "translate fewer curves at once",
    )
    src = np.arange(n) - shift[..., None]
    src = np.clip(src, 0.0, n - 1.0)
    lo = np.minimum(np.floor(src).astype(np.int64), n - 2)
    frac = src - lo
    C = np.broadcast_to(C, shape)
    lo = np.broadcast_to(lo, shape)
    frac = np.broadcast_to(frac, shape)
    left = np.take_along_axis(C, lo, axis=-1)
    right = np.take_along_axis(C, lo + 1, axis=-1)
    with np.errstate(over="ignore", invalid="ignore"):
        out = left + frac * (right - left) + offset[..., None]
    if not np.all(np.isfinite(out)):
        raise ValueError(
            "curves translated and raised by offset overflow the float range."
        )
    return out


def _translate_bytes(src_shape, shape):
    """Peak bytes of :func:`translate_mdc`: index work arrays, gathered curves."""
    return 8.0 * 4.0 * (_n_elements(src_shape) + _n_elements(shape))


def merge_second_peak(first, second, *, split=None, blend=10, shift=0.0):
    """Merge two maximum-diameter curves into one with two enlargements.

    The single damage function (5.1) gives one local enlargement; some patients
    show a second one. As in [1]_ section 5.3.4, Figure 5.3 (dotted black line), the merged
    curve follows ``first`` on the first part of the centerline (so the two
    overlap there) and ``second`` (optionally translated by ``shift`` sites) on
    the rest, with a raised-cosine cross-fade of ``blend`` sites around the
    switch-over site ``split`` so the curve stays continuous.

    Parameters
    ----------
    first, second : array-like of shape (..., n_sites)
        Curves, broadcast against each other.
    split : int or None, default=None
        Site where ``second`` takes over. None picks, for each curve, the site
        between the two curves' peaks where they are closest (where they cross),
        so neither enlargement is cut; the middle site when the peaks coincide.
    blend : int, default=10
        Width of the cross-fade in sites (0 for a hard splice).
    shift : float, default=0.0
        Translation (in sites) of ``second`` along the centerline first (see
        :func:`translate_mdc`), e.g. to move its peak into the second half.

    Returns
    -------
    merged : ndarray of shape (..., n_sites)

    Raises
    ------
    TypeError
        If ``first`` or ``second`` is not real numbers, ``split`` or ``blend``
        not an int or ``shift`` not a real number (bools included).
    ValueError
        If the curves are NaN, infinite or of different lengths, ``split`` lies
        outside ``[0, n_sites]``, ``blend`` is negative or ``shift`` not finite.
        A ``blend`` much wider than the curves weighs both by one half.
    MemoryBudgetError
        If the broadcast result and its work arrays exceed the memory budget.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.datasets import merge_second_peak
    >>> a = np.array([2.0, 4.0, 2.0, 2.0, 2.0, 2.0])
    >>> b = np.array([2.0, 2.0, 2.0, 2.0, 3.0, 2.0])
    >>> merge_second_peak(a, b, blend=0, split=3)
    array([2., 4., 2., 2., 3., 2.])
    """
    A = _check_array(first, "first")
    B = _check_array(second, "second")
    if A.ndim == 0 or B.ndim == 0 or A.shape[-1] != B.shape[-1]:
        raise ValueError(
            "first and second must be curves with the same number of sites on their "
            f"last axis; got shapes {A.shape} and {B.shape}."
        )
    n = A.shape[-1]
    if split is not None:
        split = _check_scalar(split, "split", integer=True)
        if not 0 <= split <= n:
            raise ValueError(
                f"split must be an integer site index in [0, {n}]; got {split!r}."
            )
    if _is_bool(blend) or not isinstance(blend, Integral):
        raise _ArgumentTypeError(
            f"blend must be a non-negative integer; got {blend!r}."
        )
    if blend < 0:
        raise ValueError(f"blend must be a non-negative integer; got {blend!r}.")
    shift = _check_scalar(shift, "shift")
    shape = _broadcast_shape((A.shape, B.shape), ("first", "second"))
    check_memory(
        8.0 * 6.0 * _n_elements(shape),
        f"the merged curves of shape {shape} (first {A.shape}, second {B.shape})",
        "merge fewer curves at once",
    )
    if shift:
        B = translate_mdc(B, shift)
    A, B = np.broadcast_arrays(A, B)
    k = np.arange(n)
    if split is None:
        ia, ib = A.argmax(axis=-1)[..., None], B.argmax(axis=-1)[..., None]
        between = (k >= np.minimum(ia, ib)) & (k <= np.maximum(ia, ib))
        gap = np.where(between, np.abs(A - B), np.inf)
        cut = np.where(ia[..., 0] == ib[..., 0], n // 2, gap.argmin(axis=-1))
        split_at = cut[..., None].astype(float)
    else:
        split_at = float(split)
    centre = k + 0.5
    if blend == 0:
        weight = (centre > split_at).astype(float)
    else:
        # a cross-fade wider than the float range is flat: weight 1/2 everywhere
        width = float(blend) if blend < 1e300 else math.inf
        u = np.clip((centre - split_at) / width + 0.5, 0.0, 1.0)
        weight = 0.5 - 0.5 * np.cos(np.pi * u)
    with np.errstate(over="ignore", invalid="ignore"):
        out = (1.0 - weight) * A + weight * B
    if not np.all(np.isfinite(out)):
        raise ValueError("the merged curves overflow the float range.")
    return out
