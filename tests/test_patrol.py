"""The paper's patrol problem on the uniform grid, and periodic dimensions."""
import json
import textwrap

import networkx as nx
import numpy as np
import pytest

from dqverify.cli import main
from dqverify.testing import verify_spec
from dqverify.abstractions.grid import UniformGrid
from dqverify.errors import InvalidSpec
from pathlib import Path

SPECS = Path(__file__).resolve().parent.parent / "specs"


@pytest.fixture(scope="module")
def patrol(tmp_path_factory):
    out = tmp_path_factory.mktemp("patrol")
    rc, rep = verify_spec(SPECS / "vehicle_patrol_uniform.toml", out)
    return rc, out, rep


@pytest.mark.e2e
def test_patrol_uniform_verified(patrol):
    rc, out, rep = patrol
    assert rc == 0
    assert rep["states"] == 91035 and rep["task"] == "recurrence"
    assert rep["realizable"] and rep["controller_check"]["holds"]
    mc = rep["model_check"]
    assert mc["holds"] and mc["states"] > 0 and mc["edges"] > 0
    sim = rep["simulation"]
    assert sim["ok"] and sim["abstraction_consistent"] and not sim["violations"]
    assert rep["visits"]["r1"] >= 3 and rep["visits"]["r2"] >= 3
    order = sim["visit_order"]
    assert all(a != b for a, b in zip(order, order[1:]))  # alternating


@pytest.mark.e2e
def test_patrol_trajectory_avoids_obstacles(patrol):
    from dqverify.io.spec import load_spec
    rc, out, rep = patrol
    rows = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1, usecols=(0, 1, 2, 3))
    p = load_spec(SPECS / "vehicle_patrol_uniform.toml")
    assert not p.sets["obstacle"].contains(rows[:, 1:4]).any()
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", "x1", "x2", "x3", "u1", "u2", "memory"]
    assert np.all(np.abs(rows[:, 3]) <= np.pi + 1e-9)  # the heading is wrapped


def test_periodic_grid_must_tile_the_period():
    g = UniformGrid.scots([-np.pi], [np.pi], [2 * np.pi / 35], [True])
    assert g.npts[0] == 35 and g.periodic == (True,)
    assert g.locate([[np.pi + 0.01]])[0] == g.locate([[-np.pi + 0.01]])[0]
    with pytest.raises(InvalidSpec, match="periodic dimension 0"):
        UniformGrid.scots([-np.pi], [np.pi], [0.2], [True])
    g32 = UniformGrid.scots([-np.pi], [np.pi], [2 * np.pi / 32], [True])
    assert g32.npts[0] == 32 and np.isclose(g32.first[0], -np.pi + np.pi / 32)


SMALL = textwrap.dedent("""
    [system]
    states = ["th", "w"]
    inputs = ["u"]
    [system.dynamics]
    th = "3*w"
    w = "-w + u"
    [sampling]
    tau = 0.4
    substeps = 4
    [state_space]
    lower = [-3.141592653589793, -1]
    upper = [3.141592653589793, 1]
    eta = [0.19634954084936207, 0.1]
    periodic = [true, false]
    [input_space]
    lower = [-1]
    upper = [1]
    eta = [0.5]
    [sets.a]
    boxes = [[[0.3, 1.5], "any"]]
    [sets.b]
    boxes = [[[-1.5, -0.3], "any"]]
    [specification]
    formula = "G F a & G F b"
    initial = [0.0, 0.0]
    [simulation]
    max_steps = 600
    """)


def test_periodic_patrol_small(tmp_path):
    spec = tmp_path / "circ.toml"
    spec.write_text(SMALL)
    out = tmp_path / "o"
    assert main(["verify", str(spec), "--out", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["visits"]["a"] >= 3 and rep["visits"]["b"] >= 3
    assert main(["export", str(spec), "--graph", str(tmp_path / "cl.graphml"),
                 "--abstraction", str(tmp_path / "ab.dot"), "-q"]) == 0
    G = nx.read_graphml(tmp_path / "cl.graphml")
    assert G.number_of_nodes() == rep["model_check"]["states"]
    assert G.number_of_edges() == rep["model_check"]["edges"]
    dot = (tmp_path / "ab.dot").read_text()
    assert dot.startswith("digraph abstraction {") and "->" in dot


def test_declared_periodic_but_not(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text(SMALL.replace('th = "3*w"', 'th = "3*w + 0.01*th"'))
    assert main(["verify", str(spec), "-q"]) == 2
    assert "[state_space.periodic]" in capsys.readouterr().err


def test_persistence_and_violation_report(tmp_path, capsys):
    spec = tmp_path / "p.toml"
    # "sampled": the persistence fixed point (under "proven" F G a goes through its
    # automaton, which keeps a only where the flow pipes stay in a: a thinner domain)
    spec.write_text(SMALL.replace('formula = "G F a & G F b"', 'formula = "F G a"').replace(
        "[specification]\n", '[specification]\nbetween_samples = "sampled"\n'))
    out = tmp_path / "o"
    assert main(["verify", str(spec), "--out", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["task"] == "persistence" and rep["model_check"]["holds"]
    final = rep["simulation"]["final_state"]
    assert 0.3 <= final[0] <= 1.5


def test_response_with_recurrence(tmp_path):
    spec = tmp_path / "r.toml"
    spec.write_text(SMALL.replace('formula = "G F a & G F b"', 'formula = "G (b -> F a) & G F b"')
                    .replace("[specification]\n", '[specification]\nbetween_samples = "sampled"\n'))
    out = tmp_path / "o"
    assert main(["verify", str(spec), "--out", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["model_check"]["holds"] and rep["controller_check"]["holds"]
    assert len(rep["memory"]) == 4  # 2 modes (b, response) x 2 monitor states
    r = rep["simulation"]["responses"]["b -> F a"]
    assert r["requests_served"] >= 3


def test_export_usage_error(tmp_path, capsys):
    spec = tmp_path / "circ.toml"
    spec.write_text(SMALL)
    assert main(["export", str(spec), "-q"]) == 2
    assert main(["export", str(spec), "--graph", str(tmp_path / "x.png"), "-q"]) == 2
    assert "unknown graph format" in capsys.readouterr().err
