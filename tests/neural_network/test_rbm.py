"""RBM math of the DBN (dissertation eqs. (5.13)-(5.18)): the numpy reference
implementation (`_reference_rbm`) against hand computations and enumeration, and the
torch pre-training against the reference."""

import itertools

import numpy as np
import pytest
from _reference_rbm import (
    cd_gradients,
    energy,
    fit_rbm,
    free_energy,
    hidden_probabilities,
    log_partition,
    pretrain_stack,
    reconstruction_error,
)
from scipy import integrate
from scipy.special import logsumexp
from scipy.stats import multivariate_normal


def _tiny_rbm(seed, n_visible=3, n_hidden=2, scale=0.7):
    rng = np.random.default_rng(seed)
    W = scale * rng.normal(size=(n_visible, n_hidden))
    b = 0.3 * rng.normal(size=n_visible)
    c = 0.3 * rng.normal(size=n_hidden)
    return W, b, c


def _states(n):
    return np.array(list(itertools.product((0.0, 1.0), repeat=n)))


def _sigm(x):
    return 1.0 / (1.0 + np.exp(-x))


@pytest.mark.parametrize("visible", ["gaussian", "bernoulli"])
def test_cd1_update_equals_hand_computation_of_eq_5_18(visible):
    """CD-1 (dissertation eq. (5.18), unit variance) written out element by element."""
    W, b, c = _tiny_rbm(0)
    data_rng = np.random.default_rng(1)
    if visible == "gaussian":
        v = data_rng.normal(size=(4, 3))
    else:
        v = (data_rng.random((4, 3)) < 0.5).astype(float)
    N, V, H = v.shape[0], *W.shape
    dW, db, dc, v1 = cd_gradients(v, W, b, c, np.random.default_rng(7), visible=visible)

    # the documented draws, in order: uniforms for h~, then the visible draw
    rng = np.random.default_rng(7)
    u_h = rng.random((N, H))
    noise = rng.standard_normal((N, V)) if visible == "gaussian" else rng.random((N, V))
    h_t = np.zeros((N, H))
    for t in range(N):
        for j in range(H):
            p = _sigm(sum(W[i, j] * v[t, i] for i in range(V)) + c[j])
            h_t[t, j] = 1.0 if u_h[t, j] < p else 0.0
    x_t = np.zeros((N, V))
    for t in range(N):
        for i in range(V):
            mean = b[i] + sum(h_t[t, j] * W[i, j] for j in range(H))
            if (
                visible == "gaussian"
            ):  # N(a_i + sigma_i sum_j h_j w_ij, sigma_i^2), sigma=1
                x_t[t, i] = mean + noise[t, i]
            else:
                x_t[t, i] = 1.0 if noise[t, i] < _sigm(mean) else 0.0
    p1 = np.zeros((N, H))
    for t in range(N):
        for j in range(H):
            p1[t, j] = _sigm(sum(W[i, j] * x_t[t, i] for i in range(V)) + c[j])
    hand_W = np.zeros((V, H))
    for i in range(V):
        for j in range(H):
            positive = sum(h_t[t, j] * v[t, i] for t in range(N)) / N
            negative = sum(p1[t, j] * x_t[t, i] for t in range(N)) / N
            hand_W[i, j] = positive - negative
    hand_c = np.array(
        [sum(h_t[t, j] - p1[t, j] for t in range(N)) / N for j in range(H)]
    )
    # visible bias: ascent on log P, the data term minus the reconstruction term
    hand_b = np.array(
        [
            sum((v[t, i] - b[i]) - (x_t[t, i] - b[i]) for t in range(N)) / N
            for i in range(V)
        ]
    )
    np.testing.assert_allclose(v1, x_t, rtol=1e-12)
    np.testing.assert_allclose(dW, hand_W, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dc, hand_c, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(db, hand_b, rtol=1e-12, atol=1e-15)


def test_cd_k_runs_k_gibbs_steps():
    W, b, c = _tiny_rbm(2)
    v = np.random.default_rng(0).normal(size=(5, 3))
    _, _, _, v1 = cd_gradients(v, W, b, c, np.random.default_rng(3), k=1)
    _, _, _, v3 = cd_gradients(v, W, b, c, np.random.default_rng(3), k=3)
    assert not np.allclose(v1, v3)
    with pytest.raises(ValueError, match="k must be"):
        cd_gradients(v, W, b, c, np.random.default_rng(3), k=0)
    with pytest.raises(ValueError, match="visible must be"):
        cd_gradients(v, W, b, c, np.random.default_rng(3), visible="poisson")


def test_bernoulli_log_z_from_free_energy_equals_brute_force():
    W, b, c = _tiny_rbm(3, n_visible=4, n_hidden=3, scale=1.5)
    V, H = _states(4), _states(3)
    # brute force over every (v, h) pair of E(v, h): Z = sum exp(-E)
    pairs_v = np.repeat(V, len(H), axis=0)
    pairs_h = np.tile(H, (len(V), 1))
    brute = logsumexp(-energy(pairs_v, pairs_h, W, b, c, visible="bernoulli"))
    # from the free energy: Z = sum_v exp(-F(v))
    from_free = logsumexp(-free_energy(V, W, b, c, visible="bernoulli"))
    assert from_free == pytest.approx(brute, rel=1e-12)
    assert log_partition(W, b, c, visible="bernoulli") == pytest.approx(
        brute, rel=1e-12
    )
    # P(v) sums to one
    p = np.exp(-free_energy(V, W, b, c, visible="bernoulli") - brute)
    assert p.sum() == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("visible", ["gaussian", "bernoulli"])
def test_free_energy_marginalises_the_hidden_units(visible):
    W, b, c = _tiny_rbm(4, n_visible=3, n_hidden=4)
    v = np.random.default_rng(0).normal(size=(6, 3))
    H = _states(4)
    for row in v:
        rows = np.repeat(row[None], len(H), axis=0)
        expected = -logsumexp(-energy(rows, H, W, b, c, visible=visible))
        got = free_energy(row[None], W, b, c, visible=visible)[0]
        assert got == pytest.approx(expected, rel=1e-12)


def test_gaussian_bernoulli_marginal_is_the_reference_mixture():
    """p(v) = sum_h pi_h N(v; b + W h, I), pi_h ~ exp(c^T h + ||b+Wh||^2/2 - ||b||^2/2)."""
    W, b, c = _tiny_rbm(5, n_visible=2, n_hidden=3, scale=0.9)
    H = _states(3)
    log_pi = H @ c + 0.5 * (np.sum((H @ W.T + b) ** 2, axis=1) - b @ b)
    pi = np.exp(log_pi - logsumexp(log_pi))
    log_z = log_partition(W, b, c, visible="gaussian")
    for v in np.random.default_rng(1).normal(size=(5, 2)):
        mixture = sum(
            p * multivariate_normal(mean=b + W @ h, cov=np.eye(2)).pdf(v)
            for p, h in zip(pi, H)
        )
        model = np.exp(-free_energy(v[None], W, b, c) - log_z)[0]
        assert model == pytest.approx(mixture, rel=1e-10)
    # and the density integrates to one (numerical quadrature)
    total, _ = integrate.dblquad(
        lambda y, x: np.exp(-free_energy(np.array([[x, y]]), W, b, c)[0] - log_z),
        -12,
        12,
        -12,
        12,
        epsabs=1e-10,
    )
    assert total == pytest.approx(1.0, abs=1e-7)


def test_cd_training_raises_the_exact_log_likelihood():
    """CD-1 ascends the true likelihood of a tiny Bernoulli RBM (log Z exact)."""
    rng = np.random.default_rng(0)
    prototypes = np.array([[1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1]], dtype=float)
    X = prototypes[rng.integers(0, 2, 400)]
    X = np.abs(X - (rng.random(X.shape) < 0.05))

    def mean_log_likelihood(params):
        W, b, c = params
        return -free_energy(X, W, b, c, "bernoulli").mean() - log_partition(
            W, b, c, "bernoulli"
        )

    from _reference_rbm import init_rbm

    start = init_rbm(X, 4, np.random.default_rng(1), visible="bernoulli")
    trained, errors = fit_rbm(
        X,
        4,
        np.random.default_rng(1),
        visible="bernoulli",
        n_epochs=30,
        learning_rate=0.1,
        batch_size=20,
        params=start,
    )
    assert mean_log_likelihood(trained) > mean_log_likelihood(start) + 0.5
    assert errors[-1] < reconstruction_error(X, *start, "bernoulli")


def test_pretraining_lowers_reconstruction_error():
    rng = np.random.default_rng(0)
    latent = rng.normal(size=(600, 3))
    X = latent @ rng.normal(size=(3, 20)) + 0.1 * rng.normal(size=(600, 20))
    X = ((X - X.mean(0)) / X.std(0)).astype(np.float32)
    layers, errors = pretrain_stack(
        X,
        [32, 8],
        np.random.default_rng(1),
        n_epochs=15,
        learning_rate=0.01,
        batch_size=20,
    )
    W, b, c = layers[0]
    assert W.dtype == np.float32
    untrained = reconstruction_error(X, 0.01 * W / np.abs(W).max(), b, np.zeros_like(c))
    assert untrained > 0.9  # no structure: the reconstruction is about the mean
    assert errors[0][-1] < 0.5 * untrained
    assert errors[0][-1] < errors[0][0]
    # the second (Bernoulli) RBM also improves on its own input
    H1 = hidden_probabilities(X, W, c)
    W2, b2, c2 = layers[1]
    assert errors[1][-1] == pytest.approx(
        reconstruction_error(H1, W2, b2, c2, "bernoulli")
    )
    assert errors[1][-1] < errors[1][0]


def test_log_partition_refuses_large_hidden_layers():
    with pytest.raises(ValueError, match="n_hidden"):
        log_partition(np.zeros((2, 30)), np.zeros(2), np.zeros(30))


class _ReplayRng:
    """A numpy-Generator stand-in that returns pre-drawn arrays in order."""

    def __init__(self, draws):
        self._draws = list(draws)

    def _next(self, shape):
        draw = self._draws.pop(0)
        assert draw.shape == tuple(shape)
        return draw

    def random(self, shape):
        return self._next(shape)

    def standard_normal(self, shape):
        return self._next(shape)


@pytest.mark.parametrize("visible", ["gaussian", "bernoulli"])
@pytest.mark.parametrize("k", [1, 3])
def test_torch_cd_step_equals_the_numpy_reference(visible, k):
    """The vectorised torch update is lr times the numpy CD-k gradients (5.18)."""
    torch = pytest.importorskip("torch")
    from sklearn_predmodels.neural_network._rbm_torch import cd_step

    W, b, c = _tiny_rbm(6, n_visible=5, n_hidden=4)
    data_rng = np.random.default_rng(2)
    if visible == "gaussian":
        v = data_rng.normal(size=(7, 5))
    else:
        v = (data_rng.random((7, 5)) < 0.5).astype(float)
    N, V, H = 7, 5, 4
    # the documented draw order, replayed from a copy of the generator
    replay = torch.Generator().manual_seed(11)
    draws = [torch.rand((N, H), generator=replay, dtype=torch.float64)]
    for step in range(k):
        if visible == "gaussian":
            draws.append(torch.randn((N, V), generator=replay, dtype=torch.float64))
        else:
            draws.append(torch.rand((N, V), generator=replay, dtype=torch.float64))
        if step < k - 1:
            draws.append(torch.rand((N, H), generator=replay, dtype=torch.float64))
    dW, db, dc, v_ref = cd_gradients(
        v, W, b, c, _ReplayRng([d.numpy() for d in draws]), visible=visible, k=k
    )
    Wt, bt, ct = (torch.tensor(a) for a in (W, b, c))
    v_k = cd_step(
        torch,
        torch.tensor(v),
        Wt,
        bt,
        ct,
        torch.Generator().manual_seed(11),
        learning_rate=0.5,
        visible=visible,
        k=k,
    )
    np.testing.assert_allclose(v_k.numpy(), v_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Wt.numpy(), W + 0.5 * dW, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(bt.numpy(), b + 0.5 * db, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ct.numpy(), c + 0.5 * dc, rtol=1e-12, atol=1e-14)


def test_torch_pretraining_matches_numpy_quality_and_is_reproducible():
    """Same data as the numpy stack test: the torch stack learns the structure."""
    torch = pytest.importorskip("torch")
    from sklearn_predmodels.neural_network import _rbm_torch

    rng = np.random.default_rng(0)
    latent = rng.normal(size=(600, 3))
    X = latent @ rng.normal(size=(3, 20)) + 0.1 * rng.normal(size=(600, 20))
    X = torch.from_numpy(((X - X.mean(0)) / X.std(0)).astype(np.float32))

    def run(seed):
        return _rbm_torch.pretrain_stack(
            torch,
            X,
            [32, 8],
            torch.Generator().manual_seed(seed),
            n_epochs=15,
            learning_rate=0.01,
            batch_size=20,
        )

    state = torch.get_rng_state()
    layers, errors = run(1)
    assert torch.equal(torch.get_rng_state(), state)  # the global RNG is unused
    W, b, c = layers[0]
    assert W.dtype == np.float32 and W.shape == (20, 32)
    Xn = X.numpy()
    assert errors[0][-1] == pytest.approx(reconstruction_error(Xn, W, b, c), rel=1e-4)
    untrained = reconstruction_error(Xn, 0.01 * W / np.abs(W).max(), b, 0 * c)
    assert errors[0][-1] < 0.5 * untrained
    assert errors[1][-1] < errors[1][0]
    again, _ = run(1)
    other, _ = run(2)
    np.testing.assert_array_equal(again[1][0], layers[1][0])
    assert not np.allclose(other[0][0], W)
