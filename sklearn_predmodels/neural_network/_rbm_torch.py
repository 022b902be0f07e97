"""Vectorised CD-k pre-training of RBM stacks in torch (dissertation section 5.4).

The dissertation's eqs. (5.14)-(5.18) with unit visible variance, written as
in-place torch updates of whole mini-batches. Every random draw comes from a
``torch.Generator`` owned by the caller (never torch's process-global
generator), in this order per mini-batch: ``rand(N, H)`` for the sampled hidden
states, then per Gibbs step one visible draw (``randn`` or ``rand`` of
``(N, V)``) and, except after the last step, one ``rand(N, H)``. The numpy
reference implementation in ``tests/_reference_rbm.py`` follows the same order,
and the tests check these updates against it.

Shapes: ``v`` is ``(n_samples, n_visible)``, ``W`` is ``(n_visible, n_hidden)``,
``b`` is ``(n_visible,)`` and ``c`` is ``(n_hidden,)``.
"""

import time

import numpy as np


def _bernoulli(torch, p, generator):
    draw = torch.rand(p.shape, generator=generator, dtype=p.dtype, device=p.device)
    return (draw < p).to(p.dtype)


def cd_step(torch, v, W, b, c, generator, *, learning_rate, visible="gaussian", k=1):
    """One CD-k update of ``(W, b, c)`` in place on the mini-batch ``v``.

    ``W += eps (v^T h~ - v~_k^T P(h | v~_k)) / N``, ``c += eps (mean(h~) -
    mean(P(h | v~_k)))`` and ``b += eps (mean(v) - mean(v~_k))``: the
    dissertation's eq. (5.18) with unit visible variance, the visible-bias rule
    with the sign of gradient ascent (the printed equation flips it).

    Parameters
    ----------
    torch : module
    v : torch.Tensor of shape (n_samples, n_visible)
    W, b, c : torch.Tensor
        Updated in place.
    generator : torch.Generator
        Source of every random draw, on the tensors' device.
    learning_rate : float
        epsilon of eq. (5.18).
    visible : {"gaussian", "bernoulli"}
    k : int
        Gibbs steps.

    Returns
    -------
    v_k : torch.Tensor of shape (n_samples, n_visible)
        The reconstruction after ``k`` Gibbs steps.
    """
    h0 = _bernoulli(torch, torch.sigmoid(torch.addmm(c, v, W)), generator)
    h = h0
    for step in range(k):
        mean = torch.addmm(b, h, W.T)
        if visible == "gaussian":
            v_k = mean + torch.randn(
                mean.shape, generator=generator, dtype=mean.dtype, device=mean.device
            )
        else:
            v_k = _bernoulli(torch, torch.sigmoid(mean), generator)
        if step < k - 1:
            h = _bernoulli(torch, torch.sigmoid(torch.addmm(c, v_k, W)), generator)
    p_k = torch.sigmoid(torch.addmm(c, v_k, W))
    scale = learning_rate / v.shape[0]
    W.addmm_(v.T, h0, alpha=scale).addmm_(v_k.T, p_k, alpha=-scale)
    c.add_(h0.mean(dim=0) - p_k.mean(dim=0), alpha=learning_rate)
    b.add_(v.mean(dim=0) - v_k.mean(dim=0), alpha=learning_rate)
    return v_k


def _reconstruction_error(torch, X, W, b, c, visible, chunk=8192):
    """Mean squared error of the mean-field reconstruction, in chunks."""
    total = 0.0
    for first in range(0, X.shape[0], chunk):
        v = X[first : first + chunk]
        mean = torch.addmm(b, torch.sigmoid(torch.addmm(c, v, W)), W.T)
        if visible == "bernoulli":
            mean = torch.sigmoid(mean)
        total += float(((v - mean) ** 2).sum())
    return total / X.numel()


def hidden_probabilities(torch, X, W, c, chunk=8192):
    """``P(h = 1 | v) = sigm(X W + c)`` of every row, in chunks (dissertation eq. (5.15))."""
    return torch.cat(
        [
            torch.sigmoid(torch.addmm(c, X[first : first + chunk], W))
            for first in range(0, X.shape[0], chunk)
        ]
    )


def _init_rbm(torch, X, n_hidden, generator, visible, scale=0.01):
    """Small random weights, zero hidden biases, visible biases matching the data mean."""
    W = scale * torch.randn(
        (X.shape[1], n_hidden), generator=generator, dtype=X.dtype, device=X.device
    )
    mean = X.mean(dim=0)
    if visible == "gaussian":
        b = mean.clone()
    else:
        p = mean.clamp(1e-3, 1 - 1e-3)
        b = torch.log(p / (1.0 - p))
    return W, b, torch.zeros(n_hidden, dtype=X.dtype, device=X.device)


def fit_rbm(
    torch,
    X,
    n_hidden,
    generator,
    *,
    visible="gaussian",
    n_epochs=1,
    learning_rate=0.001,
    batch_size=100,
    k=1,
    report=None,
    name="RBM",
):
    """Train one RBM by mini-batch CD-k (dissertation eq. (5.18)) on a torch tensor.

    Each epoch visits the rows in an order drawn by ``torch.randperm`` from
    ``generator``. ``report`` (a
    :class:`~sklearn_predmodels.utils._progress.VerboseReporter` or None)
    receives one line per epoch, labelled ``name``.

    Returns
    -------
    (W, b, c) : tuple of torch.Tensor
    errors : list of float
        Reconstruction error of ``X`` after each epoch.
    """
    W, b, c = _init_rbm(torch, X, n_hidden, generator, visible)
    n_samples = X.shape[0]
    batch_size = max(1, min(int(batch_size), n_samples))
    errors = []
    for epoch in range(n_epochs):
        start = time.perf_counter()
        order = torch.randperm(n_samples, generator=generator, device=X.device)
        for first in range(0, n_samples, batch_size):
            batch = X[order[first : first + batch_size]]
            cd_step(
                torch,
                batch,
                W,
                b,
                c,
                generator,
                learning_rate=learning_rate,
                visible=visible,
                k=k,
            )
        if not bool(torch.isfinite(W).all()):
            raise FloatingPointError(
                f"{name} pre-training diverged; lower pretrain_learning_rate."
            )
        errors.append(_reconstruction_error(torch, X, W, b, c, visible))
        if report is not None:
            report(
                f"{name} epoch {epoch + 1}/{n_epochs}: reconstruction error "
                f"{errors[-1]:.5f} ({time.perf_counter() - start:.2f} s)"
            )
    return (W, b, c), errors


def pretrain_stack(
    torch,
    X,
    hidden_layer_sizes,
    generator,
    *,
    n_epochs=1,
    learning_rate=0.001,
    batch_size=100,
    k=1,
    report=None,
):
    """Greedy layer-wise pre-training of a DBN in torch (dissertation Fig. 5.4).

    The first RBM is Gaussian-Bernoulli on ``X`` (standardised); each next one is
    Bernoulli-Bernoulli on the hidden probabilities ``P(h | v)`` of the one below.

    Parameters
    ----------
    torch : module
    X : torch.Tensor of shape (n_samples, n_features)
    hidden_layer_sizes : list of int
    generator : torch.Generator
    n_epochs, learning_rate, batch_size, k
        CD epochs, step ``eps``, mini-batch size and Gibbs steps of every RBM.
    report : VerboseReporter or None
        Receives each RBM's per-epoch reconstruction error.

    Returns
    -------
    layers : list of (W, b, c) float32 numpy arrays
    errors : list of list of float
        Per layer, the reconstruction error after each epoch.
    """
    layers, errors = [], []
    data = X
    for depth, n_hidden in enumerate(hidden_layer_sizes):
        visible = "gaussian" if depth == 0 else "bernoulli"
        params, err = fit_rbm(
            torch,
            data,
            n_hidden,
            generator,
            visible=visible,
            n_epochs=n_epochs,
            learning_rate=learning_rate,
            batch_size=batch_size,
            k=k,
            report=report,
            name=f"RBM-{depth + 1} ({visible}, {data.shape[1]}x{n_hidden})",
        )
        layers.append(tuple(np.ascontiguousarray(p.cpu().numpy()) for p in params))
        errors.append(err)
        if depth + 1 < len(hidden_layer_sizes):
            data = hidden_probabilities(torch, data, params[0], params[2])
    return layers, errors
