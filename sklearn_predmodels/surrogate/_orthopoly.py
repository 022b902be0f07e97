"""Orthonormal polynomials of an arbitrary input PDF (dissertation Algorithm 3, Part 1).

Pure functions on arrays behind :class:`~sklearn_predmodels.PCMSurrogate`:

* :func:`pdf_quadrature` -- a high-order quadrature rule for the measure
  ``pi(x) dx`` of a frozen :mod:`scipy.stats` distribution (double-exponential
  substitution, so endpoint singularities and infinite tails are integrated to
  near machine precision);
* :func:`stieltjes` -- the recursion of the dissertation's Algorithm 3 (steps 1-5) run on that
  discrete measure, returning the recurrence coefficients of the orthonormal
  polynomials ``g_0 = 1, g_1, ...``;
* :func:`golub_welsch` -- the zeros of ``g_N`` (the collocation points, the
  dissertation's Theorem 1 / Corollary 2) and the Gauss weights, as the eigenvalues and the first
  eigenvector components of the Jacobi matrix;
* :func:`eval_orthonormal` -- ``g_0 .. g_{N-1}`` at any points by the three-term
  recurrence (5.10);
* :func:`tensor_grid` -- the tensor-product design of Algorithm 3, step 8.

Every rule works on the standardised variable ``z = (x - center) / scale`` so the
recursion stays well conditioned whatever the location and scale of the input.
"""

import numpy as np
from scipy import stats
from scipy.linalg import eigh_tridiagonal
from scipy.special import betaln

# double-exponential quadrature: step h and half-range of the substitution
# variable. 1/256 keeps Gauss nodes exact to rounding up to order 60 even on
# the real line (sinh-sinh spreads the nodes thinly in the tails).
_DE_STEP = 1.0 / 256.0
_DE_HALF_RANGE = 6.0


def _frozen_info(dist):
    """Return ``(lower, upper, center, scale)`` of a frozen continuous distribution."""
    if not (hasattr(dist, "dist") and hasattr(dist, "support")):
        raise TypeError(
            "each distribution must be a frozen scipy.stats continuous distribution "
            f"(e.g. scipy.stats.uniform(0, 1)); got {dist!r}."
        )
    if not isinstance(dist.dist, stats.rv_continuous):
        raise TypeError(
            f"distribution {dist.dist.name!r} is not continuous; PCMSurrogate needs "
            "a continuous input PDF."
        )
    lower, upper = (float(v) for v in dist.support())
    center = float(dist.median())
    # a robust scale: the interquartile range (exists for every distribution)
    q1, q3 = (float(v) for v in dist.ppf([0.25, 0.75]))
    scale = (q3 - q1) / 1.3489795003921634
    if not (np.isfinite(center) and np.isfinite(scale) and scale > 0):
        raise ValueError(
            f"distribution {dist.dist.name!r} has no usable location/scale."
        )
    if scale < np.finfo(float).tiny:
        raise ValueError(
            f"distribution {dist.dist.name!r} has a spread of {scale:.3g}, below "
            f"the smallest normal float64 ({np.finfo(float).tiny:.3g}): its nodes "
            "and weights would lose their precision; rescale the input."
        )
    return lower, upper, center, scale


def _beta_pdf_from_gaps(dist, gap_lo, gap_hi):
    """Beta PDF evaluated from the distances to both ends (no cancellation)."""
    shapes, _, _ = dist.dist._parse_args(*dist.args, **dist.kwds)
    a, b = float(shapes[0]), float(shapes[1])
    lower, upper = (float(v) for v in dist.support())
    width = upper - lower
    u, v = gap_lo / width, gap_hi / width
    with np.errstate(divide="ignore"):
        log_pdf = (
            (a - 1) * np.log(u) + (b - 1) * np.log(v) - betaln(a, b) - np.log(width)
        )
    return np.exp(log_pdf)


def pdf_quadrature(dist):
    """Quadrature rule for the measure ``pi(z) dz`` of a standardised input.

    The integral over the support is mapped by a double-exponential substitution
    (tanh-sinh on a bounded support, exp-sinh on a half line, sinh-sinh on the real
    line) and summed with a fine trapezoidal rule, which converges exponentially
    for analytic integrands even with algebraic endpoint singularities.

    Parameters
    ----------
    dist : scipy.stats frozen continuous distribution
        The input PDF ``pi``.

    Returns
    -------
    z : ndarray of shape (n_nodes,)
        Nodes of the standardised variable ``z = (x - center) / scale``.
    w : ndarray of shape (n_nodes,)
        Positive weights, normalised to sum to one (the PDF integrates to one).
    center, scale : float
        The standardisation used (median and interquartile scale of ``dist``).
    """
    lower, upper, center, scale = _frozen_info(dist)
    t = np.arange(-_DE_HALF_RANGE, _DE_HALF_RANGE + 0.5 * _DE_STEP, _DE_STEP)
    u = 0.5 * np.pi * np.sinh(t)
    du = 0.5 * np.pi * np.cosh(t)
    is_beta = getattr(dist.dist, "name", "") == "beta"
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        if np.isfinite(lower) and np.isfinite(upper):
            half = 0.5 * (upper - lower)
            # distances to both ends computed without cancellation
            gap_lo = 2.0 * half / (1.0 + np.exp(-2.0 * u))
            gap_hi = 2.0 * half / (1.0 + np.exp(2.0 * u))
            x = np.where(u < 0, lower + gap_lo, upper - gap_hi)
            dx = half * du / np.cosh(u) ** 2
            if is_beta:
                pdf = _beta_pdf_from_gaps(dist, gap_lo, gap_hi)
            else:
                pdf = dist.pdf(x)
                pdf = np.where((gap_lo > 0) & (gap_hi > 0), pdf, 0.0)
        elif np.isfinite(lower):
            x = lower + scale * np.exp(u)
            dx = scale * np.exp(u) * du
            pdf = dist.pdf(x)
        elif np.isfinite(upper):
            x = upper - scale * np.exp(u)
            dx = scale * np.exp(u) * du
            pdf = dist.pdf(x)
        else:
            x = center + scale * np.sinh(u)
            dx = scale * np.cosh(u) * du
            pdf = dist.pdf(x)
        w = pdf * dx * _DE_STEP
    keep = np.isfinite(w) & np.isfinite(x) & (w > 0)
    x, w = x[keep], w[keep]
    if x.size < 8 or not np.isfinite(w.sum()) or w.sum() <= 0:
        raise ValueError(
            f"could not build a quadrature of the PDF of {dist.dist.name!r}."
        )
    w = w / w.sum()
    return (x - center) / scale, w, center, scale


def stieltjes(z, w, n):
    """Recurrence coefficients of the orthonormal polynomials of a discrete measure.

    [1]_ Algorithm 3, steps 1-5: with ``g_{-1} = 0`` and ``g_0 = 1``,
    ``G_i = z g_{i-1} - <z g_{i-1}, g_{i-1}> g_{i-1} - ||G_{i-1}|| g_{i-2}`` and
    ``g_i = G_i / ||G_i||``, inner products taken with the quadrature ``(z, w)``.

    Parameters
    ----------
    z, w : ndarray of shape (n_nodes,)
        Quadrature nodes and weights (weights sum to one).
    n : int
        Number of recurrence steps.

    Returns
    -------
    alpha : ndarray of shape (n,)
        ``alpha[k] = <z g_k, g_k>``.
    beta : ndarray of shape (n,)
        ``beta[k] = ||G_k||``, with ``beta[0] = 1`` (the mass of the measure);
        so ``beta[k+1] g_{k+1} = (z - alpha[k]) g_k - beta[k] g_{k-1}``.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, section 5.3.
    """
    alpha = np.empty(n)
    beta = np.empty(n)
    g_prev = np.zeros_like(z)
    g = np.ones_like(z)
    beta[0] = np.sqrt(w.sum())
    for k in range(n):
        alpha[k] = np.sum(w * z * g * g)
        if k + 1 == n:
            break
        G = (z - alpha[k]) * g - beta[k] * g_prev if k > 0 else (z - alpha[k]) * g
        norm = np.sqrt(np.sum(w * G * G))
        if not norm > 0:
            raise ValueError(
                f"the quadrature of the PDF supports only {k + 1} orthogonal "
                "polynomials; lower the order."
            )
        beta[k + 1] = norm
        g_prev, g = g, G / norm
    return alpha, beta


def golub_welsch(alpha, beta):
    """Gauss nodes and weights from recurrence coefficients (Golub-Welsch).

    The zeros of ``g_N`` are the eigenvalues of the symmetric tridiagonal Jacobi
    matrix with diagonal ``alpha[:N]`` and off-diagonal ``beta[1:N]``; the weights
    are the squared first components of its normalised eigenvectors.

    Returns
    -------
    nodes : ndarray of shape (N,)
        Increasing.
    weights : ndarray of shape (N,)
        Positive, summing to one.
    """
    n = len(alpha)
    if n == 1:
        return alpha.copy(), np.ones(1)
    nodes, vectors = eigh_tridiagonal(alpha, beta[1:n])
    weights = vectors[0] ** 2
    return nodes, weights / weights.sum()


def eval_orthonormal(z, alpha, beta, n):
    """Values of ``g_0, ..., g_{n-1}`` at ``z`` by the recurrence (5.10).

    Parameters
    ----------
    z : ndarray of shape (n_points,)
    alpha, beta : ndarray
        Recurrence coefficients from :func:`stieltjes` (at least ``n`` of each).
    n : int

    Returns
    -------
    G : ndarray of shape (n_points, n)
    """
    z = np.asarray(z, dtype=float)
    G = np.empty((z.shape[0], n))
    G[:, 0] = 1.0
    if n > 1:
        G[:, 1] = (z - alpha[0]) / beta[1]
    for k in range(1, n - 1):
        G[:, k + 1] = ((z - alpha[k]) * G[:, k] - beta[k] * G[:, k - 1]) / beta[k + 1]
    return G


def tensor_grid(nodes_1d, weights_1d):
    """Tensor-product design of Algorithm 3, step 8 (first input varies slowest).

    Returns
    -------
    points : ndarray of shape (prod(N_j), d)
    weights : ndarray of shape (prod(N_j),)
    """
    mesh = np.meshgrid(*nodes_1d, indexing="ij")
    points = np.stack([m.ravel() for m in mesh], axis=1)
    wmesh = np.meshgrid(*weights_1d, indexing="ij")
    weights = np.prod(np.stack([m.ravel() for m in wmesh], axis=1), axis=1)
    return points, weights


def row_kron(blocks):
    """Row-wise Kronecker product: ``out[i] = kron(blocks[0][i], blocks[1][i], ...)``."""
    out = blocks[0]
    for B in blocks[1:]:
        out = (out[:, :, None] * B[:, None, :]).reshape(out.shape[0], -1)
    return out
