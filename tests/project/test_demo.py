"""The demo behind the README's main command runs every chapter."""

import importlib

import pytest

from sklearn_predmodels.__main__ import main
from sklearn_predmodels._demo import CHAPTERS


# the chapter-5 forecaster's demo is run, and its numbers checked, by
# tests/neural_network/test_mdc_forecaster.py::test_dbn_demo_beats_the_baselines_with_calibrated_intervals
@pytest.mark.parametrize("module_name", [m for m, _ in CHAPTERS if m != "_ch5_dbn"])
def test_demo_chapter_runs_and_reports(module_name, capsys):
    module = importlib.import_module(f"sklearn_predmodels._demo.{module_name}")
    results = module.run(quick=True)
    assert isinstance(results, dict) and results
    assert capsys.readouterr().out.strip()


def test_main_rejects_unknown_chapter():
    with pytest.raises(SystemExit):
        main(["--only", "no-such-chapter"])
