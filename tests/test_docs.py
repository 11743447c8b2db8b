"""Every ```python block of README.md and docs/*.md runs as written (from the repository root).

Blocks of one file run in order in one namespace, so a page may build on an earlier block.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def blocks(page):
    return BLOCK.findall(page.read_text())


def test_some_pages_have_python_examples():
    assert sum(len(blocks(p)) for p in PAGES) >= 5


@pytest.mark.parametrize("page", [p for p in PAGES if blocks(p)], ids=lambda p: p.name)
def test_python_blocks_run(page, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    ns = {"__name__": f"doc_{page.stem}"}
    for k, code in enumerate(blocks(page)):
        try:
            exec(compile(code, f"{page.name}[block {k}]", "exec"), ns)  # noqa: S102 - our docs
        except Exception as e:  # pragma: no cover - the message names the block
            raise AssertionError(f"{page.name}, python block {k} failed: {e!r}") from e
