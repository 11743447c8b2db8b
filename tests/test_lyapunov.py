"""δ-GAS certificates (found with casadi, proven by intervals) and Theorems 1-2."""
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.cli import main
from dqverify.stability.lyapunov import (Certificate, find_certificate, measure_bound, point_measure,
                               prove_certificate, theorem1, theorem2)
from dqverify.systems.control import ControlSystem

SPECS = Path(__file__).resolve().parent.parent / "specs"


def _system(expr):
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    return ControlSystem(x, u, ca.vertcat(expr(x[0], u[0])), ("x",), ("u",))


@given(st.integers(2, 3), st.integers(0, 2 ** 31))
@settings(max_examples=60)
def test_measure_bound_is_an_upper_bound(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    P = A @ A.T + 0.1 * np.eye(n)
    Jc = rng.normal(size=(n, n))
    dJ = rng.random((n, n)) * rng.choice([0.0, 0.5], size=(n, n))
    bound = measure_bound(P, Jc - dJ, Jc + dJ)
    for _ in range(40):
        J = Jc + (2 * rng.random((n, n)) - 1) * dJ
        assert point_measure(P, J) <= bound


def test_dcdc_certified_and_theorems(capsys):
    assert main(["conditions", str(SPECS / "dcdc_safety.toml"), "--json", "-q"]) == 0
    res = json.loads(capsys.readouterr().out)
    cert = res["certificate"]
    assert cert["proven"] and cert["kappa"] > 0 and cert["counterexample"] is None
    assert res["theorem1"]["holds"] and res["theorem1"]["margin_min"] > 0
    assert res["theorem2"]["max_expansions"] >= 1
    assert res["bisimulation_certified"]


def test_conditions_use_the_regions_verify_uses(capsys):
    """`dqverify conditions` on a zooming dynamic spec checks Theorem 1 on the regions that
    `verify` builds in the bisimulation semantics (μ capped by Theorem 2), so both agree."""
    spec = SPECS / "contracting_reach_dynamic.toml"
    assert main(["conditions", str(spec), "--json", "-q"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["bisimulation_certified"] and res["theorem1"]["margin_min"] > 0


@pytest.mark.e2e
def test_vehicle_refused(capsys):
    assert main(["conditions", str(SPECS / "vehicle_patrol.toml"), "-q"]) == 1
    out = capsys.readouterr().out
    assert "NOT certified" in out and "proven: False" in out


def test_counterexample_instead_of_a_false_proof():
    s = _system(lambda x, u: -x + x ** 3 + u)  # contracting near 0 only
    cert = prove_certificate(s, Certificate(np.eye(1), 0.5), [-1.0], [1.0], [[0.0]])
    assert not cert.proven and cert.counterexample is not None
    x = cert.counterexample["x"][0]
    assert -1 <= x <= 1 and -1 + 3 * x * x > -0.5  # really violates J <= -kappa
    found = find_certificate(s, [-1.0], [1.0], [[0.0]])
    assert found.kappa < 0  # the search reports the best (negative) rate, not a certificate


def test_linear_contraction_proven_exactly():
    s = _system(lambda x, u: -2 * x + u)
    cert = find_certificate(s, [-1.0], [1.0], [[-1.0], [1.0]], tau=0.1)
    cert = prove_certificate(s, cert, [-1.0], [1.0], [[-1.0], [1.0]])
    assert cert.proven and 1.99 < cert.kappa <= 2.0
    assert cert.beta(1.0, 0.1) == pytest.approx(np.exp(-cert.kappa * 0.1))
    t1 = theorem1(cert, 0.5, 0.1, [0.01], [(1.0, 0.1), (3.0, 0.1)])
    assert t1.holds and t1.regions == 2
    t1b = theorem1(cert, 0.5, 0.1, [0.01], [(1000.0, 0.1)])
    assert not t1b.holds and t1b.failing_regions == [0]
    t2 = theorem2(cert, 0.5, 0.1, [0.01], 1.0, 0.1, 0.5, 2.0)
    base = 0.01 * 0.1 + 0.01 * 0.5
    assert base * 2 ** t2.max_expansions <= 0.5 - cert.beta(0.5, 0.1) < base * 2 ** (
        t2.max_expansions + 1)


def test_bad_conditions_table(tmp_path, capsys):
    text = (SPECS / "dcdc_safety.toml").read_text().replace("eta0 = 0.001", "eta = 0.001")
    spec = tmp_path / "d.toml"
    spec.write_text(text)
    assert main(["conditions", str(spec), "-q"]) == 2
    assert "[conditions." in capsys.readouterr().err


def test_dcdc_bisimulation_end_to_end(tmp_path):
    out = tmp_path / "o"
    assert main(["verify", str(SPECS / "dcdc_safety_bisim.toml"), "--out", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["semantics"] == "bisimulation" and rep["certificate"]["proven"]
    assert rep["theorem1"]["holds"] and rep["model_check"]["holds"]
    # deterministic abstraction: at most one successor per enabled pair
    assert rep["transitions"] <= rep["enabled_pairs"]
    sim = rep["simulation"]
    assert sim["ok"] and sim["relation_max_distance"] <= sim["epsilon"]


@pytest.mark.e2e
def test_bisimulation_refused_for_the_vehicle(tmp_path, capsys):
    text = (SPECS / "vehicle_reach_avoid.toml").read_text().replace(
        'semantics = "refinement"', 'semantics = "bisimulation"') + (
        "\n[conditions]\nepsilon = 0.5\neta0 = 0.1\n")
    spec = tmp_path / "v.toml"
    spec.write_text(text)
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "[abstraction.semantics]" in err and "no proven δ-GAS certificate" in err
    auto = text.replace('semantics = "bisimulation"', 'semantics = "auto"')
    spec.write_text(auto)
    assert main(["verify", str(spec), "--out", str(tmp_path / "o2"), "-q"]) == 0
    rep = json.loads((tmp_path / "o2" / "report.json").read_text())
    assert rep["semantics"] == "refinement" and rep["semantics_requested"] == "auto"
    assert rep["bisimulation_certified"] is False


@pytest.fixture(scope="module")
def contracting():
    from dqverify.pipeline import solve
    from dqverify.io.spec import load_spec
    return solve(load_spec(SPECS / "contracting_reach_bisim.toml"))


@pytest.mark.e2e
@given(st.data())
@settings(max_examples=60, deadline=None)
def test_successors_stay_epsilon_related(contracting, data):
    """Theorem 1 on samples: ||x - q|| <= eps and the same input keep x' and q' eps-related."""
    sol = contracting
    eps = sol.problem.conditions.epsilon
    g = sol.grid
    i = data.draw(st.integers(0, g.size - 1))
    q = g.centres([i])[0]
    d = np.array([data.draw(st.floats(-1, 1)) for _ in range(2)])
    x = q + d / max(1.0, np.linalg.norm(d)) * eps * data.draw(st.floats(0, 1))
    if np.any(x < sol.problem.state_lower) or np.any(x > sol.problem.state_upper):
        return
    j = data.draw(st.integers(0, len(sol.inputs) - 1))
    succ = sol.boxes.successors(i, j)
    if not len(succ):
        return  # the post of q leaves the grid: no transition
    q2 = g.centres([int(succ[0])])[0]
    x2 = sol.kernels.post(x[None], sol.inputs[j][None], sol.problem.tau, 100)[0]
    assert np.linalg.norm(x2 - q2) <= eps


@pytest.mark.e2e
def test_contracting_reach_end_to_end(contracting):
    from dqverify.checks.simulate import simulate
    sol = contracting
    assert sol.semantics == "bisimulation" and sol.certified and sol.realizable
    traj = simulate(sol)
    assert traj.ok and traj.reached and traj.relation_max_distance <= 0.2


def test_dynamic_bisimulation_within_theorem2(tmp_path):
    out = tmp_path / "o"
    assert main(["verify", str(SPECS / "contracting_reach_dynamic.toml"), "--out", str(out),
                 "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["semantics"] == "bisimulation" and rep["abstraction"] == "dynamic"
    t1, t2 = rep["theorem1"], rep["theorem2"]
    assert t1["holds"] and t1["regions"] == rep["regions"] > 1
    # the chooser zooms out, but never beyond the net expansions (18) admits
    assert rep["mu_range"][1] > 1.0
    assert rep["mu_range"][1] <= 1.2 ** t2["max_expansions"] * (1 + 1e-9)
    assert rep["transitions"] <= rep["enabled_pairs"]  # deterministic
    sim = rep["simulation"]
    assert sim["ok"] and sim["reached_goal"] and sim["relation_max_distance"] <= 0.2


def test_budget_options_on_a_spec_without_conditions(capsys):
    """`dqverify conditions SPEC --max-boxes N` on a spec without [conditions]: the budget goes
    to the certificate's options (it used to make a partial [conditions] dict and end in an
    internal error, KeyError 'epsilon')."""
    rc = main(["conditions", str(SPECS / "integrator_ordering.toml"), "--max-boxes", "100",
               "-q"])
    out = capsys.readouterr()
    assert rc == 1, out.err[-2000:]  # x' = u is not contracting: no certificate
    assert "internal error" not in out.out + out.err
    assert "198 boxes" in out.out or "boxes" in out.out
