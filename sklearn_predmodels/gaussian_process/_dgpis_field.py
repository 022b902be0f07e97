"""Signed implicit-surface observations and per-scan GP fields for DGPIS (private).

Eq. (4.7) of [1]_ asks for a field that is zero on the surface, positive outside
and negative inside. Zero-value observations alone do not give one (their GP
posterior has a minimum at the wall, not a zero crossing), so each on-surface
point ``x`` with outward unit normal ``n(x)`` adds two off-surface
pseudo-observations ``f(x + eps n) = +eps`` and ``f(x - eps n) = -eps``
(Carr et al. 2001; Williams and Fitzgibbon 2006 for GPIS). Normals come from a
local PCA of each scan's cloud, oriented away from the centroid of a slab
along the cloud's principal axis and made consistent by propagation along a
minimum spanning tree of the k-nearest-neighbour graph (Hoppe et al. 1992).

Each scan's field is the GP posterior (4.5) given that scan's observations
with the spatial part of kernel (4.6), in the unit coordinates of the padded
bounding box. Its mean is exact and continuous (value and gradient anywhere);
its variance on the grid is the variance given the ``n_local`` nearest
observations (an upper bound on the exact one, tight where the kernel decays
within that neighbourhood), and the prior variance where no observation lies
within ``4`` length scales.

References
----------
.. [1] "Predictive Models for Robotics and Biomedical Applications",
   doctoral dissertation.
"""

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular
from scipy.ndimage import binary_dilation, binary_fill_holes
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import (
    breadth_first_order,
    connected_components,
    minimum_spanning_tree,
)
from scipy.spatial import cKDTree

_CHUNK = 4096


def median_spacing(points):
    """Median distance of a point to its nearest neighbour (0 for < 2 points)."""
    if len(points) < 2:
        return 0.0
    d, _ = cKDTree(points).query(points, k=2)
    return float(np.median(d[:, 1]))


def estimate_normals(points, n_neighbors=12):
    """Outward unit normals of a surface point cloud (local PCA + MST propagation).

    Parameters
    ----------
    points : ndarray of shape (n, d)
        Surface points of one scan, in data units.
    n_neighbors : int, default=12
        Neighbourhood size of the local PCA and of the propagation graph.

    Returns
    -------
    normals : ndarray of shape (n, d)
        Unit normals; the sign follows the propagation and, per connected part of
        the graph, the majority of "away from the slab centroid" votes.
    """
    n, dim = points.shape
    k = int(min(n_neighbors, n - 1))
    if k < dim:
        raise ValueError(f"need at least {dim + 1} points for normals; got {n}.")
    tree = cKDTree(points)
    _, idx = tree.query(points, k=k + 1)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0].copy()

    # vote: away from the centroid of the slab along the principal axis
    centred = points - points.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    s = centred @ axis
    n_slabs = int(np.clip(n // 50, 1, 40))
    edges = np.quantile(s, np.linspace(0.0, 1.0, n_slabs + 1))
    slab = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, n_slabs - 1)
    cents = np.array(
        [
            points[slab == b].mean(axis=0) if np.any(slab == b) else points.mean(0)
            for b in range(n_slabs)
        ]
    )
    ref = points - cents[slab]
    if n_slabs > 1:
        # per slab, the centroid of the point's own connected part (two
        # branches in one slab vote away from their own centres)
        ref = points - _part_centroids(points, slab, n_slabs, tree, cents)
        ref -= np.outer(ref @ axis, axis)
    vote = np.einsum("ij,ij->i", normals, ref)

    # propagation along a minimum spanning tree of 1 - |n_i . n_j| plus the
    # out-of-plane part of the edge (an edge across a thin gap between two
    # walls, whose normals are antiparallel, is then expensive)
    rows = np.repeat(np.arange(n), k)
    cols = idx[:, 1:].ravel()
    edge = points[cols] - points[rows]
    edge /= np.maximum(np.linalg.norm(edge, axis=1, keepdims=True), 1e-300)
    w = (
        1.0
        - np.abs(np.einsum("ij,ij->i", normals[rows], normals[cols]))
        + np.abs(np.einsum("ij,ij->i", normals[rows], edge))
        + 1e-6
    )
    graph = coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    mst = minimum_spanning_tree(graph)
    mst = mst.maximum(mst.T)
    n_comp, labels = connected_components(mst, directed=False)
    strength = np.abs(vote) / np.maximum(np.linalg.norm(ref, axis=1), 1e-300)
    for c in range(n_comp):
        members = np.flatnonzero(labels == c)
        root = members[int(np.argmax(strength[members]))]
        order, pred = breadth_first_order(mst, root, directed=False)
        for node in order[1:]:
            if normals[node] @ normals[pred[node]] < 0:
                normals[node] = -normals[node]
        if np.sum(np.einsum("ij,ij->i", normals[order], ref[order])) < 0:
            normals[order] = -normals[order]
    # a normal along the cross-section (strong vote) that points towards its
    # part's centre flips: propagation across a sharp edge (a cap's rim) can
    # turn a whole patch inwards
    strength = np.einsum("ij,ij->i", normals, ref) / np.maximum(
        np.linalg.norm(ref, axis=1), 1e-300
    )
    if n_slabs > 1:
        normals[strength < -0.7] *= -1.0
    # clean-up: a normal that disagrees with most of its in-plane neighbours flips
    nb_idx = idx[:, 1:]
    planar = np.abs(np.einsum("nkd,nd->nk", points[nb_idx] - points[:, None], normals))
    planar = planar < 0.5 * np.linalg.norm(points[nb_idx] - points[:, None], axis=-1)
    for _ in range(5):
        agree = np.einsum("nkd,nd->nk", normals[nb_idx], normals)
        flip = np.sum(np.where(planar, np.sign(agree), 0.0), axis=1) < 0
        if not flip.any():
            break
        normals[flip] = -normals[flip]
    return _orient_by_fill(points, normals, tree)


def _part_centroids(points, slab, n_slabs, tree, cents):
    """Centroid of each point's connected part within its slab.

    Parts: links shorter than 4 median nearest-neighbour spacings between
    points of the same slab (so the two iliac branches of an aorta are two
    parts once they are apart). Parts of fewer than 8 points take the slab's
    centroid.
    """
    spacing = float(np.median(tree.query(points, k=2)[0][:, 1]))
    pairs = tree.query_pairs(max(4.0 * spacing, 1e-12), output_type="ndarray")
    out = cents[slab].copy()
    if len(pairs) == 0:
        return out
    pairs = pairs[slab[pairs[:, 0]] == slab[pairs[:, 1]]]
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels)
    sums = np.zeros((labels.max() + 1, points.shape[1]))
    np.add.at(sums, labels, points)
    big = sizes[labels] >= 8
    out[big] = sums[labels[big]] / sizes[labels[big], None]
    return out


def _orient_by_fill(points, normals, tree):
    """Flip normals that point into the solid a closed point cloud encloses.

    The points are rasterised on cubes of 1.2 median spacings, dilated once
    (closing the gaps of a random sample) and the enclosed cavities filled; a
    normal is flipped when ``x + delta n`` lies in the enclosed interior and
    ``x - delta n`` outside the solid (``delta`` 2.5 cubes). Open clouds enclose nothing
    and keep their propagated orientation, as do ambiguous points (thin parts).
    """
    dim = points.shape[1]
    if dim not in (2, 3) or len(points) < 20:
        return normals
    spacing = float(np.median(tree.query(points, k=2)[0][:, 1]))
    if spacing <= 0:
        return normals
    h = 1.2 * spacing
    lo = points.min(axis=0) - 6 * h
    shape = np.ceil((points.max(axis=0) + 6 * h - lo) / h).astype(int) + 1
    if np.prod(shape, dtype=float) > 2e7:
        return normals
    shell = np.zeros(shape, dtype=bool)
    shell[tuple(np.floor((points - lo) / h).astype(int).T)] = True
    shell = binary_dilation(shell, iterations=1)
    solid = binary_fill_holes(shell)
    if not np.any(solid & ~shell):
        return normals

    interior = solid & ~shell

    def look(grid, x):
        i = np.clip(np.floor((x - lo) / h).astype(int), 0, shape - 1)
        return grid[tuple(i.T)]

    delta = 2.5 * h
    plus, minus = points + delta * normals, points - delta * normals
    flip = look(interior, plus) & ~look(solid, minus)
    normals = normals.copy()
    normals[flip] = -normals[flip]
    return normals


def signed_observations(points, offset, n_neighbors=12):
    """On-surface zeros and off-surface pseudo-observations ``+-offset`` (eq. (4.7)).

    A pseudo-point whose nearest surface point is not its own source (a thin
    part of the object, closer than ``offset`` to another wall) is dropped.

    Returns
    -------
    x : ndarray of shape (m, d)
        The points, then the outside ones, then the inside ones (kept).
    y : ndarray of shape (m,)
        0, ``+offset`` and ``-offset``.
    source : ndarray of shape (m,)
        Index of the surface point behind each observation.
    normals : ndarray of shape (n, d) or None
        The outward normals of ``points`` (None with too few points).
    """
    n, dim = points.shape
    if n <= dim or offset <= 0:
        return points, np.zeros(n), np.arange(n), None
    normals = estimate_normals(points, n_neighbors)
    tree = cKDTree(points)
    xs, ys, src = [points], [np.zeros(n)], [np.arange(n)]
    for sign in (1.0, -1.0):
        cand = points + sign * offset * normals
        d, j = tree.query(cand, k=1)
        keep = (j == np.arange(n)) | (d >= 0.9 * offset)
        xs.append(cand[keep])
        ys.append(np.full(int(keep.sum()), sign * offset))
        src.append(np.flatnonzero(keep))
    return np.vstack(xs), np.concatenate(ys), np.concatenate(src), normals


def _se(x1, x2, length_scales):
    d2 = np.zeros((x1.shape[0], x2.shape[0]))
    for r in range(x1.shape[1]):
        d2 += (
            np.subtract.outer(x1[:, r] / length_scales[r], x2[:, r] / length_scales[r])
            ** 2
        )
    return np.exp(-0.5 * d2)


class _LazyTree:
    """The KD-tree of a field's points in length-scale units, built on first use.

    It is not part of the pickled state (rebuilt from ``x``), so fitted models
    persist through pickle and skops without scipy's tree object.
    """

    @property
    def _tree(self):
        if self._kd_tree is None:
            self._kd_tree = cKDTree(self.x / self.length_scales)
        return self._kd_tree

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_kd_tree"] = None
        return state


class ScanField:
    """GP posterior (4.5) of one scan's field with the spatial SE kernel.

    Parameters
    ----------
    x : ndarray of shape (p, d)
        Observation positions in unit coordinates.
    y : ndarray of shape (p,)
        Observed field values.
    signal_std, length_scales, noise_std : float, ndarray, float
        Kernel (4.6) without its time factor (unit coordinates).
    prior_mean : float
        Constant prior mean.
    """

    def __init__(self, x, y, signal_std, length_scales, noise_std, prior_mean):
        self.x = np.asarray(x, dtype=float)
        self.signal_std = float(signal_std)
        self.length_scales = np.asarray(length_scales, dtype=float)
        self.noise_std = float(noise_std)
        self.prior_mean = float(prior_mean)
        sf2 = self.signal_std**2
        k = sf2 * _se(self.x, self.x, self.length_scales)
        k[np.diag_indices_from(k)] += self.noise_std**2 + 1e-8 * sf2
        self.chol = cholesky(k, lower=True)
        self.alpha = cho_solve((self.chol, True), np.asarray(y, float) - prior_mean)
        self._kd_tree = None

    _tree = _LazyTree._tree
    __getstate__ = _LazyTree.__getstate__

    # ---- mean ---------------------------------------------------------- #

    def mean(self, x, return_grad=False):
        """Posterior mean (and its gradient in unit coordinates) at points ``x``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        out = np.empty(len(x))
        grad = np.empty(x.shape) if return_grad else None
        sf2 = self.signal_std**2
        for start in range(0, len(x), _CHUNK):
            sl = slice(start, start + _CHUNK)
            kx = sf2 * _se(x[sl], self.x, self.length_scales) * self.alpha
            out[sl] = self.prior_mean + kx.sum(axis=1)
            if return_grad:
                for r in range(x.shape[1]):
                    diff = np.subtract.outer(x[sl, r], self.x[:, r])
                    grad[sl, r] = -(kx * diff).sum(axis=1) / self.length_scales[r] ** 2
        return (out, grad) if return_grad else out

    def grid_mean(self, axes):
        """Posterior mean on the tensor grid ``axes`` (flat, C order)."""
        factors = [
            np.exp(
                -0.5
                * (np.subtract.outer(ax, self.x[:, r]) / self.length_scales[r]) ** 2
            )
            for r, ax in enumerate(axes)
        ]
        shape = tuple(len(a) for a in axes)
        n_sites = int(np.prod(shape))
        out = np.empty(n_sites)
        w = self.signal_std**2 * self.alpha
        for start in range(0, n_sites, _CHUNK):
            idx = np.arange(start, min(start + _CHUNK, n_sites))
            multi = np.unravel_index(idx, shape)
            kx = factors[0][multi[0]] * w
            for r in range(1, len(factors)):
                kx *= factors[r][multi[r]]
            out[idx] = self.prior_mean + kx.sum(axis=1)
        return out

    # ---- variance ------------------------------------------------------ #

    def local_variance(self, sites, n_local=40):
        """Posterior variance at ``sites`` given the ``n_local`` nearest observations."""
        sites = np.atleast_2d(np.asarray(sites, dtype=float))
        sf2 = self.signal_std**2
        var = np.full(len(sites), sf2)
        k = int(min(n_local, len(self.x)))
        scaled = sites / self.length_scales
        dist, _ = self._tree.query(scaled, k=1)
        near = np.flatnonzero(dist < 4.0)
        noise = self.noise_std**2 + 1e-8 * sf2
        for start in range(0, len(near), 2048):
            rows = near[start : start + 2048]
            _, nb = self._tree.query(scaled[rows], k=k)
            nb = nb.reshape(len(rows), k)
            xn = self._tree.data[nb]  # (b, k, d), in length-scale units
            d2 = np.sum((xn[:, :, None, :] - xn[:, None, :, :]) ** 2, axis=-1)
            kk = sf2 * np.exp(-0.5 * d2) + noise * np.eye(k)
            ks = sf2 * np.exp(-0.5 * np.sum((xn - scaled[rows, None, :]) ** 2, axis=-1))
            sol = np.linalg.solve(kk, ks[..., None])[..., 0]
            var[rows] = sf2 - np.einsum("bk,bk->b", ks, sol)
        return np.maximum(var, 1e-8 * sf2)

    def block_moments(self, coords):
        """Posterior mean (m,) and full covariance (m, m) at the points ``coords``."""
        sf2 = self.signal_std**2
        prior = sf2 * _se(coords, coords, self.length_scales)
        kstar = sf2 * _se(coords, self.x, self.length_scales)
        mean = self.prior_mean + kstar @ self.alpha
        v = solve_triangular(self.chol, kstar.T, lower=True, check_finite=False)
        cov = prior - v.T @ v + 1e-8 * sf2 * np.eye(len(coords))
        return mean, cov, prior + 1e-8 * sf2 * np.eye(len(coords))


class ScanFields:
    """One :class:`ScanField` per scan: the observations ``y(x, t)`` of (4.9)."""

    def __init__(self, fields):
        self.fields = list(fields)
        self.signal_std = self.fields[0].signal_std
        self.length_scales = self.fields[0].length_scales

    def block_moments(self, axes, flat_idx, taus=None):
        """Means (T, m), covariances (T, m, m) and the prior (m, m) on a block."""
        shape = tuple(len(a) for a in axes)
        multi = np.unravel_index(flat_idx, shape)
        coords = np.column_stack([axes[r][multi[r]] for r in range(len(axes))])
        out = [f.block_moments(coords) for f in self.fields]
        return (
            np.array([o[0] for o in out]),
            np.array([o[1] for o in out]),
            out[0][2],
        )
