"""Tiled runs (dqverify.abstractions.tiles) give exactly the in-memory results.

* fixed points on random box games (dqverify.testing.box_games), split into random tiles,
  against the in-memory run and against a brute-force value iteration written here (it
  enumerates boxes by itself and shares no code with dqverify.games.fixpoints);
* whole specs: the controller file of a tiled run is byte for byte the in-memory one, with
  tiles asked for ([execution] tile_cells) and with tiles forced by a memory budget;
* what a tiled run refuses (exit 2, naming the key).
"""

import dataclasses
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dqverify.abstractions.tiles import Spill, TilePlan, tile_ranges
from dqverify.games.fixpoints import (Monitor, pairs_inside, predecessor_index, reach,
                                      recurrence, safety)
from dqverify.testing import box_games

ROOT = Path(__file__).resolve().parent.parent


def tiled(tb, cells):
    return dataclasses.replace(tb, tiles=TilePlan(tile_ranges(tb.n_cells, cells), Spill()))


def successor_lists(tb):
    """Successor cell ids of every pair (None: disabled), by plain enumeration."""
    g, M = tb.grid, tb.n_inputs
    out = []
    for p in range(tb.n_cells * M):
        if tb.lo[p, 0] < 0:
            out.append(None)
            continue
        axes = [[v % g.npts[k] for v in range(tb.lo[p, k], tb.hi[p, k] + 1)] for k in range(g.n)]
        out.append(sorted(sum(int(c) * int(s) for c, s in zip(cell, g.strides))
                          for cell in itertools.product(*axes)))
    return out


def brute_reach(succ, N, M, target, domain):
    """v(i) = 0 on the target, else 1 + min over enabled inputs of the largest successor value
    (cells of ``domain`` only), by value iteration to the fixed point; -1: not winning."""
    INF = 10 ** 9
    v = np.where(target, 0, INF)
    while True:
        w = v.copy()
        for i in range(N):
            if target[i] or not domain[i]:
                continue
            best = INF
            for j in range(M):
                s = succ[i * M + j]
                if s is not None:
                    best = min(best, 1 + max(v[c] for c in s))
            w[i] = min(w[i], best)
        if np.array_equal(w, v):
            return np.where(v >= INF, -1, v)
        v = w


@pytest.mark.e2e
@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_tiled_fixed_points_equal_in_memory_and_brute_force(data):
    tb, masks = data.draw(box_games(max_cells=120))
    N, M = tb.n_cells, tb.n_inputs
    cells = data.draw(st.integers(1, N), label="tile cells")
    tt = tiled(tb, cells)
    target, domain = masks["t1"], ~masks["b"]
    r1 = reach(tb, target, domain=domain)
    r2 = reach(tt, target, domain=domain, index=predecessor_index(tt))
    for a, b in ((r1.value, r2.value), (r1.choice, r2.choice), (r1.allowed, r2.allowed)):
        assert np.array_equal(a, b)
    succ = successor_lists(tb)
    assert np.array_equal(r1.value, brute_reach(succ, N, M, target, domain))
    # the permissive table: exactly the enabled inputs whose successors all have smaller values
    for p in range(N * M):
        i = p // M
        ok = (succ[p] is not None and r1.value[i] > 0
              and all(0 <= r1.value[c] < r1.value[i] for c in succ[p]))
        assert bool(r1.allowed[p]) == ok
    s1 = safety(tb, ~masks["a"], sure=masks["t2"] & ~masks["a"])
    s2 = safety(tt, ~masks["a"], sure=masks["t2"] & ~masks["a"])
    assert np.array_equal(s1.winning, s2.winning) and np.array_equal(s1.good, s2.good)
    assert np.array_equal(pairs_inside(tb, s1.winning), pairs_inside(tt, s1.winning))
    # a two-state monitor (a response bit), as response formulas use
    lab = masks["a"].astype(np.int64) + 2 * masks["t2"].astype(np.int64)
    delta = np.array([[0, 1, 0, 0], [1, 1, 0, 0]], np.int64)
    mon = Monitor(delta, lab, 0)
    t2 = np.stack([masks["t1"], np.zeros(N, bool)])
    m1 = reach(tb, t2, monitor=mon)
    m2 = reach(tt, t2, monitor=mon)
    assert np.array_equal(m1.value, m2.value) and np.array_equal(m1.allowed, m2.allowed)
    g1 = recurrence(tb, [masks["t1"], masks["t2"]], ~masks["b"])
    g2 = recurrence(tt, [masks["t1"], masks["t2"]], ~masks["b"], index=predecessor_index(tt))
    assert np.array_equal(g1.Z, g2.Z)


def _verify(spec, out, *flags):
    r = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out", str(out),
                        *flags], capture_output=True, text=True, timeout=600)
    return r


def _with_execution(src: Path, dst: Path, lines: str) -> Path:
    dst.write_text(src.read_text() + "\n[execution]\n" + lines + "\n")
    return dst


@pytest.mark.e2e
@pytest.mark.parametrize("spec,cells", [("vehicle_reach_avoid", 9000),
                                        ("dcdc_safety", 70000),
                                        ("dcdc_recurrence", 5000),
                                        ("vehicle_patrol_uniform", 20000)])
def test_tiled_spec_gives_the_same_controller_bytes(tmp_path, spec, cells):
    src = ROOT / "specs" / f"{spec}.toml"  # the default "proven" runs in tiles too
    a = _verify(src, tmp_path / "mem")
    b = _verify(_with_execution(src, tmp_path / "t.toml", f"tile_cells = {cells}"),
                tmp_path / "tiled")
    assert a.returncode == 0 and b.returncode == 0, b.stderr[-2000:]
    assert "tiles:" in b.stderr and "tiles:" not in a.stderr
    assert (tmp_path / "mem" / "controller.npz").read_bytes() == \
        (tmp_path / "tiled" / "controller.npz").read_bytes()
    ra = json.loads((tmp_path / "mem" / "report.json").read_text())
    rb = json.loads((tmp_path / "tiled" / "report.json").read_text())
    for k in ("states", "transitions", "domain", "verdict"):
        assert ra.get(k) == rb.get(k), k
    ra["between_samples"].pop("seconds", None)
    rb["between_samples"].pop("seconds", None)
    assert ra["between_samples"] == rb["between_samples"]


@pytest.mark.e2e
def test_budget_below_the_estimate_runs_tiled(tmp_path):
    src = ROOT / "specs" / "vehicle_reach_avoid.toml"
    a = _verify(src, tmp_path / "mem")
    b = _verify(src, tmp_path / "tiled", "--max-memory", "450MB")
    assert b.returncode == 0, b.stderr[-2000:]
    assert "tiles:" in b.stderr and "above the budget" in b.stderr
    assert (tmp_path / "mem" / "controller.npz").read_bytes() == \
        (tmp_path / "tiled" / "controller.npz").read_bytes()


def test_budget_too_small_even_for_tiles_is_refused(tmp_path):
    r = _verify(ROOT / "specs" / "vehicle_reach_avoid.toml", tmp_path / "o", "--max-memory",
                "100MB")
    assert r.returncode == 2
    assert "even when solved in tiles" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("lines,key", [("tile_cells = 0", "execution.tile_cells"),
                                       ("tile_cells = 1.5", "execution.tile_cells"),
                                       ('max_memory = "lots"', "execution.max_memory"),
                                       ("spill_dir = \"/etc\"", "execution.spill_dir")])
def test_bad_execution_keys_are_refused(tmp_path, lines, key):
    spec = _with_execution(ROOT / "specs" / "dcdc_safety.toml", tmp_path / "s.toml", lines)
    r = _verify(spec, tmp_path / "o")
    assert r.returncode == 2 and f"[{key}]" in r.stderr and "Traceback" not in r.stderr


def test_automaton_past_the_sweeps_priorities_is_not_tiled(tmp_path, monkeypatch, capsys):
    """Automata are solved in tiles by sweeps (tests/test_parity_sweeps.py); one with more
    priorities than the sweeps take needs the product in memory, and tiles refuse it."""
    import dqverify.pipeline as pl
    from dqverify.cli import main
    monkeypatch.setattr(pl, "MAX_SWEEP_PRIORITIES", 2)  # integrator_recharge has 3
    spec = _with_execution(ROOT / "specs" / "integrator_recharge.toml", tmp_path / "s.toml",
                           "tile_cells = 1000")
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "does not run tiled" in err and "[specification.formula]" in err


@pytest.mark.e2e
def test_spill_folder_is_removed(tmp_path):
    spill = tmp_path / "spill"
    spec = _with_execution(ROOT / "specs" / "dcdc_recurrence.toml", tmp_path / "s.toml",
                           "tile_cells = 5000")
    r = _verify(spec, tmp_path / "o", "--spill-dir", str(spill))
    assert r.returncode == 0, r.stderr[-2000:]
    assert spill.is_dir() and not any(spill.iterdir())
