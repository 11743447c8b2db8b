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

import numba
import numpy as np
from numba import njit, prange

from ..abstractions.factored import FactoredBoxes, _row_bases, factored_box, single_block
from ..abstractions.succ import cursor_advance, cursor_cell
from .dpa import DPA
from .parity import compress_priorities
from .product import ProductResult, _tables, class_letters, letter_classes, veto_tables

__all__ = ["is_safety_automaton", "solve_safety_product", "reach_on_the_fly",
           "solve_parity_product", "sweep_priorities", "MAX_SWEEP_PRIORITIES", "LocalCells",
           "sweep_cells"]

log = logging.getLogger(__name__)


def is_safety_automaton(dpa: DPA) -> bool:
    """Every state from which some word is accepted has an even priority."""
    v = dpa.verdicts()
    return bool(np.all((v == -1) | (dpa.priority % 2 == 0)))


#: what a successor post node must avoid in :func:`_pair_avoids`
_GOOD, _ESCAPES, _IN_GAME, _INSIDE = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _pair_avoids(mode, tabs, rb, j, q, G, D, A, cls, T_off, T, Q, lo, hi, cur, pid, vc, vok):
    """(c, j) is enabled and none of its successor post nodes (t, c′) lies in D (a pair of
    the sub-game), nor, by ``mode``: ``_GOOD`` (the controller's test) in G outside A, so
    every one in G lies in A; ``_ESCAPES`` (the environment's) in A, so the controller avoids
    A through it; ``_IN_GAME``: nothing more. ``pid`` = c·M + j; ``vc``/``vok``: the letters
    between samples (empty ``vc``: none), the pair is kept at q only where
    ``vok[vc[pid], q]`` (:func:`dqverify.games.dpa.steady_pairs`)."""
    if len(vc) and (vc[pid] < 0 or not vok[vc[pid], q]):
        return False
    if not factored_box(j, tabs, rb, lo, hi):
        return False
    cur[:] = lo
    while True:
        c2 = cursor_cell(cur, tabs[0], tabs[1])
        r = cls[c2] * Q + q
        for y in range(T_off[r], T_off[r + 1]):
            t = T[y]
            if mode == _INSIDE:
                if not A[t, c2]:
                    return False
                continue
            if D[t, c2]:
                return False
            if mode == _GOOD and G[t, c2] and not A[t, c2]:
                return False
            if mode == _ESCAPES and A[t, c2]:
                return False
        if not cursor_advance(cur, lo, hi):
            return True


@njit(cache=True, parallel=True)
def _sweep(tabs, excluded, M, active, sure, alive, nxt, witness, cls, T_off, T, vc, vok,
           c0, c1):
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
            if w >= 0 and _pair_avoids(_INSIDE, tabs, rb, w, q, alive, alive, alive, cls,
                                       T_off, T, Q, lo, hi, cur, c * M + w, vc, vok):
                continue
            found = -1
            for j in range(M):
                if j != w and _pair_avoids(_INSIDE, tabs, rb, j, q, alive, alive, alive, cls,
                                           T_off, T, Q, lo, hi, cur, c * M + j, vc, vok):
                    found = j
                    break
            witness[q, c] = found
            if found < 0:
                nxt[q, c] = False
                killed[c - c0] += 1
    return killed.sum()


@njit(cache=True, parallel=True)
def _choose(tabs, M, active, sure, alive, cls, T_off, T, vc, vok, choice, c0, c1):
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
                if _pair_avoids(_INSIDE, tabs, rb, j, q, alive, alive, alive, cls, T_off, T,
                                Q, lo, hi, cur, c * M + j, vc, vok):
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


@njit(cache=True)
def _block_offsets(tabs, per):
    """The offset range of :func:`_offset_range` read off block tables: per coordinate, over
    the enabled rows of its block's table (a superset of the rows enabled pairs combine, so
    a wider range, never a narrower one), in one pass over the tables instead of the pairs."""
    strides, npts, bstride, row0, Mb, jb, block_of, first, LO, HI = tabs
    n = len(strides)
    B = len(row0)
    big = 1 << 40
    omin = np.full(n, big, np.int64)
    omax = np.full(n, -big, np.int64)
    for b in range(B):
        end = row0[b + 1] if b + 1 < B else LO.shape[0]
        for r in range(row0[b], end):
            if LO[r, first[b]] < 0:
                continue
            cb = (r - row0[b]) // Mb[b]
            for k in range(n):
                if block_of[k] != b:
                    continue
                x = (cb // bstride[b, k]) % npts[k]
                o = LO[r, k] - x
                if per[k]:
                    if o > npts[k] // 2:
                        o -= npts[k]
                    elif o < -(npts[k] // 2):
                        o += npts[k]
                omin[k] = min(omin[k], o)
                omax[k] = max(omax[k], o + HI[r, k] - LO[r, k])
    return omin, omax


@njit(cache=True, parallel=True)
def _block_live(tabs, M, live, c0, c1):
    """live[c] for the cells c0..c1-1 of block tables: some input is enabled in every block."""
    strides, npts, bstride, row0, Mb, jb, block_of, first, LO, HI = tabs
    B = len(row0)
    for c in prange(c0, c1):
        rb = np.empty(B, np.int64)
        _row_bases(c, tabs, rb)
        for j in range(M):
            ok = True
            for b in range(B):
                if LO[rb[b] + jb[b, j], first[b]] < 0:
                    ok = False
                    break
            if ok:
                live[c] = True
                break


class LocalCells:
    """The sweep kernels over the cells of ``model`` in this process: its back-end's cell
    ranges (or ``ranges``, a dask worker's own), each tile's pages handed back after it is
    read. The games below drive it through a few calls on (automaton state, cell) masks they
    own; :class:`dqverify.distributed.RemoteCells` answers the same calls from the dask
    workers that hold the boxes (the back-end's ``sweep_cells`` picks one)."""

    def __init__(self, model, letters, ranges=None):
        self.tabs, own, self.handed_back, self.finish = _source(model)
        self.ranges = own if ranges is None else [tuple(r) for r in ranges]
        self.excluded, self.M = model.excluded, model.n_inputs
        self.cls, self.T_off, self.T, self.vc, self.vok = letters
        self.blocks = isinstance(model, FactoredBoxes)

    def _run(self, kernel, *args) -> int:
        total = 0
        for c0, c1 in self.ranges:
            out = kernel(self.tabs, *args, c0, c1)
            total += 0 if out is None else int(out)
            self.handed_back()
        return total

    def offset_range(self, per) -> tuple:
        """(omin, omax, live) over these cells (:func:`_offset_range`; on block tables
        :func:`_block_offsets` and :func:`_block_live`); excluded cells are not live."""
        n = len(self.tabs[0])
        omin = np.full(n, 1 << 40, np.int64)
        omax = np.full(n, -(1 << 40), np.int64)
        live = np.zeros(len(self.excluded), bool)
        if self.blocks:  # from the tables, and the live cells by enabled checks only
            omin, omax = _block_offsets(self.tabs, per)
            self._run(_block_live, self.M, live)
            return omin, omax, live & ~self.excluded
        for c0, c1 in self.ranges:
            a, b = _offset_range(self.tabs, self.M, per, c0, c1, 4 * numba.get_num_threads(),
                                 live)
            omin, omax = np.minimum(omin, a), np.maximum(omax, b)
            self.handed_back()
        return omin, omax, live & ~self.excluded

    # ---------------------------------------------------------------- safety automata
    def safety_begin(self, active, sure, alive) -> None:
        Q, N = alive.shape
        self.active, self.sure, self.alive = active, sure, alive
        self.nxt = alive.copy()
        self.witness = np.full((Q, N), -1, np.int32 if self.M > 32000 else np.int16)

    def safety_sweep(self) -> int:
        """One sweep; ``alive`` becomes its result. Returns the nodes lost."""
        killed = self._run(_sweep, self.excluded, self.M, self.active, self.sure, self.alive,
                           self.nxt, self.witness, self.cls, self.T_off, self.T, self.vc,
                           self.vok)
        self.alive[...] = self.nxt
        return killed

    def safety_choose(self, choice) -> None:
        self.witness = self.nxt = None
        self._run(_choose, self.M, self.active, self.sure, self.alive, self.cls, self.T_off,
                  self.T, self.vc, self.vok, choice)

    # ---------------------------------------------------------------- attractors
    def attract_begin(self, player, G, D, A) -> None:
        self.player, self.G, self.D, self.A = player, G, D, A

    def attract_level(self, cand, choice, new) -> int:
        """One level: the nodes forced into A go to ``new`` (the controller's inputs to
        ``choice``); returns their number."""
        return self._run(_attract_level, self.excluded, self.M, self.player, self.G, self.D,
                         self.A, cand, self.cls, self.T_off, self.T, self.vc, self.vok, choice,
                         new)

    def attract_add(self, new) -> None:
        self.A |= new

    def stay_choice(self, D, nodes, choice) -> None:
        self._run(_stay_choice, self.excluded, self.M, D, nodes, self.cls, self.T_off, self.T,
                  self.vc, self.vok, choice)


def sweep_cells(model, letters):
    """The :class:`LocalCells` of ``model``, or its back-end's remote twin."""
    backend = getattr(model, "backend", None)
    if backend is None:
        return LocalCells(model, letters)
    return backend.sweep_cells(LocalCells, model, letters)


def _post_states(dpa: DPA) -> np.ndarray:
    """The states post nodes can have: reached from the initial state by one letter or more."""
    reach = np.zeros(dpa.n_states, bool)
    frontier = np.unique(dpa.delta[dpa.initial])
    while len(frontier):
        reach[frontier] = True
        step = np.unique(dpa.delta[frontier])
        frontier = step[~reach[step]]
    return reach


def _post_nodes(dpa: DPA, letters, cls, reach) -> np.ndarray:
    """(Q, N): the post nodes a run can be at, (t, c) with t = δ(p, σ) for a state p the
    automaton can be in before reading c (the initial state or a post state, ``reach``) and a
    letter σ of c. The set is closed under successors (t is a post state), so the game on it
    is the same game; on an obstacle only the rejecting state is left, and so on."""
    before = reach.copy()
    before[dpa.initial] = True
    post_of = np.zeros((len(letters), dpa.n_states), bool)
    for k, lets in enumerate(letters):
        if len(lets):
            post_of[k, np.unique(dpa.delta[np.flatnonzero(before)][:, lets])] = True
    return np.ascontiguousarray((post_of & reach[None, :]).T[:, cls])


def solve_safety_product(model, dpa: DPA, inner: dict, outer: dict, pipe_letters=None) -> tuple:
    """Solve the game of ``model`` × ``dpa`` for a safety automaton (module docstring):
    ``model`` is a :class:`~dqverify.abstractions.factored.FactoredBoxes` or stored
    :class:`~dqverify.abstractions.uniform.TransitionBoxes`, in memory or in tiles (the sweeps
    visit the back-end's cell ranges one after the other and hand each tile's pages back:
    the same arithmetic in the same order, so the same result). Returns (ProductResult, cls,
    must, may): the winning pre and post nodes, the controller's inputs and the letter
    classes of the cells (what :func:`dqverify.games.synthesize.automaton_controller`
    stores). ``pipe_letters``: the letters between samples
    (:func:`~dqverify.games.product.veto_tables`)."""
    if not is_safety_automaton(dpa):
        raise ValueError("not a safety automaton")
    t0 = time.perf_counter()
    N, Q = model.n_cells, dpa.n_states
    cls, must, may = letter_classes(dpa.atoms, inner, outer, N)
    letters = class_letters(must, may, dpa.n_letters)
    T_off, T, _, _ = _tables(dpa, letters)
    cells = sweep_cells(model, (cls, T_off, T, *veto_tables(dpa, pipe_letters)))
    verdict = dpa.verdicts()
    rejecting = verdict == -1
    sure = verdict == 1
    reach = _post_states(dpa)
    active = reach & ~rejecting
    # live at first: the post nodes a run can be at whose state is not rejecting
    alive = _post_nodes(dpa, letters, cls, reach) & ~rejecting[:, None]
    nodes = int(alive.sum())
    cells.safety_begin(active, sure, alive)
    sweeps = 0
    while True:
        killed = cells.safety_sweep()
        sweeps += 1
        msg = (f"safety automaton: sweep {sweeps}: {killed:,} nodes lost, "
               f"{int(alive[active & ~sure].sum()):,} live")
        log.info(msg)
        if killed == 0:
            break
    choice = np.full((Q, N), -1, np.int32)
    cells.safety_choose(choice)
    cells.finish()
    win_pre = np.zeros((Q, N), bool)
    _pre_won(alive, cls, T_off, T, win_pre)
    win_post = alive & (active | sure)[:, None]
    stats = {"automaton_states": Q, "letter_classes": len(letters),
             "product_post_nodes": nodes, "sweeps": sweeps,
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


# ---------------------------------------------------------------------------- parity games
#
# Zielonka's algorithm on the product of boxes and a deterministic parity automaton, with
# every attractor computed by sweeps and nothing stored per (automaton state, pair).
#
# The game. Post nodes v = (q, c) belong to the controller, who picks an input j; the
# environment then picks a cell c′ of box(c, j) and a state t ∈ δ(q, letters(c′)), and the
# play is at post node (t, c′) (the pre and pair layers of :mod:`dqverify.games.product`
# folded into the environment's move). Priorities are the automaton's, max-even.
#
# Sub-games without pair masks. Zielonka removes attractors from the game: what is left after
# removing an attractor of player i is a trap for i. A pair (v, j) is an environment node:
# when the environment's attractor is removed, a pair with a successor inside it goes with it
# (the environment can move there), while its post node may stay (another input avoids it);
# when the controller's attractor is removed, every pair of a removed post node goes with it
# and the others keep their remaining successors. So the pairs of a sub-game G are exactly
# the enabled pairs of G's post nodes none of whose successors lies in D, the union of the
# environment attractors removed on the way down to G, and the environment picks among the
# successors in G. One more (Q, N) mask per frame, D, stands for the Q × pairs masks of the
# stored product.
#
# The attractors, level by level. Level k adds the nodes that can be forced into the level
# k − 1 set in one step, reading only that set (so the result does not depend on threads or
# tiles); the controller's input at a node joining its attractor is the smallest input whose
# successors in G all lie in the previous level's set — a choice that depends only on the
# levels, so the same controller, byte for byte, in memory and in tiles. A node can only join
# at level k if one of its successors joined at level k − 1: a level re-examines only the
# cells within the offset range of the boxes of the cells that just joined (a dilation of
# that mask by the smallest and largest offset from a cell to its boxes).

#: most distinct (compressed) priorities the sweeps solve (their recursion depth)
MAX_SWEEP_PRIORITIES = 64
#: an attractor running longer than this logs its levels at this interval
PROGRESS_SECONDS = 10.0


@njit(cache=True, parallel=True)
def _attract_level(tabs, excluded, M, player, G, D, A, cand, cls, T_off, T, vc, vok, choice,
                   new, c0, c1):
    """One level of ``player``'s attractor over the candidate cells of c0..c1-1: marks in
    ``new`` the nodes of G \\ A forced into A in one step (the controller's input into
    ``choice``); returns their number. Reads A, writes only ``new`` and ``choice``."""
    Q, N = G.shape
    n = len(tabs[0])
    B = len(tabs[3])
    joined = np.zeros(c1 - c0, np.int64)
    for c in prange(c0, c1):
        if not cand[c]:
            continue
        rb = np.empty(B, np.int64)
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        cur = np.empty(n, np.int64)
        based = False
        for q in range(Q):
            if not G[q, c] or A[q, c]:
                continue
            if not based:
                _row_bases(c, tabs, rb)
                based = True
            if player == 0:
                if excluded[c]:
                    continue
                for j in range(M):
                    if _pair_avoids(_GOOD, tabs, rb, j, q, G, D, A, cls, T_off, T, Q, lo, hi,
                                    cur, c * M + j, vc, vok):
                        new[q, c] = True
                        choice[q, c] = j
                        joined[c - c0] += 1
                        break
            else:
                forced = True
                if not excluded[c]:
                    for j in range(M):
                        if _pair_avoids(_ESCAPES, tabs, rb, j, q, G, D, A, cls, T_off, T, Q,
                                        lo, hi, cur, c * M + j, vc, vok):
                            forced = False
                            break
                if forced:
                    new[q, c] = True
                    joined[c - c0] += 1
    return joined.sum()


@njit(cache=True, parallel=True)
def _stay_choice(tabs, excluded, M, D, nodes, cls, T_off, T, vc, vok, choice, c0, c1):
    """choice[q, c] for the ``nodes`` of cells c0..c1-1: the smallest input that is a pair of
    the sub-game (the environment then stays in it)."""
    Q, N = D.shape
    n = len(tabs[0])
    B = len(tabs[3])
    for c in prange(c0, c1):
        if excluded[c]:
            continue
        rb = np.empty(B, np.int64)
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        cur = np.empty(n, np.int64)
        based = False
        for q in range(Q):
            if not nodes[q, c]:
                continue
            if not based:
                _row_bases(c, tabs, rb)
                based = True
            for j in range(M):
                if _pair_avoids(_IN_GAME, tabs, rb, j, q, D, D, D, cls, T_off, T, Q, lo, hi,
                                cur, c * M + j, vc, vok):
                    choice[q, c] = j
                    break


@njit(cache=True, parallel=True)
def _offset_range(tabs, M, per, c0, c1, chunks, live):
    """Per dimension the smallest and largest offset from a cell to the boxes of its enabled
    pairs, over the cells c0..c1-1 (periodic coordinates taken to the nearest image): every
    successor c′ of a cell c has omin ≤ c′ − c ≤ omax coordinate-wise (omin > omax: no
    enabled pair); ``live[c]``: c has an enabled pair."""
    strides, npts = tabs[0], tabs[1]
    n = len(strides)
    B = len(tabs[3])
    big = 1 << 40
    lo_t = np.full((chunks, n), big, np.int64)
    hi_t = np.full((chunks, n), -big, np.int64)
    size = (c1 - c0 + chunks - 1) // chunks
    for t in prange(chunks):
        rb = np.empty(B, np.int64)
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        x = np.empty(n, np.int64)
        for c in range(c0 + t * size, min(c1, c0 + (t + 1) * size)):
            _row_bases(c, tabs, rb)
            for k in range(n):
                x[k] = (c // strides[k]) % npts[k]
            for j in range(M):
                if not factored_box(j, tabs, rb, lo, hi):
                    continue
                live[c] = True
                for k in range(n):
                    o = lo[k] - x[k]
                    if per[k]:
                        if o > npts[k] // 2:
                            o -= npts[k]
                        elif o < -(npts[k] // 2):
                            o += npts[k]
                    if o < lo_t[t, k]:
                        lo_t[t, k] = o
                    if o + hi[k] - lo[k] > hi_t[t, k]:
                        hi_t[t, k] = o + hi[k] - lo[k]
    omin = np.full(n, big, np.int64)
    omax = np.full(n, -big, np.int64)
    for t in range(chunks):
        for k in range(n):
            omin[k] = min(omin[k], lo_t[t, k])
            omax[k] = max(omax[k], hi_t[t, k])
    return omin, omax


def _window_any(arr, axis, a, b, periodic):
    """out[..., i, ...] = any(arr[..., i + s, ...] for a ≤ s ≤ b) along ``axis`` (indices
    wrapped where ``periodic``, else clipped to the axis)."""
    n = arr.shape[axis]
    w = b - a + 1
    if w <= 0:
        return np.zeros_like(arr)
    if periodic and w >= n:
        return np.broadcast_to(arr.any(axis=axis, keepdims=True), arr.shape).copy()
    if periodic:
        ext = np.take(arr, np.arange(a, n + b) % n, axis=axis)
        start, stop = np.arange(n), np.arange(n) + w
    else:
        ext = arr
        i = np.arange(n)
        start, stop = np.clip(i + a, 0, n), np.clip(i + b + 1, 0, n)
    shape = list(ext.shape)
    shape[axis] = 1
    cs = np.concatenate([np.zeros(shape, np.int32), np.cumsum(ext, axis=axis,
                                                               dtype=np.int32)], axis=axis)
    return (np.take(cs, stop, axis=axis) - np.take(cs, start, axis=axis)) > 0


class _SweepParity:
    """The state of :func:`solve_parity_product` (the comment above): the model's tables, the
    automaton's letter tables and the offset range of the boxes."""

    def __init__(self, model, dpa: DPA, inner: dict, outer: dict, pipe_letters=None):
        self.N, self.M, self.Q = model.n_cells, model.n_inputs, dpa.n_states
        self.dpa = dpa
        self.cls, self.must, self.may = letter_classes(dpa.atoms, inner, outer, self.N)
        self.letters = class_letters(self.must, self.may, dpa.n_letters)
        self.T_off, self.T, _, _ = _tables(dpa, self.letters)
        self.cells = sweep_cells(model, (self.cls, self.T_off, self.T,
                                         *veto_tables(dpa, pipe_letters)))
        self.vetoed = pipe_letters is not None
        self.excluded = model.excluded
        g = model.grid
        self.per = np.asarray(g.periodic_mask, bool)
        self.strides = np.asarray(g.strides, np.int64)
        self.npts = np.asarray(g.npts, np.int64)
        t0 = time.perf_counter()
        self.omin, self.omax, self.live = self.cells.offset_range(self.per)
        log.info("parity on the fly: offsets of the boxes from their cells %s..%s, %s cells "
                 "with an enabled input (%.1f s, one pass over the pairs)",
                 self.omin.tolist(), self.omax.tolist(), f"{int(self.live.sum()):,}",
                 time.perf_counter() - t0)
        self.priority = compress_priorities(dpa.priority)
        self.attractors = 0
        self.levels = 0

    def dilate(self, cells: np.ndarray) -> np.ndarray:
        """The cells some of whose boxes may contain a cell of ``cells`` (a superset)."""
        if self.omin[0] > self.omax[0]:
            return np.zeros(self.N, bool)
        order = np.argsort(-self.strides, kind="stable")  # slowest dimension first
        arr = cells.reshape(tuple(int(x) for x in self.npts[order]))
        for ax, k in enumerate(order):
            arr = _window_any(arr, ax, int(self.omin[k]), int(self.omax[k]),
                              bool(self.per[k]))
        return arr.reshape(-1)

    def attract(self, player: int, G, D, X, choice):
        """``player``'s attractor of X inside the sub-game (G, D), level by level; the
        controller's inputs go to ``choice`` at the nodes that join."""
        A = X & G
        new = np.zeros_like(A)
        cand = self.dilate(A.any(axis=0))
        levels = 0
        self.cells.attract_begin(player, G, D, A)
        who = "controller" if player == 0 else "environment"
        shown = time.perf_counter()
        while True:
            joined = self.cells.attract_level(cand, choice, new)
            if joined == 0:
                break
            levels += 1
            self.cells.attract_add(new)  # A |= new, wherever the boxes are
            cand = self.dilate(new.any(axis=0))
            new[...] = False
            if time.perf_counter() - shown > PROGRESS_SECONDS:  # long work shows progress
                shown = time.perf_counter()
                log.info("parity on the fly: attractor %d (%s): level %d, %s nodes joined, "
                         "%s cells to look at next", self.attractors + 1, who, levels,
                         f"{joined:,}", f"{int(cand.sum()):,}")
        self.attractors += 1
        self.levels += levels
        log.info("parity on the fly: attractor %d (%s): %d levels, %s nodes", self.attractors,
                 who, levels, f"{int(A.sum()):,}")
        return A

    def zielonka(self, G, D, choice, depth: int):
        """The controller's winning region of the sub-game (G, D) (Zielonka's loop form, as in
        :mod:`dqverify.games.parity`); its strategy goes to ``choice``."""
        W0 = np.zeros_like(G)
        while G.any():
            qs = np.flatnonzero(G.any(axis=1))
            d = int(self.priority[qs].max())
            i = d % 2
            top = G & (self.priority == d)[:, None]
            A = self.attract(i, G, D, top, choice)
            sub_G = G & ~A
            sub_D = D | A if i == 1 else D
            sub_W0 = self.zielonka(sub_G, sub_D, choice, depth + 1) if sub_G.any() else sub_G
            opp = sub_W0 if i == 1 else sub_G & ~sub_W0
            if not opp.any():
                if i == 0:  # the top nodes: any input of the sub-game keeps the play in G
                    self.cells.stay_choice(D, top, choice)
                    W0 |= G
                return W0
            B = self.attract(1 - i, G, D, opp, choice)
            if i == 1:
                W0 |= B
            else:
                D = D | B
            G = G & ~B
        return W0

    def solve(self) -> ProductResult:
        t0 = time.perf_counter()
        Q, N = self.Q, self.N
        dpa = self.dpa
        verdict = dpa.verdicts()
        reach = _post_states(dpa)
        V = _post_nodes(dpa, self.letters, self.cls, reach)
        choice = np.full((Q, N), -1, np.int32)
        none = np.zeros((Q, N), bool)
        sure = V & (verdict == 1)[:, None]
        won = self.attract(0, V, none, sure, choice) if sure.any() else none.copy()
        choice[sure] = -1
        G = V & ~won
        # lost outright: automaton states that accept nothing, cells without an enabled input
        dead = G & ((verdict == -1)[:, None] | (self.excluded | ~self.live)[None, :])
        if self.vetoed:
            # under the letters between samples a cell's inputs may all be vetoed at some
            # automaton states only: those nodes are dead ends too. One environment level
            # towards nothing marks exactly the nodes with no kept enabled input (Zielonka's
            # step "the top is even and the opponent wins nothing" assumes none is left in G).
            stuck = np.zeros_like(G)
            self.cells.attract_begin(1, G, none, np.zeros_like(G))
            self.cells.attract_level(np.ones(N, bool), choice, stuck)
            dead |= stuck
        lost = self.attract(1, G, none, dead, choice)
        G &= ~lost
        W0 = self.zielonka(G, lost, choice, 0) | won if G.any() else won
        self.cells.finish()
        choice[~W0] = -1
        win_pre = np.zeros((Q, N), bool)
        _pre_won(W0, self.cls, self.T_off, self.T, win_pre)
        stats = {"automaton_states": Q, "letter_classes": len(self.letters),
                 "product_post_nodes": int(V.sum()),
                 "priorities": int(len(np.unique(self.priority[reach]))),
                 "attractors": self.attractors, "levels": self.levels,
                 "route": "parity automaton, boxes on the fly",
                 "solve_s": round(time.perf_counter() - t0, 6)}
        return ProductResult(win_pre, W0, choice, stats)


def sweep_priorities(dpa: DPA) -> int:
    """The number of distinct priorities Zielonka's sweeps recurse over (after merging runs
    of one parity, :func:`~dqverify.games.parity.compress_priorities`); at most
    :data:`MAX_SWEEP_PRIORITIES` are solved."""
    return int(len(np.unique(compress_priorities(dpa.priority))))


def solve_parity_product(model, dpa: DPA, inner: dict, outer: dict, pipe_letters=None) -> tuple:
    """Solve the parity game of ``model`` × ``dpa`` (any deterministic parity automaton) by
    Zielonka's algorithm with attractors computed by sweeps (the comment above this
    section): ``model`` is a :class:`~dqverify.abstractions.factored.FactoredBoxes` or stored
    :class:`~dqverify.abstractions.uniform.TransitionBoxes`, in memory or in tiles, and the
    result is the same byte for byte. Memory: a few (Q, N) masks per priority, nothing per
    pair. Returns (ProductResult, cls, must, may) like :func:`solve_safety_product`."""
    if sweep_priorities(dpa) > MAX_SWEEP_PRIORITIES:
        raise ValueError(f"more than {MAX_SWEEP_PRIORITIES} priorities")
    game = _SweepParity(model, dpa, inner, outer, pipe_letters)
    return game.solve(), game.cls, game.must, game.may
