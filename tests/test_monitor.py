"""The runtime monitor (issue #28, item 3): the measured state must lie in the successor box
the abstraction predicted for the previous (cell, input).

* The recomputed boxes (:meth:`SuccessorModel.predict`) contain the abstraction's stored boxes
  of every pair the controller uses, on systems with the automatic, ``map`` and ``ode`` growth
  bounds, a periodic axis and the validated post.
* The C monitor (``write_monitor_c``) computes the same boxes as the Python one, and the C
  runtime with the monitor answers as :class:`RuntimeMonitor` on the closed loop, on fresh starts
  and on trajectories with states moved off the model (the injected fault fires in both).
* The fallback hook is called with the status and may write the input.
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
from dqverify.games.monitor import STATUS, OffModel

sys.path.insert(0, str(Path(__file__).resolve().parent))
from corpus import BASE  # noqa: E402
from test_runtime import HEADING  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

#: SCOTS's vehicle growth bound as a ``map``, on the heading system (a periodic axis)
HEADING_MAP = HEADING.replace("[sets.goal]", """[growth_bound]
kind = "map"
[growth_bound.expressions]
r_x = "r_x + abs(v)*r_th*tau"
r_y = "r_y + abs(v)*r_th*tau"
r_th = "r_th"

[sets.goal]""")
#: the growth bound as an ODE (dr/dt ≥ the Jacobian's bounds times r) on the 2-D base problem,
#: depending on the state (a radius per cell)
BASE_ODE = BASE.replace("[sets.", """[growth_bound]
kind = "ode"
[growth_bound.expressions]
r_p = "0.0*r_p"
r_q = "-r_q + 0.01*abs(q)*r_q"

[sets.""", 1)


def _cc():
    return shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


@pytest.fixture(scope="module", params=["base", "heading", "heading_map", "base_ode"])
def solved(request):
    text = {"base": BASE, "heading": HEADING, "heading_map": HEADING_MAP,
            "base_ode": BASE_ODE}[request.param]
    sol = dq.solve(dq.problem_from_toml(text))
    assert sol.verdict == "holds", sol.report
    return sol


def _used_pairs(sol):
    ctrl = sol.controller
    K, N = ctrl.choice.shape
    q, c = np.nonzero((ctrl.choice >= 0) & ctrl.winning)
    return c, ctrl.choice[q, c].astype(np.int64)


def test_recomputed_boxes_contain_the_stored_ones(solved):
    model = solved.successor_model()
    cells, js = _used_pairs(solved)
    lo, hi = model.predict(cells, js)
    b = solved.boxes
    pairs = cells * b.n_inputs + js
    slo, shi = b.lo[pairs].astype(np.int64), b.hi[pairs].astype(np.int64)
    assert len(cells) > 20
    npts = solved.grid.npts
    for p in range(len(cells)):  # every stored successor cell is in the recomputed box
        for k in range(solved.grid.n):
            for v in (slo[p, k], shi[p, k]):
                assert model.contains(lo[p], hi[p], np.where(np.arange(solved.grid.n) == k,
                                                             v % npts[k], lo[p] % npts)), p
    same = np.all((lo == slo) & (hi == shi), axis=1).mean()
    assert same > 0.99, same  # widened by 1e-9 cells only


def test_monitor_replays_the_closed_loop_and_fires_off_model(solved):
    mon = solved.monitor()
    tr = solved.trajectory
    mon.reset()
    for x in tr.states[:-1]:
        if mon.step(x) is None:
            break
    assert mon.fired == 0
    mon.reset()
    mon.step(tr.states[0])
    far = tr.states[0] + 4 * solved.grid.eta
    with pytest.raises(OffModel):
        mon.step(far)
    assert mon.fired == 1
    seen = []
    fb = solved.monitor(fallback=lambda x, status, msg: seen.append(status) or np.zeros(2))
    fb.reset()
    fb.step(tr.states[0])
    assert np.array_equal(fb.step(far), np.zeros(2)) and seen == ["off_model"]


def test_a_broken_model_is_caught_by_the_monitor():
    """Fault injection: the controller of the base problem run on a plant that drifts (a
    constant push the model does not have): the monitor fires before the run ends."""
    sol = dq.solve(dq.problem_from_toml(BASE))
    mon = sol.monitor()
    x = np.asarray(sol.problem.initial, float)
    mon.reset()
    fired = False
    for _ in range(200):
        try:
            u = mon.step(x)
        except OffModel:
            fired = True
            break
        except OutOfDomain:
            break
        if u is None:
            break
        tr = sol.kernels.trace(x, u, sol.problem.tau, sol.problem.substeps, 1)
        x = tr[-1] + np.array([0.0, 0.3])  # the unmodelled push
    assert fired


MONITOR_DRIVER = r"""
#include <stdio.h>
#include "dqv.h"
#include "dqv_monitor.h"
static int calls, last;
static void fallback(const double x[DQV_N], double u[DQV_NU], int status, void *ctx) {
  (void)x; (void)ctx;
  ++calls; last = status;
  for (int k = 0; k < DQV_NU; ++k) u[k] = 0.0;
}
int main(int argc, char **argv) {
  (void)argv;
  dqv_state s; double x[DQV_N], u[DQV_NU]; int flag;
  if (argc > 1) {  /* predict mode: lines "c_0 .. c_n-1 j" */
    long c[DQV_N], lo[DQV_N], hi[DQV_N], j;
    for (;;) {
      for (int k = 0; k < DQV_N; ++k) if (scanf("%ld", &c[k]) != 1) return 0;
      if (scanf("%ld", &j) != 1) return 1;
      dqv_predict(c, j, lo, hi);
      for (int k = 0; k < DQV_N; ++k) printf("%ld %ld ", lo[k], hi[k]);
      printf("\n");
    }
  }
  dqv_set_fallback(fallback, NULL);
  while (scanf("%d", &flag) == 1) {
    if (flag) dqv_reset(&s);
    for (int k = 0; k < DQV_N; ++k) if (scanf("%lf", &x[k]) != 1) return 1;
    int before = calls;
    int r = dqv_step(&s, x, u);
    if (r < 0 && (calls != before + 1 || last != r)) return 2;  /* the hook saw it */
    printf("%d", r);
    if (r == DQV_OK) for (int k = 0; k < DQV_NU; ++k) printf(" %.17g", u[k]);
    printf("\n");
  }
  return 0;
}
"""


def _compile(tmp_path, files, exe="mon"):
    r = subprocess.run([_cc(), "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror",
                        "-o", exe, *files, "-lm"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return tmp_path / exe


def monitor_answers(mon, runs):
    """What the Python runtime with the monitor answers, as the C driver prints it: (code,
    input) per state; each run starts with a reset."""
    mon.fallback = lambda x, status, msg: str(STATUS[status])  # the C header's codes
    out = []
    for states in runs:
        mon.reset()
        for x in states:
            u = mon.step(x)
            out.append(("1", None) if u is None else (u, None) if isinstance(u, str)
                       else ("0", tuple(u)))
    return out


def _python_codes(sol, runs):
    return monitor_answers(sol.monitor(), runs)


def c_answers(exe, runs):
    """What the compiled driver answers on ``runs`` (its lines "reset x_0 ... x_n-1")."""
    lines = [f"{1 if k == 0 else 0} " + " ".join(repr(float(v)) for v in x)
             for states in runs for k, x in enumerate(states)]
    r = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stderr)
    return [(p[0], tuple(float(v) for v in p[1:]) if p[0] == "0" else None)
            for p in (line.split() for line in r.stdout.split("\n")[:-1])]


def _runs(sol, rng, count=600):
    g = sol.grid
    lo, hi = g.first - g.eta, g.last + g.eta
    fresh = [[lo + rng.random(g.n) * (hi - lo)] for _ in range(count)]
    traj = list(sol.trajectory.states)
    runs = fresh + [traj]
    for k in range(1, min(len(traj), 30), 3):  # the trajectory with one state moved away
        bent = [np.array(x) for x in traj[:k + 3]]
        bent[k] = bent[k] + rng.choice([-1, 1], g.n) * rng.integers(1, 5, g.n) * g.eta
        runs.append(bent)
    return runs


@pytest.mark.skipif(_cc() is None, reason="no C compiler on this machine")
def test_c_monitor_matches_the_python_monitor(solved, tmp_path):
    from dqverify.io.ccode import write_c
    model = solved.successor_model()
    paths = write_c(solved.controller, tmp_path, "dqv", monitor=model)
    assert [p.name for p in paths] == ["dqv.h", "dqv.c", "dqv_monitor.h", "dqv_monitor.c"]
    (tmp_path / "main.c").write_text(MONITOR_DRIVER)
    exe = _compile(tmp_path, ["main.c", "dqv.c", "dqv_monitor.c"])
    # the boxes, pair by pair
    rng = np.random.default_rng(1)
    g = solved.grid
    cells = rng.integers(0, g.size, 3000)
    js = rng.integers(0, len(solved.inputs), 3000)
    coords = g.coords(cells)
    text = "\n".join(" ".join(str(int(v)) for v in c) + f" {j}" for c, j in zip(coords, js))
    r = subprocess.run([str(exe), "predict"], input=text + "\n", capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = np.array([[int(v) for v in line.split()] for line in r.stdout.strip().split("\n")])
    lo, hi = model.predict(cells, js)
    want = np.stack([lo, hi], axis=2).reshape(len(cells), -1)
    assert np.array_equal(got, want)
    # the runtime, status by status
    runs = _runs(solved, rng)
    got = c_answers(exe, runs)
    want = _python_codes(solved, runs)
    assert got == want
    assert {"0", "-1", "-3"} <= {c for c, _ in want}  # the monitor fired on the bent runs


ORDERING = (ROOT / "specs" / "integrator_ordering.toml").read_text()
#: the ordering with ``a`` cut by a ``where`` constraint: its letter is decided in C by the
#: constraint's straight-line code on the boundary cells
ORDERING_WHERE = ORDERING.replace(
    'boxes = [[[8.0, 9.5], [8.0, 9.5]]]',
    'boxes = [[[8.0, 9.5], [8.0, 9.5]]]\nwhere = ["(x - 8.75)^2 + (y - 8.75)^2 <= 0.6"]')


@pytest.fixture(scope="module", params=["ordering", "ordering_where", "response"])
def automaton_solved(request):
    text = {"ordering": ORDERING, "ordering_where": ORDERING_WHERE,
            "response": (ROOT / "specs" / "integrator_response.toml").read_text()}[request.param]
    sol = dq.solve(dq.problem_from_toml(text))
    assert sol.verdict == "holds" and sol.controller.automaton is not None, sol.report
    return sol


@pytest.mark.skipif(_cc() is None, reason="no C compiler on this machine")
def test_automaton_controllers_export_to_c_and_match_python(automaton_solved, tmp_path):
    """An automaton controller in C: the letter of the measured state from the cell's class
    or from the sets (boxes, ``where`` constraints), q ← δ(q, letter), the input of (q, cell);
    with the monitor. Same answers as the Python runtime on the closed loop, on simulations
    from other starts (the memory moves), on fresh starts and on bent runs."""
    from dqverify.io.ccode import write_c
    sol = automaton_solved
    write_c(sol.controller, tmp_path, "dqv", monitor=sol.successor_model())
    (tmp_path / "main.c").write_text(MONITOR_DRIVER)
    exe = _compile(tmp_path, ["main.c", "dqv.c", "dqv_monitor.c"])
    rng = np.random.default_rng(2)
    runs = _runs(sol, rng, count=400)
    dom = np.flatnonzero(sol.controller.start_winning)
    for c in rng.choice(dom, 8, replace=False):
        runs.append(list(sol.simulate(sol.grid.centres([c])[0], steps=40).states))
    got = c_answers(exe, runs)
    want = _python_codes(sol, runs)
    assert got == want
    codes = {c for c, _ in want}
    assert {"0", "-3"} <= codes
    boundary = sol.controller.class_must != sol.controller.class_may
    assert boundary.any()  # some letters were decided from the sets


@pytest.mark.e2e
@pytest.mark.skipif(_cc() is None, reason="no C compiler on this machine")
def test_vehicle_sequence_exports_to_c_and_matches_python(tmp_path):
    """Issue #28's automaton case: `vehicle_sequence` (r1, then m, then r2 among SCOTS's
    obstacles; 91,035 cells, a parity automaton) in C with the monitor, compiled at -Wall
    -Wextra without a warning, answers as the Python runtime on its closed loop, fresh starts
    and bent runs."""
    from dqverify.io.ccode import write_c
    sol = dq.solve(dq.load_spec(ROOT / "specs" / "vehicle_sequence.toml"))
    assert sol.verdict == "holds" and sol.controller.automaton is not None
    write_c(sol.controller, tmp_path, "dqv", monitor=sol.successor_model())
    (tmp_path / "main.c").write_text(MONITOR_DRIVER)
    exe = _compile(tmp_path, ["main.c", "dqv.c", "dqv_monitor.c"])
    runs = _runs(sol, np.random.default_rng(4), count=1500)
    got = c_answers(exe, runs)
    assert got == _python_codes(sol, runs)
    assert {"0", "-3"} <= {c for c, _ in got}
