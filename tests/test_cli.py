"""Spec files, the verify command, exit codes and the reference figures."""
import csv
import json
import textwrap

import numpy as np
import pytest

from dqverify.cli import main
from dqverify.games.controller import Controller
from pathlib import Path

SPECS = Path(__file__).resolve().parent.parent / "specs"

SMALL = textwrap.dedent("""
    name = "integrator"
    [system]
    states = ["p", "q"]
    inputs = ["v"]
    [system.dynamics]
    p = "v"
    q = "-q + 0.5*v"
    [sampling]
    tau = 0.5
    substeps = 4
    [state_space]
    lower = [0, -1]
    upper = [4, 1]
    eta = [0.1, 0.1]
    [input_space]
    lower = [-1]
    upper = [1]
    eta = [0.5]
    [growth_bound]
    kind = "auto"
    [sets.goal]
    boxes = [[[3.5, 4.0], "any"]]
    [sets.wall]
    boxes = [[[1.9, 2.1], [0.5, 1.0]]]
    [specification]
    formula = "G !wall & F goal"
    initial = [0.3, 0.0]
    """)


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_small_spec_end_to_end(tmp_path, capsys):
    spec = write(tmp_path, SMALL)
    out = tmp_path / "out"
    rc = main(["verify", str(spec), "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr()
    rep = json.loads((out / "report.json").read_text())
    for key in ("semantics", "states", "inputs", "transitions", "domain_size", "realizable",
                "timings", "peak_memory_mb"):
        assert key in rep
    assert rep["realizable"] is True and rep["semantics"] == "refinement"
    assert rep["simulation"]["ok"] and rep["simulation"]["reached_goal"]
    assert rep["simulation"]["abstraction_consistent"]
    assert rep["controller_check"]["holds"] and rep["controller_check"]["checked"] > 0
    for k in ("abstraction_s", "synthesis_s", "total_s"):
        assert rep["timings"][k] >= 0
    rows = list(csv.reader((out / "trajectory.csv").open()))
    assert rows[0] == ["t", "p", "q", "v", "memory"]  # G p & F q: memory "goal visited"
    assert len(rows) == rep["simulation"]["steps"] + 2
    assert any(float(r[1]) >= 3.5 for r in rows[1:])  # the goal was visited
    ctrl = Controller.load(out / "controller.npz")
    assert ctrl.domain_size == rep["domain_size"]
    c0 = ctrl.cell([0.3, 0.0])
    assert ctrl.initial_memory(c0) == 0 and ctrl.permissive[c0].any()


def test_unrealizable_exit_1(tmp_path):
    text = SMALL.replace('boxes = [[[1.9, 2.1], [0.5, 1.0]]]', 'boxes = [[[1.9, 2.1], "any"]]')
    rc = main(["verify", str(write(tmp_path, text)), "--out", str(tmp_path / "o"), "-q"])
    assert rc == 1
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["realizable"] is False


@pytest.mark.parametrize("mutation,key", [
    (('tau = 0.5', 'tau = -1'), "sampling.tau"),
    (('tau = 0.5', 'tua = 0.5'), "sampling.tua"),
    (('p = "v"', 'p = "v +"'), "system.dynamics.p"),
    (('p = "v"', 'p = "__import__(1)"'), "system.dynamics.p"),
    (('formula = "G !wall & F goal"', 'formula = "G !wal & F goal"'), "specification.formula"),
    (('formula = "G !wall & F goal"', 'formula = "X goal U"'), "specification.formula"),
    (('eta = [0.1, 0.1]', 'eta = [0.1]'), "state_space.eta"),
    (('kind = "auto"', 'kind = "magic"'), "growth_bound.kind"),
    (('boxes = [[[3.5, 4.0], "any"]]', 'boxes = [[[4.0, 3.5], "any"]]'), "sets.goal.boxes[0][0]"),
    (('initial = [0.3, 0.0]', 'initial = [0.3]'), "specification.initial"),
    (('states = ["p", "q"]', 'states = ["p", "F"]'), "system.states"),
    (('lower = [0, -1]\nupper = [4, 1]\neta = [0.1, 0.1]',
      'lower = [0.1, -1]\nupper = [0.15, 1]\neta = [1.0, 0.1]'), "state_space"),
    (('[specification]', '[abstraction]\nexclude = [[1]]\n[specification]'),
     "abstraction.exclude"),
    (('[specification]', '[abstraction]\nsemantics = "bisimulation"\n[specification]'),
     "abstraction.semantics"),
    (('substeps = 4', 'substeps = 2.5'), "sampling.substeps"),
    (('[sets.goal]', '[sets.goal2]\nboxes = [[1, 2]]\n[sets.goal]'), "sets.goal2.boxes[0][0]"),
])
def test_bad_spec_exit_2_names_key(tmp_path, capsys, mutation, key):
    old, new = mutation
    assert old in SMALL
    spec = write(tmp_path, SMALL.replace(old, new))
    rc = main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q"])
    err = capsys.readouterr().err
    assert rc == 2
    assert str(spec) in err and f"[{key}]" in err
    assert "Traceback" not in err


def test_not_toml_and_missing_file(tmp_path, capsys):
    rc = main(["verify", str(write(tmp_path, "name = = 3")), "-q"])
    assert rc == 2 and "not valid TOML" in capsys.readouterr().err
    rc = main(["verify", str(tmp_path / "nope.toml"), "-q"])
    assert rc == 2 and "cannot read" in capsys.readouterr().err


def test_usage_error_exit_2(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["frobnicate"])
    assert ei.value.code == 2


def test_vehicle_reference_figures(vehicle_solution):
    """SCOTS v0.2 examples/vehicle, replicated: grid, transition count, domain."""
    s = vehicle_solution
    assert s.grid.size == 91035 and len(s.inputs) == 49
    assert s.boxes.n_transitions == 35772302
    assert s.controller.domain_size == 48158
    assert int((s.controller.domain & s.controller.goal[0]).sum()) == 140
    assert s.realizable


def test_dcdc_reference_figures(dcdc_solution):
    """SCOTS v0.2 examples/dcdc, replicated: grid, transition count, domain."""
    s = dcdc_solution
    assert s.grid.size == 639200 and len(s.inputs) == 2
    assert s.boxes.n_transitions == 3782927
    assert s.controller.domain_size == 593089
    assert s.realizable


def test_vehicle_invariance_shortcut_is_exact(vehicle_problem, vehicle_solution):
    from dqverify.abstractions.uniform import GrowthSpec, build_uniform
    p, s = vehicle_problem, vehicle_solution
    full = build_uniform(p.system, s.kernels, s.grid, s.inputs, p.tau, p.substeps,
                         GrowthSpec(p.growth_kind, p.growth_depends_on_state),
                         excluded=s.boxes.excluded, use_invariance=False)
    assert full.n_transitions == s.boxes.n_transitions
    assert np.array_equal(full.lo, s.boxes.lo) and np.array_equal(full.hi, s.boxes.hi)


def test_vehicle_closed_loop(vehicle_solution):
    from dqverify.checks.simulate import simulate
    traj = simulate(vehicle_solution)
    assert traj.ok and traj.reached and traj.abstraction_consistent
    p = vehicle_solution.problem
    assert not p.sets["obstacle"].contains(traj.states).any()
    assert p.sets["target"].contains(traj.states[-1:])[0]


@pytest.mark.parametrize("safe,rc_expected", [("[[[1.15, 1.55], [5.45, 5.85]]]", 0),
                                              ("[[[1.15, 1.1501], [5.45, 5.4501]]]", 1)])
def test_spec_without_initial_state_is_judged_by_its_domain(tmp_path, capsys, safe, rc_expected):
    """No initial state: exit 0 when the winning domain is non-empty (and certified), 1 when it
    is empty; never 3, which is reserved for a check that disagrees."""
    text = (SPECS / "dcdc_safety.toml").read_text()
    assert "initial = [1.2, 5.6]\n" in text
    text = text.replace("initial = [1.2, 5.6]\n", "").replace(
        "boxes = [[[1.15, 1.55], [5.45, 5.85]]]", f"boxes = {safe}")
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    rc = main(["verify", str(spec), "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == rc_expected
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["realizable"] is None and rep["verdict"] == ("holds" if rc == 0 else "unrealizable")
    assert (rep["domain_size"] > 0) == (rc == 0)
    assert "no initial state given: the verdict is the winning domain's" in out
