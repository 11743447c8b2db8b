"""OmegaThreads' quadrotor4d (specs/quadrotor4d.toml) checked by an independent oracle.

``tests/oracles/quadrotor_sim.py`` runs ``controller.npz`` as docs/controller-format.md
describes it, on the exact (closed-form) dynamics, and checks the formula at every sample and
between samples; it does not import dqverify. Here the CLI writes the controller (a
subprocess, as a user runs it) and the oracle runs it from many initial states of the start
domain: the full-size spec under ``e2e``, a coarser factored variant in the quick suite, and
fault injections showing that the oracle fires.
"""

import importlib.util
import json
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parent / "oracles" / "quadrotor_sim.py"
_spec = importlib.util.spec_from_file_location("quadrotor_sim", _PATH)
Q = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("quadrotor_sim", Q)
_spec.loader.exec_module(Q)
SETS, U3, U5 = Q.SETS, Q.U3, Q.U5
ControllerFile, check_controller, check_period = Q.ControllerFile, Q.check_controller, Q.check_period
required_union, simulate = Q.required_union, Q.simulate

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "quadrotor4d.toml"


def _verify(spec, out, timeout):
    r = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out", str(out),
                        "--max-memory", "12GB", "-q"],
                       cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, (r.returncode, r.stdout[-3000:], r.stderr[-3000:])
    report = json.loads((out / "report.json").read_text())
    assert report["realizable"] is True, report.get("verdict")
    ctrl = ControllerFile.load(out / "controller.npz")
    assert ctrl.start_winning.any()
    # the controller's sets are the problem's boxes
    assert ctrl.stored_sets() == {n: [(tuple(map(float, lo)), tuple(map(float, hi)))]
                                  for n, (lo, hi) in SETS.items()}
    return report, ctrl


def _failures(ctrl, k, steps, seed):
    fails = check_controller(ctrl, k=k, steps=steps, seed=seed)
    return "\n".join(str(r) for r in fails[:20]), len(fails)


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """The spec at eta = (0.25, 0.2, 0.25, 0.2), factored representation, verified by the CLI."""
    text = SPEC.read_text()
    assert "eta = [0.1, 0.1, 0.1, 0.1]" in text
    text = text.replace("eta = [0.1, 0.1, 0.1, 0.1]", "eta = [0.25, 0.2, 0.25, 0.2]")
    text += '\n[execution]\nrepresentation = "factored"\n'
    d = tmp_path_factory.mktemp("quadrotor_coarse")
    spec = d / "quadrotor4d_coarse.toml"
    spec.write_text(text)
    return _verify(spec, d / "out", timeout=300)


# ------------------------------------------------------------------ the oracle itself
def test_unions_are_the_boxes_of_the_derivation():
    assert U5 == ((0, -1, 0, -1), (5, 1, 5, 1))
    assert U3 == ((0, -1, 0, -1), (Fraction("3.499"), 1, 5, 1))
    F = Fraction
    assert required_union([F("2.5"), F(0), F("2.5"), F(0)])[0] == "p0|p1|p2|p3|p4"
    assert required_union([F("3.4995"), F(0), F(1), F(0)])[0] == "p0|p1|p2|p3|p4"   # p4
    assert required_union([F("0.5"), F(0), F(1), F(0)])[0] == "p0|p1|p3"
    assert required_union([F("1.5"), F(0), F(1), F(0)])[0] is None                  # p0 & p3
    assert required_union([F("1.5005"), F(0), F(1), F(0)])[0] is None               # p3
    assert required_union([F("5.1"), F(0), F(1), F(0)])[0] is None                  # nothing


def test_between_samples_check_sees_a_dip():
    """x1 = 0.003, v1 = -0.4, u1 = 0.9: both samples have x1 > 0 (0.0071 at t = 0.1) but the
    parabola's vertex at t = 0.04535 is at x1 = -0.00607."""
    F = Fraction
    x = [F(0.003), F(-0.4), F(2), F(0)]
    why = check_period(x, [F(0.9), F(0)], U5)
    assert why is not None and why.startswith("x1 = -0.00607")
    assert check_period(x, [F(0.9), F(0)], ((-1, -1, 0, -1), (5, 1, 5, 1))) is None


# ------------------------------------------------------------------ the controllers
def test_coarse_factored_controller_passes_the_oracle(coarse):
    _, ctrl = coarse
    assert simulate(ctrl, [2.5, 0.0, 2.5, 0.0], 300).ok
    msg, n = _failures(ctrl, k=100, steps=300, seed=1)
    assert n == 0, f"{n} failing runs:\n{msg}"


def test_oracle_fires_on_a_corrupted_controller(coarse):
    _, ctrl = coarse
    j = int(np.argmin(ctrl.inputs.sum(axis=1)))
    assert ctrl.inputs[j].tolist() == [-0.9, -0.9]
    saved_choice, saved_winning = ctrl.choice.copy(), ctrl.winning.copy()
    try:
        ctrl.choice[:] = j                          # full negative thrust everywhere
        fails = check_controller(ctrl, k=30, steps=300, seed=2)
        assert len(fails) == 30
        ctrl.winning[:] = True                      # no refusals: the formula check must fire
        fails = check_controller(ctrl, k=30, steps=300, seed=2)
        assert len(fails) == 30 and all(r.reason.startswith("G(") for r in fails)
        ctrl.choice[:], ctrl.winning[:] = saved_choice, False   # nowhere winning: refusals
        fails = check_controller(ctrl, k=10, steps=300, seed=2)
        assert len(fails) == 10 and all("controller refuses" in r.reason for r in fails)
    finally:
        ctrl.choice[:], ctrl.winning[:] = saved_choice, saved_winning


@pytest.mark.e2e
def test_quadrotor4d_full_size_passes_the_oracle(tmp_path):
    _, ctrl = _verify(SPEC, tmp_path / "out", timeout=900)
    assert ctrl.npts == [71, 31, 71, 31]
    assert simulate(ctrl, [2.5, 0.0, 2.5, 0.0], 300).ok
    msg, n = _failures(ctrl, k=200, steps=300, seed=0)
    assert n == 0, f"{n} failing runs:\n{msg}"
