"""Certified compression (issue #28, item 1): a permissive controller determinized into
decision trees whose every leaf input is allowed on all its cells, checked again by the
independent checks, and exported as C that a firmware engineer can drop in."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dqverify as dq
from dqverify.abstractions.grid import UniformGrid
from dqverify.cli import main
from dqverify.games.compress import DONE, LOSING, grow

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
DI_TEXT = (ROOT / "examples" / "double_integrator.toml").read_text()
#: the tutorial's cart as an until formula (one memory: compressed)
DI_U = DI_TEXT.replace('formula = "G !obstacle & F target"', 'formula = "!obstacle U target"')


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 9), st.integers(2, 9), st.integers(1, 4), st.integers(0, 2 ** 31 - 1))
def test_every_leaf_input_is_allowed_on_its_cells(a, b, labels, seed):
    """Random allowed sets on a random grid: the tree's label of every cell is one of its
    allowed labels (the DONE column included), whatever the sets."""
    rng = np.random.default_rng(seed)
    g = UniformGrid.lattice([0, 0], [a - 1, b - 1], [1, 1])
    cells = np.flatnonzero(rng.random(g.size) < 0.8)
    allowed = rng.random((len(cells), labels + 1)) < 0.4
    allowed[np.arange(len(cells)), rng.integers(0, labels + 1, len(cells))] = True
    tree = grow(g, cells, allowed)
    lab = tree.predict(g.coords(cells))
    col = np.where(lab == DONE, labels, lab)
    assert allowed[np.arange(len(cells)), col].all()
    assert tree.n_decisions <= len(cells)


def _cc():
    return shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def _compile(folder, name="dqv"):
    harness = folder / "harness.c"
    harness.write_text(f"""#include <stdio.h>
#include "{name}.h"
int main(void) {{
  double x[{name.upper()}_N], u[{name.upper()}_NU];
  {name}_state s;
  while (1) {{
    for (int k = 0; k < {name.upper()}_N; ++k) if (scanf("%lf", &x[k]) != 1) return 0;
    {name}_reset(&s);
    int r = {name}_step(&s, x, u);
    printf("%d", r);
    if (r == {name.upper()}_OK) for (int k = 0; k < {name.upper()}_NU; ++k) printf(" %.17g", u[k]);
    printf("\\n");
  }}
}}
""")
    exe = folder / "harness"
    subprocess.run(["cc", "-std=c99", "-Os", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                    str(harness), str(folder / f"{name}.c"), "-lm"], check=True)
    obj = folder / f"{name}.o"
    subprocess.run(["cc", "-std=c99", "-Os", "-c", "-o", str(obj), str(folder / f"{name}.c")],
                   check=True)
    return exe, obj


def _text_rodata(obj) -> int:
    out = subprocess.run(["size", "-A", str(obj)], check=True, capture_output=True,
                         text=True).stdout
    return sum(int(line.split()[1]) for line in out.splitlines()
               if line.startswith((".text", ".rodata")))


@pytest.mark.e2e
def test_dcdc_compresses_is_checked_again_and_its_c_matches(tmp_path, capsys):
    """SCOTS's DC-DC safety controller: one tree for the domain and the inputs (391 decisions,
    most of them the domain's edge), checked again (certificate, model check, simulation), C
    with no warning at -Wall -Wextra -std=c99 that answers as the Python tree does on random
    states, more than 100× smaller than the lookup table."""
    spec = ROOT / "specs" / "dcdc_safety.toml"
    out = tmp_path / "c"
    assert main(["export", str(spec), "--controller-c", str(out), "--compress", "-q"]) == 0
    printed = capsys.readouterr().out
    assert "certificate holds" in printed and "model check holds" in printed
    sol = dq.solve(dq.load_spec(spec), simulate=False)
    c = dq.compress(sol)
    assert c.verified and c.tree.n_decisions <= 500
    exe, obj = _compile(out)
    g = sol.grid
    rng = np.random.default_rng(0)
    X = rng.uniform(g.first - g.eta, g.last + g.eta, size=(2000, g.n))
    run = subprocess.run([str(exe)], input="\n".join(" ".join(repr(float(v)) for v in x)
                                                      for x in X) + "\n",
                         capture_output=True, text=True, check=True).stdout.splitlines()
    cells = g.locate(X)
    for x, cell, line in zip(X, cells, run):
        f = line.split()
        if cell < 0:
            assert f[0] == "-1"
            continue
        co = g.coords(np.array([cell]))
        j = c.tree.predict(co)[0]
        if j == LOSING:
            assert f[0] == "-2" and not sol.controller.winning[0, cell]
            continue
        assert sol.controller.winning[0, cell]
        assert f[0] == "0" and np.allclose([float(v) for v in f[1:]], sol.inputs[j])
        assert sol.controller.permissive[cell, j]
    table = tmp_path / "t"
    assert main(["export", str(spec), "--controller-c", str(table), "-q"]) == 0
    _, tobj = _compile(table)
    small, big = _text_rodata(obj), _text_rodata(tobj)
    assert small * 100 < big, (small, big)


def test_a_wrong_leaf_is_caught(monkeypatch):
    """Fault injection: every leaf of the input tree set to input 0. The compressed
    controller no longer decreases the ranking, and the certificate check says so."""
    import dqverify.api as api
    import dqverify.games.compress as gc
    sol = dq.solve(dq.problem_from_toml(DI_U), simulate=False)
    assert dq.compress(sol, simulate=False).verified
    real = gc.compress

    def wrong(ctrl, memory=0, max_nodes=1_000_000, model=None):
        t = real(ctrl, memory, max_nodes, model)
        return gc.DecisionTree(t.feature, t.threshold, t.left, t.right,
                               np.where((t.feature < 0) & (t.label >= 0), 0,
                                        t.label).astype(np.int32))
    monkeypatch.setattr(api, "tree_of", wrong)
    bad = dq.compress(sol, simulate=False)
    assert not bad.verified and not bad.certificate.holds


def test_compress_refuses_what_it_does_not_cover(tmp_path, capsys):
    di = tmp_path / "di.toml"
    di.write_text(DI_TEXT)
    assert main(["export", str(di), "--compress", "-q"]) == 2
    assert "--compress needs --controller-c" in capsys.readouterr().err
    dyn = ROOT / "specs" / "integrator_patrol_dynamic.toml"
    assert main(["export", str(dyn), "--controller-c", str(tmp_path / "c"), "--compress",
                 "-q"]) == 2
    assert "dynamic model" in capsys.readouterr().err


def test_the_compression_record():
    sol = dq.solve(dq.problem_from_toml(DI_U), simulate=False)
    rec = dq.compress(sol).to_dict()
    assert rec["verified"] and rec["certificate"] and rec["model_check"]
    assert rec["trees"][0]["decisions"] > 0 and rec["label_stride"] == 1
    json.dumps(rec)


def _read_scs(path):
    """A reader written from SCOTS v0.2's FileReader: the grids and the winning domain."""
    lines = Path(path).read_text().splitlines()
    assert lines[0] == "#SCOTS:v0.2" and lines[1] == "#TYPE:STATICCONTROLLER"

    def vector(start, name):
        i = lines.index(f"#VECTOR:{name}", start)
        k = int(lines[i + 1].split(":")[1])
        return [float(v) for v in lines[i + 2:i + 2 + k]]
    grids = {}
    for title in ("STATE_SPACE", "INPUT_SPACE"):
        s = lines.index(f"#SCOTS:{title}")
        grids[title] = tuple(vector(s, v) for v in ("ETA", "LOWER_LEFT", "UPPER_RIGHT"))
    i = lines.index("#MATRIX:DATA")
    rows, cols = map(int, lines[i + 1].split(":")[1].split())
    dom = {}
    for line in lines[i + 2:]:
        if line == "#END":
            break
        f = [int(v) for v in line.split()]
        dom[f[0]] = set(f[1:])
    return grids, rows, cols, dom


def test_the_scots_file_holds_the_permissive_controller(tmp_path):
    """export --scs: SCOTS's grids (first and last points, eta), every winning state with its
    valid inputs numbered as SCOTS numbers them (the first coordinate fastest)."""
    spec = tmp_path / "u.toml"
    spec.write_text(DI_U)
    assert main(["export", str(spec), "--scs", str(tmp_path / "c.scs"), "-q"]) == 0
    grids, rows, cols, dom = _read_scs(tmp_path / "c.scs")
    sol = dq.solve(dq.problem_from_toml(DI_U), simulate=False)
    g, ctrl = sol.grid, sol.controller
    eta, lo, hi = grids["STATE_SPACE"]
    assert np.allclose(eta, g.eta) and np.allclose(lo, g.first)
    assert np.allclose(hi, g.first + (g.npts - 1) * g.eta)
    assert rows == g.size and cols == len(sol.inputs)
    ueta, ulo, _ = grids["INPUT_SPACE"]
    assert set(dom) == set(np.flatnonzero(ctrl.winning[0]).tolist())
    for i, js in list(dom.items())[:500]:
        # SCOTS's state index: the cell of the grid point, the first coordinate fastest
        x = g.centres(np.array([i]))[0]
        c = np.rint((x - np.array(lo)) / np.array(eta)).astype(int)
        assert int(c @ g.strides) == i
        got = set()
        for j in js:
            u = np.array(ulo) + np.array(
                [(j // int(np.prod([len(np.unique(sol.inputs[:, q])) for q in range(k)]))) %
                 len(np.unique(sol.inputs[:, k])) for k in range(sol.inputs.shape[1])]) * ueta
            got.add(int(np.flatnonzero(np.all(np.isclose(sol.inputs, u), axis=1))[0]))
        want = set(np.flatnonzero(ctrl.permissive[i]).tolist()) or set(range(cols))
        assert got == want


ORDERING = (ROOT / "specs" / "integrator_ordering.toml").read_text()


@pytest.fixture(scope="module", params=["reach_safe", "patrol", "automaton"])
def memory_compressed(request):
    """Controllers with memory: the tutorial's `G !obstacle & F target` (reach, then stay
    safe: 2 memories), a patrol between two boxes (one memory per target) and an automaton
    controller (`!b U a & F b & G !block`)."""
    from test_runtime import HEADING  # G F goal & G F home on a unicycle (a periodic axis)
    text = {"reach_safe": DI_TEXT, "patrol": HEADING, "automaton": ORDERING}[request.param]
    sol = dq.solve(dq.problem_from_toml(text))
    assert sol.verdict == "holds", sol.report
    return sol, dq.compress(sol)


def test_memory_and_automaton_controllers_compress_and_are_checked_again(memory_compressed):
    sol, c = memory_compressed
    ctrl = sol.controller
    assert len(c.trees) == ctrl.n_memory > 1
    assert c.verified and c.certificate.holds and c.model_check.holds and c.simulation_ok
    # the trees keep every memory's winning domain and choose inputs the certificate accepts
    assert np.array_equal(c.controller.winning, ctrl.winning)
    assert c.n_decisions < ctrl.winning.sum()
    if ctrl.automaton is None:
        assert c.label_stride == ctrl.n_memory


@pytest.mark.skipif(_cc() is None, reason="no C compiler on this machine")
def test_compressed_memory_controllers_in_c_match_python(memory_compressed, tmp_path):
    """The trees in C (with the monitor) answer as the Python runtime of the compressed
    controller, status for status, on the closed loop, fresh starts and bent runs."""
    from dqverify.games.monitor import RuntimeMonitor
    from dqverify.io.ccode import write_tree_c
    from test_monitor import MONITOR_DRIVER, _runs, c_answers, monitor_answers
    from test_monitor import _compile as compile_monitor
    sol, c = memory_compressed
    model = sol.successor_model()
    write_tree_c(c.controller, c.trees, tmp_path, "dqv", monitor=model, stride=c.label_stride)
    (tmp_path / "main.c").write_text(MONITOR_DRIVER)
    exe = compile_monitor(tmp_path, ["main.c", "dqv.c", "dqv_monitor.c"])
    runs = _runs(sol, np.random.default_rng(3), count=300)
    mon = RuntimeMonitor(c.controller, model)
    assert c_answers(exe, runs) == monitor_answers(mon, runs)
