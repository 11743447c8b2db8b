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
                                  "glb_discrete", "quadrotor4d", "vehicle_open_track"])
def test_estimate_bounds_the_peak(tmp_path, name):
    """With warm kernel caches: the first run on a machine also holds numba/LLVM's compiler
    (dcdc_safety: 504 MB with empty caches, 241 MB warm), which the estimate does not count
    (docs/performance.md). A dynamic spec (vehicle_open_track, whose peak is the assembly of
    its rows) has only the run's own estimate."""
    p = dq.load_spec(SPECS / f"{name}.toml")
    if p.kind == "uniform":
        need, rep, _ = run_estimate(p, p.state_grid())
    else:
        need, rep = None, "dynamic"
    assert rep == {"quadrotor4d": "factored", "vehicle_open_track": "dynamic"}.get(name, "boxes")
    cmd = [sys.executable, "-m", "dqverify", "verify", str(SPECS / f"{name}.toml"), "--out",
           str(tmp_path / "o"), "-q"] + (["--max-memory", "12GB"] if rep == "factored" else [])
    subprocess.run(cmd, capture_output=True, text=True)  # warm the caches (compilation)
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    peak = report["peak_memory_mb"] * MB
    ex = report["execution"]
    if need is not None:  # the bound before the abstraction
        assert peak <= need, (name, need / MB, peak / MB)
    if rep == "dynamic":
        need = ex["memory_estimate_mb"] * MB
    elif rep == "boxes":  # the run's own estimate after the abstraction
        assert ex["memory_bound_mb"] == round(need / MB, 1)
        need = ex["memory_estimate_mb"] * MB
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


# ------------------------------------------------------ the estimate after the abstraction
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from dqverify.abstractions.grid import UniformGrid  # noqa: E402
from dqverify.abstractions.uniform import TransitionBoxes  # noqa: E402
from dqverify.games.fixpoints import predecessor_index  # noqa: E402
from dqverify.games.fixpoints.memory import synthesis_bytes  # noqa: E402
from dqverify.games.formula import classify, parse_formula  # noqa: E402
from dqverify.games.synthesize import synthesize  # noqa: E402

SHAPES = {"F t": "reach", "d U t": "until", "G s": "safety", "G s & F t": "reach_safe",
          "G F t & G F d": "recurrence", "G (d -> F t) & G F t": "recurrence",
          "F G s": "persistence"}


def _boxes(seed, npts=(24, 20, 18), M=6, width=3):
    """Random boxes of at most ``width`` cells per dimension on a 3-D grid, a tenth of the
    pairs disabled, and random sets t, s, d."""
    rng = np.random.default_rng(seed)
    n = len(npts)
    g = UniformGrid(np.zeros(n), np.ones(n), np.array(npts), (False,) * n)
    N = g.size
    lo = np.empty((N * M, n), np.int16)
    hi = np.empty((N * M, n), np.int16)
    for k in range(n):
        lo[:, k] = rng.integers(0, npts[k] - width + 1, N * M)
        hi[:, k] = lo[:, k] + rng.integers(0, width, N * M)
    lo[rng.random(N * M) < 0.1, 0] = -1
    tb = TransitionBoxes(g, np.zeros((M, 1)), lo, hi, np.zeros(N, bool))
    masks = {"t": rng.random(N) < 0.05, "s": rng.random(N) < 0.97, "d": rng.random(N) < 0.9}
    return tb, masks


def _allocated(formula, tb, masks, idx):
    """Peak bytes allocated while ``formula`` is synthesized (tracemalloc sees numpy's
    buffers, and the arrays numba kernels make too). A first call loads the kernels (whose
    loading allocates too), untraced."""
    task = classify(parse_formula(formula))
    synthesize(task, tb, masks, masks, index=idx)
    tracemalloc.start()
    try:
        synthesize(task, tb, masks, masks, index=idx)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("config", [{}, {"npts": (300,), "M": 3, "width": 8},
                                    {"npts": (10, 10, 10, 8), "M": 12, "width": 2}])
@pytest.mark.parametrize("formula", list(SHAPES))
def test_synthesis_layout_bounds_what_numpy_allocates(formula, config):
    """The guard's count after the abstraction (games.fixpoints.memory) against the allocations
    tracemalloc sees during the synthesis of each fixed shape."""
    tb, masks = _boxes(7, **config)
    task = classify(parse_formula(formula))
    assert task.kind == SHAPES[formula]
    idx = predecessor_index(tb)
    Q = 2 ** len(task.responses) if task.kind == "recurrence" else 1
    modes = len(task.targets) + len(task.responses) if task.kind == "recurrence" else 1
    need = synthesis_bytes(idx, tb.n_cells * tb.n_inputs, task.kind, tb.n_cells,
                           monitor_states=Q, modes=modes)
    got = _allocated(formula, tb, masks, idx)
    assert got <= need, (formula, got, need)


def test_synthesis_layout_fires_on_a_wrong_shape():
    """Fault injection: counted as a plain safety game, a response recurrence's allocations
    (two monitor states, three attractors kept) exceed the count."""
    tb, masks = _boxes(2, npts=(60, 50, 40))
    idx = predecessor_index(tb)
    formula = "G (d -> F t) & G F t"
    got = _allocated(formula, tb, masks, idx)
    assert got > synthesis_bytes(idx, tb.n_cells * tb.n_inputs, "safety", tb.n_cells)


def test_second_guard_refuses_before_the_synthesis(tmp_path, monkeypatch):
    """The guard's look after the abstraction refuses (exit 2, naming the enabled pairs) a
    synthesis its count puts above the limit, although the bound before the abstraction
    passed."""
    import dqverify.pipeline as pl
    from dqverify.cli import main
    monkeypatch.setattr(pl, "synthesis_bytes", lambda *a, **k: 10 ** 13)
    rc = main(["verify", str(SPECS / "dcdc_safety.toml"), "--out", str(tmp_path / "o"), "-q",
               "--max-memory", "20GB"])
    assert rc == 2


def _explicit(seed, N=3000, M=5, succ=6):
    """A random explicit model (CSR rows, up to ``succ`` successors per pair, a tenth of the
    pairs disabled) and random sets."""
    from dqverify.abstractions.explicit import ExplicitModel
    rng = np.random.default_rng(seed)
    P = N * M
    counts = rng.integers(1, succ + 1, P)
    counts[rng.random(P) < 0.1] = 0
    off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    rows = rng.integers(0, N, int(off[-1])).astype(np.int32)
    model = ExplicitModel(N, np.zeros((M, 1)), off, rows, np.zeros(N, bool))
    masks = {"t": rng.random(N) < 0.05, "s": rng.random(N) < 0.97, "d": rng.random(N) < 0.9}
    return model, masks


@pytest.mark.parametrize("formula", [f for f in SHAPES if "->" not in f])
def test_explicit_layout_bounds_what_numpy_allocates(formula):
    """The dynamic route's count (explicit models: the inverse CSR, int32 counters per pair)
    against tracemalloc during each fixed shape (no response monitors on explicit models)."""
    from dqverify.games.fixpoints.memory import explicit_synthesis_bytes
    model, masks = _explicit(3)
    task = classify(parse_formula(formula))
    modes = len(task.targets) if task.kind == "recurrence" else 1
    got = _allocated(formula, model, masks, None)
    assert got <= explicit_synthesis_bytes(model, task.kind, modes=modes), formula
