"""Probabilistic collocation method (dissertation 5.3, Algorithm 3, eqs. (5.2)-(5.12))."""

import warnings
from numbers import Integral

import numpy as np
from scipy import linalg, stats
from scipy.linalg import blas, lapack
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import fit_context
from ..utils._memory import check_memory
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._orthopoly import (
    eval_orthonormal,
    golub_welsch,
    pdf_quadrature,
    row_kron,
    stieltjes,
    tensor_grid,
)

__all__ = ["PCMSurrogate", "UnderdeterminedFitWarning"]

# rows of X farther than this (in standardised units) from every collocation node
# are not the collocation design
_DESIGN_TOL = 1e-9
# bytes of one block of the design matrix (or of one block of output columns)
# evaluated at a time in fit, predict and the moments: bounds the working memory
# whatever the number of terms
_BLOCK_BYTES = 32 * 1024**2
# a Jacobi-scaled Gram matrix with a reciprocal condition number below this
# (cond(K) above ~1e6) is not solved by the normal equations but by an SVD of K
_MIN_RCOND = 1e-12
# rows per Gram update at least: dsyrk is much faster on tall blocks than on short ones
_GRAM_ROWS = 2048
# y must lie within this magnitude (per output): the variance, the square of
# its scale, must be a normal float64
_Y_MAX_ABS = 1e150
_Y_MIN_ABS = 1e-150
# a tensor expansion with more terms than this is refused (memory and time)
_MAX_TERMS = 1_000_000
# share of a moment carried by the outermost quadrature nodes above which the
# moment is taken not to exist (heavy tails: Cauchy, Student t with few dof)
_TAIL_SHARE = 1e-8
# a variance below this share of the squared coefficients is rounding: zero
_ZERO_VARIANCE = 1e-24


def _check_within_reach(X, bases, orders):
    """ValueError naming the column of ``X`` whose polynomials overflow there.

    Column ``j`` enters through polynomials of degree ``orders[j] - 1`` in the
    standardised variable ``z = (x - center) / scale``; where ``|z|`` to that
    power leaves float64 the design matrix holds infinities.
    """
    for j, (basis, order) in enumerate(zip(bases, orders)):
        degree = int(order) - 1
        if degree < 1:
            continue
        with np.errstate(over="ignore", invalid="ignore"):
            z = np.max(np.abs((X[:, j] - basis["center"]) / basis["scale"]))
        if not (np.isfinite(z) and degree * np.log10(max(z, 1.0)) < 300.0):
            raise ValueError(
                f"X[:, {j}] lies so far outside distributions[{j}] (up to {z:.3g} "
                f"of its spreads from its centre) that its degree-{degree} "
                "polynomials are not representable in float64; check the units of "
                "X against the input distributions."
            )


class UnderdeterminedFitWarning(UserWarning):
    """Fewer (independent) samples than polynomial terms: a minimum-norm fit."""


def univariate_basis(dist, order):
    """Orthonormal basis and collocation rule of one input (Algorithm 3, Part 1).

    Parameters
    ----------
    dist : scipy.stats frozen continuous distribution
    order : int
        Number ``N`` of collocation points; the basis is ``g_0, ..., g_{N-1}``
        and the points are the zeros of ``g_N``.

    Returns
    -------
    basis : dict
        ``alpha``, ``beta`` (recurrence of the standardised variable), ``center``,
        ``scale``, ``nodes`` (in the units of ``dist``) and ``weights``.
    """
    z, w, center, scale = pdf_quadrature(dist)
    _check_moments(dist, z, w, order)
    alpha, beta = stieltjes(z, w, order)
    nodes_z, weights = golub_welsch(alpha, beta)
    return {
        "alpha": alpha,
        "beta": beta,
        "center": center,
        "scale": scale,
        "nodes": center + scale * nodes_z,
        "weights": weights,
    }


def _check_moments(dist, z, w, order):
    """Raise when the moments the order-``N`` Gauss rule needs appear not to exist.

    The recursion up to ``g_N`` uses the moments of degree ``<= 2N - 1``. On an
    unbounded support, a moment that diverges shows up as a large share of it
    carried by the outermost quadrature nodes (which the PDF decay makes
    negligible for a moment that exists).
    """
    lower, upper = (float(v) for v in dist.support())
    if np.isfinite(lower) and np.isfinite(upper):
        return
    degree = max(2 * int(order) - 1, 1)
    with np.errstate(divide="ignore"):
        log_terms = np.log(w) + degree * np.log(np.abs(z))
    outer = np.argsort(np.abs(z))[-8:]
    share = np.exp(logsumexp(log_terms[outer]) - logsumexp(log_terms))
    if not share < _TAIL_SHARE:
        raise ValueError(
            f"distribution {dist.dist.name!r} with order={order} needs finite "
            f"moments up to degree {degree}, but its tails are too heavy for them "
            "(e.g. Cauchy, Student t with few degrees of freedom): lower the order "
            "or use a lighter-tailed or bounded input distribution."
        )


def design_matrix(X, bases, orders):
    """Tensor-product basis ``K`` at the rows of ``X`` (Algorithm 3, Part 3, step 2).

    Column ``(i_1, ..., i_d)`` (first input slowest) holds
    ``g_{i_1}^{[1]}(x_1) ... g_{i_d}^{[d]}(x_d)``.
    """
    blocks = [
        eval_orthonormal((X[:, j] - b["center"]) / b["scale"], b["alpha"], b["beta"], n)
        for j, (b, n) in enumerate(zip(bases, orders))
    ]
    return row_kron(blocks)


def match_collocation_design(X, bases):
    """Row order of ``X`` as the tensor collocation design, or None.

    Returns the index array ``perm`` such that ``X[perm]`` is the design of
    :func:`~sklearn_predmodels.surrogate._orthopoly.tensor_grid` (first input
    slowest) when the rows of ``X`` are exactly its points in any order.
    """
    n_rows = int(np.prod([b["nodes"].size for b in bases]))
    if X.shape[0] != n_rows:
        return None
    flat = np.zeros(X.shape[0], dtype=np.int64)
    for j, b in enumerate(bases):
        nodes = b["nodes"]
        k = np.abs(X[:, j, None] - nodes[None, :]).argmin(axis=1)
        if np.max(np.abs(X[:, j] - nodes[k])) > _DESIGN_TOL * b["scale"]:
            return None
        flat = flat * nodes.size + k
    perm = np.empty(n_rows, dtype=np.int64)
    if np.unique(flat).size != n_rows:
        return None
    perm[flat] = np.arange(n_rows)
    return perm


def collocation_coefficients(Y_design, bases):
    """``beta = K^{-1} y`` (5.11) at the tensor design, without forming ``K``.

    At Gauss nodes the one-dimensional matrices ``V_j[i, k] = g_k(x_i)`` satisfy
    ``V_j^T diag(w_j) V_j = I``, so ``V_j^{-1} = V_j^T diag(w_j)`` and the inverse
    of the Kronecker product ``K`` is applied one axis at a time, on blocks of
    output columns (the working memory stays about 32 MiB besides ``coef``).

    Parameters
    ----------
    Y_design : ndarray of shape (prod(N_j), n_outputs)
        Outputs at the design points, in design order.
    bases : list of dict
        From :func:`univariate_basis`.

    Returns
    -------
    coef : ndarray of shape (prod(N_j), n_outputs)
    """
    sizes = [b["nodes"].size for b in bases]
    n_terms, n_outputs = Y_design.shape
    inverses = []
    for b, n in zip(bases, sizes):
        V = eval_orthonormal(
            (b["nodes"] - b["center"]) / b["scale"], b["alpha"], b["beta"], n
        )
        inverses.append(V.T * b["weights"][None, :])
    coef = np.empty((n_terms, n_outputs))
    # blocks of output columns: ~32 MiB of work, or a sixteenth of coef when larger
    step = max(_block_size(2 * n_terms, n_outputs), -(-n_outputs // 16))
    for start in range(0, n_outputs, step):
        cols = slice(start, start + step)
        T = np.asarray(Y_design[:, cols], dtype=float)
        width = T.shape[1]
        before = 1
        for j, inverse in enumerate(inverses):
            # axis j of the (before, N_j, after) view, as one batched matmul
            T = np.matmul(inverse, T.reshape(before, sizes[j], -1))
            before *= sizes[j]
        coef[:, cols] = T.reshape(n_terms, width)
    return coef


def _block_size(bytes_per_item, n_items, itemsize=8):
    """Items per block so that a block holds at most ``_BLOCK_BYTES`` (at least 1)."""
    return int(max(1, min(n_items, _BLOCK_BYTES // max(itemsize * bytes_per_item, 1))))


def _design_blocks(X, bases, orders, min_rows=1):
    """Yield ``(rows, K[rows])``: the design matrix in blocks of ~32 MiB.

    ``min_rows`` raises the block height (BLAS-3 updates need a few thousand rows
    to run at full speed).
    """
    n_terms = int(np.prod(orders))
    step = max(_block_size(2 * n_terms, X.shape[0]), min(min_rows, X.shape[0]))
    for start in range(0, X.shape[0], step):
        rows = slice(start, start + step)
        yield rows, design_matrix(X[rows], bases, orders)


def least_squares_coefficients(X, Y, bases, orders):
    """Least-squares coefficients (5.5) from a design built block by block.

    With more samples than terms the Gram matrix ``K^T K`` and ``K^T Y`` are
    accumulated over blocks of rows (``K`` is never held whole), the Jacobi-scaled
    normal equations are solved by Cholesky and refined once with the residual
    (semi-normal equations: accurate to about ``cond(K) * eps`` while
    ``cond(K) < 1e6``; the basis is orthonormal for the input PDF, so samples
    drawn from it give ``K^T K / n ~ I``). With fewer samples than terms, or a
    Gram matrix too ill-conditioned for that, ``K`` is formed and solved by an
    SVD (LAPACK ``gelsd``, the minimum-norm solution).

    Returns
    -------
    coef : ndarray of shape (n_terms, n_outputs)
    rank : int
        Numerical rank of ``K`` (``n_terms`` on the normal-equation path).
    """
    n_samples = X.shape[0]
    n_terms = int(np.prod(orders))
    if n_samples > n_terms:
        coef = _normal_equations(X, Y, bases, orders)
        if coef is not None:
            return coef, n_terms
    check_memory(
        8.0 * n_samples * n_terms * 2,
        f"the ({n_samples}, {n_terms}) design matrix of the least-squares SVD fit",
        "lower the order or give fewer samples (or fit at collocation_points())",
    )
    K = design_matrix(X, bases, orders)
    # numerical rank as numpy.linalg.matrix_rank defines it: singular values
    # below max(n, p) * eps * s_max are zero. (LAPACK's default cutoff, eps *
    # s_max, sits at the rounding level of an exactly rank-deficient design,
    # so its rank would depend on the BLAS kernel.)
    cond = max(K.shape) * np.finfo(float).eps
    coef, _, rank, _ = linalg.lstsq(K, Y, cond=cond, lapack_driver="gelsd")
    return coef, int(rank)


def _upper_one_norm(upper):
    """1-norm of the symmetric matrix whose upper triangle ``upper`` holds (lower: 0)."""
    n = upper.shape[0]
    col = np.empty(n)
    row = np.zeros(n)
    step = _block_size(n, n)
    for start in range(0, n, step):
        block = np.abs(upper[:, start : start + step])
        col[start : start + step] = block.sum(axis=0)
        row += block.sum(axis=1)
    return float(np.max(col + row - np.abs(np.diag(upper))))


def _normal_equations(X, Y, bases, orders):
    """Chunked, refined normal-equation solution, or None when ill-conditioned."""
    n_terms = int(np.prod(orders))
    check_memory(
        8.0 * n_terms * (n_terms + 2 * Y.shape[1]),
        f"the ({n_terms}, {n_terms}) Gram matrix of the least-squares fit",
        "lower the order or the number of inputs, or fit at collocation_points() "
        "(which needs no Gram matrix)",
    )
    gram = np.zeros((n_terms, n_terms), order="F")
    rhs = np.zeros((n_terms, Y.shape[1]))
    for rows, K in _design_blocks(X, bases, orders, _GRAM_ROWS):
        # upper triangle of gram += K^T K (K.T is Fortran-ordered: no copy)
        gram = blas.dsyrk(1.0, K.T, beta=1.0, c=gram, trans=0, lower=0, overwrite_c=1)
        rhs += K.T @ Y[rows]
    diag = np.sqrt(np.diag(gram).copy())
    if not np.all(diag > 0):
        return None
    gram /= diag[:, None]
    gram /= diag[None, :]
    anorm = _upper_one_norm(gram)
    chol, info = lapack.dpotrf(gram, lower=0, clean=0, overwrite_a=1)
    if info != 0:
        return None
    rcond, info = lapack.dpocon(chol, anorm)
    if info != 0 or not rcond > _MIN_RCOND:
        return None

    def solve(b):
        return lapack.dpotrs(chol, b / diag[:, None], lower=0)[0] / diag[:, None]

    coef = solve(rhs)
    residual_rhs = np.zeros_like(rhs)
    for rows, K in _design_blocks(X, bases, orders, _GRAM_ROWS):
        residual_rhs += K.T @ (Y[rows] - K @ coef)
    return coef + solve(residual_rhs)


def multi_indices(orders):
    """Degrees ``(i_1, ..., i_d)`` of every tensor term (first input slowest)."""
    grids = np.meshgrid(*[np.arange(n) for n in orders], indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def sobol_from_coefficients(coef, indices):
    """Variance, first-order and total Sobol indices from orthonormal coefficients.

    With an orthonormal basis the variance of the expansion is the sum of the
    squared non-constant coefficients; the part that depends on input ``i`` only is
    the sum over the terms whose only non-zero degree is ``i`` (first order), and
    every term with a non-zero degree in ``i`` contributes to the total index.
    The sums run on each output's coefficients divided by their largest magnitude
    (no underflow or overflow in the squares) and on blocks of outputs.

    Returns
    -------
    variance : ndarray of shape (n_outputs,)
    first_order, total : ndarray of shape (n_inputs, n_outputs)
        NaN for an output with zero variance (below ``1e-24`` times the sum of its
        squared coefficients, i.e. rounding noise of a constant output).
    """
    n_terms, n_outputs = coef.shape
    nonconst = indices.sum(axis=1) > 0
    active = indices > 0
    only = (active & (active.sum(axis=1, keepdims=True) == 1)).T.astype(float)
    active = active.T.astype(float)
    variance = np.empty(n_outputs)
    first = np.empty((indices.shape[1], n_outputs))
    total = np.empty((indices.shape[1], n_outputs))
    step = _block_size(2 * n_terms, n_outputs)
    for start in range(0, n_outputs, step):
        cols = slice(start, start + step)
        c = coef[:, cols]
        top = np.max(np.abs(c), axis=0)
        top = np.where(top > 0, top, 1.0)
        sq = (c / top) ** 2
        var = sq[nonconst].sum(axis=0)
        var = np.where(var > _ZERO_VARIANCE * sq.sum(axis=0), var, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(var > 0, 1.0 / var, np.nan)
        first[:, cols] = (only @ sq) * scale
        total[:, cols] = (active @ sq) * scale
        variance[cols] = var * top**2
    return variance, first, total


class _RowsOf:
    """``Y[perm]`` read one block of columns at a time (no full permuted copy)."""

    def __init__(self, Y, perm):
        self.Y, self.perm = Y, perm
        self.shape = (perm.size, Y.shape[1])

    def __getitem__(self, key):
        _, cols = key
        return self.Y[self.perm, cols]


def _check_y_scale(Y):
    """Refuse outputs whose variance (the square of their scale) float64 cannot hold."""
    top = np.max(np.abs(Y), axis=0) if Y.size else np.zeros(Y.shape[1])
    bad = (top > _Y_MAX_ABS) | ((top > 0) & (top < _Y_MIN_ABS))
    if np.any(bad):
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"y (output {j}) has magnitude {top[j]:.3g}, outside [{_Y_MIN_ABS:g}, "
            f"{_Y_MAX_ABS:g}]: the variance of the expansion (the square of that "
            "scale) would overflow or underflow float64. Rescale y (e.g. divide it "
            "by a power of ten) and scale the predictions back."
        )


class PCMSurrogate(DocLinkMixin, RegressorMixin, BaseEstimator):
    """Probabilistic collocation (polynomial chaos) surrogate of a simulator.

    Approximates a costly model ``y = eta(gamma)`` ([1]_ eq. (5.2)) by a
    tensor-product expansion in polynomials orthonormal with respect to the input
    PDFs ([1]_ eq. (5.12)),

    ``eta*(gamma) = sum_{i_1..i_d < N} beta_{i_1..i_d} g_{i_1}^{[1]}(gamma_1) ...
    g_{i_d}^{[d]}(gamma_d)``,

    with the basis built by the Stieltjes recursion of [1]_ Algorithm 3 and the
    collocation points (the zeros of ``g_N``, [1]_ Theorem 1 and Corollary 2) by
    the Golub-Welsch eigenvalue method. Fitted at the collocation design it
    interpolates, ``beta = K^{-1} y`` (5.11); fitted elsewhere it is the least-
    squares projection (5.5). ``y`` may have many outputs (a 221-site maximum-
    diameter curve): ``beta`` is then a matrix, one column per output.

    Parameters
    ----------
    distributions : list of scipy.stats frozen continuous distributions or None, \
            default=None
        The PDF ``pi`` of each input, e.g. ``[stats.uniform(0, 1), stats.norm(2, 1)]``.
        None means a uniform distribution over the range of each column of the
        training ``X`` (a column with a single value gets a unit-width range).
        An input needs finite moments up to degree ``2 N - 1``; a heavier-tailed
        one (Cauchy, Student t with few degrees of freedom) raises a ValueError.
    order : int or list of int, default=3
        Number ``N`` of collocation points per input (the same for all, or one per
        input); the expansion uses degrees ``0 .. N - 1`` in each input, so it has
        ``prod(N)`` terms and the collocation design has ``prod(N)`` points.
    verbose : int, default=0
        ``1``: one line per fit stage (the design, the solver, the moments) through
        the ``"sklearn_predmodels"`` logger (printed when logging is not configured).

    Attributes
    ----------
    distributions_ : list of frozen distributions
        The input PDFs used.
    orders_ : ndarray of shape (`n_features_in_`,)
        ``N`` for each input.
    multi_indices_ : ndarray of shape (n_terms, `n_features_in_`)
        Degrees of every term, first input slowest.
    coef_ : ndarray of shape (n_terms, n_outputs)
        The coefficients ``beta`` of the orthonormal expansion.
    mean_ : float or ndarray of shape (n_outputs,)
        Mean of the expansion under the input PDFs (the constant coefficient).
    variance_ : float or ndarray of shape (n_outputs,)
        Its variance (the sum of the other squared coefficients).
    fit_method_ : {"collocation", "least_squares"}
        ``"collocation"`` when ``X`` was the collocation design (exact
        interpolation), else ``"least_squares"``.
    n_features_in_ : int
        Number of inputs seen during ``fit``.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen during ``fit``, when X has string column names.

    See Also
    --------
    sklearn.preprocessing.PolynomialFeatures : monomial features for a
        least-squares polynomial fit (not orthogonal for the input PDF).
    sklearn_predmodels.datasets.simulate_mdc_growth : the growth-and-remodeling
        simulator that [1]_ approximates with this surrogate.

    Notes
    -----
    **Basis.** For each input the recursion of Algorithm 3 (steps 1-5),
    ``G_i = x g_{i-1} - <x g_{i-1}, g_{i-1}> g_{i-1} - ||G_{i-1}|| g_{i-2}``,
    ``g_i = G_i / ||G_i||``, runs on a double-exponential quadrature of the PDF
    with a few thousand nodes, on the standardised variable
    ``(x - median) / IQR-scale``: the inner products are exact to rounding for
    every polynomial degree used, whatever the distribution (bounded, half-line or
    real line; endpoint singularities of the beta family included). The Gauss
    nodes it gives agree with Gauss-Legendre, Gauss-Hermite, Gauss-Jacobi and
    Gauss-Laguerre nodes to rounding. (Algorithm 3, step 6, writes the zeros of
    ``g_{N+1}`` as the N points; N points are the zeros of ``g_N``, which is what
    its step 7 and Part 4 use.)

    **Coefficients.** At the collocation design ``K`` is a Kronecker product of
    one-dimensional matrices whose inverses are ``V_j^T diag(w_j)`` (discrete
    orthonormality at Gauss nodes), so (5.11) costs ``O(prod(N) sum(N) n_outputs)``
    and ``K`` is never formed or inverted. Anywhere else the coefficients solve
    the least-squares problem (5.5): with more samples than terms by the
    Jacobi-scaled normal equations, ``K^T K`` and ``K^T y`` accumulated over
    blocks of rows of ``K`` (never formed whole), Cholesky and one step of
    refinement with the residual; with fewer samples than terms, or a
    Gram matrix with a reciprocal condition number below 1e-12, by an SVD of
    ``K`` (LAPACK ``gelsd``), and with fewer independent samples than terms an
    ``UnderdeterminedFitWarning`` (a ``UserWarning``) is raised and the minimum-norm solution
    kept.

    **Limits.** At most 1,000,000 tensor terms. Working memory is bounded by
    blocks of ~32 MiB (of design rows, or of output columns; at least 32 rows
    per predict block): besides ``X``, ``y`` and the output, fitting needs the
    ``(n_terms, n_outputs)`` coefficients and, for least squares with more
    samples than terms, the ``(n_terms, n_terms)`` Gram matrix. Both are
    estimated first and refused above the memory budget
    (:func:`sklearn_predmodels.utils.memory_budget`, 4 GiB by default) with a
    :class:`~sklearn_predmodels.utils.MemoryBudgetError`. The fit is scale-free in ``X`` (every input is
    standardised; columns at 1e-300 or 1e300 give the same expansion) and in
    ``y`` within ``1e-150 <= max |y| <= 1e150`` per output, outside which the
    variance (the square of that scale) is not a normal float64 and a
    ValueError naming ``y`` is raised.

    **Moments and sensitivity.** Orthonormality makes the mean the constant
    coefficient, the variance the sum of the other squared coefficients, and the
    first-order and total Sobol indices sums of squared coefficients over the
    corresponding terms (:meth:`sobol_indices`); no sampling is needed.

    Sample weights: ``fit`` takes no ``sample_weight``. A collocation fit is
    exact at the quadrature nodes, whose weights are set by the input
    distributions ([1]_ section 5.3); least-squares designs could weight the normal
    equations; not implemented.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 5, section 5.3 (eqs. (5.2)-(5.12), Theorem 1,
       Corollary 2, Favard's theorem (5.10)) and Algorithm 3.
    .. [2] G. H. Golub and J. H. Welsch (1969), Calculation of Gauss quadrature
       rules.
    .. [3] B. Sudret (2008), Global sensitivity analysis using polynomial chaos
       expansions.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import stats
    >>> from sklearn_predmodels.surrogate import PCMSurrogate
    >>> pcm = PCMSurrogate([stats.uniform(-1, 2), stats.norm(0, 1)], order=4)
    >>> X = pcm.collocation_points()
    >>> X.shape
    (16, 2)
    >>> y = 1 + X[:, 0] + X[:, 0] * X[:, 1] ** 2
    >>> pcm = pcm.fit(X, y)
    >>> round(float(pcm.mean_), 12), round(float(pcm.variance_), 12)
    (1.0, 2.0)
    >>> float(np.round(pcm.predict([[0.5, 2.0]])[0], 12))
    3.5
    """

    _parameter_constraints: dict = {
        "distributions": [list, tuple, None],
        "order": [Interval(Integral, 1, None, closed="left"), list, tuple, np.ndarray],
        "verbose": ["verbose"],
    }

    def __init__(self, distributions=None, *, order=3, verbose=0):
        self.distributions = distributions
        self.order = order
        self.verbose = verbose

    # ------------------------------------------------------------------ #
    # set-up                                                               #
    # ------------------------------------------------------------------ #

    def _checked_distributions(self, n_features=None):
        dists = list(self.distributions)
        if not dists:
            raise ValueError("distributions must hold at least one distribution.")
        for dist in dists:
            if not isinstance(dist, stats.distributions.rv_frozen) or not isinstance(
                dist.dist, stats.rv_continuous
            ):
                raise TypeError(
                    "each entry of distributions must be a frozen scipy.stats "
                    f"continuous distribution such as stats.uniform(0, 1); got {dist!r}."
                )
        if n_features is not None and len(dists) != n_features:
            raise ValueError(
                f"X has {n_features} features but distributions has {len(dists)} "
                "entries: give one distribution per input."
            )
        return dists

    def _checked_orders(self, n_inputs):
        order = self.order
        if (
            isinstance(order, (bool, np.bool_))
            or (isinstance(order, np.ndarray) and order.dtype == bool)
            or (
                isinstance(order, (list, tuple))
                and any(isinstance(o, (bool, np.bool_)) for o in order)
            )
        ):
            raise TypeError(
                f"order must be an int or hold ints, not bools; got {self.order!r}."
            )
        if isinstance(self.order, Integral):
            orders = np.full(n_inputs, int(self.order))
        else:
            orders = np.asarray(self.order)
            if orders.ndim != 1 or orders.size != n_inputs:
                raise ValueError(
                    f"order must be an int or hold one int per input ({n_inputs}); "
                    f"got {self.order!r}."
                )
            if not np.issubdtype(orders.dtype, np.integer) or np.any(orders < 1):
                raise ValueError(
                    f"every order must be an integer >= 1; got {self.order!r}."
                )
            orders = orders.astype(int)
        return orders

    def _check_size(self, orders):
        n_terms = float(np.prod(orders.astype(float)))
        if n_terms > _MAX_TERMS:
            raise ValueError(
                f"order={self.order!r} over {orders.size} inputs gives {n_terms:.3g} "
                f"tensor terms (more than {_MAX_TERMS:,}); lower the order or the "
                "number of inputs."
            )
        return int(n_terms)

    def _fit_distributions(self, X):
        """The input PDFs: ``distributions``, or uniform over each column's range."""
        if self.distributions is not None:
            return self._checked_distributions(X.shape[1])
        dists = []
        for j in range(X.shape[1]):
            lo, hi = float(X[:, j].min()), float(X[:, j].max())
            if not hi > lo:
                half = 0.5 * max(1.0, abs(lo) * 1e-8)
                lo, hi = lo - half, lo + half
            if not np.isfinite(hi - lo):
                raise ValueError(
                    f"column {j} of X spans [{lo:.3g}, {hi:.3g}], a range beyond "
                    "float64 (distributions=None fits a uniform PDF over it): rescale "
                    "X or pass distributions."
                )
            dists.append(stats.uniform(lo, hi - lo))
        return dists

    def _bases(self, dists, orders):
        return [univariate_basis(d, int(n)) for d, n in zip(dists, orders)]

    def collocation_points(self, return_weights=False):
        """Tensor-product collocation design (Algorithm 3, Part 1, step 8).

        Needs ``distributions`` (or a model fitted with ``distributions=None``,
        whose fitted ranges are used); always follows the current ``order``. The
        first input varies slowest; run the simulator at these rows and pass them to :meth:`fit`.

        Parameters
        ----------
        return_weights : bool, default=False
            Also return the product Gauss weights (they sum to one).

        Returns
        -------
        points : ndarray of shape (prod(N_j), n_inputs)
        weights : ndarray of shape (prod(N_j),)
            Only when ``return_weights`` is True.
        """
        # built from the current parameters (a set_params after fit counts); a
        # model fitted with distributions=None uses the ranges it fitted
        if self.distributions is None and not hasattr(self, "distributions_"):
            raise ValueError(
                "collocation_points needs the input distributions: set "
                "distributions=[...] (or fit the model first)."
            )
        self._validate_params()
        if self.distributions is None:
            dists = list(self.distributions_)
        else:
            dists = self._checked_distributions()
        orders = self._checked_orders(len(dists))
        self._check_size(orders)
        bases = self._bases(dists, orders)
        points, weights = tensor_grid(
            [b["nodes"] for b in bases], [b["weights"] for b in bases]
        )
        return (points, weights) if return_weights else points

    # ------------------------------------------------------------------ #
    # fit / predict                                                        #
    # ------------------------------------------------------------------ #

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Fit the expansion coefficients.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_inputs)
            Input parameter sets; exactly the :meth:`collocation_points` (in any
            row order) for the collocation solution (5.11), any other sets for a
            least-squares fit.
        y : array-like of shape (n_samples,) or (n_samples, n_outputs)
            Simulator outputs (e.g. a flattened curve per row).

        Returns
        -------
        self : object
            Fitted estimator.
        """
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True)
        Y = np.asarray(y.reshape(y.shape[0], -1), dtype=float)
        _check_y_scale(Y)
        n_samples, n_features = X.shape
        dists = self._fit_distributions(X)
        orders = self._checked_orders(n_features)
        n_terms = self._check_size(orders)
        check_memory(
            8.0 * n_terms * Y.shape[1],
            f"the ({n_terms}, {Y.shape[1]}) coefficient matrix "
            f"(order={self.order!r}, {Y.shape[1]} outputs)",
            "lower the order or the number of outputs (e.g. fit the outputs in groups)",
        )
        bases = self._bases(dists, orders)
        report = VerboseReporter(type(self).__name__, self.verbose)
        report(
            f"{n_samples} samples x {Y.shape[1]} outputs, {n_features} inputs, "
            f"{n_terms} polynomial terms (orders {orders.tolist()})"
        )

        _check_within_reach(X, bases, orders)
        perm = match_collocation_design(X, bases)
        if perm is not None:
            coef = collocation_coefficients(_RowsOf(Y, perm), bases)
            method = "collocation"
        else:
            coef, rank = least_squares_coefficients(X, Y, bases, orders)
            if rank < n_terms:
                warnings.warn(
                    f"PCMSurrogate.fit: {n_samples} samples give rank {rank} < "
                    f"{n_terms} polynomial terms (order={self.order!r}); the least-"
                    "squares problem is under-determined and the minimum-norm "
                    "coefficients are used. Fit at collocation_points() or give at "
                    "least as many well-spread samples as terms.",
                    UnderdeterminedFitWarning,
                    stacklevel=4,  # past the fit_context wrapper
                )
            method = "least_squares"
        report(f"coefficients by {method.replace('_', ' ')}")

        indices = multi_indices(orders)
        variance, _, _ = sobol_from_coefficients(coef, indices)
        self.distributions_ = dists
        self.orders_ = orders
        self.bases_ = bases
        self.multi_indices_ = indices
        self.coef_ = coef
        self.fit_method_ = method
        self._y_1d = y.ndim == 1
        self.mean_ = float(coef[0, 0]) if self._y_1d else coef[0].copy()
        self.variance_ = float(variance[0]) if self._y_1d else variance
        return self

    def predict(self, X):
        """Evaluate the surrogate (eq. (5.12) of the dissertation).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_inputs)

        Returns
        -------
        y : ndarray of shape (n_samples,) or (n_samples, n_outputs)

        Raises
        ------
        ValueError
            Naming the row of ``X`` where the expansion is not representable in
            float64 (far outside the input distributions).
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        n_outputs = self.coef_.shape[1]
        check_memory(
            8.0 * X.shape[0] * n_outputs,
            f"the ({X.shape[0]}, {n_outputs}) prediction",
            "predict fewer rows at a time",
        )
        out = np.empty((X.shape[0], n_outputs))
        # at least 32 rows per block: each block reads all of coef_ once
        with np.errstate(over="ignore", invalid="ignore"):
            for rows, K in _design_blocks(X, self.bases_, self.orders_, 32):
                # as coef^T K^T: for short, wide blocks of K, OpenBLAS runs this
                # product faster than K @ coef
                out[rows] = (self.coef_.T @ K.T).T
        if not np.all(np.isfinite(out)):
            row = int(np.flatnonzero(~np.all(np.isfinite(out), axis=1))[0])
            raise ValueError(
                f"X[{row}] lies so far outside the input distributions that the "
                "polynomial expansion there is not representable in float64; the "
                "surrogate holds on the support of distributions_."
            )
        return out[:, 0] if self._y_1d else out

    def sobol_indices(self):
        """First-order and total Sobol indices of each input, from the coefficients.

        Returns
        -------
        first_order : ndarray of shape (n_inputs,) or (n_inputs, n_outputs)
        total : ndarray of shape (n_inputs,) or (n_inputs, n_outputs)
            NaN for an output with zero variance.
        """
        check_is_fitted(self)
        _, first, total = sobol_from_coefficients(self.coef_, self.multi_indices_)
        if self._y_1d:
            return first[:, 0], total[:, 0]
        return first, total

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.single_output = True
        tags.target_tags.multi_output = True
        return tags
