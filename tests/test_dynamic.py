"""Dynamic quantization: quantizers, regions and choosers, guide paths, the dynamic model."""
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.cli import main
from dqverify.abstractions.dynamic import region_lattice
from dqverify.errors import DQVerifyError, InvalidQuantizer, InvalidRegion
from dqverify.abstractions.explicit import ExplicitModel
from dqverify.games.formula import classify, parse_formula
from dqverify.abstractions.guide import astar, rrt_star, segment_free
from dqverify.games.synthesize import synthesize
from dqverify.abstractions.quantizer import UniformQuantizer, ZoomQuantizer, check_conditions
from dqverify.abstractions.regions import (EventChooser, Region, check_chain, event_a, event_b, event_c,
                              update_mu)
from dqverify.abstractions.sets import Box, NamedSet
from dqverify.testing import small_games, verify_spec

SPECS = Path(__file__).resolve().parent.parent / "specs"
lam_st = st.lists(st.floats(0.05, 2.0), min_size=1, max_size=3)


@given(lam_st, st.integers(2, 20), st.floats(0.1, 5.0), st.data())
def test_zoom_quantizer_properties(lam, M, mu, data):
    q = UniformQuantizer(lam, M)
    Q = ZoomQuantizer(q, mu)
    lam = np.array(lam)
    n = len(lam)
    z = np.array([data.draw(st.floats(-(M + 0.5) * l * mu, (M + 0.5) * l * mu * (1 - 1e-9)))
                  for l in lam])[None]
    assert np.all(np.abs(z - Q(z)) <= lam * mu / 2 * (1 + 1e-9))  # error within the range
    assert np.allclose(Q(Q(z)), Q(z))  # idempotent
    big = np.array([[(M + 1.5) * lam[0] * mu] + [0.0] * (n - 1)])
    assert Q.saturated(big)[0] and not Q.saturated(np.zeros((1, n)))[0]
    assert abs(Q(big)[0, 0]) > (Q.range - Q.error)[0] - 1e-12  # condition (ii), zoomed


@given(lam_st, st.floats(0.2, 3.0), st.data())
@settings(max_examples=40)
def test_lattice_cells_cover_the_region(lam, mu, data):
    lam = np.array(lam)
    lo = np.array([data.draw(st.floats(-5, 5)) for _ in lam])
    hi = lo + np.array([data.draw(st.floats(0.01, 3)) for _ in lam])
    g = region_lattice(Region(lo, hi, mu, 1.0), lam)
    rng = np.random.default_rng(0)
    X = np.vstack([lo + rng.random((200, len(lam))) * (hi - lo), lo, hi])
    assert np.all(g.locate(X) >= 0)  # every point of S_i lies in a cell of [S_i]_mu
    pts = ZoomQuantizer(UniformQuantizer(lam, 10 ** 6), mu).lattice(lo, hi)
    assert len(pts) <= g.size  # the lattice points inside S_i are among the cells' centres


def test_paper_initial_region_has_80_states():
    L3 = 2 * np.pi / 35
    g = region_lattice(Region(np.array([0, 0, -4 * np.pi / 35]),
                              np.array([0.6, 0.6, 4 * np.pi / 35]), 1.0, 0.2), [0.2, 0.2, L3])
    assert g.size == 80


class _Broken:
    def __init__(self, which):
        self.range, self.error, self.dead_zone = np.array([1.0]), np.array([0.2]), np.array([0.1])
        self.which = which

    def levels(self, l):
        return np.array([0.0])

    def __call__(self, Z):
        Z = np.atleast_2d(Z)
        if self.which == "i":
            return np.zeros_like(Z)  # error |z| up to M
        if self.which == "ii":
            return np.where(np.abs(Z) > 1.0, 0.0, np.round(Z * 5) / 5)
        return np.where(np.abs(Z) < 0.05, 0.1, np.round(Z * 5) / 5)  # nonzero near 0


@pytest.mark.parametrize("which", ["i", "ii", "iii"])
def test_broken_quantizers_refused_with_condition(which):
    with pytest.raises(InvalidQuantizer, match=f"condition \\({which}\\)"):
        check_conditions(_Broken(which))
    with pytest.raises(InvalidQuantizer, match="M > error bound"):
        UniformQuantizer([0.5], 0)


def test_events_and_update_rules():
    r = Region(np.array([0.0, 0.0]), np.array([1.0, 1.0]), 1.0, 1.0)
    assert event_a(r, [0.95, 0.5], 0.1) == 1 and event_a(r, [0.5, 0.5], 0.1) == 0
    obs = NamedSet("o", (Box((0.9, 0.9), (2.0, 2.0)),))
    far = NamedSet("f", (Box((5.0, 5.0), (6.0, 6.0)),))
    assert event_b(r, [obs]) == 1 and event_b(r, [far]) == 0
    assert event_c(r, [far]) == 0
    assert update_mu(1.0, 1, 0, 0.5, 2.0) == 0.5 and update_mu(1.0, 0, 0, 0.5, 2.0) == 2.0
    with pytest.raises(InvalidRegion):
        update_mu(1.0, 0, 0, 1.5, 2.0)
    with pytest.raises(InvalidRegion):
        update_mu(1.0, 0, 0, 0.5, 0.5)


@given(st.lists(st.tuples(st.floats(1, 9), st.floats(1, 9)), min_size=2, max_size=5),
       st.floats(0.5, 1.0), st.floats(1.0, 1.3), st.booleans())
@settings(max_examples=40, deadline=None)
def test_event_chooser_chains(points, w_in, w_out, heading):
    path = np.array(points)
    if np.any(np.linalg.norm(np.diff(path, axis=0), axis=1) < 1e-3):
        return
    n = 3 if heading else 2
    lo = np.array([path[0][0] - 0.5, path[0][1] - 0.5] + ([-0.6] if heading else []))
    hi = lo + np.array([1.0, 1.0] + ([1.2] if heading else []))
    ch = EventChooser(lo, hi, 0.1, omega_in=w_in, omega_out=w_out,
                      heading_dim=2 if heading else None, step=0.02)
    obs = NamedSet("o", (Box((4.0, 4.0) + ((-10.0,) if heading else ()),
                             (5.0, 5.0) + ((10.0,) if heading else ())),))
    regs = ch.choose(path, [obs])
    check_chain(regs, ch.exits, 0.1)
    floor = float(np.max(2.5 * 0.1 / ((hi - lo) / 2)))
    for a, b in zip(regs, regs[1:]):  # rules (8)-(9), with the floor on mu
        expect = a.mu * (w_in if (a.events[1] or a.events[2]) else w_out)
        assert np.isclose(b.mu, max(expect, floor))
        assert len(b.lo) == n


def test_guide_paths_are_free_and_seeded():
    obstacles = [[[4.0, 6.0], [0.0, 7.0]]]
    a = rrt_star([1, 1], [9, 1], [0, 0], [10, 10], obstacles, seed=3, clearance=0.2)
    b = rrt_star([1, 1], [9, 1], [0, 0], [10, 10], obstacles, seed=3, clearance=0.2)
    assert np.array_equal(a, b)
    grown = [[[3.8, 6.2], [-0.2, 7.2]]]
    for p in (a, astar([1, 1], [9, 1], [0, 0], [10, 10], obstacles, clearance=0.2)):
        assert np.allclose(p[0], [1, 1]) and np.allclose(p[-1], [9, 1])
        assert all(segment_free(u, v, grown, [0, 0], [10, 10]) for u, v in zip(p, p[1:]))


def _to_explicit(tb):
    N, M = tb.n_cells, tb.n_inputs
    rows = [tb.successors(i, j) for i in range(N) for j in range(M)]
    off = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64)
    succ = np.concatenate(rows).astype(np.int32) if off[-1] else np.zeros(0, np.int32)
    return ExplicitModel(N, tb.inputs, off, succ, tb.excluded)


@given(st.data())
@settings(max_examples=60, deadline=None)
def test_explicit_kernels_agree_with_box_kernels(data):
    tb, masks = data.draw(small_games())
    text = data.draw(st.sampled_from(["G a", "F t1", "a U t1", "G a & F t1", "G F t1",
                                      "G a & G F t1 & G F t2", "F G a", "G b & F G a"]))
    task = classify(parse_formula(text, list(masks)))
    a = synthesize(task, tb, masks, masks)
    b = synthesize(task, _to_explicit(tb), masks, masks)
    assert np.array_equal(a.domain, b.domain), text


@pytest.fixture(scope="module")
def zoom_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("zoom")
    rc, rep = verify_spec(SPECS / "integrator_patrol_zoom.toml", out)
    return rc, out, rep


def test_zoom_spec_verified(zoom_run):
    rc, out, rep = zoom_run
    assert rc == 0 and rep["abstraction"] == "dynamic"
    assert rep["regions"] == len(rep["states_per_region"]) and rep["states"] == sum(
        rep["states_per_region"])
    assert rep["uniform_states"] > rep["states"] and rep["reduction"] > 5
    assert rep["mu_range"][0] < 1 < rep["mu_range"][1]  # it really zooms
    assert rep["controller_check"]["holds"] and rep["model_check"]["holds"]
    assert rep["simulation"]["ok"] and rep["simulation"]["abstraction_consistent"]
    assert rep["visits"]["t1"] >= 3 and rep["visits"]["t2"] >= 3
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[-1] == "region"
    regions = json.loads((out / "regions.json").read_text())
    assert len(regions["regions"]) == rep["regions"]


def test_plot_written(tmp_path):
    rc = main(["verify", str(SPECS / "integrator_patrol_dynamic.toml"), "--out", str(tmp_path),
               "-q", "--plot"])
    assert rc == 0
    png = (tmp_path / "plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.e2e
@pytest.mark.parametrize("spec", ["vehicle_patrol.toml",
                                  pytest.param("vehicle_patrol_zoom.toml",
                                               marks=pytest.mark.slow)])
def test_vehicle_patrol_with_paper_parameters_is_reported_honestly(tmp_path, spec):
    """Section VI's parameters: the dynamic model is built, but in the refinement semantics
    no controller exists (cells spread over 0.6-wide regions); the tool says so (exit 1)."""
    rc, rep = verify_spec(SPECS / spec, tmp_path)
    assert rep["abstraction"] == "dynamic" and rep["uniform_states"] == 91035
    assert rep["states_per_region"][0] == 80  # the paper's 80 abstract states in S_0
    assert rc == 1 and rep["realizable"] is False  # as docs/dynamic.md states: unrealizable
    if spec == "vehicle_patrol.toml":  # the paper's semantics, solved beside but not trusted
        b = rep["bisimulation"]
        assert b["certified"] is False and "κ" in b["why"] and b["states"] == rep["states"]
        assert b["transitions"] <= b["states"] * rep["inputs"]  # one successor per pair
        if b["initial_in_domain"]:
            assert set(b["simulation"]["visits"]) == {"r1", "r2"}


def _check_samples(dm, kernels, inputs, tau, n_states=150, seed=1):
    """Points of a state's cell (in its region), integrated finely, land in the abstract
    successors, in the region the choosing rule (``track``) gives; returns the count."""
    m = dm.model
    rng = np.random.default_rng(seed)
    checked = 0
    for s in rng.choice(dm.n_states, n_states, replace=False):
        i = dm.state_region[s]
        g = dm.lattices[i]
        c = g.coords(s - dm.offsets[i])
        clo = np.array([g.cell_bounds(k)[0][c[k]] for k in range(g.n)])
        chi = np.array([g.cell_bounds(k)[1][c[k]] for k in range(g.n)])
        for j in rng.choice(m.n_inputs, 3, replace=False):
            succ = m.successors(s, j)
            if not len(succ):
                continue
            X = clo + rng.random((20, g.n)) * (chi - clo)  # points of the cell
            X = X[dm.regions[i].contains(X)]
            if not len(X):
                continue
            Y = kernels.post(X, np.repeat(inputs[j][None], len(X), 0), tau, 40)
            for y in Y:
                r = dm.track(y, i)
                assert dm.locate(y, r) in succ
                checked += 1
    return checked


def test_dynamic_model_is_sound_on_samples():
    """Points of a state's cell, integrated finely, land in the abstract successors."""
    from dqverify.pipeline import solve_dynamic
    from dqverify.io.spec import load_spec
    p = load_spec(SPECS / "integrator_patrol_zoom.toml")
    sol = solve_dynamic(p)
    assert _check_samples(sol.dm, sol.kernels, sol.inputs, p.tau) > 100
    dm = sol.dm  # the vectorised labels are the per-lattice ones
    for ns in p.sets.values():
        for which in ("inner", "outer"):
            assert np.array_equal(dm.label(ns, which),
                                  np.concatenate([getattr(ns, which)(g) for g in dm.lattices]))
        assert np.array_equal(dm.label_within(ns, 0.1),
                              np.concatenate([ns.within(g, 0.1) for g in dm.lattices]))


@pytest.mark.e2e
@pytest.mark.parametrize("reduction", ["eta", "none"])
def test_input_reductions_are_sound_and_ordered(reduction):
    """U₂ variants on the vehicle's dynamic model: the paper's η_i reduction keeps a subset of
    the inputs (so it stays sound), one per η-lattice point the posts round to."""
    import dataclasses
    from dqverify.pipeline import solve_dynamic
    from dqverify.abstractions.dynamic import eta_inputs
    from dqverify.io.spec import load_spec
    p = load_spec(SPECS / "vehicle_patrol.toml")
    p = dataclasses.replace(p, dynamic=dataclasses.replace(p.dynamic, input_reduction=reduction),
                            compare_bisimulation=False)
    sol = solve_dynamic(p)
    full = dataclasses.replace(p, dynamic=dataclasses.replace(p.dynamic, input_reduction="none"))
    ref = solve_dynamic(full).dm.model if reduction != "none" else sol.dm.model
    got = sol.dm.model.enabled()
    assert np.all(ref.enabled()[got])  # a subset of the enabled pairs
    if reduction == "eta":
        assert got.sum() < ref.enabled().sum()
        rng = np.random.default_rng(0)
        for s in rng.choice(sol.dm.n_states, 40, replace=False):  # same successors if kept
            for j in np.flatnonzero(got[s]):
                assert np.array_equal(sol.dm.model.successors(s, j), ref.successors(s, j))
    post = np.array([[[0.0, 0.0], [0.01, 0.0], [0.3, 0.0]]])
    keep = eta_inputs(post, np.array([0]), [1.0], [0.1, 0.1])
    assert keep.tolist() == [[True, False, True]]  # 0 and 0.01 round to the same point
    assert _check_samples(sol.dm, sol.kernels, sol.inputs, p.tau, n_states=60) > 0


def _vehicle_step(problem):
    from dqverify.symbolic import input_lattice, problem_kernels as _kernels
    kern = _kernels(problem, {})
    return kern, input_lattice(problem), lambda X, U: kern.post(X, U, problem.tau,
                                                                 problem.substeps)


def test_kinodynamic_guide_is_a_trajectory_of_the_system(vehicle_problem):
    """Every step of the hybrid-A* guide is the sampled vehicle under a lattice input; the
    chords avoid the grown obstacles and the last state is in the goal box; deterministic."""
    from dqverify.abstractions.guide import kinodynamic
    _, U, step = _vehicle_step(vehicle_problem)
    wall = [[[3.0, 3.4], [0.0, 6.0]]]
    args = (np.array([1.0, 1.0, 0.0]), [5.0, 1.0], [5.6, 1.6], [0, 0], [10, 10], wall, step, U)
    path = kinodynamic(*args, clearance=0.3, heading_dim=2)
    assert np.array_equal(path, kinodynamic(*args, clearance=0.3, heading_dim=2))
    Y = step(np.repeat(path[:-1], len(U), 0), np.tile(U, (len(path) - 1, 1)))
    err = np.abs(Y.reshape(len(path) - 1, len(U), 3) - path[1:, None]).max(axis=2).min(axis=1)
    assert np.all(err < 1e-9)  # each step is one sampled transition
    grown = [[[2.7, 3.7], [-0.3, 6.3]]]
    assert all(segment_free(a[:2], b[:2], grown, [0, 0], [10, 10]) for a, b in zip(path, path[1:]))
    assert np.all(path[-1, :2] >= [5.0, 1.0]) and np.all(path[-1, :2] <= [5.6, 1.6])
    back = kinodynamic(path[-1], [0.8, 0.8], [1.2, 1.2], [0, 0], [10, 10], wall, step, U,
                       clearance=0.3, heading_dim=2, goal_heading=0.0, heading_tolerance=0.2)
    assert abs((back[-1, 2] + np.pi) % (2 * np.pi) - np.pi) <= 0.2
    with pytest.raises(DQVerifyError, match="cannot be reached"):
        kinodynamic(args[0], [9.0, 9.0], [9.5, 9.5], [0, 0], [10, 10],
                    [[[2.0, 2.2], [0.0, 10.0]]], step, U, clearance=0.3, heading_dim=2)


def test_vehicle_dynamic_model_along_a_trajectory_is_sound(vehicle_problem):
    """Regions along a kinodynamic guide (heading windows that turn with the motion), the
    split handover rule and the state-space bound, checked on samples of the real vehicle."""
    from dqverify.abstractions.dynamic import build_dynamic
    from dqverify.abstractions.guide import kinodynamic
    p = vehicle_problem
    kern, U, step = _vehicle_step(p)
    path = kinodynamic(np.array([0.6, 0.6, 0.0]), [2.0, 2.5], [2.6, 3.1], [0, 0], [10, 10], [],
                       step, U, clearance=0.3, heading_dim=2)
    lam = np.array([0.2, 0.2, 2 * np.pi / 35])
    ch = EventChooser(np.array([-0.3, -0.3, -0.72]), np.array([0.9, 0.9, 0.72]), 0.1,
                      heading_dim=2)  # S_0 sticks out of the state space
    regions = ch.choose(path)
    check_chain(regions, ch.exits, 0.1)
    assert len(regions) >= 3 and np.ptp([r.centre[2] for r in regions]) > 0.5  # it turns
    dm = build_dynamic(p.system, kern, regions, lam, 0.1, U, p.tau, p.substeps,
                       growth_kind=p.growth_kind, sets=p.sets, heading_dim=2,
                       bounds=([0.0, 0.0, -np.inf], [10.0, 10.0, np.inf]))
    assert _check_samples(dm, kern, U, p.tau, n_states=120) > 200
    # S_0 has lattice points outside the state space, but no successor box leaves it
    assert np.any(dm.centres[:, :2] < -0.1)
    assert np.all(dm.centres[dm.model.succ][:, :2] >= -0.1 - 1e-9)


@pytest.mark.parametrize("chooser", ["remark1", "uniform"])
def test_choosers_by_name(tmp_path, chooser):
    text = (SPECS / "integrator_patrol_dynamic.toml").read_text().replace(
        'chooser = "event"', f'chooser = "{chooser}"').replace("max_steps = 1200",
                                                                "max_steps = 300")
    spec = tmp_path / "c.toml"
    spec.write_text(text)
    rc = main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q"])
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["abstraction"] == "dynamic" and rep["regions"] >= 1
    if chooser == "uniform":
        assert rep["regions"] == 1
    assert rc == 0 and rep["controller_check"]["holds"]  # both choosers patrol the track


def test_unknown_chooser_lists_installed(tmp_path, capsys):
    text = (SPECS / "integrator_patrol_dynamic.toml").read_text().replace(
        'chooser = "event"', 'chooser = "zigzag"')
    spec = tmp_path / "c.toml"
    spec.write_text(text)
    assert main(["verify", str(spec), "-q"]) == 2
    err = capsys.readouterr().err
    assert "[abstraction.dynamic.chooser]" in err and "event" in err and "remark1" in err


def test_export_dynamic_closed_loop(tmp_path):
    import networkx as nx
    f = tmp_path / "cl.graphml"
    assert main(["export", str(SPECS / "integrator_patrol_zoom.toml"), "--graph", str(f),
                 "-q"]) == 0
    G = nx.read_graphml(f)
    assert G.number_of_nodes() > 100
    x = [d["x0"] for _, d in G.nodes(data=True)]
    assert min(x) >= -1 and max(x) <= 21  # the states' points, from the region lattices


@given(st.data())
@settings(max_examples=40, deadline=None)
def test_input_reduction_keeps_winning_sets(data):
    from dqverify.abstractions.explicit import reduce_inputs
    tb, masks = data.draw(small_games(max_inputs=3))
    text = data.draw(st.sampled_from(["G a", "a U t1", "G a & G F t1 & G F t2", "F G a"]))
    task = classify(parse_formula(text, list(masks)))
    ex = _to_explicit(tb)
    red = reduce_inputs(ex)
    assert red.n_transitions <= ex.n_transitions
    a = synthesize(task, ex, masks, masks)
    b = synthesize(task, red, masks, masks)
    assert np.array_equal(a.domain, b.domain)


def test_dynamic_model_to_networkx():
    from dqverify.pipeline import solve_dynamic
    from dqverify.io.spec import load_spec
    p = load_spec(SPECS / "integrator_patrol_dynamic.toml")
    dm = solve_dynamic(p).dm
    from dqverify.io.export import model_graph
    G = model_graph(dm, limit=10 ** 7)
    assert G.number_of_nodes() == dm.n_states
    assert G.number_of_edges() == dm.model.n_transitions
    s = int(np.flatnonzero(dm.model.enabled().any(axis=1))[0])
    assert G.nodes[s]["region"] == dm.state_region[s]


@given(st.lists(st.lists(st.floats(-3, 3), min_size=2, max_size=6, unique=True), min_size=1,
                max_size=3), st.data())
@settings(max_examples=40)
def test_rectilinear_grid_locates_and_labels_like_its_cells(axes, data):
    """Non-uniform lattices: every point inside lands in the cell whose edges hold it, and the
    inner/outer masks of a box agree with the cells' own bounds."""
    from dqverify.abstractions.grid import RectilinearGrid
    edges = [np.sort(np.array(a)) for a in axes]
    edges = [e for e in edges if np.all(np.diff(e) > 1e-6)]
    if not edges:
        return
    pts = [np.clip(e[:-1] + (e[1:] - e[:-1]) * data.draw(st.floats(0, 1)), e[:-1], e[1:])
           for e in edges]  # rounding must not push a point out of its cell
    g = RectilinearGrid(tuple(pts), tuple(edges))
    rng = np.random.default_rng(0)
    lo, hi = np.array([e[0] for e in edges]), np.array([e[-1] for e in edges])
    X = lo + rng.random((100, g.n)) * (hi - lo)
    ids = g.locate(X)
    assert np.all(ids >= 0)
    c = g.coords(ids)
    for k, e in enumerate(edges):
        assert np.all((e[c[:, k]] <= X[:, k]) & (X[:, k] <= e[c[:, k] + 1]))
    assert np.all(g.locate(lo[None] - 1.0) == -1)
    box = NamedSet("b", (Box(tuple(lo + (hi - lo) * 0.3), tuple(lo + (hi - lo) * 0.7)),))
    cl = np.stack([g.cell_bounds(k)[0][g.coords(np.arange(g.size))[:, k]] for k in range(g.n)], 1)
    ch = np.stack([g.cell_bounds(k)[1][g.coords(np.arange(g.size))[:, k]] for k in range(g.n)], 1)
    b = box.boxes[0]
    inner = np.all((cl >= np.array(b.lo)) & (ch <= np.array(b.hi)), axis=1)
    outer = np.all((ch >= np.array(b.lo) - 1e-10) & (cl <= np.array(b.hi) + 1e-10), axis=1)
    assert np.array_equal(box.inner(g), inner) and np.array_equal(box.outer(g), outer)


def test_log_quantized_model_is_sound_on_samples():
    """The abstraction on the logarithmic quantizer's cells (plugin), checked on samples."""
    pytest.importorskip("dqverify_logquantizer")
    from dqverify.abstractions.grid import RectilinearGrid
    from dqverify.pipeline import solve_dynamic
    from dqverify.io.spec import load_spec
    p = load_spec(SPECS / "contracting_reach_log.toml")
    sol = solve_dynamic(p)
    g = sol.dm.lattices[0]
    assert isinstance(g, RectilinearGrid) and g.size == 39 * 39
    w = np.diff(g.edges(0))
    assert w.max() / w.min() > 50  # really non-uniform
    assert sol.realizable and sol.model_check().holds
    assert _check_samples(sol.dm, sol.kernels, sol.inputs, p.tau, n_states=200) > 300


@pytest.mark.parametrize("change,key,fragment", [
    (('quantizer = "log"', 'quantizer = "logg"'), "abstraction.dynamic.quantizer",
     "installed: log, uniform"),
    (("M = 19 ", "# M = 19 "), "abstraction.dynamic.M", "levels on each side"),
    (("growth = 1.3", "growth = 0.5"), "abstraction.dynamic.quantizer_params",
     "growth must be > 1"),
    (("growth = 1.3", 'growth = "fast"'), "abstraction.dynamic.quantizer_params.growth",
     "expected a number"),
    (("M = 19 ", "M = 12 "), "abstraction.dynamic.quantizer", "saturate"),
    (('semantics = "refinement"', 'semantics = "bisimulation"'), "abstraction.semantics",
     "uniform quantizer only"),
    (("quantizer_params = { growth = 1.3 }", "quantizer_params = 3"),
     "abstraction.dynamic.quantizer_params", "expected a table"),
    (("quantizer_params = { growth = 1.3 }", "quantizer_params = { growth = 1.3, base = 2 }"),
     "abstraction.dynamic.quantizer_params", "refused its parameters"),
    (('chooser = "uniform"', 'chooser = "uniform"\ninput_reduction = "all"'),
     "abstraction.dynamic.input_reduction", "expected 'successors'"),
])
def test_quantizer_spec_errors(tmp_path, capsys, change, key, fragment):
    pytest.importorskip("dqverify_logquantizer")
    text = (SPECS / "contracting_reach_log.toml").read_text()
    assert change[0] in text
    text = text.replace(*change)
    spec = tmp_path / "q.toml"
    spec.write_text(text)
    assert main(["verify", str(spec), "-q"]) == 2
    err = capsys.readouterr().err
    assert f"[{key}]" in err and fragment in err, err


def test_uniform_chooser_reproduces_the_uniform_abstraction_exactly():
    """Chooser "uniform" (one region, the state box, Λμ₀ = the spec's η): the dynamic model is
    the uniform abstraction — same grid, same successor boxes, same winning domain."""
    import dataclasses
    from dqverify.pipeline import solve, solve_dynamic
    from dqverify.io.spec import load_spec
    p = load_spec(SPECS / "integrator_patrol_dynamic.toml")
    p = dataclasses.replace(p, dynamic=dataclasses.replace(p.dynamic, chooser="uniform"), max_steps=200)
    dyn = solve_dynamic(p)
    uni = solve(dataclasses.replace(p, kind="uniform", dynamic=None))
    assert dyn.dm.n_states == uni.grid.size == 201 * 201
    a, b = dyn.dm.model, uni.boxes
    on = b.lo[:, 0] >= 0  # enabled pairs (a disabled pair has only lo[:, 0] = -1 defined)
    assert np.array_equal(a.lo[:, 0] >= 0, on) and a.n_transitions == b.n_transitions
    assert np.array_equal(a.lo[on], b.lo[on]) and np.array_equal(a.hi[on], b.hi[on])
    assert np.array_equal(dyn.controller.domain, uni.controller.domain)
    assert dyn.realizable and dyn.model_check().holds


@given(st.lists(st.floats(0, 10), min_size=4, max_size=4))
@settings(max_examples=200)
def test_segment_test_is_exact(c):
    """segment_free agrees with dense sampling, and never calls a hitting segment free."""
    from dqverify.abstractions.guide import _inside_any
    boxes = [[[2.0, 3.0], [0.0, 5.0]], [[5.0, 6.0], [4.0, 10.0]]]
    a, b = np.array(c[:2]), np.array(c[2:])
    P = a + (b - a) * np.linspace(0, 1, 20001)[:, None]
    hit = bool(_inside_any(P, boxes).any())
    free = segment_free(a, b, boxes, [0, 0], [10, 10])
    assert not (free and hit)
    if not free:  # a miss of the samples must be a graze of a box (within the sample gap)
        Q = a + (b - a) * np.linspace(0, 1, 200001)[:, None]
        near = [[[x0 - 1e-3, x1 + 1e-3], [y0 - 1e-3, y1 + 1e-3]] for (x0, x1), (y0, y1) in boxes]
        assert bool(_inside_any(Q, near).any())


@pytest.mark.parametrize("change,key,fragment", [
    (("reverse_cost = 3.0", "reverse_cost = -1.0"), "abstraction.dynamic.guide.reverse_cost",
     "expected a number >= 0"),
    (('kind = "kinodynamic"', 'kind = "dubins"'), "abstraction.dynamic.guide.kind",
     "'kinodynamic'"),
    (("compare_bisimulation = false", "compare_bisimulation = 1"),
     "abstraction.compare_bisimulation", "expected true or false"),
    (('semantics = "refinement"\nexclude = ["obstacle"]\ncompare_bisimulation = false',
      'semantics = "auto"\nexclude = ["obstacle"]\ncompare_bisimulation = true'),
     "abstraction.compare_bisimulation", "only with kind"),
])
def test_guide_and_comparison_spec_errors(tmp_path, capsys, change, key, fragment):
    text = (SPECS / "vehicle_patrol_zoom.toml").read_text().replace(
        'exclude = ["obstacle"]', 'exclude = ["obstacle"]\ncompare_bisimulation = false')
    assert change[0] in text
    spec = tmp_path / "g.toml"
    spec.write_text(text.replace(*change))
    assert main(["verify", str(spec), "-q"]) == 2
    err = capsys.readouterr().err
    assert f"[{key}]" in err and fragment in err, err


def test_ambiguous_heading_windows_are_refused(vehicle_problem):
    """A heading window reaching half a period (with the boxes' width) is refused: the box
    and the tracker could then shift a heading differently."""
    from dqverify.abstractions.dynamic import build_dynamic
    p = vehicle_problem
    kern, U, _ = _vehicle_step(p)
    wide = Region(np.array([1.0, 1.0, -3.1]), np.array([2.0, 2.0, 3.1]), 1.0, 1.0, 0)
    with pytest.raises(InvalidRegion, match="half a period"):
        build_dynamic(p.system, kern, [wide], np.array([0.2, 0.2, 2 * np.pi / 35]), 0.1, U,
                      p.tau, p.substeps, growth_kind=p.growth_kind, sets=p.sets,
                      heading_dim=2, cyclic=False)


def test_response_formula_on_a_dynamic_abstraction_goes_through_the_automaton(tmp_path):
    """G (a -> F b) conjuncts need successor boxes on the fixed-point route; on a dynamic
    abstraction the formula is solved as a parity game on its automaton instead. At the
    samples ("sampled"): under "proven" the letters' route keeps no pair whose flow may touch
    t1 between samples without landing in it outside a pending obligation, and these regions'
    boxes straddle t1's edge (docs/soundness.md, the conservative cases)."""
    src = (SPECS / "integrator_patrol_dynamic.toml").read_text()
    old = 'formula = "G !hole & G F t1 & G F t2"'
    assert old in src
    spec = tmp_path / "s.toml"
    spec.write_text(src.replace(old, 'formula = "G !hole & G (t1 -> F t2) & G F t1"\n'
                                     'between_samples = "sampled"'))
    rc, rep = verify_spec(spec, tmp_path / "o")
    assert rc == 0
    assert rep["automaton"]["source"] == "translated"
    assert rep["model_check"]["holds"] and rep["controller_check"]["holds"]
