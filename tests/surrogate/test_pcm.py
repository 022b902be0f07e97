"""PCMSurrogate (dissertation section 5.3, Algorithm 3, eqs. (5.11)-(5.12)).

Ground truths (../shared/REFERENCE.md): exact reproduction of polynomials in the
basis span; Ishigami mean 3.5, variance 13.844587940719254 and Sobol indices;
moments of exp(N(0, 1)); Gauss rules of scipy.special; chaospy's fit_quadrature.
"""

import pickle
import warnings

import numpy as np
import pytest
from scipy import special, stats

from sklearn_predmodels.surrogate import PCMSurrogate
from sklearn_predmodels.surrogate._pcm import UnderdeterminedFitWarning

ISHIGAMI = {
    "mean": 3.5,
    "variance": 13.844587940719254,
    "S": [0.313905, 0.442411, 0.0],
    "ST": [0.557589, 0.442411, 0.243684],
}


def ishigami(X, a=7.0, b=0.1):
    return (
        np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])
    )


MIXED = [stats.uniform(-1, 3), stats.norm(0.5, 2.0), stats.beta(2.0, 3.0)]


def _poly(X):
    """Degree <= 3 in x0, <= 2 in x1, <= 3 in x2 (inside the span of order 4)."""
    x0, x1, x2 = X.T
    return 1.5 - x0 + 0.3 * x0**3 * x1**2 + 2 * x1 * x2**3 - x0 * x1 * x2 + 0.7 * x2**2


def _oracle_moments(func, dists, n=30):
    """Mean and variance by an independent tensor Gauss rule from scipy.special."""
    rules = []
    t, v = special.roots_legendre(n)
    rules.append((-1 + 3 * (t + 1) / 2, v / 2))  # U(-1, 2)
    t, v = special.roots_hermitenorm(n)
    rules.append((0.5 + 2.0 * t, v / v.sum()))  # N(0.5, 2)
    t, v = special.roots_jacobi(n, 3.0 - 1, 2.0 - 1)
    rules.append(((t + 1) / 2, v / v.sum()))  # Beta(2, 3)
    mesh = np.meshgrid(*[r[0] for r in rules], indexing="ij")
    wmesh = np.meshgrid(*[r[1] for r in rules], indexing="ij")
    X = np.stack([m.ravel() for m in mesh], axis=1)
    w = np.prod(np.stack([m.ravel() for m in wmesh], axis=1), axis=1)
    f = func(X)
    mean = w @ f
    return mean, w @ (f - mean) ** 2


def test_collocation_points_are_tensor_gauss_nodes():
    pcm = PCMSurrogate(MIXED, order=[3, 4, 2])
    X, w = pcm.collocation_points(return_weights=True)
    assert X.shape == (24, 3)
    np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-14)
    t, _ = special.roots_legendre(3)
    np.testing.assert_allclose(np.unique(X[:, 0]), -1 + 3 * (t + 1) / 2, atol=1e-10)
    t, _ = special.roots_hermitenorm(4)
    np.testing.assert_allclose(np.unique(X[:, 1]), 0.5 + 2 * t, atol=1e-10)
    t, _ = special.roots_jacobi(2, 2.0, 1.0)
    np.testing.assert_allclose(np.unique(X[:, 2]), (t + 1) / 2, atol=1e-10)
    # first input slowest (Algorithm 3, step 8)
    assert np.all(X[:8, 0] == X[0, 0])


def test_polynomials_of_degree_below_order_are_reproduced_exactly():
    pcm = PCMSurrogate(MIXED, order=4)
    X = pcm.collocation_points()
    pcm.fit(X, _poly(X))
    assert pcm.fit_method_ == "collocation"
    rng = np.random.default_rng(0)
    Xt = np.column_stack(
        [rng.uniform(-1, 2, 200), rng.normal(0.5, 2, 200), rng.beta(2, 3, 200)]
    )
    np.testing.assert_allclose(pcm.predict(Xt), _poly(Xt), rtol=1e-10, atol=1e-10)
    mean, variance = _oracle_moments(_poly, MIXED)
    np.testing.assert_allclose(pcm.mean_, mean, rtol=1e-11)
    np.testing.assert_allclose(pcm.variance_, variance, rtol=1e-11)


def test_degree_n_term_is_not_reproduced():
    """A term of degree N is outside the span: the test above can fail."""
    pcm = PCMSurrogate([stats.uniform(-1, 2)], order=3)
    X = pcm.collocation_points()
    pcm.fit(X, X[:, 0] ** 3)
    assert abs(pcm.predict([[0.5]])[0] - 0.125) > 1e-3


def test_ishigami_sobol_indices_at_order_10():
    pcm = PCMSurrogate([stats.uniform(-np.pi, 2 * np.pi)] * 3, order=10)
    X = pcm.collocation_points()
    pcm.fit(X, ishigami(X))
    first, total = pcm.sobol_indices()
    np.testing.assert_allclose(first, ISHIGAMI["S"], atol=1e-3)
    np.testing.assert_allclose(total, ISHIGAMI["ST"], atol=1e-3)
    assert abs(pcm.mean_ - ISHIGAMI["mean"]) < 1e-6
    # order = points per input (degrees 0..9): the variance within 1e-3 relative
    # (5.5e-3 absolute); one more point (chaospy's "order 10": degree 10) is
    # within 1e-3 absolute
    assert abs(pcm.variance_ - ISHIGAMI["variance"]) < 1e-3 * ISHIGAMI["variance"]
    pcm11 = PCMSurrogate([stats.uniform(-np.pi, 2 * np.pi)] * 3, order=11)
    X11 = pcm11.collocation_points()
    pcm11.fit(X11, ishigami(X11))
    assert abs(pcm11.variance_ - ISHIGAMI["variance"]) < 1e-3


def test_ishigami_moments_and_sobol_at_order_12():
    pcm = PCMSurrogate([stats.uniform(-np.pi, 2 * np.pi)] * 3, order=12)
    X = pcm.collocation_points()
    pcm.fit(X, ishigami(X))
    first, total = pcm.sobol_indices()
    assert abs(pcm.mean_ - ISHIGAMI["mean"]) < 1e-3
    assert abs(pcm.variance_ - ISHIGAMI["variance"]) < 1e-3
    np.testing.assert_allclose(first, ISHIGAMI["S"], atol=2e-5)
    np.testing.assert_allclose(total, ISHIGAMI["ST"], atol=2e-5)


def test_ishigami_order_6_is_not_converged():
    pcm = PCMSurrogate([stats.uniform(-np.pi, 2 * np.pi)] * 3, order=6)
    X = pcm.collocation_points()
    pcm.fit(X, ishigami(X))
    assert abs(pcm.variance_ - ISHIGAMI["variance"]) > 0.05


def test_lognormal_moments():
    pcm = PCMSurrogate([stats.norm()], order=20)
    X = pcm.collocation_points()
    pcm.fit(X, np.exp(X[:, 0]))
    np.testing.assert_allclose(pcm.mean_, np.exp(0.5), rtol=1e-10)
    np.testing.assert_allclose(pcm.variance_, np.e * (np.e - 1), rtol=1e-10)
    assert pcm.mean_ == pytest.approx(1.6487212707, abs=1e-10)
    assert pcm.variance_ == pytest.approx(4.670774270, abs=1e-9)


def test_least_squares_at_other_points_recovers_the_same_coefficients():
    pcm = PCMSurrogate(MIXED, order=4)
    Xc = pcm.collocation_points()
    exact = PCMSurrogate(MIXED, order=4).fit(Xc, _poly(Xc))
    rng = np.random.default_rng(1)
    X = np.column_stack(
        [rng.uniform(-1, 2, 300), rng.normal(0.5, 2, 300), rng.beta(2, 3, 300)]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pcm.fit(X, _poly(X))
    assert pcm.fit_method_ == "least_squares"
    np.testing.assert_allclose(pcm.coef_, exact.coef_, atol=1e-9)


def test_underdetermined_fit_warns():
    pcm = PCMSurrogate(MIXED, order=4)
    rng = np.random.default_rng(2)
    X = np.column_stack(
        [rng.uniform(-1, 2, 20), rng.normal(0.5, 2, 20), rng.beta(2, 3, 20)]
    )
    with pytest.warns(UnderdeterminedFitWarning, match="under-determined"):
        pcm.fit(X, _poly(X))
    # minimum-norm solution still interpolates the training data
    np.testing.assert_allclose(pcm.predict(X), _poly(X), atol=1e-8)


def test_permuted_design_is_still_collocation():
    pcm = PCMSurrogate(MIXED, order=3)
    X = pcm.collocation_points()
    y = _poly(X)
    ref = PCMSurrogate(MIXED, order=3).fit(X, y)
    perm = np.random.default_rng(3).permutation(len(X))
    pcm.fit(X[perm], y[perm])
    assert pcm.fit_method_ == "collocation"
    np.testing.assert_allclose(pcm.coef_, ref.coef_, atol=1e-13)


def test_collocation_solution_equals_k_inverse_y():
    """(5.11) with K formed explicitly."""
    from sklearn_predmodels.surrogate._pcm import design_matrix

    pcm = PCMSurrogate(MIXED, order=[3, 2, 4])
    X = pcm.collocation_points()
    Y = np.column_stack([np.cos(X.sum(axis=1)), X[:, 0] * np.exp(-(X[:, 1] ** 2))])
    pcm.fit(X, Y)
    K = design_matrix(X, pcm.bases_, pcm.orders_)
    np.testing.assert_allclose(pcm.coef_, np.linalg.solve(K, Y), atol=1e-11)
    np.testing.assert_allclose(pcm.predict(X), Y, atol=1e-11)


def test_multi_output_equals_separate_fits():
    pcm = PCMSurrogate(MIXED[:2], order=5)
    X = pcm.collocation_points()
    Y = np.stack([np.sin(X[:, 0] * k) + X[:, 1] ** 2 for k in range(1, 222)], axis=1)
    pcm.fit(X, Y)
    assert pcm.coef_.shape == (25, 221)
    assert pcm.mean_.shape == pcm.variance_.shape == (221,)
    first, total = pcm.sobol_indices()
    assert first.shape == total.shape == (2, 221)
    single = PCMSurrogate(MIXED[:2], order=5).fit(X, Y[:, 7])
    Xt = np.array([[0.2, 1.0], [1.5, -2.0]])
    np.testing.assert_allclose(pcm.predict(Xt)[:, 7], single.predict(Xt), atol=1e-12)
    assert single.predict(Xt).shape == (2,)
    assert np.all(total >= first - 1e-12)


def test_matches_chaospy_fit_quadrature():
    chaospy = pytest.importorskip("chaospy")
    order = 4
    dists = [stats.uniform(0, 1), stats.norm(1, 0.5), stats.beta(2, 3)]
    pcm = PCMSurrogate(dists, order=order)
    X, w = pcm.collocation_points(return_weights=True)
    Y = np.column_stack([np.exp(0.3 * X.sum(1)), np.sin(X[:, 0] * X[:, 1]) + X[:, 2]])
    pcm.fit(X, Y)
    joint = chaospy.J(chaospy.Uniform(0, 1), chaospy.Normal(1, 0.5), chaospy.Beta(2, 3))
    q = chaospy.variable(3)
    e = [
        chaospy.generate_expansion(order - 1, d, normed=True)
        for d in (chaospy.Uniform(0, 1), chaospy.Normal(1, 0.5), chaospy.Beta(2, 3))
    ]
    basis = chaospy.outer(
        chaospy.outer(e[0], e[1](q[1])).flatten(), e[2](q[2])
    ).flatten()
    nodes, weights = chaospy.generate_quadrature(order - 1, joint, rule="gaussian")
    np.testing.assert_allclose(
        np.sort(np.unique(nodes[0])), np.unique(X[:, 0]), atol=1e-10
    )
    Yc = np.column_stack(
        [np.exp(0.3 * nodes.sum(0)), np.sin(nodes[0] * nodes[1]) + nodes[2]]
    )
    model = chaospy.fit_quadrature(basis, nodes, weights, Yc)
    rng = np.random.default_rng(4)
    Xt = np.column_stack(
        [rng.uniform(0, 1, 50), rng.normal(1, 0.5, 50), rng.beta(2, 3, 50)]
    )
    np.testing.assert_allclose(pcm.predict(Xt), model(*Xt.T).T, atol=1e-8)


def test_default_distributions_from_data_ranges():
    rng = np.random.default_rng(5)
    X = rng.uniform([0, 10], [1, 20], size=(40, 2))
    pcm = PCMSurrogate(order=3).fit(X, X[:, 0] + X[:, 1] ** 2)
    assert [d.support() for d in pcm.distributions_] == [
        (X[:, 0].min(), X[:, 0].max()),
        (X[:, 1].min(), X[:, 1].max()),
    ]
    np.testing.assert_allclose(pcm.predict(X), X[:, 0] + X[:, 1] ** 2, rtol=1e-10)
    # after fitting the design is available
    assert pcm.collocation_points().shape == (9, 2)


def test_pickle_and_inputs_not_modified():
    pcm = PCMSurrogate(MIXED, order=3)
    X = pcm.collocation_points()
    y = _poly(X)
    X0, y0 = X.copy(), y.copy()
    pcm.fit(X, y)
    np.testing.assert_array_equal(X, X0)
    np.testing.assert_array_equal(y, y0)
    restored = pickle.loads(pickle.dumps(pcm))
    np.testing.assert_array_equal(restored.predict(X), pcm.predict(X))


def test_large_predict_in_blocks():
    pcm = PCMSurrogate(MIXED[:2], order=3)
    X = pcm.collocation_points()
    pcm.fit(X, X[:, 0] * X[:, 1])
    rng = np.random.default_rng(6)
    Xt = np.column_stack([rng.uniform(-1, 2, 9000), rng.normal(0.5, 2, 9000)])
    np.testing.assert_allclose(
        pcm.predict(Xt), Xt[:, 0] * Xt[:, 1], rtol=1e-10, atol=1e-10
    )


def test_bad_input():
    X = np.zeros((4, 2))
    with pytest.raises(ValueError, match="one distribution per input"):
        PCMSurrogate(MIXED, order=2).fit(X, np.zeros(4))
    with pytest.raises(TypeError, match="frozen scipy.stats"):
        PCMSurrogate([stats.norm, stats.norm()], order=2).fit(X, np.zeros(4))
    with pytest.raises(ValueError, match="one int per input"):
        PCMSurrogate([stats.norm()] * 2, order=[2, 3, 4]).fit(X, np.zeros(4))
    with pytest.raises(ValueError, match="integer >= 1"):
        PCMSurrogate([stats.norm()] * 2, order=[2, 0]).fit(X, np.zeros(4))
    with pytest.raises(ValueError, match="needs the input distributions"):
        PCMSurrogate().collocation_points()
    with pytest.raises(ValueError, match="at least one"):
        PCMSurrogate([]).collocation_points()
    with pytest.raises(ValueError, match="tensor terms"):
        PCMSurrogate(order=4).fit(np.random.default_rng(0).random((5, 12)), np.zeros(5))


def test_heavy_tailed_inputs_without_the_needed_moments_are_refused():
    # order N needs moments up to degree 2N - 1: Cauchy has none, t(5) up to 4
    with pytest.raises(ValueError, match="tails are too heavy"):
        PCMSurrogate([stats.cauchy()], order=2).collocation_points()
    with pytest.raises(ValueError, match="degree 5"):
        PCMSurrogate([stats.t(5)], order=3).collocation_points()
    nodes = PCMSurrogate([stats.t(5)], order=2).collocation_points().ravel()
    # 2-point Gauss rule of t(5): +-sqrt(variance) = +-sqrt(5 / 3)
    np.testing.assert_allclose(nodes, [-np.sqrt(5 / 3), np.sqrt(5 / 3)], rtol=1e-9)


def test_constant_output_has_zero_variance_and_nan_sobol_indices():
    pcm = PCMSurrogate([stats.uniform(0, 1)] * 2, order=3)
    X = pcm.collocation_points()
    pcm.fit(X, np.column_stack([np.full(9, 2.0), X[:, 0]]))
    assert pcm.variance_[0] == 0.0
    np.testing.assert_allclose(pcm.variance_[1], 1 / 12, rtol=1e-12)
    first, total = pcm.sobol_indices()
    assert np.all(np.isnan(first[:, 0])) and np.all(np.isnan(total[:, 0]))
    np.testing.assert_allclose(first[:, 1], [1.0, 0.0], atol=1e-12)


def test_collocation_points_follow_set_params_after_fit():
    pcm = PCMSurrogate([stats.uniform(-1, 2)], order=3)
    X = pcm.collocation_points()
    pcm.fit(X, X[:, 0] ** 2)
    pcm.set_params(order=5)
    nodes = pcm.collocation_points().ravel()
    np.testing.assert_allclose(nodes, np.polynomial.legendre.leggauss(5)[0], atol=1e-13)
    # fitted with distributions=None: the fitted ranges, at the current order
    auto = PCMSurrogate(order=2).fit(np.array([[0.0], [1.0], [4.0]]), [0.0, 1.0, 2.0])
    auto.set_params(order=3)
    expected = 2.0 + 2.0 * np.polynomial.legendre.leggauss(3)[0]
    np.testing.assert_allclose(auto.collocation_points().ravel(), expected, atol=1e-12)


def _traced_peak(fn):
    """Peak bytes traced (numpy reports its buffers to tracemalloc) while fn runs."""
    import tracemalloc

    tracemalloc.start()
    try:
        out = fn()
        return tracemalloc.get_traced_memory()[1], out
    finally:
        tracemalloc.stop()


def test_memory_is_bounded_by_blocks_not_by_the_number_of_terms():
    """4^6 = 4,096 terms x 1,000 outputs: fit and predict stay near the data's size.

    Before the blocked design, predict evaluated 4,096 rows x 4,096 terms at once
    (128 MiB, more in the row-wise Kronecker product), and fit held four to six
    copies of the outputs (float copy, permuted, transformed, squared).
    """
    dists = [stats.uniform(-1, 2)] * 6
    pcm = PCMSurrogate(dists, order=4)
    X = pcm.collocation_points()
    s = np.linspace(0, 1, 1000)
    Y = 1 + X[:, :1] * s + 0.5 * X[:, 1:2] * X[:, 5:6] ** 3 * s**2  # 33 MB
    peak, _ = _traced_peak(lambda: pcm.fit(X, Y))
    assert pcm.fit_method_ == "collocation"
    assert peak < Y.nbytes + 96 * 2**20  # coef_ (as large as Y) + blocks
    Xt = np.random.default_rng(0).uniform(-1, 1, (5000, 6))
    peak, P = _traced_peak(lambda: pcm.predict(Xt))
    assert peak < P.nbytes + 96 * 2**20
    truth = 1 + Xt[:, :1] * s + 0.5 * Xt[:, 1:2] * Xt[:, 5:6] ** 3 * s**2
    np.testing.assert_allclose(P, truth, atol=1e-11)
    np.testing.assert_allclose(pcm.mean_, 1.0, atol=1e-12)
    # variance: x0 s (var 1/3) and 0.5 x1 x6^3 s^2 (var 0.25 / 3 / 7)
    np.testing.assert_allclose(pcm.variance_, s**2 / 3 + 0.25 * s**4 / 21, rtol=1e-10)


def test_memory_guard_names_what_to_change():
    from sklearn_predmodels.utils import MemoryBudgetError, memory_budget

    pcm = PCMSurrogate([stats.uniform(-1, 2)] * 6, order=4)  # 4,096 terms
    X = np.random.default_rng(0).uniform(-1, 1, (5000, 6))
    with memory_budget(64 * 2**20):
        with pytest.raises(
            MemoryBudgetError, match=r"\(4096, 4096\) Gram matrix.*order"
        ):
            pcm.fit(X, X[:, 0])
        with pytest.raises(MemoryBudgetError, match=r"coefficient matrix.*outputs"):
            pcm.fit(X[:10], np.zeros((10, 3000)))


@pytest.mark.parametrize("n_outputs", [1, 3])
def test_blocked_normal_equations_equal_the_svd_solution(n_outputs):
    """The Gram (semi-normal equation) path against LAPACK gelsd on the whole design."""
    from scipy import linalg

    from sklearn_predmodels.surrogate._pcm import _GRAM_ROWS, design_matrix

    rng = np.random.default_rng(3)
    n = _GRAM_ROWS + 17  # two blocks, a ragged last one
    X = np.column_stack(
        [rng.uniform(-1, 2, n), rng.normal(0.5, 2, n), rng.beta(2, 3, n)]
    )
    Y = np.column_stack([np.sin(X.sum(axis=1) + k) for k in range(n_outputs)])
    pcm = PCMSurrogate(MIXED, order=[5, 6, 4]).fit(X, Y[:, 0] if n_outputs == 1 else Y)
    K = design_matrix(X, pcm.bases_, pcm.orders_)
    ref = linalg.lstsq(K, Y, lapack_driver="gelsd")[0]
    np.testing.assert_allclose(pcm.coef_, ref, rtol=1e-9, atol=1e-11)


def test_rank_deficient_tall_design_falls_back_to_the_minimum_norm_solution():
    """Many samples but only 3 distinct x values for 5 terms: Cholesky fails, SVD is used."""

    from sklearn_predmodels.surrogate._pcm import design_matrix

    X = np.repeat([[-0.5], [0.1], [0.7]], 200, axis=0)
    y = X[:, 0] ** 2
    pcm = PCMSurrogate([stats.uniform(-1, 2)], order=5)
    with pytest.warns(UnderdeterminedFitWarning, match="< 5 polynomial terms"):
        pcm.fit(X, y)
    K = design_matrix(X, pcm.bases_, pcm.orders_)
    # the minimum-norm solution for numpy's rank rule (rcond=None: singular
    # values below max(n, p) * eps * s_max are zero); the rank-3 part is well
    # conditioned, so both solvers agree far below the atol
    reference = np.linalg.lstsq(K, y, rcond=None)[0]
    np.testing.assert_allclose(pcm.coef_[:, 0], reference, atol=1e-10)
    np.testing.assert_allclose(pcm.predict(X), y, atol=1e-10)
