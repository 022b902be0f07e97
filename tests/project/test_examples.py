"""Run every example on small settings so none rots."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.py"))


@pytest.mark.parametrize("example", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_quick(example, tmp_path):
    env = dict(
        os.environ,
        SKLEARN_PREDMODELS_QUICK="1",
        SKLEARN_PREDMODELS_FIGURE_DIR=str(tmp_path),
        MPLBACKEND="Agg",
    )
    result = subprocess.run(
        [sys.executable, str(example)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert result.stdout.strip(), "an example should print its results"


def test_there_are_examples():
    assert EXAMPLES
