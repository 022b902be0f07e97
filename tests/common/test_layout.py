"""The library's layout rules (CONTRIBUTING.md): checked on the source tree."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "sklearn_predmodels"
MODULES = sorted(PACKAGE.rglob("*.py"))
# families may share utils/ and the lazy loader; nothing else private crosses over
SHARED = {"utils", "_lazy"}
MAX_FUNCTION_LINES = 80


def _tree(path):
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _family(path):
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else ""


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_import_of_another_familys_private_names(path):
    family = _family(path)
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.ImportFrom) and node.level >= 2 and node.module:
            other = node.module.split(".")[0]
            if other in SHARED or other == family:
                continue
            private = [a.name for a in node.names if a.name.startswith("_")]
            assert not private, f"{path.name} imports {private} from {node.module}"


def _code_lines(function):
    """Lines of a function's body, its docstring excluded."""
    body = function.body
    first = body[0]
    is_doc = isinstance(first, ast.Expr) and isinstance(
        getattr(first, "value", None), ast.Constant
    )
    if is_doc and isinstance(first.value.value, str):
        start = body[1].lineno if len(body) > 1 else function.end_lineno
    else:
        start = first.lineno
    return function.end_lineno - start + 1


@pytest.mark.parametrize(
    "path",
    [p for p in MODULES if "_demo" not in p.parts],
    ids=lambda p: str(p.relative_to(PACKAGE)),
)
def test_no_function_is_longer_than_the_limit(path):
    long = [
        (node.name, _code_lines(node))
        for node in ast.walk(_tree(path))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
        and _code_lines(node) > MAX_FUNCTION_LINES
    ]
    assert not long, f"{path.name}: split {long} into named steps"


def test_the_checks_see_the_package():
    assert len(MODULES) > 50
