"""Factored abstractions of decoupled systems and the safety game solved on the fly (#24).

The block tables must give, pair by pair, the boxes the stored abstraction writes; the sweep
solver must give the parity route's winning region; and the checks of a factored run must
fire on a wrong table (they recompute the chosen pairs from the whole system).
"""

import dataclasses
import json

import numpy as np
import pytest

import dqverify as dq
from dqverify.abstractions.factored import build_factored, decoupled_blocks
from dqverify.abstractions.uniform import chosen_boxes
from dqverify.checks.automaton_loop import check_parity, closed_loop
from dqverify.cli import main
from dqverify.games.onthefly import is_safety_automaton, solve_safety_product
from dqverify.games.synthesize import automaton_controller
from dqverify.pipeline import factored_route, representation_of, run_estimate
from dqverify.symbolic import (auto_table_of, input_lattice, problem_kernels,
                               uniform_abstraction)

from conftest import SPECS

COARSE = ("eta = [0.1, 0.1, 0.1, 0.1]", "eta = [0.5, 0.3, 0.5, 0.3]")
MEDIUM = ("eta = [0.1, 0.1, 0.1, 0.1]", "eta = [0.25, 0.2, 0.25, 0.2]")

#: a decoupled 3-D system with a periodic heading, a nonlinear coordinate and an excluded
#: obstacle
MIXED = """
name = "mixed"
[system]
states = ["x", "h", "y"]
inputs = ["a", "b"]
[system.dynamics]
x = "a"
h = "b - 0.1*sin(h)"
y = "-0.5*y + 0.2*sin(3*y) + 0.1*a"
[sampling]
tau = 0.4
[state_space]
lower = [0, -3.141592653589793, -0.4]
upper = [4, 3.141592653589793, 1]
eta = [0.25, 0.3926990816987241, 0.1]
periodic = [false, true, false]
[input_space]
lower = [-1, -1]
upper = [1, 1]
eta = [0.5, 0.5]
[growth_bound]
kind = "auto"
[sets.safe]
boxes = [[[0.3, 3.7], "any", [-0.4, 1]]]
[sets.obstacle]
boxes = [[[1.8, 2.2], [-0.5, 0.5], [-0.4, 1]]]
[sets.left]
boxes = [[[0, 2], "any", "any"]]
[specification]
formula = "{formula}"
[abstraction]
exclude = ["obstacle"]
"""


#: three blocks: an input no coordinate reads (it joins the first), a constant coordinate
#: (a block without inputs) and a disturbance
ODD = """
name = "odd"
[system]
states = ["a", "b", "c"]
inputs = ["u", "v", "w"]
[system.dynamics]
a = "u - 0.2*a"
b = "0"
c = "-c + 0.5*v*c"
[system.disturbance]
lower = [-0.01, 0, -0.02]
upper = [0.01, 0, 0.02]
[sampling]
tau = 0.5
[state_space]
lower = [-1, -1, -1]
upper = [1, 1, 1]
eta = [0.2, 0.5, 0.25]
[input_space]
lower = [-1, -1, -1]
upper = [1, 1, 1]
eta = [0.5, 1, 1]
[growth_bound]
kind = "auto"
[sets.s]
boxes = [[[-0.8, 0.8], "any", [-0.9, 0.9]]]
[specification]
formula = "G s"
"""


def _quadrotor(coarse=True, extra=""):
    txt = (SPECS / "quadrotor4d.toml").read_text()
    if coarse:
        txt = txt.replace(*COARSE)
    return dq.problem_from_toml(txt + extra)


def _stored_and_factored(p):
    g = p.state_grid()
    inputs = input_lattice(p)
    kern = problem_kernels(p, {})
    boxes, inner, outer = uniform_abstraction(p, g, inputs, kern)
    blocks, why = decoupled_blocks(p.system)
    assert blocks is not None, why
    fb = build_factored(p.system, kern, g, inputs, p.tau, p.substeps, "auto", blocks,
                        excluded=boxes.excluded, auto_table=auto_table_of(p, g, inputs))
    return boxes, fb, inner, outer, kern


def test_blocks_from_the_jacobian():
    blocks, why = decoupled_blocks(_quadrotor().system)
    assert blocks == (((0, 1), (0,)), ((2, 3), (1,))) and why == ""
    blocks, _ = decoupled_blocks(dq.problem_from_toml(ODD).system)
    assert blocks == (((0,), (0, 2)), ((1,), ()), ((2,), (1,)))
    vehicle = dq.load_spec(SPECS / "vehicle_sequence.toml")
    blocks, why = decoupled_blocks(vehicle.system)
    assert blocks is None and "x1, x2, x3" in why


@pytest.mark.parametrize("which", ["quadrotor", "mixed", "odd"])
def test_factored_rows_are_the_stored_boxes(which):
    p = {"quadrotor": _quadrotor, "mixed": lambda: dq.problem_from_toml(
        MIXED.format(formula="G safe")), "odd": lambda: dq.problem_from_toml(ODD)}[which]()
    boxes, fb, *_ = _stored_and_factored(p)
    lo, hi = fb.rows(0, fb.n_cells)
    assert np.array_equal(lo, boxes.lo) and np.array_equal(hi, boxes.hi)
    assert fb.n_transitions == boxes.n_transitions
    assert fb.enabled_count() == boxes.enabled_count()
    assert np.array_equal(fb.enabled(), boxes.enabled())
    assert fb.nonfinite_pairs == boxes.nonfinite_pairs
    if which == "mixed":
        assert boxes.excluded.any() and len(fb.blocks) == 2
        assert (lo[:, 1] > hi[:, 1] - fb.grid.npts[1]).all()  # boxes wrap the heading
    pairs = np.random.default_rng(1).integers(0, fb.n_cells * fb.n_inputs, 500)
    a, b = fb.rows_of(pairs)
    assert np.array_equal(a, boxes.lo[pairs]) and np.array_equal(b, boxes.hi[pairs])
    for p_ in pairs[:20]:
        i, j = divmod(int(p_), fb.n_inputs)
        assert np.array_equal(fb.successors(i, j), boxes.successors(i, j))


@pytest.mark.parametrize("formula", [
    pytest.param("G safe", marks=pytest.mark.e2e),  # 20 s: the whole automaton route
    "(left -> G (safe & left)) & (!left -> G safe)",
    "G safe & (X X !left)",
    "safe & X G (left | safe)",
])
def test_sweeps_give_the_parity_route_winning_region(formula):
    p = dq.problem_from_toml(MIXED.format(formula=formula))
    dpa = p.task.automaton if p.task.kind == "automaton" else None
    if dpa is None:  # a fixed shape: give the same formula to the automaton route
        from dqverify.games.automata import translate
        dpa = translate(p.formula, tuple(sorted(p.sets)))
    assert is_safety_automaton(dpa)
    boxes, fb, inner, outer, _ = _stored_and_factored(p)
    ctrl = automaton_controller(dpa, boxes, inner, outer)
    for model in (boxes, fb):
        res, cls, must, may = solve_safety_product(model, dpa, inner, outer)
        assert np.array_equal(res.win_pre[dpa.initial], ctrl.start_winning)
        assert (~ctrl.winning | res.win_post).all()  # the parity route's nodes are reachable
        won = res.win_post & (res.choice >= 0)
        q, c = np.nonzero(won)
        for k in np.random.default_rng(0).choice(len(q), min(200, len(q)), replace=False):
            succ = boxes.successors(int(c[k]), int(res.choice[q[k], c[k]]))
            assert len(succ)  # an enabled input whose successors stay won
            for s in succ:
                cl = cls[s]
                lets = [x for x in range(dpa.n_letters)
                        if (x & must[cl]) == must[cl] and (x & ~may[cl]) == 0]
                assert all(res.win_post[dpa.delta[q[k], x], s] or dpa.verdicts()[
                    dpa.delta[q[k], x]] == 1 for x in lets)


def test_the_safety_sweeps_refuse_other_automata():
    """Other automata go to Zielonka's sweeps (tests/test_parity_sweeps.py)."""
    p = dq.problem_from_toml(MIXED.format(formula="F (left & F (safe & !left))"))
    assert factored_route(p, p.state_grid())[0] is not None
    dpa = p.task.automaton
    assert not is_safety_automaton(dpa)
    with pytest.raises(ValueError, match="safety automaton"):
        solve_safety_product(None, dpa, {}, {})


def test_a_wrong_table_is_caught_by_the_recomputed_boxes():
    """Boxes shrunk to one cell make the game easy; the closed loop built from the boxes the
    whole system gives the chosen pairs finds the controller's way out."""
    p = _quadrotor()
    boxes, fb, inner, outer, kern = _stored_and_factored(p)
    for blk in fb.blocks:  # the fault: every block box is its lower corner
        on = blk.lo[:, blk.dims[0]] >= 0
        blk.hi[on] = blk.lo[on]
    dpa = p.task.automaton
    ctrl = automaton_controller(dpa, fb, inner, outer)
    good = automaton_controller(dpa, boxes, inner, outer)
    assert ctrl.start_winning.sum() > good.start_winning.sum()  # the fault matters
    g, inputs = p.state_grid(), input_lattice(p)
    model = chosen_boxes(kern, g, inputs, ctrl.choice, p.tau, p.substeps,
                         auto_table_of(p, g, inputs), excluded=boxes.excluded)
    Q = ctrl.choice.shape[0]
    view = dataclasses.replace(ctrl, choice=np.where(ctrl.choice >= 0, np.arange(
        Q, dtype=np.int32)[:, None], -1).astype(np.int32))
    cells = np.flatnonzero(ctrl.start_winning & ~good.start_winning)[:50]
    assert not check_parity(closed_loop(view, model, cells), dpa).holds
    # the faithful tables pass the same check
    _, fb2, *_ = _stored_and_factored(p)
    ok = automaton_controller(dpa, fb2, inner, outer)
    model = chosen_boxes(kern, g, inputs, ok.choice, p.tau, p.substeps,
                         auto_table_of(p, g, inputs), excluded=boxes.excluded)
    view = dataclasses.replace(ok, choice=np.where(ok.choice >= 0, np.arange(
        Q, dtype=np.int32)[:, None], -1).astype(np.int32))
    assert check_parity(closed_loop(view, model, np.flatnonzero(ok.start_winning)[:50]),
                        dpa).holds


def test_representation_choice():
    p = _quadrotor()
    g = p.state_grid()
    assert representation_of(p, g)[0] == "factored"  # wherever it applies
    stored = _quadrotor(extra='\n[execution]\nrepresentation = "boxes"\n')
    assert representation_of(stored, g)[0] == "boxes"
    other = dq.problem_from_toml(MIXED.format(formula="F (left & F (safe & !left))"))
    # between_samples = "proven" (the default) disables pairs of stored boxes: they win
    # where they fit, and block tables take over beyond the memory limit
    assert other.between_samples == "proven"
    assert representation_of(other, other.state_grid())[0] == "boxes"
    sampled = dq.problem_from_toml(MIXED.format(formula="F (left & F (safe & !left))").replace(
        "[specification]\n", '[specification]\nbetween_samples = "sampled"\n'))
    assert representation_of(sampled, sampled.state_grid())[0] == "factored"
    fixed = dq.problem_from_toml(MIXED.format(formula="G safe & F left"))  # a fixed shape
    assert representation_of(fixed, fixed.state_grid())[0] == "boxes"
    full = _quadrotor(coarse=False)
    need, rep, blocks = run_estimate(full, full.state_grid())
    assert rep == "factored" and len(blocks) == 2 and need < 1.5 * 2 ** 30


def test_bad_representation_values(tmp_path, capsys):
    base = (SPECS / "quadrotor4d.toml").read_text().replace(*COARSE)
    for extra, words in [('representation = "tables"', "expected one of auto, boxes, factored"),
                         ("representation = 3", "expected one of")]:
        f = tmp_path / "s.toml"
        f.write_text(base + "\n[execution]\n" + extra + "\n")
        assert main(["check", str(f)]) == 2
        err = capsys.readouterr().err
        assert "execution.representation" in err and words in err
    vehicle = (SPECS / "vehicle_sequence.toml").read_text()
    f = tmp_path / "v.toml"
    f.write_text(vehicle + '\n[execution]\nrepresentation = "factored"\n')
    assert main(["verify", str(f), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "execution.representation" in err and "no factored abstraction" in err


def _run(tmp_path, name, extra=""):
    f = tmp_path / f"{name}.toml"
    f.write_text((SPECS / "quadrotor4d.toml").read_text().replace(*MEDIUM) + extra)
    assert main(["verify", str(f), "--out", str(tmp_path / name), "-q"]) == 0
    return json.loads((tmp_path / name / "report.json").read_text())


def test_factored_run_end_to_end(tmp_path):
    rep = _run(tmp_path, "f")
    assert rep["execution"] == {"mode": "factored", "blocks": 2}
    assert rep["controller_check"]["holds"] and rep["model_check"]["holds"]
    assert rep["growth_check"]["escapes"] == 0 and rep["growth_check"]["pairs"] > 0
    assert rep["automaton"]["product"]["sweeps"] >= 1
    assert rep["simulation"]["ok"] and rep["simulation"]["abstraction_consistent"]


@pytest.mark.e2e
def test_factored_and_stored_runs_agree(tmp_path):
    """The same verdict, domain and abstraction sizes as the parity route on stored boxes."""
    rep = _run(tmp_path, "f")
    ref = _run(tmp_path, "b", '\n[execution]\nrepresentation = "boxes"\n')
    assert ref["execution"]["mode"] == "in-process"
    for key in ("domain_size", "verdict", "transitions", "enabled_pairs", "states"):
        assert rep[key] == ref[key], key


def _dcdc_safety(tmp_path, name, extra=""):
    """SCOTS's DC-DC converter (a coupled system: stored boxes) under a safety formula that is
    no fixed shape: its automaton is a safety automaton, solved by sweeps."""
    txt = (SPECS / "dcdc_safety.toml").read_text()
    spec = txt.replace('formula = "G safe"', 'formula = "G safe & (low -> X G !low)"').replace(
        "[specification]", "[sets.low]\nboxes = [[[1.15, 1.2], [5.45, 5.85]]]\n\n"
        "[specification]") + extra
    f = tmp_path / f"{name}.toml"
    f.write_text(spec)
    return f


@pytest.mark.e2e  # about 23 s: the quick suite's budget
def test_safety_automaton_in_tiles_is_the_in_memory_run(tmp_path):
    mem = _dcdc_safety(tmp_path, "mem")
    til = _dcdc_safety(tmp_path, "til", "\n[execution]\ntile_cells = 100000\n")
    p = dq.load_spec(mem)
    assert p.task.kind == "automaton" and is_safety_automaton(p.task.automaton)
    assert representation_of(p, p.state_grid())[0] == "boxes"  # the DC-DC is coupled
    for f in (mem, til):
        assert main(["verify", str(f), "--out", str(tmp_path / f.stem), "-q"]) == 0
    a = json.loads((tmp_path / "mem" / "report.json").read_text())
    b = json.loads((tmp_path / "til" / "report.json").read_text())
    assert a["execution"]["mode"] == "in-process" and b["execution"]["mode"] == "tiled"
    assert b["execution"]["tiles"] > 1
    assert a["automaton"]["product"]["sweeps"] == b["automaton"]["product"]["sweeps"]
    assert a["domain_size"] == b["domain_size"] and a["verdict"] == b["verdict"]
    assert ((tmp_path / "mem" / "controller.npz").read_bytes()
            == (tmp_path / "til" / "controller.npz").read_bytes())


def test_exports_of_a_factored_run(tmp_path):
    """The closed loop of a factored run exports (its boxes recomputed from the whole
    system); the abstraction graph of a large one is refused with a message, not a crash."""
    from dqverify.errors import DQVerifyError
    from dqverify.io.export import abstraction_graph_of, closed_loop_graph
    txt = (SPECS / "quadrotor4d.toml").read_text().replace(*MEDIUM)
    sol = dq.solve(dq.problem_from_toml(txt), simulate=False)
    assert sol.execution.mode == "factored" and sol.realizable
    G = closed_loop_graph(sol)
    assert G.number_of_nodes() > 0 and G.number_of_edges() > 0
    with pytest.raises(DQVerifyError, match="transitions"):
        abstraction_graph_of(sol)


@pytest.mark.parametrize("which,formula", [("mixed", "F left"), ("mixed", "safe U left"),
                                           ("quadrotor", "F p2"), ("quadrotor", "p1 U p2")])
def test_reach_on_the_fly_is_the_worklist_reach(which, formula):
    """Reach and until on block tables: the stored boxes' winning region and values, and a
    ranking the whole system's recomputed boxes confirm."""
    from dqverify.games.synthesize import synthesize
    if which == "mixed":
        p = dq.problem_from_toml(MIXED.format(formula=formula))
    else:
        txt = (SPECS / "quadrotor4d.toml").read_text().replace(*COARSE)
        txt = txt.replace(txt.split("formula = ")[1].split("\n")[0], f'"{formula}"')
        p = dq.problem_from_toml(txt)
    assert p.task.kind in ("reach", "until")
    boxes, fb, inner, outer, _ = _stored_and_factored(p)
    ref = synthesize(p.task, boxes, inner, outer)
    got = synthesize(p.task, fb, inner, outer)
    assert np.array_equal(got.winning, ref.winning) and got.domain_size > 0
    assert np.array_equal(got.value, ref.value)
    for c in np.flatnonzero(got.winning[0] & (got.value[0] > 0))[:300]:
        succ = boxes.successors(int(c), int(got.choice[0, c]))
        assert len(succ) and (got.value[0, succ] >= 0).all()
        assert (got.value[0, succ] < got.value[0, c]).all()


def test_factored_reach_run(tmp_path):
    f = tmp_path / "r.toml"
    txt = (SPECS / "quadrotor4d.toml").read_text().replace(*MEDIUM)
    f.write_text(txt.replace(txt.split("formula = ")[1].split("\n")[0], '"F p2"').replace(
        "initial = [2.5, 0.0, 2.5, 0.0]", "initial = [4.25, -1.2, 2.5, 0.0]"))
    code = main(["verify", str(f), "--out", str(tmp_path / "o"), "-q",
                 "--max-memory", "500MB"])  # the stored boxes (963 MB) do not fit
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["execution"]["mode"] == "factored" and rep["task"] == "reach"
    assert code == 0 and rep["controller_check"]["holds"] and rep["model_check"]["holds"]
    assert rep["simulation"]["ok"] and rep["simulation"]["reached_goal"]


def test_auto_keeps_stored_boxes_for_a_reach_that_fits():
    txt = (SPECS / "quadrotor4d.toml").read_text().replace(*COARSE)
    txt = txt.replace(txt.split("formula = ")[1].split("\n")[0], '"F p2"')
    p = dq.problem_from_toml(txt)
    g = p.state_grid()
    assert representation_of(p, g)[0] == "boxes"  # fits: the worklist and its permissive table
    small = dq.problem_from_toml(txt + '\n[execution]\nmax_memory = "300MB"\n')
    assert representation_of(small, g)[0] == "factored"
    forced = dq.problem_from_toml(txt + '\n[execution]\nrepresentation = "factored"\n')
    assert representation_of(forced, g)[0] == "factored"
