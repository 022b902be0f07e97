"""Surface extraction from an implicit-surface field on a grid (dissertation section 4.3, Appendix B).

Private helpers of :class:`~sklearn_predmodels.gaussian_process.DGPISRegressor`:
threshold search by Hausdorff distance, test threshold by Jaccard matching of the
binary site patterns, and per-slice 2-cluster k-means + convex hull to drop the
inner points.
"""

import itertools

import numpy as np
from scipy.ndimage import label
from scipy.spatial import ConvexHull, QhullError, cKDTree
from sklearn.cluster import KMeans


def _distinct_patterns(field, thresholds):
    """Index of the first threshold of each distinct pattern, and each one's group.

    ``field <= lambda`` depends on ``lambda`` only through how many field values
    it reaches, so thresholds with the same count select the same sites: there
    are at most ``field.size + 1`` distinct patterns however many thresholds.
    """
    counts = np.searchsorted(np.sort(np.ravel(field)), thresholds, side="right")
    _, first, inverse = np.unique(counts, return_index=True, return_inverse=True)
    return first, inverse.ravel()


def candidate_thresholds(field, prior_mean, n_thresholds):
    """Thresholds from the field's minimum up to the prior mean (the dissertation raises 0 -> 1)."""
    lo = float(np.min(field))
    hi = max(float(prior_mean), lo + 1e-9)
    return np.linspace(lo, hi, n_thresholds + 1)[1:]


def boundary_mask(selected, shape):
    """Boundary sites of the largest connected part of ``{f <= lambda}``.

    The set is a solid (the field dips below the threshold inside the object,
    [1]_ Fig. 4.2); the object is one piece, so smaller disconnected pieces
    (spurious surfaces far from the data) are dropped, and the sites with a
    face neighbour outside the solid (or on the grid edge) are its surface.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    sel = np.asarray(selected, dtype=bool).reshape(shape)
    if sel.ndim <= 3:
        labels, n = label(sel)
        if n > 1:
            sizes = np.bincount(labels.ravel())[1:]
            sel = labels == (1 + int(np.argmax(sizes)))
    # interior = every face neighbour selected (outside the grid counts as not)
    padded = np.pad(sel, 1, constant_values=False)
    interior = sel.copy()
    for axis in range(sel.ndim):
        core = [slice(1, -1)] * sel.ndim
        for step in (slice(0, -2), slice(2, None)):
            core[axis] = step
            interior &= padded[tuple(core)]
    return (sel & ~interior).ravel()


def _hausdorff_to_tree(sel, tree_obs, obs):
    if len(sel) == 0:
        return np.inf
    d1 = tree_obs.query(sel, k=1)[0].max()
    d2 = cKDTree(sel).query(obs, k=1)[0].max()
    return max(d1, d2)


def training_threshold(
    field, sites, shape, points, thresholds, max_points=2000, rng=None
):
    """Threshold whose reconstructed surface is closest to ``points`` (Hausdorff).

    For each candidate the surface is the boundary of ``{f <= lambda}``
    (:func:`boundary_mask`). Returns the threshold and the Hausdorff distance
    for each candidate (Appendix B, "Threshold determination").
    """
    rng = np.random.default_rng(0) if rng is None else rng
    if len(points) > max_points:
        points = points[rng.choice(len(points), max_points, replace=False)]
    tree = cKDTree(points)
    # one evaluation per distinct site pattern (equal patterns, equal distances)
    first, inverse = _distinct_patterns(field, thresholds)
    distinct = np.array(
        [
            _hausdorff_to_tree(sites[boundary_mask(field <= lam, shape)], tree, points)
            for lam in np.asarray(thresholds)[first]
        ]
    )
    dists = distinct[inverse]
    if not np.any(np.isfinite(dists)):
        raise ValueError("no threshold selects any grid site; the field is degenerate.")
    return float(thresholds[int(np.argmin(dists))]), dists


def jaccard_index(a, b):
    """``|A & B| / |A | B|`` of two boolean site patterns (1.0 when both are empty)."""
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def matching_threshold(field_ref, threshold_ref, field_new, thresholds):
    """Threshold on ``field_new`` whose site pattern best matches the reference one.

    Appendix B of [1]_ ("Binary encoding and matching") writes "lowest Jaccard
    index"; the Jaccard index is a similarity, so the most similar pattern is the
    one with the *highest* index, which is what is chosen here.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    ref = field_ref <= threshold_ref
    first, inverse = _distinct_patterns(field_new, thresholds)
    distinct = np.array(
        [jaccard_index(ref, field_new <= lam) for lam in np.asarray(thresholds)[first]]
    )
    scores = distinct[inverse]
    return float(thresholds[int(np.argmax(scores))]), scores


def postprocess_slices(points, slice_axis, spacing, random_state=0):
    """Keep the convex-hull points of each slice's one or two clusters (Appendix B).

    Each slice perpendicular to ``slice_axis`` is split into two clusters by
    k-means; when the two clusters touch (closest points within 1.5 grid
    spacings) the slice holds one vessel and is treated as one cluster, so the
    hull of a single lumen is not cut in half. The vertices of each cluster's
    convex hull (in the slice plane), and the points within 0.75 grid spacing of
    its boundary, are kept, which drops the inner points.
    """
    points = np.asarray(points, dtype=float)
    if points.shape[1] != 3 or len(points) == 0:
        return points
    in_plane = [r for r in range(3) if r != slice_axis]
    gap = 1.5 * float(np.max(np.asarray(spacing)[in_plane]))
    keys = np.round(points[:, slice_axis] / spacing[slice_axis]).astype(np.int64)
    kept = []
    for key in np.unique(keys):
        sl = points[keys == key]
        xy = sl[:, in_plane]
        groups = [np.arange(len(sl))]
        if len(sl) >= 8:
            labels = KMeans(2, n_init=3, random_state=random_state).fit_predict(xy)
            a, b = xy[labels == 0], xy[labels == 1]
            if len(a) and len(b) and cKDTree(a).query(b, k=1)[0].min() > gap:
                groups = [np.flatnonzero(labels == 0), np.flatnonzero(labels == 1)]
        for g in groups:
            if len(g) < 4:
                kept.append(sl[g])
                continue
            try:
                hull = ConvexHull(xy[g])
            except QhullError:  # collinear slice
                kept.append(sl[g])
                continue
            # signed distance to the hull boundary (<= 0 inside)
            depth = (xy[g] @ hull.equations[:, :-1].T + hull.equations[:, -1]).max(1)
            kept.append(sl[g[depth >= -0.75 * gap / 1.5]])
    return np.vstack(kept) if kept else points[:0]


# --------------------------------------------------------------------------- #
# Sub-voxel extraction of the zero level set (signed field)                    #
# --------------------------------------------------------------------------- #


def multilinear(values, u, return_grad=False):
    """Multilinear interpolation of grid ``values`` at unit coordinates ``u``.

    ``values`` has the grid's shape; the grid spans ``[0, 1]`` on every axis
    with equally spaced sites; points outside are clamped to the box. The
    gradient (in unit coordinates) is the exact one of the interpolant.
    """
    shape = np.array(values.shape)
    g = np.clip(u, 0.0, 1.0) * (shape - 1)
    i0 = np.minimum(np.floor(g).astype(np.int64), shape - 2)
    w = g - i0
    d = len(shape)
    out = np.zeros(len(u))
    grad = np.zeros(u.shape) if return_grad else None
    flat = values.ravel()
    for corner in itertools.product((0, 1), repeat=d):
        c = np.array(corner)
        factors = np.where(c == 1, w, 1.0 - w)
        v = flat[np.ravel_multi_index((i0 + c).T, values.shape)]
        out += np.prod(factors, axis=1) * v
        if return_grad:
            for r in range(d):
                others = np.prod(np.delete(factors, r, axis=1), axis=1)
                sign = 1.0 if c[r] == 1 else -1.0
                grad[:, r] += sign * others * v * (shape[r] - 1)
    return (out, grad) if return_grad else out


def crossing_cells(grid_field):
    """Lower-corner indices (n, d) of the grid cells where the field changes sign."""
    f = np.asarray(grid_field)
    lo = hi = None
    for corner in itertools.product((0, 1), repeat=f.ndim):
        sl = tuple(slice(c, f.shape[r] - 1 + c) for r, c in enumerate(corner))
        v = f[sl]
        lo = v if lo is None else np.minimum(lo, v)
        hi = v if hi is None else np.maximum(hi, v)
    return np.argwhere((lo <= 0.0) & (hi >= 0.0))


def project_to_level_set(value_fn, u, n_newton=5, max_step=None):
    """Newton steps ``u <- u - f grad f / |grad f|^2`` onto ``{f = 0}``.

    Returns the projected points, the field there and its gradient.
    """
    u = np.array(u, dtype=float)
    for _ in range(n_newton):
        f, g = value_fn(u)
        g2 = np.maximum(np.sum(g**2, axis=1), 1e-300)
        step = (f / g2)[:, None] * g
        if max_step is not None:
            norm = np.linalg.norm(step, axis=1)
            step *= np.minimum(1.0, max_step / np.maximum(norm, 1e-300))[:, None]
        u -= step
    f, g = value_fn(u)
    return u, f, g


def uniform_subsample(points, n_points, rng):
    """Indices of ``n_points`` points spread evenly over the sampled surface.

    Hashes the points into cubes of side ``h`` and keeps one random point per
    occupied cube, with ``h`` the largest side (by bisection) that keeps at
    least ``n_points`` cubes; then drops random ones down to ``n_points``.
    """
    n = len(points)
    if n <= n_points:
        return np.arange(n)
    order = rng.permutation(n)
    pts = points[order]
    span = float(np.max(np.ptp(pts, axis=0)))
    lo_h, hi_h = 0.0, span
    keep = np.arange(n)

    def one_per_cube(h):
        keys = np.floor((pts - pts.min(axis=0)) / h).astype(np.int64)
        _, first = np.unique(keys, axis=0, return_index=True)
        return first

    for _ in range(20):
        h = 0.5 * (lo_h + hi_h)
        if h <= 0:
            break
        first = one_per_cube(h)
        if len(first) >= n_points:
            lo_h, keep = h, first
        else:
            hi_h = h
    keep = keep[rng.permutation(len(keep))[:n_points]]
    return np.sort(order[keep])


def extract_level_set(
    grid_field, value_fn, n_points, *, scale, valid=None, min_slope=0.1, rng=None
):
    """Points on the zero level set of a field, sub-voxel and evenly spread.

    Parameters
    ----------
    grid_field : ndarray of shape grid_shape
        The field on the grid (cells with a sign change seed the search).
    value_fn : callable
        ``value_fn(u) -> (f, grad)`` at unit coordinates ``u`` (n, d).
    n_points : int
        Number of points to return (fewer when the surface is small).
    scale : ndarray of shape (d,)
        Data units per unit coordinate (the padded extent).
    valid : callable or None
        ``valid(points, grad) -> bool mask`` (data units, points relative to
        the grid origin); None keeps every point.
    min_slope : float, default=0.1
        Drop points whose gradient norm (data units) is below this fraction
        of the median one (flat regions of a field relaxed to its prior).
    rng : numpy Generator

    Returns
    -------
    points : ndarray of shape (m, d)
        In data units, relative to the grid origin (add it).
    grad : ndarray of shape (m, d)
        Field gradient there (data units).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    shape = np.array(grid_field.shape)
    cells = crossing_cells(grid_field)
    if len(cells) == 0:
        d = len(shape)
        return np.empty((0, d)), np.empty((0, d))
    per_cell = int(np.clip(np.ceil(4.0 * n_points / len(cells)), 2, 64))
    cell_size = 1.0 / (shape - 1)
    u = (
        np.repeat(cells, per_cell, axis=0)
        + rng.uniform(size=(len(cells) * per_cell, len(shape)))
    ) * cell_size
    u, f, g = project_to_level_set(value_fn, u, max_step=float(np.max(cell_size)))
    g_data = g / scale
    slope = np.linalg.norm(g_data, axis=1)
    ok = np.isfinite(f) & np.all((u >= 0.0) & (u <= 1.0), axis=1)
    # converged: |f| / slope (the distance left to the level set) < 1e-3 cell
    tol = 1e-3 * float(np.min(scale * cell_size))
    ok &= np.abs(f) <= tol * np.maximum(slope, 1e-300)
    pts = u * scale
    if valid is not None and ok.any():
        ok[ok] &= valid(pts[ok], g_data[ok])
    if ok.any():
        ok &= slope >= min_slope * float(np.median(slope[ok]))
    pts, g_data = pts[ok], g_data[ok]
    if len(pts) > n_points:
        idx = uniform_subsample(pts, n_points, rng)
        pts, g_data = pts[idx], g_data[idx]
    return pts, g_data
