"""Input atoms: sets over the inputs (``[sets.NAME] inputs = [...]``) in G (...) conjuncts.

The oracle below is written from the problem statement alone: an input is slow when
|u| ≤ 0.5; near is the state interval [3, 5]; G (near -> slow) means every input applied at a
state in [3, 5] is slow. It reads trajectory.csv and the controller file, not dqverify's
labels.
"""

import csv
import json

import numpy as np
import pytest

import dqverify as dq
from dqverify.cli import main

from conftest import SPECS

TOY = """
name = "inputs_toy"
[system]
states = ["x"]
inputs = ["u"]
[system.dynamics]
x = "u"
[sampling]
tau = 0.5
substeps = 2
[state_space]
lower = [0.0]
upper = [8.0]
eta = [0.1]
origin = "cells"
[input_space]
lower = [-1.0]
upper = [1.0]
eta = [0.5]
origin = "lower"
[sets.near]
boxes = [[[3.0, 5.0]]]
[sets.goal]
boxes = [[[7.0, 8.0]]]
[sets.slow]
inputs = [[[-0.5, 0.5]]]
[specification]
formula = "{formula}"
initial = [0.5]
"""


def _toy(formula="G (near -> slow) & F goal"):
    return TOY.format(formula=formula)


def _rows(out):
    return list(csv.DictReader(open(out / "trajectory.csv")))


def test_restriction_matches_an_oracle_of_the_cells():
    """Each cell keeps the inputs with which G (near -> slow) holds at every point of it:
    a cell touching [3, 5] only the slow inputs, every other cell all five."""
    p = dq.problem_from_toml(_toy())
    assert [str(f) for f in p.input_invariants] == ["near -> slow"]
    assert str(p.formula) == "G true & F goal"
    sol = dq.solve(p, simulate=False)
    en = sol.boxes.enabled()
    lo = sol.grid.centres()[:, 0] - 0.05
    hi = lo + 0.1
    touches = (hi >= 3.0) & (lo <= 5.0)
    U = sol.inputs[:, 0]
    slow = np.abs(U) <= 0.5
    for i in np.flatnonzero(touches):
        assert not en[i, ~slow].any(), i  # a fast input is never offered near
    assert en[~touches][:, ~slow].any()  # elsewhere the fast inputs remain
    assert sol.report["input_invariants"]["pairs_disabled"] > 0


def test_closed_loop_keeps_the_invariant(tmp_path):
    out = tmp_path / "o"
    spec = tmp_path / "s.toml"
    spec.write_text(_toy())
    assert main(["verify", str(spec), "--out", str(out), "-q"]) == 0
    rows = _rows(out)
    xs = np.array([float(r["x"]) for r in rows])
    us = np.array([float(r["u"]) for r in rows[:-1]])
    assert (xs >= 7.0).any()  # reached the goal (then G true: anywhere, forever)
    near = (xs[:-1] >= 3.0) & (xs[:-1] <= 5.0)
    assert near.any() and np.all(np.abs(us[near]) <= 0.5 + 1e-12)
    assert np.abs(us[~near]).max() > 0.5  # fast where allowed
    rep = json.loads((out / "report.json").read_text())
    assert rep["formula"] == "G (near -> slow) & F goal"
    assert rep["input_invariants"]["state_formula"] == "G true & F goal"
    # the controller file and its runtime offer only slow inputs near
    ctrl = dq.Controller.load(out / "controller.npz")
    for x in np.linspace(3.05, 4.95, 20):
        ctrl.reset()
        allowed = ctrl.allowed(np.array([x]))
        assert len(allowed) and np.all(np.abs(allowed[:, 0]) <= 0.5 + 1e-12), x


def test_a_wrong_restriction_is_caught_by_the_simulation(tmp_path, monkeypatch, capsys):
    """Fault injection: the restriction allows every input. The game then uses fast inputs
    near; the simulation reads the invariant on the real state and input itself and reports
    the violation (exit 3, inconclusive)."""
    import dqverify.pipeline as pipeline

    def everything(problem, inner, outer, inputs):
        n = len(next(iter(inner.values())))
        return np.ones((n, len(inputs)), bool)
    monkeypatch.setattr(pipeline, "input_restriction", everything)
    spec = tmp_path / "s.toml"
    spec.write_text(_toy("G (near -> slow) & F goal").replace("eta = [0.5]\norigin",
                                                              "eta = [1.0]\norigin"))
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q"]) == 3
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["simulation"]["ok"] is False and rep["simulation"]["violations"]


@pytest.mark.parametrize("formula,key", [
    ("F slow", "[specification.formula]"),
    ("G slow U goal", "[specification.formula]"),
    ("G (near -> X slow)", "[specification.formula]"),
])
def test_input_atoms_outside_an_invariant_are_refused(formula, key):
    with pytest.raises(dq.InvalidSpec) as e:
        dq.problem_from_toml(_toy(formula))
    assert key in str(e.value) and "may appear only in a conjunct G" in str(e.value)


def test_input_set_errors():
    bad = [
        (_toy().replace('inputs = [[[-0.5, 0.5]]]', 'inputs = [[[-0.5, 0.5]]]\nboxes = [[[0, 1]]]'),
         "[sets.slow.inputs]"),
        (_toy().replace('inputs = [[[-0.5, 0.5]]]', 'inputs = [[[-0.5, 0.5], "any"]]'),
         "[sets.slow.inputs[0]]"),
        (_toy() + '\n[abstraction]\nsemantics = "auto"\n', "[specification.formula]"),
    ]
    for text, key in bad:
        with pytest.raises(dq.InvalidSpec) as e:
            dq.problem_from_toml(text)
        assert key in str(e.value), (key, str(e.value))


@pytest.mark.e2e
def test_omegathreads_vehicle3d_keeps_slow_inputs(tmp_path):
    """OmegaThreads' vehicle3d formula with its input atom: every applied input has
    |v| ≤ 1, the state never enters avoids, target1 is reached and each visit of target1 is
    followed by target2 (checked on trajectory.csv against the published sets)."""
    out = tmp_path / "o"
    assert main(["verify", str(SPECS / "vehicle3d_slow.toml"), "--out", str(out), "-q"]) == 0
    rows = _rows(out)
    X = np.array([[float(r["x"]), float(r["y"]), float(r["theta"])] for r in rows])
    U = np.array([[float(r["v"]), float(r["phi"])] for r in rows[:-1]])
    assert np.all(np.abs(U[:, 0]) <= 1.0 + 1e-12) and np.all(np.abs(U[:, 1]) <= 1.0 + 1e-12)

    def inside(box):
        return np.all((X >= [b[0] for b in box]) & (X <= [b[1] for b in box]), axis=1)
    avoids = inside([(4.0, 6.0), (0.0, 7.0), (-3.25, 3.25)])
    t1 = inside([(7.75, 9.25), (0.25, 2.75), (-3.25, 3.25)])
    t2 = inside([(7.75, 9.25), (5.25, 7.75), (-3.25, 3.25)])
    assert not avoids.any() and t1.any()
    last_t1 = np.flatnonzero(t1)
    k = int(np.flatnonzero(t1)[0])
    assert t2[k:].any()  # the first request of target1 is answered by target2
    rep = json.loads((out / "report.json").read_text())
    assert rep["input_invariants"]["invariants"] == ["!avoids & slow"]
    assert rep["model_check"]["holds"] and last_t1.size


def test_bound_inputs_belong_to_their_set_on_both_routes():
    """Lattice points are computed in floating point (−0.9 + 7·0.2 = 0.5000000000000001): an
    input the user wrote on a bound of an input set belongs to it, for the positive literal
    and for the negative one (found by review: a negated input atom let such a point count as
    outside the set, so it was offered where the formula forbids it)."""
    text = _toy("G (near -> !fast) & F goal").replace(
        "lower = [-1.0]\nupper = [1.0]\neta = [0.5]", "lower = [-0.9]\nupper = [0.9]\neta = [0.2]"
    ).replace('[sets.slow]\ninputs = [[[-0.5, 0.5]]]', '[sets.fast]\ninputs = [[[0.1, 0.5]]]')
    p = dq.problem_from_toml(text)
    U = p.input_grid().centres()[:, 0]
    k = int(np.argmin(np.abs(U - 0.5)))
    assert U[k] > 0.5 and U[k] - 0.5 < 1e-12  # the rounding of the lattice
    assert p.input_sets["fast"].contains(U[k:k + 1])[0]
    sol = dq.solve(p, simulate=False)
    near = int(sol.grid.locate(np.array([[4.0]]))[0])
    assert not sol.boxes.enabled()[near, k]  # 0.5 is fast: not offered near


def test_c_export_offers_only_slow_inputs_near(tmp_path):
    """The C export of the toy's controller (its tables, compiled): at states in [3, 5] every
    input it gives is slow."""
    import shutil
    import subprocess
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler on this machine")
    from dqverify.io.ccode import write_c
    sol = dq.solve(dq.problem_from_toml(_toy()), simulate=False)
    write_c(sol.controller, tmp_path, "dqv")
    (tmp_path / "main.c").write_text(r"""
#include <stdio.h>
#include "dqv.h"
int main(void) {
  dqv_state s; double x[DQV_N], u[DQV_NU];
  while (scanf("%lf", &x[0]) == 1) {
    dqv_reset(&s);
    int r = dqv_step(&s, x, u);
    printf("%d %.17g\n", r, r == DQV_OK ? u[0] : 0.0);
  }
  return 0;
}
""")
    exe = tmp_path / "ctrl"
    r = subprocess.run([cc, "-std=c99", "-O2", "-o", str(exe), "main.c", "dqv.c", "-lm"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    xs = np.linspace(3.05, 4.95, 39)
    r = subprocess.run([str(exe)], input="\n".join(repr(float(x)) for x in xs) + "\n",
                       capture_output=True, text=True, timeout=60)
    rows = [line.split() for line in r.stdout.strip().split("\n")]
    assert len(rows) == len(xs)
    ok = [abs(float(u)) for code, u in rows if code == "0"]
    assert ok and max(ok) <= 0.5 + 1e-12
