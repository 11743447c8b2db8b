"""docs/tutorial.md stays true: every ```console block's commands run (in a copy of examples/)
and print the lines shown (timings and memory figures, written "…", aside); the spec shown is
examples/double_integrator.toml; examples/main.c compiles against the exported C and reaches the
target; examples/tutorial.ipynb holds the tutorial's Python blocks and runs (nbclient)."""
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
CONSOLE = re.compile(r"^```console\n(.*?)^```", re.S | re.M)


def _blocks():
    return CONSOLE.findall(TUTORIAL.read_text())


def _steps(block):
    """(command, expected lines) per "$ " line of a console block."""
    out = []
    for line in block.splitlines():
        if line.startswith("$ "):
            out.append((line[2:], []))
        elif out:
            out[-1][1].append(line)
    return out


def _pattern(line):
    return re.compile("^" + ".*?".join(re.escape(p) for p in line.split("…")) + "$")


def _matches_in_order(expected, actual):
    """Each expected line (but "...", which skips) matches an actual line, in order."""
    i = 0
    for e in expected:
        if e.strip() == "...":
            continue
        pat = _pattern(e)
        while i < len(actual) and not pat.match(actual[i]):
            i += 1
        if i == len(actual):
            return e
        i += 1
    return None


def _cc():
    return shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def test_the_tutorial_has_console_blocks():
    assert len(_blocks()) >= 5


@pytest.mark.e2e
def test_every_command_of_the_tutorial_prints_what_it_shows(tmp_path):
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    for block in _blocks():
        for cmd, expected in _steps(block):
            argv = cmd.split()
            if argv[0] == "cc":
                if _cc() is None:
                    pytest.skip("no C compiler")
                argv[0] = _cc()
            elif argv[0] == "dqverify":
                argv = [sys.executable, "-m", "dqverify", *argv[1:]]
            r = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600)
            assert r.returncode in (0, 1), (cmd, r.stderr[-2000:])
            missing = _matches_in_order(expected, r.stdout.splitlines())
            assert missing is None, f"{cmd}: the tutorial shows\n{missing}\nbut it printed\n{r.stdout}"


def test_the_spec_shown_is_the_example_file():
    toml = re.search(r"^```toml\n(.*?)^```", TUTORIAL.read_text(), re.S | re.M).group(1)
    text = (ROOT / "examples" / "double_integrator.toml").read_text()
    body = "".join(ln for ln in text.splitlines(True) if not ln.startswith("#")).lstrip("\n")
    assert toml == body


@pytest.mark.parametrize("compress", [False, True], ids=["table", "tree"])
@pytest.mark.parametrize("monitor", [False, True], ids=["plain", "monitor"])
def test_the_c_harness_reaches_the_target(tmp_path, compress, monitor):
    """examples/main.c, the one C harness: the closed loop reaches the target without a
    fallback; with the monitor an injected off-model state answers DQV_OFF_MODEL and calls the
    fallback; the timing line comes last. Compiled with -Wall -Wextra -pedantic -Werror."""
    if _cc() is None:
        pytest.skip("no C compiler")
    from dqverify.cli import main
    out = tmp_path / "c"
    args = ["export", str(ROOT / "examples" / "double_integrator.toml"), "--controller-c",
            str(out), "--c-name", "dqv", "-q"]
    assert main(args + ["--compress"] * compress + ["--monitor"] * monitor) == 0
    exe = tmp_path / "di"
    sources = [str(out / "dqv.c")] + [str(out / "dqv_monitor.c")] * monitor
    r = subprocess.run([_cc(), "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror",
                        "-I", str(out), str(ROOT / "examples" / "main.c"), *sources, "-lm",
                        "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    lines = r.stdout.splitlines()
    assert r.returncode == 0 and lines[0].startswith("target reached after "), r.stdout
    assert lines[-1].startswith("dqv_step: ") and ("monitor on" in lines[-1]) == monitor
    assert any(ln.startswith("monitor fired") for ln in lines) == monitor


def test_the_notebook_holds_the_tutorials_python():
    nb = json.loads((ROOT / "examples" / "tutorial.ipynb").read_text())
    code = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]
    blocks = re.findall(r"^```python\n(.*?)^```", TUTORIAL.read_text(), re.S | re.M)
    for b in blocks:
        assert b.rstrip("\n") in code


@pytest.mark.e2e
def test_the_notebook_runs():
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(ROOT / "examples" / "tutorial.ipynb", as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                      for o in c.get("outputs", []))
    assert "holds 3152 81" in outputs and "the initial state WON" in outputs
