"""The fit of DGPISRegressor as path functions on arrays (private).

:meth:`DGPISRegressor.fit <sklearn_predmodels.gaussian_process.DGPISRegressor.fit>`
validates its parameters and calls these steps once each, in order; each
returns a small named result:

1. :func:`select_scans` (:class:`Scans`) and :func:`scan_box` (:class:`Box`):
   the scans kept and the padded bounding box and time unit of the scaled GP;
2. :func:`scan_observations` (:class:`Observations`): the GP observations,
   with the signed field's off-surface pseudo-observations (eq. (4.7));
3. :func:`fit_field_hyperparameters` (:class:`Hyperparameters`): kernel (4.6)
   by bounded maximum likelihood on a subsample;
4. :func:`make_grid` (:class:`Grid`) and :func:`joint_observations`
   (:class:`JointObservations`): the grid, and the observations of the joint
   spatio-temporal GP (4.5)-(4.6), which :func:`joint_gp` builds where a step or
   a method needs it;
5. :func:`fit_scan_fields` (:class:`ScanFieldsResult`): each scan's field;
6. :func:`fit_growth` (:class:`GrowthResult`): the fields on the grid at the
   scans, the growth model (4.8)-(4.9) by Kalman smoother + EM (Appendix A), the
   growth rate used by the forecasts and the state they start from;
7. :func:`fit_surface_level`: the surface level (0, or Appendix B's training
   threshold for the unsigned field).

References
----------
.. [1] "Predictive Models for Robotics and Biomedical Applications",
   doctoral dissertation.
"""

import itertools
import os
import warnings
from typing import NamedTuple

import numpy as np
from joblib import Parallel, delayed, effective_n_jobs
from sklearn.exceptions import ConvergenceWarning

from ..filtering._linear_gaussian import em_block, em_diagonal, kalman_smooth_diagonal
from ..utils._memory import check_memory
from ..utils._threadpool import single_threaded_blas
from ._dgpis_field import ScanFields, median_spacing, signed_observations
from ._dgpis_growth import drift_statistics, shrunk_growth_rate
from ._dgpis_local_field import scan_field
from ._spatiotemporal import (
    SpatioTemporalGP,
    fit_hyperparameters,
    log_marginal_likelihood,
    unpack,
)
from ._surface_extraction import candidate_thresholds, multilinear, training_threshold

# spatial extents (data units) whose squares float64 holds with room for sums
MAX_EXTENT = 1e150
# hyperparameters in field units and in unit coordinates (squares representable)
HYPER_RANGE = (1e-150, 1e150)
# the grid chosen from the data has at most about this many sites (40^3)
AUTO_SITES = 64_000
# blocks per batch of the block EM
BLOCK_BATCH = 16


def n_workers(n_jobs, n_tasks):
    """Workers for ``n_tasks`` tasks: joblib's count, at most the CPUs and the tasks."""
    cap = max(1, min(int(n_tasks), os.cpu_count() or 1))
    return max(1, min(effective_n_jobs(n_jobs), cap))


# ---------------------------------------------------------------------- #
# 1. scans and box                                                         #
# ---------------------------------------------------------------------- #


class Scans(NamedTuple):
    """The rows kept for the fit, split into positions, times and values."""

    space: np.ndarray  # (n, d) positions
    time: np.ndarray  # (n,) times
    y: np.ndarray  # (n,) field values (0 on the surface)
    scan_times: np.ndarray  # (n_scans,)
    scan_of_row: np.ndarray  # (n,) scan index of each row


def assign_scans(time, n_bins):
    """Scan time of each row: its distinct time, or the mean of its time-quantile bin.

    With at least as many bins as rows every distinct time has a bin of its own
    (the quantile edges then separate consecutive distinct times), so that case
    is the distinct times, without building the edges.
    """
    if n_bins is None or n_bins >= len(time):
        return np.unique(time, return_inverse=True)
    edges = np.quantile(time, np.linspace(0.0, 1.0, n_bins + 1))
    labels = np.clip(np.searchsorted(edges, time, side="right") - 1, 0, n_bins - 1)
    _, inverse = np.unique(labels, return_inverse=True)
    scan_times = np.array([time[inverse == k].mean() for k in range(inverse.max() + 1)])
    return scan_times, inverse


def select_scans(X, y, n_time_bins, last_k_scans):
    """Rows of ``X`` grouped into scans by their time (the last column)."""
    space, time = X[:, :-1], X[:, -1]
    scan_times, scan_of_row = assign_scans(time, n_time_bins)
    if last_k_scans is not None and len(scan_times) > last_k_scans:
        first = len(scan_times) - last_k_scans
        keep = scan_of_row >= first
        space, time, y = space[keep], time[keep], y[keep]
        scan_of_row = scan_of_row[keep] - first
        scan_times = scan_times[first:]
    return Scans(space, time, y, scan_times, scan_of_row)


class Box(NamedTuple):
    """Padded bounding box (scaled coordinates live in [0, 1]) and time unit."""

    lo: np.ndarray  # (d,) lower corner, data units
    extent: np.ndarray  # (d,) side lengths, data units
    t0: float  # first scan time
    span: float  # time unit: the median gap between scans


def scan_box(space, scan_times, padding, offset):
    """The padded bounding box of ``space`` and the time unit of ``scan_times``."""
    lo, hi = space.min(axis=0), space.max(axis=0)
    extent = np.where(hi - lo > 0, hi - lo, 1.0)
    with np.errstate(over="ignore"):
        padded = extent * (1.0 + 2.0 * padding)
    if not np.all(padded <= MAX_EXTENT):
        raise ValueError(
            f"padding={padding!r} makes the grid's box span "
            f"{float(np.max(padded)):.3g}, beyond {MAX_EXTENT:g} (squared "
            "distances overflow); use a padding of a fraction of the extent "
            "(the default is 0.1)."
        )
    if offset is not None and offset > np.max(padded):
        raise ValueError(
            f"offset={offset!r} exceeds the grid's box (largest side "
            f"{float(np.max(padded)):.3g}): the pseudo-observations would lie "
            "outside it; the offset is a distance in the units of X, a few "
            "point spacings."
        )
    gaps = np.diff(scan_times)
    span = float(np.median(gaps)) if len(gaps) else 1.0
    return Box(lo - padding * extent, padded, scan_times[0], span if span > 0 else 1.0)


# ---------------------------------------------------------------------- #
# 2. observations                                                          #
# ---------------------------------------------------------------------- #


class Observations(NamedTuple):
    """The GP observations (scaled) and each scan's surface points (data units)."""

    x: np.ndarray  # (p, d) positions in unit coordinates
    tau: np.ndarray  # (p,) times in units of the median gap
    y: np.ndarray  # (p,) values
    scan: np.ndarray  # (p,) scan index
    points: list  # per scan: its on-surface points (the subsample conditioned on)
    normals: list  # per scan: the outward normals at ``points`` (None: unsigned)
    offset: object  # distance of the pseudo-observations (None: unsigned)
    n_points: int  # median number of rows per scan


class ScanSurfaces(NamedTuple):
    """What the surface extraction reads of each training scan (data units)."""

    points: list  # per scan: its on-surface points
    normals: list  # per scan: their outward normals (None: unsigned field)
    n_points: int  # median number of rows per scan


def _offset(scans, box, offset):
    """``offset``, or twice the median nearest-neighbour spacing of the scans."""
    if offset is not None:
        return float(offset)
    n_scans = len(scans.scan_times)
    on = scans.y == 0
    spacings = [
        median_spacing(scans.space[(scans.scan_of_row == k) & on])
        for k in range(n_scans)
    ]
    positive = [o for o in spacings if o > 0]
    base = float(np.median(positive)) if positive else 0.0
    return 2.0 * base if base > 0 else 0.05 * float(np.max(box.extent))


def scan_observations(scans, box, *, signed, offset, max_points, rng):
    """Scaled positions, times, values and scan of the GP observations.

    ``signed``: per scan, at most ``max_points`` on-surface rows (value 0)
    with their two pseudo-observations ``+-offset`` along the outward normals
    (eq. (4.7) of [1]_), plus the rows with given non-zero values.
    Otherwise every row as given.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    space, y, scan_of_row = scans.space, scans.y, scans.scan_of_row
    n_scans = int(scan_of_row.max()) + 1
    n_points = int(np.median(np.bincount(scan_of_row, minlength=n_scans)))
    if not signed:
        points = []
        for k in range(n_scans):
            on = (scan_of_row == k) & (y == 0)
            points.append(space[on] if on.any() else space[scan_of_row == k])
        u = (space - box.lo) / box.extent
        tau = (scans.time - box.t0) / box.span
        return Observations(
            u, tau, y, scan_of_row, points, [None] * n_scans, None, n_points
        )
    eps = _offset(scans, box, offset)
    xs, ts, ys, ks, points, normals = [], [], [], [], [], []
    for k in range(n_scans):
        rows = scan_of_row == k
        on = np.flatnonzero(rows & (y == 0))
        off = np.flatnonzero(rows & (y != 0))
        sub = on
        if len(on) > max_points:
            sub = np.sort(rng.choice(on, max_points, replace=False))
        points.append(space[sub] if len(sub) else space[rows])
        # normals from every on-surface point of the scan, then the subsample
        pts, vals, src, nrm = signed_observations(space[on], eps)
        normals.append(None if nrm is None else nrm[np.searchsorted(on, sub)])
        if len(sub) < len(on):
            keep = np.zeros(len(on), dtype=bool)
            keep[np.searchsorted(on, sub)] = True
            pts, vals = pts[keep[src]], vals[keep[src]]
        pts = np.vstack([pts, space[off]])
        vals = np.concatenate([vals, y[off]])
        xs.append((pts - box.lo) / box.extent)
        ts.append(np.full(len(vals), (scans.scan_times[k] - box.t0) / box.span))
        ys.append(vals)
        ks.append(np.full(len(vals), k))
    return Observations(
        np.vstack(xs),
        np.concatenate(ts),
        np.concatenate(ys),
        np.concatenate(ks),
        points,
        normals,
        eps,
        n_points,
    )


# ---------------------------------------------------------------------- #
# 3. hyperparameters                                                       #
# ---------------------------------------------------------------------- #


class Hyperparameters(NamedTuple):
    """Fitted log hyperparameters, their likelihood and their data-unit values."""

    theta: np.ndarray  # log (sigma_f, sigma_t, sigma_1..sigma_d, sigma_eps), scaled
    log_marginal_likelihood: float  # of the likelihood subsample
    values: np.ndarray  # (sigma_f, sigma_t, sigma_1..sigma_d, sigma_eps), data units


def warn_at_bounds(theta, log_bounds, n_dims):
    """ConvergenceWarning naming each hyperparameter that ends at a bound."""
    names = (
        ["signal_std", "time_scale"]
        + [f"length_scales[{r}]" for r in range(n_dims)]
        + ["noise_std"]
    )
    bound_names = (
        ["signal_std_bounds", "time_scale_bounds"]
        + ["length_scale_bounds"] * n_dims
        + ["noise_std_bounds"]
    )
    for name, bname, value, (lo, hi) in zip(names, bound_names, theta, log_bounds):
        for side, edge in (("lower", lo), ("upper", hi)):
            if abs(value - edge) < 1e-2 and hi > lo:
                warnings.warn(
                    f"The optimal value of {name} is close to its {side} bound "
                    f"(log value {value:.3g}); the likelihood optimum lies beyond "
                    f"it. Widen {bname}.",
                    ConvergenceWarning,
                    stacklevel=5,
                )


def _is_numeric(value):
    """True for a real number or an array-like of real numbers (bools excluded)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return False
    return arr.dtype.kind in "iuf"


def _robust_std(values):
    """Standard deviation that neither overflows nor underflows (0 for constants)."""
    values = np.asarray(values, dtype=float)
    peak = float(np.max(np.abs(values), initial=0.0))
    if peak == 0.0:
        return 0.0
    return peak * float(np.std(values / peak))


def _check_initial(init, n_dims):
    """ValueError naming a bad key or value of the ``hyperparameters`` dict."""
    unknown = set(init) - {"signal_std", "time_scale", "length_scales", "noise_std"}
    if unknown:
        raise ValueError(f"unknown keys in hyperparameters: {sorted(unknown)}.")
    for key, value in init.items():
        arr = np.asarray(value, dtype=float) if _is_numeric(value) else None
        if arr is None or not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            raise ValueError(
                f"hyperparameters[{key!r}] must be positive and finite; got {value!r}."
            )
        if key == "length_scales":
            if arr.ndim > 1 or arr.size not in (1, n_dims):
                raise ValueError(
                    "hyperparameters['length_scales'] must be a float or hold "
                    f"one value per spatial axis ({n_dims}); got {value!r}."
                )
        elif arr.ndim != 0:
            raise ValueError(
                f"hyperparameters[{key!r}] must be a float; got {value!r}."
            )


def initial_theta(box, log_bounds, hyperparameters, prior_mean, optimize, y=None):
    """Starting log hyperparameters (clipped to the bounds when ``optimize``).

    With ``y`` (the likelihood subsample) the defaults are scaled to the
    data: ``sigma_f`` the standard deviation of ``y`` about the prior mean,
    ``sigma_eps`` a tenth of it, ``sigma_t`` ten median scan gaps and the
    length scales a tenth of the padded extent. Without ``y`` (or when
    ``y`` is constant, as the unsigned field's zero-value observations
    are): ``sigma_f = 1``, ``sigma_eps = 0.05`` and the middle of the
    bounds. Keys of ``hyperparameters`` (data units) override them.
    """
    n_dims = len(box.extent)
    init = dict(hyperparameters or {})
    _check_initial(init, n_dims)
    mid = log_bounds.mean(axis=1)
    theta = np.array([np.log(1.0), mid[1]] + list(mid[2 : 2 + n_dims]) + [np.log(0.05)])
    spread = 0.0 if y is None else _robust_std(np.asarray(y) - prior_mean)
    if spread > 0:
        theta = np.array(
            [np.log(spread), np.log(10.0)]
            + [np.log(0.1)] * n_dims
            + [np.log(0.1 * spread)]
        )
    if "signal_std" in init:
        theta[0] = np.log(init["signal_std"])
    if "time_scale" in init:
        theta[1] = np.log(init["time_scale"] / box.span)
    if "length_scales" in init:
        ls = np.broadcast_to(np.asarray(init["length_scales"], float), (n_dims,))
        theta[2 : 2 + n_dims] = np.log(ls / box.extent)
    if "noise_std" in init:
        theta[-1] = np.log(init["noise_std"])
    lo, hi = np.log(HYPER_RANGE)
    given = {"signal_std": [0], "time_scale": [1], "noise_std": [len(theta) - 1]}
    given["length_scales"] = list(range(2, 2 + n_dims))
    for key in init:
        if not np.all((theta[given[key]] >= lo) & (theta[given[key]] <= hi)):
            raise ValueError(
                f"hyperparameters[{key!r}] = {init[key]!r} is out of range: "
                "its square (for time_scale and length_scales, relative to the "
                "scan gaps and the padded extent) must be representable, within "
                f"[{HYPER_RANGE[0]:g}, {HYPER_RANGE[1]:g}]."
            )
    if not np.all(np.isfinite(theta)):
        raise ValueError("hyperparameters must be positive and finite.")
    if optimize:
        theta = np.clip(theta, log_bounds[:, 0], log_bounds[:, 1])
    return theta


def fit_field_hyperparameters(
    obs,
    box,
    log_bounds,
    *,
    prior_mean,
    hyperparameters,
    optimizer,
    n_restarts_optimizer,
    subsample,
    rng,
):
    """Kernel (4.6) hyperparameters by bounded maximum likelihood on a subsample.

    L-BFGS-B from a start scaled to the observations and, unless
    ``hyperparameters`` gives a start, one in the middle of the bounds: the
    likelihood has a plateau where the scans decorrelate (``sigma_t`` below
    the gaps) and an all-noise optimum (tiny length scales); the data-scaled
    start avoids both, the second guards it (the higher optimum is kept).
    ``optimizer=None`` keeps the start.
    """
    n_dims = len(box.extent)
    n_sub = len(obs.y) if subsample is None else min(len(obs.y), subsample)
    check_memory(
        8.0 * 10.0 * n_sub * n_sub,
        f"the likelihood of subsample={n_sub} observations",
        "lower subsample",
    )
    sub = rng.choice(len(obs.y), n_sub, replace=False)
    x, tau, y = obs.x[sub], obs.tau[sub], obs.y[sub]
    optimize = optimizer is not None
    theta = initial_theta(box, log_bounds, hyperparameters, prior_mean, optimize, y)
    if optimize:
        extra = []
        if not hyperparameters:
            extra.append(
                initial_theta(box, log_bounds, hyperparameters, prior_mean, True)
            )
        theta, _ = fit_hyperparameters(
            x,
            tau,
            y,
            prior_mean,
            theta,
            log_bounds,
            n_restarts_optimizer,
            rng,
            extra_starts=extra,
        )
        warn_at_bounds(theta, log_bounds, n_dims)
    lml = float(log_marginal_likelihood(theta, x, tau, y, prior_mean))
    sf, st, ls, sn = unpack(theta, n_dims)
    # the dissertation's order (sigma_f, sigma_t, sigma_1..sigma_d, sigma_eps)
    values = np.r_[float(sf), float(st * box.span), ls * box.extent, float(sn)]
    return Hyperparameters(theta, lml, values)


# ---------------------------------------------------------------------- #
# 4. grid and the joint spatio-temporal GP                                 #
# ---------------------------------------------------------------------- #


class Grid(NamedTuple):
    """The regular grid of the growth model."""

    shape: tuple  # sites per spatial axis
    axes_unit: list  # per axis: site coordinates in [0, 1]
    axes: tuple  # per axis: site coordinates in data units


def make_grid(box, length_scales, grid_shape=None):
    """``grid_shape``, or a spacing of half the shortest length scale.

    ``length_scales`` are in unit coordinates; the chosen grid has at most
    about ``AUTO_SITES`` sites and at least 4 per axis.
    """
    n_dims = len(box.extent)
    if grid_shape is not None:
        shape = tuple(grid_shape)
    else:
        h = 0.5 * float(np.min(length_scales * box.extent))
        h = max(h, float(np.prod(box.extent) / AUTO_SITES) ** (1.0 / n_dims))
        shape = tuple(int(max(4, np.ceil(e / h) + 1)) for e in box.extent)
    axes_unit = [np.linspace(0.0, 1.0, n) for n in shape]
    axes = tuple(box.lo[r] + axes_unit[r] * box.extent[r] for r in range(n_dims))
    return Grid(shape, axes_unit, axes)


def grid_sites(axes):
    """Flat list of the sites of the tensor grid of ``axes``, shape (n_sites, d)."""
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([g.ravel() for g in mesh])


class JointObservations(NamedTuple):
    """Observations of the joint spatio-temporal GP (scaled)."""

    x: np.ndarray
    tau: np.ndarray
    y: np.ndarray


def joint_observations(obs, n_points, rng):
    """A random subsample of ``n_points`` observations for the joint GP.

    Choice without replacement permutes all rows whatever the size: the cap
    leaves every later draw of ``rng`` unchanged.
    """
    post = rng.choice(len(obs.y), n_points, replace=False)
    return JointObservations(obs.x[post], obs.tau[post], obs.y[post])


def joint_gp(joint, theta, prior_mean):
    """The joint spatio-temporal GP (4.5)-(4.6) given ``joint`` observations."""
    return SpatioTemporalGP(joint.x, joint.tau, joint.y, theta, prior_mean)


# ---------------------------------------------------------------------- #
# 5. scan fields                                                           #
# ---------------------------------------------------------------------- #


class ScanFieldsResult(NamedTuple):
    """Each scan's field: what the grid moments and the block EM read."""

    source: object  # ScanFields (signed) or the joint SpatioTemporalGP
    scan_gps: object  # list of per-scan fields (signed), else None


def fit_scan_fields(obs, theta, n_scans, *, signed, joint, prior_mean, n_jobs):
    """Signed: one GP field per scan, given that scan's observations alone
    (threads share the observations, and the Cholesky factorisations release
    the GIL). Unsigned: the joint spatio-temporal GP."""
    if not signed:
        return ScanFieldsResult(joint_gp(joint, theta, prior_mean), None)
    sf, _, ls, sn = unpack(theta, obs.x.shape[1])
    fields = ScanFields(
        Parallel(n_jobs=n_workers(n_jobs, n_scans), prefer="threads")(
            delayed(scan_field)(
                obs.x[obs.scan == k], obs.y[obs.scan == k], sf, ls, sn, 0.0
            )
            for k in range(n_scans)
        )
    )
    return ScanFieldsResult(fields, fields.fields)


def scan_moments(fields, grid, taus, *, signed, chunk_size):
    """Field means and variances on the grid at every scan, shape (T, n_sites)."""
    if not signed:
        return fields.source.grid_moments(grid.axes_unit, taus, chunk_size)
    means = np.array([f.grid_mean(grid.axes_unit) for f in fields.scan_gps])
    # the variance varies on the length scales: computed on a grid twice
    # as coarse per axis (where that has >= 4 sites) and interpolated
    coarse = [
        np.linspace(0.0, 1.0, (n + 1) // 2) if n >= 8 else ax
        for n, ax in zip(grid.shape, grid.axes_unit)
    ]
    sites_c = grid_sites(coarse)
    shape_c = tuple(len(a) for a in coarse)
    sites = grid_sites(grid.axes_unit)
    variances = np.array(
        [
            multilinear(f.local_variance(sites_c).reshape(shape_c), sites)
            for f in fields.scan_gps
        ]
    )
    return means, variances


# ---------------------------------------------------------------------- #
# 6. growth model                                                          #
# ---------------------------------------------------------------------- #


class EMResult(NamedTuple):
    """Scan fields on the grid and the growth model's EM fit (Appendix A)."""

    scan_means: np.ndarray  # (T, n_sites) y(t)
    scan_variances: np.ndarray  # (T, n_sites) diagonal of Sigma_v(t)
    growth_rate: np.ndarray  # (n_sites,) the EM estimate of A
    process_var: np.ndarray  # (n_sites,) diagonal of Sigma_w
    smoothed_means: np.ndarray  # (T, n_sites)
    smoothed_vars: np.ndarray  # (T, n_sites)
    pairwise: np.ndarray  # (T, n_sites) lag-one covariances
    log_likelihood: list  # before each EM step and after the last
    n_iter: int
    blocks: object  # BlockCovariances (covariance="block") or None


class BlockCovariances(NamedTuple):
    """Per block: its flat site indices and its (last smoothed, process) covariances."""

    index: list
    cov: list


def em_diag(
    means, variances, scan_times, *, prior_mean, prior_var, initial_var, options
):
    """The vectorised EM over independent sites.

    One scan: a single smoother pass with no growth and the GP prior variance
    ``prior_var`` as both the process and the initial variance.
    """
    n_sites = means.shape[1]
    if len(scan_times) >= 2:
        res = em_diagonal(
            means,
            variances,
            scan_times,
            initial_mean=prior_mean,
            initial_var=initial_var,
            **options,
        )
        s = res.smoother
        return EMResult(
            means,
            variances,
            res.growth_rate,
            res.process_var,
            s.smoothed_means,
            s.smoothed_vars,
            s.pairwise_covs,
            res.log_likelihood,
            res.n_iter,
            None,
        )
    qvar = np.full(n_sites, prior_var)
    s = kalman_smooth_diagonal(
        means, variances, scan_times, 0.0, qvar, prior_mean, prior_var
    )
    return EMResult(
        means,
        variances,
        np.zeros(n_sites),
        qvar,
        s.smoothed_means,
        s.smoothed_vars,
        s.pairwise_covs,
        [float(s.log_likelihood.sum())],
        0,
        None,
    )


def block_indices(shape, size):
    """Flat site indices of the contiguous sub-grid blocks (sizes may differ at edges)."""
    ranges = [
        [np.arange(s, min(s + b, n)) for s in range(0, n, b)]
        for n, b in zip(shape, size)
    ]
    out = []
    for parts in itertools.product(*ranges):
        mesh = np.meshgrid(*parts, indexing="ij")
        out.append(np.ravel_multi_index([g.ravel() for g in mesh], shape))
    return out


def block_batches(shape, size):
    """The blocks grouped by size into batches of at most ``BLOCK_BATCH``."""
    by_size = {}
    for b in block_indices(shape, size):
        by_size.setdefault(len(b), []).append(b)
    batches = []
    for group in by_size.values():
        for start in range(0, len(group), BLOCK_BATCH):
            batches.append(group[start : start + BLOCK_BATCH])
    return batches


class BlockBatchResult(NamedTuple):
    """GP moments and block EM of a batch of equal-size blocks (first axis: block)."""

    gp_means: np.ndarray  # (b, T, m)
    gp_vars: np.ndarray  # (b, T, m)
    growth: np.ndarray  # (b, m)
    process_cov: np.ndarray  # (b, m, m)
    smoothed_means: np.ndarray  # (b, T, m)
    smoothed_vars: np.ndarray  # (b, T, m)
    pairwise: np.ndarray  # (b, T, m)
    last_cov: np.ndarray  # (b, m, m)
    history: list  # summed log-likelihood before each EM step and after the last


def _fit_block_batch(gp, axes, blocks, taus, times, prior_mean, factor, options):
    """GP moments (4.5) and block EM (Appendix A) for a batch of equal-size blocks."""
    means, covs, priors = [], [], []
    for idx in blocks:
        m, c, p = gp.block_moments(axes, idx, taus)
        means.append(m)
        covs.append(c)
        priors.append(p)
    means, covs, priors = np.array(means), np.array(covs), np.array(priors)
    m = means.shape[-1]
    if len(times) < 2:
        sm = means
        a = np.zeros((len(blocks), m))
        q = priors.copy()
        sc = np.diagonal(covs, axis1=-2, axis2=-1)
        pair = np.zeros_like(sc)
        last_cov = covs[:, -1]
        history = [0.0]
    else:
        # the block smoother runs on one BLAS thread; the shared, counted limit
        # restores the process's limits when the last concurrent fit leaves
        with single_threaded_blas():
            res = em_block(
                means,
                covs,
                times,
                initial_mean=np.full((len(blocks), m), prior_mean),
                initial_cov=factor * priors,
                **options,
            )
        s = res.smoother
        a, q, sm = res.growth_rate, res.process_cov, s.smoothed_means
        sc = np.diagonal(s.smoothed_covs, axis1=-2, axis2=-1)
        pair = np.diagonal(s.pairwise_covs, axis1=-2, axis2=-1)
        last_cov = s.smoothed_covs[:, -1]
        history = res.log_likelihood
    return BlockBatchResult(
        gp_means=means,
        gp_vars=np.diagonal(covs, axis1=-2, axis2=-1),
        growth=a,
        process_cov=q,
        smoothed_means=sm,
        smoothed_vars=sc,
        pairwise=pair,
        last_cov=last_cov,
        history=history,
    )


def em_blocks(
    fields, grid, batches, taus, scan_times, *, prior_mean, factor, options, n_jobs
):
    """GP moments and block EM per batch of blocks (processes), gathered per site."""
    results = Parallel(n_jobs=n_workers(n_jobs, len(batches)))(
        delayed(_fit_block_batch)(
            fields.source,
            grid.axes_unit,
            batch,
            taus,
            scan_times,
            prior_mean,
            factor,
            options,
        )
        for batch in batches
    )
    n_scans, n_sites = len(scan_times), int(np.prod(grid.shape))
    gp_means, gp_vars = np.empty((n_scans, n_sites)), np.empty((n_scans, n_sites))
    sm, sv, pair = (np.empty((n_scans, n_sites)) for _ in range(3))
    growth, qvar = np.empty(n_sites), np.empty(n_sites)
    block_index, block_cov = [], []
    n_hist = max(len(r.history) for r in results)
    history = np.zeros(n_hist)
    for batch, r in zip(batches, results):
        h = np.asarray(r.history, dtype=float)
        history += np.concatenate([h, np.full(n_hist - len(h), h[-1])])
        for k, idx in enumerate(batch):
            gp_means[:, idx], gp_vars[:, idx] = r.gp_means[k], r.gp_vars[k]
            sm[:, idx], sv[:, idx] = r.smoothed_means[k], r.smoothed_vars[k]
            pair[:, idx] = r.pairwise[k]
            growth[idx] = r.growth[k]
            qvar[idx] = np.diag(r.process_cov[k])
            block_index.append(idx)
            block_cov.append((r.last_cov[k], r.process_cov[k]))
    return EMResult(
        gp_means,
        gp_vars,
        growth,
        qvar,
        sm,
        sv,
        pair,
        history,
        n_hist - 1,
        BlockCovariances(block_index, block_cov),
    )


class ForecastState(NamedTuple):
    """The states (4.10) interpolates between and extrapolates from."""

    means: np.ndarray  # (T, n_sites)
    variances: np.ndarray  # (T, n_sites)
    pairwise: np.ndarray  # (T, n_sites) lag-one covariances


class GrowthResult(NamedTuple):
    """The growth model as the forecasts use it."""

    em: EMResult
    growth_rate: np.ndarray  # (n_sites,) A used by the forecasts
    growth_rate_var: np.ndarray  # (n_sites,) its posterior variance
    state: ForecastState


def forecast_growth(
    em, scan_times, grid_shape, *, growth, covariance, prior_mean, initial_var
):
    """``A`` for the forecasts: EM's, shrunk by its posterior, or 0, and the
    smoothed states under it (re-smoothed with the diagonal covariance)."""
    state = ForecastState(em.smoothed_means, em.smoothed_vars, em.pairwise)
    zero = np.zeros_like(em.growth_rate)
    if growth == "em" or len(scan_times) < 2:
        return em.growth_rate, zero, state
    if growth == "shrunk":
        a, b = drift_statistics(
            em.scan_means, em.scan_variances, scan_times, em.process_var
        )
        rate, rate_var, _ = shrunk_growth_rate(a, b, grid_shape)
    else:  # "none"
        rate, rate_var = zero, zero
    if covariance == "diag":
        s = kalman_smooth_diagonal(
            em.scan_means,
            em.scan_variances,
            scan_times,
            rate,
            em.process_var,
            prior_mean,
            initial_var,
        )
        state = ForecastState(s.smoothed_means, s.smoothed_vars, s.pairwise_covs)
    return rate, rate_var, state


def fit_growth(
    fields,
    grid,
    scan_times,
    taus,
    *,
    signed,
    settings,
    signal_std,
    prior_mean,
    report,
):
    """Scan fields on the grid, the growth model by EM and the forecasts' ``A``.

    ``settings`` is a :class:`GrowthSettings`.
    """
    options = dict(n_iter=settings.max_iter, tol=settings.tol)
    if settings.covariance == "diag":
        means, variances = scan_moments(
            fields, grid, taus, signed=signed, chunk_size=settings.chunk_size
        )
        report("fields on the grid done; EM ...")
        em = em_diag(
            means,
            variances,
            scan_times,
            prior_mean=prior_mean,
            prior_var=signal_std**2,
            initial_var=settings.initial_var_factor * signal_std**2,
            options={**options, "verbose": max(settings.verbose - 1, 0)},
        )
    else:
        batches = block_batches(grid.shape, settings.block_size)
        report(f"{sum(len(b) for b in batches)} blocks in {len(batches)} batches")
        em = em_blocks(
            fields,
            grid,
            batches,
            taus,
            scan_times,
            prior_mean=prior_mean,
            factor=settings.initial_var_factor,
            options=options,
            n_jobs=settings.n_jobs,
        )
    report(f"EM: {int(em.n_iter)} iterations")
    rate, rate_var, state = forecast_growth(
        em,
        scan_times,
        grid.shape,
        growth=settings.growth,
        covariance=settings.covariance,
        prior_mean=prior_mean,
        initial_var=settings.initial_var_factor * signal_std**2,
    )
    if settings.forecast_origin == "scan":
        # each scan's own field is the state: (4.10) starts from the last
        # scan's reconstruction, not from the smoothed state
        state = ForecastState(
            em.scan_means, em.scan_variances, np.zeros_like(em.scan_variances)
        )
    return GrowthResult(em, rate, rate_var, state)


class GrowthSettings(NamedTuple):
    """The estimator's parameters that :func:`fit_growth` reads."""

    covariance: str
    block_size: tuple
    growth: str
    forecast_origin: str
    max_iter: int
    tol: float
    initial_var_factor: float
    chunk_size: int
    n_jobs: object
    verbose: int


# ---------------------------------------------------------------------- #
# 7. surface level                                                         #
# ---------------------------------------------------------------------- #


def fit_surface_level(
    scans, field_last, grid, *, signed, prior_mean, n_thresholds, rng
):
    """0 for the signed field; else Appendix B's training threshold at the last scan.

    The training threshold minimises the Hausdorff distance of the boundary
    of ``{f <= lambda}`` to the last scan's on-surface points (all of its
    points when none has value 0); ``rng`` draws the subsample of those
    points that the distance uses when there are more than 2,000.
    """
    if signed:
        return 0.0
    last = scans.scan_of_row == len(scans.scan_times) - 1
    on_surface = last & (scans.y == 0)
    pts = scans.space[on_surface] if np.any(on_surface) else scans.space[last]
    cands = candidate_thresholds(field_last, prior_mean, n_thresholds)
    threshold, _ = training_threshold(
        field_last,
        grid_sites(grid.axes),
        grid.shape,
        pts,
        cands,
        rng=rng,
    )
    return threshold
