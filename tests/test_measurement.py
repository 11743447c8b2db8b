"""Measurement errors with SCOTS v0.2's semantics (``[abstraction] measurement_error``).

Growth bound from r₀ = η/2 + z, successor boxes post ± (r + z), labels on cells widened by
z, and a simulation whose controller sees x̃ = x + e with |e| ≤ z (seeded, in
trajectory.csv). The successor boxes are checked against casadi's own RK4 post (an
independent path) and SCOTS's integer rule.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import dqverify as dq
from dqverify.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parent))
from corpus import BASE  # noqa: E402

Z = [0.03, 0.02]
# the goal reaches past the cell edges: with z > 0 a cell flush with the set's boundary is no
# longer surely inside (every state measured in it must be in the set)
AUTO_Z = BASE.replace("[abstraction]", f"[abstraction]\nmeasurement_error = {Z}").replace(
    'boxes = [[[3.5, 4.0], "any"]]', 'boxes = [[[3.25, 4.0], "any"]]').replace(
    "initial = [0.3, 0.0]", "initial = [1.4, -0.6]")
WITH_Z = AUTO_Z + '[growth_bound]\nkind = "map"\n[growth_bound.expressions]\nr_p = "r_p"\n' \
    'r_q = "r_q"\n'


def test_boxes_follow_scots_rule_with_z():
    """Every enabled box is SCOTS's, widened by the proven RK4 error when the post is
    validated (the flow pipes, which disable pairs, are off: "sampled")."""
    p = dq.problem_from_toml(WITH_Z.replace(
        "[specification]\n", '[specification]\nbetween_samples = "sampled"\n'))
    sol = dq.solve(p, simulate=False)
    b, g = sol.boxes, sol.grid
    z = np.array(Z)
    r = g.eta / 2 + z  # the map r(τ) = r₀
    e = sol.post.bound if sol.post is not None else 0.0  # the proven RK4 error (validated)
    F = p.system.post_function(p.tau, p.substeps)
    rng = np.random.default_rng(0)
    checked = 0
    for i in rng.choice(g.size, 60, replace=False):
        for j in range(b.n_inputs):
            y = np.asarray(F(g.centres([i])[0], sol.inputs[j])).ravel()
            left, right = y - r - z - e, y + r + z + e
            pair = i * b.n_inputs + j
            if b.excluded[i]:
                assert b.lo[pair, 0] < 0
                continue
            inside = np.all(left > g.first - g.eta / 2) and np.all(right < g.last + g.eta / 2)
            assert (b.lo[pair, 0] >= 0) == inside, (i, j)
            if inside:
                lo = np.trunc((left - g.first + g.eta / 2) / g.eta).astype(int)
                hi = np.trunc((right - g.first + g.eta / 2) / g.eta).astype(int)
                assert np.array_equal(b.lo[pair], lo) and np.array_equal(b.hi[pair], hi)
                checked += 1
    assert checked > 50


def test_labels_widen_by_z():
    p0 = dq.problem_from_toml(BASE)
    p1 = dq.problem_from_toml(WITH_Z.replace(str(Z), "[0.25, 0.25]"))
    s0, s1 = dq.solve(p0, simulate=False), dq.solve(p1, simulate=False)
    for name in ("goal", "wall"):
        assert (s1.inner[name] <= s0.inner[name]).all()     # fewer cells surely inside
        assert (s1.outer[name] >= s0.outer[name]).all()     # more cells may touch
    assert s1.inner["goal"].sum() < s0.inner["goal"].sum()
    assert s1.outer["wall"].sum() > s0.outer["wall"].sum()
    assert s1.report["measurement_error"] == [0.25, 0.25]
    assert s0.report["measurement_error"] is None


def test_simulation_measures_within_z(tmp_path):
    (tmp_path / "s.toml").write_text(AUTO_Z)
    rc = main(["verify", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "-q"])
    assert rc == 0
    rows = list(csv.DictReader((tmp_path / "o" / "trajectory.csv").open()))
    real = np.array([[float(r["p"]), float(r["q"])] for r in rows])
    meas = np.array([[float(r["measured_p"]), float(r["measured_q"])] for r in rows])
    err = np.abs(meas - real)
    assert (err <= np.array(Z) + 1e-12).all() and err.max() > 0
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["simulation"]["ok"] and rep["simulation"]["abstraction_consistent"]


@pytest.mark.parametrize("bad, key", [
    ("measurement_error = [-0.1, 0.0]", "abstraction.measurement_error"),
    ("measurement_error = [0.1]", "abstraction.measurement_error"),
    ('measurement_error = [0.1, 0.1]\nsemantics = "bisimulation"', "abstraction.measurement_error"),
])
def test_measurement_error_validation(bad, key, tmp_path, capsys):
    (tmp_path / "s.toml").write_text(BASE.replace("[abstraction]", f"[abstraction]\n{bad}"))
    rc = main(["check", str(tmp_path / "s.toml")])
    assert rc == 2 and f"[{key}" in capsys.readouterr().err
