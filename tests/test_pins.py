"""The figures the README and docs advertise, pinned (a change must update the docs).

DC-DC conditions (README, docs/soundness.md): P = I, κ = 0.0131, margin 3·10⁻⁴ at ε = 0.1,
at most 6 net expansions; the dynamic specs' sizes (README, docs/dynamic.md): the zooming
integrator's 8,833 states against 71,289, the logarithmic cells' 1,521 against 567,009, the
fixed-μ integrator's 13,431 against 40,401; the vehicle patrol's 80 states in S_0 and its
refusal of the bisimulation semantics; the bicycle vehicle's certificate refused.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dqverify as dq

SPECS = Path(__file__).resolve().parent.parent / "specs"


def test_dcdc_conditions_figures():
    r = dq.conditions(dq.load_spec(SPECS / "dcdc_safety.toml")).to_dict()
    c = r["certificate"]
    assert c["proven"] and c["metric"] == "quadratic"
    assert np.allclose(c["P"], np.eye(2))
    assert round(c["kappa"], 4) == 0.0131
    assert r["epsilon"] == 0.1
    assert r["theorem1"]["holds"] and round(r["theorem1"]["margin_min"], 4) == 0.0003
    assert r["theorem2"]["holds"] and r["theorem2"]["max_expansions"] == 6
    assert r["bisimulation_certified"] is True


@pytest.mark.e2e
def test_vehicle_certificate_is_refused():
    r = dq.conditions(dq.load_spec(SPECS / "vehicle_patrol.toml"))
    assert r.certificate.proven is False and r.bisimulation_certified is False
    r = r.to_dict()  # the JSON form `dqverify conditions --json` prints
    assert r["certificate"]["proven"] is False and r["bisimulation_certified"] is False
    ce = r["certificate"]["counterexample"]  # README: measure 0.53 >= 0 at x = (5, 5, 0)
    assert ce["x"] == [5.0, 5.0, 0.0] and round(ce["measure"], 2) == 0.53


@pytest.mark.e2e
@pytest.mark.parametrize("spec,states,uniform,rc", [
    ("integrator_patrol_zoom", 8833, 71289, 0),
    ("contracting_reach_log", 1521, 567009, 0),
    ("integrator_patrol_dynamic", 13431, 40401, 0),
    ("vehicle_open_track", 69870, 714070, 0),  # the bicycle vehicle, sound semantics, 10.2x
])
def test_dynamic_spec_sizes(tmp_path, spec, states, uniform, rc):
    if spec == "contracting_reach_log":
        pytest.importorskip("dqverify_logquantizer")
    p = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(SPECS / f"{spec}.toml"),
                        "--out", str(tmp_path), "-q"], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == rc, p.stderr[-2000:]
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["states"] == states and rep["uniform_states"] == uniform
