"""DBNRegressor: pre-training, fine-tuning, two-stage training, determinism."""

import logging
import pickle
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("skorch")

import torch  # noqa: E402
from _reference_rbm import reconstruction_error  # noqa: E402
from sklearn.metrics import r2_score  # noqa: E402

from sklearn_predmodels.neural_network import DBNRegressor as _DBNRegressor  # noqa: E402

SITES = np.linspace(0.0, 1.0, 15)


def DBNRegressor(*args, **kwargs):
    """One torch thread: tiny networks on a shared machine run far faster so."""
    return _DBNRegressor(*args, n_jobs=1, **kwargs)


def _smooth_multioutput(n, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, 5))
    Y = np.sin(np.pi * (X[:, :1] + SITES)) * (1 + 0.4 * X[:, 1:2]) + X[:, 2:3] * SITES
    return X, Y


FAST = dict(hidden_layer_sizes=(32, 16), max_iter=150, learning_rate_init=0.01)


def test_fine_tuned_dbn_fits_a_smooth_multioutput_problem():
    X, Y = _smooth_multioutput(300, 0)
    X_test, Y_test = _smooth_multioutput(200, 1)
    dbn = DBNRegressor(
        **FAST, pretrain_epochs=3, pretrain_learning_rate=0.01, random_state=0
    ).fit(X, Y)
    assert r2_score(Y_test, dbn.predict(X_test)) >= 0.9
    assert dbn.n_outputs_ == 15 and dbn.n_epochs_ == 150
    assert len(dbn.loss_curve_) == 150 and dbn.loss_curve_[-1] < dbn.loss_curve_[0]
    assert [W.shape for W, _, _ in dbn.rbm_layers_] == [(5, 32), (32, 16)]
    # the sigmoid output layer cannot leave the training range of the targets
    pred = dbn.predict(3 * X_test)
    assert np.all(pred >= Y.min(0) - 1e-9) and np.all(pred <= Y.max(0) + 1e-9)


def test_pretraining_lowers_the_first_rbm_reconstruction_error():
    _, X = _smooth_multioutput(400, 0)  # 15 correlated columns of smooth curves
    dbn = DBNRegressor(
        (24,),
        pretrain_epochs=10,
        pretrain_batch_size=20,
        pretrain_learning_rate=0.01,
        random_state=0,
    )
    dbn.pretrain_rbms(X)
    W, b, c = dbn.rbm_layers_[0]
    Xs = dbn._standardise(X)
    assert dbn.pretrain_errors_[0][-1] < 0.8 * reconstruction_error(
        Xs, 1e-3 * W, b, np.zeros_like(c)
    )
    assert not hasattr(dbn, "net_")
    with pytest.raises(Exception, match="not fitted"):
        dbn.predict(X)


def test_unfolded_network_starts_from_the_pretrained_rbms():
    X, Y = _smooth_multioutput(120, 0)
    dbn = DBNRegressor((12, 6), pretrain_epochs=2, random_state=0).pretrain_rbms(X)
    layers = [W.copy() for W, _, _ in dbn.rbm_layers_]
    dbn.set_params(warm_start=True, max_iter=1, learning_rate_init=1e-12)
    dbn.fit(X, Y)
    linear = [m for m in dbn.net_.module_ if isinstance(m, torch.nn.Linear)]
    assert len(linear) == 3
    for W, lin in zip(layers, linear[:2]):
        np.testing.assert_allclose(lin.weight.detach().numpy().T, W, atol=1e-6)
    assert linear[2].weight.shape == (15, 6)


def test_two_stage_training_with_warm_start_and_partial_fit():
    X_art, Y_art = _smooth_multioutput(200, 0)
    X_real, Y_real = _smooth_multioutput(10, 5)
    dbn = DBNRegressor(**{**FAST, "max_iter": 20}, random_state=0).fit(X_art, Y_art)
    first_layer = dbn.rbm_layers_[0][0].copy()
    before = dbn.predict(X_real)
    dbn.set_params(warm_start=True, max_iter=30).fit(X_real, Y_real)
    assert dbn.n_epochs_ == 50 and len(dbn.loss_curve_) == 50
    # the RBMs were not pre-trained again and the fit moved towards the real data
    np.testing.assert_array_equal(dbn.rbm_layers_[0][0], first_layer)
    after = dbn.predict(X_real)
    assert np.mean((after - Y_real) ** 2) < np.mean((before - Y_real) ** 2)
    dbn.partial_fit(X_real, Y_real)
    assert dbn.n_epochs_ == 51
    with pytest.raises(ValueError, match="outputs"):
        dbn.fit(X_real, Y_real[:, :3])
    with pytest.raises(ValueError, match="features"):
        dbn.fit(X_real[:, :3], Y_real)

    fresh = DBNRegressor((8,), random_state=0)
    fresh.partial_fit(X_real, Y_real)
    assert fresh.n_epochs_ == 1


def test_random_state_gives_identical_fits_and_leaves_torch_rng_alone():
    X, Y = _smooth_multioutput(60, 0)
    params = dict(hidden_layer_sizes=(10,), max_iter=15, dropout=0.1)
    torch.manual_seed(123)
    state = torch.get_rng_state()
    a = DBNRegressor(**params, random_state=3).fit(X, Y).predict(X)
    assert torch.equal(torch.get_rng_state(), state)
    b = DBNRegressor(**params, random_state=3).fit(X, Y).predict(X)
    c = DBNRegressor(**params, random_state=4).fit(X, Y).predict(X)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_plain_network_baseline_and_dropout_layers():
    X, Y = _smooth_multioutput(100, 0)
    plain = DBNRegressor((10, 5), pretrain=False, max_iter=5, random_state=0).fit(X, Y)
    assert plain.rbm_layers_ is None and plain.pretrain_errors_ == []
    drop = DBNRegressor((10, 5), dropout=0.1, max_iter=5, random_state=0).fit(X, Y)
    dropouts = [m for m in drop.net_.module_ if isinstance(m, torch.nn.Dropout)]
    assert len(dropouts) == 3 and all(m.p == 0.1 for m in dropouts)
    # dropout is off at prediction time: repeated predictions agree
    np.testing.assert_array_equal(drop.predict(X), drop.predict(X))


def test_single_output_pickle_and_input_not_modified():
    X, Y = _smooth_multioutput(80, 0)
    y = Y[:, 3].copy()
    X_copy, y_copy = X.copy(), y.copy()
    dbn = DBNRegressor((10,), max_iter=20, random_state=0).fit(X, y)
    np.testing.assert_array_equal(X, X_copy)
    np.testing.assert_array_equal(y, y_copy)
    pred = dbn.predict(X)
    assert pred.shape == (80,) and pred.dtype == np.float64
    restored = pickle.loads(pickle.dumps(dbn))
    np.testing.assert_array_equal(restored.predict(X), pred)


def test_bad_parameters_are_rejected():
    X, Y = _smooth_multioutput(20, 0)
    with pytest.raises(ValueError, match="hidden_layer_sizes"):
        DBNRegressor((0, 3), max_iter=1).fit(X, Y)
    with pytest.raises(ValueError, match="hidden_layer_sizes"):
        DBNRegressor((2.5,), max_iter=1).fit(X, Y)
    with pytest.raises(ValueError, match="dropout"):
        DBNRegressor(dropout=1.0).fit(X, Y)
    dbn = DBNRegressor((4,), random_state=0).pretrain_rbms(X)
    with pytest.raises(ValueError, match="hidden_layer_sizes changed"):
        dbn.set_params(warm_start=True, hidden_layer_sizes=(5,)).fit(X, Y)


def test_verbose_logs_progress_and_is_silent_by_default(caplog):
    X, Y = _smooth_multioutput(40, 0)
    with caplog.at_level(logging.INFO, logger="sklearn_predmodels"):
        DBNRegressor((6,), max_iter=2, random_state=0).fit(X, Y)
        assert caplog.records == []
        DBNRegressor((6,), max_iter=2, verbose=1, random_state=0).fit(X, Y)
    text = caplog.text
    assert all(r.name.startswith("sklearn_predmodels") for r in caplog.records)
    assert "RBM-1 (gaussian, 5x6)" in text and "reconstruction error" in text
    assert "epoch 2: train loss" in text and "fine-tuned 2 epochs" in text


def test_verbose_prints_when_logging_is_not_configured(capsys):
    X, Y = _smooth_multioutput(40, 0)
    package = logging.getLogger("sklearn_predmodels")
    propagate, package.propagate = package.propagate, False  # hide pytest's handlers
    try:
        DBNRegressor((6,), max_iter=2, verbose=1, random_state=0).fit(X, Y)
    finally:
        package.propagate = propagate
    out = capsys.readouterr().out
    assert "RBM-1 (gaussian, 5x6)" in out and "fine-tuned 2 epochs" in out
    assert out.startswith("[DBNRegressor] ")
    assert not package.handlers and package.level == logging.NOTSET


def test_verbose_is_silenced_by_the_package_logger_level(capsys):
    X, Y = _smooth_multioutput(40, 0)
    package = logging.getLogger("sklearn_predmodels")
    propagate, package.propagate = package.propagate, False  # hide pytest's handlers
    level = package.level
    package.setLevel(logging.WARNING)
    try:
        DBNRegressor((6,), max_iter=2, verbose=1, random_state=0).fit(X, Y)
    finally:
        package.propagate = propagate
        package.setLevel(level)
    assert capsys.readouterr().out == ""


def test_package_imports_without_torch_and_error_names_the_extra():
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'skorch'):\n"
        "            raise ImportError(f'No module named {name!r} (blocked)')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import sklearn_predmodels\n"
        "from sklearn_predmodels.neural_network import DBNRegressor\n"
        "est = DBNRegressor()\n"
        "try:\n"
        "    est.fit([[0.0], [1.0]], [0.0, 1.0])\n"
        "except ImportError as exc:\n"
        "    print('IMPORT-ERROR:', exc)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert "IMPORT-ERROR:" in result.stdout
    assert "pip install sklearn_predmodels[deep]" in result.stdout


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_unavailable_or_malformed_device_raises_a_clear_value_error():
    X, Y = _smooth_multioutput(20, 0)
    with pytest.raises(ValueError, match="CUDA is not available"):
        DBNRegressor((4,), max_iter=1, device="cuda").fit(X, Y)
    with pytest.raises(ValueError, match="CUDA is not available"):
        DBNRegressor((4,), device="cuda:0").pretrain_rbms(X)
    with pytest.raises(ValueError, match="not a valid torch device"):
        DBNRegressor((4,), max_iter=1, device="gpu0").fit(X, Y)


def test_constant_target_is_predicted_from_the_sigmoid_midpoint():
    X, _ = _smooth_multioutput(40, 0)
    y = np.full(40, 7.0)
    dbn = DBNRegressor((4,), max_iter=1, learning_rate_init=1e-12, random_state=0)
    dbn.fit(X, y)
    np.testing.assert_allclose(dbn.target_min_, [6.5])
    np.testing.assert_allclose(dbn.target_range_, [1.0])
    # output bias logit(0.5) = 0: only the small random output weights move it
    assert np.all(np.abs(dbn.predict(X) - 7.0) < 0.15)


def test_warm_start_refuses_a_changed_architecture():
    X, Y = _smooth_multioutput(30, 0)
    dbn = DBNRegressor((6,), max_iter=1, warm_start=True, random_state=0).fit(X, Y)
    with pytest.raises(ValueError, match=r"fitted network has hidden layers \(6,\)"):
        dbn.set_params(hidden_layer_sizes=(7,)).fit(X, Y)
    with pytest.raises(ValueError, match="hidden layers"):
        dbn.partial_fit(X, Y)
    dbn.set_params(hidden_layer_sizes=(6,)).partial_fit(X, Y)
    assert dbn.n_epochs_ == 2


def _validation_split(dbn, n_samples):
    """The fit's validation rows, drawn as documented from its own generator."""
    from sklearn.utils import check_random_state

    seed = int(check_random_state(dbn.random_state).randint(np.iinfo(np.int32).max))
    order = torch.randperm(n_samples, generator=torch.Generator().manual_seed(seed))
    n_valid = int(np.ceil(dbn.validation_fraction * n_samples))
    return np.sort(order[:n_valid].numpy())


def test_early_stopping_stops_and_keeps_the_best_validation_epoch():
    X, Y = _smooth_multioutput(300, 0)
    dbn = DBNRegressor(
        (32, 16),
        max_iter=400,
        learning_rate_init=0.05,
        early_stopping=True,
        validation_fraction=0.2,
        n_iter_no_change=5,
        random_state=0,
    ).fit(X, Y)
    assert 5 < dbn.n_iter_ < 400 and dbn.n_iter_ == dbn.n_epochs_
    assert len(dbn.loss_curve_) == len(dbn.validation_loss_curve_) == dbn.n_iter_
    curve = np.array(dbn.validation_loss_curve_)
    best = int(np.argmin(curve))
    assert dbn.best_validation_loss_ == pytest.approx(curve[best])
    # it stopped n_iter_no_change epochs after the last improvement by tol
    assert dbn.n_iter_ - 1 - best <= 5
    # the kept weights are the best epoch's: their validation loss is the minimum
    rows = _validation_split(dbn, 300)
    scaled = (dbn.predict(X[rows]) - dbn.target_min_) / dbn.target_range_
    target = (Y[rows] - dbn.target_min_) / dbn.target_range_
    assert np.mean((scaled - target) ** 2) == pytest.approx(curve[best], rel=1e-4)


def test_auto_early_stopping_needs_100_validation_rows():
    X, Y = _smooth_multioutput(1000, 0)
    small = DBNRegressor((4,), max_iter=3, random_state=0).fit(X[:990], Y[:990])
    assert small.best_validation_loss_ is None
    assert np.all(np.isnan(small.validation_loss_curve_))
    big = DBNRegressor((4,), max_iter=3, random_state=0).fit(X, Y)
    assert big.best_validation_loss_ is not None
    assert np.all(np.isfinite(big.validation_loss_curve_))
    # "auto" batch size: about 20 mini-batches an epoch of the 900 training rows
    assert big.net_.batch_size == 45 and small.net_.batch_size == 49  # 990 // 20
    assert DBNRegressor((4,), max_iter=1).fit(X[:50], Y[:50]).net_.batch_size == 16
    # "auto" learning rate: 0.01 with early stopping, 0.001 without
    assert big.net_.lr == 0.01 and small.net_.lr == 0.001
    with pytest.raises(ValueError, match="validation_fraction"):
        DBNRegressor((4,), early_stopping=True, validation_fraction=0.1).fit(
            X[:10], Y[:10]
        )


def test_threads_are_set_inside_fit_and_restored(monkeypatch):
    from sklearn_predmodels.neural_network import _dbn_torch

    before = torch.get_num_threads()
    X, Y = _smooth_multioutput(60, 0)
    dbn = _DBNRegressor((8,), max_iter=2, random_state=0).fit(X, Y)
    assert dbn.n_jobs_ == 1  # None: a small network runs in one thread
    assert torch.get_num_threads() == before
    cores = min(_dbn_torch.physical_cores(), 4)
    assert _dbn_torch.resolve_n_jobs(None, 663 * 400, 100) == cores
    assert _dbn_torch.resolve_n_jobs(None, 40 * 64, 54) == 1
    # the count never depends on the machine's load
    monkeypatch.setattr("os.getloadavg", lambda: (10.0, 10.0, 10.0), raising=False)
    assert _dbn_torch.resolve_n_jobs(None, 663 * 400, 100) == cores
    # an int is used up to the machine's CPUs; negative counts as joblib's
    cpus = _dbn_torch.max_threads()
    assert _dbn_torch.resolve_n_jobs(3, 1, 1) == min(3, cpus)
    assert _dbn_torch.resolve_n_jobs(10**6, 1, 1) == cpus
    assert _dbn_torch.resolve_n_jobs(-1, 1, 1) == cpus
    assert _dbn_torch.resolve_n_jobs(-2, 1, 1) == max(1, cpus - 1)
    with _dbn_torch.torch_threads(torch, 1):
        with _dbn_torch.torch_threads(torch, 1):
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def test_fits_in_four_threads_equal_a_serial_fit():
    """random_state owns every draw: concurrent fits cannot disturb each other."""
    from concurrent.futures import ThreadPoolExecutor

    X, Y = _smooth_multioutput(150, 0)
    params = dict(
        hidden_layer_sizes=(12, 6),
        max_iter=25,
        dropout=0.1,
        early_stopping=True,
        n_iter_no_change=50,
        random_state=7,
    )

    def fit_predict(_):
        return DBNRegressor(**params).fit(X, Y).predict(X)

    torch.manual_seed(0)
    serial = fit_predict(None)
    torch.manual_seed(1)  # the global seed plays no part
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(fit_predict, range(4)))
    for result in results:
        np.testing.assert_array_equal(result, serial)


@pytest.mark.parametrize(
    "name, value, error",
    [
        ("batch_size", True, TypeError),
        ("max_iter", True, TypeError),
        ("pretrain_batch_size", False, TypeError),
        ("n_iter_no_change", True, TypeError),
        ("n_jobs", True, TypeError),
        ("learning_rate_init", True, TypeError),
        ("hidden_layer_sizes", (True, 3), TypeError),
        ("batch_size", 0, ValueError),
        ("validation_fraction", 1.0, ValueError),
        ("tol", -1.0, ValueError),
        ("early_stopping", "yes", ValueError),
        ("n_jobs", 0, ValueError),
    ],
)
def test_bad_numeric_parameters_name_themselves(name, value, error):
    X, Y = _smooth_multioutput(20, 0)
    with pytest.raises(error, match=name):
        _DBNRegressor((4,), max_iter=1, **{name: value}).fit(X, Y)


def test_pickle_and_skops_round_trips_predict_and_continue_identically():
    skops_io = pytest.importorskip("skops.io")
    X, Y = _smooth_multioutput(80, 0)
    dbn = DBNRegressor((10, 5), max_iter=5, dropout=0.1, random_state=0).fit(X, Y)
    blob = skops_io.dumps(dbn)
    restored = skops_io.loads(blob, trusted=skops_io.get_untrusted_types(data=blob))
    pickled = pickle.loads(pickle.dumps(dbn))
    for copy in (restored, pickled):
        np.testing.assert_array_equal(copy.predict(X), dbn.predict(X))
        assert copy.loss_curve_ == dbn.loss_curve_
        assert len(copy.net_.history) == 5
    # the optimiser state travels too: continuing gives the same network
    expected = dbn.partial_fit(X, Y).predict(X)
    np.testing.assert_array_equal(restored.partial_fit(X, Y).predict(X), expected)
    np.testing.assert_array_equal(pickled.partial_fit(X, Y).predict(X), expected)


def test_defaults_beat_the_scaled_mlp_on_the_benchmark_task():
    """benchmarks/bench_dbn.py --case small, seed 0: R^2 at least MLPRegressor's."""
    import warnings

    from sklearn.neural_network import MLPRegressor
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from sklearn_predmodels.datasets import make_mdc_windows

    def curves(n_series, rng, n_times=6, n_sites=40):
        s = np.linspace(0.0, 1.0, n_sites)
        draw = [
            rng.uniform(lo, hi, (n_series, 1, 1))
            for lo, hi in [
                (1.5, 2.5),
                (-0.5, 0.5),
                (0.2, 0.8),
                (0.1, 0.3),
                (0.5, 1.5),
                (0.05, 0.2),
            ]
        ]
        base, slope, centre, width, height, rate = draw
        t = np.arange(n_times)[None, :, None]
        bump = np.exp(-0.5 * ((s - centre) / width) ** 2)
        return base + slope * s + height * np.exp(rate * t) * bump

    rng = np.random.default_rng(0)
    X, y = make_mdc_windows(curves(240, rng), n_lags=1)
    X_test, y_test = make_mdc_windows(curves(100, rng), n_lags=1)
    dbn = _DBNRegressor((64, 32), random_state=0).fit(X, y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mlp = make_pipeline(
            StandardScaler(), MLPRegressor(hidden_layer_sizes=(64, 32), random_state=0)
        ).fit(X, y)
    assert dbn.best_validation_loss_ is not None and dbn.n_iter_ < 200
    r2_dbn = r2_score(y_test, dbn.predict(X_test))
    assert r2_dbn >= r2_score(y_test, mlp.predict(X_test))
    assert r2_dbn > 0.98
