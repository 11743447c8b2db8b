"""The public fixed points: :func:`reach`, :func:`safety`, :func:`pairs_inside`,
:func:`reach_allowed` and the nested ones (:func:`recurrence`, :func:`persistence`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...abstractions.explicit import ex_reach, ex_safety
from ...abstractions.succ import model_arrays
from ...progress import note
from .index import _explicit, _parts, predecessor_index
from .kernels import _choose, _merge, _pairs_inside_kernel, _reach_allowed_kernel
from .sweeps import (
    Monitor,
    ReachSweep,
    SafetySweep,
    _flush,
    _lift,
    _release,
    first_frontier,
)


@dataclass
class ReachResult:
    """``value``: steps to the target (-1: not winning); ``choice``: the input
    that won the state (the smallest input of ``allowed``; -1 at targets and losing states);
    ``allowed``: the pairs whose successors all have a smaller value than their cell (the
    permissive controller; None where the solver does not give it). Shapes (N,) and (N·M,),
    or (Q, N) and (Q, N·M) on a product with a monitor."""

    value: np.ndarray
    choice: np.ndarray
    allowed: np.ndarray = None

    @property
    def winning(self) -> np.ndarray:
        return self.value >= 0


@dataclass
class SafetyResult:
    """``winning``: states of the invariant; ``good``: safe pairs (N·M,) or (Q, N·M)."""

    winning: np.ndarray
    good: np.ndarray


def reach(boxes, target, *, domain=None, pair_ok=None, index=None, monitor=None) -> ReachResult:
    """Least fixed point: states from which the target is surely reached.

    Parameters
    ----------
    boxes : TransitionBoxes
    target : ndarray (N,) bool, or (Q, N) with a monitor
    domain : ndarray, optional
        States allowed on the way (``p`` of ``p U target``); default all.
    pair_ok : ndarray (N·M,) or (Q, N·M) bool, optional
        Pairs the controller may use (e.g. the safe pairs of an invariant).
    index : PredIndex, optional
        Reuse a bucketing of ``boxes``.
    monitor : Monitor, optional
        Play on the product with a deterministic monitor.
    """
    N, M = boxes.n_cells, boxes.n_inputs
    plain = monitor is None
    if _explicit(boxes, monitor):
        idx = index or predecessor_index(boxes)
        v, c = ex_reach(boxes.succ_off, idx.pred_off, idx.pred, M, _lift(target, 1, N)[0],
                        _lift(domain, 1, N)[0], _lift(pair_ok, 1, N * M)[0])
        return ReachResult(v, c)
    mon = Monitor.trivial(N) if plain else monitor
    Q = mon.Q
    target, domain = _lift(target, Q, N), _lift(domain, Q, N)
    value, allowed = boxes.backend.reach(_reach_local, boxes, index, mon, target, domain,
                                         pair_ok)
    choice = _choose(value, allowed, M)
    if plain:
        return ReachResult(value[0], choice[0], allowed[0])
    return ReachResult(value, choice, allowed)


def _reach_local(boxes, index, mon, target, domain, pair_ok):
    """The attractor in process, level by level over the index's parts: (value, allowed)."""
    Q, N = target.shape
    sweep = ReachSweep(boxes, _parts(boxes, index), mon, target, domain, pair_ok)
    queued = target.copy()
    frontier = np.zeros(Q * N, sweep.found.dtype)
    nf = first_frontier(target, frontier)
    level = 0
    while nf > 0:
        note(f"level {level} of the backward reach, {nf:,} new states")
        sweep.level(frontier, nf, level)
        nf = _merge(sweep.found, sweep.nfound, queued, frontier)
        level += 1
    _flush(boxes)
    return sweep.value, sweep.allowed


def reach_allowed(boxes, result: ReachResult, pair_ok=None) -> np.ndarray:
    """(N, M) inputs that strictly decrease the value (all progress inputs; plain games)."""
    N, M = boxes.n_cells, boxes.n_inputs
    if result.allowed is not None and result.allowed.ndim == 1:
        # the kernel's: it honoured the pair_ok that reach() was given
        a = result.allowed if pair_ok is None else result.allowed & np.asarray(pair_ok, bool)
        return a.reshape(N, M)
    pair_ok = (np.ones(N * M, np.bool_) if pair_ok is None
               else np.ascontiguousarray(pair_ok, np.bool_))
    a = boxes.backend.reach_allowed(_reach_allowed_local, boxes, result.value, pair_ok)
    return a.reshape(N, M)


def _reach_allowed_local(boxes, value, pair_ok):
    return _reach_allowed_kernel(*model_arrays(boxes), boxes.n_inputs, value, pair_ok)


def safety(boxes, safe, *, sure=None, index=None, monitor=None) -> SafetyResult:
    """Greatest fixed point: states from which the run can stay in ``safe``.

    ``sure`` are states that count as winning whatever happens next
    (νY. (safe ∩ CPre(Y)) ∪ sure); their pairs are not marked good.
    """
    N, M = boxes.n_cells, boxes.n_inputs
    plain = monitor is None
    if _explicit(boxes, monitor):
        idx = index or predecessor_index(boxes)
        a, g = ex_safety(boxes.succ_off, idx.pred_off, idx.pred, M, _lift(safe, 1, N)[0].copy(),
                         _lift(sure, 1, N, default=False)[0].copy())
        return SafetyResult(a, g)
    mon = Monitor.trivial(N) if plain else monitor
    Q = mon.Q
    sure = _lift(sure, Q, N, default=False)
    safe = _lift(safe, Q, N)
    alive, good = boxes.backend.safety(_safety_local, boxes, index, mon, safe, sure)
    return SafetyResult(alive[0], good[0]) if plain else SafetyResult(alive, good)


def _safety_local(boxes, index, mon, safe, sure):
    """The greatest fixed point in process over the index's parts: (alive, good)."""
    Q, N = safe.shape
    sweep = SafetySweep(boxes, _parts(boxes, index), mon, safe, sure)
    frontier = np.empty(Q * N, dtype=sweep.found.dtype)
    nf = sweep.start(frontier)
    level = 0
    while nf > 0:
        note(f"level {level} of the safety fixed point, {nf:,} states lost")
        sweep.level(frontier, nf)
        nf = sweep.merge(frontier)
        level += 1
    sweep.gct = sweep.found = None
    good = np.zeros((Q, N * boxes.n_inputs), dtype=np.bool_)
    sweep.good(good)
    _flush(boxes)
    return sweep.alive, good


def pairs_inside(boxes, Z, monitor=None) -> np.ndarray:
    """Enabled pairs whose successors all lie in ``Z``: (N·M,), or (Q, N·M) with a monitor."""
    N = boxes.n_cells
    plain = monitor is None
    _explicit(boxes, monitor)  # no monitors on explicit models yet
    mon = Monitor.trivial(N) if plain else monitor
    Z = _lift(Z, mon.Q, N)
    good = boxes.backend.pairs_inside(_pairs_inside_local, boxes, mon, Z)
    return good[0] if plain else good


def _pairs_inside_local(boxes, mon, Z):
    good = np.zeros((mon.Q, boxes.n_cells * boxes.n_inputs), dtype=np.bool_)
    pairs_inside_ranges(boxes, Z, mon, boxes.backend.cell_ranges(boxes.n_cells), good)
    return good


def pairs_inside_ranges(boxes, Z, mon, ranges, good) -> None:
    """:func:`pairs_inside` for the pairs of the cell ranges ``ranges`` (into ``good``)."""
    arrays = model_arrays(boxes)
    for c0, c1 in ranges:
        _pairs_inside_kernel(*arrays, boxes.n_inputs, mon.delta, mon.lab, Z, c0, c1, good)
        _release(boxes, arrays[0], arrays[1])


# ------------------------------------------------------------ nested fixed points
@dataclass
class RecurrenceResult:
    """Generalized Büchi game νZ. S ∩ ⋂_i μY. (T_i ∩ CPre(Z)) ∪ (S ∩ CPre(Y)).

    ``Z``: the recurrence set; ``modes[i]``: the attractor toward target i
    (a :class:`ReachResult` whose value-0 cells are ``T_i ∩ Z ∩ CPre(Z)``);
    ``exit_ok`` (N·M,): pairs whose successors all lie in Z; ``iterations``.
    """

    Z: np.ndarray
    modes: list
    exit_ok: np.ndarray
    iterations: int


def recurrence(boxes, targets, safe=None, *, index=None, monitor=None,
               max_iter=10_000) -> RecurrenceResult:
    """Solve G safe & G F T_1 & ... & G F T_k.

    ``targets``: list of masks, (N,) or (Q, N) on a product with a monitor.
    Outer greatest fixed point over Z; each inner least fixed point is one
    worklist attractor (:func:`reach`); Z shrinks monotonically.
    """
    N, M = boxes.n_cells, boxes.n_inputs
    idx = index or predecessor_index(boxes)
    Q = 1 if monitor is None else monitor.Q
    shape = (N,) if monitor is None else (Q, N)
    S = np.ones(shape, bool) if safe is None else np.broadcast_to(np.asarray(safe, bool), shape)
    Z = safety(boxes, S, index=idx, monitor=monitor).winning
    it = 0
    while True:
        it += 1
        exit_ok = pairs_inside(boxes, Z, monitor)
        cpre = exit_ok.reshape(shape + (M,)).any(axis=-1)
        modes = [reach(boxes, np.broadcast_to(T, shape) & Z & cpre, domain=S, index=idx,
                       monitor=monitor) for T in targets]
        Znew = Z.copy()
        for r in modes:
            Znew &= r.winning
        if np.array_equal(Znew, Z) or it >= max_iter:
            assert np.array_equal(Znew, Z), "recurrence: iteration bound reached"
            return RecurrenceResult(Z, modes, exit_ok, it)
        Z = Znew


@dataclass
class PersistenceResult:
    """Co-Büchi game μX. νY. (P ∩ CPre(Y)) ∪ Attr(X) (F G P), with S kept.

    ``winning``; ``rank`` (outer iteration of first appearance, -1 outside);
    ``choice`` (memoryless strategy); ``iterations``.
    """

    winning: np.ndarray
    rank: np.ndarray
    choice: np.ndarray
    iterations: int


def persistence(boxes, P, safe=None, *, index=None, max_iter=10_000) -> PersistenceResult:
    """Solve G safe & F G P.

    Each outer step takes the attractor of the current X inside S (which
    accelerates the textbook μX. νY. (P ∩ CPre(Y)) ∪ CPre(X) without changing
    its fixed point), then the largest set that can stay in P ∩ S or fall
    into that attractor. Strategy: attractor cells move down in the
    attractor's value; P-cells keep an input whose successors stay in the
    current level set; a run can go down in rank only finitely often, and a
    run that stays on one rank eventually stays on P-cells.
    """
    N, M = boxes.n_cells, boxes.n_inputs
    idx = index or predecessor_index(boxes)
    S = np.ones(N, bool) if safe is None else np.asarray(safe, bool)
    PS = np.asarray(P, bool) & S
    X = np.zeros(N, bool)
    rank = np.full(N, -1, np.int32)
    choice = np.full(N, -1, np.int32)
    it = 0
    while it < max_iter:
        it += 1
        A = reach(boxes, X, domain=S, index=idx) if X.any() else None
        Aw = A.winning if A is not None else np.zeros(N, bool)
        Y = safety(boxes, PS, sure=Aw, index=idx)
        Xnew = Y.winning
        new = Xnew & ~X
        if not new.any():
            return PersistenceResult(X, rank, choice, it)
        rank[new] = it
        good = Y.good.reshape(N, M)
        in_attr = new & Aw
        if A is not None:
            choice[in_attr] = A.choice[in_attr]
        stay = new & ~Aw
        choice[stay] = np.argmax(good[stay], axis=1)
        X = Xnew
    raise AssertionError("persistence: iteration bound reached")
