"""Orthonormal polynomials, Gauss rules and tensor designs (dissertation Algorithm 3, Part 1).

Ground truths (../shared/REFERENCE.md): Gauss-Legendre, probabilists' Gauss-Hermite,
Gauss-Jacobi and generalised Gauss-Laguerre rules from scipy.special, and the
closed-form recurrence coefficients of the Legendre and Hermite families.
"""

import math

import numpy as np
import pytest
from scipy import special, stats

from sklearn_predmodels.surrogate._orthopoly import (
    eval_orthonormal,
    golub_welsch,
    pdf_quadrature,
    row_kron,
    stieltjes,
    tensor_grid,
)


def _gauss(dist, n):
    z, w, center, scale = pdf_quadrature(dist)
    alpha, beta = stieltjes(z, w, n)
    nodes, weights = golub_welsch(alpha, beta)
    return center + scale * nodes, weights


def test_uniform_three_point_rule_literal_values():
    nodes, weights = _gauss(stats.uniform(-1, 2), 3)
    np.testing.assert_allclose(
        nodes, [-0.774596669241483, 0.0, 0.774596669241483], atol=1e-14
    )
    np.testing.assert_allclose(weights, [5 / 18, 8 / 18, 5 / 18], atol=1e-14)


@pytest.mark.parametrize("n", [1, 2, 5, 10, 20, 40])
@pytest.mark.parametrize("lo, hi", [(-1.0, 1.0), (3.0, 8.0), (-np.pi, np.pi)])
def test_uniform_nodes_are_gauss_legendre(n, lo, hi):
    nodes, weights = _gauss(stats.uniform(lo, hi - lo), n)
    t, v = special.roots_legendre(n)
    np.testing.assert_allclose(nodes, lo + (hi - lo) * (t + 1) / 2, rtol=0, atol=1e-10)
    np.testing.assert_allclose(weights, v / 2, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 5, 10, 20, 40, 60])
@pytest.mark.parametrize("loc, scale", [(0.0, 1.0), (2.5, 0.3)])
def test_normal_nodes_are_probabilists_gauss_hermite(n, loc, scale):
    nodes, weights = _gauss(stats.norm(loc, scale), n)
    t, v = special.roots_hermitenorm(n)
    np.testing.assert_allclose(
        nodes, loc + scale * t, rtol=0, atol=1e-10 * max(1, scale)
    )
    np.testing.assert_allclose(weights, v / v.sum(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("n", [1, 3, 8, 20, 30])
@pytest.mark.parametrize(
    "a, b", [(2.0, 5.0), (1.0, 1.0), (0.5, 0.5), (0.3, 3.0), (7.0, 2.5)]
)
def test_beta_nodes_are_mapped_gauss_jacobi(n, a, b):
    nodes, weights = _gauss(stats.beta(a, b), n)
    t, v = special.roots_jacobi(n, b - 1, a - 1)
    np.testing.assert_allclose(nodes, (t + 1) / 2, rtol=0, atol=1e-10)
    np.testing.assert_allclose(weights, v / v.sum(), rtol=0, atol=1e-10)


def test_beta_with_loc_and_scale():
    nodes, _ = _gauss(stats.beta(2.0, 3.0, loc=-4.0, scale=10.0), 7)
    t, _ = special.roots_jacobi(7, 2.0, 1.0)
    np.testing.assert_allclose(nodes, -4.0 + 10.0 * (t + 1) / 2, rtol=0, atol=1e-10)


@pytest.mark.parametrize("n", [3, 15, 40])
def test_gamma_nodes_are_generalised_gauss_laguerre(n):
    nodes, _ = _gauss(stats.gamma(2.5), n)
    t, _ = special.roots_genlaguerre(n, 1.5)
    np.testing.assert_allclose(nodes, t, rtol=1e-12, atol=0)


def test_recurrence_coefficients_closed_forms():
    # Hermite (probabilists'): alpha_k = 0, beta_k = sqrt(k)
    z, w, c, s = pdf_quadrature(stats.norm())
    alpha, beta = stieltjes(z, w, 30)
    np.testing.assert_allclose(c + s * alpha, 0.0, atol=1e-12)
    np.testing.assert_allclose((s * beta)[1:], np.sqrt(np.arange(1, 30)), rtol=1e-12)
    # Legendre on U(-1, 1): beta_k = k / sqrt(4 k^2 - 1)
    z, w, c, s = pdf_quadrature(stats.uniform(-1, 2))
    alpha, beta = stieltjes(z, w, 30)
    k = np.arange(1, 30)
    np.testing.assert_allclose((s * beta)[1:], k / np.sqrt(4 * k**2 - 1), rtol=1e-12)


def test_orthonormal_polynomials_match_scipy_hermite():
    z, w, c, s = pdf_quadrature(stats.norm())
    alpha, beta = stieltjes(z, w, 12)
    x = np.linspace(-4, 4, 17)
    G = eval_orthonormal((x - c) / s, alpha, beta, 12)
    for k in range(12):
        expected = special.eval_hermitenorm(k, x) / math.sqrt(math.factorial(k))
        np.testing.assert_allclose(G[:, k], expected, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize(
    "dist", [stats.uniform(2, 3), stats.norm(1, 2), stats.beta(0.5, 2.0)]
)
def test_discrete_orthonormality_at_gauss_nodes(dist):
    n = 12
    z, w, c, s = pdf_quadrature(dist)
    alpha, beta = stieltjes(z, w, n)
    nodes, weights = golub_welsch(alpha, beta)
    V = eval_orthonormal(nodes, alpha, beta, n)
    np.testing.assert_allclose(V.T @ (weights[:, None] * V), np.eye(n), atol=1e-12)
    # the zeros of g_N are the nodes
    alpha_n, beta_n = stieltjes(z, w, n + 1)
    gn = eval_orthonormal(nodes, alpha_n, beta_n, n + 1)[:, -1]
    np.testing.assert_allclose(gn, 0.0, atol=1e-9)


def test_tensor_grid_order_and_row_kron():
    points, weights = tensor_grid(
        [np.array([1.0, 2.0]), np.array([10.0, 20.0, 30.0])],
        [np.array([0.25, 0.75]), np.array([0.2, 0.3, 0.5])],
    )
    np.testing.assert_array_equal(points[:3], [[1, 10], [1, 20], [1, 30]])
    np.testing.assert_allclose(weights.sum(), 1.0)
    np.testing.assert_allclose(weights[4], 0.75 * 0.3)
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(4, 2)), rng.normal(size=(4, 3))
    K = row_kron([A, B])
    for i in range(4):
        np.testing.assert_allclose(K[i], np.kron(A[i], B[i]))


def test_bad_distribution_types():
    with pytest.raises(TypeError, match="frozen scipy.stats"):
        pdf_quadrature("uniform")
    with pytest.raises(TypeError, match="not continuous"):
        pdf_quadrature(stats.poisson(3))
