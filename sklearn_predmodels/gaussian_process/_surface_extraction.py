"""Surface extraction from an implicit-surface field on a grid (seed section 4.3, Appendix B).

Private helpers of :class:`~sklearn_predmodels.gaussian_process.DGPISRegressor`:
threshold search by Hausdorff distance, test threshold by Jaccard matching of the
binary site patterns, and per-slice 2-cluster k-means + convex hull to drop the
inner points.
"""

import numpy as np
from scipy.ndimage import label
from scipy.spatial import ConvexHull, QhullError, cKDTree
from sklearn.cluster import KMeans


def candidate_thresholds(field, prior_mean, n_thresholds):
    """Thresholds from the field's minimum up to the prior mean (the seed raises 0 -> 1)."""
    lo = float(np.min(field))
    hi = max(float(prior_mean), lo + 1e-9)
    return np.linspace(lo, hi, n_thresholds + 1)[1:]


def boundary_mask(selected, shape):
    """Boundary sites of the largest connected part of ``{f <= lambda}``.

    The set is a solid (the field dips below the threshold inside the object,
    seed Fig. 4.2); the object is one piece, so smaller disconnected pieces
    (spurious surfaces far from the data) are dropped, and the sites with a
    face neighbour outside the solid (or on the grid edge) are its surface.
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
    dists = np.array(
        [
            _hausdorff_to_tree(sites[boundary_mask(field <= lam, shape)], tree, points)
            for lam in thresholds
        ]
    )
    if not np.any(np.isfinite(dists)):
        raise ValueError("no threshold selects any grid site; the field is degenerate.")
    return float(thresholds[int(np.argmin(dists))]), dists


def jaccard_index(a, b):
    """``|A & B| / |A | B|`` of two boolean site patterns (1.0 when both are empty)."""
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def matching_threshold(field_ref, threshold_ref, field_new, thresholds):
    """Threshold on ``field_new`` whose site pattern best matches the reference one.

    Appendix B ("Binary encoding and matching"). The seed writes "lowest Jaccard
    index"; the Jaccard index is a similarity, so the most similar pattern is the
    one with the *highest* index, which is what is chosen here.
    """
    ref = field_ref <= threshold_ref
    scores = np.array([jaccard_index(ref, field_new <= lam) for lam in thresholds])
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
