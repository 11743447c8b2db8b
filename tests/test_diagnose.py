"""Every "no" says why (dqverify.checks.diagnose): the newcomer's double integrator of issue
#27, whose formula the newcomer had to split by hand to find the empty part."""

import json
from pathlib import Path

import dqverify as dq
from dqverify.cli import main

SPEC = Path(__file__).parent / "data" / "double_integrator_newcomer.toml"


def test_unrealizable_says_which_conjunct_and_why(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["verify", str(SPEC), "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "why: the conjunct G !obstacle alone has an empty winning domain" in text
    assert "why: the conjunct F target alone already excludes the initial cell (its domain: " \
           "163 cells)" in text
    assert "keeps the initial cell among its own successors" in text
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"] == "unrealizable"
    assert rep["diagnosis"][:3] == [ln[len("    why: "):] for ln in text.splitlines()
                                    if ln.startswith("    why: ")][:3]
    assert any(d.startswith("the inputs move v by at most") for d in rep["diagnosis"])


def test_faster_inputs_remove_the_diagnosis():
    """With |a| <= 1 the same problem is realizable and nothing is diagnosed."""
    p = dq.problem_from_toml(SPEC.read_text().replace("lower = [-0.1]\nupper = [0.1]\neta = [0.05]",
                                                      "lower = [-1.0]\nupper = [1.0]\neta = [0.5]"))
    sol = dq.solve(p, simulate=False)
    assert sol.realizable and sol.diagnosis == ()


def test_a_single_grid_point_is_named(tmp_path, capsys):
    text = SPEC.read_text().replace("eta = [0.1, 0.1]", "eta = [20.0, 0.1]")
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    assert main(["check", str(spec)]) == 0
    assert "p has a single grid point (eta 20 on [0, 10])" in capsys.readouterr().out
    sol = dq.solve(dq.problem_from_toml(text), simulate=False)
    assert any("single grid point" in d for d in sol.diagnosis)
