"""The API page lists every public name; the user guide has a page per family."""

from pathlib import Path

import sklearn_predmodels
from sklearn_predmodels.utils import all_estimators

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_api_page_lists_every_public_name():
    api = (DOCS / "api.rst").read_text()
    for subpackage in sklearn_predmodels.__all__:
        module = getattr(sklearn_predmodels, subpackage)
        if not hasattr(module, "__path__"):
            continue
        for name in module.__all__:
            assert f"   {name}\n" in api, f"{subpackage}.{name} missing from api.rst"


def test_every_estimator_is_in_the_user_guide():
    guide = " ".join(p.read_text() for p in (DOCS / "user_guide").glob("*.md"))
    missing = [name for name, _ in all_estimators() if name not in guide]
    assert not missing, f"estimators without a user-guide section: {missing}"


def test_benchmarks_page_exists():
    assert "| " in (DOCS / "benchmarks.md").read_text()
