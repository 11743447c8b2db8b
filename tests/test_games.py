"""Property tests of the LTL-like fragments on random small abstractions.

* every synthesized controller passes the certificate check and the networkx
  model checker from every winning cell;
* where synthesis says a cell is losing, no controller of the same memory
  structure found by brute force satisfies the formula from it;
* the model checker agrees with brute-force lasso enumeration.
"""
import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.abstractions.uniform import TransitionBoxes
from dqverify.checks.certify import certify
from dqverify.games.controller import Controller
from dqverify.games.formula import Not, classify, holds_at, label, parse_formula
from dqverify.abstractions.grid import UniformGrid
from dqverify.testing import ATOMS, small_games
from dqverify.checks.modelcheck import closed_loop, model_check
from dqverify.games.synthesize import response_monitor, synthesize

FORMULAS = ["G a", "F t1", "a U t1", "G a & F t1", "G F t1", "G a & G F t1 & G F t2",
            "F G a", "G b & F G a", "G !b & F t2", "G (a | t1) & G F t1", "G (a -> F t1)",
            "G !b & G F t2 & G (a -> F t1)"]


def game(max_cells=6, max_inputs=2):
    return small_games(max_cells, max_inputs)


def labeller(masks, N):
    return lambda pred: label(pred, masks, masks, N)


def lasso_holds(task, word, cycle_start, labels_at):
    """Does the ultimately periodic run word[:cycle_start] (word[cycle_start:])^ω satisfy task?"""
    sat = lambda pred, cell: holds_at(pred, labels_at(cell))  # noqa: E731
    cyc = word[cycle_start:]
    k = task.kind
    if task.stay is not None and k != "until" and not all(sat(task.stay, c) for c in word):
        return False
    if k in ("reach", "reach_safe"):
        return any(sat(task.goal, c) for c in word)
    if k == "until":
        for c in word:
            if sat(task.goal, c):
                return True
            if not sat(task.stay, c):
                return False
        return False
    if k == "recurrence":
        for a, b in task.responses:  # G (a -> F b) on the lasso
            for i in range(cycle_start):  # prefix: the future is word[i:], the cycle included
                if sat(a, word[i]) and not any(sat(b, d) for d in word[i:]):
                    return False
            if any(sat(a, c) for c in cyc) and not any(sat(b, c) for c in cyc):
                return False
        return all(any(sat(t, c) for c in cyc) for t in task.targets)
    if k == "persistence":
        return all(sat(task.persist, c) for c in cyc)
    return True  # safety


def finite_holds(task, word, labels_at):
    """A run that blocks after word: only reach kinds that already reached the goal survive."""
    sat = lambda pred, cell: holds_at(pred, labels_at(cell))  # noqa: E731
    if task.kind == "reach":
        return any(sat(task.goal, c) for c in word)
    if task.kind == "until":
        return lasso_holds(task, word, len(word), labels_at)
    return False


def brute_force_runs_ok(cl, task, labels_at):
    """Enumerate every simple path from the initial nodes; each ends in a dead end or a lasso."""
    succ = lambda v: cl.tgt[cl.off[v]:cl.off[v + 1]].tolist()  # noqa: E731
    stack = [(int(v), [int(v)]) for v in cl.init]
    while stack:
        v, path = stack.pop()
        word = [int(cl.cells[u]) for u in path]
        if cl.dead[v]:
            if not finite_holds(task, word, labels_at):
                return False
            continue
        for w in succ(v):
            if w in path:
                if not lasso_holds(task, word, path.index(w), labels_at):
                    return False
            else:
                stack.append((w, path + [w]))
    return True


def loop_of(ctrl, tb, cell, task, lab):
    """Closed loop with the monitor bits (goal visited, requests pending) in its nodes."""
    goal = lab(task.goal) if task.kind in ("reach", "until", "reach_safe") else None
    resp = [(~lab(Not(a)), lab(b)) for a, b in task.responses]
    return closed_loop(ctrl, tb, [cell], goal=goal, responses=resp)


def make_labels_at(masks):
    return lambda cell: {k: bool(v[cell]) for k, v in masks.items()}


@pytest.mark.parametrize("text", FORMULAS)  # every formula gets its own examples
@given(data=game())
@settings(max_examples=25, deadline=None)
def test_synthesized_controllers_are_certified_and_model_checked(data, text):
    tb, masks = data
    task = classify(parse_formula(text, ATOMS))
    ctrl = synthesize(task, tb, masks, masks)
    lab = labeller(masks, tb.n_cells)
    keep = None if task.stay is None else lab(task.stay)
    if keep is not None and task.kind == "until":
        keep = keep | lab(task.goal)
    cert = certify(ctrl, tb, keep)
    assert cert.holds, cert  # for F G p: the invariant part (the model check does the rest)
    labels_at = make_labels_at(masks)
    for cell in np.flatnonzero(ctrl.domain):
        mc = model_check(ctrl, tb, task, lab, [cell])
        assert mc.holds, (text, cell, mc)
        assert brute_force_runs_ok(loop_of(ctrl, tb, cell, task, lab), task, labels_at)


def _brute_controllers(tb, K, next_rule):
    """All controllers with K memories, inputs chosen freely, memory update fixed."""
    N, M = tb.n_cells, tb.n_inputs
    for choice in itertools.product(range(M), repeat=K * N):
        ch = np.array(choice, np.int32).reshape(K, N)
        yield Controller(tb.grid, tb.inputs, "brute", np.ones((K, N), bool), ch, next_rule)


@given(game(max_cells=4, max_inputs=2), st.sampled_from(FORMULAS))
@settings(max_examples=60, deadline=None)
def test_losing_cells_have_no_small_controller(data, text):
    tb, masks = data
    task = classify(parse_formula(text, ATOMS))
    ctrl = synthesize(task, tb, masks, masks)
    lab = labeller(masks, tb.n_cells)
    labels_at = make_labels_at(masks)
    N = tb.n_cells
    losing = np.flatnonzero(~ctrl.domain)
    if not len(losing):
        return
    goal = lab(task.goal) if task.goal is not None else None
    if task.kind == "recurrence" and task.responses:
        if len(task.targets) + len(task.responses) > 1:
            return  # the brute-force space (2^(K N)) is too large
        mon = response_monitor(task.responses, lab, N)
        Q = mon.Q
        nxt = np.array([[mon.delta[qp, mon.lab[i]] for i in range(N)] for qp in range(Q)],
                       np.int16)
        K = Q
    elif task.kind == "recurrence":
        k = len(task.targets)
        tm = [lab(t) for t in task.targets]
        nxt = np.array([[(m + 1) % k if tm[m][i] else m for i in range(N)] for m in range(k)],
                       np.int16)
        K = k
    elif task.kind == "reach_safe":
        nxt = np.array([[1 if goal[i] else 0 for i in range(N)], [1] * N], np.int16)
        K = 2
    else:
        nxt = np.zeros((1, N), np.int16)
        K = 1
    for cand in _brute_controllers(tb, K, nxt):
        for cell in losing:
            cl = loop_of(cand, tb, cell, task, lab)
            assert not brute_force_runs_ok(cl, task, labels_at), (text, cell)


@given(game(max_cells=5), st.sampled_from(FORMULAS), st.integers(0, 2 ** 31))
@settings(max_examples=120, deadline=None)
def test_model_checker_agrees_with_lasso_enumeration(data, text, seed):
    """Random (not synthesized) controllers: both verdicts must agree."""
    tb, masks = data
    task = classify(parse_formula(text, ATOMS))
    N, M = tb.n_cells, tb.n_inputs
    rng = np.random.default_rng(seed)
    K = 2 if task.kind in ("recurrence", "reach_safe") else 1
    ch = rng.integers(-1 if task.kind in ("reach", "until") else 0, M, (K, N)).astype(np.int32)
    nxt = rng.integers(0, K, (K, N)).astype(np.int16)
    cand = Controller(tb.grid, tb.inputs, "random", np.ones((K, N), bool), ch, nxt)
    lab = labeller(masks, N)
    labels_at = make_labels_at(masks)
    for cell in range(N):
        mc = model_check(cand, tb, task, lab, [cell], backend="networkx")
        mc2 = model_check(cand, tb, task, lab, [cell], backend="csr")
        bf = brute_force_runs_ok(loop_of(cand, tb, cell, task, lab), task, labels_at)
        assert mc.holds == bf == mc2.holds, (text, cell, mc, mc2)
        if not mc.holds:
            assert mc.counterexample is not None and mc2.counterexample is not None
            for cx in (mc.counterexample, mc2.counterexample):
                if "cycle" in cx:
                    assert cx["cycle"][0]["cell"] == cx["cycle"][-1]["cell"]


def test_counterexample_is_a_lasso():
    # two cells 0 <-> 1, target only in cell 2 which is unreachable
    g = UniformGrid(np.zeros(1), np.ones(1), np.array([3]))
    lo = np.array([[1], [0], [2]], np.int16)
    hi = lo.copy()
    tb = TransitionBoxes(g, np.zeros((1, 1)), lo, hi, np.zeros(3, bool))
    masks = {"t1": np.array([False, False, True])}
    task = classify(parse_formula("G F t1"))
    bad = Controller(g, tb.inputs, "recurrence", np.ones((1, 3), bool),
                     np.zeros((1, 3), np.int32), np.zeros((1, 3), np.int16))
    mc = model_check(bad, tb, task, labeller(masks, 3), [0])
    assert not mc.holds
    cx = mc.counterexample
    assert [s["cell"] for s in cx["cycle"]][0] == [s["cell"] for s in cx["cycle"]][-1]
    assert {s["cell"] for s in cx["cycle"]} <= {0, 1}
    assert cx["prefix"][0]["cell"] == 0


@pytest.mark.slow
@given(game(max_cells=6, max_inputs=3), st.sampled_from(FORMULAS))
@settings(max_examples=1500, deadline=None)
def test_exhaustive_synthesis_and_model_checking(data, text):
    """The slow marker's run: many more random games than the default suite."""
    test_synthesized_controllers_are_certified_and_model_checked.hypothesis.inner_test(data, text)
