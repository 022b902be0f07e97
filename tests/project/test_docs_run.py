"""Every code block of the user guide runs as written (docs that run).

Blocks of one page run in order in one namespace, as a reader would paste them, in a
temporary working directory with matplotlib's non-interactive backend.
"""

import re
from pathlib import Path

import pytest

GUIDE = Path(__file__).resolve().parents[2] / "docs" / "user_guide"
FENCE = re.compile(r"^```(?:python|py)\n(.*?)^```", re.S | re.M)
PAGES = sorted(GUIDE.glob("*.md"))


def code_blocks(page):
    return FENCE.findall(page.read_text())


def test_the_user_guide_has_code():
    with_code = [p.name for p in PAGES if code_blocks(p)]
    assert len(with_code) >= 8, with_code


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.stem)
def test_user_guide_code_blocks_run(page, tmp_path, monkeypatch):
    blocks = code_blocks(page)
    if not blocks:
        pytest.skip(f"{page.name} has no code block")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace = {"__name__": f"docs_{page.stem}"}
    for i, block in enumerate(blocks):
        exec(compile(block, f"{page.name}, block {i}", "exec"), namespace)  # noqa: S102
