"""Zielonka's algorithm with attractors by sweeps (:func:`dqverify.games.onthefly.solve_parity_product`, #24).

The sweeps keep one mask per recursion frame instead of the product's per-(state, pair)
masks. They must give the stored product's winning region (an independent implementation:
:class:`dqverify.games.product.ProductGame`) on random games and on the specs, a controller
that passes the closed-loop parity check, the same bytes in memory and in tiles, and the same
winning region on block tables as on stored boxes.
"""

import json

import numpy as np
import pytest
from conftest import SPECS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_factored import MIXED, _stored_and_factored

import dqverify as dq
from dqverify.abstractions.grid import UniformGrid
from dqverify.abstractions.uniform import TransitionBoxes
from dqverify.checks.automaton_loop import check_parity, closed_loop
from dqverify.cli import main
from dqverify.games.automata import translate
from dqverify.games.controller import Controller
from dqverify.games.dpa import DPA
from dqverify.games.onthefly import _SweepParity, solve_parity_product
from dqverify.games.product import ProductGame
from dqverify.pipeline import factored_route, representation_of, uniform_estimate
from dqverify.symbolic import input_lattice, problem_kernels, uniform_abstraction


def _random_game(seed: int, periodic: bool = False):
    """A small random game: boxes on a 2-D grid (some disabled, some wrapping a periodic
    dimension), two atoms with random sound labels and a random complete parity automaton."""
    rng = np.random.default_rng(seed)
    npts = np.array([int(rng.integers(3, 7)), int(rng.integers(2, 6))])
    grid = UniformGrid(np.zeros(2), np.ones(2), npts, (periodic, False))
    N, M = int(npts.prod()), int(rng.integers(1, 4))
    lo = np.empty((N * M, 2), np.int16)
    hi = np.empty((N * M, 2), np.int16)
    coords = np.stack(np.unravel_index(np.arange(N), tuple(npts), order="F"), axis=1)
    for p in range(N * M):
        c = coords[p // M]
        for k in range(2):
            w = int(rng.integers(0, 2))
            a = int(np.clip(c[k] + rng.integers(-1, 2), 0, npts[k] - 1 - w))
            if periodic and k == 0:
                a = int((c[k] + rng.integers(-1, 2)) % npts[k])
            lo[p, k], hi[p, k] = a, a + w
    off = rng.random(N * M) < 0.15
    lo[off, 0] = -1
    excluded = rng.random(N) < 0.08
    off |= np.repeat(excluded, M)  # excluded cells get no transitions
    lo[off, 0] = -1
    boxes = TransitionBoxes(grid, np.arange(M, dtype=float)[:, None], lo, hi, excluded)
    inner, outer = {}, {}
    for a in ("a", "b"):
        o = rng.random(N) < 0.6
        inner[a] = o & (rng.random(N) < 0.7)
        outer[a] = o
    Q = int(rng.integers(1, 5))
    dpa = DPA(("a", "b"), rng.integers(0, Q, (Q, 4)), rng.integers(0, 4, Q))
    return boxes, dpa, inner, outer


def _controller(boxes, dpa, res, cls, must, may):
    Q, N = res.win_post.shape
    return Controller(grid=boxes.grid, inputs=boxes.inputs, kind="automaton",
                      winning=res.win_post, choice=res.choice,
                      next_memory=np.full((Q, N), -1, np.int16),
                      memory_names=tuple(f"q{q}" for q in range(Q)), initial=np.zeros(Q, bool),
                      automaton=dpa, start_winning=res.win_pre[dpa.initial].copy(),
                      cell_class=cls, class_must=must, class_may=may)


def _agree(boxes, dpa, inner, outer):
    """The sweeps' winning region is the product's and their controller passes the parity
    check from every winning start cell; returns the number of winning start cells."""
    game = ProductGame(boxes, dpa, inner, outer)
    ref = game.solve()
    res, cls, must, may = solve_parity_product(boxes, dpa, inner, outer)
    post = game.full.post  # the product's reachable post nodes
    assert np.array_equal(res.win_post & post, ref.win_post & post)
    assert np.array_equal(res.win_pre[dpa.initial], ref.win_pre[dpa.initial])
    start = np.flatnonzero(res.win_pre[dpa.initial])
    if len(start):
        ctrl = _controller(boxes, dpa, res, cls, must, may)
        assert check_parity(closed_loop(ctrl, boxes, start), dpa).holds
    return len(start)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10 ** 6), st.booleans())
def test_random_games_agree_with_the_stored_product(seed, periodic):
    _agree(*_random_game(seed, periodic))


def _random_letters(seed, boxes, dpa):
    """Random letters between samples: each pair gets one of a few classes, each class a
    random set of letters shown over the period holding its landing letters."""
    from dqverify.abstractions.pipes import PipeLetters
    rng = np.random.default_rng(seed + 1)
    K = int(rng.integers(1, 4))
    L = dpa.n_letters
    landing = rng.integers(1, 1 << L, K).astype(np.uint64)
    shown = landing | rng.integers(0, 1 << L, K).astype(np.uint64)
    combo = rng.integers(-1, K, boxes.n_cells * boxes.n_inputs).astype(np.int32)
    return PipeLetters(combo, shown, landing)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10 ** 6))
def test_random_games_with_letters_between_samples_agree(seed):
    """Under the letters between samples (random classes per pair, random shown and landing
    letters) the sweeps give the stored product's winning region, and their closed loop has
    no dead end and passes the parity check."""
    boxes, dpa, inner, outer = _random_game(seed)
    lets = _random_letters(seed, boxes, dpa)
    game = ProductGame(boxes, dpa, inner, outer, lets)
    ref = game.solve()
    res, cls, must, may = solve_parity_product(boxes, dpa, inner, outer, lets)
    post = game.full.post
    assert np.array_equal(res.win_post & post, ref.win_post & post)
    assert np.array_equal(res.win_pre[dpa.initial], ref.win_pre[dpa.initial])
    start = np.flatnonzero(res.win_pre[dpa.initial])
    if len(start):
        ctrl = _controller(boxes, dpa, res, cls, must, may)
        loop = closed_loop(ctrl, boxes, start)
        assert not loop.dead.any() and check_parity(loop, dpa).holds


def test_nodes_whose_inputs_are_all_vetoed_are_lost(tmp_path, capsys):
    """Regression (found by the spec fuzzer): every input of the initial cell is vetoed at the
    automaton state its letter leads to, though the cell has enabled inputs. The sweeps once
    counted that node won (Zielonka's "top even, opponent wins nothing" step) and the
    closed-loop check refused the controller (exit 3); the node is lost, the start with it."""
    rc = main(["verify", str(SPECS.parent / "tests" / "data" / "vetoed_everywhere.toml"), "--out", str(tmp_path), "-q"])
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rc == 1 and rep["verdict"] == "unrealizable", out
    assert "letters between samples" in out
    assert rep["controller_check"]["holds"]


def test_random_games_are_not_trivial():
    """The random games above win somewhere and lose somewhere (else agreeing means little)."""
    wins = [_agree(*_random_game(s)) for s in range(40)]
    sizes = [_random_game(s)[0].n_cells for s in range(40)]
    assert sum(w > 0 for w in wins) >= 10
    assert sum(0 < w < n for w, n in zip(wins, sizes)) >= 5


def test_dropping_the_removed_attractors_is_caught(monkeypatch):
    """Fault injection: forgetting D (the environment attractors removed on the way down)
    lets the controller use pairs the environment can steer out of the sub-game. On some
    random game the winning region then grows, and the closed loop's parity check of the
    grown controller fails."""
    orig = _SweepParity.zielonka

    def forgetful(self, G, D, choice, depth):
        return orig(self, G, np.zeros_like(D), choice, depth)

    for seed in range(3000):
        boxes, dpa, inner, outer = _random_game(seed)
        good, *_ = solve_parity_product(boxes, dpa, inner, outer)
        monkeypatch.setattr(_SweepParity, "zielonka", forgetful)
        bad, cls, must, may = solve_parity_product(boxes, dpa, inner, outer)
        monkeypatch.setattr(_SweepParity, "zielonka", orig)
        extra = np.flatnonzero(bad.win_pre[dpa.initial] & ~good.win_pre[dpa.initial])
        if len(extra):
            ctrl = _controller(boxes, dpa, bad, cls, must, may)
            assert not check_parity(closed_loop(ctrl, boxes, extra), dpa).holds
            return
    pytest.fail("no random game where the removed attractors matter")


def test_candidate_cells_cover_every_predecessor():
    """A level re-examines only the dilation of the cells that just joined: it must contain
    every cell with a box reaching one of them (periodic dimensions included)."""
    for seed in range(60):
        boxes, dpa, inner, outer = _random_game(seed, periodic=seed % 2 == 1)
        game = _SweepParity(boxes, dpa, inner, outer)
        rng = np.random.default_rng(seed)
        mask = rng.random(boxes.n_cells) < 0.2
        cand = game.dilate(mask)
        for i in range(boxes.n_cells):
            for j in range(boxes.n_inputs):
                if mask[boxes.successors(i, j)].any():
                    assert cand[i], (seed, i, j)


@pytest.mark.parametrize("name", ["integrator_recharge", "integrator_response",
                                  "integrator_ordering", "glb_discrete"])
def test_specs_agree_with_the_stored_product(name):
    p = dq.load_spec(SPECS / f"{name}.toml")
    g, inputs = p.state_grid(), input_lattice(p)
    boxes, inner, outer = uniform_abstraction(p, g, inputs, problem_kernels(p, {}))
    assert _agree(boxes, p.task.automaton, inner, outer) > 0


@pytest.mark.parametrize("formula", [
    "F (left & F (safe & !left))",
    "G F left & G F (safe & !left) & G !obstacle",
    "F G (safe & left) | G F (!left & safe)",
])
def test_block_tables_give_the_stored_boxes_winning_region(formula):
    p = dq.problem_from_toml(MIXED.format(formula=formula))
    dpa = translate(p.formula, tuple(sorted(p.sets)))
    boxes, fb, inner, outer, _ = _stored_and_factored(p)
    a, *_ = solve_parity_product(boxes, dpa, inner, outer)
    b, *_ = solve_parity_product(fb, dpa, inner, outer)
    assert np.array_equal(a.win_post, b.win_post) and np.array_equal(a.choice, b.choice)
    _agree(boxes, dpa, inner, outer)


def test_parity_automata_take_block_tables_and_tiles():
    p = dq.problem_from_toml(MIXED.format(formula="F (left & F (safe & !left))").replace(
        "[specification]\n", '[specification]\nbetween_samples = "sampled"\n'))
    assert factored_route(p, p.state_grid())[0] is not None
    assert representation_of(p, p.state_grid())[0] == "factored"
    r = dq.load_spec(SPECS / "integrator_recharge.toml")
    need, _ = uniform_estimate(r, r.state_grid())
    assert need > 0


@pytest.mark.e2e
def test_tiles_and_block_tables_give_the_bytes_of_memory(tmp_path):
    """A non-safety automaton (three priorities) on stored boxes in memory, in tiles and on
    block tables: the same controller, byte for byte, each verified by the independent
    checks (at samples: block tables store no rows for the flow pipes; under "proven",
    memory and tiles, below)."""
    text = (SPECS / "integrator_recharge.toml").read_text().replace(
        "[specification]\n", '[specification]\nbetween_samples = "sampled"\n')
    runs = {"mem": '[execution]\nrepresentation = "boxes"\n',
            "til": "[execution]\ntile_cells = 300\n", "fac": ""}
    reps = {}
    for name, extra in runs.items():
        f = tmp_path / f"{name}.toml"
        f.write_text(text + "\n" + extra)
        assert main(["verify", str(f), "--out", str(tmp_path / name), "-q"]) == 0
        reps[name] = json.loads((tmp_path / name / "report.json").read_text())
    assert [reps[k]["execution"]["mode"] for k in runs] == ["in-process", "tiled", "factored"]
    assert reps["til"]["execution"]["tiles"] > 1
    for rep in reps.values():
        assert rep["automaton"]["product"]["route"] == "parity automaton, boxes on the fly"
        assert rep["controller_check"]["holds"] and rep["model_check"]["holds"]
        assert rep["automaton"]["product"]["levels"] == reps["mem"]["automaton"]["product"][
            "levels"]
    ref = (tmp_path / "mem" / "controller.npz").read_bytes()
    assert ref == (tmp_path / "til" / "controller.npz").read_bytes()
    assert ref == (tmp_path / "fac" / "controller.npz").read_bytes()
    # under the default "proven" the automaton follows the letters between samples: the
    # letter classes are recorded in tiles as in memory, and give the same controller
    text = (SPECS / "integrator_recharge.toml").read_text()
    for name, extra in (("pm", ""), ("pt", "[execution]\ntile_cells = 300\n")):
        f = tmp_path / f"{name}.toml"
        f.write_text(text + "\n" + extra)
        assert main(["verify", str(f), "--out", str(tmp_path / name), "-q"]) == 0
        rep = json.loads((tmp_path / name / "report.json").read_text())
        assert rep["between_samples"]["letter_classes"] > 0
    assert ((tmp_path / "pm" / "controller.npz").read_bytes()
            == (tmp_path / "pt" / "controller.npz").read_bytes())


def test_closed_loop_with_many_start_cells():
    """The closed loop from every cell of a large domain (a spec without an initial state):
    more initial nodes than the builder's first allocation (a former heap overflow)."""
    p = dq.load_spec(SPECS / "glb_discrete.toml")
    g, inputs = p.state_grid(), input_lattice(p)
    boxes, inner, outer = uniform_abstraction(p, g, inputs, problem_kernels(p, {}))
    dpa = p.task.automaton
    res, cls, must, may = solve_parity_product(boxes, dpa, inner, outer)
    ctrl = _controller(boxes, dpa, res, cls, must, may)
    start = np.flatnonzero(ctrl.start_winning)
    assert len(start) > 4096
    loop = closed_loop(ctrl, boxes, start)
    s = np.arange(dpa.n_letters)
    per_class = np.array([(((s & m) == m) & ((s & ~y) == 0)).sum() for m, y in zip(must, may)])
    assert loop.n_init == per_class[cls[start]].sum()  # one node per (cell, letter)
    assert check_parity(loop, dpa).holds


def test_fixed_shapes_on_block_tables_go_through_their_automaton():
    """On block tables a fixed shape other than reach/until is solved through its automaton
    by the sweeps: the domain of the stored boxes' fixed point, and a verified controller."""
    from test_factored import MEDIUM
    base = (SPECS / "quadrotor4d.toml").read_text().replace(*MEDIUM)
    start = base.index('formula = "')
    base = base[:start] + 'formula = "F G p2"' + base[base.index("\n", start):]
    runs = {}
    for rep in ("factored", "boxes"):
        p = dq.problem_from_toml(base + f'\n[execution]\nrepresentation = "{rep}"\n')
        assert p.task.kind == "persistence"
        runs[rep] = dq.solve(p)
    fac, box = runs["factored"], runs["boxes"]
    assert fac.controller.kind == "automaton" and box.controller.kind == "persistence"
    assert fac.execution.mode == "factored"
    assert fac.controller.domain_size == box.controller.domain_size > 10000
    assert fac.certificate.holds and box.certificate.holds


@pytest.mark.parametrize("which", ["mixed", "odd"])
def test_block_tables_offsets_and_live_cells(which):
    """On block tables the offset range is read off the tables (a superset of the pairs'
    range) and the live cells by enabled checks: the stored boxes' pass must fall inside the
    one and equal the other."""
    from test_factored import ODD

    from dqverify.games.onthefly import LocalCells
    p = dq.problem_from_toml(MIXED.format(formula="F left") if which == "mixed" else ODD)
    boxes, fb, *_ = _stored_and_factored(p)
    letters = (np.zeros(boxes.n_cells, np.int32), np.zeros(2, np.int64),
               np.zeros(1, np.int32), np.zeros(0, np.int32), np.ones((1, 1), bool))
    per = np.asarray(boxes.grid.periodic_mask, bool)
    a0, a1, live_a = LocalCells(boxes, letters).offset_range(per)
    b0, b1, live_b = LocalCells(fb, letters).offset_range(per)
    assert (b0 <= a0).all() and (b1 >= a1).all()
    assert np.array_equal(live_a, live_b) and live_a.any()
