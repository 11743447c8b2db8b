"""Lattices where the user put them (``[state_space]`` / ``[input_space]`` ``origin``).

OmegaThreads' quadrotor example offers the inputs {-0.9, -0.7, ..., 0.9} (bounds ±0.9, step
0.2). SCOTS's anchoring (multiples of η, dqverify's default) keeps {-0.8, ..., 0.8}: nine of
the user's ten values, without the largest thrust. The default now says so; ``origin =
"lower"`` writes the user's lattice as it is.
"""

import json
import logging

import numpy as np
import pytest

import dqverify as dq
from dqverify.abstractions.grid import UniformGrid
from dqverify.cli import main

from conftest import SPECS

BASE = """
name = "lattice"
[system]
time = "discrete"
states = ["x"]
inputs = ["u"]
[system.dynamics]
x = "x + 2*u"
[state_space]
lower = [0.0]
upper = [10.0]
eta = [1.0]
{state_extra}
[input_space]
lower = [-0.9]
upper = [0.9]
eta = [0.2]
{input_extra}
[sets.goal]
boxes = [[[8.0, 10.0]]]
[specification]
formula = "F goal"
initial = [1.0]
"""


def _problem(state_extra="", input_extra=""):
    return dq.problem_from_toml(BASE.format(state_extra=state_extra, input_extra=input_extra))


def test_quadrotor_inputs_as_written_and_the_default_warns(caplog):
    with caplog.at_level(logging.WARNING, logger="dqverify.io.spec"):
        p = _problem()
    default = p.input_grid().centres()[:, 0]
    assert np.allclose(default, np.arange(-0.8, 0.81, 0.2))  # SCOTS: multiples of 0.2
    assert len(p.warnings) == 1 and "[input_space] coordinate 0" in p.warnings[0]
    assert "9 (-0.8, ..., 0.8)" in p.warnings[0] and "10 (-0.9, ..., 0.9)" in p.warnings[0]
    assert any("origin" in r.getMessage() for r in caplog.records)
    q = _problem(input_extra='origin = "lower"')
    assert q.warnings == ()
    got = q.input_grid().centres()[:, 0]
    assert len(got) == 10 and np.allclose(got, [-0.9 + 0.2 * k for k in range(10)])
    assert got.max() == pytest.approx(0.9, abs=1e-12)  # the largest thrust is kept
    z = _problem(input_extra='origin = "zero"')  # SCOTS's anchoring, chosen: silent
    assert z.warnings == () and np.allclose(z.input_grid().centres()[:, 0], default)


def test_explicit_origin_and_cells(tmp_path):
    p = _problem(state_extra='origin = "cells"', input_extra="origin = [0.1]")
    g = p.state_grid()
    assert np.allclose(g.centres()[:, 0], np.arange(0.5, 10.0, 1.0))  # cells tile [0, 10]
    lo, hi = g.hull()
    assert lo[0] == 0.0 and hi[0] == 10.0
    assert np.allclose(p.input_grid().centres()[:, 0], [-0.9, -0.7, -0.5, -0.3, -0.1, 0.1, 0.3,
                                                         0.5, 0.7, 0.9])
    spec = tmp_path / "s.toml"
    spec.write_text(BASE.format(state_extra='origin = "cells"', input_extra='origin = "lower"'))
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q"]) == 0
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["grid"]["cells_cover"] == [[0.0], [10.0]] and rep["inputs"] == 10
    assert rep["warnings"] == []


def test_bad_origins_name_the_key():
    for extra, key in [('origin = "middle"', "[state_space.origin]"),
                       ("origin = [0.1, 0.2]", "[state_space.origin]"),
                       ('origin = "cells"\nlower_ = 1', "[state_space.lower_]")]:
        with pytest.raises(dq.InvalidSpec) as e:
            _problem(state_extra=extra)
        assert key in str(e.value)
    text = BASE.format(state_extra='origin = "cells"', input_extra="").replace(
        "upper = [10.0]", "upper = [10.5]")
    with pytest.raises(dq.InvalidSpec, match=r"must be a positive integer, got 10\.5"):
        dq.problem_from_toml(text)


def test_check_reports_cells_outside_the_state_space(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(BASE.format(state_extra="", input_extra='origin = "lower"'))
    assert main(["check", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "the cells of x cover [-0.5, 10.5], beyond the state space [0, 10]" in out
    spec.write_text(BASE.format(state_extra='origin = "cells"', input_extra='origin = "lower"'))
    assert main(["check", str(spec)]) == 0
    assert "beyond the state space" not in capsys.readouterr().out


def test_scots_replicas_keep_their_grid_silently():
    """The SCOTS replica specs say origin = "zero": SCOTS's grid exactly, and no warning."""
    for name in ("vehicle_reach_avoid", "dcdc_safety", "aircraft_landing"):
        p = dq.load_spec(SPECS / f"{name}.toml")
        assert p.warnings == () and p.state_origin is None
        g = p.state_grid()
        s = UniformGrid.scots(p.state_lower, p.state_upper, p.state_eta, p.periodic)
        assert np.array_equal(g.npts, s.npts) and np.array_equal(g.first, s.first)


def test_a_shift_by_exactly_one_cell_gives_three_successors():
    """Cells are closed: the successor box of a cell shifted by exactly one cell width touches
    both neighbours of its target (with the measurement margin z = η/10¹⁰ it overlaps them), so
    it has three successors. An η that does not divide the shift avoids it (docs/spec-format.md,
    "Lattices")."""
    def successors(eta, u):
        text = BASE.format(state_extra='origin = "cells"', input_extra="").replace(
            'x = "x + 2*u"', 'x = "x + u"').replace(
            "eta = [1.0]", f"eta = [{eta}]").replace(
            "[input_space]\nlower = [-0.9]\nupper = [0.9]\neta = [0.2]",
            f"[input_space]\nlower = [{u}]\nupper = [{u}]\neta = [1.0]\norigin = \"lower\"")
        p = dq.problem_from_toml(text)
        sol = dq.solve(p, simulate=False)
        c = int(sol.grid.locate(np.array([[2.0 + eta / 2]]))[0])
        lo, hi = sol.boxes.lo[c, 0], sol.boxes.hi[c, 0]
        return int(hi - lo + 1)
    assert successors(1.0, 1.0) == 3      # u = η: the whole cell and both neighbours
    assert successors(1.25, 1.0) == 2     # η does not divide the shift: two cells
    assert successors(1.0, 0.5) == 2


def test_an_initial_state_outside_every_cell_is_refused(tmp_path, capsys):
    """Found by review: with origin = [0.9] and eta 1 the cells cover [0.4, 10.4]; an initial
    state at 0.2 was in no cell and the verdict read "unrealizable". It is now refused by
    name, and `check` notes the uncovered part of the state space."""
    text = BASE.format(state_extra="origin = [0.9]", input_extra='origin = "lower"').replace(
        "initial = [1.0]", "initial = [0.2]")
    with pytest.raises(dq.InvalidSpec, match=r"\[specification\.initial\[0\]\] 0\.2 lies in no "
                                             r"cell of the grid: its cells cover \[0\.4, 10\.4\]"):
        dq.problem_from_toml(text)
    spec = tmp_path / "s.toml"
    spec.write_text(text.replace("initial = [0.2]", "initial = [1.0]"))
    assert main(["check", str(spec)]) == 0
    assert "not all of the state space [0, 10]" in capsys.readouterr().out
    with pytest.raises(dq.InvalidSpec, match=r"\[state_space\.origin\[0\]\] coordinate 0 is "
                                             "periodic"):
        dq.problem_from_toml(BASE.format(state_extra="origin = [0.5]\nperiodic = [true]",
                                         input_extra=""))
