"""Deep belief network regressor: RBM pre-training + skorch fine-tuning (seed section 5.4)."""

import time
from contextlib import contextmanager
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted, validate_data

from ._rbm import pretrain_stack

_DEEP_HINT = (
    "DBNRegressor needs torch and skorch, the 'deep' extra: "
    "pip install sklearn_predmodels[deep]"
)


def _import_deep():
    """Import torch and skorch lazily, with an ImportError that names the extra."""
    try:
        import skorch
        import torch
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_DEEP_HINT) from exc
    return torch, skorch


@contextmanager
def _torch_threads(torch, n_threads):
    """Use ``n_threads`` intra-op torch threads inside the block, then restore."""
    if n_threads is None:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(n_threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _check_device(torch, device):
    """``torch.device(device)``, with a ValueError when it is malformed or absent."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(
            f"device={device!r} is not a valid torch device string (e.g. 'cpu', "
            "'cuda', 'cuda:0')."
        ) from exc
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device={device!r} but CUDA is not available to torch (no GPU, or a "
                "CPU-only torch build); use device='cpu'."
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"device={device!r} but torch sees {torch.cuda.device_count()} CUDA "
                "device(s)."
            )
    elif dev.type == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            raise ValueError(
                f"device={device!r} but the MPS backend is not available; use "
                "device='cpu'."
            )
    elif dev.type != "cpu":
        raise ValueError(
            f"device={device!r}: only 'cpu', 'cuda[:i]' and 'mps' are supported."
        )
    return dev


def _glorot_sigmoid(rng, fan_in, fan_out, dtype):
    """scikit-learn's MLP initialisation for logistic units (bound sqrt(2 / (in + out)))."""
    bound = np.sqrt(2.0 / (fan_in + fan_out))
    W = rng.uniform(-bound, bound, size=(fan_in, fan_out)).astype(dtype)
    return W, np.zeros(fan_out, dtype=dtype)


def _build_module(torch, layers, dropout):
    """Unfold ``layers`` [(W (in, out), bias (out,)), ...] into a sigmoid MLP.

    Dropout (if any) is applied to the input of every linear layer, i.e. to the
    visible and the hidden units (seed section 5.5.1, "neural network with dropouts").
    The last layer is the sigmoid regression output layer (seed Fig. 5.4).
    """
    nn = torch.nn
    modules = []
    for W, bias in layers:
        if dropout > 0:
            modules.append(nn.Dropout(dropout))
        linear = nn.Linear(W.shape[0], W.shape[1])
        with torch.no_grad():
            linear.weight.copy_(torch.from_numpy(np.ascontiguousarray(W.T)))
            linear.bias.copy_(torch.from_numpy(np.ascontiguousarray(bias)))
        modules += [linear, nn.Sigmoid()]
    return nn.Sequential(*modules)


class DBNRegressor(RegressorMixin, BaseEstimator):
    """Deep belief network regressor with a sigmoid regression output layer.

    Greedy layer-wise pre-training of a stack of restricted Boltzmann machines by
    contrastive divergence (a Gaussian-Bernoulli RBM on the standardised inputs,
    Bernoulli-Bernoulli RBMs above it), unfolded into a multilayer perceptron with
    sigmoid hidden units and a sigmoid output layer, then fine-tuned by
    back-propagation (seed section 5.4, Fig. 5.4). Fine-tuning uses skorch, by
    composition: a ``NeuralNetRegressor`` is built inside :meth:`fit`.

    Needs the ``deep`` extra (``pip install sklearn_predmodels[deep]``).

    Parameters
    ----------
    hidden_layer_sizes : array-like of int, default=(400, 100)
        Units of each hidden layer (= each RBM). The seed's best 2-layer DBN
        (Table 5.3) is 400-100.
    pretrain : bool, default=True
        Pre-train the hidden layers as RBMs. ``False`` gives the plain neural-network
        baseline: the same architecture from a random initialisation.
    pretrain_epochs : int, default=1
        CD epochs per RBM (the seed fixes 1, section 5.5.1).
    pretrain_learning_rate : float, default=0.001
        Learning rate epsilon of the CD updates (seed eq. (5.18)). Gaussian visible
        units need a small rate: the stable step shrinks with the largest variance
        of the standardised data (about 300 for 663 smooth-curve inputs), and at
        0.01 a 663x900 Gaussian RBM diverges on such data.
    pretrain_batch_size : int, default=100
        Mini-batch size of the CD updates.
    cd_k : int, default=1
        Gibbs steps of CD-k (the seed uses CD-1).
    max_epochs : int, default=500
        Fine-tuning epochs per call to :meth:`fit` (the seed's best, Fig. 5.5).
    learning_rate : float, default=0.001
        Fine-tuning learning rate of the optimiser.
    batch_size : int or "auto", default="auto"
        Fine-tuning mini-batch size; "auto" is ``min(16, n_samples)``.
    solver : {"adam", "sgd"}, default="adam"
        Fine-tuning optimiser.
    dropout : float, default=0.0
        Probability of dropping a unit (visible and hidden) during fine-tuning. The
        seed's DBN+DO keeps units with probability 0.9, i.e. ``dropout=0.1``.
    warm_start : bool, default=False
        If True, :meth:`fit` continues from the previous state: it fine-tunes the
        fitted network further (keeping its input and target scalings and its
        optimiser state, with the current ``learning_rate``, ``batch_size`` and
        ``max_epochs``; its architecture, ``dropout`` and ``solver`` are kept, and a
        changed ``hidden_layer_sizes`` raises a ValueError), or, after
        :meth:`pretrain_rbms`, unfolds those RBMs instead of pre-training again. This is
        the seed's two-stage training (artificial curves, then the real ones).
    device : str, default="cpu"
        torch device for fine-tuning (pre-training runs in numpy): "cpu", "cuda",
        "cuda:i" or "mps". A device torch cannot use (e.g. "cuda" without a GPU or
        with a CPU-only torch) raises a ValueError at fit; there is no silent fallback.
    n_threads : int or None, default=None
        torch intra-op CPU threads during fit and predict (restored afterwards);
        None keeps torch's setting. Small networks on a busy machine are often
        fastest with 1.
    random_state : int, RandomState instance or None, default=None
        Seeds the RBM initialisation and sampling, the output-layer initialisation,
        and torch (batch order, dropout) inside a forked torch RNG, so the global
        torch state is untouched. On CPU, equal seeds give identical fits.
    verbose : int, default=0
        Print pre-training reconstruction errors and skorch's per-epoch log.

    Attributes
    ----------
    net_ : skorch.NeuralNetRegressor
        The fine-tuned network (on standardised inputs and [0, 1]-scaled targets).
    rbm_layers_ : list of tuple (W, b, c) or None
        Pre-trained RBM parameters (``W`` of shape (n_visible, n_hidden)), None when
        ``pretrain=False``.
    pretrain_errors_ : list of list of float
        Per RBM, the reconstruction error after each pre-training epoch.
    input_mean_, input_scale_ : ndarray of shape (`n_features_in_`,)
        Standardisation of the inputs (unit-variance Gaussian visible units).
    target_min_, target_range_ : ndarray of shape (`n_outputs_`,)
        Min-max scaling of the targets to [0, 1] for the sigmoid output layer (a
        constant output is mapped to 0.5, with ``target_range_`` 1).
    loss_curve_ : list of float
        Mean squared fine-tuning loss (scaled targets) per epoch, over all calls.
    n_epochs_ : int
        Fine-tuning epochs run so far.
    n_outputs_ : int
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Defined only when X has feature names that are all strings.

    See Also
    --------
    sklearn.neural_network.MLPRegressor : The same architecture without pre-training.
    sklearn.neural_network.BernoulliRBM : Bernoulli visible units, persistent CD.
    MDCForecaster : Uses a DBNRegressor for the shape of the next curve.

    Notes
    -----
    The RBM energies are seed eq. (5.14) with unit visible variance on standardised
    inputs (learning sigma is unstable, as the seed notes after [47]); note that
    (5.14)'s quadratic term must enter the energy with a plus sign,
    ``E = ||v - b||^2 / 2 - c^T h - v^T W h``. The CD-1 updates are (5.18): positive
    statistics from sampled hidden states, negative statistics from
    ``P(h | v~)`` at the sampled reconstruction. The visible-bias rule is applied with
    the sign of gradient ascent, ``b += eps (mean(v) - mean(v~))``, consistent with the
    weight and hidden-bias rules (the printed (5.18) flips it).

    Targets are scaled per output to [0, 1] (the output layer is a logistic
    function, seed section 5.2) and predictions mapped back. The fine-tuning loss is
    the mean squared error. Pre-training runs in float32 numpy on the CPU.

    References
    ----------
    Seed dissertation, chapter 5: section 5.2 (prediction set-up), section 5.4 and
    eqs. (5.13)-(5.18) (RBMs and contrastive divergence), section 5.5.1 (layers,
    nodes, epochs, dropout; Tables 5.2-5.3, Fig. 5.5).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.neural_network import DBNRegressor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(80, 3))
    >>> y = np.column_stack([np.sin(X[:, 0]), X[:, 1] * X[:, 2]])
    >>> dbn = DBNRegressor((16,), max_epochs=60, random_state=0).fit(X, y)
    >>> dbn.predict(X[:2]).shape
    (2, 2)
    """

    _parameter_constraints: dict = {
        "hidden_layer_sizes": [
            "array-like",
            Interval(Integral, 1, None, closed="left"),
        ],
        "pretrain": ["boolean"],
        "pretrain_epochs": [Interval(Integral, 1, None, closed="left")],
        "pretrain_learning_rate": [Interval(Real, 0, None, closed="neither")],
        "pretrain_batch_size": [Interval(Integral, 1, None, closed="left")],
        "cd_k": [Interval(Integral, 1, None, closed="left")],
        "max_epochs": [Interval(Integral, 1, None, closed="left")],
        "learning_rate": [Interval(Real, 0, None, closed="neither")],
        "batch_size": [
            StrOptions({"auto"}),
            Interval(Integral, 1, None, closed="left"),
        ],
        "solver": [StrOptions({"adam", "sgd"})],
        "dropout": [Interval(Real, 0, 1, closed="left")],
        "warm_start": ["boolean"],
        "device": [str],
        "n_threads": [Interval(Integral, 1, None, closed="left"), None],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        hidden_layer_sizes=(400, 100),
        *,
        pretrain=True,
        pretrain_epochs=1,
        pretrain_learning_rate=0.001,
        pretrain_batch_size=100,
        cd_k=1,
        max_epochs=500,
        learning_rate=0.001,
        batch_size="auto",
        solver="adam",
        dropout=0.0,
        warm_start=False,
        device="cpu",
        n_threads=None,
        random_state=None,
        verbose=0,
    ):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.pretrain = pretrain
        self.pretrain_epochs = pretrain_epochs
        self.pretrain_learning_rate = pretrain_learning_rate
        self.pretrain_batch_size = pretrain_batch_size
        self.cd_k = cd_k
        self.max_epochs = max_epochs
        self.learning_rate = learning_rate
        self.batch_size = batch_size
        self.solver = solver
        self.dropout = dropout
        self.warm_start = warm_start
        self.device = device
        self.n_threads = n_threads
        self.random_state = random_state
        self.verbose = verbose

    # ------------------------------------------------------------------ helpers
    def _layer_sizes(self):
        sizes = np.atleast_1d(np.asarray(self.hidden_layer_sizes))
        if sizes.ndim != 1 or sizes.size == 0:
            raise ValueError(
                "hidden_layer_sizes must be a non-empty sequence of positive ints; "
                f"got {self.hidden_layer_sizes!r}."
            )
        if not np.issubdtype(sizes.dtype, np.integer) or np.any(sizes < 1):
            raise ValueError(
                "hidden_layer_sizes must contain positive ints; "
                f"got {self.hidden_layer_sizes!r}."
            )
        return [int(s) for s in sizes]

    def _seed(self):
        return int(
            check_random_state(self.random_state).randint(np.iinfo(np.int32).max)
        )

    def _standardise(self, X):
        return ((X - self.input_mean_) / self.input_scale_).astype(np.float32)

    def _set_input_scaling(self, X):
        self.input_mean_ = X.mean(axis=0)
        scale = X.std(axis=0)
        self.input_scale_ = np.where(
            scale > 1e-12 * max(1.0, np.abs(X).max()), scale, 1.0
        )

    def _pretrain_layers(self, Xs, rng):
        sizes = self._layer_sizes()
        start = time.perf_counter()
        layers, errors = pretrain_stack(
            Xs,
            sizes,
            rng,
            n_epochs=self.pretrain_epochs,
            learning_rate=self.pretrain_learning_rate,
            batch_size=self.pretrain_batch_size,
            k=self.cd_k,
            verbose=self.verbose,
        )
        if self.verbose:
            print(
                f"[DBNRegressor] pre-training took {time.perf_counter() - start:.2f} s"
            )
        return layers, errors

    # ------------------------------------------------------------------ API
    def pretrain_rbms(self, X, y=None):
        """Greedy layer-wise pre-training on unlabelled data only.

        Stores the RBMs and the input standardisation; follow with ``fit`` under
        ``warm_start=True`` to unfold and fine-tune them (any previously fine-tuned
        network is discarded).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : None
            Ignored.

        Returns
        -------
        self : DBNRegressor
        """
        self._validate_params()
        torch, _ = _import_deep()
        _check_device(torch, self.device)
        X = validate_data(self, X, dtype=np.float64)
        rng = np.random.default_rng(self._seed())
        self._set_input_scaling(X)
        self.rbm_layers_, self.pretrain_errors_ = self._pretrain_layers(
            self._standardise(X), rng
        )
        for attr in ("net_", "loss_curve_", "n_epochs_"):
            if hasattr(self, attr):
                delattr(self, attr)
        return self

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Pre-train (unless ``pretrain=False``) and fine-tune on ``(X, y)``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : array-like of shape (n_samples,) or (n_samples, n_outputs)

        Returns
        -------
        self : DBNRegressor
        """
        return self._fit(X, y, epochs=self.max_epochs, warm=self.warm_start)

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit(self, X, y):
        """One fine-tuning epoch on ``(X, y)``, initialising the network on first call.

        The first call unfolds the RBMs of a previous :meth:`pretrain_rbms` if any, else
        pre-trains on this ``X`` (when ``pretrain=True``).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : array-like of shape (n_samples,) or (n_samples, n_outputs)

        Returns
        -------
        self : DBNRegressor
        """
        return self._fit(X, y, epochs=1, warm=True)

    def _fit(self, X, y, *, epochs, warm):
        torch, skorch = _import_deep()
        device = _check_device(torch, self.device)
        reuse_net = warm and hasattr(self, "net_")
        reuse_rbms = (
            warm and not reuse_net and getattr(self, "rbm_layers_", None) is not None
        )
        X, y = validate_data(
            self,
            X,
            y,
            multi_output=True,
            y_numeric=True,
            dtype=np.float64,
            reset=not (reuse_net or reuse_rbms),
        )
        single_output = y.ndim == 1
        Y = y.reshape(-1, 1) if single_output else y
        if reuse_net:
            built = [
                m.out_features
                for m in self.net_.module_
                if isinstance(m, torch.nn.Linear)
            ][:-1]
            if built != self._layer_sizes():
                raise ValueError(
                    f"hidden_layer_sizes={self.hidden_layer_sizes!r} but the fitted "
                    f"network has hidden layers {tuple(built)}; warm_start continues "
                    "the fitted network: refit with warm_start=False."
                )
        if reuse_net and Y.shape[1] != self.n_outputs_:
            raise ValueError(
                f"y has {Y.shape[1]} outputs but the fitted network has "
                f"{self.n_outputs_}; warm_start needs the same outputs."
            )
        seed = self._seed()
        rng = np.random.default_rng(seed)

        if not reuse_net:
            self._single_output = single_output
            self.n_outputs_ = Y.shape[1]
            if not reuse_rbms:
                self._set_input_scaling(X)
            self.target_min_ = Y.min(axis=0)
            span = Y.max(axis=0) - self.target_min_
            # a constant output maps to 0.5, which the sigmoid output reaches
            # exactly (bias 0), instead of 0, which it cannot
            self.target_min_ = np.where(
                span > 0, self.target_min_, self.target_min_ - 0.5
            )
            self.target_range_ = np.where(span > 0, span, 1.0)
        Xs = self._standardise(X)
        Ys = ((Y - self.target_min_) / self.target_range_).astype(np.float32)

        if not reuse_net:
            sizes = self._layer_sizes()
            if reuse_rbms:
                if [W.shape[1] for W, _, _ in self.rbm_layers_] != sizes:
                    raise ValueError(
                        "hidden_layer_sizes changed since pretrain_rbms(); pre-train again."
                    )
                layers = [(W, c) for W, _, c in self.rbm_layers_]
            elif self.pretrain:
                rbms, self.pretrain_errors_ = self._pretrain_layers(Xs, rng)
                self.rbm_layers_ = rbms
                layers = [(W, c) for W, _, c in rbms]
            else:
                self.rbm_layers_, self.pretrain_errors_ = None, []
                fan = [Xs.shape[1], *sizes]
                layers = [
                    _glorot_sigmoid(rng, fan[i], fan[i + 1], np.float32)
                    for i in range(len(sizes))
                ]
            W_out, b_out = _glorot_sigmoid(
                rng, layers[-1][0].shape[1], Y.shape[1], np.float32
            )
            mean = np.clip(Ys.mean(axis=0), 0.02, 0.98)
            b_out = np.log(mean / (1.0 - mean)).astype(np.float32)
            module_layers = [*layers, (W_out, b_out)]
            batch_size = (
                min(16, X.shape[0]) if self.batch_size == "auto" else self.batch_size
            )
            self.n_epochs_ = 0
        else:
            # a warm fit honours the current fine-tuning batch size and rate
            batch_size = (
                min(16, X.shape[0]) if self.batch_size == "auto" else self.batch_size
            )
            self.net_.set_params(batch_size=batch_size, lr=self.learning_rate)

        fork_devices = []
        if device.type == "cuda":
            fork_devices = [
                device.index
                if device.index is not None
                else torch.cuda.current_device()
            ]
        with (
            torch.random.fork_rng(devices=fork_devices),
            _torch_threads(torch, self.n_threads),
        ):
            torch.manual_seed(seed)
            if not reuse_net:
                # nn.Linear draws its default initialisation from torch's RNG
                # before it is overwritten: build the net inside the forked RNG
                optimizer = (
                    torch.optim.Adam if self.solver == "adam" else torch.optim.SGD
                )
                self.net_ = skorch.NeuralNetRegressor(
                    _build_module(torch, module_layers, self.dropout),
                    criterion=torch.nn.MSELoss,
                    optimizer=optimizer,
                    lr=self.learning_rate,
                    max_epochs=epochs,
                    batch_size=batch_size,
                    train_split=None,
                    iterator_train__shuffle=True,
                    device=self.device,
                    verbose=int(self.verbose > 0),
                )
            if not self.net_.initialized_:
                self.net_.initialize()
            start = time.perf_counter()
            self.net_.partial_fit(Xs, Ys, epochs=epochs)
        if self.verbose:
            print(
                f"[DBNRegressor] fine-tuned {epochs} epochs in "
                f"{time.perf_counter() - start:.2f} s"
            )
        self.n_epochs_ += epochs
        self.loss_curve_ = [float(v) for v in self.net_.history[:, "train_loss"]]
        return self

    def predict(self, X):
        """Predict with the fine-tuned network, in the original target units.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        y_pred : ndarray of shape (n_samples,) or (n_samples, n_outputs)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        torch, _ = _import_deep()
        module = self.net_.module_
        module.eval()
        with torch.no_grad(), _torch_threads(torch, self.n_threads):
            inputs = torch.from_numpy(self._standardise(X)).to(self.net_.device)
            out = module(inputs).cpu().numpy().astype(np.float64)
        y = out * self.target_range_ + self.target_min_
        return y[:, 0] if self._single_output else y

    def __sklearn_is_fitted__(self):
        return hasattr(self, "net_")

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.single_output = True
        tags.target_tags.multi_output = True
        return tags
