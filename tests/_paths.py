"""Locate the project's real data in ``../shared/data`` (never copied into the package)."""

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"


def shared_data(*parts):
    """Return ``../shared/data/<parts>``; skip the test when it is missing, unless under CI.

    Under ``CI`` a missing data set is an error, so real-data tests can never be
    skipped silently there.
    """
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        if os.environ.get("CI"):
            raise FileNotFoundError(f"shared data missing under CI: {path}")
        pytest.skip(f"shared data not found: {path}")
    return path
