"""Bounded additive disturbances: ``[system] disturbance = { lower, upper }`` on dx/dt.

The growth bounds are checked against an independent path: casadi's own RK4 with many substeps
on dx/dt = f(x, u) + d for piecewise-constant disturbances d in the box (vertices and random
values), from points sampled in a cell, must end inside post ± r(τ) of the abstraction.
"""

from __future__ import annotations

import csv
import json
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import dqverify as dq
from dqverify.cli import main
from dqverify.systems.control import rk4_expression
from dqverify.systems.growth import auto_growth_table

sys.path.insert(0, str(Path(__file__).parent))
from corpus import BASE  # noqa: E402

DYN = 'q = "-q + 0.5*v"\n'
SMALL = "[system.disturbance]\nlower = [-0.02, -0.05]\nupper = [0.02, 0.05]\n"


def _with(dist, text=BASE):
    return text.replace(DYN, DYN + dist)


NONLINEAR = """
    name = "pendulum"
    [system]
    states = ["th", "om"]
    inputs = ["u"]
    [system.dynamics]
    th = "om"
    om = "-sin(th) - 0.5*om + u"
    [system.disturbance]
    lower = [-0.01, -0.2]
    upper = [0.03, 0.1]
    [sampling]
    tau = 0.3
    substeps = 6
    [state_space]
    lower = [-1, -1]
    upper = [1, 1]
    eta = [0.1, 0.1]
    [input_space]
    lower = [-1]
    upper = [1]
    eta = [1]
    [sets.safe]
    boxes = [[[-1, 1], [-1, 1]]]
    [specification]
    formula = "G safe"
    initial = [0.0, 0.0]
"""


def _true_reach(f_fn, x0, u, tau, ds, sub=200):
    """End points of dx/dt = f(x, u) + d(t), d piecewise constant over len(ds) pieces of
    [0, τ]: casadi's RK4 with ``sub`` steps per piece (independent of dqverify's kernels)."""
    x = ca.SX.sym("x", x0.shape[1])
    d = ca.SX.sym("d", x0.shape[1])
    uu = ca.SX.sym("u", u.shape[0])
    step = rk4_expression(lambda xx, vv: f_fn(xx, vv[:uu.numel()]) + vv[uu.numel():], x,
                          ca.vertcat(uu, d), tau / len(ds), sub)
    F = ca.Function("F", [x, ca.vertcat(uu, d)], [step])
    out = []
    for p in x0:
        y = ca.DM(p)
        for dv in ds:
            y = F(y, ca.vertcat(ca.DM(u), ca.DM(dv)))
        out.append(np.asarray(y).ravel())
    return np.array(out)


@pytest.mark.e2e
def test_auto_growth_bound_covers_disturbed_trajectories():
    """For each input, points of a cell driven by disturbances in the box (vertex sequences
    and random ones) stay within the nominal post ± r(τ) of the auto growth bound."""
    p = dq.problem_from_toml(textwrap.dedent(NONLINEAR))
    lo, hi = p.disturbance
    centre = (lo + hi) / 2
    eta = p.state_eta
    r0 = eta / 2
    U = np.array([[-1.0], [0.0], [1.0]])
    x_user = ca.SX.sym("x", 2)
    u_user = ca.SX.sym("u", 1)
    f_user = ca.Function("f", [x_user, u_user],
                         [ca.vertcat(x_user[1], -ca.sin(x_user[0]) - 0.5 * x_user[1] + u_user)])
    rng = np.random.default_rng(3)
    missed_without_w = False
    for c in ([0.0, 0.0], [0.75, -0.55], [-0.95, 0.95]):
        c = np.array(c)
        table = auto_growth_table(p.system, c, c, U, p.tau, r0, w=p.disturbance_radius)
        table0 = auto_growth_table(p.system, c, c, U, p.tau, r0)  # the disturbance ignored
        for j, u in enumerate(U):
            nominal = _true_reach(lambda x, v: f_user(x, v) + ca.DM(centre), c[None], u, p.tau,
                                  [np.zeros(2)])[0]
            X0 = c + (rng.random((6, 2)) - 0.5) * eta
            X0[:4] = c + np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]]) * r0
            seqs = [[lo], [hi], [np.array([lo[0], hi[1]])], [lo, hi, lo],
                    [rng.uniform(lo, hi) for _ in range(5)]]
            for ds in seqs:
                Y = _true_reach(f_user, X0, u, p.tau, ds)
                assert np.all(np.abs(Y - nominal) <= table[j] + 1e-9), (c, u, ds)
                missed_without_w |= bool(np.any(np.abs(Y - nominal) > table0[j] + 1e-9))
    assert missed_without_w  # the test can fail: without w the disturbed points escape


def test_disturbance_grows_boxes_and_shrinks_domain():
    """The same problem with a disturbance: every successor box contains the undisturbed
    one's (the box is symmetric, so the nominal posts are the same and the radius grows), so
    enabled pairs and the winning domain only shrink. Both "sampled" (the disturbed one has no
    flow pipes yet, so the plain one must not have them either)."""
    def sampled(t):
        return t.replace("[specification]\n", '[specification]\nbetween_samples = "sampled"\n')
    plain = dq.solve(dq.problem_from_toml(sampled(BASE)))
    dist = dq.solve(dq.problem_from_toml(sampled(_with(SMALL))))
    assert dist.report["enabled_pairs"] <= plain.report["enabled_pairs"]
    assert dist.report["domain_size"] <= plain.report["domain_size"]
    lo0, hi0 = plain.boxes.lo.astype(int), plain.boxes.hi.astype(int)
    lo1, hi1 = dist.boxes.lo.astype(int), dist.boxes.hi.astype(int)
    both = (lo0[:, 0] >= 0) & (lo1[:, 0] >= 0)
    assert np.all(lo1[both] <= lo0[both]) and np.all(hi1[both] >= hi0[both])


def test_ode_growth_bound_adds_the_radius():
    """kind = "ode": the user's dr/dt gets + w (the bound is the user's for f, the
    disturbance's share is added soundly)."""
    from dqverify.io.spec import load_spec
    spec = Path(__file__).parents[1] / "specs" / "dcdc_safety.toml"
    text = spec.read_text().replace('inputs = ["u"]\n', 'inputs = ["u"]\n[system.disturbance]\n'
                                    'lower = [-0.001, 0.0]\nupper = [0.001, 0.004]\n')
    p = dq.problem_from_toml(text)
    p0 = load_spec(spec)
    r = np.array([1e-3, 2e-3])
    x = np.array([1.3, 5.6])
    for u in (1.0, 2.0):
        g = np.asarray(p.growth_fn(r, x, [u])).ravel()
        g0 = np.asarray(p0.growth_fn(r, x, [u])).ravel()
        assert np.allclose(g - g0, [0.001, 0.002])
    f = np.asarray(p.system.rhs_function()(x, [2.0])).ravel()
    f0 = np.asarray(p0.system.rhs_function()(x, [2.0])).ravel()
    assert np.allclose(f - f0, [0.0, 0.002])  # the nominal system: f + the box's centre


def test_verify_simulates_with_disturbance(tmp_path):
    """verify exits 0; report.json records the box and the applied range; trajectory.csv
    carries the disturbance of each period, inside the box, with vertices among them. (From
    (2.5, 0): under the validated post the RK4 error, 3e-6 in q, moves 38 box edges that sat on
    cell boundaries, and (0.3, 0) is no longer won; under post = "rk4" it is.)"""
    f = tmp_path / "s.toml"
    f.write_text(_with(SMALL).replace("initial = [0.3, 0.0]", "initial = [2.5, 0.0]"))
    assert main(["verify", str(f), "--out", str(tmp_path / "o")]) == 0
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["disturbance"]["lower"] == [-0.02, -0.05]
    sim = rep["simulation"]
    assert sim["ok"] and sim["abstraction_consistent"] and sim["reached_goal"]
    rows = list(csv.DictReader(open(tmp_path / "o" / "trajectory.csv")))
    D = np.array([[float(r["disturbance_p"]), float(r["disturbance_q"])] for r in rows[:-1]])
    assert rows[-1]["disturbance_p"] == ""
    assert np.all(D >= [-0.02, -0.05]) and np.all(D <= [0.02, 0.05])
    vertex = np.all(np.isclose(np.abs(D), [0.02, 0.05]), axis=1)
    assert 0 < vertex.sum() < len(D)


@pytest.mark.parametrize("dist, extra, key, needle", [
    ("[system.disturbance]\nlower = [0.1, 0]\nupper = [0, 0]\n", "", "system.disturbance.lower[0]",
     "exceeds"),
    ("[system.disturbance]\nlower = [0]\nupper = [0, 0]\n", "", "system.disturbance.lower",
     "list of 2"),
    ("[system.disturbance]\nlower = [0, 0]\n", "", "system.disturbance.upper", "missing"),
    ("[system.disturbance]\nlower = [0, 0]\nupper = [0, 1]\nscale = 2\n", "",
     "system.disturbance.scale", "unknown key"),
    ("[system.disturbance]\nlower = [0, 0]\nupper = [0, 1]\n",
     '[growth_bound]\nkind = "map"\n[growth_bound.expressions]\nr_p = "r_p"\n',
     "system.disturbance", "'auto' or 'ode'"),
    ("[system.disturbance]\nlower = [0, 0]\nupper = [0, 1]\n",
     'semantics = "bisimulation"\n', "abstraction.semantics", "refinement semantics"),
])
def test_disturbance_errors(dist, extra, key, needle, tmp_path, capsys):
    text = _with(dist)
    if extra.startswith("[growth"):
        text = text.replace("[sets.goal]", extra + "[sets.goal]")
    elif extra:
        text = text.replace("[abstraction]\n", "[abstraction]\n" + extra)
        text += "[conditions]\nepsilon = 0.1\neta0 = 0.1\n"
    f = tmp_path / "s.toml"
    f.write_text(text)
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert f"[{key}]" in err and needle in err, err


@pytest.mark.e2e
def test_dynamic_abstraction_with_disturbance():
    """The dynamic abstraction's local auto growth bounds take the disturbance too: on the same
    regions, larger successor boxes enable fewer pairs and win fewer states than without (the
    transition count itself may fall as pairs drop out), and the closed loop (with disturbances)
    stays consistent with the abstract successors."""
    spec = Path(__file__).parents[1] / "specs" / "integrator_patrol_dynamic.toml"
    text = spec.read_text()
    disturbed = text.replace("[system.dynamics]", "[system.disturbance]\nlower = [-0.01, -0.01]\n"
                             "upper = [0.01, 0.01]\n\n[system.dynamics]", 1)
    assert disturbed != text
    plain = dq.solve(dq.problem_from_toml(text), simulate=False)
    sol = dq.solve(dq.problem_from_toml(disturbed))
    assert sol.report["regions"] == plain.report["regions"]
    assert sol.report["enabled_pairs"] < plain.report["enabled_pairs"]
    assert sol.report["domain_size"] <= plain.report["domain_size"]
    assert sol.verdict == "holds"
    sim = sol.report["simulation"]
    assert sim["ok"] and sim["abstraction_consistent"]
    assert sim["disturbance"]["max"] == [0.01, 0.01]


def test_build_problem_takes_disturbance_and_where():
    """The Python API passes a disturbance and set constraints through the same validation."""
    p = dq.build_problem(states=["p", "q"], inputs=["v"], dynamics={"p": "v", "q": "-q + 0.5*v"},
                         tau=0.5, substeps=4,
                         state_space={"lower": [0, -1], "upper": [4, 1], "eta": [0.2, 0.2]},
                         input_space={"lower": [-1], "upper": [1], "eta": [0.5]},
                         sets={"goal": {"boxes": [[[3.0, 4.0], "any"]], "where": ["q <= 0.3"]}},
                         formula="F goal", initial=[0.3, 0.0],
                         disturbance={"lower": [-0.02, -0.05], "upper": [0.02, 0.05]})
    assert np.allclose(p.disturbance_radius, [0.02, 0.05])
    assert p.sets["goal"].where[0].text == "q <= 0.3"
    with pytest.raises(dq.InvalidSpec, match=r"\[system.disturbance.upper\]"):
        dq.build_problem(states=["p"], inputs=["v"], dynamics={"p": "v"}, tau=0.5,
                         state_space={"lower": [0], "upper": [1], "eta": [0.5]},
                         input_space={"lower": [-1], "upper": [1], "eta": [1]},
                         formula="G true", disturbance={"lower": [0]})
