"""Deep belief network regressor: RBM pre-training + skorch fine-tuning.

The dissertation's section 5.4: greedy layer-wise pre-training, unfolding,
back-propagation.
"""

import math
import time
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import fit_context
from ..utils._memory import check_memory
from ..utils._param_checks import N_JOBS_CONSTRAINT
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from . import _dbn_torch as _dt
from ._rbm_torch import pretrain_stack

_DEEP_HINT = (
    "DBNRegressor needs torch and skorch, the 'deep' extra: "
    "pip install sklearn_predmodels[deep]"
)

# parameters whose Integral / Real constraint would also accept a bool
_NUMERIC_PARAMS = (
    "pretrain_epochs",
    "pretrain_learning_rate",
    "pretrain_batch_size",
    "cd_k",
    "max_iter",
    "learning_rate_init",
    "batch_size",
    "dropout",
    "n_jobs",
    "validation_fraction",
    "n_iter_no_change",
    "tol",
    "random_state",
)

# "auto" early stopping needs at least this many validation rows
_MIN_AUTO_VALIDATION = 100

# fitted attributes a stored (pickled) fitted model must hold besides net_
_FITTED_STATE = (
    "input_mean_",
    "input_scale_",
    "target_min_",
    "target_range_",
    "n_outputs_",
    "n_jobs_",
    "_single_output",
)


def _import_deep():
    """Import torch and skorch lazily, with an ImportError that names the extra."""
    try:
        import skorch
        import torch
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_DEEP_HINT) from exc
    return torch, skorch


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


def _reject_bools(estimator):
    """TypeError naming the parameter when a numeric parameter is a bool."""
    for name in _NUMERIC_PARAMS:
        value = getattr(estimator, name)
        if isinstance(value, (bool, np.bool_)):
            raise TypeError(
                f"{name} must be a number (or its documented string option), not "
                f"the bool {value!r}."
            )
    sizes = estimator.hidden_layer_sizes
    if isinstance(sizes, (bool, np.bool_)) or any(
        isinstance(s, (bool, np.bool_))
        for s in np.atleast_1d(np.asarray(sizes, object))
    ):
        raise TypeError(
            f"hidden_layer_sizes must contain positive ints, not bools; got {sizes!r}."
        )


def _interrupted(history, first, epochs, early):
    """Whether skorch's training loop ended on an interrupt, not by finishing.

    skorch stops on ``KeyboardInterrupt`` from anywhere in the loop, including
    its ``EarlyStopping`` callback. The loop was interrupted when the last
    epoch's row is incomplete, or when fewer than ``epochs`` epochs ran and
    early stopping had not used up its patience.
    """
    ran = len(history) - first
    if ran and "train_loss" not in history[-1]:
        return True
    if ran >= epochs:
        return False
    return early is None or getattr(early, "misses_", 0) < early.patience


class DBNRegressor(DocLinkMixin, RegressorMixin, BaseEstimator):
    """Deep belief network regressor with a sigmoid regression output layer.

    Greedy layer-wise pre-training of a stack of restricted Boltzmann machines by
    contrastive divergence (a Gaussian-Bernoulli RBM on the standardised inputs,
    Bernoulli-Bernoulli RBMs above it), unfolded into a multilayer perceptron with
    sigmoid hidden units and a sigmoid output layer, then fine-tuned by
    back-propagation ([1]_ section 5.4, Fig. 5.4). Fine-tuning uses skorch, by
    composition: a ``NeuralNetRegressor`` is built inside :meth:`fit`, with
    skorch's ``EarlyStopping`` callback on a held-out validation loss.

    Needs the ``deep`` extra (``pip install sklearn_predmodels[deep]``).

    Parameters
    ----------
    hidden_layer_sizes : array-like of int, default=(400, 100)
        Units of each hidden layer (= each RBM). The default is the 2-layer
        architecture of [1]_ Table 5.3.
    pretrain : bool, default=True
        Pre-train the hidden layers as RBMs. ``False`` gives the plain neural-network
        baseline: the same architecture from a random initialisation.
    pretrain_epochs : int, default=1
        CD epochs per RBM ([1]_ section 5.5.1 uses 1).
    pretrain_learning_rate : float, default=0.001
        Learning rate epsilon of the CD updates ([1]_ eq. (5.18)). Gaussian
        visible units need a small rate: the stable step shrinks as the largest
        variance of the standardised data grows (large for many strongly
        correlated inputs, such as the sites of smooth curves). A pre-training
        that diverges raises a FloatingPointError.
    pretrain_batch_size : int, default=100
        Mini-batch size of the CD updates.
    cd_k : int, default=1
        Gibbs steps of CD-k ([1]_ uses CD-1).
    max_iter : int, default=500
        Most fine-tuning epochs per call to :meth:`fit` (the fixed count of [1]_
        Fig. 5.5); fewer run when early stopping ends the fit.
    learning_rate_init : float or "auto", default="auto"
        Fine-tuning learning rate of the optimiser. "auto" is 0.01 for a fit with
        early stopping and 0.001 for one without: with a validation loss to stop
        on, the larger step reaches its minimum in fewer epochs; with a fixed
        epoch count on few labelled windows (the protocol of [1]_ section
        5.5.1), the smaller one generalises better.
    batch_size : int or "auto", default="auto"
        Fine-tuning mini-batch size. "auto" is ``min(200, max(16, n // 20))`` for
        ``n`` training rows: 16 up to 320 rows (small fine-tuning sets, as in [1]_),
        about 20 mini-batches an epoch up to 4,000 rows, and scikit-learn's 200
        above.
    solver : {"adam", "sgd"}, default="adam"
        Fine-tuning optimiser.
    dropout : float, default=0.0
        Probability of dropping a unit (visible and hidden) during fine-tuning. The
        DBN+DO of [1]_ keeps units with probability 0.9, i.e. ``dropout=0.1``.
    early_stopping : bool or "auto", default="auto"
        Hold out ``validation_fraction`` of the rows (drawn from ``random_state``)
        and stop fine-tuning when their loss has not improved by ``tol`` for
        ``n_iter_no_change`` consecutive epochs, then restore the weights of the
        best epoch (skorch's ``EarlyStopping(load_best=True)``). "auto" turns it on
        when the validation split has at least 100 rows (1,000 rows at the default
        fraction) and off below, where a validation loss of a few rows is too noisy
        to stop on and the protocol of [1]_ (a fixed epoch count on few labelled
        windows) applies. Without early stopping every fit runs ``max_iter``
        epochs on all rows (unlike ``MLPRegressor``, the training loss is not
        monitored).
    validation_fraction : float, default=0.1
        Fraction of the rows held out for early stopping (``ceil`` of it, as in
        ``train_test_split``); ignored without early stopping.
    n_iter_no_change : int, default=10
        Epochs without an improvement of the validation loss larger than ``tol``
        before fine-tuning stops.
    tol : float, default=1e-4
        Least improvement that counts, as in ``MLPRegressor`` on its validation
        R^2: the validation loss (mean squared error of the [0, 1]-scaled targets)
        must drop by ``tol`` times the mean variance of the scaled validation
        targets, i.e. the variance-weighted validation R^2 must rise by ``tol``.
    warm_start : bool, default=False
        If True, :meth:`fit` continues from the previous state: it fine-tunes the
        fitted network further (keeping its input and target scalings and its
        optimiser state, with the current ``learning_rate_init``, ``batch_size``,
        ``max_iter`` and early-stopping settings; its architecture, ``dropout``
        and ``solver`` are kept, and a changed ``hidden_layer_sizes`` raises a
        ValueError), or, after :meth:`pretrain_rbms`, unfolds those RBMs instead of
        pre-training again. This is the two-stage training of [1]_ (artificial
        curves, then the real ones).
    device : str, default="cpu"
        torch device for pre-training and fine-tuning: "cpu", "cuda", "cuda:i" or
        "mps". A device torch cannot use (e.g. "cuda" without a GPU or with a
        CPU-only torch) raises a ValueError at fit; there is no silent fallback.
    n_jobs : int or None, default=None
        torch intra-op CPU threads during fit and predict, set inside a block that
        restores torch's previous count afterwards. None: one thread when the
        widest layer's multiply-adds per mini-batch are below 4e6 (small
        networks, whose operations are too short to share between threads), else
        ``min(physical cores, 4)``. An int is resolved by
        :func:`joblib.effective_n_jobs` (``-1``: all CPUs, ``-2``: all but one)
        and capped to ``os.cpu_count()`` (extra threads only wait for a CPU). The
        count depends only on these settings and the machine's cores, never on
        its load. torch's count is process-wide: concurrent fits in several
        Python threads share the last one requested.
    random_state : int, RandomState instance or None, default=None
        Seeds a ``torch.Generator`` owned by the fit, the only source of the RBM
        initialisation and CD sampling, the validation split, the output-layer
        initialisation, the batch order and the dropout masks; torch's global RNG
        is neither used nor changed. On CPU, equal seeds give identical fits, also
        when several fits run at once in different threads.
    verbose : int, default=0
        Report the pre-training reconstruction errors, the per-epoch losses and
        the timings at level INFO on the ``"sklearn_predmodels"`` logger, printed
        to standard output when logging is not configured
        (:mod:`sklearn_predmodels.utils._progress`). Silent at 0.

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
        Mean squared fine-tuning loss (scaled targets) on the training rows per
        epoch, over all calls.
    validation_loss_curve_ : list of float
        Validation loss per epoch, over all calls (NaN for epochs of fits without
        early stopping); the same length as ``loss_curve_``.
    best_validation_loss_ : float or None
        Lowest validation loss of the last fit (whose weights are kept), None when
        it ran without early stopping.
    n_epochs_ : int
        Fine-tuning epochs run so far, over all calls.
    n_iter_ : int
        The same count, under ``MLPRegressor``'s name.
    n_jobs_ : int
        torch threads used by the last fit (and by :meth:`predict`).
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
    The RBM energies are [1]_ eq. (5.14) with unit visible variance on standardised
    inputs (learning sigma is unstable, as [1]_ notes); note that
    (5.14)'s quadratic term must enter the energy with a plus sign,
    ``E = ||v - b||^2 / 2 - c^T h - v^T W h``. The CD-1 updates are (5.18): positive
    statistics from sampled hidden states, negative statistics from
    ``P(h | v~)`` at the sampled reconstruction. The visible-bias rule is applied with
    the sign of gradient ascent, ``b += eps (mean(v) - mean(v~))``, consistent with the
    weight and hidden-bias rules (the printed (5.18) flips it). Pre-training runs
    in float32 torch, whole mini-batches at a time (``_rbm_torch``; the tests
    check it against a numpy reference implementation); it uses every row of
    ``X``, validation rows included (it never sees ``y``).

    Targets are scaled per output to [0, 1] (the output layer is a logistic
    function, [1]_ section 5.2) and predictions mapped back. The fine-tuning loss is
    the mean squared error. Mini-batches are slices of whole tensors (no
    ``DataLoader``), which removes most of the per-batch cost of small networks.

    Fitted models pickle and round-trip through ``skops.io``: the network is
    stored as numpy arrays (its architecture, weights, optimiser state and
    history, without skorch's per-batch records) and rebuilt on load, on the CPU
    when the saved device is an unavailable GPU. For ``skops.io.load`` the one type
    to trust is ``sklearn_predmodels.neural_network._dbn.DBNRegressor``.

    Sample weights: ``fit`` takes no ``sample_weight``. A weighted fine-tuning
    loss is possible with skorch, but CD-k pre-training has no weighted counterpart
    here; not implemented.

    **Limits.** Memory is the windows as float32 tensors plus the network; time
    grows with rows times weights times epochs (``benchmarks/bench_dbn.py``
    measures it).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation. Chapter 5: section 5.2 (prediction set-up), section 5.4 and
       eqs. (5.13)-(5.18) (RBMs and contrastive divergence), section 5.5.1
       (layers, nodes, epochs, dropout; Tables 5.2-5.3, Fig. 5.5).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.neural_network import DBNRegressor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(80, 3))
    >>> y = np.column_stack([np.sin(X[:, 0]), X[:, 1] * X[:, 2]])
    >>> dbn = DBNRegressor((16,), max_iter=60, random_state=0).fit(X, y)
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
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "learning_rate_init": [
            Interval(Real, 0, None, closed="neither"),
            StrOptions({"auto"}),
        ],
        "batch_size": [
            StrOptions({"auto"}),
            Interval(Integral, 1, None, closed="left"),
        ],
        "solver": [StrOptions({"adam", "sgd"})],
        "dropout": [Interval(Real, 0, 1, closed="left")],
        "early_stopping": ["boolean", StrOptions({"auto"})],
        "validation_fraction": [Interval(Real, 0, 1, closed="neither")],
        "n_iter_no_change": [Interval(Integral, 1, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="left")],
        "warm_start": ["boolean"],
        "device": [str],
        "n_jobs": N_JOBS_CONSTRAINT,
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
        max_iter=500,
        learning_rate_init="auto",
        batch_size="auto",
        solver="adam",
        dropout=0.0,
        early_stopping="auto",
        validation_fraction=0.1,
        n_iter_no_change=10,
        tol=1e-4,
        warm_start=False,
        device="cpu",
        n_jobs=None,
        random_state=None,
        verbose=0,
    ):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.pretrain = pretrain
        self.pretrain_epochs = pretrain_epochs
        self.pretrain_learning_rate = pretrain_learning_rate
        self.pretrain_batch_size = pretrain_batch_size
        self.cd_k = cd_k
        self.max_iter = max_iter
        self.learning_rate_init = learning_rate_init
        self.batch_size = batch_size
        self.solver = solver
        self.dropout = dropout
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.tol = tol
        self.warm_start = warm_start
        self.device = device
        self.n_jobs = n_jobs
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

    def _set_target_scaling(self, Y):
        self.target_min_ = Y.min(axis=0)
        span = Y.max(axis=0) - self.target_min_
        # a constant output maps to 0.5, which the sigmoid output reaches
        # exactly (bias 0), instead of 0, which it cannot
        self.target_min_ = np.where(span > 0, self.target_min_, self.target_min_ - 0.5)
        self.target_range_ = np.where(span > 0, span, 1.0)

    def _fit_batch_size(self, n_train):
        if self.batch_size == "auto":
            return int(min(200, max(16, n_train // 20), n_train))
        return int(min(self.batch_size, n_train))

    def _threads(self, n_features, batch_size):
        fan = [n_features, *self._layer_sizes()]
        widest = max(a * b for a, b in zip(fan[:-1], fan[1:]))
        if self.pretrain:
            batch_size = max(batch_size, self.pretrain_batch_size)
        return _dt.resolve_n_jobs(self.n_jobs, widest, batch_size)

    def _check_network_memory(self, n_samples, n_features, n_outputs, fine_tune=True):
        """Refuse a network (or its activations) above the memory budget.

        float32 weights with their gradients and Adam's two moments (16 bytes a
        weight) plus the float64 draw of their initialisation, and the hidden
        activations of every training row that pre-training passes up the stack.
        """
        fan = [n_features, *self._layer_sizes()] + ([n_outputs] if fine_tune else [])
        n_weights = float(sum(a * b for a, b in zip(fan[:-1], fan[1:])))
        n_hidden = float(max(self._layer_sizes()))
        check_memory(
            24.0 * n_weights + 4.0 * 3.0 * n_samples * n_hidden,
            f"the network of hidden_layer_sizes={self.hidden_layer_sizes!r} "
            f"({n_weights:.3g} weights) on {n_samples} rows",
            "use fewer or smaller hidden layers",
        )

    def _validation_rows(self, n_samples):
        """Number of validation rows of this fit (0 without early stopping)."""
        n_valid = math.ceil(self.validation_fraction * n_samples)
        if self.early_stopping == "auto":
            use = n_valid >= _MIN_AUTO_VALIDATION and n_samples - n_valid >= 1
        else:
            use = bool(self.early_stopping)
            if use and (n_valid < 2 or n_samples - n_valid < 1):
                raise ValueError(
                    f"early_stopping=True with validation_fraction="
                    f"{self.validation_fraction} leaves {n_valid} validation and "
                    f"{n_samples - n_valid} training rows of {n_samples}; needs at "
                    "least 2 and 1. Increase validation_fraction or the data, or "
                    "use early_stopping=False."
                )
        return n_valid if use else 0

    def _reporter(self):
        """The progress reporter of this estimator (silent at ``verbose=0``)."""
        return VerboseReporter(type(self).__name__, self.verbose)

    def _pretrain_layers(self, torch, Xs, generator, device):
        report = self._reporter()
        start = time.perf_counter()
        layers, errors = pretrain_stack(
            torch,
            torch.from_numpy(Xs).to(device),
            self._layer_sizes(),
            generator,
            n_epochs=self.pretrain_epochs,
            learning_rate=self.pretrain_learning_rate,
            batch_size=self.pretrain_batch_size,
            k=self.cd_k,
            report=report,
        )
        report(f"pre-training took {time.perf_counter() - start:.2f} s")
        return layers, errors

    def _generators(self, torch, seed, device):
        """(CPU generator, generator on ``device``), both owned by this fit."""
        cpu = _dt.make_generator(torch, seed, "cpu")
        if device.type == "cpu":
            return cpu, cpu
        return cpu, _dt.make_generator(torch, seed + 1, device)

    # ------------------------------------------------------------------ API
    @fit_context(prefer_skip_nested_validation=True)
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
        _reject_bools(self)
        torch, _ = _import_deep()
        device = _check_device(torch, self.device)
        X = validate_data(self, X, dtype=np.float64)
        self._check_network_memory(X.shape[0], X.shape[1], 0, fine_tune=False)
        self._set_input_scaling(X)
        threads = self._threads(X.shape[1], self.pretrain_batch_size)
        with _dt.torch_threads(torch, threads):
            _, generator = self._generators(torch, self._seed(), device)
            self.rbm_layers_, self.pretrain_errors_ = self._pretrain_layers(
                torch, self._standardise(X), generator, device
            )
        self.n_jobs_ = threads
        for attr in (
            "net_",
            "loss_curve_",
            "validation_loss_curve_",
            "best_validation_loss_",
            "n_epochs_",
            "n_iter_",
        ):
            if hasattr(self, attr):
                delattr(self, attr)
        return self

    @fit_context(prefer_skip_nested_validation=True)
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
        return self._fit(X, y, epochs=self.max_iter, warm=self.warm_start)

    @fit_context(prefer_skip_nested_validation=True, deep=True)
    def partial_fit(self, X, y):
        """One fine-tuning epoch on ``(X, y)``, initialising the network on first call.

        The first call unfolds the RBMs of a previous :meth:`pretrain_rbms` if any, else
        pre-trains on this ``X`` (when ``pretrain=True``). No rows are held out.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : array-like of shape (n_samples,) or (n_samples, n_outputs)

        Returns
        -------
        self : DBNRegressor
        """
        return self._fit(X, y, epochs=1, warm=True, allow_validation=False)

    def _fit(self, X, y, *, epochs, warm, allow_validation=True):
        _reject_bools(self)
        torch, skorch = _import_deep()
        device = _check_device(torch, self.device)
        reuse_net = warm and hasattr(self, "net_")
        reuse_rbms = (
            warm
            and not reuse_net
            and hasattr(self, "rbm_layers_")
            and self.rbm_layers_ is not None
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
        Y = y.reshape(-1, 1) if y.ndim == 1 else y
        self._check_network_memory(X.shape[0], X.shape[1], Y.shape[1])
        if reuse_net:
            self._check_warm_network(torch, Y)
        else:
            self._single_output = y.ndim == 1
            self.n_outputs_ = Y.shape[1]
            if not reuse_rbms:
                self._set_input_scaling(X)
            self._set_target_scaling(Y)
        Xs = self._standardise(X)
        Ys = ((Y - self.target_min_) / self.target_range_).astype(np.float32)
        n_valid = self._validation_rows(X.shape[0]) if allow_validation else 0
        batch_size = self._fit_batch_size(X.shape[0] - n_valid)
        threads = self._threads(X.shape[1], batch_size)
        with _dt.torch_threads(torch, threads):
            cpu_gen, dev_gen = self._generators(torch, self._seed(), device)
            order = torch.randperm(X.shape[0], generator=cpu_gen).numpy()
            valid, train = np.sort(order[:n_valid]), np.sort(order[n_valid:])
            if not reuse_net:
                layers = self._initial_layers(
                    torch, Xs, Ys, (cpu_gen, dev_gen), device, reuse_rbms
                )
                self.net_ = self._new_net(torch, skorch, layers)
                self.net_.initialize()
                self.n_epochs_ = 0
            self._fine_tune(
                torch,
                skorch,
                (Xs, Ys),
                (train, valid),
                epochs,
                batch_size,
                gens=(cpu_gen, dev_gen),
            )
        self.n_jobs_ = threads
        return self

    def _check_warm_network(self, torch, Y):
        sizes, _ = _dt.module_architecture(torch, self.net_.module_)
        if sizes[1:-1] != self._layer_sizes():
            raise ValueError(
                f"hidden_layer_sizes={self.hidden_layer_sizes!r} but the fitted "
                f"network has hidden layers {tuple(sizes[1:-1])}; warm_start continues "
                "the fitted network: refit with warm_start=False."
            )
        if Y.shape[1] != self.n_outputs_:
            raise ValueError(
                f"y has {Y.shape[1]} outputs but the fitted network has "
                f"{self.n_outputs_}; warm_start needs the same outputs."
            )

    def _initial_layers(self, torch, Xs, Ys, gens, device, reuse_rbms):
        """[(W, bias), ...] of the unfolded network: RBMs (or Glorot) + output layer."""
        sizes, (cpu_gen, dev_gen) = self._layer_sizes(), gens
        if reuse_rbms:
            if [W.shape[1] for W, _, _ in self.rbm_layers_] != sizes:
                raise ValueError(
                    "hidden_layer_sizes changed since pretrain_rbms(); pre-train again."
                )
            layers = [(W, c) for W, _, c in self.rbm_layers_]
        elif self.pretrain:
            self.rbm_layers_, self.pretrain_errors_ = self._pretrain_layers(
                torch, Xs, dev_gen, device
            )
            layers = [(W, c) for W, _, c in self.rbm_layers_]
        else:
            self.rbm_layers_, self.pretrain_errors_ = None, []
            fan = [Xs.shape[1], *sizes]
            layers = [
                _dt.glorot_sigmoid(torch, cpu_gen, fan[i], fan[i + 1])
                for i in range(len(sizes))
            ]
        W_out, _ = _dt.glorot_sigmoid(torch, cpu_gen, sizes[-1], Ys.shape[1])
        mean = np.clip(Ys.mean(axis=0), 0.02, 0.98)
        b_out = np.log(mean / (1.0 - mean)).astype(np.float32)
        return [*layers, (W_out, b_out)]

    def _new_net(self, torch, skorch, layers):
        optimizer = torch.optim.Adam if self.solver == "adam" else torch.optim.SGD
        return skorch.NeuralNetRegressor(
            _dt.build_module(torch, layers, self.dropout),
            criterion=torch.nn.MSELoss,
            optimizer=optimizer,
            **_dt.optimizer_options(torch, self.solver, self.device),
            lr=self._learning_rate(early_stopping=False),
            max_epochs=self.max_iter,
            batch_size=16,
            train_split=None,
            iterator_train=_dt.BatchIterator,
            iterator_train__shuffle=True,
            iterator_valid=_dt.BatchIterator,
            callbacks__print_log=None,
            device=self.device,
            verbose=0,
        )

    def _learning_rate(self, early_stopping):
        """``learning_rate_init``, with "auto" resolved for a fit with(out) stopping."""
        if self.learning_rate_init == "auto":
            return 0.01 if early_stopping else 0.001
        return self.learning_rate_init

    def _early_stopping(self, torch, skorch, Xs, Ys, valid, report):
        """skorch's ``EarlyStopping`` on the rows ``valid`` (None when there are none).

        Points the net's ``train_split`` at those rows (or at nothing).
        """
        net = self.net_
        if not len(valid):
            net.train_split = None
            return None
        Y_valid = Ys[valid]
        threshold = self.tol * float(np.mean(Y_valid.var(axis=0)))
        early = skorch.callbacks.EarlyStopping(
            monitor="valid_loss",
            patience=self.n_iter_no_change,
            threshold=threshold,
            threshold_mode="abs",
            load_best=True,
            sink=report,
        )
        valid_ds = skorch.dataset.Dataset(
            torch.from_numpy(Xs[valid]).to(net.device),
            torch.from_numpy(Y_valid).to(net.device),
        )
        net.train_split = _dt.predefined_split(skorch, valid_ds)
        net.iterator_valid__batch_size = len(valid)
        return early

    def _fine_tune(self, torch, skorch, data, rows, epochs, batch_size, gens):
        """Run up to ``epochs`` epochs on the rows ``train``, stopping on ``valid``."""
        (Xs, Ys), (train, valid) = data, rows
        net, (cpu_gen, dev_gen) = self.net_, gens
        report = self._reporter()
        X_t = torch.from_numpy(Xs[train]).to(net.device)
        Y_t = torch.from_numpy(Ys[train]).to(net.device)
        early = self._early_stopping(torch, skorch, Xs, Ys, valid, report)
        net.callbacks = [("epoch_log", _dt.epoch_log_callback(skorch, report))]
        if early is not None:
            net.callbacks.append(("early_stopping", early))
        net.initialize_callbacks()
        lr = self._learning_rate(early_stopping=early is not None)
        if lr != net.lr:
            net.set_params(lr=lr)
        net.batch_size = batch_size
        net.iterator_train__generator = cpu_gen
        _dt.set_dropout_generator(net.module_, dev_gen)
        first = len(net.history)
        start = time.perf_counter()
        try:
            net.partial_fit(X_t, Y_t, epochs=epochs)
        finally:
            _dt.set_dropout_generator(net.module_, None)
            net.iterator_train__generator = None
            net.train_split = None
            net.callbacks = [("epoch_log", _dt.epoch_log_callback(skorch, None))]
            net.initialize_callbacks()
        if _interrupted(net.history, first, epochs, early):
            # skorch's partial_fit swallows KeyboardInterrupt (its way of
            # stopping early); a user's interrupt must abort the whole fit
            raise KeyboardInterrupt("DBNRegressor fine-tuning was interrupted")
        ran = len(net.history) - first
        report(f"fine-tuned {ran} epochs in {time.perf_counter() - start:.2f} s")
        self._record_history(first, ran, early is not None)

    def _record_history(self, first, ran, early_stopping):
        """Epoch counts and loss curves from the net's history after a fine-tuning."""
        history = self.net_.history
        self.n_epochs_ += ran
        self.n_iter_ = self.n_epochs_
        self.loss_curve_ = [float(row["train_loss"]) for row in history]
        self.validation_loss_curve_ = [
            float(row.get("valid_loss", np.nan)) for row in history
        ]
        self.best_validation_loss_ = (
            float(min(self.validation_loss_curve_[first:])) if early_stopping else None
        )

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
        sizes, _ = _dt.module_architecture(torch, module)
        # the float32 input, and two layers' activations alive at a time
        check_memory(
            4.0 * X.shape[0] * (sizes[0] + 2.0 * max(sizes[1:])),
            f"the network's activations on {X.shape[0]} rows",
            "predict fewer rows at a time",
        )
        module.eval()
        # the threads of the last fit (set_params changes nothing until a refit)
        with torch.no_grad(), _dt.torch_threads(torch, self.n_jobs_):
            inputs = torch.from_numpy(self._standardise(X)).to(self.net_.device)
            out = module(inputs).cpu().numpy().astype(np.float64)
        y = out * self.target_range_ + self.target_min_
        return y[:, 0] if self._single_output else y

    # ------------------------------------------------------------------ persistence
    def __getstate__(self):
        """State with the skorch net as numpy arrays (pickle and ``skops.io``)."""
        state = super().__getstate__()
        if "net_" in state:
            torch, _ = _import_deep()
            state = dict(state)
            state["net_"] = _dt.net_to_state(torch, state["net_"])
        return state

    def __setstate__(self, state):
        if "net_" in state:
            net_state = state["net_"]
            _dt.check_net_state(net_state)
            missing = [key for key in _FITTED_STATE if key not in state]
            if missing:
                raise ValueError(
                    "the stored state of the fitted DBNRegressor is damaged: it "
                    f"lacks {', '.join(map(repr, missing))}; refit the model or load "
                    "an undamaged file."
                )
            torch, skorch = _import_deep()
            device = state.get("device", "cpu")
            if str(device).startswith("cuda") and not torch.cuda.is_available():
                device = "cpu"
            state = dict(state)
            state["net_"] = _dt.state_to_net(torch, skorch, net_state, device)
        super().__setstate__(state)

    def __sklearn_is_fitted__(self):
        return hasattr(self, "net_")

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.single_output = True
        tags.target_tags.multi_output = True
        return tags
