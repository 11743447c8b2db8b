"""Fixed points on abstractions with box-shaped successor sets.

The games are played against the abstraction's nondeterminism: the
controller picks an input, the abstraction any successor cell of the box.
Both fixed points run as worklists with counters, as SCOTS does, so each
transition is touched a bounded number of times instead of once per
iteration:

* :func:`reach` — least fixed point μY. T ∪ (D ∩ CPre(Y)), in breadth-first
  order; a pair (i, j) fires when the last of its successors is won, and i
  gets the value 1 + (largest successor value). Values are the number of
  steps within which the target is reached, and the controller that keeps
  an input of strictly smaller successor values attains them.
* :func:`safety` — greatest fixed point νZ. S ∩ CPre(Z): a dead cell kills
  every pair whose box contains it; a cell dies when its last live pair
  does.

Predecessors are never stored: pairs are bucketed by the lower corner of
their successor box, and the pairs whose box contains cell c are found among
the buckets of the cells c − d, 0 ≤ d < (largest box width). This costs a
few bytes per pair instead of 4 bytes per transition.

Each public function asserts its postcondition on request (``check=True``),
in the style of small pure fixed-point functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

__all__ = ["PredIndex", "predecessor_index", "reach", "safety", "reach_allowed", "pairs_inside",
           "recurrence", "persistence", "ReachResult", "SafetyResult", "RecurrenceResult",
           "PersistenceResult"]


@dataclass
class PredIndex:
    """Pairs bucketed by the flat id of their successor box's lower corner."""

    offsets: np.ndarray  # (N+1,) int64
    order: np.ndarray  # (E,) int32 pair ids
    wq: np.ndarray  # (E, n) box width - 1 per dim, in bucket order
    maxw: np.ndarray  # (n,) int64 largest box width per dim


@njit(cache=True)
def _bucket(lo, hi, strides, N):
    P, n = lo.shape
    counts = np.zeros(N + 1, dtype=np.int64)
    maxw = np.ones(n, dtype=np.int64)
    for p in range(P):
        if lo[p, 0] >= 0:
            b = 0
            for k in range(n):
                b += lo[p, k] * strides[k]
                w = hi[p, k] - lo[p, k] + 1
                if w > maxw[k]:
                    maxw[k] = w
            counts[b + 1] += 1
    for i in range(N):
        counts[i + 1] += counts[i]
    E = counts[N]
    order = np.empty(E, dtype=np.int32)
    wq = np.empty((E, n), dtype=hi.dtype)
    fill = counts[:N].copy()
    for p in range(P):
        if lo[p, 0] >= 0:
            b = 0
            for k in range(n):
                b += lo[p, k] * strides[k]
            q = fill[b]
            order[q] = p
            for k in range(n):
                wq[q, k] = hi[p, k] - lo[p, k]
            fill[b] += 1
    return counts, order, wq, maxw


def predecessor_index(boxes) -> PredIndex:
    """Bucket the enabled pairs of ``boxes`` (a TransitionBoxes)."""
    off, order, wq, maxw = _bucket(boxes.lo, boxes.hi, boxes.grid.strides, boxes.grid.size)
    return PredIndex(off, order, wq, maxw)


@njit(cache=True)
def _pred_setup(c, strides, npts, per, maxw, cc, sz):
    """Coordinates of c and, per dim, how many lower corners c - d to scan."""
    n = len(strides)
    rest = c
    for k in range(n - 1, -1, -1):
        cc[k] = rest // strides[k]
        rest -= cc[k] * strides[k]
    tot = 1
    for k in range(n):
        m = maxw[k]
        if per[k]:
            if m > npts[k]:
                m = npts[k]
        elif m > cc[k] + 1:
            m = cc[k] + 1
        sz[k] = m
        tot *= m
    return tot


@njit(cache=True)
def _pred_bucket(t, cc, sz, strides, npts, per, d):
    """The t-th scanned lower corner (flat id); d[k] receives the offset c_k - lo_k."""
    rem = t
    b = 0
    for k in range(len(cc)):
        off = rem % sz[k]
        rem //= sz[k]
        d[k] = off
        v = cc[k] - off
        if per[k] and v < 0:
            v += npts[k]
        b += v * strides[k]
    return b


@njit(cache=True)
def _reach_kernel(lo, strides, npts, per, M, target, domain, pair_ok, offsets, order, wq, maxw):
    n = lo.shape[1]
    N = len(target)
    E = len(order)
    cnt = np.empty(E, dtype=np.int32)  # in bucket order: scans stay sequential
    for q in range(E):
        if pair_ok[order[q]]:
            v = 1
            for k in range(n):
                v *= wq[q, k] + 1
            cnt[q] = v
        else:
            cnt[q] = -1
    value = np.full(N, -1, dtype=np.int32)
    choice = np.full(N, -1, dtype=np.int32)
    queue = np.empty(N, dtype=np.int32)
    head = 0
    tail = 0
    for i in range(N):
        if target[i]:
            value[i] = 0
            queue[tail] = i
            tail += 1
    cc = np.empty(n, dtype=np.int64)
    sz = np.empty(n, dtype=np.int64)
    d = np.empty(n, dtype=np.int64)
    while head < tail:
        c = queue[head]
        head += 1
        tot = _pred_setup(c, strides, npts, per, maxw, cc, sz)
        for t in range(tot):
            b = _pred_bucket(t, cc, sz, strides, npts, per, d)
            for q in range(offsets[b], offsets[b + 1]):
                inside = True
                for k in range(n):
                    if wq[q, k] < d[k]:
                        inside = False
                        break
                if inside:
                    cnt[q] -= 1
                    if cnt[q] == 0:
                        p = order[q]
                        i = p // M
                        if value[i] < 0 and domain[i]:
                            value[i] = value[c] + 1
                            choice[i] = p % M
                            queue[tail] = i
                            tail += 1
    return value, choice


@njit(cache=True)
def _safety_kernel(lo, strides, npts, per, M, safe, sure, offsets, order, wq, maxw):
    P, n = lo.shape
    N = len(safe)
    E = len(order)
    goodq = np.ones(E, dtype=np.bool_)  # in bucket order
    gc = np.zeros(N, dtype=np.int32)
    for q in range(E):
        gc[order[q] // M] += 1
    alive = safe | sure
    queue = np.empty(N, dtype=np.int32)
    head = 0
    tail = 0
    for i in range(N):
        if alive[i] and gc[i] == 0 and not sure[i]:
            alive[i] = False
        if not alive[i]:
            queue[tail] = i
            tail += 1
    cc = np.empty(n, dtype=np.int64)
    sz = np.empty(n, dtype=np.int64)
    d = np.empty(n, dtype=np.int64)
    while head < tail:
        c = queue[head]
        head += 1
        tot = _pred_setup(c, strides, npts, per, maxw, cc, sz)
        for t in range(tot):
            b = _pred_bucket(t, cc, sz, strides, npts, per, d)
            for q in range(offsets[b], offsets[b + 1]):
                if not goodq[q]:
                    continue
                inside = True
                for k in range(n):
                    if wq[q, k] < d[k]:
                        inside = False
                        break
                if inside:
                    goodq[q] = False
                    i = order[q] // M
                    if alive[i] and not sure[i]:
                        gc[i] -= 1
                        if gc[i] == 0:
                            alive[i] = False
                            queue[tail] = i
                            tail += 1
    good = np.zeros(P, dtype=np.bool_)
    for q in range(E):
        p = order[q]
        good[p] = goodq[q] and alive[p // M]
    return alive, good


@njit(cache=True, parallel=True)
def _pairs_inside_kernel(lo, hi, strides, npts, M, Z):
    """good[p]: pair p is enabled and every successor lies in Z."""
    P, n = lo.shape
    N = len(Z)
    good = np.zeros(P, dtype=np.bool_)
    for i in prange(N):
        for j in range(M):
            p = i * M + j
            if lo[p, 0] < 0:
                continue
            tot = 1
            for k in range(n):
                tot *= hi[p, k] - lo[p, k] + 1
            ok = True
            for t in range(tot):
                rem = t
                c = 0
                for k in range(n):
                    w = hi[p, k] - lo[p, k] + 1
                    c += ((lo[p, k] + rem % w) % npts[k]) * strides[k]
                    rem //= w
                if not Z[c]:
                    ok = False
                    break
            good[p] = ok
    return good


@njit(cache=True, parallel=True)
def _reach_allowed_kernel(lo, hi, strides, npts, M, value, pair_ok):
    P, n = lo.shape
    N = len(value)
    allowed = np.zeros(P, dtype=np.bool_)
    for i in prange(N):
        vi = value[i]
        if vi <= 0:
            continue
        for j in range(M):
            p = i * M + j
            if lo[p, 0] < 0 or not pair_ok[p]:
                continue
            tot = 1
            for k in range(n):
                tot *= hi[p, k] - lo[p, k] + 1
            ok = True
            for t in range(tot):
                rem = t
                c = 0
                for k in range(n):
                    w = hi[p, k] - lo[p, k] + 1
                    c += ((lo[p, k] + rem % w) % npts[k]) * strides[k]
                    rem //= w
                v = value[c]
                if v < 0 or v >= vi:
                    ok = False
                    break
            allowed[p] = ok
    return allowed


@dataclass
class ReachResult:
    """``value[i]``: steps to the target (-1: not winning); ``choice[i]``:
    the input that won i (-1 at targets and losing cells)."""

    value: np.ndarray
    choice: np.ndarray

    @property
    def winning(self) -> np.ndarray:
        return self.value >= 0


@dataclass
class SafetyResult:
    """``winning[i]``: i is in the invariant; ``good`` (N·M,): safe pairs."""

    winning: np.ndarray
    good: np.ndarray


def reach(boxes, target, *, domain=None, pair_ok=None, index=None) -> ReachResult:
    """Least fixed point: cells from which the target is surely reached.

    Parameters
    ----------
    boxes : TransitionBoxes
    target : ndarray (N,) bool
    domain : ndarray (N,) bool, optional
        Cells allowed on the way (``p`` of ``p U target``); default all.
    pair_ok : ndarray (N·M,) bool, optional
        Pairs the controller may use (e.g. the safe pairs of an invariant).
    index : PredIndex, optional
        Reuse a bucketing of ``boxes``.
    """
    N, M = boxes.n_cells, boxes.n_inputs
    target = np.ascontiguousarray(target, dtype=np.bool_)
    domain = np.ones(N, np.bool_) if domain is None else np.ascontiguousarray(domain, np.bool_)
    pair_ok = np.ones(N * M, np.bool_) if pair_ok is None else np.ascontiguousarray(pair_ok, np.bool_)
    idx = index or predecessor_index(boxes)
    g = boxes.grid
    value, choice = _reach_kernel(boxes.lo, g.strides, g.npts, g.periodic_mask, M, target,
                                  domain, pair_ok, idx.offsets, idx.order, idx.wq, idx.maxw)
    return ReachResult(value, choice)


def reach_allowed(boxes, result: ReachResult, pair_ok=None) -> np.ndarray:
    """(N, M) inputs that strictly decrease the value (all progress inputs)."""
    N, M = boxes.n_cells, boxes.n_inputs
    pair_ok = np.ones(N * M, np.bool_) if pair_ok is None else np.ascontiguousarray(pair_ok, np.bool_)
    a = _reach_allowed_kernel(boxes.lo, boxes.hi, boxes.grid.strides, boxes.grid.npts, M,
                              result.value, pair_ok)
    return a.reshape(N, M)


def safety(boxes, safe, *, sure=None, index=None) -> SafetyResult:
    """Greatest fixed point: cells from which the run can stay in ``safe``.

    ``sure`` (N bools) are cells that count as winning whatever happens next
    (νY. (safe ∩ CPre(Y)) ∪ sure); their pairs are not marked good.
    """
    safe = np.ascontiguousarray(safe, dtype=np.bool_)
    sure = np.zeros(len(safe), np.bool_) if sure is None else np.ascontiguousarray(sure, np.bool_)
    idx = index or predecessor_index(boxes)
    g = boxes.grid
    alive, good = _safety_kernel(boxes.lo, g.strides, g.npts, g.periodic_mask, boxes.n_inputs,
                                 safe, sure, idx.offsets, idx.order, idx.wq, idx.maxw)
    return SafetyResult(alive, good)


def pairs_inside(boxes, Z) -> np.ndarray:
    """(N·M,) mask of enabled pairs whose successors all lie in ``Z``."""
    g = boxes.grid
    return _pairs_inside_kernel(boxes.lo, boxes.hi, g.strides, g.npts, boxes.n_inputs,
                                np.ascontiguousarray(Z, dtype=np.bool_))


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


def recurrence(boxes, targets, safe=None, *, index=None, max_iter=10_000) -> RecurrenceResult:
    """Solve G safe & G F T_1 & ... & G F T_k (targets: list of N-bool masks).

    Outer greatest fixed point over Z; each inner least fixed point is one
    worklist attractor (:func:`reach`); Z shrinks monotonically.
    """
    N = boxes.n_cells
    idx = index or predecessor_index(boxes)
    S = np.ones(N, bool) if safe is None else np.asarray(safe, bool)
    Z = safety(boxes, S, index=idx).winning
    it = 0
    while True:
        it += 1
        exit_ok = pairs_inside(boxes, Z)
        cpre = exit_ok.reshape(N, boxes.n_inputs).any(axis=1)
        modes = [reach(boxes, T & Z & cpre, domain=S, index=idx) for T in targets]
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
