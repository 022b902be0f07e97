"""torch and skorch pieces of :class:`DBNRegressor`: threads, RNG, batches, module.

Everything random here draws from a ``torch.Generator`` owned by one fit, never
from torch's process-global generator, so concurrent fits with the same
``random_state`` in several Python threads give the same result as a serial fit.
torch and skorch are passed in (imported lazily by the estimator).
"""

import os
import threading
from contextlib import contextmanager

import numpy as np

_THREADS_LOCK = threading.Lock()
_THREADS_STATE = {"depth": 0, "saved": None}

# Multiply-adds of the widest layer for one mini-batch below which a fit with
# ``n_jobs=None`` runs in one thread: the operations of smaller networks are too
# short to share between threads.
_SMALL_WORK = 4_000_000

# The most threads ``n_jobs=None`` gives a large network.
_MAX_AUTO_THREADS = 4


def physical_cores():
    """Physical CPU cores (joblib's count; logical cores when unknown)."""
    from joblib import cpu_count

    return max(1, int(cpu_count(only_physical_cores=True)))


def max_threads():
    """The most intra-op threads a fit uses: the CPUs of the machine."""
    return max(1, os.cpu_count() or 1)


def resolve_n_jobs(n_jobs, widest_layer, batch_size):
    """Intra-op torch threads of a fit, from its ``n_jobs`` parameter.

    ``None``: one thread when the widest layer's multiply-adds per mini-batch
    (``widest_layer * batch_size``) are below ``4e6``, else
    ``min(physical cores, 4)``. An int is resolved by
    :func:`joblib.effective_n_jobs` (a negative count is counted back from the
    CPUs, ``-1`` is all of them) and used up to :func:`max_threads` (more
    threads than CPUs only wait on each other, and an OpenMP runtime asked for
    millions of threads aborts the process). The count depends only on these
    arguments and the machine's cores, never on its load.
    """
    if n_jobs is None:
        if widest_layer * batch_size < _SMALL_WORK:
            return 1
        return min(physical_cores(), _MAX_AUTO_THREADS)
    from joblib import effective_n_jobs

    return int(max(1, min(effective_n_jobs(int(n_jobs)), max_threads())))


@contextmanager
def torch_threads(torch, threads):
    """Use ``threads`` intra-op torch threads inside the block, then restore.

    torch's thread count is process-wide: nested or concurrent blocks share one
    saved value, restored when the last block leaves (the count inside is the
    last one requested). ``threads=None`` leaves torch's count alone.
    """
    if threads is None:
        yield
        return
    with _THREADS_LOCK:
        if _THREADS_STATE["depth"] == 0:
            _THREADS_STATE["saved"] = torch.get_num_threads()
        _THREADS_STATE["depth"] += 1
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)
    try:
        yield
    finally:
        with _THREADS_LOCK:
            _THREADS_STATE["depth"] -= 1
            if _THREADS_STATE["depth"] == 0:
                torch.set_num_threads(_THREADS_STATE["saved"])


def make_generator(torch, seed, device):
    """A ``torch.Generator`` on ``device`` seeded with ``seed``."""
    return torch.Generator(device=device).manual_seed(int(seed))


def glorot_sigmoid(torch, generator, fan_in, fan_out):
    """scikit-learn's MLP initialisation for logistic units (bound sqrt(2 / (in + out))).

    Returns ``W`` of shape (fan_in, fan_out) and zero biases as float32 numpy arrays.
    """
    bound = np.sqrt(2.0 / (fan_in + fan_out))
    draw = torch.rand((fan_in, fan_out), generator=generator, dtype=torch.float64)
    W = ((2.0 * draw - 1.0) * bound).numpy().astype(np.float32)
    return W, np.zeros(fan_out, dtype=np.float32)


def seeded_dropout_class(torch):
    """``nn.Dropout`` whose masks come from its ``generator`` attribute (if set).

    Created once (torch is imported lazily) and published as the module-level name
    ``SeededDropout``, so modules holding it pickle by reference.
    """
    cls = globals().get("SeededDropout")
    if cls is not None:
        return cls

    class SeededDropout(torch.nn.Dropout):
        """Inverted dropout (scale ``1 / (1 - p)`` in training, identity in eval).

        Equivalent to the dissertation's rule of multiplying the weights by the
        keep probability at test time (section 5.5.1); masks are drawn from
        ``self.generator``, which the fit sets and clears.
        """

        generator = None

        def forward(self, x):
            if not self.training or self.p == 0:
                return x
            keep = 1.0 - self.p
            mask = torch.empty_like(x).bernoulli_(keep, generator=self.generator)
            return x * mask / keep

        def __getstate__(self):
            state = super().__getstate__().copy()
            state.pop("generator", None)
            return state

    SeededDropout.__module__ = __name__
    SeededDropout.__qualname__ = "SeededDropout"
    globals()["SeededDropout"] = SeededDropout
    return SeededDropout


def build_module(torch, layers, dropout):
    """Unfold ``layers`` [(W (in, out), bias (out,)), ...] into a sigmoid MLP.

    Dropout (if any) is applied to the input of every linear layer, i.e. to the
    visible and the hidden units (dissertation section 5.5.1, "neural network
    with dropouts"). The last layer is the sigmoid regression output layer
    (dissertation Fig. 5.4). The linear layers skip torch's default initialisation (which would draw
    from the global RNG) and take the given weights.
    """
    nn = torch.nn
    dropout_cls = seeded_dropout_class(torch)
    modules = []
    for W, bias in layers:
        if dropout > 0:
            modules.append(dropout_cls(dropout))
        linear = torch.nn.utils.skip_init(nn.Linear, W.shape[0], W.shape[1])
        with torch.no_grad():
            linear.weight.copy_(torch.from_numpy(np.ascontiguousarray(W.T)))
            linear.bias.copy_(torch.from_numpy(np.ascontiguousarray(bias)))
        modules += [linear, nn.Sigmoid()]
    return nn.Sequential(*modules)


def set_dropout_generator(module, generator):
    """Point every seeded dropout layer of ``module`` at ``generator`` (or None)."""
    cls = globals().get("SeededDropout")
    for layer in module.modules():
        if cls is not None and isinstance(layer, cls):
            layer.generator = generator


def module_architecture(torch, module):
    """(layer sizes [in, h1, ..., out], dropout) of a module from :func:`build_module`."""
    linear = [m for m in module if isinstance(m, torch.nn.Linear)]
    dropouts = [m.p for m in module if isinstance(m, torch.nn.Dropout)]
    sizes = [linear[0].in_features] + [m.out_features for m in linear]
    return sizes, (dropouts[0] if dropouts else 0.0)


class BatchIterator:
    """skorch iterator over mini-batches sliced from whole tensors.

    Replaces torch's ``DataLoader`` (which fetches and collates one row at a
    time): each epoch draws one permutation from ``generator`` (if ``shuffle``)
    and yields ``(X[rows], y[rows])`` slices of ``batch_size`` rows.

    Parameters
    ----------
    dataset : skorch.dataset.Dataset
        Holding tensors ``X`` and ``y`` of equal length.
    batch_size : int
    shuffle : bool, default=False
    generator : torch.Generator or None, default=None
        Source of the permutations (CPU generator).
    """

    def __init__(self, dataset, batch_size, shuffle=False, generator=None):
        self.X, self.y = dataset.X, dataset.y
        self.batch_size = int(batch_size)
        self.shuffle = shuffle
        self.generator = generator

    def __len__(self):
        return -(-len(self.X) // self.batch_size)

    def __iter__(self):
        import torch

        X, y, n = self.X, self.y, len(self.X)
        if self.shuffle and n > 1:
            order = torch.randperm(n, generator=self.generator).to(X.device)
            X, y = X[order], y[order]
        for first in range(0, n, self.batch_size):
            yield X[first : first + self.batch_size], y[first : first + self.batch_size]


def epoch_line(row):
    """The progress line of one epoch's row of a skorch history."""
    valid = row.get("valid_loss")
    return (
        f"epoch {row['epoch']:d}: train loss {row['train_loss']:.6g}"
        + ("" if valid is None else f", validation loss {valid:.6g}")
        + f" ({row.get('dur', float('nan')):.3f} s)"
    )


def epoch_log_callback(skorch, report):
    """A skorch callback that sends each epoch's losses to ``report`` (or nothing).

    ``report`` is a :class:`~sklearn_predmodels.utils._progress.VerboseReporter`
    or None.
    """

    class EpochLog(skorch.callbacks.Callback):
        def on_epoch_end(self, net, **kwargs):
            if report is not None:
                report(epoch_line(net.history[-1]))

    return EpochLog()


def _to_numpy_tree(obj):
    """Tensors in nested dicts / lists / tuples -> numpy arrays (for persistence)."""
    import torch

    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu().numpy().copy()
    if isinstance(obj, dict):
        return {key: _to_numpy_tree(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_numpy_tree(value) for value in obj)
    return obj


def _to_tensor_tree(torch, obj, device):
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.array(obj)).to(device)
    if isinstance(obj, dict):
        return {
            key: _to_tensor_tree(torch, value, device) for key, value in obj.items()
        }
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_tensor_tree(torch, value, device) for value in obj)
    return obj


def net_to_state(torch, net):
    """A fitted skorch net as plain Python / numpy (no torch objects).

    Keeps the architecture, the module's and the optimiser's state dicts (as numpy
    arrays) and the history, enough for :func:`state_to_net` to rebuild a net that
    predicts identically and continues training (``warm_start``) where it stopped.
    """
    sizes, dropout = module_architecture(torch, net.module_)
    module_state = {
        key: value.detach().cpu().numpy().copy()
        for key, value in net.module_.state_dict().items()
    }
    optimizer_state = _to_numpy_tree(net.optimizer_.state_dict())
    # Adam's step counters are 0-d tensors: keep them as arrays of their dtype
    return {
        "sizes": [int(s) for s in sizes],
        "dropout": float(dropout),
        "module_state": module_state,
        "optimizer": "adam" if isinstance(net.optimizer_, torch.optim.Adam) else "sgd",
        "optimizer_state": optimizer_state,
        "lr": float(net.lr),
        "batch_size": int(net.batch_size),
        # epoch rows without their per-batch records
        "history": [
            {key: value for key, value in row.items() if key != "batches"}
            for row in net.history
        ],
    }


_STATE_KEYS = (
    "sizes",
    "dropout",
    "module_state",
    "optimizer",
    "optimizer_state",
    "lr",
    "batch_size",
    "history",
)


def check_net_state(state):
    """ValueError naming what is missing or malformed in a stored network state.

    ``state`` is the dictionary of :func:`net_to_state` as found in a pickle or a
    ``skops`` file; a damaged or tampered one is refused before any of it is used.
    """
    what = "the stored network state (net_) of the DBNRegressor"
    if not isinstance(state, dict):
        raise ValueError(f"{what} must be a dict; got {type(state).__name__}.")
    missing = [key for key in _STATE_KEYS if key not in state]
    if missing:
        raise ValueError(
            f"{what} is damaged: it lacks {', '.join(map(repr, missing))}; refit "
            "the model or load an undamaged file."
        )
    sizes = state["sizes"]
    if (
        not isinstance(sizes, (list, tuple))
        or len(sizes) < 2
        or not all(
            isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 1
            for s in sizes
        )
    ):
        raise ValueError(f"{what} is damaged: 'sizes' is {sizes!r}.")
    dropout = state["dropout"]
    if not isinstance(dropout, (int, float)) or not 0.0 <= float(dropout) < 1.0:
        raise ValueError(f"{what} is damaged: 'dropout' is {dropout!r}.")
    if state["optimizer"] not in ("adam", "sgd"):
        raise ValueError(f"{what} is damaged: 'optimizer' is {state['optimizer']!r}.")
    module_state = state["module_state"]
    # weights (out, in) and biases (out,) of the linear layers, in any order
    expected = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        expected += [(int(fan_out), int(fan_in)), (int(fan_out),)]
    if not isinstance(module_state, dict) or not all(
        isinstance(value, np.ndarray) for value in module_state.values()
    ):
        raise ValueError(f"{what} is damaged: 'module_state' must map names to arrays.")
    shapes = [tuple(value.shape) for value in module_state.values()]
    if sorted(shapes) != sorted(expected):
        raise ValueError(
            f"{what} is damaged: the layer weights in 'module_state' do not match "
            f"the layer sizes {list(sizes)}."
        )


def state_to_net(torch, skorch, state, device):
    """Rebuild the skorch net stored by :func:`net_to_state` on ``device``."""
    check_net_state(state)
    sizes = state["sizes"]
    layers = [
        (
            np.zeros((sizes[i], sizes[i + 1]), dtype=np.float32),
            np.zeros(sizes[i + 1], dtype=np.float32),
        )
        for i in range(len(sizes) - 1)
    ]
    module = build_module(torch, layers, state["dropout"])
    optimizer = torch.optim.Adam if state["optimizer"] == "adam" else torch.optim.SGD
    net = skorch.NeuralNetRegressor(
        module,
        criterion=torch.nn.MSELoss,
        optimizer=optimizer,
        **optimizer_options(torch, state["optimizer"], device),
        lr=state["lr"],
        batch_size=state["batch_size"],
        train_split=None,
        iterator_train=BatchIterator,
        iterator_train__shuffle=True,
        iterator_valid=BatchIterator,
        callbacks__print_log=None,
        device=device,
        verbose=0,
    )
    net.initialize()
    try:
        net.module_.load_state_dict(
            {
                key: torch.from_numpy(np.array(value))
                for key, value in state["module_state"].items()
            }
        )
        net.optimizer_.load_state_dict(
            _to_tensor_tree(torch, state["optimizer_state"], "cpu")
        )
        net.history = skorch.history.History(state["history"])
    except (KeyError, RuntimeError, TypeError, ValueError, IndexError) as exc:
        raise ValueError(
            "the stored network state (net_) of the DBNRegressor is damaged: "
            f"{exc}; refit the model or load an undamaged file."
        ) from None
    return net


def optimizer_options(torch, solver, device):
    """skorch ``optimizer__*`` options: torch's fused Adam kernel (one kernel for
    all parameters, cheaper per step than the per-tensor loop for small
    networks), else the multi-tensor ("foreach") implementation."""
    if solver == "adam" and torch.device(device).type in ("cpu", "cuda"):
        return {"optimizer__fused": True}
    return {"optimizer__foreach": True}


def predefined_split(skorch, valid_dataset):
    """skorch's ``predefined_split``: train on all rows given, validate on these."""
    from skorch.helper import predefined_split as split

    return split(valid_dataset)
