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


def test_ci_runs_the_readme_test_command():
    """.ci/run calls the README's test command verbatim (the one that installs and passes the
    full suite)."""
    import re
    blocks = re.findall(r"```sh\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)
    tests = [b for b in blocks if "pytest" in b]
    assert tests, "the README has no test command"
    cmd = tests[0].split("&& ", 2)[-1]  # after the venv: pip install ... && python -m pytest ...
    assert cmd in (ROOT / ".ci" / "run").read_text()
    assert '-m "not slow"' in cmd  # the full suite: quick + e2e
