"""Reference numpy RBMs: energies, free energies and CD-k (dissertation section 5.4).

A test oracle, not library code: pure numpy functions on arrays that the tests
compare the torch pre-training of :class:`~sklearn_predmodels.DBNRegressor`
(``sklearn_predmodels.neural_network._rbm_torch``) against, draw for draw. Two
kinds of visible units:

``"gaussian"``
    Unit-variance Gaussian visible units on standardised inputs, Bernoulli hidden
    units (the dissertation's eqs. (5.14)-(5.15) with sigma_i = 1):
    ``E(v, h) = ||v - b||^2 / 2 - c^T h - v^T W h``.
``"bernoulli"``
    Bernoulli visible and hidden units:
    ``E(v, h) = -b^T v - c^T h - v^T W h``.

Shapes: ``v`` is ``(n_samples, n_visible)``, ``h`` is ``(n_samples, n_hidden)``,
``W`` is ``(n_visible, n_hidden)``, ``b`` is ``(n_visible,)`` and ``c`` is
``(n_hidden,)``. Every function keeps the dtype of its inputs.
"""

import itertools

import numpy as np
from scipy.special import expit, logsumexp

VISIBLE_TYPES = ("gaussian", "bernoulli")


def _check_visible(visible):
    if visible not in VISIBLE_TYPES:
        raise ValueError(f"visible must be one of {VISIBLE_TYPES}; got {visible!r}.")


def _softplus(x):
    return np.logaddexp(0.0, x)


def hidden_probabilities(v, W, c):
    """``P(h_j = 1 | v) = sigm(sum_i w_ij v_i + c_j)`` (dissertation eq. (5.15))."""
    return expit(v @ W + c)


def visible_mean(h, W, b, visible="gaussian"):
    """Mean of ``P(v | h)``: ``b + W h`` (Gaussian, dissertation eq. (5.15)) or ``sigm(b + W h)``."""
    _check_visible(visible)
    activation = h @ W.T + b
    return activation if visible == "gaussian" else expit(activation)


def energy(v, h, W, b, c, visible="gaussian"):
    """Energy ``E(v, h)`` of each row pair (dissertation eq. (5.14), unit variance).

    Returns
    -------
    energy : ndarray of shape (n_samples,)
    """
    _check_visible(visible)
    interaction = np.einsum("ni,ij,nj->n", v, W, h)
    if visible == "gaussian":
        visible_term = 0.5 * np.sum((v - b) ** 2, axis=1)
    else:
        visible_term = -(v @ b)
    return visible_term - h @ c - interaction


def free_energy(v, W, b, c, visible="gaussian"):
    """Free energy ``F(v) = -log sum_h exp(-E(v, h))``, so ``P(v) = exp(-F(v)) / Z``.

    Gaussian: ``||v - b||^2 / 2 - sum_j softplus(c_j + v^T W_j)``;
    Bernoulli: ``-b^T v - sum_j softplus(c_j + v^T W_j)``.
    """
    _check_visible(visible)
    hidden_term = _softplus(v @ W + c).sum(axis=1)
    if visible == "gaussian":
        return 0.5 * np.sum((v - b) ** 2, axis=1) - hidden_term
    return -(v @ b) - hidden_term


def _all_binary_states(n, dtype=np.float64):
    return np.array(list(itertools.product((0, 1), repeat=n)), dtype=dtype).reshape(
        -1, n
    )


def log_partition(W, b, c, visible="gaussian"):
    """Exact ``log Z`` by enumerating the ``2**n_hidden`` hidden states.

    Bernoulli visible units: ``log Z = logsumexp_h [c^T h + sum_i softplus(b_i + (W h)_i)]``.
    Gaussian (unit-variance) visible units integrate in closed form:
    ``log Z = (n_visible / 2) log(2 pi) + logsumexp_h [c^T h + (||b + W h||^2 - ||b||^2) / 2]``
    (so ``p(v) = sum_h pi_h N(v; b + W h, I)``). Feasible for ``n_hidden`` up to ~20.
    """
    _check_visible(visible)
    n_visible, n_hidden = W.shape
    if n_hidden > 24:
        raise ValueError(
            f"log_partition enumerates 2**n_hidden states; n_hidden={n_hidden}."
        )
    H = _all_binary_states(n_hidden, dtype=np.float64)
    W, b, c = (np.asarray(a, dtype=np.float64) for a in (W, b, c))
    mean = H @ W.T + b
    if visible == "bernoulli":
        return float(logsumexp(H @ c + _softplus(mean).sum(axis=1)))
    log_weights = H @ c + 0.5 * (np.sum(mean**2, axis=1) - b @ b)
    return float(0.5 * n_visible * np.log(2.0 * np.pi) + logsumexp(log_weights))


def sample_hidden(v, W, c, rng):
    """Draw ``h ~ P(h | v)``: one ``rng.random`` call of shape ``(n_samples, n_hidden)``."""
    p = hidden_probabilities(v, W, c)
    return (rng.random(p.shape) < p).astype(v.dtype), p


def sample_visible(h, W, b, rng, visible="gaussian"):
    """Draw ``v ~ P(v | h)`` (dissertation eq. (5.15)).

    Gaussian: ``b + W h + rng.standard_normal``; Bernoulli: ``rng.random < sigm(b + W h)``.
    One call to ``rng`` of shape ``(n_samples, n_visible)``.
    """
    mean = visible_mean(h, W, b, visible)
    if visible == "gaussian":
        return mean + rng.standard_normal(mean.shape).astype(mean.dtype, copy=False)
    return (rng.random(mean.shape) < mean).astype(mean.dtype)


def cd_gradients(v, W, b, c, rng, *, visible="gaussian", k=1):
    """Contrastive-divergence (CD-k) estimates of the log-likelihood gradient.

    Follows the dissertation's eqs. (5.17)-(5.18) with unit visible variance: the positive phase
    uses hidden states ``h~ ~ P(h | v)`` sampled from the data, the chain then
    alternates ``v~ ~ P(v | h~)`` and ``h~ ~ P(h | v~)`` for ``k`` full steps, and the
    negative phase uses the probabilities ``P(h = 1 | v~_k)``::

        dW = (v^T h~ - v~_k^T P(h | v~_k)) / N
        dc = mean(h~) - mean(P(h | v~_k))
        db = mean(v) - mean(v~_k)

    Random draws, in order: ``rng.random((N, H))`` for ``h~``, then per step one
    visible draw (``standard_normal`` or ``random`` of ``(N, V)``) and, except after
    the last step, one ``rng.random((N, H))``.

    Returns
    -------
    dW, db, dc : ndarrays
        Ascent directions: add ``learning_rate`` times them to the parameters.
    v_k : ndarray of shape (n_samples, n_visible)
        The reconstruction after ``k`` Gibbs steps.
    """
    _check_visible(visible)
    if k < 1:
        raise ValueError(f"k must be >= 1; got {k}.")
    n_samples = v.shape[0]
    h0, _ = sample_hidden(v, W, c, rng)
    h = h0
    for step in range(k):
        v_k = sample_visible(h, W, b, rng, visible)
        if step < k - 1:
            h, _ = sample_hidden(v_k, W, c, rng)
    p_k = hidden_probabilities(v_k, W, c)
    dW = (v.T @ h0 - v_k.T @ p_k) / n_samples
    dc = h0.mean(axis=0) - p_k.mean(axis=0)
    db = v.mean(axis=0) - v_k.mean(axis=0)
    return dW, db, dc, v_k


def reconstruction_error(v, W, b, c, visible="gaussian"):
    """Mean squared error of the mean-field reconstruction ``E[v | h = P(h | v)]``."""
    reconstruction = visible_mean(hidden_probabilities(v, W, c), W, b, visible)
    return float(np.mean((v - reconstruction) ** 2))


def init_rbm(X, n_hidden, rng, *, visible="gaussian", scale=0.01):
    """Small random weights, zero hidden biases, visible biases matching the data mean."""
    _check_visible(visible)
    dtype = X.dtype
    W = (scale * rng.standard_normal((X.shape[1], n_hidden))).astype(dtype)
    mean = X.mean(axis=0)
    if visible == "gaussian":
        b = mean.astype(dtype)
    else:
        p = np.clip(mean, 1e-3, 1 - 1e-3)
        b = np.log(p / (1.0 - p)).astype(dtype)
    return W, b, np.zeros(n_hidden, dtype=dtype)


def fit_rbm(
    X,
    n_hidden,
    rng,
    *,
    visible="gaussian",
    n_epochs=1,
    learning_rate=0.01,
    batch_size=100,
    k=1,
    params=None,
    name="RBM",
):
    """Train one RBM by mini-batch CD-k (dissertation eq. (5.18)).

    Parameters
    ----------
    X : ndarray of shape (n_samples, n_visible)
        Standardised data (Gaussian) or values in [0, 1] (Bernoulli).
    n_hidden : int
    rng : numpy.random.Generator
    params : tuple (W, b, c) or None
        Start from these (copied) instead of :func:`init_rbm`.

    Returns
    -------
    (W, b, c) : tuple of ndarrays
    errors : list of float
        Reconstruction error of ``X`` after each epoch.
    """
    if params is None:
        W, b, c = init_rbm(X, n_hidden, rng, visible=visible)
    else:
        W, b, c = (np.array(a, dtype=X.dtype, copy=True) for a in params)
    lr = X.dtype.type(learning_rate)
    n_samples = X.shape[0]
    batch_size = max(1, min(int(batch_size), n_samples))
    errors = []
    for _ in range(n_epochs):
        order = rng.permutation(n_samples)
        for first in range(0, n_samples, batch_size):
            batch = X[order[first : first + batch_size]]
            dW, db, dc, _ = cd_gradients(batch, W, b, c, rng, visible=visible, k=k)
            W += lr * dW
            b += lr * db
            c += lr * dc
        errors.append(reconstruction_error(X, W, b, c, visible))
        if not np.all(np.isfinite(W)):
            raise FloatingPointError(
                f"{name} pre-training diverged; lower pretrain_learning_rate."
            )
    return (W, b, c), errors


def pretrain_stack(
    X,
    hidden_layer_sizes,
    rng,
    *,
    n_epochs=1,
    learning_rate=0.01,
    batch_size=100,
    k=1,
):
    """Greedy layer-wise pre-training of a DBN (dissertation Fig. 5.4).

    The first RBM is Gaussian-Bernoulli on ``X`` (standardised); each next one is
    Bernoulli-Bernoulli on the hidden probabilities ``P(h | v)`` of the one below.

    Returns
    -------
    layers : list of (W, b, c)
    errors : list of list of float
        Per layer, the reconstruction error after each epoch.
    """
    layers, errors = [], []
    data = X
    for depth, n_hidden in enumerate(hidden_layer_sizes):
        visible = "gaussian" if depth == 0 else "bernoulli"
        params, err = fit_rbm(
            data,
            n_hidden,
            rng,
            visible=visible,
            n_epochs=n_epochs,
            learning_rate=learning_rate,
            batch_size=batch_size,
            k=k,
            name=f"RBM-{depth + 1} ({visible}, {data.shape[1]}x{n_hidden})",
        )
        layers.append(params)
        errors.append(err)
        data = hidden_probabilities(data, params[0], params[2])
    return layers, errors
