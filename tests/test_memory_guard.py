"""The memory guard's estimate against the measured peak of real runs (subprocesses).

A guard that under-estimates lets a budget be exceeded; the issue's band (#24): peak ≤ estimate
≤ 1.3 × peak, or peak + 150 MB where the libraries' baseline dominates. benchmarks/
memory_guard.py prints the whole table (docs/performance.md, "The memory guard").
"""

import json
import subprocess
import sys

import pytest

import dqverify as dq
from dqverify.pipeline import run_estimate

from conftest import SPECS

MB = 2 ** 20


@pytest.mark.e2e
@pytest.mark.parametrize("name", ["dcdc_safety", "vehicle_reach_avoid", "vehicle_sequence",
                                  "glb_discrete", "quadrotor4d"])
def test_estimate_bounds_the_peak(tmp_path, name):
    """With warm kernel caches: the first run on a machine also holds numba/LLVM's compiler
    (dcdc_safety: 504 MB with empty caches, 241 MB warm), which the estimate does not count
    (docs/performance.md)."""
    p = dq.load_spec(SPECS / f"{name}.toml")
    need, rep, _ = run_estimate(p, p.state_grid())
    assert rep == ("factored" if name == "quadrotor4d" else "boxes")
    cmd = [sys.executable, "-m", "dqverify", "verify", str(SPECS / f"{name}.toml"), "--out",
           str(tmp_path / "o"), "-q"] + (["--max-memory", "12GB"] if rep == "factored" else [])
    subprocess.run(cmd, capture_output=True, text=True)  # warm the caches (compilation)
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    peak = json.loads((tmp_path / "o" / "report.json").read_text())["peak_memory_mb"] * MB
    assert peak <= need <= max(1.3 * peak, peak + 150 * MB), (name, need / MB, peak / MB)


def test_peak_is_the_programs_own_not_its_parents(tmp_path):
    """ru_maxrss survives exec: a child of a 700 MB process reported 700 MB as its peak (the
    memory-guard test failed in CI's 780 MB pytest workers). The report reads VmHWM."""
    import numpy as np
    big = np.ones(700 * MB // 8)  # resident in this process
    r = subprocess.run([sys.executable, "-m", "dqverify", "verify",
                        str(SPECS / "dcdc_safety.toml"), "--out", str(tmp_path / "o"), "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and big.sum() > 0
    peak = json.loads((tmp_path / "o" / "report.json").read_text())["peak_memory_mb"]
    assert peak < 600, peak
