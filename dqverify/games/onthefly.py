"""Safety games on the product with a safety automaton, with successor boxes assembled on the fly.

Where it applies
----------------
A deterministic parity automaton is a *safety automaton* when every state from which some word
is still accepted has an even priority: a run is then accepting iff it never enters a state
from which no word is accepted (the rejecting states R, ``DPA.verdicts() == -1``). OmegaThreads'
quadrotor formula is one (its automaton: 4 states, one rejecting sink). On the product of an
abstraction with such an automaton the parity game of :mod:`dqverify.games.product` is a safety
game — the controller keeps the automaton out of R — and its winning region is the greatest
fixed point

    W(q, c) = q ∉ R  ∧  ∃ j enabled at c: ∀ c′ ∈ box(c, j): ∀ t ∈ δ(q, letters(c′)): W(t, c′)

over post nodes (c, q) (the product's layers, :mod:`dqverify.games.product`: the environment
picks the letter of c′ among those the cell allows, so the next automaton state is any of
δ(q, σ′)). States where the automaton accepts every continuation are won outright (no input,
``choice`` −1), as in the parity route.

How it is computed
------------------
Nothing is stored per (cell, input) pair: no boxes, no predecessor index, no counters. Each post
node keeps a *witness* input; a sweep over the cells re-checks the witness of every live node
(its box assembled from the block tables of :mod:`dqverify.abstractions.factored`, or read
from stored boxes) and searches the other inputs only where the witness broke; a node without
a good input dies. Sweeps repeat until one changes nothing. A sweep reads the live set of the
previous one and writes its deaths into a copy (Kleene iteration from the top: the iterates
decrease and contain the greatest fixed point, and the first one a sweep leaves unchanged is
it). Reading only the previous sweep makes every sweep, and so the whole run, independent of
the threads and of the tiles the cells are visited in: in memory and in tiles the same
controller, byte for byte. The cost of a sweep is one box check per live node where nothing
changed; memory is O(Q·N) bytes.

The controller's input at each won node is chosen afterwards: the smallest input index whose
box stays in the winning region.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numba import njit, prange

from ..abstractions.factored import FactoredBoxes, _row_bases, factored_box, single_block
from ..abstractions.succ import cursor_advance, cursor_cell
from .dpa import DPA
from .product import ProductResult, _tables, class_letters, letter_classes

__all__ = ["is_safety_automaton", "solve_safety_product", "reach_on_the_fly"]

log = logging.getLogger(__name__)


def is_safety_automaton(dpa: DPA) -> bool:
    """Every state from which some word is accepted has an even priority."""
    v = dpa.verdicts()
    return bool(np.all((v == -1) | (dpa.priority % 2 == 0)))


@njit(cache=True, inline="always")
def _box_ok(tabs, rb, j, q, alive, cls, T_off, T, Q, lo, hi, cur):
    """The pair (c, j) (row bases ``rb`` of c) is enabled and every successor c′ has every
    next state t ∈ δ(q, letters(c′)) alive."""
    if not factored_box(j, tabs, rb, lo, hi):
        return False
    cur[:] = lo
    while True:
        c2 = cursor_cell(cur, tabs[0], tabs[1])
        r = cls[c2] * Q + q
        for y in range(T_off[r], T_off[r + 1]):
            if not alive[T[y], c2]:
                return False
        if not cursor_advance(cur, lo, hi):
            return True


@njit(cache=True, parallel=True)
def _sweep(tabs, excluded, M, active, sure, alive, nxt, witness, cls, T_off, T, c0, c1):
    """One sweep over the cells c0..c1-1 (module docstring): reads ``alive``, writes the
    deaths into ``nxt``; returns the nodes killed."""
    Q, N = alive.shape
    n = len(tabs[0])
    B = len(tabs[3])
    killed = np.zeros(c1 - c0, np.int64)
    for c in prange(c0, c1):
        rb = np.empty(B, np.int64)
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        cur = np.empty(n, np.int64)
        based = False
        for q in range(Q):
            if not active[q] or not alive[q, c] or sure[q]:
                continue
            if excluded[c]:
                nxt[q, c] = False
                killed[c - c0] += 1
                continue
            if not based:
                _row_bases(c, tabs, rb)
                based = True
            w = witness[q, c]
            if w >= 0 and _box_ok(tabs, rb, w, q, alive, cls, T_off, T, Q, lo, hi, cur):
                continue
            found = -1
            for j in range(M):
                if j != w and _box_ok(tabs, rb, j, q, alive, cls, T_off, T, Q, lo, hi, cur):
                    found = j
                    break
            witness[q, c] = found
            if found < 0:
                nxt[q, c] = False
                killed[c - c0] += 1
    return killed.sum()


@njit(cache=True, parallel=True)
def _choose(tabs, M, active, sure, alive, cls, T_off, T, choice, c0, c1):
    """choice[q, c] for the cells c0..c1-1: the smallest input whose box stays in the fixed
    point (−1 elsewhere)."""
    Q, N = alive.shape
    n = len(tabs[0])
    B = len(tabs[3])
    for c in prange(c0, c1):
        rb = np.empty(B, np.int64)
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        cur = np.empty(n, np.int64)
        _row_bases(c, tabs, rb)
        for q in range(Q):
            choice[q, c] = -1
            if not active[q] or sure[q] or not alive[q, c]:
                continue
            for j in range(M):
                if _box_ok(tabs, rb, j, q, alive, cls, T_off, T, Q, lo, hi, cur):
                    choice[q, c] = j
                    break


@njit(cache=True, parallel=True)
def _pre_won(alive, cls, T_off, T, win_pre):
    """win_pre[q, c]: every state the letters of c lead q to is won."""
    Q, N = alive.shape
    for c in prange(N):
        for q in range(Q):
            r = cls[c] * Q + q
            ok = True
            for y in range(T_off[r], T_off[r + 1]):
                if not alive[T[y], c]:
                    ok = False
                    break
            win_pre[q, c] = ok


def _source(model) -> tuple:
    """(tables, cell ranges, hand_back, finish) of a model the sweeps read: block tables in one
    piece, or stored boxes by their back-end's cell ranges, each tile's pages handed back
    after it is read and every page at the end."""
    if isinstance(model, FactoredBoxes):
        return model.tables(), [(0, model.n_cells)], lambda: None, lambda: None
    return (single_block(model), model.backend.cell_ranges(model.n_cells),
            lambda: model.backend.touch(model.lo, model.hi), model.backend.flush)


def solve_safety_product(model, dpa: DPA, inner: dict, outer: dict) -> tuple:
    """Solve the game of ``model`` × ``dpa`` for a safety automaton (module docstring):
    ``model`` is a :class:`~dqverify.abstractions.factored.FactoredBoxes` or stored
    :class:`~dqverify.abstractions.uniform.TransitionBoxes`, in memory or in tiles (the sweeps
    visit the back-end's cell ranges one after the other and hand each tile's pages back:
    the same arithmetic in the same order, so the same result). Returns (ProductResult, cls,
    must, may): the winning pre and post nodes, the controller's inputs and the letter
    classes of the cells (what :func:`dqverify.games.synthesize.automaton_controller`
    stores)."""
    if not is_safety_automaton(dpa):
        raise ValueError("not a safety automaton")
    t0 = time.perf_counter()
    N, M, Q = model.n_cells, model.n_inputs, dpa.n_states
    cls, must, may = letter_classes(dpa.atoms, inner, outer, N)
    letters = class_letters(must, may, dpa.n_letters)
    T_off, T, _, _ = _tables(dpa, letters)
    tabs, ranges, handed_back, finish = _source(model)
    verdict = dpa.verdicts()
    rejecting = verdict == -1
    sure = verdict == 1
    # the states post nodes can have: reached from the initial state by one letter or more
    reach = np.zeros(Q, bool)
    frontier = np.unique(dpa.delta[dpa.initial])
    while len(frontier):
        reach[frontier] = True
        step = np.unique(dpa.delta[frontier])
        frontier = step[~reach[step]]
    active = reach & ~rejecting
    alive = np.zeros((Q, N), bool)
    alive[active] = True
    alive[sure] = True
    witness = np.full((Q, N), -1, np.int32 if M > 32000 else np.int16)
    nxt = alive.copy()
    sweeps = 0
    while True:
        killed = 0
        for c0, c1 in ranges:
            killed += int(_sweep(tabs, model.excluded, M, active, sure, alive, nxt, witness,
                                 cls, T_off, T, c0, c1))
            handed_back()
        alive[...] = nxt
        sweeps += 1
        msg = (f"safety automaton: sweep {sweeps}: {killed:,} nodes lost, "
               f"{int(alive[active & ~sure].sum()):,} live")
        log.info(msg)
        if killed == 0:
            break
    del witness, nxt
    choice = np.full((Q, N), -1, np.int32)
    for c0, c1 in ranges:
        _choose(tabs, M, active, sure, alive, cls, T_off, T, choice, c0, c1)
        handed_back()
    finish()
    win_pre = np.zeros((Q, N), bool)
    _pre_won(alive, cls, T_off, T, win_pre)
    win_post = alive & (active | sure)[:, None]
    stats = {"automaton_states": Q, "letter_classes": len(letters),
             "product_post_nodes": int(active.sum()) * N, "sweeps": sweeps,
             "route": "safety automaton, boxes on the fly",
             "solve_s": round(time.perf_counter() - t0, 6)}
    return ProductResult(win_pre, win_post, choice, stats), cls, must, may


@njit(cache=True, inline="always")
def _box_below(tabs, rb, j, value, k, lo, hi, cur):
    """The pair (c, j) is enabled and every successor has a value in [0, k)."""
    if not factored_box(j, tabs, rb, lo, hi):
        return False
    cur[:] = lo
    while True:
        v = value[cursor_cell(cur, tabs[0], tabs[1])]
        if v < 0 or v >= k:
            return False
        if not cursor_advance(cur, lo, hi):
            return True


@njit(cache=True, parallel=True)
def _reach_sweep(tabs, excluded, M, stay, value, choice, k, c0, c1):
    """Level k of the least fixed point over the cells c0..c1-1: a cell of ``stay`` not yet
    won joins with the smallest input whose successors all have values below k (cells joining
    in this sweep have value k, so what a sweep reads is the previous sweeps' result whatever
    the threads do). Returns the cells joined."""
    n = len(tabs[0])
    B = len(tabs[3])
    joined = np.zeros(c1 - c0, np.int64)
    for c in prange(c0, c1):
        if value[c] >= 0 or not stay[c] or excluded[c]:
            continue
        rb = np.empty(B, np.int64)
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        cur = np.empty(n, np.int64)
        _row_bases(c, tabs, rb)
        for j in range(M):
            if _box_below(tabs, rb, j, value, k, lo, hi, cur):
                value[c] = k
                choice[c] = j
                joined[c - c0] = 1
                break
    return joined.sum()


def reach_on_the_fly(model, goal, stay=None) -> tuple:
    """The reachability game (``F goal``, or ``stay U goal``) on ``model`` (block tables or
    stored boxes) by sweeps, nothing stored per pair: (value, choice, sweeps). ``value[c]`` is
    the level at which c was won (0 on the goal, −1 where the goal cannot be forced): a ranking
    that decreases strictly along the controller's input ``choice[c]`` (−1 on the goal and
    outside), the smallest input index whose successors all have smaller values."""
    N, M = model.n_cells, model.n_inputs
    tabs, ranges, handed_back, finish = _source(model)
    goal = np.asarray(goal, bool)
    stay = np.ones(N, bool) if stay is None else np.asarray(stay, bool)
    value = np.where(goal, 0, -1).astype(np.int32)
    choice = np.full(N, -1, np.int32)
    k = 0
    while True:
        k += 1
        joined = 0
        for c0, c1 in ranges:
            joined += int(_reach_sweep(tabs, model.excluded, M, stay, value, choice, k, c0,
                                       c1))
            handed_back()
        log.info("reach on the fly: level %d: %s cells joined, %s won", k, f"{joined:,}",
                 f"{int((value >= 0).sum()):,}")
        if joined == 0:
            break
    finish()
    return value, choice, k
