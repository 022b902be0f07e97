"""Simulated longitudinal AAA surface scans (seed chapter 4, Table 4.1).

The maximal diameter grows as the MASS log-linear growth model for men with
patient random effects; the surface is either a parametric infrarenal aorta
(trunk with a fusiform bulge and the iliac bifurcation) or a real CT aorta mesh
(the vmtk test surface, path passed in) deformed by a growing bulge.
"""

import json
from numbers import Integral, Real
from pathlib import Path

import numpy as np
from sklearn.utils import Bunch, check_random_state

from ..utils._memory import check_memory

__all__ = ["make_aaa_scans", "make_aaa_cohort", "MASS_GROWTH_MEN", "SEED_SCAN_TIMES"]

#: MASS trial log-linear growth model for men, ``log(D_cm) = beta0 + b0 +
#: (beta1 + b1) t + eps``, ``(b0, b1) ~ N(0, [[s0^2, rho s0 s1], [., s1^2]])``,
#: as parameterised in the AAA_DES_model input files (Sweeting et al.); the
#: same numbers are in ``shared/data/aaa/growth_parameters.json``.
MASS_GROWTH_MEN = {
    "beta0": 1.271522,
    "beta1_per_year": 0.0583881,
    "sigma0": 0.175918,
    "sigma1": 0.036214,
    "rho": 0.426014,
    "sigmaW": 0.075256,
}

#: Scan times in years of the seed's 7 patients (seed Table 4.1).
SEED_SCAN_TIMES = {
    "P1": [0, 1.07, 5.76, 6.70, 7.68, 8.64, 9.10],
    "P2": [0, 1.02, 2.04, 2.94, 3.94, 5.85],
    "P3": [0, 1.06, 2.07, 3.07, 3.54],
    "P4": [0, 0.63, 1.85, 2.87, 3.84],
    "P5": [0, 0.27, 0.74, 1.57],
    "P6": [0, 2.12, 2.58, 3.28, 3.99, 4.31],
    "P7": [0, 1.11, 2.15, 3.20],
}


def _growth_parameters(growth_parameters):
    if growth_parameters is None:
        return dict(MASS_GROWTH_MEN)
    if isinstance(growth_parameters, (str, Path)):
        with open(growth_parameters) as fh:
            data = json.load(fh)
        growth_parameters = data.get("mass_log_linear_growth_men", data)
    if not isinstance(growth_parameters, dict):
        raise TypeError(
            "growth_parameters must be None, a dict or a path to a json file; "
            f"got {type(growth_parameters).__name__}."
        )
    missing = set(MASS_GROWTH_MEN) - {"sigmaW"} - set(growth_parameters)
    if missing:
        raise ValueError(f"growth_parameters lacks {sorted(missing)}.")
    out = dict(MASS_GROWTH_MEN)
    out.update({k: float(growth_parameters[k]) for k in out if k in growth_parameters})
    if not all(np.isfinite(v) for v in out.values()):
        raise ValueError("growth_parameters must be finite numbers.")
    for key in ("sigma0", "sigma1", "sigmaW"):
        if out[key] < 0:
            raise ValueError(
                f"growth_parameters[{key!r}] is a standard deviation, must be >= 0; "
                f"got {out[key]}."
            )
    if not -1.0 <= out["rho"] <= 1.0:
        raise ValueError(
            f"growth_parameters['rho'] is a correlation, must lie in [-1, 1]; "
            f"got {out['rho']}."
        )
    return out


def _draw_effects(params, rng):
    s0, s1, rho = params["sigma0"], params["sigma1"], params["rho"]
    cov = np.array([[s0**2, rho * s0 * s1], [rho * s0 * s1, s1**2]])
    return rng.multivariate_normal(np.zeros(2), cov)


def _diameters(params, effects, times, growth_scale=1.0):
    """Maximal diameter in mm at ``times`` (years) from the MASS model (no eps)."""
    b0, b1 = effects
    slope = growth_scale * (params["beta1_per_year"] + b1)
    log_d = params["beta0"] + b0 + slope * np.asarray(times)
    return 10.0 * np.exp(log_d)


def _parametric_grid_bytes(max_diameter, resolution):
    """Bytes of the work arrays of :func:`_parametric_mesh` (about 12 float64 grids)."""
    half = max(max_diameter / 2.0, 40.0) + 6.0
    n_xy = 2.0 * half / resolution + 2.0
    n_z = (105.0 + 50.0) / resolution + 6.0
    return 12.0 * 8.0 * n_xy * n_xy * n_z


def _parametric_mesh(max_diameter, resolution):
    """Infrarenal aorta with a fusiform bulge and two iliac arteries (mm, z up).

    The trunk (along z) tapers into the bifurcation below z = 0; the iliacs
    run from the origin towards ``(+-25, 0, -60)``. Closed by flat caps at
    z = -50 and z = 105 mm, like a segmented CT surface.
    """
    try:
        from skimage.measure import marching_cubes
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "the parametric geometry of make_aaa_scans needs scikit-image; install "
            "the 'mesh' extra: pip install 'sklearn_predmodels[mesh]'."
        ) from exc
    import trimesh

    r0, z_top, z_c, width = 10.0, 105.0, 55.0, 18.0
    bulge = max(max_diameter / 2.0 - r0, 0.0)
    r_il, z_il = 6.0, -50.0
    half = max(max_diameter / 2.0, 40.0) + 6.0
    xs = np.arange(-half, half + resolution, resolution)
    zs = np.arange(z_il - 2 * resolution, z_top + 2.5 * resolution, resolution)
    gx, gy, gz = np.meshgrid(xs, xs, zs, indexing="ij")
    radius = r0 + bulge * np.exp(-0.5 * ((gz - z_c) / width) ** 2)
    # the trunk ends at the bifurcation (z = 0), tapering over 15 mm into the
    # iliac arteries: a trunk continued down to the iliac caps leaves a crevice
    # of 0-3 mm between it and each iliac, finer than the point noise resolves
    radius = radius * np.clip(1.0 + gz / 15.0, 0.0, 1.0)
    f = np.sqrt(gx**2 + gy**2) - radius
    for side in (-1.0, 1.0):
        end = np.array([side * 25.0, 0.0, z_il - 10.0])
        p = np.stack([gx, gy, gz], axis=-1)
        s = np.clip((p @ end) / (end @ end), 0.0, 1.0)
        d = np.linalg.norm(p - s[..., None] * end, axis=-1)
        f = np.minimum(f, d - r_il)
    f = np.maximum(f, np.maximum(z_il - gz, gz - z_top))  # flat caps: a closed surface
    verts, faces, _, _ = marching_cubes(f, 0.0, spacing=(resolution,) * 3)
    verts += np.array([xs[0], xs[0], zs[0]])
    return trimesh.Trimesh(verts, faces)


def _deform_mesh(mesh, scale_at_axis, axis, center_line):
    """Scale the cross-sections about the local centre by ``scale_at_axis(s)``."""
    v = mesh.vertices.copy()
    s = v[:, axis]
    centre = center_line(s)
    other = [r for r in range(3) if r != axis]
    factor = scale_at_axis(s)
    v[:, other] = centre + factor[:, None] * (v[:, other] - centre)
    import trimesh

    return trimesh.Trimesh(v, mesh.faces.copy(), process=False)


def _real_geometry(path):
    import trimesh

    mesh = trimesh.load(path, force="mesh")
    v = mesh.vertices
    axis = int(np.argmax(np.ptp(v, axis=0)))
    other = [r for r in range(3) if r != axis]
    s = v[:, axis]
    edges = np.linspace(s.min(), s.max(), 41)
    mids = 0.5 * (edges[1:] + edges[:-1])
    bins = np.clip(np.digitize(s, edges) - 1, 0, 39)
    cents = np.array([v[bins == b][:, other].mean(0) for b in range(40)])
    spread = np.array([np.ptp(v[bins == b][:, other[0]]) for b in range(40)])
    # the bifurcation end is the wider one; the bulge sits on the trunk
    trunk_high = spread[-8:].mean() < spread[:8].mean()
    frac = 0.7 if trunk_high else 0.3
    s_c = s.min() + frac * (s.max() - s.min())
    radii = np.array(
        [
            np.linalg.norm(v[bins == b][:, other] - cents[b], axis=1).mean()
            for b in range(40)
        ]
    )
    base_diameter = 2.0 * np.interp(s_c, mids, radii)

    def center_line(x):
        return np.column_stack([np.interp(x, mids, cents[:, k]) for k in range(2)])

    width = 0.12 * (s.max() - s.min())
    return mesh, axis, center_line, s_c, width, base_diameter


def _check_times(scan_times):
    try:
        times = np.asarray(scan_times, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"scan_times must be numbers (years); got {scan_times!r}."
        ) from None
    if times.ndim != 1 or len(times) < 1 or not np.all(np.isfinite(times)):
        raise ValueError("scan_times must be a non-empty 1-D array of finite times.")
    if np.any(np.diff(times) <= 0):
        raise ValueError("scan_times must be strictly increasing.")
    return times


def make_aaa_scans(
    scan_times=None,
    *,
    geometry="parametric",
    n_points=2000,
    noise=0.5,
    growth_parameters=None,
    resolution=1.5,
    growth_scale=1.0,
    random_state=None,
):
    """Longitudinal surface point clouds of one simulated AAA patient (seed ch. 4).

    Parameters
    ----------
    scan_times : array-like of shape (n_scans,) or None, default=None
        Scan times in years; None uses patient P1 of seed Table 4.1.
    geometry : "parametric" or path-like, default="parametric"
        ``"parametric"``: a trunk (radius 10 mm) with a fusiform bulge and two
        iliac arteries, closed by flat caps like a segmented CT surface. A path: a closed surface mesh (e.g.
        ``shared/data/aaa/vmtk_aorta/aorta-surface.stl``, not shipped) whose
        trunk gets a growing Gaussian bulge about its local centre line.
    n_points : int, default=2000
        Points sampled uniformly (by area) on each scan's surface.
    noise : float, default=0.5
        Standard deviation (mm) of isotropic Gaussian noise on the points.
    growth_parameters : dict, path-like or None, default=None
        MASS log-linear growth parameters (keys of ``sklearn_predmodels.datasets.MASS_GROWTH_MEN``), or
        a path to a json file with a ``"mass_log_linear_growth_men"`` entry
        (like ``shared/data/aaa/growth_parameters.json``). None uses the
        published values embedded in ``sklearn_predmodels.datasets.MASS_GROWTH_MEN``.
    resolution : float, default=1.5
        Grid step (mm) of the parametric surface's marching cubes.
    growth_scale : float, default=1.0
        Factor on the patient's log-diameter growth rate ``beta1 + b1``: 1 is
        the MASS model; larger values simulate fast-growing aneurysms (e.g.
        to test whether a forecast extrapolates growth at all).
    random_state : int, RandomState instance or None, default=None
        Seeds the patient's random effects, the sampling and the noise.

    Returns
    -------
    data : Bunch
        ``points`` (n_scans * n_points, 4) rows ``(x, y, z, t)`` in mm and
        years; ``times`` (n_scans,); ``scan_index`` (per point);
        ``max_diameters`` (mm, per scan, the MASS curve without measurement
        error); ``meshes`` (the true surfaces, ``trimesh.Trimesh``);
        ``random_effects`` ``(b0, b1)``; ``growth_parameters``; ``DESCR``.

    Notes
    -----
    The MASS model describes the maximal diameter measured by ultrasound; its
    measurement error ``sigmaW`` is not added to the geometry (the scans'
    error is the point noise).

    The parametric surface is built on a grid whose size grows with the
    largest diameter (far-future scan times give huge aneurysms); its memory
    is estimated first and a
    :class:`~sklearn_predmodels.utils.MemoryBudgetError` is raised above the
    budget of :func:`sklearn_predmodels.utils.check_memory`.

    References
    ----------
    Seed dissertation, section 4.1 and Table 4.1. MASS growth model as
    parameterised in the AAA_DES_model (Sweeting et al.).

    Examples
    --------
    >>> from sklearn_predmodels.datasets import make_aaa_scans
    >>> data = make_aaa_scans([0.0, 1.0], n_points=500, random_state=0)
    >>> data.points.shape
    (1000, 4)
    >>> bool(data.max_diameters[1] > data.max_diameters[0])
    True
    """
    times = _check_times(SEED_SCAN_TIMES["P1"] if scan_times is None else scan_times)
    if isinstance(n_points, bool) or not isinstance(n_points, Integral) or n_points < 1:
        raise ValueError(f"n_points must be a positive int; got {n_points!r}.")
    check_memory(
        8.0 * 4 * float(n_points) * len(times),
        f"the (n_scans * n_points, 4) point array for n_points={n_points} and "
        f"{len(times)} scans",
        "lower n_points",
    )
    if not isinstance(noise, Real) or noise < 0:
        raise ValueError(f"noise must be a non-negative float; got {noise!r}.")
    if not isinstance(resolution, Real) or resolution <= 0:
        raise ValueError(f"resolution must be positive; got {resolution!r}.")
    if not isinstance(growth_scale, Real) or not np.isfinite(growth_scale):
        raise ValueError(f"growth_scale must be a finite float; got {growth_scale!r}.")
    rng = check_random_state(random_state)
    params = _growth_parameters(growth_parameters)
    effects = _draw_effects(params, rng)
    diameters = _diameters(params, effects, times, growth_scale)

    if isinstance(geometry, str) and geometry == "parametric":
        check_memory(
            _parametric_grid_bytes(float(np.max(diameters)), float(resolution)),
            f"the parametric surface grid for a {np.max(diameters):.4g} mm aneurysm "
            f"(scan time {times[int(np.argmax(diameters))]:.4g} y, "
            f"resolution={resolution})",
            "use scan times within a few decades, a coarser resolution or a "
            "smaller growth_scale",
        )
        meshes = [_parametric_mesh(d, resolution) for d in diameters]
        descr = "parametric infrarenal aorta with a fusiform bulge"
    elif isinstance(geometry, (str, Path)):
        if not Path(geometry).exists():
            raise FileNotFoundError(f"surface mesh not found: {geometry}")
        base, axis, centre, s_c, width, d_base = _real_geometry(geometry)
        meshes = []
        for d in diameters:
            gain = max(d / d_base - 1.0, 0.0)
            meshes.append(
                _deform_mesh(
                    base,
                    lambda s, g=gain: 1.0 + g * np.exp(-0.5 * ((s - s_c) / width) ** 2),
                    axis,
                    centre,
                )
            )
        descr = f"CT aorta {Path(geometry).name} with a growing bulge"
    else:
        raise ValueError(
            f"geometry must be 'parametric' or a path to a mesh; got {geometry!r}."
        )

    import trimesh

    rows, index = [], []
    for k, (mesh, t) in enumerate(zip(meshes, times)):
        pts, _ = trimesh.sample.sample_surface(
            mesh, n_points, seed=int(rng.randint(np.iinfo(np.int32).max))
        )
        pts = pts + noise * rng.standard_normal(pts.shape)
        rows.append(np.column_stack([pts, np.full(n_points, t)]))
        index.append(np.full(n_points, k))
    return Bunch(
        points=np.vstack(rows),
        times=times,
        scan_index=np.concatenate(index),
        max_diameters=diameters,
        meshes=meshes,
        random_effects=effects,
        growth_parameters=params,
        DESCR=descr,
    )


def make_aaa_cohort(
    scan_times=None,
    *,
    geometry="parametric",
    n_points=2000,
    noise=0.5,
    growth_parameters=None,
    resolution=1.5,
    growth_scale=1.0,
    random_state=None,
):
    """A cohort of simulated patients, by default the seed's 7 (Table 4.1).

    Parameters
    ----------
    scan_times : dict of str to array-like, or None, default=None
        Patient id to scan times (years); None uses seed Table 4.1 (P1..P7).
    geometry, n_points, noise, growth_parameters, resolution
        As in :func:`make_aaa_scans`.
    growth_scale : float or dict of str to float, default=1.0
        As in :func:`make_aaa_scans`, for every patient or per patient id.
    random_state : int, RandomState instance or None, default=None
        Seeds every patient (each draws its own random effects).

    Returns
    -------
    cohort : dict of str to Bunch
        One :func:`make_aaa_scans` result per patient.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import make_aaa_cohort
    >>> cohort = make_aaa_cohort({"A": [0, 1], "B": [0, 2]}, n_points=200,
    ...                          random_state=0)
    >>> sorted(cohort)
    ['A', 'B']
    """
    schedule = SEED_SCAN_TIMES if scan_times is None else scan_times
    if not isinstance(schedule, dict) or not schedule:
        raise TypeError("scan_times must be a non-empty dict of patient id to times.")
    rng = check_random_state(random_state)
    scales = growth_scale if isinstance(growth_scale, dict) else {}
    return {
        pid: make_aaa_scans(
            times,
            geometry=geometry,
            n_points=n_points,
            noise=noise,
            growth_parameters=growth_parameters,
            resolution=resolution,
            growth_scale=scales.get(pid, 1.0) if scales else growth_scale,
            random_state=rng.randint(np.iinfo(np.int32).max),
        )
        for pid, times in schedule.items()
    }


def fast_growth_scales(scan_times=None, radial_mm=3.5, random_state=None):
    """``growth_scale`` per patient so the bulge radius grows ``radial_mm`` over the last gap.

    Replays :func:`make_aaa_cohort`'s draws of the patients' random effects for
    the same ``random_state`` and solves for each patient's scale by bisection;
    pass the result as ``make_aaa_cohort(scan_times, growth_scale=...,
    random_state=random_state)`` for a fast-growth cohort.

    Parameters
    ----------
    scan_times : dict of str to array-like or None, default=None
        Scan times (years) per patient; None means seed Table 4.1.
    radial_mm : float, default=3.5
        Growth of the bulge radius between the last two scans.
    random_state : int, RandomState instance or None, default=None

    Returns
    -------
    scales : dict of str to float
    """
    schedule = SEED_SCAN_TIMES if scan_times is None else scan_times
    rng = check_random_state(random_state)
    params = _growth_parameters(None)
    out = {}
    for pid, times in schedule.items():
        times = np.asarray(times, dtype=float)
        effects = _draw_effects(
            params, check_random_state(rng.randint(np.iinfo(np.int32).max))
        )
        lo, hi = 0.1, 200.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            d = _diameters(params, effects, times, mid)
            lo, hi = (lo, mid) if (d[-1] - d[-2]) / 2 >= radial_mm else (mid, hi)
        out[pid] = hi
    return out
