"""Every public estimator's parameters follow the glossary in CONTRIBUTING.md."""

import inspect
import re
from pathlib import Path

import pytest

from sklearn_predmodels.utils import all_estimators

CONTRIBUTING = Path(__file__).resolve().parents[2] / "CONTRIBUTING.md"


def _glossary():
    text = CONTRIBUTING.read_text(encoding="utf-8")
    section = text.split("## Glossary", 1)[1].split("\n## ", 1)[0]
    allowed, forbidden = set(), set()
    for line in section.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if cells[0] == "name":
                continue
            allowed |= set(re.findall(r"`([a-z_0-9]+)`", cells[0]))
            forbidden |= set(re.findall(r"`([a-z_0-9]+)`", cells[-1]))
        else:
            allowed |= set(re.findall(r"`([a-z_0-9]+)`", line))
    return allowed, forbidden


ALLOWED, FORBIDDEN = _glossary()
ESTIMATORS = all_estimators()


def test_the_glossary_is_read():
    assert {"n_jobs", "random_state", "max_iter", "subsample"} <= ALLOWED
    assert {"n_threads", "max_epochs", "no_refit", "n_restarts"} <= FORBIDDEN
    assert not ALLOWED & FORBIDDEN


@pytest.mark.parametrize("name, cls", ESTIMATORS, ids=[n for n, _ in ESTIMATORS])
def test_parameters_follow_the_glossary(name, cls):
    params = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    unknown = sorted(set(params) - ALLOWED)
    assert not unknown, f"{name}: add {unknown} to the glossary in CONTRIBUTING.md"
    assert not set(params) & FORBIDDEN, f"{name} uses {set(params) & FORBIDDEN}"
    assert not [p for p in params if p.startswith("no_")], "negative parameter name"


@pytest.mark.parametrize("name, cls", ESTIMATORS, ids=[n for n, _ in ESTIMATORS])
def test_uncertainty_and_exceedance_spellings(name, cls):
    methods = {m for m in dir(cls) if not m.startswith("_")}
    assert "forecast_proba" not in methods and "predict_var" not in methods
    for method in ("predict", "forecast"):
        if method in methods:
            signature = inspect.signature(getattr(cls, method)).parameters
            assert "return_var" not in signature and "return_variance" not in signature
    for method in ("predict_exceedance", "forecast_exceedance"):
        if method in methods:
            threshold = inspect.signature(getattr(cls, method)).parameters["threshold"]
            assert threshold.default is inspect.Parameter.empty, f"{name}.{method}"
