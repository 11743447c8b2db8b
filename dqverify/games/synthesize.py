"""Games on an abstraction: the controller of each recognised formula shape.

:func:`synthesize` dispatches a :class:`~dqverify.games.formula.Task` to the fixed points of
:mod:`dqverify.games.fixpoints` (safety, reachability, reach-and-stay, generalized Büchi) and
turns their results into a :class:`~dqverify.games.controller.Controller` with the memory the
formula needs; :func:`response_monitor` is the monitor of ``G (a -> F b)`` conjuncts. It works
on any model with the successor interface (uniform successor boxes or explicit CSR models).
"""

from __future__ import annotations

import logging

import numpy as np

from ..abstractions.factored import FactoredBoxes
from ..abstractions.uniform import TransitionBoxes
from ..errors import UnsupportedFormula
from .controller import Controller
from .fixpoints import (
    Monitor,
    persistence,
    predecessor_index,
    reach,
    reach_allowed,
    recurrence,
    safety,
)
from .formula import Not, label
from .onthefly import (
    MAX_SWEEP_PRIORITIES,
    is_safety_automaton,
    reach_on_the_fly,
    solve_parity_product,
    solve_safety_product,
    sweep_priorities,
)
from .product import ProductGame

__all__ = ["synthesize", "response_monitor", "automaton_controller"]


def _first(mask2d):
    """First True column per row (-1 where none)."""
    return np.where(mask2d.any(axis=1), np.argmax(mask2d, axis=1), -1).astype(np.int32)


def synthesize(task, boxes: TransitionBoxes, inner: dict, outer: dict, *,
               index=None, pipe_letters=None) -> Controller:
    """Solve the game of ``task`` (a :class:`dqverify.games.formula.Task`) on ``boxes``;
    ``index``: their predecessor index where the caller built it already (the fixed shapes);
    ``pipe_letters``: the letters the flow pipes show between samples, for an automaton
    (:class:`~dqverify.abstractions.pipes.PipeLetters`)."""
    if task.kind == "automaton":
        return automaton_controller(task.automaton, boxes, inner, outer, pipe_letters)
    if pipe_letters is not None:
        raise ValueError("letters between samples are followed through an automaton only")
    if isinstance(boxes, FactoredBoxes):
        return _factored_controller(task, boxes, inner, outer)
    N, M = boxes.n_cells, boxes.n_inputs
    idx = index if index is not None else predecessor_index(boxes)
    grid, inputs = boxes.grid, boxes.inputs
    lab = lambda pred: label(pred, inner, outer, N)  # noqa: E731
    stay = None if task.stay is None else lab(task.stay)
    zeros = np.zeros((1, N), np.int16)
    if task.kind == "safety":
        res = safety(boxes, stay, index=idx)
        good = res.good.reshape(N, M)
        return Controller(grid, inputs, "safety", res.winning[None], _first(good)[None], zeros,
                          ranked=np.array([False]), memory_names=("safe",), permissive=good)
    if task.kind in ("reach", "until"):
        goal = lab(task.goal)
        res = reach(boxes, goal, domain=stay, index=idx)
        return Controller(grid, inputs, task.kind, res.winning[None], res.choice[None], zeros,
                          res.value[None], np.array([True]), goal[None], ("reach",),
                          reach_allowed(boxes, res))
    if task.kind == "reach_safe":
        inv = safety(boxes, stay, index=idx)
        goal = lab(task.goal) & inv.winning
        res = reach(boxes, goal, domain=inv.winning, pair_ok=inv.good, index=idx)
        good = inv.good.reshape(N, M)
        safe_choice = _first(good)
        c0 = np.where(goal & res.winning, safe_choice, res.choice)
        nm0 = np.where(goal, 1, 0).astype(np.int16)
        winning = np.stack([res.winning, inv.winning])
        choice = np.stack([c0, safe_choice])
        nxt = np.stack([nm0, np.ones(N, np.int16)])
        value = np.stack([res.value, np.full(N, -1, np.int32)])
        return Controller(grid, inputs, "reach_safe", winning, choice, nxt, value,
                          np.array([True, False]), np.stack([goal, np.zeros(N, bool)]),
                          ("reach", "safe"), reach_allowed(boxes, res, pair_ok=inv.good),
                          initial=np.array([True, False]))
    if task.kind == "recurrence":
        return _recurrence_controller(task, boxes, lab, stay, idx)
    if task.kind == "persistence":
        res = persistence(boxes, lab(task.persist), stay, index=idx)
        ctrl = Controller(grid, inputs, "persistence", res.winning[None], res.choice[None], zeros,
                          ranked=np.array([False]), memory_names=("persist",), rank=res.rank)
        ctrl.iterations = res.iterations
        return ctrl
    raise AssertionError(f"unknown task kind {task.kind}")


def _factored_controller(task, boxes, inner, outer) -> Controller:
    """Reach and until on block tables (:func:`dqverify.games.onthefly.reach_on_the_fly`): the
    same winning region and values as the stored boxes' worklist; no permissive table (it
    would take a bit per pair)."""
    if task.kind not in ("reach", "until"):
        raise UnsupportedFormula(f"a factored abstraction solves reach, until and safety "
                                 f"automata only, not the fixed shape {task.kind!r}")
    N = boxes.n_cells
    lab = lambda pred: label(pred, inner, outer, N)  # noqa: E731
    goal = lab(task.goal)
    stay = None if task.stay is None else lab(task.stay)
    value, choice, levels = reach_on_the_fly(boxes, goal, stay)
    ctrl = Controller(boxes.grid, boxes.inputs, task.kind, (value >= 0)[None], choice[None],
                      np.zeros((1, N), np.int16), value[None], np.array([True]), goal[None],
                      ("reach",))
    ctrl.iterations = levels
    return ctrl


def response_monitor(responses, lab, N) -> Monitor:
    """The monitor of G (a_r -> F b_r), r < R: one "pending" bit per response.

    After reading a cell, bit r is (bit_r or a_r) and not b_r. Sound
    labelling for the refinement semantics: a_r is registered where it *may*
    hold (cells not surely outside a_r), b_r only where it surely holds.
    """
    R = len(responses)
    may_a = [~lab(Not(a)) for a, _ in responses]
    must_b = [lab(b) for _, b in responses]
    cls = np.zeros(N, np.int64)
    for r in range(R):
        cls += (may_a[r].astype(np.int64) + 2 * must_b[r].astype(np.int64)) * 4 ** r
    Q, L = 2 ** R, 4 ** R
    delta = np.zeros((Q, L), np.int64)
    for q in range(Q):
        for c in range(L):
            nq = 0
            for r in range(R):
                a, b = (c >> (2 * r)) & 1, (c >> (2 * r + 1)) & 1
                pend = ((q >> r) & 1) | a
                nq |= (pend & (1 - b)) << r
            delta[q, c] = nq
    return Monitor(delta, cls, 0)


def _recurrence_controller(task, boxes, lab, stay, idx) -> Controller:
    """Patrolling (and response) controller; memory = (target index, monitor state read so far)."""
    N, M = boxes.n_cells, boxes.n_inputs
    mon = response_monitor(task.responses, lab, N) if task.responses else None
    Q = 1 if mon is None else mon.Q
    targets = [np.broadcast_to(lab(t), (Q, N)) for t in task.targets]
    for r in range(len(task.responses)):  # "bit r clear" is visited infinitely often
        idle = ((np.arange(Q) >> r) & 1) == 0
        targets.append(np.broadcast_to(idle[:, None], (Q, N)))
    rec = recurrence(boxes, [t if mon is not None else t[0] for t in targets], stay, index=idx,
                     monitor=mon)
    k = len(targets)
    exit_choice = _first(rec.exit_ok.reshape(Q * N, M)).reshape(Q, N)
    modes = [(r.value.reshape(Q, N), r.choice.reshape(Q, N)) for r in rec.modes]
    tgt = [t.reshape(Q, N) for t in targets]
    K = k * Q
    delta = mon.delta if mon is not None else np.zeros((1, 1), np.int64)
    labc = mon.lab if mon is not None else np.zeros(N, np.int64)
    cells = np.arange(N)
    winning = np.zeros((K, N), bool)
    choice = np.full((K, N), -1, np.int32)
    nxt = np.zeros((K, N), np.int16)
    value = np.full((K, N), -1, np.int32)
    goal = np.zeros((K, N), bool)
    for mode in range(k):
        val, ch = modes[mode]
        for qp in range(Q):
            m = mode * Q + qp
            qt = delta[qp, labc]  # monitor state after reading each cell
            v = val[qt, cells]
            at = v == 0
            winning[m] = v >= 0
            value[m] = v
            choice[m] = np.where(at, exit_choice[qt, cells], ch[qt, cells])
            nxt[m] = np.where(at, ((mode + 1) % k) * Q + qt, mode * Q + qt)
            goal[m] = tgt[mode][qt, cells]
    names = [f"to {t}" for t in task.targets] + [f"serve {a} -> F {b}" for a, b in task.responses]
    mem_names = tuple(f"{names[mm // Q]}" + (f" (pending {mm % Q:b})" if Q > 1 else "")
                      for mm in range(K))
    initial = (np.arange(K) % Q) == (mon.q0 if mon is not None else 0)
    ctrl = Controller(grid=boxes.grid, inputs=boxes.inputs, kind="recurrence", winning=winning,
                      choice=choice, next_memory=nxt, value=value, ranked=np.ones(K, bool),
                      goal=goal, memory_names=mem_names, initial=initial,
                      mode_of=np.arange(K) // Q)
    ctrl.recurrence_set = rec.Z if mon is None else rec.Z.any(axis=0)
    ctrl.iterations = rec.iterations
    return ctrl


def automaton_controller(dpa, model, inner: dict, outer: dict, pipe_letters=None) -> Controller:
    """The controller of the parity game on ``model`` × ``dpa`` (:mod:`dqverify.games.product`):
    memory = automaton state, moved by the letter of the measured state. With
    ``pipe_letters`` a pair is kept at an automaton state only where the letters its flow may
    show between samples are steady there (:func:`dqverify.games.dpa.steady_pairs`)."""
    log = logging.getLogger("dqverify.games")
    boxes = isinstance(model, (FactoredBoxes, TransitionBoxes))
    safety = boxes and is_safety_automaton(dpa)
    sweeps = boxes and sweep_priorities(dpa) <= MAX_SWEEP_PRIORITIES
    log.info("automaton: %d states, %d atoms, priorities %s; %s", dpa.n_states,
             len(dpa.atoms), sorted(set(int(p) for p in dpa.priority)),
             "a safety automaton: solved by sweeps" if safety else
             "Zielonka's algorithm with attractors by sweeps" if sweeps else
             "building the product")
    if safety:
        # a safety game: sweeps, nothing per (automaton state, pair), in memory or in tiles
        res, cls, must, may = solve_safety_product(model, dpa, inner, outer, pipe_letters)
    elif sweeps:
        res, cls, must, may = solve_parity_product(model, dpa, inner, outer, pipe_letters)
    elif isinstance(model, FactoredBoxes):
        raise UnsupportedFormula(f"the automaton has {sweep_priorities(dpa)} priorities; a "
                                 f"factored abstraction solves at most "
                                 f"{MAX_SWEEP_PRIORITIES}")
    else:
        game = ProductGame(model, dpa, inner, outer, pipe_letters)
        log.info("product: %d post, %d pre nodes, %d pairs (%.3f s); solving the parity game",
                 int(game.full.post.sum()), int(game.full.pre.sum()),
                 int(game.full.pair.sum()), game.build_s)
        res = game.solve()
        cls, must, may = game.cls, game.must, game.may
    Q, N = res.win_post.shape
    names = tuple(f"q{q} (priority {int(dpa.priority[q])})" for q in range(Q))
    ctrl = Controller(grid=model.grid, inputs=model.inputs, kind="automaton",
                      winning=res.win_post, choice=res.choice,
                      next_memory=np.full((Q, N), -1, np.int16), memory_names=names,
                      initial=np.zeros(Q, bool), automaton=dpa,
                      start_winning=res.win_pre[dpa.initial].copy(), cell_class=cls,
                      class_must=must, class_may=may)
    ctrl.product_stats = res.stats
    return ctrl
