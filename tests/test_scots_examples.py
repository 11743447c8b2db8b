"""SCOTS v0.2's examples as specs, checked against an independent count of SCOTS's transitions.

``tests/oracles/scots_count.py`` was written from REFERENCE.md's description of SCOTS's
semantics alone (its own RK4, grids and integer rule in numpy, the systems typed in from the
reference, not read from the spec files): the transition and enabled-pair counts of dqverify's
abstraction must equal it. The aircraft (8.1 million cells, 4.7 billion transitions) runs under
``-m slow``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import dqverify as dq
from dqverify.cli import main

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"


def _oracle():
    spec = importlib.util.spec_from_file_location("scots_count",
                                                  ROOT / "tests" / "oracles" / "scots_count.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _abstraction(name):
    return dq.solve(dq.load_spec(SPECS / f"{name}.toml"), simulate=False).report


def test_dcdc_safety_matches_oracle():
    o = _oracle().dcdc_problem().count()
    rep = _abstraction("dcdc_safety")
    assert (rep["transitions"], rep["enabled_pairs"]) == (o.transitions, o.enabled_pairs)
    assert rep["transitions"] == 3_782_927


def test_dcdc_recurrence_matches_oracle_and_is_pinned():
    """SCOTS's dcdc_bdd_recurrence: its larger box and η = 20/4000; the oracle's DC-DC system on
    that grid; the domain (both targets visited infinitely often) is pinned."""
    mod = _oracle()
    prob = dataclasses.replace(mod.dcdc_problem(), lb=np.array([0.649, 4.949]),
                               ub=np.array([1.65, 5.95]), eta=np.array([0.005, 0.005]),
                               z=np.array([0.005, 0.005]) / 1e10)
    o = prob.count()
    rep = _abstraction("dcdc_recurrence")
    assert (rep["transitions"], rep["enabled_pairs"]) == (o.transitions, o.enabled_pairs)
    assert rep["states"] == 201 * 201
    assert (rep["transitions"], rep["domain_size"]) == (291_068, 37_816)


@pytest.mark.slow
def test_vehicle_matches_oracle():
    o = _oracle().vehicle_problem().count()
    rep = _abstraction("vehicle_reach_avoid")
    assert (rep["transitions"], rep["enabled_pairs"]) == (o.transitions, o.enabled_pairs)


@pytest.mark.slow
def test_aircraft_landing_exactly(tmp_path):
    """SCOTS's aircraft: the transition count of SCOTS's semantics (the oracle), a winning
    initial state and the closed loop landing on the real dynamics (10 RK4 substeps)."""
    o = _oracle().aircraft_problem().count()
    assert main(["verify", str(SPECS / "aircraft_landing.toml"), "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["states"] == 362 * 67 * 335 == o.cells
    assert (rep["transitions"], rep["enabled_pairs"]) == (o.transitions, o.enabled_pairs)
    assert rep["transitions"] == 4_689_263_004
    sim = rep["simulation"]
    assert sim["reached_goal"] and sim["ok"] and sim["abstraction_consistent"]
    v, gam, h = sim["final_state"]
    assert 63 <= v <= 75 and -0.0524 <= gam <= 0 and 0 <= h <= 2.5 and v * np.sin(gam) >= -0.91
