"""``dqverify explain`` and the diagnosis after every exit 1 (dqverify.explain): facts the tool
computes, suggestions ranked by them, and the suggestions tried; the grid warnings of ``check``
before any work; the report's wording on empty domains and goals."""
import json
from pathlib import Path

import pytest

import dqverify as dq
from dqverify.cli import main
from dqverify.explain import explain, input_authority

ROOT = Path(__file__).resolve().parents[1]
#: the issue's double integrator with |a| <= 0.1 (the tutorial's unrealizable example)
DI = (ROOT / "examples" / "double_integrator_slow.toml").read_text()


def _spec(tmp_path, text, name="di.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def test_explain_names_the_empty_safety_conjunct_and_the_input_range(tmp_path, capsys):
    """The issue's double integrator with |a| <= 0.1: the safety conjunct alone is empty, the
    inputs move v by half a cell per period, the first suggestion is the input range, and
    solving again with it wins the initial state."""
    f = _spec(tmp_path, DI)
    assert main(["explain", str(f), "--out", str(tmp_path / "o"), "-q"]) == 1
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    facts = rep["diagnosis"]
    assert any("the conjunct G !obstacle alone has an empty winning domain" in d for d in facts)
    assert any(d.startswith("the inputs move v by at most 0.05") for d in facts)
    assert not any(d.startswith("the inputs move p") for d in facts)
    assert any(" of the 3,822 cells that keep !obstacle have no input whose successors all "
               "stay in it: " in d for d in facts)
    assert "the backward reach from the target wins no cell" in facts
    assert rep["suggestions"][0].startswith("widen the input range")
    assert rep["suggestions_tried"][0].startswith("suggestion 1, the input range x3")
    assert rep["suggestions_tried"][0].endswith("the initial state WON")
    assert "suggestion 1: widen the input range" in out and "tried: suggestion 1" in out


def test_verify_gives_the_suggestions_without_solving_again(tmp_path, capsys):
    f = _spec(tmp_path, DI)
    assert main(["verify", str(f), "--out", str(tmp_path / "o"), "-q"]) == 1
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["suggestions"] and rep["suggestions_tried"] == []
    assert "dqverify explain solves the spec again" in out
    assert "nothing to check (the winning domain is empty)" in out and ": holds" not in out


def test_a_wide_input_range_gives_no_authority_fact(tmp_path):
    """The fault the authority fact must not fire on: with |a| <= 1 the inputs move v by 5
    cells, the spec is realizable, and explain has nothing to say."""
    text = DI.replace("lower = [-0.1]", "lower = [-1]").replace("upper = [0.1]", "upper = [1]")
    text = text.replace("eta = [0.05]", "eta = [0.25]")
    sol = dq.solve(dq.load_spec(_spec(tmp_path, text)), simulate=False)
    a = input_authority(sol)
    assert a.cells[1] == pytest.approx(5.0, rel=0.05)
    e = explain(sol)
    assert sol.realizable and e.facts == () and e.suggestions == ()
    sol = dq.solve(dq.load_spec(_spec(tmp_path, DI, "slow.toml")), simulate=False)
    assert input_authority(sol).cells[1] == pytest.approx(0.5, rel=0.05)


def test_check_warns_before_any_work(tmp_path, capsys, caplog):
    """eta = [20, 0.1] on a 10-wide box: check warns about the single grid point and the
    target narrower than a cell; verify logs the same warnings before the abstraction."""
    f = _spec(tmp_path, DI.replace("eta = [0.1, 0.1]", "eta = [20, 0.1]"))
    assert main(["check", str(f)]) == 0
    out = capsys.readouterr().out
    assert "warning: p has a single grid point (eta 20 on [0, 10])" in out
    assert "warning: the set target is narrower than a cell on p" in out
    with caplog.at_level("INFO", logger="dqverify"):
        assert main(["verify", str(f), "--out", str(tmp_path / "o")]) == 1
    msgs = [r.getMessage() for r in caplog.records]
    first = next(i for i, m in enumerate(msgs) if "p has a single grid point" in m)
    assert first < next(i for i, m in enumerate(msgs) if m.startswith("grid 1x41"))
    g = _spec(tmp_path, DI, "fine.toml")
    assert main(["check", str(g)]) == 0
    assert "warning:" not in capsys.readouterr().out


def test_goal_counts_follow_the_task(tmp_path, capsys):
    """F G target counts the target cells in the domain; a safety task has no goal, and the
    summary says none."""
    wide = DI.replace("lower = [-0.1]", "lower = [-1]").replace("upper = [0.1]", "upper = [1]")
    wide = wide.replace("eta = [0.05]", "eta = [0.25]")
    f = _spec(tmp_path, wide.replace('formula = "G !obstacle & F target"',
                                     'formula = "F G target"').replace(
        "[specification]\n", '[specification]\nbetween_samples = "sampled"\n'), "fg.toml")
    assert main(["verify", str(f), "--out", str(tmp_path / "fg"), "-q"]) == 0
    rep = json.loads((tmp_path / "fg" / "report.json").read_text())
    assert rep["goal_cells_in_domain"] > 0
    g = _spec(tmp_path, wide.replace('formula = "G !obstacle & F target"',
                                     'formula = "G !obstacle"'), "g.toml")
    capsys.readouterr()
    assert main(["verify", str(g), "--out", str(tmp_path / "g"), "-q"]) == 0
    rep = json.loads((tmp_path / "g" / "report.json").read_text())
    assert rep["goal_cells_in_domain"] is None
    assert "goal)" not in capsys.readouterr().out


def test_help_lists_the_exit_codes(capsys):
    with pytest.raises(SystemExit):
        main(["verify", "--help"])
    out = capsys.readouterr().out
    assert "exit codes:" in out and "130" in out and "example:" in out


def test_a_memory_refusal_names_where_the_limit_was_set(tmp_path, capsys):
    """The limit from the spec's [execution] is named as such, the command line's as
    --max-memory (the newcomer read "--max-memory" for a limit the spec had set)."""
    f = _spec(tmp_path, DI + '\n[execution]\nmax_memory = "20MB"\n', "mm.toml")
    assert main(["verify", str(f), "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "limit 20 MB ([execution] max_memory in the spec)" in capsys.readouterr().err
    g = _spec(tmp_path, DI, "plain.toml")
    assert main(["verify", str(g), "--out", str(tmp_path / "o"), "-q", "--max-memory", "20MB"]) == 2
    assert "limit 20 MB (--max-memory)" in capsys.readouterr().err


def test_successor_boxes_as_wide_as_the_axis_are_named(tmp_path):
    """An unstable x' = 2 x + u over a long period (growth e^2.4 = 11 cells): the growth bound
    spans most of the axis,
    and explain says so (the fact that points at a shorter tau)."""
    text = """
name = "unstable"
[system]
states = ["x", "y"]
inputs = ["u"]
[system.dynamics]
x = "2*x + u"
y = "-y"
[sampling]
tau = 1.2
[state_space]
lower = [-1, -1]
upper = [1, 1]
eta = [0.1, 0.1]
[input_space]
lower = [-1]
upper = [1]
eta = [0.5]
[growth_bound]
kind = "auto"
[sets.goal]
boxes = [[[-0.1, 0.1], [-0.1, 0.1]]]
[specification]
formula = "F goal"
initial = [0.5, 0.5]
"""
    sol = dq.solve(dq.load_spec(_spec(tmp_path, text, "unstable.toml")), simulate=False)
    assert not sol.realizable
    e = explain(sol, try_suggestions=False)
    assert any(f.startswith("a successor box spans") and "cells of x" in f for f in e.facts), \
        e.facts
    assert not any("cells of y" in f for f in e.facts)  # y contracts: its boxes are narrow


def test_explain_on_tiles_and_block_tables(tmp_path):
    """The facts that read boxes run on stored boxes (in memory or tiles) and are left out on
    block tables, where the rows are not stored: explain still answers, never crashes."""
    tiled = _spec(tmp_path, DI + "\n[execution]\ntile_cells = 700\n", "tiled.toml")
    sol = dq.solve(dq.load_spec(tiled), simulate=False)
    assert sol.execution.mode == "tiled" and not sol.realizable
    e = explain(sol, try_suggestions=False)
    assert any(" cells that keep !obstacle have no input" in f for f in e.facts)
    text = """
name = "two_slow_integrators"
[system]
states = ["x", "y"]
inputs = ["a", "b"]
[system.dynamics]
x = "a"
y = "b"
[sampling]
tau = 0.5
[state_space]
lower = [0, 0]
upper = [4, 4]
eta = [0.1, 0.1]
[input_space]
lower = [-0.05, -0.05]
upper = [0.05, 0.05]
eta = [0.05, 0.05]
[growth_bound]
kind = "auto"
[sets.goal]
boxes = [[[3, 4], [3, 4]]]
[specification]
formula = "F goal"
initial = [0.5, 0.5]
[execution]
representation = "factored"
"""
    sol = dq.solve(dq.load_spec(_spec(tmp_path, text, "f.toml")), simulate=False)
    assert sol.execution.mode == "factored" and not sol.realizable
    e = explain(sol, try_suggestions=False)
    assert any(f.startswith("the inputs move x by at most") for f in e.facts), e.facts
    assert not any("successor box spans" in f for f in e.facts)


def test_the_letters_between_samples_are_a_fact(tmp_path, capsys):
    """F G a on a fast periodic system under the default "proven": the automaton keeps a pair
    in a only where its flow stays in a between samples, the start is lost, and the "no" says
    so (pairs kept at fewer automaton states, the commonest letters) and suggests "sampled"."""
    from test_patrol import SMALL
    f = _spec(tmp_path, SMALL.replace('formula = "G F a & G F b"', 'formula = "F G a"'),
              "fga.toml")
    assert main(["verify", str(f), "--out", str(tmp_path / "o"), "-q"]) == 1
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["between_samples"]["letter_classes"] > 0
    why = " ".join(rep["diagnosis"])
    assert "the letters between samples" in why and "{a}" in why
    assert any("between_samples = \"sampled\"" in s for s in rep["suggestions"])
