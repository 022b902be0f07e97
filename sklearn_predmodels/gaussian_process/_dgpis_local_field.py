"""Partition-of-unity GP field of one scan for DGPIS with many observations (private).

:class:`~._dgpis_field.ScanField` conditions the GP ([1]_ eq. (4.5)) with the
spatial part of kernel (4.6) on all of a scan's observations (the on-surface
zeros and the ``+-offset`` pseudo-observations of [1]_ eq. (4.7)) by one dense
Cholesky factorisation: cubic in their number, quadratic in memory.
:class:`LocalScanField` gives the field from many small problems.

* **Cells.** The box holding the unit cube and the observations is split
  recursively (a k-d tree in length-scale units: the longest side, at the
  median of the observations inside) while more than ``max_local``
  observations lie within ``reach = overlap + margin`` length scales of a
  cell. No child is thinner than ``reach``, and a split is not made when a
  child would keep more than 90% of its parent's observations (long length
  scales: every cell would see nearly all of them).
* **Cell GPs.** A cell's GP is conditioned on every observation within
  ``margin`` length scales of its weight's support: exactly (one Cholesky
  factorisation, then dropped; only the weights ``alpha`` are kept) when they
  are at most ``max_local``; above, by the projected-process (DTC /
  subset-of-regressors) posterior on inducing points on a tensor grid of
  ``inducing_spacing`` length scales within ``inducing_reach`` of the
  observations (at most ``max_inducing`` of them), whose mean weights cost
  ``n m^2 + m^3 / 3`` flops for ``m`` inducing points, when that is less than
  the exact ``n^3 / 3`` or ``n > 2 max_inducing`` (long length scales; with
  short ones a cell's inducing grid is about as large as its data).
* **Cell solves.** An exact cell's weights ``alpha = (K + s2 I)^-1 r`` come
  from a single-precision Cholesky factor refined in double precision (the
  residual ``r - (K + s2 I) alpha`` in double, to ``1e-12`` of ``r``) where
  Gershgorin's bound on the condition number, ``max row sum / s2``, is at
  most ``1e5`` (noisy scans), and from a double-precision factor where it is
  not (nearly noise-free scans) or the refinement stalls. The kernel is
  formed from ``|a|^2 + |b|^2 - 2 a.b`` in one buffer.
* **Blend.** Each split at ``c`` along axis ``r`` hands the two children the
  weights ``S((x_r - c) / 2 delta + 1/2)`` and ``1 - S(...)`` of its own
  weight, with ``S(t) = 3t^2 - 2t^3`` on ``[0, 1]`` and ``delta = overlap``
  length scales; a cell's weight is the product over its ancestors' splits.
  The weights are non-negative, sum to exactly 1 everywhere (by induction on
  the tree), are continuously differentiable and vanish beyond ``delta`` of
  the cell, so the blended mean ``sum_j w_j(x) m_j(x)`` and its gradient are
  continuous. A point is covered by one cell, by two near a face, by at most
  eight near a corner.
* **Covariance.** :meth:`LocalScanField.block_moments` gives the blended mean
  and the posterior covariance of the block given the observations of the
  cell with the largest weight at the block's centre (exact: the posterior
  given a subset of the data, never below the full one; inducing points: the
  projected-process covariance). That cell is factorised again on demand
  (the last ``n_cached`` factors are kept, not pickled).

Memory: one factor of order at most ``max(max_local, 2 max_inducing)`` at a
time, ``O(n)`` stored; no matrix over all observations is formed.

Measured against :class:`~._dgpis_field.ScanField` (``tests/gaussian_process/test_dgpis_local_field.py``,
noisy tubes, ``sigma_f = 0.1``): within one length scale of the data the grid
mean differs by at most 1.9% of ``sigma_f`` with short length scales (2,305
observations, 7 exact cells of at most 835) and by 0.04% with long ones (4,515
observations, one cell of 1,814 inducing points); the zero level sets are
on average 0.06% and 0.001% of the pseudo-observation offset apart.

References
----------
.. [1] "Predictive Models for Robotics and Biomedical Applications",
   doctoral dissertation.
"""

from collections import OrderedDict

import numpy as np
from scipy.linalg import cho_solve, cholesky, lapack, solve_triangular
from scipy.linalg.blas import dsyrk
from scipy.spatial import cKDTree

from ._dgpis_field import ScanField, _LazyTree, _se

__all__ = ["LocalScanField", "scan_field"]

# elements of one cross-kernel chunk (sites x observations)
_CHUNK_ELEMENTS = 2_000_000


def _se_expanded(x1, x2, length_scales, scale=1.0):
    """``scale * exp(-|x1_i - x2_j|^2 / 2)`` in length-scale units, in one buffer.

    The squared distance as ``|a|^2 + |b|^2 - 2 a.b`` (one matrix product, the
    exponential in place), with an absolute error of the order of ``1e-13``
    (the cancellation in ``|a|^2 + |b|^2 - 2 a.b``), far below the jitter of
    the factorisations.
    """
    a = x1 / length_scales
    b = x2 / length_scales
    out = a @ b.T
    out -= 0.5 * np.einsum("ij,ij->i", a, a)[:, None]
    out -= 0.5 * np.einsum("ij,ij->i", b, b)[None, :]
    np.minimum(out, 0.0, out=out)
    np.exp(out, out=out)
    if scale != 1.0:
        out *= scale
    return out


# single-precision factors are used up to this bound on the condition number:
# each refinement step then contracts the error by about 1e5 * 6e-8 = 6e-3
_MAX_SINGLE_CONDITION = 1e5


def _refined_solve(k, rhs, eigenvalue_floor, rtol=1e-12, max_refinements=6):
    """``k^-1 rhs`` for SPD ``k`` with non-negative entries (a kernel matrix).

    Mixed-precision iterative refinement: the factorisation in single
    precision, then corrections
    ``x += L32^-T L32^-1 (rhs - k x)`` with the residual in double precision
    until it is below ``rtol`` times ``rhs``; each step contracts the error by
    about ``cond(k) * 6e-8``. Used where the bound ``max row sum / floor`` on the
    condition number (Gershgorin's bound on the largest eigenvalue over
    ``eigenvalue_floor``, e.g. the noise variance under a PSD kernel) is at most
    ``_MAX_SINGLE_CONDITION``; otherwise, or when the single-precision factor
    fails or the refinement stalls, a double-precision factorisation. The
    result is a double-precision solve in every case. ``k`` is not modified.
    """
    # the entries of a kernel matrix are non-negative: row sums bound the norm
    condition_bound = float(np.max(k.sum(axis=1))) / eigenvalue_floor
    if condition_bound <= _MAX_SINGLE_CONDITION:
        scale = max(float(np.max(np.abs(rhs))), np.finfo(float).tiny)
        chol32, info = lapack.spotrf(
            k.astype(np.float32), lower=1, clean=0, overwrite_a=1
        )
        x = np.zeros_like(rhs)
        residual = rhs
        for _ in range(max_refinements if info == 0 else 0):
            step, _ = lapack.spotrs(chol32, residual.astype(np.float32), lower=1)
            x += step
            residual = rhs - k @ x
            if np.max(np.abs(residual)) <= rtol * scale:
                return x
    chol = cholesky(k, lower=True, check_finite=False)
    return cho_solve((chol, True), rhs, check_finite=False)


def _smoothstep(t):
    """``S(t) = 3t^2 - 2t^3`` on ``[0, 1]`` (clipped) and its derivative."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t)


def _partition(z, lo, hi, max_local, reach, min_side, max_share=0.9):
    """A k-d split of the box ``[lo, hi]`` (length-scale units) into cells.

    A node is split while more than ``max_local`` points of ``z`` lie within
    ``reach`` of it, along its longest side that can be cut into two sides of
    at least ``min_side``, at the median of its own points (clipped), unless
    a child would keep more than ``max_share`` of them.

    Returns
    -------
    nodes : ndarray of shape (n_nodes, 4)
        Rows ``(axis, plane, left, right)`` of the internal nodes (children:
        a node index ``>= 0`` or ``-1 - leaf``); node 0 is the root (absent when
        the root is a leaf).
    leaves : list of tuple
        ``(splits, members)``: the leaf's ancestors' splits as rows
        ``(axis, plane, side)`` (side +1: the leaf lies above the plane) and
        the indices of the points within ``reach`` of it.
    """
    nodes, leaves = [], []
    # (lo, hi, splits, candidates, parent node, which child)
    stack = [(lo, hi, [], np.arange(len(z)), -1, 0)]
    while stack:
        lo, hi, splits, cand, parent, child = stack.pop()
        zc = z[cand]
        near = np.all((zc >= lo - reach) & (zc <= hi + reach), axis=1)
        members = cand[near]
        sides = hi - lo
        axes = [r for r in np.argsort(-sides) if sides[r] >= 2.0 * min_side]
        if len(members) <= max_local or not axes:
            ref = -1 - len(leaves)
            leaves.append((splits, members))
        else:
            r = int(axes[0])
            zm = z[members]
            inside = np.all((zm >= lo) & (zm <= hi), axis=1)
            coord = zm[inside, r]
            plane = float(np.median(coord)) if len(coord) else 0.5 * (lo[r] + hi[r])
            plane = float(np.clip(plane, lo[r] + min_side, hi[r] - min_side))
            # a split that leaves one child with most of the points only
            # repeats them (long length scales): keep the node whole
            coord = zm[:, r]
            n_left = int(np.sum(coord <= plane + reach))
            n_right = int(np.sum(coord >= plane - reach))
            if max(n_left, n_right) > max_share * len(members):
                leaves.append((splits, members))
                if parent >= 0:
                    nodes[parent][child] = -len(leaves)
                continue
            ref = len(nodes)
            nodes.append([r, plane, 0, 0])
            hi_left, lo_right = hi.copy(), lo.copy()
            hi_left[r] = plane
            lo_right[r] = plane
            stack.append((lo, hi_left, splits + [(r, plane, -1.0)], members, ref, 2))
            stack.append((lo_right, hi, splits + [(r, plane, 1.0)], members, ref, 3))
        if parent >= 0:
            nodes[parent][child] = ref
    return np.array(nodes, dtype=float).reshape(-1, 4), leaves


class _Cell:
    """One cell: its blending weight and the GP weights of its observations."""

    __slots__ = ("axis", "plane", "side", "lo", "hi", "idx", "centres", "alpha")

    def __init__(self, splits, n_dims):
        s = np.asarray(splits, dtype=float).reshape(-1, 3)
        self.axis = s[:, 0].astype(np.intp)
        self.plane = s[:, 1]
        self.side = s[:, 2]
        # support of the weight: beyond delta of a split plane it vanishes
        self.lo = np.full(n_dims, -np.inf)
        self.hi = np.full(n_dims, np.inf)
        self.idx = None  # the observations conditioned on
        self.centres = None  # None: the observations; else inducing points
        self.alpha = None  # mean(x) = prior + sum_j k(x, centre_j) alpha_j

    def __getstate__(self):
        return {k: getattr(self, k) for k in self.__slots__}

    def __setstate__(self, state):
        for k, v in state.items():
            setattr(self, k, v)

    def set_support(self, delta):
        for a, c, sd in zip(self.axis, self.plane, self.side):
            if sd > 0:
                self.lo[a] = max(self.lo[a], c - delta)
            else:
                self.hi[a] = min(self.hi[a], c + delta)

    def weight(self, z, delta, return_grad=False):
        """Weight (and gradient in length-scale units) at points ``z``."""
        w = np.ones(len(z))
        if not return_grad:
            for a, c, sd in zip(self.axis, self.plane, self.side):
                w *= _smoothstep(sd * (z[:, a] - c) / (2.0 * delta) + 0.5)[0]
            return w
        factors, derivs = [], []
        for a, c, sd in zip(self.axis, self.plane, self.side):
            s, ds = _smoothstep(sd * (z[:, a] - c) / (2.0 * delta) + 0.5)
            factors.append(s)
            derivs.append(sd * ds / (2.0 * delta))
            w = w * s
        grad = np.zeros(z.shape)
        for j, a in enumerate(self.axis):
            others = np.ones(len(z))
            for i, s in enumerate(factors):
                if i != j:
                    others *= s
            grad[:, a] += derivs[j] * others
        return w, grad

    def axis_weight(self, r, coords, delta):
        """The factor of the weight that depends on axis ``r`` alone."""
        w = np.ones(len(coords))
        for a, c, sd in zip(self.axis, self.plane, self.side):
            if a == r:
                w *= _smoothstep(sd * (coords - c) / (2.0 * delta) + 0.5)[0]
        return w


class LocalScanField:
    """Partition-of-unity approximation of the GP posterior (4.5) of one scan.

    The same interface as :class:`~._dgpis_field.ScanField` (the exact
    posterior) for scans with too many observations for one dense Cholesky
    factorisation: GPs on overlapping cells (exact up to ``max_local``
    observations, on inducing points above), blended by smooth weights that
    sum to one (see the module docstring). Mean and gradient are continuous.

    Parameters
    ----------
    x : ndarray of shape (p, d)
        Observation positions in unit coordinates.
    y : ndarray of shape (p,)
        Observed field values (zeros on the surface, ``+-offset`` off it,
        eq. (4.7) of [1]_).
    signal_std, length_scales, noise_std : float, ndarray, float
        Kernel (4.6) without its time factor (unit coordinates).
    prior_mean : float
        Constant prior mean.
    max_local : int, default=2000
        Cells are split until at most this many observations condition each
        (where splitting still helps); a cell's GP is exact up to this many,
        and above where that is cheaper than its inducing points.
    margin : float, default=2.0
        Observations within this many length scales of a cell's weight
        support condition its GP.
    overlap : float, default=0.5
        Half-width, in length scales, of the blending zone at each split.
    inducing_spacing : float, default=0.5
        Spacing, in length scales, of the inducing-point grid of a cell with
        more than ``max_local`` observations (widened to keep at most
        ``max_inducing`` points).
    inducing_reach : float, default=1.5
        Inducing points farther than this many length scales from every
        observation of their cell are dropped.
    max_inducing : int, default=2500
        Largest number of inducing points of one cell.
    n_cached : int, default=4
        Cell factorisations kept for :meth:`block_moments`.

    Attributes
    ----------
    x : ndarray of shape (p, d)
        The observation positions.
    signal_std, length_scales, noise_std, prior_mean
        The kernel and prior mean, as given.
    cell_sizes : ndarray of shape (n_cells,)
        Observations conditioning each cell's GP.
    factor_sizes : ndarray of shape (n_cells,)
        Order of each cell's factorised matrix: its observations (exact) or
        its inducing points.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """

    def __init__(
        self,
        x,
        y,
        signal_std,
        length_scales,
        noise_std,
        prior_mean,
        *,
        max_local=2000,
        margin=2.0,
        overlap=0.5,
        inducing_spacing=0.5,
        inducing_reach=1.5,
        max_inducing=2500,
        n_cached=4,
    ):
        self.x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        n, n_dims = self.x.shape
        self.signal_std = float(signal_std)
        self.length_scales = np.broadcast_to(
            np.asarray(length_scales, dtype=float), (n_dims,)
        ).copy()
        self.noise_std = float(noise_std)
        self.prior_mean = float(prior_mean)
        self.max_local = int(max_local)
        self.margin = float(margin)
        self.overlap = float(overlap)
        self.inducing_spacing = float(inducing_spacing)
        self.inducing_reach = float(inducing_reach)
        self.max_inducing = int(max_inducing)
        self.n_cached = int(n_cached)
        if (
            min(self.max_local, self.max_inducing) < 1
            or min(self.margin, self.overlap, self.inducing_spacing) <= 0
            or self.inducing_reach <= 0
        ):
            raise ValueError(
                "max_local and max_inducing must be >= 1 and margin, overlap, "
                "inducing_spacing and inducing_reach positive; got "
                f"{max_local!r}, {max_inducing!r}, {margin!r}, {overlap!r}, "
                f"{inducing_spacing!r}, {inducing_reach!r}."
            )
        z = self.x / self.length_scales
        unit_hi = 1.0 / self.length_scales
        lo = np.minimum(0.0, z.min(axis=0)) if n else np.zeros(n_dims)
        hi = np.maximum(unit_hi, z.max(axis=0)) if n else unit_hi
        delta = self.overlap
        reach = delta + self.margin
        # cells narrower than their reach would repeat the same observations
        self._nodes, leaves = _partition(z, lo, hi, self.max_local, reach, reach)
        self._cells = []
        resid = y - self.prior_mean
        for splits, members in leaves:
            cell = _Cell(splits, n_dims)
            cell.set_support(delta)
            # the observations within `margin` of the weight's support
            zm = z[members]
            keep = np.all(
                (zm >= cell.lo - self.margin) & (zm <= cell.hi + self.margin), axis=1
            )
            cell.idx = members[keep]
            n_cell = len(cell.idx)
            if n_cell > self.max_local:
                # too many observations: inducing points where they are
                # cheaper (n m^2 + m^3 / 3 against n^3 / 3 flops) or the exact
                # factor would exceed twice the largest inducing one
                cell.centres = self._inducing_points(z[cell.idx], cell)
                m = len(cell.centres)
                cheaper = n_cell * m**2 + m**3 / 3 < n_cell**3 / 3
                if m == 0 or not (cheaper or n_cell > 2 * self.max_inducing):
                    cell.centres = None
            if n_cell and cell.centres is None:
                cell.alpha = _refined_solve(
                    self._kernel(cell.idx), resid[cell.idx], self._noise_variance()
                )
            elif n_cell:
                chol_a, rhs, _ = self._inducing_factors(cell, resid[cell.idx])
                cell.alpha = cho_solve((chol_a, True), rhs)
            self._cells.append(cell)
        self.cell_sizes = np.array([len(c.idx) for c in self._cells], dtype=np.intp)
        self.factor_sizes = np.array(
            [len(c.idx) if c.centres is None else len(c.centres) for c in self._cells],
            dtype=np.intp,
        )
        self._kd_tree = None
        self._factors = OrderedDict()

    # ---- helpers ------------------------------------------------------- #

    def _noise_variance(self):
        """``sigma_eps^2 + 1e-8 sigma_f^2``: the diagonal added to the kernel."""
        return self.noise_std**2 + 1e-8 * self.signal_std**2

    def _kernel(self, idx):
        """``K + (sigma_eps^2 + 1e-8 sigma_f^2) I`` on the observations ``idx``."""
        x = self.x[idx]
        k = _se_expanded(x, x, self.length_scales, self.signal_std**2)
        k.reshape(-1)[:: len(idx) + 1] += self._noise_variance()
        return k

    def _factor(self, idx):
        """Lower Cholesky factor of :meth:`_kernel` on ``idx``."""
        if len(idx) == 0:
            return np.zeros((0, 0))
        return cholesky(
            self._kernel(idx), lower=True, overwrite_a=True, check_finite=False
        )

    def _inducing_points(self, zc, cell):
        """Tensor grid (unit coordinates) over the cell's observations, pruned.

        Spacing ``inducing_spacing`` length scales (widened to keep at most
        ``max_inducing`` points), over the box of the cell's observations
        expanded by ``margin``; points farther than ``inducing_reach`` from
        every observation are dropped.
        """
        lo = np.maximum(zc.min(axis=0) - self.margin, cell.lo - self.margin)
        hi = np.minimum(zc.max(axis=0) + self.margin, cell.hi + self.margin)
        tree = cKDTree(zc)
        h = self.inducing_spacing
        while True:
            axes = [
                np.linspace(a, b, int(np.ceil((b - a) / h)) + 1) for a, b in zip(lo, hi)
            ]
            mesh = np.meshgrid(*axes, indexing="ij")
            grid = np.column_stack([g.ravel() for g in mesh])
            near = tree.query(grid, k=1, distance_upper_bound=self.inducing_reach)[0]
            grid = grid[np.isfinite(near)]
            if len(grid) <= self.max_inducing:
                return grid * self.length_scales
            h *= (len(grid) / self.max_inducing) ** (1.0 / grid.shape[1]) * 1.01

    def _inducing_factors(self, cell, resid=None, with_kuu=False):
        """Factors of the projected-process posterior given the cell's observations.

        ``A = s2 K_uu + K_uf K_fu = L_A L_A'`` (``s2`` the noise variance): the
        posterior mean weights are ``A^-1 K_uf r``. Returns ``L_A``, ``K_uf r``
        (None without ``resid``) and, with ``with_kuu``, the factor of ``K_uu``.
        """
        sf2 = self.signal_std**2
        s2 = self._noise_variance()
        u, xo = cell.centres, self.x[cell.idx]
        m = len(u)
        kuu = _se_expanded(u, u, self.length_scales, sf2)
        kuu[np.diag_indices_from(kuu)] += 1e-6 * sf2
        a = np.asfortranarray(s2 * kuu)
        rhs = np.zeros(m) if resid is not None else None
        step = max(1, _CHUNK_ELEMENTS // m)
        for start in range(0, len(xo), step):
            kuf = _se_expanded(u, xo[start : start + step], self.length_scales, sf2)
            # A += K_uc K_cu on the lower triangle (half the flops of a GEMM;
            # the Cholesky factorisation reads only that triangle)
            a = dsyrk(1.0, kuf, beta=1.0, c=a, lower=1, overwrite_c=1)
            if resid is not None:
                rhs += kuf @ resid[start : start + step]
        chol_a = cholesky(a, lower=True, overwrite_a=True, check_finite=False)
        if not with_kuu:
            return chol_a, rhs, None
        return chol_a, rhs, cholesky(kuu, lower=True, check_finite=False)

    def _cached_factor(self, j):
        """The factor(s) of cell ``j`` for covariances (recomputed, then cached)."""
        if j in self._factors:
            self._factors.move_to_end(j)
            return self._factors[j]
        cell = self._cells[j]
        if cell.centres is None:
            out = self._factor(cell.idx)
        else:
            chol_a, _, chol = self._inducing_factors(cell, with_kuu=True)
            out = chol, chol_a
        self._factors[j] = out
        while len(self._factors) > max(self.n_cached, 1):
            self._factors.popitem(last=False)
        return out

    def _centres(self, cell):
        return self.x[cell.idx] if cell.centres is None else cell.centres

    def _covering(self, z):
        """Per cell, the rows of ``z`` (length-scale units) inside its support.

        A descent of the k-d tree: a row goes to both sides of a split within
        ``overlap`` of its plane.
        """
        rows = np.arange(len(z))
        if len(self._nodes) == 0:
            return [(0, rows)] if len(rows) else []
        out, stack, delta = [], [(0, rows)], self.overlap
        while stack:
            node, rows = stack.pop()
            if node < 0:
                out.append((-1 - node, rows))
                continue
            a, c, left, right = self._nodes[node]
            coord = z[rows, int(a)]
            for child, sel in ((left, coord < c + delta), (right, coord > c - delta)):
                if sel.any():
                    stack.append((int(child), rows[sel]))
        return out

    @property
    def n_cells(self):
        """Number of cells (local exact problems)."""
        return len(self._cells)

    _tree = _LazyTree._tree

    def __getstate__(self):
        state = _LazyTree.__getstate__(self)
        state["_factors"] = OrderedDict()  # the factor cache is rebuilt on use
        return state

    # ---- mean ---------------------------------------------------------- #

    def mean(self, x, return_grad=False):
        """Blended posterior mean (and its gradient in unit coordinates) at ``x``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        ls = self.length_scales
        z = x / ls
        out = np.full(len(x), self.prior_mean)
        grad = np.zeros(x.shape) if return_grad else None
        sf2 = self.signal_std**2
        delta = self.overlap
        for j, rows in self._covering(z):
            cell = self._cells[j]
            if cell.alpha is None:
                continue  # m_j = prior mean: sum_j w_j = 1 keeps it
            zc = self._centres(cell) / ls
            step = max(1, _CHUNK_ELEMENTS // len(zc))
            for start in range(0, len(rows), step):
                r = rows[start : start + step]
                zr = z[r]
                kx = _se_expanded(zr, zc, 1.0, sf2)  # z: length-scale units
                ka = kx * cell.alpha
                m = ka.sum(axis=1)
                if not return_grad:
                    out[r] += cell.weight(zr, delta) * m
                    continue
                w, gw = cell.weight(zr, delta, return_grad=True)
                # d m / d z = -sum_j k alpha_j (z - z_j); unit coordinates: / ls
                gm = -(zr * m[:, None] - ka @ zc)
                out[r] += w * m
                grad[r] += (w[:, None] * gm + gw * m[:, None]) / ls
        return (out, grad) if return_grad else out

    def grid_mean(self, axes):
        """Blended posterior mean on the tensor grid ``axes`` (flat, C order)."""
        axes = [np.asarray(a, dtype=float) for a in axes]
        shape = tuple(len(a) for a in axes)
        n_dims = len(axes)
        out = np.zeros(shape)
        ls = self.length_scales
        sf2 = self.signal_std**2
        delta = self.overlap
        for cell in self._cells:
            sub, wts = [], []
            for r, ax in enumerate(axes):
                za = ax / ls[r]
                i = np.flatnonzero((za > cell.lo[r]) & (za < cell.hi[r]))
                sub.append(i)
                wts.append(cell.axis_weight(r, za[i], delta))
            if any(len(i) == 0 for i in sub):
                continue
            weight = wts[0]
            for w in wts[1:]:
                weight = np.multiply.outer(weight, w)
            value = np.full(weight.shape, self.prior_mean)
            if cell.alpha is not None:
                xc = self._centres(cell)
                factors = [
                    np.exp(
                        -0.5
                        * (np.subtract.outer(axes[r][sub[r]], xc[:, r]) / ls[r]) ** 2
                    )
                    for r in range(n_dims)
                ]
                value += sf2 * _contract(factors, cell.alpha)
            out[np.ix_(*sub)] += weight * value
        return out.ravel()

    # ---- variance ------------------------------------------------------ #

    local_variance = ScanField.local_variance

    def block_moments(self, coords):
        """Blended mean (m,), posterior covariance (m, m) and prior at ``coords``.

        The covariance is the exact posterior covariance given the
        observations of the cell with the largest weight at the centre of
        ``coords`` (an upper bound on the covariance given all of them).
        """
        coords = np.atleast_2d(np.asarray(coords, dtype=float))
        sf2 = self.signal_std**2
        eye = 1e-8 * sf2 * np.eye(len(coords))
        prior = sf2 * _se(coords, coords, self.length_scales)
        mean = self.mean(coords)
        centre = coords.mean(axis=0, keepdims=True) / self.length_scales
        best, best_w = None, -1.0
        for j, _ in self._covering(centre):
            w = float(self._cells[j].weight(centre, self.overlap)[0])
            if w > best_w:
                best, best_w = j, w
        cov = prior.copy()
        if best is not None and len(self._cells[best].idx):
            cell = self._cells[best]
            kstar = sf2 * _se(coords, self._centres(cell), self.length_scales)
            if cell.centres is None:
                chol = self._cached_factor(best)
                v = solve_triangular(chol, kstar.T, lower=True, check_finite=False)
                cov -= v.T @ v
            else:
                # projected process: K** - Q** + s2 K*u A^-1 Ku*
                chol, chol_a = self._cached_factor(best)
                p = solve_triangular(chol, kstar.T, lower=True, check_finite=False)
                q = solve_triangular(chol_a, kstar.T, lower=True, check_finite=False)
                s2 = self._noise_variance()
                cov += s2 * (q.T @ q) - p.T @ p
        return mean, cov + eye, prior + eye


def _contract(factors, alpha):
    """``sum_j alpha_j prod_r F_r[i_r, j]`` on the tensor grid of the factors."""
    first = factors[0] * alpha
    if len(factors) == 1:
        return first.sum(axis=1)
    rest_shape = tuple(f.shape[0] for f in factors[1:])
    n_obs = len(alpha)
    # combine all axes but the last into rows of one matrix product
    out = np.empty((first.shape[0],) + rest_shape)
    inner = int(np.prod(rest_shape[:-1], dtype=int))
    step = max(1, _CHUNK_ELEMENTS // max(inner * n_obs, 1))
    for start in range(0, first.shape[0], step):
        block = first[start : start + step]  # (b, p)
        for f in factors[1:-1]:
            block = (block[..., None, :] * f).reshape(-1, n_obs)
        out[start : start + step] = (block @ factors[-1].T).reshape((-1,) + rest_shape)
    return out


def scan_field(
    x, y, signal_std, length_scales, noise_std, prior_mean, *, max_exact=3000, **options
):
    """The exact :class:`ScanField` up to ``max_exact`` observations, else a local one.

    Parameters
    ----------
    x, y, signal_std, length_scales, noise_std, prior_mean
        As in :class:`~._dgpis_field.ScanField`.
    max_exact : int, default=3000
        Largest number of observations factorised as one dense problem.
    **options
        Keyword options of :class:`LocalScanField` (``max_local``, ``margin``,
        ``overlap``, ``inducing_spacing``, ``inducing_reach``, ``max_inducing``,
        ``n_cached``).

    Returns
    -------
    field : ScanField or LocalScanField
    """
    if len(x) <= max_exact:
        return ScanField(x, y, signal_std, length_scales, noise_std, prior_mean)
    return LocalScanField(
        x, y, signal_std, length_scales, noise_std, prior_mean, **options
    )
