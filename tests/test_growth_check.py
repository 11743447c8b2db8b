"""User-given growth bounds are sampled before synthesis (dqverify.checks.growth_check).

A bound that sampled trajectories leave stops the run with exit 3 and a counterexample; the
shipped specs pass with no escape; automatic (proven) bounds are sampled too.
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dqverify.cli import main

ROOT = Path(__file__).resolve().parent.parent

VEHICLE_R1 = 'r_x1 = "r_x1 + abs(u1)*sqrt(tan(u2)*tan(u2)/4.0 + 1)*r_x3*tau"'
VEHICLE_R2 = 'r_x2 = "r_x2 + abs(u1)*sqrt(tan(u2)*tan(u2)/4.0 + 1)*r_x3*tau"'


def _verify(spec, out):
    return subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out",
                           str(out)], capture_output=True, text=True, timeout=600)


def _vehicle_scaled(tmp_path, factor) -> Path:
    text = (ROOT / "specs" / "vehicle_reach_avoid.toml").read_text()
    assert VEHICLE_R1 in text and VEHICLE_R2 in text
    for r in (VEHICLE_R1, VEHICLE_R2):
        name, expr = r.split(" = ", 1)
        text = text.replace(r, f'{name} = "{factor}*({expr[1:-1]})"')
    p = tmp_path / "v.toml"
    p.write_text(text)
    return p


def _dcdc_scaled(tmp_path, factor) -> Path:
    text = (ROOT / "specs" / "dcdc_safety.toml").read_text()
    for r in ("r_x1", "r_x2"):  # the growth bound's rates (the dynamics use if_else too)
        assert text.count(f'{r} = "if_else(') == 1
        text = text.replace(f'{r} = "if_else(', f'{r} = "{factor}*if_else(')
    p = tmp_path / "d.toml"
    p.write_text(text)
    return p


@pytest.mark.e2e
@pytest.mark.parametrize("make", [lambda t: _vehicle_scaled(t, 0.8),
                                  lambda t: _dcdc_scaled(t, 1.5)],
                         ids=["vehicle map x0.8", "dcdc ode rate x1.5"])
def test_an_unsound_user_bound_is_refuted_with_exit_3(tmp_path, make):
    r = _verify(make(tmp_path), tmp_path / "o")
    assert r.returncode == 3, r.stderr[-3000:]
    assert "soundness alarm" in r.stderr and "[growth_bound]" in r.stderr
    assert "growth-bound sampling" in r.stderr and "lands at" in r.stderr
    assert "outside the box" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "controller.npz").exists()  # nothing is claimed


@pytest.mark.e2e
@pytest.mark.parametrize("spec", ["vehicle_reach_avoid", "dcdc_safety"])
def test_shipped_user_bounds_pass_the_sampling(tmp_path, spec):
    r = _verify(ROOT / "specs" / f"{spec}.toml", tmp_path / "o")
    assert r.returncode == 0, r.stderr[-3000:]
    gc = json.loads((tmp_path / "o" / "report.json").read_text())["growth_check"]
    assert gc["escapes"] == 0 and gc["counterexample"] is None
    assert gc["pairs"] == 2000 and gc["points"] >= 2000 * 4
    assert all(0 < v <= 1.0 + 1e-9 for v in gc["ratio"])  # deviations within the claim
    assert "automatic" in gc["auto"]


def test_a_generous_bound_passes_and_uses_less_of_its_radius(tmp_path):
    r = _verify(_vehicle_scaled(tmp_path, 1.5), tmp_path / "o")
    # sound, but so coarse that the maze is no longer solvable: unrealizable, not an alarm
    assert r.returncode == 1, r.stderr[-3000:]
    gc = json.loads((tmp_path / "o" / "report.json").read_text())["growth_check"]
    assert gc["escapes"] == 0 and max(gc["ratio"][:2]) < 0.8


@pytest.mark.e2e
def test_automatic_bounds_are_sampled_too(tmp_path):
    r = _verify(ROOT / "specs" / "integrator_ordering.toml", tmp_path / "o")
    assert r.returncode == 0, r.stderr[-3000:]
    gc = json.loads((tmp_path / "o" / "report.json").read_text())["growth_check"]
    assert gc["escapes"] == 0 and gc["pairs"] == 2000 and gc["auto"] is None


@pytest.mark.e2e
def test_dynamic_models_are_sampled_in_every_region(tmp_path):
    """A dynamic model over a chain of regions (integrator_patrol_zoom: μ from 0.8 to 2.1) is
    sampled too: pairs drawn in every region, landing points tracked into successors."""
    r = _verify(ROOT / "specs" / "integrator_patrol_zoom.toml", tmp_path / "o")
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    gc = rep["growth_check"]
    assert gc["escapes"] == 0 and gc["pairs"] >= 2 * rep["regions"] and gc["points"] > gc["pairs"]


def test_an_unsound_bound_on_a_dynamic_model_is_refuted(tmp_path):
    """Fault injection: the integrator patrol's dynamic model with a user map bound of half
    the true growth (r(τ) = r0/2): sampled points land outside their successors, exit 3,
    naming the region."""
    text = (ROOT / "specs" / "integrator_patrol_dynamic.toml").read_text()
    old = '[growth_bound]\nkind = "auto"\n'
    assert old in text
    text = text.replace(old, '[growth_bound]\nkind = "map"\n\n[growth_bound.expressions]\n'
                             'r_p = "0.5*r_p"\nr_q = "0.5*r_q"\n')
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    r = _verify(spec, tmp_path / "o")
    assert r.returncode == 3, r.stderr[-3000:]
    assert "dynamic model is refuted" in r.stderr and "tracked into region" in r.stderr


@pytest.mark.e2e
def test_sampling_detects_a_bound_that_is_exact_only_at_the_centre():
    """dx/dt = -x: r(τ) = e^{-τ} r₀ is exact; claiming half of it must be refuted, the exact
    one (and more) not."""
    from dqverify.checks.growth_check import sample_growth
    from dqverify.api import problem_from_toml
    import dqverify.pipeline as pl
    import dqverify.symbolic as sy
    from dqverify.abstractions.grid import UniformGrid

    def problem(expr):
        return problem_from_toml(f"""
[system]
states = ["x"]
inputs = ["u"]
[system.dynamics]
x = "-x + u"
[sampling]
tau = 0.5
[state_space]
lower = [-2]
upper = [2]
eta = [0.1]
[input_space]
lower = [-1]
upper = [1]
eta = [0.5]
[growth_bound]
kind = "map"
[growth_bound.expressions]
r_x = "{expr}"
[sets.s]
boxes = [[[-1, 1]]]
[specification]
formula = "G s"
""")
    escapes = {}
    for expr in ("0.5*exp(-tau)*r_x", "exp(-tau)*r_x", "2*r_x"):
        p = problem(expr)
        grid = UniformGrid.scots(p.state_lower, p.state_upper, p.state_eta, p.periodic)
        inputs = sy.input_lattice(p)
        kern = sy.problem_kernels(p, {})
        boxes, _, _ = sy.uniform_abstraction(p, grid, inputs, kern)
        gc = sample_growth(p, grid, inputs, kern, boxes, sy.measurement_margin(p, grid))
        escapes[expr] = gc.escapes
        if expr == "exp(-tau)*r_x":
            assert np.isclose(gc.ratio[0], 1.0, atol=1e-6)  # corners use all of it
    assert escapes["0.5*exp(-tau)*r_x"] > 0
    assert escapes["exp(-tau)*r_x"] == 0 and escapes["2*r_x"] == 0


COARSE = """
[system]
states = ["x"]
inputs = ["u"]
[system.dynamics]
x = "-2.0*x + 1.0*u"
[sampling]
tau = 0.5
substeps = 1
[state_space]
lower = [-1.0]
upper = [1.0]
eta = [0.042553]
[input_space]
lower = [-1.0]
upper = [1.0]
eta = [1.0]
[sets.goal]
boxes = [[[-0.3, 0.3]]]
[specification]
formula = "F goal"
initial = [-0.8]
"""


def test_too_coarse_an_integrator_is_an_alarm(tmp_path):
    """x' = -2x + u with one RK4 step per period of 0.5: the nominal posts are off by a quarter
    of a cell (found by the spec fuzzer: the simulation then left the abstraction). Under
    post = "rk4" (the error trusted to z) that is an alarm."""
    spec = tmp_path / "s.toml"
    spec.write_text(COARSE + '[abstraction]\npost = "rk4"\n')
    r = _verify(spec, tmp_path / "o")
    assert r.returncode == 3 and "[sampling.substeps] integration error" in r.stderr
    assert "raise [sampling] substeps" in r.stderr
    spec.write_text(spec.read_text().replace("substeps = 1", "substeps = 10"))
    r = _verify(spec, tmp_path / "o2")
    assert r.returncode == 0, r.stderr[-2000:]


def test_a_coarse_integrator_is_covered_by_the_validated_post(tmp_path):
    """The same spec under the default post = "validated": the RK4 error (a quarter of a cell)
    is bounded and added to every box, so nothing rests on it: no alarm, and the bound covers
    the error the growth check measures against a 4x finer RK4 (the report's figures)."""
    spec = tmp_path / "s.toml"
    spec.write_text(COARSE)
    r = _verify(spec, tmp_path / "o")
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["post"]["method"] == "validated", rep["post"]
    assert r.returncode in (0, 1), r.stderr[-2000:]
    bound = rep["post"]["error_bound"][0]
    measured = rep["growth_check"]["post_error"][0]
    assert 0.1 * 0.042553 < measured <= bound, (measured, bound)
    assert "post: validated RK4" in r.stdout


def test_a_narrowed_error_bound_is_caught(tmp_path, monkeypatch):
    """Fault injection: a proven error bound scaled down 1000 times no longer covers what the
    growth check measures: the soundness alarm fires (exit 3, [abstraction.post])."""
    from dqverify.systems import validated
    real = validated.rk4_error

    def narrowed(*a, **k):
        pe = real(*a, **k)
        return dataclasses.replace(pe, at_tau=pe.at_tau / 1000, any_time=pe.any_time / 1000)
    monkeypatch.setattr("dqverify.symbolic.rk4_error", narrowed)
    spec = tmp_path / "s.toml"
    spec.write_text(COARSE)
    assert main(["verify", str(spec), "--out", str(tmp_path / "o")]) == 3
