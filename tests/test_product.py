"""Parity games on abstraction × automaton (dqverify.games.product) against an explicit game
solved by dqverify.games.parity, the fixed-shape solvers against the automaton route on every
shape they handle, and automaton controllers end to end."""

import json

import numpy as np
import pytest

import dqverify
from dqverify.abstractions.explicit import ExplicitModel
from dqverify.checks.automaton_loop import check_formula, check_parity, closed_loop
from dqverify.errors import InvalidSpec
from dqverify.games.automata import translate
from dqverify.games.controller import Controller, OutOfDomain
from dqverify.games.formula import parse_formula
from dqverify.games.parity import solve_parity
from dqverify.games.product import ProductGame, class_letters, letter_classes
from dqverify.games.synthesize import automaton_controller


def explicit_game(model, dpa, inner, outer):
    """The same game as an explicit graph: pre (q, c), post (q, c), pair (q, c, j), a losing
    sink for post nodes without inputs, a winning one for post nodes whose automaton state
    accepts every continuation."""
    N, M, Q = model.n_cells, model.n_inputs, dpa.n_states
    cls, must, may = letter_classes(dpa.atoms, inner, outer, N)
    letters = class_letters(must, may, dpa.n_letters)
    pre = lambda q, c: q * N + c  # noqa: E731
    post = lambda q, c: Q * N + q * N + c  # noqa: E731
    pairs = {}
    succ_lists, owner, prio = [], [], []
    for q in range(Q):
        for c in range(N):
            succ_lists.append(sorted({post(int(dpa.delta[q, s]), c) for s in letters[cls[c]]}))
            owner.append(1)
            prio.append(0)
    base = 2 * Q * N
    sink = None
    for q in range(Q):
        for c in range(N):
            lst = []
            for j in range(M):
                su = model.successors(c, j)
                if len(su):
                    pairs[(q, c, j)] = None
                    lst.append(j)
            succ_lists.append(lst)  # fixed below
            owner.append(0)
            prio.append(int(dpa.priority[q]))
    pair_ids = {}
    for k, key in enumerate(pairs):
        pair_ids[key] = base + k
    for q in range(Q):
        for c in range(N):
            v = post(q, c)
            succ_lists[v] = [pair_ids[(q, c, j)] for j in succ_lists[v]]
    for (q, c, j) in pairs:
        succ_lists.append(sorted({pre(q, int(t)) for t in model.successors(c, j)}))
        owner.append(1)
        prio.append(0)
    sink = len(succ_lists)
    succ_lists.append([sink])
    owner.append(1)
    prio.append(1)
    good = len(succ_lists)  # a state accepting every continuation: won, whatever follows
    succ_lists.append([good])
    owner.append(0)
    prio.append(0)
    univ = dpa.verdicts() == 1
    for q in np.flatnonzero(univ):
        for c in range(N):
            succ_lists[post(int(q), c)] = [good]
    for v in range(len(succ_lists)):
        if not succ_lists[v]:
            succ_lists[v] = [sink]
    off = np.zeros(len(succ_lists) + 1, np.int64)
    off[1:] = np.cumsum([len(s) for s in succ_lists])
    succ = np.array([t for s in succ_lists for t in s], np.int64)
    res = solve_parity(np.array(owner), np.array(prio), off, succ)
    win = res.win == 0
    return win[:Q * N].reshape(Q, N), win[Q * N:2 * Q * N].reshape(Q, N)


def integrator(formula, route="automaton", sets=None, n=10, initial=(1.0, 1.0), kind=None,
               representation="boxes", between_samples="sampled"):
    sets = sets or {"a": [[[0, 3], [0, 3]]], "b": [[[7, 10], [7, 10]]],
                    "c": [[[4, 6], [4, 6]]], "d": [[[0, 3], [7, 10]]]}
    ab = {"kind": kind} if kind else None
    return dqverify.build_problem(
        states=["x", "y"], inputs=["u", "v"], dynamics={"x": "u", "y": "v"}, tau=1.0,
        substeps=2, state_space={"lower": [0, 0], "upper": [n, n], "eta": [0.5, 0.5]},
        input_space={"lower": [-1, -1], "upper": [1, 1], "eta": [0.5, 0.5]}, sets=sets,
        formula=formula, initial=list(initial), growth_bound={"kind": "auto"}, route=route,
        simulation={"max_steps": 60}, abstraction=ab, between_samples=between_samples,
        execution=None if kind == "dynamic" else {"representation": representation})


FORMULAS = ["G F a & G F b & G !c", "F (a & F (b & F d))", "!b U a & F b",
            "F a & G (a -> F b) & G !c", "G (d -> (!c U b))", "F G b | G F a",
            "(G F a -> G F b) & G !c", "X X b | G (a -> X a)"]


@pytest.fixture(scope="module")
def small():
    sol = dqverify.solve(integrator("G !c"), simulate=False)
    return sol


#: the explicit game (a brute-force oracle) takes 10-18 s on these: end-to-end
_SLOW_ORACLE = {"F G b | G F a", "(G F a -> G F b) & G !c", "X X b | G (a -> X a)"}


@pytest.mark.parametrize("text", [pytest.param(f, marks=pytest.mark.e2e) if f in _SLOW_ORACLE
                                  else f for f in FORMULAS])
def test_product_matches_explicit_parity_game(small, text):
    dpa = translate(text)
    game = ProductGame(small.boxes, dpa, small.inner, small.outer)
    r = game.solve()
    pre_w, post_w = explicit_game(small.boxes, dpa, small.inner, small.outer)
    reach = game.full
    assert np.array_equal(r.win_pre[reach.pre], pre_w[reach.pre])
    assert np.array_equal(r.win_post[reach.post], post_w[reach.post])
    assert np.array_equal(r.win_pre[dpa.initial], pre_w[dpa.initial])


@pytest.mark.parametrize("text", FORMULAS)
def test_automaton_strategies_pass_both_checks(small, text):
    dpa = translate(text)
    ctrl = automaton_controller(dpa, small.boxes, small.inner, small.outer)
    cells = np.flatnonzero(ctrl.domain)
    if not len(cells):
        pytest.skip("nothing won")
    loop = closed_loop(ctrl, small.boxes, cells)
    assert check_parity(loop, dpa).holds
    assert check_formula(loop, parse_formula(text), dpa.atoms).holds


def test_checks_catch_a_wrong_controller(small):
    """A controller synthesized for one formula fails the model check of another, with a
    lasso counterexample; a corrupted strategy fails the parity check."""
    dpa = translate("G F a & G F b & G !c")
    ctrl = automaton_controller(dpa, small.boxes, small.inner, small.outer)
    cells = np.flatnonzero(ctrl.domain)
    loop = closed_loop(ctrl, small.boxes, cells)
    bad = check_formula(loop, parse_formula("G !b"), dpa.atoms)
    assert not bad.holds and bad.cycle is not None
    ctrl.choice[:] = 0  # always the first input: goes left and stays at the border
    loop = closed_loop(ctrl, small.boxes, cells)
    assert not check_parity(loop, dpa).holds


SHAPES = ["G !c", "F b", "!c U b", "G !c & F b", "F G b", "G F a", "G !c & G F a & G F b",
          "G !c & F G b", "G (a -> F b) & G F d & G !c"]


@pytest.mark.parametrize("text", SHAPES)
def test_fast_paths_agree_with_the_automaton_route(text):
    fast = dqverify.solve(integrator(text, route="auto"), simulate=False)
    gen = dqverify.solve(integrator(text, route="automaton"), simulate=False)
    assert fast.controller.kind != "automaton" and gen.controller.kind == "automaton"
    assert np.array_equal(fast.controller.domain, gen.controller.domain), text
    assert gen.certified


def test_dynamic_model_through_the_automaton():
    """The product on an explicit (CSR) model gives the explicit game's answer."""
    rng = np.random.default_rng(5)
    N, M = 30, 3
    succ_off = [0]
    succ = []
    for p in range(N * M):
        k = int(rng.integers(0, 4))
        succ.extend(rng.choice(N, size=k, replace=False).tolist())
        succ_off.append(len(succ))
    model = ExplicitModel(N, np.zeros((M, 1)), np.array(succ_off, np.int64),
                          np.array(succ, np.int32), np.zeros(N, bool))
    inner = {"a": rng.random(N) < 0.2, "b": rng.random(N) < 0.2}
    outer = {k: v | (rng.random(N) < 0.2) for k, v in inner.items()}
    for text in ["G F a & G F b", "F a & G (a -> F b)", "!b U a", "F G !a"]:
        dpa = translate(text)
        game = ProductGame(model, dpa, inner, outer)
        r = game.solve()
        pre_w, post_w = explicit_game(model, dpa, inner, outer)
        assert np.array_equal(r.win_pre[game.full.pre], pre_w[game.full.pre]), text
        assert np.array_equal(r.win_post[game.full.post], post_w[game.full.post]), text


def test_end_to_end_run_file_and_runtime(tmp_path):
    sol = dqverify.solve(integrator("F (a & F (b & F d)) & G !c", route="auto"))
    assert sol.controller.kind == "automaton" and sol.realizable and sol.certified
    assert sol.trajectory.ok
    out = tmp_path / "o"
    sol.save(out)
    rep = json.loads((out / "report.json").read_text())
    assert rep["automaton"]["source"] == "translated"
    assert rep["simulation"]["automaton"]["verdict"] in ("satisfied", "undecided")
    head = (out / "trajectory.csv").read_text().splitlines()[0]
    assert "automaton_state" in head and "letter" in head
    c2 = Controller.load(out / "controller.npz")
    c1 = sol.controller
    assert c2.kind == "automaton" and np.array_equal(c2.winning, c1.winning)
    assert np.array_equal(c2.automaton.delta, c1.automaton.delta)
    x = np.array([0.5, 0.5])
    c1.reset()
    c2.reset()
    for _ in range(5):
        u1, u2 = c1.step(x), c2.step(x)
        assert np.array_equal(u1, u2) and c1.memory == c2.memory
        x = x + 0.5 * u1
    c2.reset()
    with pytest.raises(OutOfDomain):
        c2.step([5.0, 5.0])  # inside c: G !c is violated, not in the domain


def test_spec_errors(tmp_path):
    with pytest.raises(InvalidSpec, match="route"):
        integrator("F a", route="fast")
    with pytest.raises(InvalidSpec, match="formula_automaton"):
        dqverify.build_problem(
            states=["x"], inputs=["u"], dynamics={"x": "u"}, tau=0.5,
            state_space={"lower": [0], "upper": [1], "eta": [0.5]},
            input_space={"lower": [-1], "upper": [1], "eta": [1]},
            sets={"a": [[[0, 1]]]}, formula="F a",
            formula_automaton=str(tmp_path / "missing.hoa"))
    with pytest.raises(InvalidSpec, match="measurement"):
        dqverify.build_problem(
            states=["x"], inputs=["u"], dynamics={"x": "u"}, tau=0.5,
            state_space={"lower": [0], "upper": [1], "eta": [0.5]},
            input_space={"lower": [-1], "upper": [1], "eta": [1]},
            sets={"a": [[[0, 1]]]}, formula="!a U X a", growth_bound={"kind": "auto"},
            abstraction={"measurement_error": [0.01]})


def test_hoa_automaton_in_a_spec(tmp_path):
    """An automaton brought from a HOA file gives the same controller as the translation,
    and a wrong one is caught by the model check against the formula."""
    from dqverify.io.hoa import write_hoa
    text = "G F a & G F b & G !c"
    f = tmp_path / "patrol.hoa"
    f.write_text(write_hoa(translate(text)))
    a = dqverify.solve(integrator(text, route="automaton"), simulate=False)
    p = integrator(text, route="auto")
    hoa = dqverify.build_problem(
        states=["x", "y"], inputs=["u", "v"], dynamics={"x": "u", "y": "v"}, tau=1.0,
        substeps=2, state_space={"lower": [0, 0], "upper": [10, 10], "eta": [0.5, 0.5]},
        input_space={"lower": [-1, -1], "upper": [1, 1], "eta": [0.5, 0.5]}, sets=p.raw["sets"],
        formula=text, initial=[1.0, 1.0], growth_bound={"kind": "auto"},
        formula_automaton=str(f))
    b = dqverify.solve(hoa, simulate=False)
    assert np.array_equal(a.controller.domain, b.controller.domain) and b.certified
    wrong = tmp_path / "wrong.hoa"
    wrong.write_text(write_hoa(translate("G F a & G !c", ("a", "b", "c"))))  # forgets G F b
    w = dqverify.build_problem(
        states=["x", "y"], inputs=["u", "v"], dynamics={"x": "u", "y": "v"}, tau=1.0,
        substeps=2, state_space={"lower": [0, 0], "upper": [10, 10], "eta": [0.5, 0.5]},
        input_space={"lower": [-1, -1], "upper": [1, 1], "eta": [0.5, 0.5]}, sets=p.raw["sets"],
        formula=text, initial=[1.0, 1.0], growth_bound={"kind": "auto"},
        formula_automaton=str(wrong))
    ws = dqverify.solve(w, simulate=False)
    assert ws.realizable and not ws.certified
    assert not ws.closed_loop_check.holds


from hypothesis import given, settings, strategies as st  # noqa: E402

_PROP_FORMULAS = ["G F a & G F b", "F a & G (a -> F b)", "!b U a", "F G !a", "G (a -> X b)",
                  "(G F a -> G F b)", "F (a & F b) & G !(a & b)", "a R b", "X (a U b) | G F !a",
                  "G (a -> (!b U a))", "(F G a | G F b) & G F !b", "true", "false"]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(2, 25), st.integers(1, 3),
       st.sampled_from(_PROP_FORMULAS))
def test_random_explicit_models(seed, N, M, text):
    """Random CSR models with random uncertain labels: the implicit product solver agrees with
    the explicit game on every reachable node."""
    rng = np.random.default_rng(seed)
    succ_off = [0]
    succ = []
    for p in range(N * M):
        k = int(rng.integers(0, 4))
        succ.extend(rng.choice(N, size=min(k, N), replace=False).tolist())
        succ_off.append(len(succ))
    model = ExplicitModel(N, np.zeros((M, 1)), np.array(succ_off, np.int64),
                          np.array(succ, np.int32), np.zeros(N, bool))
    inner = {"a": rng.random(N) < 0.3, "b": rng.random(N) < 0.3}
    outer = {k: v | (rng.random(N) < 0.3) for k, v in inner.items()}
    dpa = translate(text, ("a", "b"))
    game = ProductGame(model, dpa, inner, outer)
    r = game.solve()
    pre_w, post_w = explicit_game(model, dpa, inner, outer)
    assert np.array_equal(r.win_pre[game.full.pre], pre_w[game.full.pre])
    assert np.array_equal(r.win_post[game.full.post], post_w[game.full.post])
    # the strategy is winning: both closed-loop checks hold from every won cell
    ctrl = automaton_controller(dpa, model, inner, outer)
    cells = np.flatnonzero(ctrl.domain)
    if len(cells):
        loop = closed_loop(ctrl, model, cells)
        assert check_parity(loop, dpa).holds
        assert check_formula(loop, parse_formula(text), dpa.atoms).holds


def _cube(formula, route):
    """A 3-D integrator whose top and bottom layers have no enabled input (posts leave the
    grid): dead ends the fast path and the automaton route must treat alike."""
    return dqverify.build_problem(
        states=["x", "y", "z"], inputs=["u", "v", "w"], dynamics={"x": "u", "y": "v", "z": "w"},
        tau=1.0, substeps=2, state_space={"lower": [0, 0, 0], "upper": [6, 6, 2],
                                          "eta": [0.5, 0.5, 0.5]},
        input_space={"lower": [-1, -1, -1], "upper": [1, 1, 1], "eta": [1, 1, 1]},
        sets={"a": [[[0, 2], [0, 2], [0, 2]]], "b": [[[4, 6], [4, 6], [0, 2]]]},
        formula=formula, initial=[1, 1, 1], growth_bound={"kind": "auto"}, route=route,
        simulation={"max_steps": 30})


@pytest.mark.parametrize("text", ["F a", "!b U a", "G !b & F a"])
def test_dead_ends_after_the_goal(text):
    """Once the automaton accepts every continuation no input is needed (as a reach
    controller stops at its goal): both routes give the same domain, the run stops there."""
    fast = dqverify.solve(_cube(text, "auto"))
    gen = dqverify.solve(_cube(text, "automaton"))
    assert np.array_equal(fast.controller.domain, gen.controller.domain)
    assert gen.controller.domain.any() and gen.certified and gen.trajectory.ok


def test_letters_of_periodic_states_are_wrapped():
    """A state given with its angle plus one period has the same letter as the runtime's
    labels (the sets live in the grid's range)."""
    p = dqverify.build_problem(
        states=["x", "th"], inputs=["u"], dynamics={"x": "cos(th)", "th": "u"}, tau=0.5,
        substeps=4, state_space={"lower": [0, -3.141592653589793], "upper": [4, 3.141592653589793],
                                 "eta": [0.25, 0.39269908169872414], "periodic": [False, True]},
        input_space={"lower": [-1], "upper": [1], "eta": [1]},
        sets={"a": [[[0, 4], [0.1, 1.3]]], "b": [[[3, 4], "any"]]},
        formula="G F a | F b", initial=[1, 0.5], growth_bound={"kind": "auto"},
        route="automaton")
    sol = dqverify.solve(p, simulate=False)
    ctrl = sol.controller
    two_pi = 2 * np.pi
    for x in ([1.0, 0.15], [1.0, 1.25], [2.0, 1.2999], [0.5, -2.0], [3.5, 0.5]):
        c = ctrl.cell(x)
        c2 = ctrl.cell([x[0], x[1] + two_pi])
        assert c == c2
        assert ctrl.letter_of(x, c) == ctrl.letter_of([x[0], x[1] + two_pi], c)


def test_step_refuses_a_letter_the_cell_cannot_have(tmp_path):
    sol = dqverify.solve(integrator("F (a & F b) & G !c"), simulate=False)
    ctrl = sol.controller
    ctrl.reset()
    x = [1.0, 1.0]  # inside a: the letter must contain a
    with pytest.raises(OutOfDomain, match="allows"):
        ctrl.step(x, letter={"b": True})
    ctrl.reset()
    assert ctrl.step(x, letter={"a": True}) is not None
