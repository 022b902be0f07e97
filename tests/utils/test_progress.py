"""The one progress mechanism: silent at verbose=0, logging when configured,
stdout when not, silenced by the standard logging calls, no logging state changed."""

import logging

import numpy as np
import pytest

from sklearn_predmodels.utils._progress import LOGGER_NAME, VerboseReporter

package = logging.getLogger(LOGGER_NAME)


@pytest.fixture
def restore_logging():
    """Put back the package logger's level and the global ``logging.disable``."""
    level, disabled = package.level, logging.root.manager.disable
    yield
    package.setLevel(level)
    logging.disable(disabled)


@pytest.fixture
def unconfigured(monkeypatch, restore_logging):
    """Call it first in a test: no handler anywhere, package level NOTSET.

    pytest's handlers are on the root (cut off by ``propagate = False``) and, at
    the start of each test phase, on every non-propagating logger: hence a call
    inside the test, not a setup step.
    """

    def unconfigure():
        monkeypatch.setattr(package, "propagate", False)
        monkeypatch.setattr(package, "handlers", [])
        package.setLevel(logging.NOTSET)
        assert not package.hasHandlers()

    return unconfigure


@pytest.fixture
def configured(caplog, restore_logging):
    """Logging configured as by ``logging.basicConfig(level=logging.INFO)``."""
    caplog.set_level(logging.INFO, logger=LOGGER_NAME)
    return caplog


def _silence_by_level():
    package.setLevel(logging.WARNING)


def _silence_by_disabled(monkeypatch):
    monkeypatch.setattr(package, "disabled", True)


def _silence_by_logging_disable():
    logging.disable(logging.INFO)


SILENCERS = {
    "setLevel(WARNING)": lambda monkeypatch: _silence_by_level(),
    "disabled = True": _silence_by_disabled,
    "logging.disable(INFO)": lambda monkeypatch: _silence_by_logging_disable(),
}


def test_verbose_zero_and_lines_above_verbose_are_silent(unconfigured, capsys):
    unconfigured()
    VerboseReporter("Est", 0)("step")
    VerboseReporter("Est", 1)("detail", level=2)
    assert capsys.readouterr().out == ""


def test_unconfigured_logging_prints_to_stdout(unconfigured, capsys):
    unconfigured()
    VerboseReporter("Est", 1)("step 1")
    VerboseReporter("Est", 2)("detail", level=2)
    assert capsys.readouterr().out == "[Est] step 1\n[Est] detail\n"
    # a level at or below INFO on the package logger does not hide them
    package.setLevel(logging.DEBUG)
    VerboseReporter("Est", 1)("step 2")
    assert capsys.readouterr().out == "[Est] step 2\n"


@pytest.mark.parametrize("silence", SILENCERS.values(), ids=SILENCERS.keys())
def test_standard_logging_calls_silence_unconfigured_output(
    unconfigured, capsys, monkeypatch, silence
):
    unconfigured()
    silence(monkeypatch)
    VerboseReporter("Est", 2)("step")
    VerboseReporter("Est", 2)("detail", level=2)
    assert capsys.readouterr().out == ""


def test_configured_handler_receives_records_and_nothing_is_printed(configured, capsys):
    VerboseReporter("Est", 1)("step 1")
    assert capsys.readouterr().out == ""
    assert [(r.name, r.levelno, r.getMessage()) for r in configured.records] == [
        (LOGGER_NAME, logging.INFO, "[Est] step 1")
    ]


def test_handler_on_the_package_logger_receives_records(
    monkeypatch, restore_logging, capsys
):
    records = []

    class Collect(logging.Handler):
        def emit(self, record):
            records.append(record)

    monkeypatch.setattr(package, "propagate", False)
    monkeypatch.setattr(package, "handlers", [Collect()])
    package.setLevel(logging.INFO)
    VerboseReporter("Est", 1)("step")
    assert capsys.readouterr().out == ""
    assert [r.getMessage() for r in records] == ["[Est] step"]


@pytest.mark.parametrize("silence", SILENCERS.values(), ids=SILENCERS.keys())
def test_standard_logging_calls_silence_configured_records(
    configured, capsys, monkeypatch, silence
):
    silence(monkeypatch)
    VerboseReporter("Est", 1)("step")
    assert configured.records == []
    assert capsys.readouterr().out == ""


def _logging_state():
    loggers = [logging.root, package]
    loggers += [
        logger
        for name, logger in sorted(logging.root.manager.loggerDict.items())
        if name.startswith(LOGGER_NAME + ".") and isinstance(logger, logging.Logger)
    ]
    return (
        logging.root.manager.disable,
        [
            (log.name, log.level, log.propagate, log.disabled, list(log.handlers))
            for log in loggers
        ],
    )


@pytest.mark.parametrize("setting", ["unconfigured", "configured"])
def test_a_verbose_fit_leaves_the_logging_state_unchanged(request, capsys, setting):
    pytest.importorskip("torch")
    pytest.importorskip("skorch")
    from sklearn_predmodels.neural_network import DBNRegressor

    if setting == "unconfigured":
        request.getfixturevalue("unconfigured")()
    else:
        request.getfixturevalue("configured")
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 3))
    before = _logging_state()
    DBNRegressor((4,), max_iter=2, n_jobs=1, verbose=1, random_state=0).fit(X, X)
    assert _logging_state() == before
    out = capsys.readouterr().out
    assert ("fine-tuned 2 epochs" in out) == (setting == "unconfigured")


def test_throttled_reporter_pickles_for_distributed_backends():
    """Tasks that carry a reporter are serialised by dask's joblib backend."""
    import pickle

    from sklearn_predmodels.utils._progress import ThrottledReporter

    report = ThrottledReporter("GPFieldLocalizer", verbose=1, interval=60.0)
    restored = pickle.loads(pickle.dumps(report))
    assert (restored.name, restored.verbose, restored.interval) == (
        "GPFieldLocalizer",
        1,
        60.0,
    )
    assert not restored.due()
    restored.throttled("a line")  # its lock works after the round trip
