"""Simulated longitudinal AAA surface scans (dissertation chapter 4, Table 4.1).

The maximal diameter grows as the MASS log-linear growth model for men with
patient random effects; the surface is either a parametric infrarenal aorta
(trunk with a fusiform bulge and the iliac bifurcation) or a real CT aorta mesh
(the vmtk test surface, path passed in) deformed by a growing bulge.
"""

import functools
import json
import math
from pathlib import Path

import numpy as np
from sklearn.utils import Bunch, check_random_state

from ..utils._memory import check_memory
from ._validation import _check_array, _check_random_state, _check_scalar

__all__ = ["make_aaa_scans", "make_aaa_cohort", "MASS_GROWTH_MEN", "PATIENT_SCAN_TIMES"]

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

#: Scan times in years of the dissertation's 7 patients (its Table 4.1), by patient id.
PATIENT_SCAN_TIMES = {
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
    for key in out:
        if key in growth_parameters:
            out[key] = _check_scalar(
                growth_parameters[key], f"growth_parameters[{key!r}]"
            )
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
    for key in ("sigma0", "sigma1"):
        if not out[key] < 1e150:  # its square, a covariance, in the float range
            raise ValueError(
                f"growth_parameters[{key!r}] = {out[key]} is a standard deviation of a "
                "log-diameter: its square leaves the float range."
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
    with np.errstate(over="ignore", invalid="ignore"):
        log_d = params["beta0"] + b0 + slope * np.asarray(times)
        return 10.0 * np.exp(log_d)


# the geometry of the parametric aorta (mm): trunk radius, top, bulge centre and
# width; iliac radius and the z of their caps
_R_TRUNK, _Z_TOP, _Z_BULGE, _BULGE_WIDTH = 10.0, 105.0, 55.0, 18.0
_R_ILIAC, _Z_ILIAC = 6.0, -50.0
# cells of the float64 work blocks of the implicit function
_BLOCK_CELLS = 2**20


def _parametric_axes(max_diameter, resolution):
    """The x (= y) and z grid axes of :func:`_parametric_mesh`."""
    half = max(max_diameter / 2.0, 40.0) + 6.0
    xs = np.arange(-half, half + resolution, resolution)
    zs = np.arange(_Z_ILIAC - 2 * resolution, _Z_TOP + 2.5 * resolution, resolution)
    return xs, zs


def _grid_cells(diameters, resolution):
    """Cells of the grids of :func:`_parametric_mesh` (float arrays, per diameter)."""
    half = np.maximum(np.asarray(diameters, dtype=float) / 2.0, 40.0) + 6.0
    n_xy = np.floor(2.0 * half / resolution) + 2.0
    n_z = math.floor((_Z_TOP - _Z_ILIAC + 4.5 * resolution) / resolution) + 1.0
    return n_xy, n_z


def _trunk_radius(zs, max_diameter):
    bulge = np.maximum(np.asarray(max_diameter) / 2.0 - _R_TRUNK, 0.0)
    radius = _R_TRUNK + bulge * np.exp(-0.5 * ((zs - _Z_BULGE) / _BULGE_WIDTH) ** 2)
    # the trunk ends at the bifurcation (z = 0), tapering over 15 mm into the
    # iliac arteries: a trunk continued down to the iliac caps leaves a crevice
    # of 0-3 mm between it and each iliac, finer than the point noise resolves
    return radius * np.clip(1.0 + zs / 15.0, 0.0, 1.0)


def _surface_areas(diameters):
    """Areas (mm^2) of the parametric surfaces: the trunk, two iliacs and the caps."""
    zs = np.linspace(0.0, _Z_TOP, 421)
    r = _trunk_radius(zs, np.asarray(diameters, dtype=float)[:, None])
    dz = zs[1] - zs[0]
    # the lateral area of the surface of revolution, by the midpoint rule
    mid = 0.5 * (r[:, 1:] + r[:, :-1])
    slope = np.diff(r, axis=1) / dz
    trunk = np.sum(2 * np.pi * mid * np.sqrt(1.0 + slope**2), axis=1) * dz
    iliacs = 2 * 2 * np.pi * _R_ILIAC * math.hypot(25.0, 60.0)
    return trunk + iliacs + np.pi * (_R_TRUNK**2 + 2 * _R_ILIAC**2)


# bytes per cell of the grid: the float32 implicit function marching cubes reads;
# per cell of a work block: two float64 arrays; per face of a mesh: what it keeps
# (vertices, faces and trimesh's caches) once its points are sampled, and the
# transient arrays of marching cubes and trimesh's processing; faces per mm^2 of
# surface at a resolution of 1 mm (marching cubes' triangles). Measured with
# tracemalloc (numpy's allocations).
_BYTES_PER_CELL = 4.0
_BYTES_PER_BLOCK_CELL = 16.0
_BYTES_PER_FACE_KEPT = 140.0
_BYTES_PER_FACE_BUILT = 60.0
_FACES_PER_AREA = 2.8


def _surface_bytes(diameters, resolution):
    """Per diameter: the peak bytes of building one surface (its grid, then its
    mesh, the larger) and the bytes the mesh keeps."""
    n_xy, n_z = _grid_cells(diameters, resolution)
    cells = n_xy * n_xy * n_z
    block = np.minimum(cells, np.maximum(_BLOCK_CELLS, n_xy * n_z))
    faces = _FACES_PER_AREA * _surface_areas(diameters) / resolution**2
    peak = np.maximum(
        _BYTES_PER_CELL * cells + _BYTES_PER_BLOCK_CELL * block,
        (_BYTES_PER_FACE_KEPT + _BYTES_PER_FACE_BUILT) * faces,
    )
    return peak, _BYTES_PER_FACE_KEPT * faces


def _parametric_grid_bytes(max_diameter, resolution):
    """Peak bytes of one parametric surface: its grid, then its mesh, the larger."""
    return float(_surface_bytes([max_diameter], resolution)[0][0])


def _parametric_bytes(diameters, resolution):
    """Peak bytes of the parametric surfaces of all scans, built one after another,
    and the bytes their meshes keep.

    The meshes already built are kept while the next one's grid is computed.
    """
    peaks, kept = _surface_bytes(diameters, resolution)
    return float(np.sum(kept) + np.max(peaks - kept)), float(np.sum(kept))


def _parametric_field(max_diameter, resolution):
    """The implicit function of the parametric aorta on its grid (float32, < 0 inside).

    The trunk's radius depends on z only and each iliac's distance on its
    projection in the (x, z) plane, so the 3-D grid is computed from 1-D and 2-D
    pieces in float64 blocks of x-slices and stored in float32 (what marching
    cubes reads).
    """
    xs, zs = _parametric_axes(max_diameter, resolution)
    radius = _trunk_radius(zs, max_diameter)
    cap = np.maximum(_Z_ILIAC - zs, zs - _Z_TOP)  # flat caps: a closed surface
    y2 = xs**2
    field = np.empty((xs.size, xs.size, zs.size), dtype=np.float32)
    rows = max(_BLOCK_CELLS // (xs.size * zs.size), 1)
    for start in range(0, xs.size, rows):
        x = xs[start : start + rows, None]  # (b, 1)
        f = np.sqrt(x[:, :, None] ** 2 + y2[None, :, None]) - radius
        for side in (-1.0, 1.0):
            end = np.array([side * 25.0, 0.0, _Z_ILIAC - 10.0])
            # distance to the segment from the origin to `end` (y-component 0)
            t = np.clip((x * end[0] + zs * end[2]) / (end @ end), 0.0, 1.0)  # (b, nz)
            dx2 = (x - t * end[0]) ** 2
            dz2 = (zs - t * end[2]) ** 2
            d = dx2[:, None, :] + y2[None, :, None]
            d += dz2[:, None, :]
            np.sqrt(d, out=d)
            d -= _R_ILIAC
            np.minimum(f, d, out=f)
            del d
        np.maximum(f, cap, out=f)
        field[start : start + rows] = f
    return field, xs, zs


def _parametric_mesh(max_diameter, resolution):
    """Infrarenal aorta with a fusiform bulge and two iliac arteries (mm, z up).

    The trunk (along z) tapers into the bifurcation below z = 0; the iliacs
    run from the origin towards ``(+-25, 0, -60)``. Closed by flat caps at
    z = -50 and z = 105 mm, like a segmented CT surface.
    """
    from ..utils._optional import optional_import

    marching_cubes = optional_import("skimage.measure").marching_cubes
    import trimesh

    field, xs, zs = _parametric_field(max_diameter, resolution)
    verts, faces, _, _ = marching_cubes(field, 0.0, spacing=(resolution,) * 3)
    del field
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
    times = _check_array(scan_times, "scan_times")
    if times.ndim != 1 or len(times) < 1:
        raise ValueError("scan_times must be a non-empty 1-D array of finite times.")
    if np.any(np.diff(times) <= 0):
        raise ValueError("scan_times must be strictly increasing.")
    return times


# bytes per point: its (x, y, z, t) row and scan index while the scans are
# sampled, and twice that once they are stacked; per point of the scan being
# sampled: trimesh's work arrays and the noise. Measured with tracemalloc.
_BYTES_PER_POINT = 40.0
_BYTES_PER_POINT_SAMPLED = 130.0


def _points_bytes(n_points, n_scans):
    n_total = float(n_points) * n_scans
    return max(
        _BYTES_PER_POINT * n_total + _BYTES_PER_POINT_SAMPLED * float(n_points),
        2.0 * _BYTES_PER_POINT * n_total,
    )


def _check_options(n_points, noise, resolution):
    n_points = _check_scalar(n_points, "n_points", low=1, integer=True)
    noise = _check_scalar(noise, "noise", low=0)
    resolution = _check_scalar(resolution, "resolution", low=0, low_open=True)
    if resolution > _R_ILIAC:
        raise ValueError(
            f"resolution must be at most {_R_ILIAC:g} mm, the iliac arteries' radius "
            f"(a coarser grid misses them); got {resolution}."
        )
    return n_points, noise, resolution


def _check_diameters(diameters, times, growth_scale):
    if not np.all(np.isfinite(diameters)):
        raise ValueError(
            f"scan_times up to {times[-1]:.4g} years with growth_scale={growth_scale} "
            "give a maximal diameter beyond the float range (the MASS model grows "
            "exponentially); use scan times within a few decades (in years) or a "
            "smaller growth_scale."
        )


def _scans_bytes(n_points, diameters, resolution):
    """Peak bytes of one patient's parametric scans, and the bytes its result keeps."""
    n_scans = len(diameters)
    peak, kept = _parametric_bytes(diameters, resolution)
    return (
        _points_bytes(n_points, n_scans) + peak,
        2.0 * _BYTES_PER_POINT * n_points * n_scans + kept,
    )


def _bulge_factor(s, *, gain, s_c, width):
    """Radial scale ``1 + gain exp(-((s - s_c) / width)^2 / 2)`` along the axis."""
    return 1.0 + gain * np.exp(-0.5 * ((s - s_c) / width) ** 2)


def _scan_meshes(geometry, diameters, times, n_points, resolution):
    """One surface mesh per scan and the description of the geometry."""
    if isinstance(geometry, str) and geometry == "parametric":
        largest = float(np.max(diameters))
        check_memory(
            _scans_bytes(n_points, diameters, resolution)[0],
            f"the parametric surfaces of {len(times)} scans, the largest a "
            f"{largest:.4g} mm aneurysm (scan time "
            f"{times[int(np.argmax(diameters))]:.4g} y, resolution={resolution}), "
            f"and their points",
            "use scan times within a few decades, a coarser resolution, a "
            "smaller growth_scale or fewer scans",
        )
        meshes = [_parametric_mesh(d, resolution) for d in diameters]
        descr = "parametric infrarenal aorta with a fusiform bulge"
    elif isinstance(geometry, (str, Path)):
        if not Path(geometry).exists():
            raise FileNotFoundError(f"surface mesh not found: {geometry}")
        base, axis, centre, s_c, width, d_base = _real_geometry(geometry)
        check_memory(
            _points_bytes(n_points, len(times))
            + _BYTES_PER_FACE_KEPT * len(base.faces) * len(times),
            f"{len(times)} deformed copies of the {len(base.faces)}-face mesh "
            f"{Path(geometry).name} and their points",
            "use fewer scans or a coarser mesh",
        )
        meshes = [
            _deform_mesh(
                base,
                functools.partial(
                    _bulge_factor, gain=max(d / d_base - 1.0, 0.0), s_c=s_c, width=width
                ),
                axis,
                centre,
            )
            for d in diameters
        ]
        descr = f"CT aorta {Path(geometry).name} with a growing bulge"
    else:
        raise ValueError(
            f"geometry must be 'parametric' or a path to a mesh; got {geometry!r}."
        )

    return meshes, descr


def _sample_scans(meshes, times, diameters, n_points, noise, rng):
    """``n_points`` noisy surface points ``[x, y, z, t]`` per scan and their scan index."""
    import trimesh

    rows, index = [], []
    for k, (mesh, t) in enumerate(zip(meshes, times)):
        if not np.all(np.isfinite(mesh.vertices)):
            raise ValueError(
                f"the surface of scan {k} (t = {t:.4g} y, diameter "
                f"{diameters[k]:.4g} mm) is beyond the float range; use scan times "
                "within a few decades or a smaller growth_scale."
            )
        pts, _ = trimesh.sample.sample_surface(
            mesh, n_points, seed=int(rng.randint(np.iinfo(np.int32).max))
        )
        with np.errstate(over="ignore", invalid="ignore"):
            pts = pts + noise * rng.standard_normal(pts.shape)
        if not np.all(np.isfinite(pts)):
            raise ValueError(
                f"noise={noise} mm takes the points beyond the float range."
            )
        rows.append(np.column_stack([pts, np.full(n_points, t)]))
        index.append(np.full(n_points, k))
    return rows, index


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
    """Longitudinal surface point clouds of one simulated AAA patient ([1]_ chapter 4).

    Parameters
    ----------
    scan_times : array-like of shape (n_scans,) or None, default=None
        Scan times in years; None uses patient P1 of [1]_ Table 4.1
        (``PATIENT_SCAN_TIMES["P1"]``).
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
        Grid step (mm) of the parametric surface's marching cubes, in (0, 6]
        (a coarser grid misses the 6 mm iliac arteries).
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

    Raises
    ------
    TypeError
        If ``n_points`` is not an int, a number not a real number (bools
        included) or ``growth_parameters`` not a dict or path.
    ValueError
        If a number is NaN, infinite or out of range, ``scan_times`` is not
        strictly increasing, or the diameters or points leave the float range.
        :class:`~sklearn_predmodels.utils.MemoryBudgetError` (a ``ValueError``)
        when the surfaces and points exceed the memory budget.

    Notes
    -----
    The MASS model [2]_ describes the maximal diameter measured by ultrasound; its
    measurement error ``sigmaW`` is not added to the geometry (the scans'
    error is the point noise).

    The parametric surface is built on a grid whose size grows with the
    largest diameter (far-future scan times give huge aneurysms), in float32
    from separable pieces (the trunk's radius depends on z only, each iliac's
    distance on its projection in the (x, z) plane). The memory of the grid,
    the meshes and the points is estimated first and a
    :class:`~sklearn_predmodels.utils.MemoryBudgetError` is raised above the
    budget of :func:`sklearn_predmodels.utils.check_memory`; diameters beyond
    the float range (scan times of centuries) raise a ``ValueError``.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation; section 4.1 and Table 4.1.
    .. [2] MASS growth model as parameterised in the AAA_DES_model (Sweeting
       et al.).

    Examples
    --------
    >>> from sklearn_predmodels.datasets import make_aaa_scans
    >>> data = make_aaa_scans([0.0, 1.0], n_points=500, random_state=0)
    >>> data.points.shape
    (1000, 4)
    >>> bool(data.max_diameters[1] > data.max_diameters[0])
    True
    """
    times = _check_times(PATIENT_SCAN_TIMES["P1"] if scan_times is None else scan_times)
    n_points, noise, resolution = _check_options(n_points, noise, resolution)
    check_memory(
        _points_bytes(n_points, len(times)),
        f"the (n_scans * n_points, 4) point array for n_points={n_points} and "
        f"{len(times)} scans",
        "lower n_points",
    )
    growth_scale = _check_scalar(growth_scale, "growth_scale")
    rng = _check_random_state(random_state)
    params = _growth_parameters(growth_parameters)
    effects = _draw_effects(params, rng)
    diameters = _diameters(params, effects, times, growth_scale)
    _check_diameters(diameters, times, growth_scale)

    meshes, descr = _scan_meshes(geometry, diameters, times, n_points, resolution)
    rows, index = _sample_scans(meshes, times, diameters, n_points, noise, rng)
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
    """A cohort of simulated patients, by default the 7 of [1]_ (Table 4.1).

    Parameters
    ----------
    scan_times : dict of str to array-like, or None, default=None
        Patient id to scan times (years); None uses [1]_ Table 4.1 (P1..P7,
        ``PATIENT_SCAN_TIMES``).
    geometry, n_points, noise, growth_parameters, resolution
        As in :func:`make_aaa_scans`.
    growth_scale : float or dict of str to float, default=1.0
        As in :func:`make_aaa_scans`, for every patient or per patient id (ids
        missing from the dict get 1.0; ids that ``scan_times`` lacks raise a
        ``ValueError``).
    random_state : int, RandomState instance or None, default=None
        Seeds every patient (each draws its own random effects).

    Returns
    -------
    cohort : dict of str to Bunch
        One :func:`make_aaa_scans` result per patient.

    Notes
    -----
    For the parametric geometry the memory of the whole cohort (every patient's
    surfaces and points, kept while the next one is simulated) is checked
    against the budget before the first patient is simulated.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import make_aaa_cohort
    >>> cohort = make_aaa_cohort({"A": [0, 1], "B": [0, 2]}, n_points=200,
    ...                          random_state=0)
    >>> sorted(cohort)
    ['A', 'B']
    """
    schedule = PATIENT_SCAN_TIMES if scan_times is None else scan_times
    if not isinstance(schedule, dict) or not schedule:
        raise TypeError("scan_times must be a non-empty dict of patient id to times.")
    rng = _check_random_state(random_state)
    if isinstance(growth_scale, dict):
        unknown = [pid for pid in growth_scale if pid not in schedule]
        if unknown:
            raise ValueError(
                f"growth_scale names patients {unknown!r} that scan_times does not "
                f"have (its patients: {list(schedule)!r})."
            )
        scales = {pid: growth_scale.get(pid, 1.0) for pid in schedule}
    else:
        scales = dict.fromkeys(schedule, growth_scale)
    seeds = {pid: rng.randint(np.iinfo(np.int32).max) for pid in schedule}
    if isinstance(geometry, str) and geometry == "parametric":
        _check_cohort_memory(
            schedule, scales, seeds, n_points, noise, resolution, growth_parameters
        )
    return {
        pid: make_aaa_scans(
            times,
            geometry=geometry,
            n_points=n_points,
            noise=noise,
            growth_parameters=growth_parameters,
            resolution=resolution,
            growth_scale=scales[pid],
            random_state=seeds[pid],
        )
        for pid, times in schedule.items()
    }


def _check_cohort_memory(
    schedule, scales, seeds, n_points, noise, resolution, growth_parameters
):
    """The memory guard for a whole parametric cohort (each patient's draws replayed).

    The patients' results are kept while the next one is simulated.
    """
    n_points, noise, resolution = _check_options(n_points, noise, resolution)
    params = _growth_parameters(growth_parameters)
    peaks, kept = [], []
    for pid, times in schedule.items():
        times = _check_times(times)
        scale = _check_scalar(scales[pid], "growth_scale")
        effects = _draw_effects(params, check_random_state(seeds[pid]))
        diameters = _diameters(params, effects, times, scale)
        _check_diameters(diameters, times, scale)
        peak, keep = _scans_bytes(n_points, diameters, resolution)
        peaks.append(peak)
        kept.append(keep)
    n_scans = sum(len(t) for t in schedule.values())
    check_memory(
        sum(kept) + max(p - k for p, k in zip(peaks, kept)),
        f"the parametric surfaces and points of {len(schedule)} patients "
        f"({n_scans} scans, n_points={n_points})",
        "simulate fewer patients or scans at once, or lower n_points",
    )


def fast_growth_scales(scan_times=None, radial_mm=3.5, random_state=None):
    """``growth_scale`` per patient so the bulge radius grows ``radial_mm`` over the last gap.

    Replays :func:`make_aaa_cohort`'s draws of the patients' random effects for
    the same ``random_state`` and solves for each patient's scale by bisection;
    pass the result as ``make_aaa_cohort(scan_times, growth_scale=...,
    random_state=random_state)`` for a fast-growth cohort.

    Parameters
    ----------
    scan_times : dict of str to array-like or None, default=None
        Scan times (years) per patient; None means [1]_ Table 4.1
        (``PATIENT_SCAN_TIMES``).
    radial_mm : float, default=3.5
        Growth of the bulge radius between the last two scans.
    random_state : int, RandomState instance or None, default=None

    Returns
    -------
    scales : dict of str to float

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    schedule = PATIENT_SCAN_TIMES if scan_times is None else scan_times
    if not isinstance(schedule, dict) or not schedule:
        raise TypeError("scan_times must be a non-empty dict of patient id to times.")
    radial_mm = _check_scalar(radial_mm, "radial_mm", low=0, low_open=True)
    rng = _check_random_state(random_state)
    params = _growth_parameters(None)
    out = {}
    for pid, times in schedule.items():
        times = _check_times(times)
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
