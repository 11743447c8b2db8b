"""Sets defined by inequalities (``[sets.X] where = [...]``), labelled soundly.

The oracles are independent of the interval evaluator: a half-space and an ellipse are convex,
so a closed cell lies inside one iff its 2^n vertices do, and a cell touches an ellipse iff the
point of the cell closest to the ellipse's centre (a clamp) lies inside; for any constraint,
points sampled in a cell labelled ``inner`` must all satisfy it and points sampled in a cell
outside ``outer`` must all violate it.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

import dqverify as dq
from dqverify.abstractions.grid import UniformGrid
from dqverify.cli import main

sys.path.insert(0, str(Path(__file__).parent))
from corpus import BASE  # noqa: E402

GOAL = '[sets.goal]\nboxes = [[[3.5, 4.0], "any"]]'


def _problem(where, boxes=None, text=BASE):
    body = "[sets.goal]\n"
    if boxes is not None:
        body += f"boxes = {boxes}\n"
    body += "where = [" + ", ".join(f'"{w}"' for w in where) + "]"
    return dq.problem_from_toml(text.replace(GOAL, body))


def _grid(p):
    return UniformGrid.scots(p.state_lower, p.state_upper, p.state_eta)


def _vertices(g):
    c = g.centres()
    h = g.eta / 2.0
    return [c + np.array(s) * h for s in itertools.product((-1.0, 1.0), repeat=g.n)]


@settings(max_examples=40, deadline=None)
@given(a=st.floats(-3, 3), b=st.floats(-3, 3), d=st.floats(-4, 8))
def test_half_space_inner_outer_match_vertices(a, b, d):
    """a·p + b·q <= d: a cell is inner iff all its vertices satisfy it (up to 1e-9 of the
    boundary), and outside outer iff all its vertices violate it strictly."""
    assume(a != 0 and b != 0)  # casadi folds 0*p away: such a constraint is refused
    p = _problem([f"{a!r}*p + {b!r}*q <= {d!r}"], boxes='[["any", "any"]]')
    g = _grid(p)
    s = p.sets["goal"]
    vals = np.stack([a * v[:, 0] + b * v[:, 1] for v in _vertices(g)])
    tol = 1e-9 * (1 + abs(d))
    surely_in = np.all(vals <= d - tol, axis=0)
    maybe_in = np.all(vals <= d + tol, axis=0)
    inner = s.inner(g)
    assert np.all(inner <= maybe_in)            # sound
    assert np.all(surely_in <= inner)           # and exact for a linear constraint
    surely_out = np.all(vals > d + tol, axis=0)
    touching = np.any(vals <= d - tol, axis=0)
    outer = s.outer(g)
    assert np.all(touching <= outer)            # sound: every touching cell is in outer
    assert not np.any(outer & surely_out)       # exact


@settings(max_examples=30, deadline=None)
@given(cp=st.floats(0, 4), cq=st.floats(-1, 1), ra=st.floats(0.05, 2), rb=st.floats(0.05, 1),
       z=st.floats(0, 0.05))
def test_ellipse_with_measurement_error(cp, cq, ra, rb, z):
    """((p-cp)/ra)^2 + ((q-cq)/rb)^2 <= 1 on cells widened by z: inner iff the widened cell's
    vertices are inside; outer iff the widened cell's closest point to the centre is inside."""
    p = _problem([f"((p - {cp!r})/{ra!r})^2 + ((q - {cq!r})/{rb!r})^2 <= 1"],
                 boxes='[["any", "any"]]')
    g = _grid(p)
    s = p.sets["goal"]
    zz = np.array([z, z])
    c = g.centres()
    h = g.eta / 2.0 + zz

    def ell(X):
        return ((X[:, 0] - cp) / ra) ** 2 + ((X[:, 1] - cq) / rb) ** 2

    verts = np.stack([ell(c + np.array(sg) * h) for sg in itertools.product((-1.0, 1.0), repeat=2)])
    inner = s.inner(g, zz)
    assert np.all(inner <= np.all(verts <= 1 + 1e-9, axis=0))
    assert np.all(np.all(verts <= 1 - 1e-6, axis=0) <= inner)
    near = ell(np.clip(np.array([cp, cq]), c - h, c + h))
    outer = s.outer(g, zz)
    assert np.all((near <= 1 - 1e-6) <= outer)
    assert not np.any(outer & (near > 1 + 1e-6))


@settings(max_examples=25, deadline=None)
@given(k=st.floats(0.5, 4), d=st.floats(-1, 1), seed=st.integers(0, 2**31))
def test_nonconvex_constraint_sampled(k, d, seed):
    """sin(k p) + q^3 >= d (neither convex nor monotone): sampled points of inner cells satisfy
    it, sampled points of cells outside outer violate it, and a box intersects as expected."""
    p = _problem([f"sin({k!r}*p) + q^3 >= {d!r}"], boxes="[[[1.0, 3.0], \"any\"]]")
    g = _grid(p)
    s = p.sets["goal"]
    inner, outer = s.inner(g), s.outer(g)
    assert np.all(inner <= outer)
    rng = np.random.default_rng(seed)
    c = g.centres()
    for _ in range(20):
        X = c + (rng.random(c.shape) - 0.5) * g.eta
        ok = (np.sin(k * X[:, 0]) + X[:, 1] ** 3 >= d) & (X[:, 0] >= 1.0) & (X[:, 0] <= 3.0)
        assert np.all(ok[inner])
        assert not np.any(ok[~outer])
        assert np.array_equal(s.contains(X), ok)


def test_dynamic_cells_agree_with_grid_labels():
    """inner_cells/outer_cells (the dynamic model's path) give the grid's labels on its cells."""
    p = _problem(["p*q >= 0.3", "p <= 3.6"], boxes="[[[2.0, 4.0], [-1.0, 1.0]]]")
    g = _grid(p)
    s = p.sets["goal"]
    c = g.centres()
    lo, hi = c - g.eta / 2, c + g.eta / 2
    assert np.array_equal(s.inner_cells(lo, hi), s.inner(g))
    assert np.array_equal(s.outer_cells(lo, hi), s.outer(g))
    eps = 0.05
    assert np.array_equal(s.within_points(c, eps), s.within(g, eps))
    assert np.array_equal(s.within_points(c, -eps), s.within(g, -eps))
    assert np.all(s.within(g, eps) <= s.within(g, -eps))


def test_undecided_cells_are_conservative():
    """A constraint the evaluator cannot decide anywhere (sqrt of a negative number is NaN)
    labels no cell inner and every box cell outer; no point satisfies it."""
    p = _problem(["sqrt(p - 5)*q >= -10"], boxes='[["any", "any"]]')
    g = _grid(p)
    assert not p.sets["goal"].inner(g).any()
    assert p.sets["goal"].outer(g).all()
    assert not p.sets["goal"].contains(g.centres()).any()


def test_where_end_to_end(tmp_path, capsys):
    """A target given by a box and two inequalities: verify exits 0, the simulation reaches it
    (checked pointwise on the real dynamics) and report.json records the constraints."""
    text = BASE.replace(GOAL, '[sets.goal]\nboxes = [[[3.0, 4.0], "any"]]\n'
                              'where = ["p + 2*q >= 3.4", "q^2 <= 0.25"]')
    f = tmp_path / "s.toml"
    f.write_text(text)
    assert main(["verify", str(f), "--out", str(tmp_path / "o")]) == 0
    import json
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["simulation"]["reached_goal"] and rep["simulation"]["ok"]
    assert rep["sets"]["goal"]["where"] == ["p + 2*q >= 3.4", "q^2 <= 0.25"]


@pytest.mark.parametrize("body, key, needle", [
    ('where = ["p + q"]', "sets.goal.where[0]", "comparison"),
    ('where = ["p == 1"]', "sets.goal.where[0]", "comparison"),
    ('where = ["p + v >= 1"]', "sets.goal.where[0]", "not the inputs"),
    ('where = ["p + r >= 1"]', "sets.goal.where[0]", "unknown name"),
    ('where = []', "sets.goal.where", "non-empty list"),
    ('where = "p >= 1"', "sets.goal.where", "non-empty list"),
    ('where = [3]', "sets.goal.where[0]", "expression string"),
    ('colour = "red"', "sets.goal.colour", "unknown key"),
    ("", "sets.goal", "expected 'boxes'"),
])
def test_where_errors(body, key, needle, tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(BASE.replace(GOAL, "[sets.goal]\n" + body))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert f"[{key}]" in err and needle in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("where", ["acos(2*q) <= 4", "sqrt(p - 3.45) <= 10",
                                   "(p - 3.45)^0.5 <= 10", "max(sqrt(p - 1.95), -1) <= -0.5",
                                   "asin(3*q) >= -2", "log(p - 1) < 5"])
def test_partial_functions_against_point_semantics(where):
    """Constraints on cells that straddle the edge of a function's domain: a cell labelled
    inner has every sampled point in the set, and every sampled point in the set lies in an
    outer cell, with the set's own point evaluation (casadi's, NaN compares false) as truth."""
    p = _problem([where], boxes='[["any", "any"]]')
    g = _grid(p)
    s = p.sets["goal"]
    inner, outer = s.inner(g), s.outer(g)
    rng = np.random.default_rng(0)
    c = g.centres()
    for k in range(30):
        X = c + (rng.random(c.shape) - 0.5) * g.eta if k else c
        ok = s.contains(X)
        assert np.all(ok[inner]), where
        assert np.all(outer[ok]), where


@pytest.mark.parametrize("body, key, needle", [
    ('where = ["sqrt(p - 3.5) >= 0"]', "sets.goal.where[0]", "no longer depends on p"),
    ('where = ["0*log(p - 2) <= 0"]', "sets.goal.where[0]", "no longer depends on p"),
    ('where = ["q/q >= 1"]', "sets.goal.where[0]", "no longer depends on q"),
])
def test_folded_constraints_refused(body, key, needle, tmp_path, capsys):
    """casadi folds sqrt(p - 3.5) >= 0 to true, although the text is false (NaN) for p < 3.5:
    such constraints are refused instead of silently meaning something else."""
    f = tmp_path / "s.toml"
    f.write_text(BASE.replace(GOAL, "[sets.goal]\n" + body))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert f"[{key}]" in err and needle in err, err


def test_parenthesised_comparison_accepted():
    p = _problem(["(p >= 3.7)"], boxes='[["any", "any"]]')
    assert p.sets["goal"].inner(_grid(p)).sum() > 0


def test_periodic_coordinate_refused_in_constraints_and_measurement_errors(tmp_path, capsys):
    """Cells of a periodic coordinate wrap: a constraint on it, or a measurement error that
    widens its cells across the period's edge, is refused (not yet supported soundly)."""
    per = BASE.replace("eta = [0.2, 0.2]\n", "eta = [0.2, 0.2]\nperiodic = [true, false]\n")
    f = tmp_path / "s.toml"
    f.write_text(per)
    assert main(["check", str(f)]) == 0
    capsys.readouterr()
    f.write_text(per.replace(GOAL, GOAL + '\nwhere = ["p <= 3.8"]'))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "[sets.goal.where[0]]" in err and "periodic coordinate p" in err, err
    f.write_text(per.replace("[abstraction]\n", "[abstraction]\nmeasurement_error = [0.01, 0]\n"))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "[abstraction.measurement_error[0]]" in err and "periodic" in err, err
