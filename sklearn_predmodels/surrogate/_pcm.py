"""Probabilistic collocation method (seed section 5.3, Algorithm 3, eqs. (5.2)-(5.12))."""

import warnings
from numbers import Integral

import numpy as np
from scipy import linalg, stats
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted, validate_data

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
# rows of the design matrix evaluated per block in predict (bounds the memory)
_PREDICT_BLOCK = 4096
# a tensor expansion with more terms than this is refused (memory and time)
_MAX_TERMS = 1_000_000
# share of a moment carried by the outermost quadrature nodes above which the
# moment is taken not to exist (heavy tails: Cauchy, Student t with few dof)
_TAIL_SHARE = 1e-8
# a variance below this share of the squared coefficients is rounding: zero
_ZERO_VARIANCE = 1e-24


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
    of the Kronecker product ``K`` is applied one axis at a time.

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
    T = Y_design.reshape(*sizes, Y_design.shape[1])
    for j, b in enumerate(bases):
        n = sizes[j]
        V = eval_orthonormal(
            (b["nodes"] - b["center"]) / b["scale"], b["alpha"], b["beta"], n
        )
        inverse = V.T * b["weights"][None, :]
        T = np.moveaxis(np.tensordot(inverse, T, axes=([1], [j])), 0, j)
    return T.reshape(-1, Y_design.shape[1])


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

    Returns
    -------
    variance : ndarray of shape (n_outputs,)
    first_order, total : ndarray of shape (n_inputs, n_outputs)
        NaN for an output with zero variance (below ``1e-24`` times the sum of its
        squared coefficients, i.e. rounding noise of a constant output).
    """
    sq = coef**2
    nonconst = indices.sum(axis=1) > 0
    variance = sq[nonconst].sum(axis=0)
    variance = np.where(variance > _ZERO_VARIANCE * sq.sum(axis=0), variance, 0.0)
    active = indices > 0
    only = active & (active.sum(axis=1, keepdims=True) == 1)
    first = only.T.astype(float) @ sq
    total = active.T.astype(float) @ sq
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(variance > 0, 1.0 / variance, np.nan)
    return variance, first * scale, total * scale


class PCMSurrogate(RegressorMixin, BaseEstimator):
    """Probabilistic collocation (polynomial chaos) surrogate of a simulator.

    Approximates a costly model ``y = eta(gamma)`` (seed eq. (5.2)) by a
    tensor-product expansion in polynomials orthonormal with respect to the input
    PDFs (seed eq. (5.12)),

    ``eta*(gamma) = sum_{i_1..i_d < N} beta_{i_1..i_d} g_{i_1}^{[1]}(gamma_1) ...
    g_{i_d}^{[d]}(gamma_d)``,

    with the basis built by the Stieltjes recursion of seed Algorithm 3 and the
    collocation points (the zeros of ``g_N``, seed Theorem 1 and Corollary 2) by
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
        simulator the seed approximates with this surrogate.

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
    Gauss-Laguerre nodes to ~1e-14. (Algorithm 3, step 6, writes the zeros of
    ``g_{N+1}`` as the N points; N points are the zeros of ``g_N``, which is what
    its step 7 and Part 4 use.)

    **Coefficients.** At the collocation design ``K`` is a Kronecker product of
    one-dimensional matrices whose inverses are ``V_j^T diag(w_j)`` (discrete
    orthonormality at Gauss nodes), so (5.11) costs ``O(prod(N) sum(N) n_outputs)``
    and ``K`` is never formed or inverted. Anywhere else the coefficients solve
    the least-squares problem by an SVD; with fewer independent samples than terms
    an :class:`UnderdeterminedFitWarning` is raised and the minimum-norm solution
    kept.

    **Moments and sensitivity.** Orthonormality makes the mean the constant
    coefficient, the variance the sum of the other squared coefficients, and the
    first-order and total Sobol indices sums of squared coefficients over the
    corresponding terms (:meth:`sobol_indices`); no sampling is needed.

    References
    ----------
    Seed dissertation, chapter 5, section 5.3 (eqs. (5.2)-(5.12), Theorem 1,
    Corollary 2, Favard's theorem (5.10)) and Algorithm 3. Golub, G. H. and
    Welsch, J. H. (1969), Calculation of Gauss quadrature rules. Sudret, B. (2008),
    Global sensitivity analysis using polynomial chaos expansions.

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
    }

    def __init__(self, distributions=None, *, order=3):
        self.distributions = distributions
        self.order = order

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

    @_fit_context(prefer_skip_nested_validation=True)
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
        Y = y.reshape(y.shape[0], -1).astype(float)
        n_samples, n_features = X.shape
        if self.distributions is None:
            dists = []
            for j in range(n_features):
                lo, hi = float(X[:, j].min()), float(X[:, j].max())
                if not hi > lo:
                    lo, hi = lo - 0.5, lo + 0.5
                dists.append(stats.uniform(lo, hi - lo))
        else:
            dists = self._checked_distributions(n_features)
        orders = self._checked_orders(n_features)
        n_terms = self._check_size(orders)
        bases = self._bases(dists, orders)

        perm = match_collocation_design(X, bases)
        if perm is not None:
            coef = collocation_coefficients(Y[perm], bases)
            method = "collocation"
        else:
            K = design_matrix(X, bases, orders)
            coef, _, rank, _ = linalg.lstsq(K, Y, lapack_driver="gelsd")
            if rank < n_terms:
                warnings.warn(
                    f"PCMSurrogate.fit: {n_samples} samples give rank {rank} < "
                    f"{n_terms} polynomial terms (order={self.order!r}); the least-"
                    "squares problem is under-determined and the minimum-norm "
                    "coefficients are used. Fit at collocation_points() or give at "
                    "least as many well-spread samples as terms.",
                    UnderdeterminedFitWarning,
                    stacklevel=3,  # past sklearn's _fit_context wrapper
                )
            method = "least_squares"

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
        """Evaluate the surrogate (seed eq. (5.12)).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_inputs)

        Returns
        -------
        y : ndarray of shape (n_samples,) or (n_samples, n_outputs)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        out = np.empty((X.shape[0], self.coef_.shape[1]))
        for start in range(0, X.shape[0], _PREDICT_BLOCK):
            rows = slice(start, start + _PREDICT_BLOCK)
            out[rows] = design_matrix(X[rows], self.bases_, self.orders_) @ self.coef_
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
