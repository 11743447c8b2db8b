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

Response formulas are played on the product of the abstraction with a
deterministic :class:`Monitor` (its state is read off the cells along the
run); every kernel takes the monitor, and the trivial one (one state) gives
the plain games. The results are checked independently by
:mod:`dqverify.checks.certify` and :mod:`dqverify.checks.modelcheck`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..errors import UnsupportedFormula
from ..abstractions.succ import model_arrays, pair_count, pair_succ

__all__ = ["PredIndex", "predecessor_index", "reach", "safety", "reach_allowed", "pairs_inside",
           "recurrence", "persistence", "Monitor", "ReachResult", "SafetyResult",
           "RecurrenceResult", "PersistenceResult"]


@dataclass
class PredIndex:
    """Pairs bucketed by the flat id of their successor box's lower corner, and inside each
    bucket grouped by box widths: a scan of cell c at offset d checks one width test per
    group instead of one per pair (every pair of a group covers c or none does)."""

    offsets: np.ndarray  # (N+1,) int64: bucket -> slot range
    order: np.ndarray  # (E,) int32 pair ids, in slot order
    wq: np.ndarray  # (E, n) box width - 1 per dim, in slot order
    maxw: np.ndarray  # (n,) int64 largest box width per dim
    glist: np.ndarray = None  # (E,) int32: bucket b's groups start at glist[offsets[b]:...]
    gcount: np.ndarray = None  # (N,) int32: groups per bucket
    grouped: bool = False  # False: one width test per pair (glist, gcount unused)


@njit(cache=True)
def _bucket_fill(lo, hi, strides, N):
    """Slots in bucket order (the lower corner's flat id), pairs in id order inside."""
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
    order = np.empty(counts[N], dtype=np.int32)
    wq = np.empty((counts[N], n), dtype=hi.dtype)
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


@njit(cache=True, parallel=True)
def _width_keys(wq, maxw):
    """Each slot's widths as one integer (mixed radix maxw)."""
    E, n = wq.shape
    key = np.empty(E, dtype=np.int32)
    for e in prange(E):
        kk = 0
        for k in range(n - 1, -1, -1):
            kk = kk * maxw[k] + wq[e, k]
        key[e] = kk
    return key


@njit(cache=True, parallel=True)
def _bucket_sort(counts, order, key, maxw, wq, glist):
    """Inside each bucket (in parallel): pairs sorted by their width key (insertion sort, a
    few dozen pairs per bucket), the widths decoded in slot order, and the number of width
    groups. Reads only the slot arrays, sequentially."""
    n = len(maxw)
    N = len(counts) - 1
    gcount = np.zeros(N, dtype=np.int32)
    for b in prange(N):
        a, z = counts[b], counts[b + 1]
        for e in range(a + 1, z):  # stable insertion sort by key
            kk, p = key[e], order[e]
            f = e - 1
            while f >= a and key[f] > kk:
                key[f + 1] = key[f]
                order[f + 1] = order[f]
                f -= 1
            key[f + 1] = kk
            order[f + 1] = p
        g = 0
        for e in range(a, z):
            kk = key[e]
            for k in range(n):
                wq[e, k] = kk % maxw[k]
                kk //= maxw[k]
            if e == a or key[e] != key[e - 1]:
                glist[a + g] = e  # a group starts here (its widths: wq[e])
                g += 1
        gcount[b] = g
    return wq, glist, gcount


@njit(cache=True)
def _group_ratio(counts, wq, step):
    """Pairs per width group, estimated on every ``step``-th bucket (distinct width rows)."""
    N = len(counts) - 1
    n = wq.shape[1]
    slots = 0
    groups = 0
    for b in range(0, N, step):
        a, z = counts[b], counts[b + 1]
        for e in range(a, z):
            first = True
            for f in range(a, e):
                same = True
                for k in range(n):
                    if wq[f, k] != wq[e, k]:
                        same = False
                        break
                if same:
                    first = False
                    break
            if first:
                groups += 1
        slots += z - a
    return slots / max(groups, 1)


#: group the pairs of a bucket by widths when groups hold at least this many pairs on average
#: (fewer: the sort and the indirection cost more than the width tests they save)
GROUP_MIN_PAIRS = 3.0


def _bucket(lo, hi, strides, N):
    """Pairs bucketed by their box's lower corner and, when it pays, grouped by widths inside
    a bucket (``grouped``)."""
    counts, order, wq, maxw = _bucket_fill(lo, hi, strides, N)
    if len(order) and _group_ratio(counts, wq, 16) >= GROUP_MIN_PAIRS:
        key = _width_keys(wq, maxw)
        glist = np.empty(len(order), dtype=np.int32)
        wq, glist, gcount = _bucket_sort(counts, order, key, maxw, wq, glist)
        return counts, order, wq, maxw, glist, gcount, True
    return counts, order, wq, maxw, np.zeros(1, np.int32), np.zeros(1, np.int32), False


def _explicit(model, monitor=None):
    from ..abstractions.explicit import ExplicitModel
    if isinstance(model, ExplicitModel):
        if monitor is not None:
            raise UnsupportedFormula("response formulas G (a -> F b) are not available with "
                                     "the dynamic abstraction yet")
        return True
    return False


def predecessor_index(boxes):
    """Bucket the enabled pairs of ``boxes`` (a TransitionBoxes); the inverse CSR of an
    explicit model."""
    if _explicit(boxes):
        from ..abstractions.explicit import explicit_pred
        return explicit_pred(boxes)
    off, order, wq, maxw, glist, gcount, grouped = _bucket(boxes.lo, boxes.hi,
                                                           boxes.grid.strides, boxes.grid.size)
    return PredIndex(off, order, wq, maxw, glist, gcount, grouped)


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


@njit(cache=True, inline="always")
def _covers(wq, e, d):
    """Whether the box of bucketed pair e (widths − 1 in wq[e]) reaches the scanned cell, which
    lies d[k] past the box's lower corner in each dimension k."""
    for k in range(len(d)):
        if wq[e, k] < d[k]:
            return False
    return True


@njit(cache=True)
def _reach_kernel(lo, strides, npts, per, M, delta, lab, target, domain, pair_ok, offsets, order,
                  wq, maxw, glist, gcount, grouped):
    """Attractor on the product abstraction × monitor (Q = delta.shape[0] states).

    Product node (i, q): "at cell i, the monitor, having read i, is in q";
    under input j its successors are (c, delta[q, lab[c]]) for c in box(i, j).
    """
    n = lo.shape[1]
    Q, N = target.shape
    E = len(order)
    cnt = np.empty((Q, E), dtype=np.int32)  # in bucket order: scans stay sequential
    for q in range(Q):
        for e in range(E):
            if pair_ok[q, order[e]]:
                v = 1
                for k in range(n):
                    v *= wq[e, k] + 1
                cnt[q, e] = v
            else:
                cnt[q, e] = -1
    value = np.full((Q, N), -1, dtype=np.int32)
    choice = np.full((Q, N), -1, dtype=np.int32)
    queue = np.empty(Q * N, dtype=np.int64)
    head = 0
    tail = 0
    for q in range(Q):
        for i in range(N):
            if target[q, i]:
                value[q, i] = 0
                queue[tail] = q * N + i
                tail += 1
    cc = np.empty(n, dtype=np.int64)
    sz = np.empty(n, dtype=np.int64)
    d = np.empty(n, dtype=np.int64)
    while head < tail:
        node = queue[head]
        head += 1
        c = node % N
        q2 = node // N
        lc = lab[c]
        tot = _pred_setup(c, strides, npts, per, maxw, cc, sz)
        for t in range(tot):
            b = _pred_bucket(t, cc, sz, strides, npts, per, d)
            a0 = offsets[b]
            # the two loops differ only in how slots are reached (the body is the same): a
            # branch inside the slot loop costs about 8% on the aircraft, a helper call far more
            if grouped:
                ng = gcount[b]
                for gi in range(ng):
                    g = glist[a0 + gi]
                    if not _covers(wq, g, d):
                        continue
                    end = glist[a0 + gi + 1] if gi + 1 < ng else offsets[b + 1]
                    for e in range(g, end):
                        for q in range(Q):
                            if delta[q, lc] != q2:
                                continue
                            cnt[q, e] -= 1
                            if cnt[q, e] == 0:
                                p = order[e]
                                i = p // M
                                if value[q, i] < 0 and domain[q, i]:
                                    value[q, i] = value[q2, c] + 1
                                    choice[q, i] = p % M
                                    queue[tail] = q * N + i
                                    tail += 1
            else:
                for e in range(a0, offsets[b + 1]):
                    if _covers(wq, e, d):
                        for q in range(Q):
                            if delta[q, lc] != q2:
                                continue
                            cnt[q, e] -= 1
                            if cnt[q, e] == 0:
                                p = order[e]
                                i = p // M
                                if value[q, i] < 0 and domain[q, i]:
                                    value[q, i] = value[q2, c] + 1
                                    choice[q, i] = p % M
                                    queue[tail] = q * N + i
                                    tail += 1
    return value, choice


@njit(cache=True)
def _safety_kernel(lo, strides, npts, per, M, delta, lab, safe, sure, offsets, order, wq, maxw,
                   glist, gcount, grouped):
    """Greatest fixed point on the product abstraction × monitor (see _reach_kernel)."""
    P, n = lo.shape
    Q, N = safe.shape
    E = len(order)
    goodq = np.ones((Q, E), dtype=np.bool_)  # in bucket order
    gc = np.zeros((Q, N), dtype=np.int32)
    for q in range(Q):
        for e in range(E):
            gc[q, order[e] // M] += 1
    alive = safe | sure
    queue = np.empty(Q * N, dtype=np.int64)
    head = 0
    tail = 0
    for q in range(Q):
        for i in range(N):
            if alive[q, i] and gc[q, i] == 0 and not sure[q, i]:
                alive[q, i] = False
            if not alive[q, i]:
                queue[tail] = q * N + i
                tail += 1
    cc = np.empty(n, dtype=np.int64)
    sz = np.empty(n, dtype=np.int64)
    d = np.empty(n, dtype=np.int64)
    while head < tail:
        node = queue[head]
        head += 1
        c = node % N
        q2 = node // N
        lc = lab[c]
        tot = _pred_setup(c, strides, npts, per, maxw, cc, sz)
        for t in range(tot):
            b = _pred_bucket(t, cc, sz, strides, npts, per, d)
            a0 = offsets[b]
            if grouped:  # as in _reach_kernel: two loops, one body
                ng = gcount[b]
                for gi in range(ng):
                    g = glist[a0 + gi]
                    if not _covers(wq, g, d):
                        continue
                    end = glist[a0 + gi + 1] if gi + 1 < ng else offsets[b + 1]
                    for e in range(g, end):
                        for q in range(Q):
                            if delta[q, lc] != q2 or not goodq[q, e]:
                                continue
                            goodq[q, e] = False
                            i = order[e] // M
                            if alive[q, i] and not sure[q, i]:
                                gc[q, i] -= 1
                                if gc[q, i] == 0:
                                    alive[q, i] = False
                                    queue[tail] = q * N + i
                                    tail += 1
            else:
                for e in range(a0, offsets[b + 1]):
                    if _covers(wq, e, d):
                        for q in range(Q):
                            if delta[q, lc] != q2 or not goodq[q, e]:
                                continue
                            goodq[q, e] = False
                            i = order[e] // M
                            if alive[q, i] and not sure[q, i]:
                                gc[q, i] -= 1
                                if gc[q, i] == 0:
                                    alive[q, i] = False
                                    queue[tail] = q * N + i
                                    tail += 1
    good = np.zeros((Q, P), dtype=np.bool_)
    for q in range(Q):
        for e in range(E):
            p = order[e]
            good[q, p] = goodq[q, e] and alive[q, p // M]
    return alive, good


@njit(cache=True, parallel=True)
def _pairs_inside_kernel(lo, hi, strides, npts, succ_off, succ, explicit, M, delta, lab, Z):
    """good[q, p]: pair p is enabled and every successor (c, delta[q, lab[c]]) lies in Z."""
    Q, N = Z.shape
    good = np.zeros((Q, N * M), dtype=np.bool_)
    for i in prange(N):
        for j in range(M):
            p = i * M + j
            tot = pair_count(lo, hi, succ_off, explicit, p)
            if tot == 0:
                continue
            for q in range(Q):
                ok = True
                for t in range(tot):
                    c = pair_succ(lo, hi, strides, npts, succ_off, succ, explicit, p, t)
                    if not Z[delta[q, lab[c]], c]:
                        ok = False
                        break
                good[q, p] = ok
    return good


@njit(cache=True, parallel=True)
def _reach_allowed_kernel(lo, hi, strides, npts, succ_off, succ, explicit, M, value, pair_ok):
    """allowed[p]: every successor of the enabled pair p has a smaller value than its cell."""
    N = len(value)
    allowed = np.zeros(N * M, dtype=np.bool_)
    for i in prange(N):
        vi = value[i]
        if vi <= 0:
            continue
        for j in range(M):
            p = i * M + j
            tot = pair_count(lo, hi, succ_off, explicit, p)
            if tot == 0 or not pair_ok[p]:
                continue
            ok = True
            for t in range(tot):
                v = value[pair_succ(lo, hi, strides, npts, succ_off, succ, explicit, p, t)]
                if v < 0 or v >= vi:
                    ok = False
                    break
            allowed[p] = ok
    return allowed


@dataclass
class Monitor:
    """A deterministic monitor read along the run (for response formulas).

    ``delta[q, lab[c]]`` is the state after reading cell c in state q;
    ``lab`` (N,) gives each cell's label class; ``q0`` is the state before
    the first cell. The trivial monitor (Q = 1) gives the plain games.
    """

    delta: np.ndarray  # (Q, L) int64
    lab: np.ndarray  # (N,) int64
    q0: int = 0

    @property
    def Q(self) -> int:
        return int(self.delta.shape[0])

    @classmethod
    def trivial(cls, N) -> "Monitor":
        return cls(np.zeros((1, 1), np.int64), np.zeros(N, np.int64), 0)

    def start(self, cells) -> np.ndarray:
        """Monitor states after reading the first cell."""
        return self.delta[self.q0, self.lab[np.asarray(cells)]]


@dataclass
class ReachResult:
    """``value``: steps to the target (-1: not winning); ``choice``: the input
    that won the state (-1 at targets and losing states). Shapes (N,), or
    (Q, N) on a product with a monitor."""

    value: np.ndarray
    choice: np.ndarray

    @property
    def winning(self) -> np.ndarray:
        return self.value >= 0


@dataclass
class SafetyResult:
    """``winning``: states of the invariant; ``good``: safe pairs (N·M,) or (Q, N·M)."""

    winning: np.ndarray
    good: np.ndarray


def _lift(a, Q, shape_last, dtype=np.bool_, default=True):
    """(X,) -> (Q, X) for the plain game; (Q, X) unchanged."""
    if a is None:
        return np.full((Q, shape_last), default, dtype=dtype)
    a = np.asarray(a, dtype=dtype)
    if a.ndim == 1:
        a = np.broadcast_to(a, (Q, a.shape[0]))
    return np.ascontiguousarray(a)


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
        from ..abstractions.explicit import ex_reach
        idx = index or predecessor_index(boxes)
        v, c = ex_reach(boxes.succ_off, idx.pred_off, idx.pred, M, _lift(target, 1, N)[0],
                        _lift(domain, 1, N)[0], _lift(pair_ok, 1, N * M)[0])
        return ReachResult(v, c)
    mon = Monitor.trivial(N) if plain else monitor
    Q = mon.Q
    idx = index or predecessor_index(boxes)
    g = boxes.grid
    value, choice = _reach_kernel(boxes.lo, g.strides, g.npts, g.periodic_mask, M, mon.delta,
                                  mon.lab, _lift(target, Q, N), _lift(domain, Q, N),
                                  _lift(pair_ok, Q, N * M), idx.offsets, idx.order, idx.wq,
                                  idx.maxw, idx.glist, idx.gcount, idx.grouped)
    return ReachResult(value[0], choice[0]) if plain else ReachResult(value, choice)


def reach_allowed(boxes, result: ReachResult, pair_ok=None) -> np.ndarray:
    """(N, M) inputs that strictly decrease the value (all progress inputs; plain games)."""
    N, M = boxes.n_cells, boxes.n_inputs
    pair_ok = np.ones(N * M, np.bool_) if pair_ok is None else np.ascontiguousarray(pair_ok, np.bool_)
    a = _reach_allowed_kernel(*model_arrays(boxes), M, result.value, pair_ok)
    return a.reshape(N, M)


def safety(boxes, safe, *, sure=None, index=None, monitor=None) -> SafetyResult:
    """Greatest fixed point: states from which the run can stay in ``safe``.

    ``sure`` are states that count as winning whatever happens next
    (νY. (safe ∩ CPre(Y)) ∪ sure); their pairs are not marked good.
    """
    N, M = boxes.n_cells, boxes.n_inputs
    plain = monitor is None
    if _explicit(boxes, monitor):
        from ..abstractions.explicit import ex_safety
        idx = index or predecessor_index(boxes)
        a, g = ex_safety(boxes.succ_off, idx.pred_off, idx.pred, M, _lift(safe, 1, N)[0].copy(),
                         _lift(sure, 1, N, default=False)[0].copy())
        return SafetyResult(a, g)
    mon = Monitor.trivial(N) if plain else monitor
    Q = mon.Q
    idx = index or predecessor_index(boxes)
    g = boxes.grid
    alive, good = _safety_kernel(boxes.lo, g.strides, g.npts, g.periodic_mask, M, mon.delta,
                                 mon.lab, _lift(safe, Q, N), _lift(sure, Q, N, default=False),
                                 idx.offsets, idx.order, idx.wq, idx.maxw, idx.glist,
                                 idx.gcount, idx.grouped)
    return SafetyResult(alive[0], good[0]) if plain else SafetyResult(alive, good)


def pairs_inside(boxes, Z, monitor=None) -> np.ndarray:
    """Enabled pairs whose successors all lie in ``Z``: (N·M,), or (Q, N·M) with a monitor."""
    N = boxes.n_cells
    plain = monitor is None
    _explicit(boxes, monitor)  # no monitors on explicit models yet
    mon = Monitor.trivial(N) if plain else monitor
    good = _pairs_inside_kernel(*model_arrays(boxes), boxes.n_inputs, mon.delta, mon.lab,
                                _lift(Z, mon.Q, N))
    return good[0] if plain else good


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
