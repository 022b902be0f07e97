"""GPFieldLocalizer and its batched GP math (dissertation ch. 2) against scikit-learn's GPR."""

import pickle

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, WhiteKernel
from sklearn.gaussian_process.kernels import ConstantKernel as C

from sklearn_predmodels.gaussian_process import GPFieldLocalizer
from sklearn_predmodels.gaussian_process._gp_field_starts import default_start
from sklearn_predmodels.gaussian_process._se_ard import (
    _inverse_from_cholesky,
    _SEARDEvaluator,
    batched_minimize,
    field_log_likelihood,
    fit_se_ard,
    se_ard_log_marginal_likelihood,
)
from sklearn_predmodels.metrics import localization_rmse
from sklearn_predmodels.utils._test_common._localization_gp import (
    make_gp_field_data,
    sklearn_gp_loop,
    smooth_fields,
)


def _sk_kernel(hyper, bounds=None):
    sf, se, *ls = hyper
    if bounds is None:
        return C(sf**2) * RBF(ls) + WhiteKernel(se**2)
    (sf_lo, sf_hi), (se_lo, se_hi), (l_lo, l_hi) = bounds
    return C(sf**2, (sf_lo**2, sf_hi**2)) * RBF(ls, (l_lo, l_hi)) + WhiteKernel(
        se**2, (se_lo**2, se_hi**2)
    )


def _field_data(seed=0, n=50, noise=0.1):
    rng = np.random.default_rng(seed)
    S = rng.uniform(0, 4, size=(n, 2))
    Z = np.column_stack(
        [
            np.sin(S[:, 0]) + 0.5 * S[:, 1],
            np.cos(0.8 * S[:, 1]) * S[:, 0],
            np.exp(-((S - 2.0) ** 2).sum(1)),
        ]
    )
    Z += noise * rng.normal(size=Z.shape)
    return Z, S


def test_log_marginal_likelihood_equals_sklearn_at_same_theta():
    Z, S = _field_data()
    hyper = np.array(
        [[1.3, 0.2, 1.1, 2.5], [0.7, 0.05, 0.6, 0.9], [2.0, 0.5, 3.0, 0.4]]
    )
    ours, grad = se_ard_log_marginal_likelihood(np.log(hyper), S, Z, eval_gradient=True)
    for j in range(3):
        gpr = GaussianProcessRegressor(_sk_kernel(hyper[j]), optimizer=None).fit(
            S, Z[:, j]
        )
        theta = gpr.kernel_.theta  # log(sf^2), log l1, log l2, log se^2
        lml, sk_grad = gpr.log_marginal_likelihood(theta, eval_gradient=True)
        assert abs(ours[j] - lml) < 1e-8
        # chain rule: d/dlog(sf) = 2 d/dlog(sf^2)
        expected = np.array([2 * sk_grad[0], 2 * sk_grad[3], sk_grad[1], sk_grad[2]])
        np.testing.assert_allclose(grad[j], expected, rtol=1e-8, atol=1e-8)


def _assert_hessian_is_gradient_difference(theta, S, Z, hess, eps=1e-5):
    """Central differences of the analytic gradient equal the analytic Hessian."""
    p = theta.shape[1]
    for i in range(p):
        step = np.zeros(p)
        step[i] = eps
        _, g_plus = se_ard_log_marginal_likelihood(
            theta + step, S, Z, eval_gradient=True
        )
        _, g_minus = se_ard_log_marginal_likelihood(
            theta - step, S, Z, eval_gradient=True
        )
        np.testing.assert_allclose(
            hess[:, :, i], (g_plus - g_minus) / (2 * eps), rtol=1e-5, atol=1e-5
        )


def test_hessian_matches_finite_differences_of_gradient():
    Z, S = _field_data(n=30)
    theta = np.log([[1.3, 0.2, 1.1, 2.5], [0.7, 0.3, 0.6, 0.9], [2.0, 0.5, 3.0, 0.4]])
    _, _, hess = se_ard_log_marginal_likelihood(theta, S, Z, eval_hessian=True)
    _assert_hessian_is_gradient_difference(theta, S, Z, hess)


def test_estimator_log_marginal_likelihood_method_and_fitted_value():
    Z, S = _field_data()
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    theta = np.log(model.hyperparameters_)
    np.testing.assert_allclose(
        model.log_marginal_likelihood(theta), model.log_marginal_likelihood_, atol=1e-10
    )
    _, grad = model.log_marginal_likelihood(eval_gradient=True)
    assert grad.shape == (3, 4)
    with pytest.raises(ValueError, match="theta must have shape"):
        model.log_marginal_likelihood(np.zeros((2, 4)))


def test_predictive_mean_and_variance_equal_sklearn():
    Z, S = _field_data()
    model = GPFieldLocalizer(grid_resolution=7).fit(Z, S)
    rng = np.random.default_rng(1)
    S_new = rng.uniform(-0.5, 4.5, size=(40, 2))
    mean, var = model.predict_field(S_new)
    for j in range(Z.shape[1]):
        sf, se, l1, l2 = model.hyperparameters_[j]
        # latent field: noise enters as alpha on the training diagonal only
        gpr = GaussianProcessRegressor(
            C(sf**2) * RBF([l1, l2]), alpha=se**2 + 1e-10, optimizer=None
        ).fit(S, Z[:, j])
        mu, std = gpr.predict(S_new, return_std=True)
        np.testing.assert_allclose(mean[:, j], mu, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(var[:, j], std**2, rtol=1e-8, atol=1e-8)
        # with the WhiteKernel, sklearn's variance includes the noise (used in (2.10))
        gpr_noisy = GaussianProcessRegressor(
            _sk_kernel(model.hyperparameters_[j]), optimizer=None
        ).fit(S, Z[:, j])
        _, std_noisy = gpr_noisy.predict(S_new, return_std=True)
        np.testing.assert_allclose(
            var[:, j] + se**2, std_noisy**2, rtol=1e-8, atol=1e-8
        )
    # the precomputed maps are the same predictions on the grid
    mean_g, var_g = model.predict_field(model.grid_)
    np.testing.assert_allclose(model.mean_map_, mean_g.T, atol=1e-12)
    np.testing.assert_allclose(model.variance_map_, var_g.T, atol=1e-12)


def test_fitted_lml_at_least_sklearn_fit_with_same_start_and_bounds():
    Z, S = _field_data(seed=3, n=60)
    bounds = ((1e-2, 1e2), (1e-3, 1e1), (1e-2, 1e2))
    model = GPFieldLocalizer(
        signal_std_bounds=bounds[0],
        noise_std_bounds=bounds[1],
        length_scale_bounds=bounds[2],
        grid_resolution=5,
    ).fit(Z, S)
    std = Z.std(axis=0)
    extent = np.ptp(S, axis=0)
    for j in range(Z.shape[1]):
        start = [0.8 * std[j], 0.4 * std[j], *(0.25 * extent)]
        gpr = GaussianProcessRegressor(_sk_kernel(start, bounds)).fit(S, Z[:, j])
        assert (
            model.log_marginal_likelihood_[j]
            >= gpr.log_marginal_likelihood_value_ - 1e-6
        )
        # and the optimum is a true one: hyperparameters agree where identifiable
        sk = np.exp(gpr.kernel_.theta)
        np.testing.assert_allclose(model.hyperparameters_[j, 0] ** 2, sk[0], rtol=1e-3)


def test_restarts_never_lower_the_likelihood_and_are_reproducible():
    Z, S = _field_data(seed=4)
    base = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    more = GPFieldLocalizer(
        grid_resolution=5, n_restarts_optimizer=3, random_state=0
    ).fit(Z, S)
    again = GPFieldLocalizer(
        grid_resolution=5, n_restarts_optimizer=3, random_state=0
    ).fit(Z, S)
    assert np.all(more.log_marginal_likelihood_ >= base.log_marginal_likelihood_ - 1e-8)
    np.testing.assert_array_equal(more.hyperparameters_, again.hyperparameters_)


def test_per_feature_fits_do_not_depend_on_the_other_features():
    Z, S = make_gp_field_data(0, n_samples=50)
    full = GPFieldLocalizer(grid_resolution=9).fit(Z, S)
    part = GPFieldLocalizer(grid_resolution=9).fit(Z[:, [2, 0]], S)
    np.testing.assert_allclose(part.hyperparameters_, full.hyperparameters_[[2, 0]])
    sub = full.select_features(np.array([2, 0]))
    np.testing.assert_allclose(sub.mean_map_, part.mean_map_, atol=1e-12)
    Zq = Z[:10, [2, 0]]
    np.testing.assert_array_equal(sub.predict(Zq), part.predict(Zq))


def test_feature_log_likelihoods_add_up_to_the_log_likelihood():
    """The public per-feature terms (2.10) sum to (2.11); masks and indices agree."""
    Z, S = make_gp_field_data(0, n_samples=30)
    model = GPFieldLocalizer(grid_resolution=6).fit(Z, S)
    terms = model.feature_log_likelihoods(Z[:5])
    assert terms.shape == (Z.shape[1], 5, model.grid_.shape[0])
    np.testing.assert_allclose(
        terms.sum(axis=0), model.predict_log_likelihood(Z[:5]), rtol=1e-9
    )
    np.testing.assert_array_equal(
        model.feature_log_likelihoods(Z[:5], [2, 0]), terms[[2, 0]]
    )
    mask = np.zeros(Z.shape[1], dtype=bool)
    mask[[0, 2]] = True
    np.testing.assert_array_equal(
        model.feature_log_likelihoods(Z[:5], mask), terms[[0, 2]]
    )
    np.testing.assert_array_equal(
        model.select_features(mask).predict(Z[:5, [0, 2]]),
        model.select_features([0, 2]).predict(Z[:5, [0, 2]]),
    )
    with pytest.raises(ValueError, match="out of range"):
        model.feature_log_likelihoods(Z[:5], [0, Z.shape[1]])
    with pytest.raises(TypeError, match="integer indices"):
        model.select_features([0.5])


def test_threads_over_feature_groups_give_the_same_fit():
    """n_jobs splits the independent per-feature problems over threads."""
    Z, S = make_gp_field_data(0, n_samples=50)
    one = GPFieldLocalizer(grid_resolution=9).fit(Z, S)
    two = GPFieldLocalizer(
        grid_resolution=9, n_jobs=2, n_restarts_optimizer=1, random_state=0
    )
    two.fit(Z, S)
    ref = GPFieldLocalizer(
        grid_resolution=9, n_restarts_optimizer=1, random_state=0
    ).fit(Z, S)
    np.testing.assert_allclose(two.hyperparameters_, ref.hyperparameters_, atol=1e-12)
    np.testing.assert_allclose(
        GPFieldLocalizer(grid_resolution=9, n_jobs=-1).fit(Z, S).hyperparameters_,
        one.hyperparameters_,
        atol=1e-12,
    )


def test_field_log_likelihood_matrix_form_equals_direct_sum():
    rng = np.random.default_rng(0)
    Zq = rng.normal(size=(7, 5))
    mean = rng.normal(size=(5, 11))
    var = rng.uniform(0.1, 2.0, size=(5, 11))
    direct = -0.5 * (
        (Zq.T[:, :, None] - mean[:, None, :]) ** 2 / var[:, None, :]
        + np.log(var)[:, None, :]
        + np.log(2 * np.pi)
    ).sum(axis=0)
    np.testing.assert_allclose(field_log_likelihood(Zq, mean, var), direct, atol=1e-12)


def test_localization_recovers_positions_on_synthetic_fields():
    Z, S = make_gp_field_data(0, n_samples=150)
    Z_test, S_test = make_gp_field_data(1, n_samples=60)
    model = GPFieldLocalizer(grid_resolution=31).fit(Z, S)
    rmse = localization_rmse(S_test, model.predict(Z_test))
    # grid spacing 0.1 on a 3 x 3 square, feature noise 0.05
    assert rmse < 0.25
    refined = model.set_params(refine=True).predict(Z_test)
    assert localization_rmse(S_test, refined) < rmse
    # refinement never lowers (2.11) below the grid maximiser
    ll_grid = model.predict_log_likelihood(Z_test).max(axis=1)
    mean, var = model.predict_field(refined)
    noise = model.hyperparameters_[:, 1] ** 2
    v = var + noise
    ll_ref = -0.5 * ((Z_test - mean) ** 2 / v + np.log(v) + np.log(2 * np.pi)).sum(1)
    assert np.all(ll_ref >= ll_grid - 1e-6)


def test_feature_subset_without_refit_and_predict_log_likelihood():
    Z, S = make_gp_field_data(0, n_samples=80)
    model = GPFieldLocalizer(grid_resolution=11).fit(Z, S)
    ll_all = model.predict_log_likelihood(Z[:5])
    assert ll_all.shape == (5, 121)
    model.set_params(feature_subset=[0, 1])
    ll_01 = model.predict_log_likelihood(Z[:5])
    model.set_params(feature_subset=[2, 3])
    ll_23 = model.predict_log_likelihood(Z[:5])
    np.testing.assert_allclose(ll_01 + ll_23, ll_all, atol=1e-9)
    mask = np.array([True, True, False, False])
    np.testing.assert_array_equal(
        model.set_params(feature_subset=mask).predict(Z[:5]),
        model.grid_[np.argmax(ll_01, axis=1)],
    )
    with pytest.raises(ValueError, match="selects no feature"):
        model.set_params(feature_subset=np.zeros(4, dtype=bool)).predict(Z[:5])
    with pytest.raises(ValueError, match="out of range"):
        model.set_params(feature_subset=[7]).predict(Z[:5])
    with pytest.raises(TypeError, match="feature_subset"):
        model.set_params(feature_subset=[0.5]).predict(Z[:5])


def test_bic_definition():
    Z, S = make_gp_field_data(0, n_samples=40)
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    expected = -2 * model.log_marginal_likelihood_.sum() + 4 * 4 * np.log(40)
    assert model.bic(Z, S) == pytest.approx(expected, rel=1e-10)
    model.set_params(feature_subset=[1])
    expected_1 = -2 * model.log_marginal_likelihood_[1] + 4 * np.log(40)
    assert model.bic(Z, S) == pytest.approx(expected_1, rel=1e-10)


def test_one_dimensional_positions_and_explicit_grid():
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 3, 60)
    Z = np.column_stack([np.cos(s), s**2]) + 0.01 * rng.normal(size=(60, 2))
    model = GPFieldLocalizer(grid=np.linspace(0, 3, 301)).fit(Z, s)
    assert model.hyperparameters_.shape == (2, 3)
    pred = model.predict(Z)
    assert pred.shape == (60,)
    assert np.sqrt(np.mean((pred - s) ** 2)) < 0.05
    # three-dimensional positions
    S3 = rng.uniform(0, 1, size=(40, 3))
    Z3 = np.column_stack([S3, S3.sum(1)])
    model3 = GPFieldLocalizer(grid_resolution=4).fit(Z3, S3)
    assert model3.grid_.shape == (64, 3)
    assert model3.predict(Z3[:3]).shape == (3, 3)


def test_bad_input_messages():
    Z, S = make_gp_field_data(0, n_samples=20)
    with pytest.raises(ValueError, match="n_samples=1"):
        GPFieldLocalizer().fit(Z[:1], S[:1])
    with pytest.raises(ValueError, match="grid must have shape"):
        GPFieldLocalizer(grid=np.zeros((5, 3))).fit(Z, S)
    with pytest.raises(ValueError, match="grid_resolution"):
        GPFieldLocalizer(grid_resolution=[4, 4, 4]).fit(Z, S)
    with pytest.raises(ValueError, match="length_scale_bounds"):
        GPFieldLocalizer(length_scale_bounds=(2.0, 1.0)).fit(Z, S)
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    with pytest.raises(ValueError, match="positions must have shape"):
        model.predict_field(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="features"):
        model.predict(Z[:, :2])


def test_inputs_not_modified_and_pickle_round_trip():
    Z, S = make_gp_field_data(0, n_samples=30)
    Z0, S0 = Z.copy(), S.copy()
    model = GPFieldLocalizer(grid_resolution=6, refine=True).fit(Z, S)
    np.testing.assert_array_equal(Z, Z0)
    np.testing.assert_array_equal(S, S0)
    restored = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(restored.predict(Z), model.predict(Z))


def test_batched_minimize_box_constrained_quadratics():
    # f_b(x) = 0.5 (x - c_b)^T A_b (x - c_b) with the optimum outside the box for some b
    rng = np.random.default_rng(0)
    b, p = 20, 3
    M = rng.normal(size=(b, p, p))
    A = M @ M.transpose(0, 2, 1) + p * np.eye(p)
    c = rng.normal(scale=2.0, size=(b, p))
    lower, upper = -np.ones((b, p)), np.ones((b, p))

    def fun(x, index, need_hessian):
        r = x - c[index]
        g = np.einsum("bij,bj->bi", A[index], r)
        return 0.5 * np.einsum("bi,bi->b", r, g), g, A[index]

    for hessian in (True, False):
        x, _, _, conv = batched_minimize(
            fun,
            np.zeros((b, p)),
            lower,
            upper,
            hessian=hessian,
            max_iter=200,
            gtol=1e-9,
        )
        assert np.all(conv)
        from scipy.optimize import minimize

        for k in range(b):
            ref = minimize(
                lambda v, k=k: 0.5 * (v - c[k]) @ A[k] @ (v - c[k]),
                np.zeros(p),
                jac=lambda v, k=k: A[k] @ (v - c[k]),
                bounds=[(-1, 1)] * p,
                method="L-BFGS-B",
                options={"gtol": 1e-12, "ftol": 1e-15},
            )
            np.testing.assert_allclose(x[k], ref.x, atol=1e-6)


@pytest.mark.parametrize("d", [1, 3])
def test_hessian_and_gradient_in_one_and_three_dimensions(d):
    """The closed-form derivative sums hold for any number of position axes."""
    rng = np.random.default_rng(d)
    S = rng.uniform(0, 3, size=(25, d))
    Z = np.column_stack([np.sin(S.sum(1)), np.cos(S[:, 0])]) + 0.1 * rng.normal(
        size=(25, 2)
    )
    theta = np.column_stack(
        [[0.2, -0.3], [-1.0, -1.5], rng.normal(scale=0.2, size=(2, d))]
    )
    lml, grad, hess = se_ard_log_marginal_likelihood(theta, S, Z, eval_hessian=True)
    # gradient against sklearn (its theta: log sf^2, log l_1..l_d, log se^2)
    for j in range(2):
        sf, se, *ls = np.exp(theta[j])
        gpr = GaussianProcessRegressor(
            C(sf**2) * RBF(ls) + WhiteKernel(se**2), optimizer=None
        ).fit(S, Z[:, j])
        sk_lml, sk_grad = gpr.log_marginal_likelihood(
            gpr.kernel_.theta, eval_gradient=True
        )
        assert abs(lml[j] - sk_lml) < 1e-8
        expected = np.r_[2 * sk_grad[0], 2 * sk_grad[-1], sk_grad[1:-1]]
        np.testing.assert_allclose(grad[j], expected, rtol=1e-8, atol=1e-8)
    _assert_hessian_is_gradient_difference(theta, S, Z, hess)


def test_value_only_line_search_reaches_the_same_optima():
    """Backtracking on the objective alone (``value``) changes no optimum."""
    rng = np.random.default_rng(0)
    b = 12
    c = rng.uniform(-2, 2, size=(b, 2))
    # log-cosh valleys: full Newton steps overshoot far from the optimum
    scale = np.array([1.0, 20.0])

    def f_only(x, index):
        return np.sum(np.log(np.cosh(scale * (x - c[index]))), axis=1)

    calls = {"value": 0}

    def value(x, index):
        calls["value"] += 1
        return f_only(x, index)

    def fun(x, index, need_hessian):
        u = scale * (x - c[index])
        g = scale * np.tanh(u)
        H = np.zeros((index.size, 2, 2))
        H[:, [0, 1], [0, 1]] = scale**2 / np.cosh(u) ** 2
        return f_only(x, index), g, H

    x0 = np.full((b, 2), 2.5)
    lower, upper = np.full((b, 2), -3.0), np.full((b, 2), 3.0)
    x1, f1, _, conv1 = batched_minimize(fun, x0, lower, upper, gtol=1e-10)
    x2, f2, _, conv2 = batched_minimize(fun, x0, lower, upper, gtol=1e-10, value=value)
    assert calls["value"] > 0  # the line search did backtrack
    assert np.all(conv1) and np.all(conv2)
    np.testing.assert_allclose(x1, c, atol=1e-8)
    np.testing.assert_allclose(x2, c, atol=1e-8)


@pytest.mark.parametrize("n", [1, 7, 64, 65, 129, 300])
def test_inverse_from_cholesky_equals_the_inverse_across_block_sizes(n):
    """The blocked triangular inverse (recursion above 64) and lauum give R^-1."""
    rng = np.random.default_rng(n)
    X = rng.normal(size=(n, n))
    R = X @ X.T + np.eye(n)
    L = np.asfortranarray(np.linalg.cholesky(R))
    before = L.copy()
    out = np.empty((n, n))
    assert _inverse_from_cholesky(L, out)
    np.testing.assert_array_equal(L, before)  # the factor is not modified
    np.testing.assert_allclose(out, out.T, rtol=0, atol=0)
    np.testing.assert_allclose(out @ R, np.eye(n), atol=1e-9)
    np.testing.assert_allclose(out, np.linalg.inv(R), rtol=1e-9, atol=1e-12)


def test_lazy_hessian_gives_the_same_fit_with_fewer_hessians(monkeypatch):
    """Hessians only where a Newton step uses them: same iterates, fewer Hessians."""
    Z, S = smooth_fields(80, 6, random_state=5, scales=(0.5, 6))
    theta0 = default_start(Z, S, *_bounds(Z, S))[None]
    lower, upper = _bounds(Z, S)
    calls = {"hessian": 0}
    original = _SEARDEvaluator.hessian

    def counted(self):
        calls["hessian"] += 1
        return original(self)

    monkeypatch.setattr(_SEARDEvaluator, "hessian", counted)
    theta, lml, n_iter, converged = fit_se_ard(S, Z, theta0, lower, upper)
    lazy_calls = calls["hessian"]
    # the eager count: one Hessian per evaluation with derivatives
    evaluator = _SEARDEvaluator(S, 1e-10)
    Zt = np.ascontiguousarray(Z.T)
    eager = {"count": 0}

    def fun(x, index, need_hessian):
        out = [evaluator(x[i], Zt[row], True) for i, row in enumerate(index)]
        eager["count"] += len(out)
        return (
            np.array([-o[0] for o in out]),
            np.array([-o[1] for o in out]),
            np.array([-o[2] for o in out]),
        )

    def value(x, index):
        return np.array(
            [-evaluator.value(x[i], Zt[row]) for i, row in enumerate(index)]
        )

    x, f, n_iter_eager, _ = batched_minimize(
        fun, theta0[0], lower, upper, ftol=1e-10, value=value
    )
    # The two runs evaluate the same likelihood by different BLAS calls (batched
    # vs per row), so their iterates agree to rounding, not bit for bit; both
    # stop when the relative decrease falls below ftol = 1e-10. The optimum's
    # value is fixed by that rule to ~ftol |f|; at a Newton optimum with
    # Hessian eigenvalues >= ~1 the parameters to ~sqrt(ftol |f|).
    np.testing.assert_allclose(lml, -f, rtol=10 * 1e-10)
    np.testing.assert_allclose(theta, x, rtol=0, atol=np.sqrt(1e-10 * np.abs(f).max()))
    # rounding can move a stop by one iteration, never more on these problems
    assert np.all(np.abs(np.asarray(n_iter) - np.asarray(n_iter_eager)) <= 1)
    assert np.all(converged)
    # at least the last Hessian of every problem is saved
    assert lazy_calls <= eager["count"] - Z.shape[1]


def _bounds(Z, S):
    std, extent = Z.std(axis=0), np.ptp(S, axis=0)
    lower = np.column_stack(
        [
            np.log(1e-3 * std),
            np.log(1e-3 * std),
            np.tile(np.log(1e-2 * extent), (Z.shape[1], 1)),
        ]
    )
    upper = np.column_stack(
        [
            np.log(1e2 * std),
            np.log(1e1 * std),
            np.tile(np.log(1e2 * extent), (Z.shape[1], 1)),
        ]
    )
    return lower, upper


@pytest.mark.parametrize("d", [1, 2, 3])
def test_maps_in_blocks_and_threads_equal_pointwise_predictions(d, monkeypatch):
    """Lattice maps (factorised kernel, blocks of positions, threads) = predict_field."""
    from sklearn_predmodels.gaussian_process import _se_ard

    rng = np.random.default_rng(d)
    S = rng.uniform(0, 2, size=(30, d))
    Z = np.column_stack([np.sin(2 * S.sum(1)), S[:, 0] ** 2, np.cos(S[:, -1])])
    Z += 0.05 * rng.normal(size=Z.shape)
    res = {1: 40, 2: 9, 3: 5}[d]
    whole = GPFieldLocalizer(grid_resolution=res).fit(Z, S)
    # blocks of a few hundred bytes: several blocks per map, on both code paths
    monkeypatch.setattr(_se_ard, "_CHUNK_BYTES", 8 * 30 * 7)
    blocked = GPFieldLocalizer(grid_resolution=res, n_jobs=2).fit(Z, S)
    explicit = GPFieldLocalizer(grid=blocked.grid_).fit(Z, S)
    mean, var = whole.predict_field(whole.grid_)
    for model in (whole, blocked, explicit):
        np.testing.assert_allclose(model.mean_map_, mean.T, atol=1e-11)
        np.testing.assert_allclose(model.variance_map_, var.T, atol=1e-11)


def test_tiny_feature_variance_warns_about_the_jitter():
    Z, S = _field_data(n=30)
    with pytest.warns(UserWarning, match=r"1 feature\(s\) \(first: column 1\)"):
        GPFieldLocalizer(grid_resolution=5).fit(Z * [1.0, 1e-6, 1.0], S)
    # units of the features and of the positions otherwise do not matter
    ref = GPFieldLocalizer(grid_resolution=6).fit(Z, S)
    scaled = GPFieldLocalizer(grid_resolution=6).fit(Z * 1e3, S * 1e-3)
    np.testing.assert_allclose(
        scaled.hyperparameters_,
        ref.hyperparameters_ * [1e3, 1e3, 1e-3, 1e-3],
        rtol=1e-5,
    )
    np.testing.assert_allclose(
        scaled.predict(Z * 1e3), ref.predict(Z) * 1e-3, rtol=1e-9
    )


def test_refinement_objective_and_gradient():
    """-(2.11) at any positions equals the map form, and its gradient the differences."""
    from sklearn_predmodels.gaussian_process._se_ard import (
        field_negative_log_likelihood,
        inverse_covariances,
    )

    Z, S = _field_data(n=40)
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    theta = np.log(model.hyperparameters_)
    noise = model.hyperparameters_[:, 1] ** 2 + 1e-10
    R_inv = inverse_covariances(model.L_)
    np.testing.assert_allclose(
        R_inv, np.linalg.inv(model.L_ @ model.L_.transpose(0, 2, 1)), atol=1e-8
    )
    rng = np.random.default_rng(2)
    s = rng.uniform(0, 4, size=(6, 2))
    Zq = Z[:6] + 0.1
    f, g = field_negative_log_likelihood(theta, S, R_inv, model.alpha_, noise, Zq, s)
    mean, var = model.predict_field(s)
    direct = np.array(
        [
            -field_log_likelihood(
                Zq[i : i + 1], mean[i : i + 1].T, var[i : i + 1].T + noise[:, None]
            )[0, 0]
            for i in range(6)
        ]
    )
    # c^T R^-1 c against ||L^-1 c||^2: equal to the conditioning of R
    np.testing.assert_allclose(f, direct, rtol=1e-8)
    assert np.array_equal(
        f,
        field_negative_log_likelihood(
            theta, S, R_inv, model.alpha_, noise, Zq, s, eval_gradient=False
        ),
    )
    # the gradient against (2.6)'s derivatives written out densely:
    # dc/ds_l = -c (s_l - s_il) / l_l^2, dmu = dc^T alpha, dsigma^2 = -2 dc^T R^-1 c
    sf, _, *ls = model.hyperparameters_.T
    ls = np.array(ls).T  # (k, d)
    diff = s[:, None, :] - S[None, :, :]  # (q, n, d)
    c = sf[:, None, None] ** 2 * np.exp(
        -0.5 * np.einsum("qnd,kd->kqn", diff**2, 1 / ls**2)
    )
    dc = -c[..., None] * diff[None] / ls[:, None, None, :] ** 2  # (k, q, n, d)
    R_inv_dense = np.linalg.inv(model.L_ @ model.L_.transpose(0, 2, 1))
    dmean = np.einsum("kqnd,kn->kqd", dc, model.alpha_)
    dvar = -2 * np.einsum("kqnd,knm,kqm->kqd", dc, R_inv_dense, c)
    v = var.T + noise[:, None]
    r = Zq.T - mean.T
    expected = np.einsum("kq,kqd->qd", -r / v, dmean) + np.einsum(
        "kq,kqd->qd", 0.5 * (1 / v - r**2 / v**2), dvar
    )
    np.testing.assert_allclose(g, expected, rtol=1e-6, atol=1e-6)
    # and against central differences (coarse: the objective is ill-conditioned)
    eps = 1e-4
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = eps
        f_plus, _ = field_negative_log_likelihood(
            theta, S, R_inv, model.alpha_, noise, Zq, s + step
        )
        f_minus, _ = field_negative_log_likelihood(
            theta, S, R_inv, model.alpha_, noise, Zq, s - step
        )
        np.testing.assert_allclose(
            g[:, axis], (f_plus - f_minus) / (2 * eps), rtol=1e-3, atol=1e-3
        )


def test_input_checks_name_the_parameter():
    """Non-numeric, empty or non-finite inputs raise a ValueError naming them."""
    from sklearn_predmodels.gaussian_process import _gp_field

    Z, S = make_gp_field_data(0, n_samples=20)
    model = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    with pytest.raises(ValueError, match="positions must have at least one row"):
        model.predict_field(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="positions must be numeric"):
        model.predict_field([["a", "b"]])
    with pytest.raises(ValueError, match="theta contains NaN"):
        model.log_marginal_likelihood(np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="selects no feature"):
        model.set_params(feature_subset=[]).predict(Z[:2])
    model.set_params(feature_subset=None)
    with pytest.raises(ValueError, match="noise_std_bounds must be numeric"):
        GPFieldLocalizer(noise_std_bounds=("a", "b")).fit(Z, S)
    with pytest.raises(ValueError, match="grid must be numeric"):
        GPFieldLocalizer(grid=[["a", "b"]]).fit(Z, S)

    # a bad grid is reported before the (expensive) hyperparameter search
    def no_search(*args, **kwargs):
        raise AssertionError("the hyperparameter search ran")

    original = _gp_field.fit_se_ard
    _gp_field.fit_se_ard = no_search
    try:
        with pytest.raises(ValueError, match="grid contains NaN"):
            GPFieldLocalizer(grid=np.full((3, 2), np.nan)).fit(Z, S)
    finally:
        _gp_field.fit_se_ard = original


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("scale", [1e80, 1e-80])
def test_positions_beyond_double_precision_raise_a_clear_error(scale):
    """Squared distances overflowing (or underflowing) is a ValueError, not LinAlgError."""
    Z, S = make_gp_field_data(0, n_samples=20)
    with pytest.raises(ValueError, match="broke down numerically"):
        GPFieldLocalizer(grid_resolution=5).fit(Z, S * scale)
    # a wide but representable range is unit-free
    ref = GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    far = GPFieldLocalizer(grid_resolution=5).fit(Z, S * scale**0.7)
    np.testing.assert_allclose(far.predict(Z) / scale**0.7, ref.predict(Z), rtol=1e-9)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_bic_with_singular_covariance_raises():
    """Duplicate positions and a tiny fitted noise: R is singular, BIC undefined."""
    Z, S = make_gp_field_data(0, n_samples=40)
    model = GPFieldLocalizer(
        grid_resolution=5, noise_std_bounds=(1e-9, 1e-8), signal_std_bounds=(1e3, 1e4)
    ).fit(Z, S)
    assert np.isfinite(model.bic(Z, S))
    S_dup = np.vstack([S, S[:5]])
    Z_dup = np.vstack([Z, Z[:5] + 0.3])
    with pytest.raises(ValueError, match="not positive definite"):
        model.bic(Z_dup, S_dup)
    # fitting on such data fails clearly too
    with pytest.raises(ValueError, match="raise the lower bound of noise_std_bounds"):
        GPFieldLocalizer(
            grid_resolution=5,
            noise_std_bounds=(1e-12, 1e-11),
            signal_std_bounds=(1e3, 1e4),
        ).fit(np.vstack([Z, Z[:10] + 0.5]), np.vstack([S, S[:10]]))


def test_verbose_levels(caplog):
    """0 is silent; 1 reports the fit stages; 2 every Newton iteration; 3 evaluations.

    The lines go through the "sklearn_predmodels" logger.
    """
    import logging

    Z, S = make_gp_field_data(0, n_samples=20)
    caplog.set_level(logging.INFO, logger="sklearn_predmodels")
    GPFieldLocalizer(grid_resolution=5).fit(Z, S).predict(Z)
    assert caplog.records == []
    model = GPFieldLocalizer(grid_resolution=5, verbose=1).fit(Z, S)
    lines = [r.getMessage() for r in caplog.records]
    assert {r.name for r in caplog.records} == {"sklearn_predmodels"}
    assert len(lines) == 3
    assert "[GPFieldLocalizer] fitting 4 GPs on 20 positions" in lines[0]
    assert "4 of 4 GPs converged" in lines[1]
    assert f"{model.n_iter_.max()} iterations at most" in lines[1]
    assert "25 candidate positions" in lines[2]
    caplog.clear()
    GPFieldLocalizer(grid_resolution=5, verbose=2).fit(Z, S)
    lines = [r.getMessage() for r in caplog.records]
    iterations = [line for line in lines if ": iteration " in line]
    # one line per iteration of the default start's round, then of the
    # screened starts' round; n_iter_ counts those of the retained starts
    assert len(iterations) >= model.n_iter_.max()
    assert "all features: iteration 1, " in iterations[0]
    assert "0 of 4 runs (4 GPs x 1 starts) converged, 4 running" in iterations[0]
    assert [int(line.split("iteration ")[1].split(",")[0]) for line in iterations] == (
        list(range(1, len(iterations) + 1))
    )
    assert lines[-3].endswith(
        f"all features: done after {len(iterations)} iterations, 4 of 4 GPs converged"
    )
    caplog.clear()
    GPFieldLocalizer(grid_resolution=5, verbose=3).fit(Z, S)
    lines = [r.getMessage() for r in caplog.records]
    assert "all features: evaluation 1, 4 GPs evaluated" in lines[1]


def test_long_stages_report_progress_at_verbose_1(caplog, monkeypatch):
    """At verbose=1 the Newton iterations, the factorisations and the maps emit
    time-throttled lines (here every line is due); verbose=0 stays silent."""
    import logging

    from sklearn_predmodels.utils import _progress

    monkeypatch.setattr(_progress, "PROGRESS_INTERVAL", 0.0)
    Z, S = make_gp_field_data(0, n_samples=20)
    caplog.set_level(logging.INFO, logger="sklearn_predmodels")
    GPFieldLocalizer(grid_resolution=5).fit(Z, S)
    assert caplog.records == []
    GPFieldLocalizer(grid_resolution=5, verbose=1).fit(Z, S)
    assert {r.name for r in caplog.records} == {"sklearn_predmodels"}
    lines = [r.getMessage() for r in caplog.records]
    assert all(line.startswith("[GPFieldLocalizer] ") for line in lines)
    assert any("all features: iteration 1, 0 of 4 runs" in line for line in lines)
    assert any("factorised 4 of 4 GPs on 20 positions" in line for line in lines)
    assert any("predictive maps of features 0-3: 4 of 4 done" in line for line in lines)


def test_array_parameters_are_not_modified_or_aliased():
    Z, S = make_gp_field_data(0, n_samples=30)
    grid = np.column_stack([np.linspace(0, 3, 12), np.linspace(3, 0, 12)])
    subset = np.array([-1, 0, 2])
    grid0, subset0 = grid.copy(), subset.copy()
    model = GPFieldLocalizer(grid=grid, feature_subset=subset, refine=True).fit(Z, S)
    model.predict(Z[:4])
    model.predict_log_likelihood(Z[:4])
    model.bic(Z, S)
    np.testing.assert_array_equal(grid, grid0)
    np.testing.assert_array_equal(subset, subset0)
    assert not np.shares_memory(model.grid_, grid)
    assert model.get_params()["grid"] is grid


# ------------------------------------------------ starts and optimisation subsets
@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_screened_start_escapes_the_worse_optimum_of_the_default_start():
    """120 positions x 12 features of the benchmark's family of fields
    (random_state=16): from the default start alone (sklearn's start) a feature
    ends more than 1e-2 (relative) below sklearn's optimum; with the screened
    start no feature is more than 1e-3 below it."""
    Z, S = smooth_fields(120, 12, random_state=16, scales=(0.5, 6))
    lml_sk = sklearn_gp_loop(Z, S)
    single = GPFieldLocalizer(grid_resolution=2, n_screened_starts=0).fit(Z, S)
    rel_single = (lml_sk - single.log_marginal_likelihood_) / np.abs(lml_sk)
    assert rel_single.max() > 1e-2  # the failure the screening removes
    model = GPFieldLocalizer(grid_resolution=2).fit(Z, S)
    lml = model.log_marginal_likelihood_
    rel = (lml_sk - lml) / np.abs(lml_sk)
    assert rel.max() <= 1e-3
    assert lml.sum() >= lml_sk.sum()
    # never below the default start's optimum: both starts run, the best is kept
    assert np.all(lml >= single.log_marginal_likelihood_ - 1e-8)


def test_profile_likelihood_of_the_screened_candidates():
    """The screen ranks by (2.4) maximised over sigma_f at a fixed noise ratio."""
    from sklearn_predmodels.gaussian_process._gp_field_starts import (
        profile_log_likelihoods,
        screened_starts,
    )
    from sklearn_predmodels.gaussian_process._se_ard import squared_differences

    Z, S = _field_data(seed=1, n=40)
    log_length = np.log([0.7, 1.3])
    lml, log_sf = profile_log_likelihoods(squared_differences(S, S), Z, log_length, 0.2)
    theta = np.column_stack(
        [log_sf, log_sf + 0.5 * np.log(0.2), np.tile(log_length, (3, 1))]
    )
    exact, grad = se_ard_log_marginal_likelihood(theta, S, Z, eval_gradient=True)
    np.testing.assert_allclose(lml, exact, rtol=1e-9)
    # stationary along (sigma_f, sigma_eps) scaled together: the profiled direction
    np.testing.assert_allclose(grad[:, 0] + grad[:, 1], 0.0, atol=1e-6)
    model = GPFieldLocalizer()
    lower, upper = model._log_bounds(Z, S)
    starts = screened_starts(S, Z, lower, upper, 3)
    assert starts.shape == (3, 3, 4)
    assert np.all((starts >= lower) & (starts <= upper))
    ranked = se_ard_log_marginal_likelihood(starts.reshape(9, 4), S, np.tile(Z, 3))
    assert np.all(np.diff(ranked.reshape(3, 3), axis=0) <= 1e-9)  # best first


def test_space_filling_subset_is_reproducible_distinct_and_spread():
    from sklearn_predmodels.gaussian_process._gp_field_starts import (
        space_filling_subset,
    )

    rng = np.random.default_rng(0)
    S = rng.uniform(0, 10, size=(300, 2))
    S = np.vstack([S, S[:50]])  # duplicate positions are never chosen twice
    idx = space_filling_subset(S, 120, random_state=3)
    np.testing.assert_array_equal(idx, space_filling_subset(S, 120, random_state=3))
    assert idx.size == np.unique(idx).size == 120
    assert np.unique(S[idx], axis=0).shape[0] == 120
    d = np.sqrt(((S[idx, None] - S[None, idx]) ** 2).sum(-1))
    random = rng.choice(300, 120, replace=False)
    d_random = np.sqrt(((S[random, None] - S[None, random]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    np.fill_diagonal(d_random, np.inf)
    assert d.min() > 3 * d_random.min()  # maximin: no two chosen positions close
    with pytest.raises(ValueError, match="subsample"):
        GPFieldLocalizer(subsample=1).fit(S[:20], S[:20, :1])
    with pytest.raises(ValueError, match="subsample"):
        GPFieldLocalizer(subsample="half").fit(S[:20], S[:20, :1])
    with pytest.raises(ValueError, match="n_screened_starts"):
        GPFieldLocalizer(n_screened_starts=-1).fit(S[:20], S[:20, :1])


def test_hyperparameters_on_a_subset_of_many_positions():
    """600 positions, hyperparameters on a space-filling subset of 300: the
    likelihood (2.4) on all positions at the subset optimum is within 5e-3
    (relative) of the full-data optimum, and localization is as accurate."""
    Z, S = smooth_fields(600, 3, random_state=5, scales=(1.5, 6))
    kw = dict(grid_resolution=30)
    full = GPFieldLocalizer(subsample=None, **kw).fit(Z, S)
    sub = GPFieldLocalizer(subsample=300, random_state=0, **kw)
    sub.fit(Z, S)
    assert sub.optimization_samples_.shape == (300,)
    np.testing.assert_array_equal(full.optimization_samples_, np.arange(600))
    # the stored likelihood is that of all positions at the fitted hyperparameters
    np.testing.assert_allclose(
        sub.log_marginal_likelihood_,
        sub.log_marginal_likelihood(np.log(sub.hyperparameters_)),
        rtol=1e-10,
    )
    full_lml = full.log_marginal_likelihood_
    loss = (full_lml - sub.log_marginal_likelihood_) / np.abs(full_lml)
    assert np.all(loss >= -1e-8)  # the full optimum is the better one
    assert loss.max() < 5e-3
    rmse_full = localization_rmse(S, full.predict(Z))
    rmse_sub = localization_rmse(S, sub.predict(Z))
    assert rmse_sub <= 1.05 * rmse_full
    # reproducible with random_state; "auto" keeps every position up to 1,000
    again = GPFieldLocalizer(subsample=300, random_state=0, **kw)
    again.fit(Z, S)
    np.testing.assert_array_equal(
        again.optimization_samples_, sub.optimization_samples_
    )
    np.testing.assert_array_equal(again.hyperparameters_, sub.hyperparameters_)
    assert GPFieldLocalizer(subsample=600)._optimization_samples(S, None).size == 600
    assert GPFieldLocalizer()._optimization_samples(S, None).size == 600
    assert GPFieldLocalizer()._optimization_samples(np.zeros((1001, 2)), 0).size == 400
    # a copy restricted to features keeps the subset
    kept = sub.select_features(np.array([1]))
    np.testing.assert_array_equal(kept.optimization_samples_, sub.optimization_samples_)
    pickle.loads(pickle.dumps(sub))
