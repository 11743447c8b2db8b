"""The controller runtime (reset/step/allowed) and its C99 export, checked against each other.

The C test compiles the generated source with the system C compiler (skipped when there is
none) and feeds the same states to it and to the Python runtime: fresh runs from a few
thousand random states (inside and outside the grid and the domain), and the closed-loop
trajectories, where the memory moves.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dqverify as dq
from dqverify.games.controller import OutOfDomain

sys.path.insert(0, str(Path(__file__).resolve().parent))
from corpus import BASE  # noqa: E402

PATROL = BASE.replace('formula = "G !wall & F goal"', 'formula = "G !wall & G F goal & G F home"') \
    + '[sets.home]\nboxes = [[[0.0, 0.6], "any"]]\n'
HEADING = """
name = "heading"
[system]
states = ["x", "y", "th"]
inputs = ["v", "w"]
[system.dynamics]
x = "v*cos(th)"
y = "v*sin(th)"
th = "w"
[sampling]
tau = 0.4
substeps = 3
[state_space]
lower = [0, 0, -3.141592653589793]
upper = [3, 3, 3.141592653589793]
eta = [0.1, 0.1, 0.39269908169872414]
periodic = [false, false, true]
[input_space]
lower = [0.2, -1]
upper = [0.6, 1]
eta = [0.2, 0.5]
[sets.goal]
boxes = [[[2.2, 3], [2.2, 3], "any"]]
[sets.home]
boxes = [[[0, 0.8], [0, 0.8], "any"]]
[specification]
formula = "G F goal & G F home"
initial = [0.4, 0.4, 0.0]
[simulation]
max_steps = 300
"""


@pytest.fixture(scope="module", params=["reach_safe", "patrol", "heading"])
def solved(request):
    text = {"reach_safe": BASE, "patrol": PATROL, "heading": HEADING}[request.param]
    sol = dq.solve(dq.problem_from_toml(text))
    assert sol.verdict == "holds", sol.report
    return sol


def _python_runs(ctrl, runs):
    """For each run (a list of states): codes and inputs as the C driver prints them."""
    out = []
    for states in runs:
        ctrl.reset()
        for x in states:
            try:
                u = ctrl.step(x)
                out.append(("1", None) if u is None else ("0", tuple(u)))
            except OutOfDomain as e:
                out.append(("-1" if "outside" in str(e) or "finite" in str(e) else "-2", None))
    return out


def _runs(sol, rng, count=3000):
    g = sol.controller.grid
    lo, hi = g.first - g.eta, g.last + g.eta
    fresh = [[lo + rng.random(g.n) * (hi - lo)] for _ in range(count)]
    traj = [list(sol.trajectory.states)]
    other = sol.simulate(sol.trajectory.states[5], steps=60)
    return fresh + traj + [list(other.states)]


def test_runtime_matches_the_simulation(solved):
    """step() replays the inputs the closed-loop simulation applied (same tables, same memory)."""
    ctrl = solved.controller
    ctrl.reset()
    tr = solved.trajectory
    for k in range(len(tr.inputs)):
        u = ctrl.step(tr.states[k])
        assert u is not None and np.array_equal(u, tr.inputs[k]), k
        assert ctrl.memory == tr.memory[k + 1]


def test_runtime_refuses_out_of_domain(solved):
    ctrl = solved.controller
    ctrl.reset()
    g = ctrl.grid
    with pytest.raises(OutOfDomain, match="outside"):
        ctrl.step(np.where(g.periodic_mask, g.first, g.last + 10 * g.eta))
    with pytest.raises(OutOfDomain, match="dimension"):
        ctrl.step([0.0] * (g.n + 1))
    with pytest.raises(OutOfDomain):
        ctrl.step([np.nan] * g.n)
    losing = np.flatnonzero(~ctrl.domain)
    if len(losing):
        with pytest.raises(OutOfDomain, match="winning domain"):
            ctrl.step(g.centres([losing[0]])[0])


def test_allowed_is_permissive_and_contains_the_choice(solved):
    ctrl = solved.controller
    ctrl.reset()
    x = solved.trajectory.states[0]
    A = ctrl.allowed(x)
    u = ctrl.step(x)
    assert len(A) >= 1 and any(np.array_equal(u, a) for a in A)


def test_controller_file_roundtrip_runtime(solved, tmp_path):
    solved.controller.save(tmp_path / "c.npz")
    ctrl = dq.Controller.load(tmp_path / "c.npz")
    rng = np.random.default_rng(1)
    runs = _runs(solved, rng, 300)
    assert _python_runs(ctrl, runs) == _python_runs(solved.controller, runs)


DRIVER = r"""
#include <stdio.h>
#include "dqv.h"
int main(void) {
  dqv_state s; double x[DQV_N], u[DQV_NU]; int flag;
  while (scanf("%d", &flag) == 1) {
    if (flag) dqv_reset(&s);
    for (int k = 0; k < DQV_N; ++k) if (scanf("%lf", &x[k]) != 1) return 1;
    int r = dqv_step(&s, x, u);
    printf("%d", r);
    if (r == DQV_OK) for (int k = 0; k < DQV_NU; ++k) printf(" %.17g", u[k]);
    printf("\n");
  }
  return 0;
}
"""


def _cc():
    return shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def _driver(folder):
    """DRIVER compiled against ``folder``'s dqv.c at -Wall -Wextra -pedantic -Werror."""
    (folder / "main.c").write_text(DRIVER)
    exe = folder / "ctrl"
    r = subprocess.run([_cc(), "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror",
                        "-o", str(exe), "main.c", "dqv.c", "-lm"], cwd=folder,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return exe


def _c_runs(exe, runs):
    """The compiled DRIVER's answers on ``runs``: (code, input) per state, a reset per run."""
    lines = [f"{1 if k == 0 else 0} " + " ".join(repr(float(v)) for v in x)
             for states in runs for k, x in enumerate(states)]
    r = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return [(p[0], tuple(float(v) for v in p[1:]) if p[0] == "0" else None)
            for p in (line.split() for line in r.stdout.split("\n")[:-1])]


@pytest.mark.skipif(_cc() is None, reason="no C compiler on this machine")
def test_c_export_matches_python_runtime(solved, tmp_path):
    from dqverify.io.ccode import write_c
    paths = write_c(solved.controller, tmp_path, "dqv")
    assert [p.name for p in paths] == ["dqv.h", "dqv.c"]
    exe = _driver(tmp_path)
    rng = np.random.default_rng(0)
    runs = _runs(solved, rng)
    got = _c_runs(exe, runs)
    want = _python_runs(solved.controller, runs)
    assert len(got) == len(want) > 3000
    assert got == want
    codes = {c for c, _ in want}
    assert {"0", "-1"} <= codes  # inside and outside the grid were both exercised


def test_export_command_writes_c(tmp_path):
    (tmp_path / "s.toml").write_text(BASE)
    from dqverify.cli import main
    rc = main(["export", str(tmp_path / "s.toml"), "--controller-c", str(tmp_path / "c"), "-q"])
    assert rc == 0
    assert (tmp_path / "c" / "dqv.h").exists() and (tmp_path / "c" / "dqv.c").exists()


@pytest.fixture(scope="module")
def dynamic_solved():
    sol = dq.solve(dq.load_spec(Path(__file__).resolve().parent.parent / "specs"
                                / "integrator_patrol_dynamic.toml"))
    assert sol.verdict == "holds"
    return sol


def _replay(ctrl, tr):
    ctrl.reset()
    for k in range(len(tr.inputs)):
        u = ctrl.step(tr.states[k])
        assert u is not None and np.array_equal(u, tr.inputs[k]), k
        assert ctrl.memory == tr.memory[k + 1] and ctrl.region == tr.region[k], k


def test_a_dynamic_solution_has_its_model_and_no_monitor(dynamic_solved):
    """``abstraction`` is the dynamic model (a property, as on uniform solutions) and the
    runtime monitor is refused with the reason (it needs a uniform grid)."""
    from dqverify.errors import DQVerifyError
    assert dynamic_solved.abstraction is dynamic_solved.dm
    assert dynamic_solved.to_networkx(limit=10 ** 7).number_of_nodes() == \
        dynamic_solved.dm.n_states
    with pytest.raises(DQVerifyError, match="uniform abstraction"):
        dynamic_solved.monitor()


def test_dynamic_runtime_tracks_regions(dynamic_solved, tmp_path):
    """On a dynamic model the runtime tracks the region by the choosing rule and replays the
    simulated closed loop, in memory and from the files (controller.npz + regions.json)."""
    _replay(dynamic_solved.controller, dynamic_solved.trajectory)
    dynamic_solved.save(tmp_path)
    ctrl = dq.Controller.load(tmp_path / "controller.npz")
    _replay(ctrl, dynamic_solved.trajectory)
    bare = dq.Controller.load(tmp_path / "controller.npz", regions=tmp_path / "missing.json")
    with pytest.raises(OutOfDomain, match="regions"):
        bare.step(dynamic_solved.trajectory.states[0])
    ctrl.reset()
    with pytest.raises(OutOfDomain, match="outside region"):
        ctrl.step([19.5, 19.5])  # far from S_0


DYNAMIC_AUTOMATON = (Path(__file__).resolve().parent.parent / "specs"
                     / "integrator_patrol_dynamic.toml").read_text().replace(
    'formula = "G !hole & G F t1 & G F t2"',
    'formula = "G !hole & G (t1 -> F t2) & G F t1"\nbetween_samples = "sampled"')


@pytest.mark.skipif(_cc() is None, reason="no C compiler on this machine")
@pytest.mark.parametrize("which", ["patrol", "automaton"])
def test_dynamic_controllers_export_to_c_and_match_python(dynamic_solved, tmp_path, which):
    """A dynamic model's controller in C: the regions, their lattices and the choosing rule
    (stay while in S_i^ω, else next, else back), the tables over the global states; the same
    answers as the Python runtime on the closed loop, simulations from other starts (the
    region and the memory move), random states and runs that jump between regions."""
    from dqverify.io.ccode import write_c
    sol = dynamic_solved if which == "patrol" else dq.solve(
        dq.problem_from_toml(DYNAMIC_AUTOMATON))
    assert sol.verdict == "holds"
    write_c(sol.controller, tmp_path, "dqv")
    exe = _driver(tmp_path)
    rng = np.random.default_rng(5)
    p = sol.problem
    lo, hi = p.state_lower - 0.5, p.state_upper + 0.5
    runs = [[lo + rng.random(len(lo)) * (hi - lo)] for _ in range(1500)]
    tr = list(sol.trajectory.states)
    runs.append(tr)
    for k in (3, 11, 25):
        runs.append(list(sol.simulate(tr[min(k, len(tr) - 1)], steps=80).states))
    for k in range(2, min(len(tr), 40), 6):  # a jump to a random state mid-run
        runs.append(tr[:k] + [lo + rng.random(len(lo)) * (hi - lo)] + tr[k:k + 5])
    got = _c_runs(exe, runs)
    want = _python_runs(sol.controller, runs)
    assert got == want
    assert {"0", "-1"} <= {c for c, _ in want}


def test_packed_bits_decode_as_the_format_document_says(solved, tmp_path):
    """docs/controller-format.md: cell i of row k is bit 7 - i % 8 of byte i // 8 (numpy's
    packbits order). A reader written from that sentence alone gets the winning domain."""
    sol = solved
    path = tmp_path / "c.npz"
    sol.controller.save(path)
    z = np.load(path)
    K, N = sol.controller.winning.shape
    packed = z["winning"]
    i = np.arange(N)
    decoded = (packed[:, i // 8] >> (7 - i % 8)) & 1
    assert np.array_equal(decoded.astype(bool), sol.controller.winning)
