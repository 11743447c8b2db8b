"""Distributed runs (dqverify.distributed) give exactly the in-process results.

* the fixed points (reach with pair restrictions, safety with sure cells, recurrence, all with
  and without a response monitor, pairs_inside) on random box games dealt to the actors of a
  LocalCluster by random tile ranges, against the in-process run on the same game;
* whole specs through the command line on ``--scheduler local:2`` (worker processes) and on a
  ``dask scheduler`` with two ``dask worker`` processes started here: report (without
  timings) and controller bytes identical to the in-process run;
* bad scheduler values exit 2 naming the key or option.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

distributed = pytest.importorskip("distributed")

from dqverify.distributed import Cluster, distribute_boxes  # noqa: E402
from dqverify.abstractions.tiles import tile_ranges  # noqa: E402
from dqverify.games.fixpoints import (Monitor, pairs_inside, reach, recurrence,  # noqa: E402
                                      safety)
from dqverify.testing import box_games  # noqa: E402

#: every test here starts a dask cluster and solves on it (the e2e marker: docs/testing.md)
pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent
VOLATILE = ("timings", "peak_memory_mb", "execution", "seconds", "files", "solve_s", "build_s")


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes (one thread each), shared by the game tests."""
    lc = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=40)
    client = distributed.Client(lc)
    try:
        yield Cluster(None, client=client)
    finally:
        client.close()
        lc.close()


def _monitor(masks, N, responses):
    """The response monitor of G (a -> F b) (and of G (t1 -> F t2) when responses == 2)."""
    from dqverify.games.synthesize import response_monitor
    from dqverify.games.formula import Atom
    pairs = [(Atom("a"), Atom("b")), (Atom("t1"), Atom("t2"))][:responses]
    return response_monitor(pairs, lambda f: _lab(f, masks), N)


def _lab(f, masks):
    from dqverify.games.formula import Atom, Not
    if isinstance(f, Atom):
        return masks[f.name]
    if isinstance(f, Not):
        return ~_lab(f.arg, masks)
    raise AssertionError(f)


def _split(draw, N):
    cuts = sorted(set(draw(st.lists(st.integers(1, max(1, N - 1)), max_size=4))))
    cuts = [c for c in cuts if 0 < c < N]
    edges = [0] + cuts + [N]
    return [(a, b) for a, b in zip(edges, edges[1:])]


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(game=box_games(max_cells=120), data=st.data())
def test_fixed_points_on_actors_equal_in_process(cluster, game, data):
    tb, masks = game
    N, M = tb.n_cells, tb.n_inputs
    ranges = _split(data.draw, N)
    rb = distribute_boxes(tb, cluster, ranges)
    try:
        responses = data.draw(st.integers(0, 2), label="responses")
        mon = _monitor(masks, N, responses) if responses else None
        Q = 1 if mon is None else mon.Q
        shape = (N,) if mon is None else (Q, N)
        lift = (lambda a: a) if mon is None else (lambda a: np.broadcast_to(a, (Q, N)).copy())
        target, safe = lift(masks["t1"]), lift(~masks["b"])
        rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 16), label="seed"))
        pair_ok = rng.random(shape[:-1] + (N * M,)) < 0.8
        sure = lift(masks["t2"] & ~masks["b"])

        a, b = reach(tb, target, domain=safe, pair_ok=pair_ok, monitor=mon), \
            reach(rb, target, domain=safe, pair_ok=pair_ok, monitor=mon)
        assert np.array_equal(a.value, b.value) and np.array_equal(a.choice, b.choice)
        assert np.array_equal(a.allowed, b.allowed)

        a, b = safety(tb, safe, sure=sure, monitor=mon), safety(rb, safe, sure=sure, monitor=mon)
        assert np.array_equal(a.winning, b.winning) and np.array_equal(a.good, b.good)

        Z = lift(masks["a"] | masks["t1"])
        assert np.array_equal(pairs_inside(tb, Z, mon), pairs_inside(rb, Z, mon))

        tg = [lift(masks["t1"]), lift(masks["t2"])]
        a = recurrence(tb, tg, safe, monitor=mon)
        b = recurrence(rb, tg, safe, monitor=mon)
        assert np.array_equal(a.Z, b.Z) and a.iterations == b.iterations
        assert np.array_equal(a.exit_ok, b.exit_ok)
        for ra, rb_ in zip(a.modes, b.modes):
            assert np.array_equal(ra.value, rb_.value) and np.array_equal(ra.choice, rb_.choice)
    finally:
        rb.remote.close()


def test_a_missing_tile_is_noticed(cluster):
    """Mutation check of the comparison above: actors that hold only some of the cells give a
    different (smaller) winning set on a game where every cell needs its own pairs."""
    from dqverify.abstractions.grid import UniformGrid
    from dqverify.abstractions.uniform import TransitionBoxes
    g = UniformGrid(np.zeros(1), np.ones(1), np.array([8]), (False,))
    lo = np.maximum(np.arange(8) - 1, 0).astype(np.int16)[:, None]  # cell i -> i - 1
    tb = TransitionBoxes(g, np.zeros((1, 1)), lo, lo.copy(), np.zeros(8, bool), 8)
    target = np.zeros(8, bool)
    target[0] = True
    full = reach(tb, target)
    assert (full.value == np.arange(8)).all()
    rb = distribute_boxes(tb, cluster, [(0, 4)])  # cells 4..7 are held by nobody
    try:
        part = reach(rb, target)
    finally:
        rb.remote.close()
    assert not np.array_equal(part.value, full.value)


def _verify(spec, out, *flags, env=None):
    r = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out", str(out),
                        "-q", *flags], capture_output=True, text=True, env=env, timeout=600)
    return r


def _strip(d):
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in VOLATILE}
    if isinstance(d, list):
        return [_strip(x) for x in d]
    return d


def _same_run(tmp_path, spec, where, tag, sampled=False):
    """The spec in memory and on dask, under its own settings (the default "proven" builds
    the flow pipes on the workers; ``sampled``: the spec made "sampled"): the same report and
    controller bytes."""
    src = ROOT / "specs" / spec
    if sampled:
        text = src.read_text().replace("[specification]\n",
                                       '[specification]\nbetween_samples = "sampled"\n')
        src = tmp_path / spec
        src.write_text(text)
    a = _verify(src, tmp_path / f"{tag}_mem")
    b = _verify(src, tmp_path / f"{tag}_dask", "--scheduler", where)
    assert a.returncode == b.returncode, b.stderr[-2000:]
    ra = json.loads((tmp_path / f"{tag}_mem" / "report.json").read_text())
    rb = json.loads((tmp_path / f"{tag}_dask" / "report.json").read_text())
    assert rb["execution"]["mode"] == "dask" and rb["execution"]["workers"] == 2
    assert rb["execution"]["tiles"] >= 2
    assert _strip(ra) == _strip(rb)
    ca = (tmp_path / f"{tag}_mem" / "controller.npz").read_bytes()
    cb = (tmp_path / f"{tag}_dask" / "controller.npz").read_bytes()
    assert ca == cb
    return rb


@pytest.mark.parametrize("spec", ["vehicle_reach_avoid.toml", "unicycle_reach.toml",
                                  "contracting_reach_bisim.toml",
                                  pytest.param("dcdc_recurrence.toml", marks=pytest.mark.slow),
                                  pytest.param("dcdc_safety.toml", marks=pytest.mark.slow)])
def test_reference_specs_on_a_local_cluster(tmp_path, spec):
    rep = _same_run(tmp_path, spec, "local:2", "local")
    assert rep["execution"]["scheduler"] == "local:2"


@pytest.fixture(scope="module")
def scheduler_and_workers(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes on this machine."""
    folder = tmp_path_factory.mktemp("dask")
    sched_file = folder / "scheduler.json"
    bindir = Path(sys.executable).parent
    exe = shutil.which("dask", path=str(bindir)) or shutil.which("dask")
    if exe is None:
        pytest.skip("the dask command is not installed")
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    procs = [subprocess.Popen([exe, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        t0 = time.time()
        while not sched_file.exists() or not sched_file.read_text().strip():
            if time.time() - t0 > 60:
                pytest.fail("the dask scheduler did not start")
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for k in range(2):
            procs.append(subprocess.Popen([exe, "worker", "--scheduler-file", str(sched_file),
                                           "--nthreads", "1", "--no-dashboard", "--name",
                                           f"w{k}", "--local-directory", str(folder / f"w{k}")],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          env=env))
        with distributed.Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs[::-1]:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.parametrize("spec", ["dcdc_safety.toml",
                                  pytest.param("vehicle_patrol_uniform.toml",
                                               marks=pytest.mark.slow)])
def test_reference_specs_on_scheduler_and_worker_processes(tmp_path, spec,
                                                           scheduler_and_workers):
    rep = _same_run(tmp_path, spec, scheduler_and_workers, "tcp")
    assert rep["execution"]["scheduler"] == scheduler_and_workers


@pytest.mark.parametrize("value", ["local:0", "local:x", "remote", "tcp://", "local:99999"])
def test_bad_scheduler_option_exits_2(tmp_path, value):
    r = _verify(ROOT / "specs" / "dcdc_safety.toml", tmp_path / "o", "--scheduler", value)
    assert r.returncode == 2
    assert "--scheduler" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("value", ['"local:0"', "2", '"http://x:1"'])
def test_bad_scheduler_key_exits_2(tmp_path, value):
    text = (ROOT / "specs" / "dcdc_safety.toml").read_text()
    spec = tmp_path / "s.toml"
    spec.write_text(text + f"\n[execution]\nscheduler = {value}\n")
    r = _verify(spec, tmp_path / "o")
    assert r.returncode == 2, r.stderr
    assert "[execution.scheduler]" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("spec", ["integrator_ordering.toml", "glb_discrete.toml"])
def test_automaton_specs_on_a_local_cluster(tmp_path, spec):
    """Formulas solved through their automaton (Zielonka by sweeps, the boxes on the workers):
    the in-process report and controller bytes. integrator_ordering's ``!b U a`` reads the
    letters between samples, which dask workers do not record: compared at the samples (the
    default on dask, below)."""
    rep = _same_run(tmp_path, spec, "local:2", "local", sampled=spec == "integrator_ordering.toml")
    assert rep["automaton"]["product"]["route"] == "parity automaton, boxes on the fly"
    assert rep["controller_check"]["holds"] and rep["model_check"]["holds"]


def test_the_letters_route_on_dask_falls_back(tmp_path):
    """The letters between samples are recorded per pair in this process, not on dask
    workers: the default falls back to "sampled" with the reason in the report; an explicit
    "proven" is exit 2 naming the key."""
    src = ROOT / "specs" / "integrator_ordering.toml"
    r = _verify(src, tmp_path / "d", "--scheduler", "local:1")
    assert r.returncode == 0, r.stderr[-2000:]
    bs = json.loads((tmp_path / "d" / "report.json").read_text())["between_samples"]
    assert bs["guarantee"] == "sampled" and "dask workers" in bs["rule"]
    spec = tmp_path / "p.toml"
    spec.write_text(src.read_text().replace("[specification]\n",
                                            '[specification]\nbetween_samples = "proven"\n'))
    r = _verify(spec, tmp_path / "e", "--scheduler", "local:1")
    assert r.returncode == 2 and "[specification.between_samples]" in r.stderr


def test_automaton_past_the_sweeps_priorities_is_refused(tmp_path, monkeypatch, capsys):
    import dqverify.pipeline as pl
    from dqverify.cli import main
    monkeypatch.setattr(pl, "MAX_SWEEP_PRIORITIES", 1)  # integrator_ordering has 2
    spec = tmp_path / "s.toml"
    spec.write_text((ROOT / "specs" / "integrator_ordering.toml").read_text()
                    + '\n[execution]\nrepresentation = "boxes"\n')
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q", "--scheduler",
                 "local:1"]) == 2
    err = capsys.readouterr().err
    assert "[specification.formula]" in err and "distributed" in err


def test_dynamic_abstraction_is_refused_with_exit_2(tmp_path):
    r = _verify(ROOT / "specs" / "integrator_patrol_zoom.toml", tmp_path / "o", "--scheduler",
                "local:1")
    assert r.returncode == 2 and "uniform abstraction only" in r.stderr


def test_a_problem_changed_after_parsing_is_refused():
    """Workers rebuild the problem from the spec's TOML: a Problem edited in Python afterwards
    would be solved as the spec says, so the run stops instead (fingerprint check)."""
    import dataclasses
    from dqverify.errors import DQVerifyError
    from dqverify.io.spec import load_spec
    from dqverify.pipeline import solve
    p = load_spec(ROOT / "specs" / "dcdc_safety.toml")
    p = dataclasses.replace(p, state_eta=p.state_eta * 2, scheduler=("local", 1))
    with pytest.raises(DQVerifyError, match="differs from the client"):
        solve(p)


def test_check_says_where_it_would_run(tmp_path):
    """``dqverify check`` starts no cluster: it says where the run would go, and refuses what
    verify would refuse."""
    spec = tmp_path / "s.toml"
    spec.write_text((ROOT / "specs" / "dcdc_safety.toml").read_text()
                    + '\n[execution]\nscheduler = "local:3"\n')
    r = subprocess.run([sys.executable, "-m", "dqverify", "check", str(spec)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "a local cluster of 3 workers" in r.stdout
    spec.write_text((ROOT / "specs" / "integrator_ordering.toml").read_text()
                    + '\n[execution]\nscheduler = "local"\n')
    r = subprocess.run([sys.executable, "-m", "dqverify", "check", str(spec)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "a local cluster of 2 workers" in r.stdout  # by sweeps
    spec.write_text((ROOT / "specs" / "integrator_patrol_zoom.toml").read_text()
                    + '\n[execution]\nscheduler = "local"\n')
    r = subprocess.run([sys.executable, "-m", "dqverify", "check", str(spec)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "[execution.scheduler]" in r.stderr


def test_api_solution_of_a_distributed_run(tmp_path):
    """Through the Python API: the solution of a distributed run simulates from another state
    (the controller's chosen pairs are kept) and refuses what needs the whole abstraction."""
    import dataclasses
    import dqverify as dq
    from dqverify.errors import DQVerifyError
    p = dq.load_spec(ROOT / "specs" / "contracting_reach_bisim.toml")
    ref = dq.solve(p)
    sol = dq.solve(dataclasses.replace(p, scheduler=("local", 2)))
    assert sol.verdict == ref.verdict == "holds"
    assert sol.report["execution"]["mode"] == "dask"
    x0 = np.asarray(p.initial, float) * 0.5
    a, b = ref.simulate(x0, steps=30), sol.simulate(x0, steps=30)
    assert np.array_equal(a.states, b.states) and a.ok == b.ok
    with pytest.raises(DQVerifyError):
        sol.to_networkx()


def test_automaton_sweeps_on_actors_equal_in_process(cluster):
    """Zielonka's sweeps and the safety automaton's sweeps with the boxes on the actors (random
    tile ranges): the in-process winning regions and controllers, entry for entry."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_parity_sweeps import _random_game
    from dqverify.games.dpa import DPA
    from dqverify.games.onthefly import (is_safety_automaton, solve_parity_product,
                                         solve_safety_product)
    for seed in range(8):
        tb, dpa, inner, outer = _random_game(seed, periodic=seed % 2 == 1)
        rng = np.random.default_rng(seed)
        N = tb.n_cells
        cuts = sorted(set(int(x) for x in rng.integers(1, N, 3)))
        edges = [0] + cuts + [N]
        rb = distribute_boxes(tb, cluster, list(zip(edges, edges[1:])))
        try:
            a, *_ = solve_parity_product(tb, dpa, inner, outer)
            b, *_ = solve_parity_product(rb, dpa, inner, outer)
            assert np.array_equal(a.win_post, b.win_post) and np.array_equal(a.choice, b.choice)
            assert a.stats["levels"] == b.stats["levels"]
            # a safety automaton: a rejecting sink (priority 1) and even states elsewhere
            Q = dpa.n_states + 1
            delta = np.vstack([np.where(rng.random(dpa.delta.shape) < 0.3, Q - 1, dpa.delta),
                               np.full((1, 4), Q - 1)])
            safe = DPA(("a", "b"), delta, np.array([0] * (Q - 1) + [1]))
            assert is_safety_automaton(safe)
            a, *_ = solve_safety_product(tb, safe, inner, outer)
            b, *_ = solve_safety_product(rb, safe, inner, outer)
            assert np.array_equal(a.win_post, b.win_post) and np.array_equal(a.choice, b.choice)
        finally:
            rb.remote.close()
