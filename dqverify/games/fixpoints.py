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

import time
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from ..abstractions.explicit import ExplicitModel, ex_reach, ex_safety, explicit_pred
from ..abstractions.succ import model_arrays, pair_count, pair_succ
from ..abstractions.tiles import release
from ..errors import UnsupportedFormula

__all__ = ["PredIndex", "predecessor_index", "reach", "safety", "reach_allowed", "pairs_inside",
           "recurrence", "persistence", "Monitor", "ReachResult", "SafetyResult",
           "RecurrenceResult", "PersistenceResult"]


@dataclass
class PredIndex:
    """Pairs bucketed by the flat id of their successor box's lower corner, and inside each
    bucket grouped by box widths: a scan of cell c at offset d checks one width test per
    group instead of one per pair (every pair of a group covers c or none does).

    A slot's widths are one small integer ``key`` into the table ``wtab`` (boxes come in few
    shapes), 2 bytes per slot instead of 2n, and the table stays in cache.

    An index covers the pairs of the cells from ``c0`` on (all cells, or one tile of a tiled
    abstraction): ``order`` holds pair ids relative to ``c0 * M`` and the buckets are those of
    the lower corners ``b0 .. b0 + len(offsets) - 2``."""

    offsets: np.ndarray  # (nb+1,) int64: bucket b0 + k -> slot range offsets[k]:offsets[k+1]
    order: np.ndarray  # (E,) int32 pair ids (relative to c0 * M), in slot order
    key: np.ndarray  # (E,) int16/int32: each slot's box widths, a row of wtab
    wtab: np.ndarray  # (U, n) int64: box widths - 1 per dim (a few rows, cache-resident)
    cov: np.ndarray  # (D, U) bool: a box of widths wtab[u] reaches offset code x; (0, U): none
    rad: np.ndarray  # (n,) int64: offset code of d = sum d[k] rad[k] (radix maxw)
    maxw: np.ndarray  # (n,) int64 largest box width per dim
    glist: np.ndarray = None  # (E,) int32: bucket k's groups start at glist[offsets[k]:...]
    gcount: np.ndarray = None  # (nb,) int32: groups per bucket
    grouped: bool = False  # False: one width test per pair (glist, gcount unused)
    c0: int = 0  # first cell whose pairs the index holds (its tile's; 0: all cells)
    b0: int = 0


@dataclass
class TiledIndex:
    """The predecessor indexes of the tiles of a tiled abstraction (one :class:`PredIndex`
    per tile, its arrays memory-mapped)."""

    parts: list


@njit(cache=True, parallel=True)
def _bucket_range(lo, hi, strides, T):
    """Smallest and largest lower-corner flat id of the enabled pairs, and the largest box
    width per dimension (parallel over T chunks)."""
    P, n = lo.shape
    chunk = (P + T - 1) // T
    bmin = np.full(T, np.iinfo(np.int64).max, dtype=np.int64)
    bmax = np.full(T, -1, dtype=np.int64)
    mw = np.ones((T, n), dtype=np.int64)
    for t in prange(T):
        b_lo = np.iinfo(np.int64).max
        b_hi = -1
        for p in range(t * chunk, min(P, (t + 1) * chunk)):
            if lo[p, 0] >= 0:
                b = 0
                for k in range(n):
                    b += lo[p, k] * strides[k]
                    w = hi[p, k] - lo[p, k] + 1
                    if w > mw[t, k]:
                        mw[t, k] = w
                if b < b_lo:  # thread-local: no shared cache line written per pair
                    b_lo = b
                if b > b_hi:
                    b_hi = b
        bmin[t] = b_lo
        bmax[t] = b_hi
    maxw = np.ones(n, dtype=np.int64)
    for t in range(T):
        for k in range(n):
            maxw[k] = max(maxw[k], mw[t, k])
    lo_b = bmin.min()
    hi_b = bmax.max()
    if hi_b < 0:
        return 0, 0, maxw
    return lo_b, hi_b + 1, maxw


@njit(cache=True, parallel=True)
def _bucket_count(lo, strides, b0, nb, T):
    """The first pass of :func:`_bucket_fill`: per-chunk bucket counts (T, nb)."""
    P, n = lo.shape
    chunk = (P + T - 1) // T
    part = np.zeros((T, nb), dtype=np.int32)
    for t in prange(T):
        for p in range(t * chunk, min(P, (t + 1) * chunk)):
            if lo[p, 0] >= 0:
                b = -b0
                for k in range(n):
                    b += lo[p, k] * strides[k]
                part[t, b] += 1
    return part


@njit(cache=True, parallel=True)
def _bucket_place(lo, hi, strides, b0, part, maxw, key):
    """The second pass of :func:`_bucket_fill`: ``key`` (E,) receives the width keys."""
    P, n = lo.shape
    T, nb = part.shape
    chunk = (P + T - 1) // T
    counts = np.zeros(nb + 1, dtype=np.int64)
    for b in range(nb):  # part[t, b] becomes chunk t's first slot in bucket b
        run = counts[b]
        for t in range(T):
            c = part[t, b]
            part[t, b] = run
            run += c
        counts[b + 1] = run
    order = np.empty(counts[nb], dtype=np.int32)
    for t in prange(T):
        for p in range(t * chunk, min(P, (t + 1) * chunk)):
            if lo[p, 0] >= 0:
                b = -b0
                kk = 0
                for k in range(n - 1, -1, -1):
                    b += lo[p, k] * strides[k]
                    kk = kk * maxw[k] + hi[p, k] - lo[p, k]
                q = part[t, b]
                order[q] = p
                key[q] = kk
                part[t, b] = q + 1
    return counts, order


def _bucket_fill(lo, hi, strides, T):
    """Slots in bucket order (the lower corner's flat id), pairs in id order inside, and each
    slot's box widths as a key into a table of widths - 1.

    A range pass (the lower corners that occur, maxw), then two passes over the pairs, each
    split into T contiguous chunks run in parallel: per-chunk bucket counts, then each chunk
    writes from its own running offsets (chunk t's pairs of a bucket follow those of chunks
    < t, so the order is the sequential one). The key is the mixed-radix code of the widths
    (radix maxw, dimension 0 fastest) where the table of all K = prod(maxw) codes is small;
    otherwise the codes that occur are numbered densely."""
    b0, b1, maxw = _bucket_range(lo, hi, strides, T)
    b0, b1 = int(b0), int(b1)
    part = _bucket_count(lo, strides, b0, b1 - b0, T)
    n = len(maxw)
    E = int(part.sum(dtype=np.int64))
    K = float(np.prod(maxw.astype(np.float64)))
    dtype = np.int16 if K < 2 ** 15 else np.int32 if K < 2 ** 31 else np.int64
    key = np.empty(E, dtype=dtype)
    counts, order = _bucket_place(lo, hi, strides, b0, part, maxw, key)
    del part
    rad = np.concatenate([[1], np.cumprod(maxw)[:-1]]).astype(np.int64)
    if K <= 2 ** 16:
        codes = np.arange(int(K), dtype=np.int64)
    else:  # huge boxes somewhere: number the width vectors that occur
        codes, key = np.unique(key, return_inverse=True)
        key = key.astype(np.int16 if len(codes) < 2 ** 15 else np.int32)
    wtab = np.stack([(codes // rad[k]) % maxw[k] for k in range(n)], axis=1).astype(np.int64)
    return counts, order, key, wtab, _cover_table(wtab, maxw, rad), rad, maxw, b0


#: largest cover table (offset codes × box shapes), in entries
COVER_TABLE_MAX = 1 << 22


def _cover_table(wtab, maxw, rad):
    """cov[x, u]: a box of widths wtab[u] reaches the cell at offset code x past its lower
    corner (every d_k <= widths_k - 1); empty (0 rows) where it would exceed COVER_TABLE_MAX."""
    D = int(np.prod(maxw.astype(np.float64)))
    if D * len(wtab) > COVER_TABLE_MAX:
        return np.zeros((0, len(wtab)), np.bool_)
    x = np.arange(D, dtype=np.int64)
    d = np.stack([(x // rad[k]) % maxw[k] for k in range(len(maxw))], axis=1)
    return np.all(d[:, None, :] <= wtab[None, :, :], axis=2)


@njit(cache=True, parallel=True)
def _bucket_sort(counts, order, key, K, glist):
    """Inside each bucket (in parallel): pairs sorted stably by their width key (a counting
    sort over the K keys, or insertion sort where K is large) and the width groups. Reads
    only the slot arrays, sequentially."""
    N = len(counts) - 1
    gcount = np.zeros(N, dtype=np.int32)
    T = 64
    step = (N + T - 1) // T
    for t in prange(T):
        counting = K <= 4096
        hist = np.zeros(K + 1 if counting else 1, dtype=np.int32)
        big = 0
        for b in range(t * step, min(N, (t + 1) * step)):
            big = max(big, counts[b + 1] - counts[b])
        tk = np.empty(big, dtype=key.dtype)
        to = np.empty(big, dtype=np.int32)
        for b in range(t * step, min(N, (t + 1) * step)):
            a, z = counts[b], counts[b + 1]
            if z - a > 1 and counting:
                for e in range(a, z):
                    hist[key[e] + 1] += 1
                for u in range(K):
                    hist[u + 1] += hist[u]
                for e in range(a, z):
                    kk = key[e]
                    f = hist[kk]
                    tk[f] = kk
                    to[f] = order[e]
                    hist[kk] = f + 1
                for u in range(K + 1):
                    hist[u] = 0
                for e in range(a, z):
                    key[e] = tk[e - a]
                    order[e] = to[e - a]
            elif z - a > 1:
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
                if e == a or key[e] != key[e - 1]:
                    glist[a + g] = e  # a group starts here
                    g += 1
            gcount[b] = g
    return glist, gcount


@njit(cache=True)
def _group_ratio(counts, key, step):
    """Pairs per width group, estimated on every ``step``-th bucket (distinct width keys)."""
    N = len(counts) - 1
    slots = 0
    groups = 0
    for b in range(0, N, step):
        a, z = counts[b], counts[b + 1]
        for e in range(a, z):
            first = True
            for f in range(a, e):
                if key[f] == key[e]:
                    first = False
                    break
            if first:
                groups += 1
        slots += z - a
    return slots / max(groups, 1)


#: group the pairs of a bucket by widths when groups hold at least this many pairs on average
#: (fewer: the sort and the indirection cost more than the width tests they save)
GROUP_MIN_PAIRS = 3.0


def _bucket(lo, hi, strides):
    """Pairs bucketed by their box's lower corner and, when it pays, grouped by widths inside
    a bucket (``grouped``); the arguments of :class:`PredIndex` up to ``b0``."""
    counts, order, key, wtab, cov, rad, maxw, b0 = _bucket_fill(lo, hi, strides,
                                                                numba.get_num_threads())
    if len(order) and _group_ratio(counts, key, 16) >= GROUP_MIN_PAIRS:
        glist = np.empty(len(order), dtype=np.int32)
        glist, gcount = _bucket_sort(counts, order, key, len(wtab), glist)
        grouped = True
    else:
        glist, gcount, grouped = np.zeros(1, np.int32), np.zeros(1, np.int32), False
    return dict(offsets=counts, order=order, key=key, wtab=wtab, cov=cov, rad=rad, maxw=maxw,
                glist=glist, gcount=gcount, grouped=grouped, b0=b0)


def _explicit(model, monitor=None):
    if isinstance(model, ExplicitModel):
        if monitor is not None:
            raise UnsupportedFormula("response formulas G (a -> F b) are not available with "
                                     "the dynamic abstraction yet")
        return True
    return False


def predecessor_index(boxes):
    """Bucket the enabled pairs of ``boxes`` (a TransitionBoxes): a :class:`PredIndex`, or a
    :class:`TiledIndex` on a tiled abstraction; the inverse CSR of an explicit model."""
    if _explicit(boxes):
        return explicit_pred(boxes)
    if getattr(boxes, "remote", None) is not None:
        return None  # each dask worker indexes its own tiles (dqverify.distributed)
    plan = getattr(boxes, "tiles", None)
    if plan is None:
        return PredIndex(**_bucket(boxes.lo, boxes.hi, boxes.grid.strides), c0=0)
    M, parts = boxes.n_inputs, []
    for t, (c0, c1) in enumerate(plan.ranges):
        lo, hi = boxes.lo[c0 * M:c1 * M], boxes.hi[c0 * M:c1 * M]
        a = _bucket(lo, hi, boxes.grid.strides)
        release(lo, hi)
        if plan.spill is not None:  # else the tiles' arrays stay in memory
            for name in ("offsets", "order", "key", "glist", "gcount"):
                a[name] = plan.spill.save(f"t{t}_{name}", a[name])
        parts.append(PredIndex(**a, c0=c0))
        release(*(a[k] for k in ("offsets", "order", "key", "glist", "gcount")))
    return TiledIndex(parts)


def global_buckets(idx: PredIndex, N: int):
    """(offsets, gcount) of an in-memory index over all N buckets (b0 = 0), for kernels that
    index buckets by the global flat id."""
    nb = len(idx.offsets) - 1
    off = np.empty(N + 1, dtype=np.int64)
    off[:idx.b0] = 0
    off[idx.b0:idx.b0 + nb + 1] = idx.offsets
    off[idx.b0 + nb + 1:] = idx.offsets[-1]
    gc = np.zeros(N, dtype=np.int32)
    if idx.grouped:
        gc[idx.b0:idx.b0 + nb] = idx.gcount
    return off, gc


def _parts(boxes, index) -> list:
    """The parts an index consists of (one, in memory)."""
    idx = index if index is not None else predecessor_index(boxes)
    return idx.parts if isinstance(idx, TiledIndex) else [idx]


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
def _scan_setup(c, strides, npts, per, maxw, cc, sz, contrib, own, T):
    """Set up the scan of the buckets c - d (0 <= d < sz): ``contrib[k, x]`` is the flat-id
    part of coordinate k at offset x, ``own[x]`` the thread that owns the buckets at offset x
    in the slowest dimension (blocks of maxw[n-1] coordinates, see _owner). Returns the
    number of buckets; the scan then walks them as an odometer (_scan_next), which needs no
    division per bucket."""
    tot = _pred_setup(c, strides, npts, per, maxw, cc, sz)
    n = len(strides)
    for k in range(n):
        for x in range(sz[k]):
            v = cc[k] - x
            if per[k] and v < 0:
                v += npts[k]
            contrib[k, x] = v * strides[k]
            if k == n - 1:
                own[x] = (v // maxw[k]) % T
    return tot


@njit(cache=True, inline="always")
def _scan_next(d, sz, contrib, rad, b, dix):
    """Advance the odometer d (dimension 0 fastest), the bucket id b and the offset code dix
    to the next scanned bucket; d returns to 0 after the last."""
    k = 0
    while d[k] + 1 == sz[k]:
        b += contrib[k, 0] - contrib[k, d[k]]
        dix -= d[k] * rad[k]
        d[k] = 0
        k += 1
        if k == len(d):
            return b, dix
    b += contrib[k, d[k] + 1] - contrib[k, d[k]]
    d[k] += 1
    dix += rad[k]
    return b, dix


@njit(cache=True, inline="always")
def _offset_code(d, rad, cov):
    """The scanned offset d as a row of ``cov`` (mixed radix maxw); -1 without a table."""
    if cov.shape[0] == 0:
        return -1
    x = 0
    for k in range(len(d)):
        x += d[k] * rad[k]
    return x


@njit(cache=True, inline="always")
def _covers(key, wtab, cov, e, d, dix):
    """Whether the box of bucketed pair e (widths − 1 in wtab[key[e]]) reaches the scanned
    cell, which lies d[k] past the box's lower corner in each dimension k (one lookup in the
    table cov[offset code, key] where there is one)."""
    w = key[e]
    if cov.shape[0] > 0:
        return cov[dix, w]
    for k in range(len(d)):
        if wtab[w, k] < d[k]:
            return False
    return True


@njit(cache=True, inline="always")
def _owner(b, block, T):
    """The thread that owns the slots of bucket b (blocks of ``block`` buckets, dealt
    round-robin)."""
    return (b // block) % T


@njit(cache=True, parallel=True)
def _reach_init(cnt, pair_ok, order, key, wtab, p0):
    """Counters of one part: the number of successors of each enabled slot (-1: not usable)."""
    Q, E = cnt.shape
    n = wtab.shape[1]
    for q in range(Q):
        for e in prange(E):
            if pair_ok[q, p0 + order[e]]:
                v = 1
                for k in range(n):
                    v *= wtab[key[e], k] + 1
                cnt[q, e] = v
            else:
                cnt[q, e] = -1


@njit(cache=True, inline="always")
def _reach_level_scan(who, strides, npts, per, M, delta, lab, domain, offsets, order, key,
                      wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0, reach_d, any_per, cnt,
                      frontier, nf, level, value, allowed, found, nfound):
    """The share of thread ``who`` in :func:`_reach_level_par` (the slots it owns), or with
    ``who = -1`` every slot (:func:`_reach_level_seq`); returns the new length of its
    ``found`` row. (One integer for both: numba does not inline a call of 32 arguments.)"""
    w = np.int64(who)  # a prange index may be unsigned: one signed type for t
    all_t = w < 0  # -1: every bucket, on this thread (found row 0)
    t = w if w >= 0 else np.int64(0)
    n = len(strides)
    Q, N = value.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    cc = np.empty(n, dtype=np.int64)
    sz = np.empty(n, dtype=np.int64)
    d = np.zeros(n, dtype=np.int64)
    contrib = np.empty((n, maxw.max()), dtype=np.int64)
    own = np.empty(maxw[n - 1], dtype=np.int64)
    k0 = nfound[t]
    for f in range(nf):
        node = frontier[f]
        c = node % N
        if not any_per and (c < b0 or c - reach_d >= b0 + nb):
            continue  # no bucket of this part lies in c's scan
        q2 = node // N
        lc = lab[c]
        tot = _scan_setup(c, strides, npts, per, maxw, cc, sz, contrib, own, T)
        b = c
        dix = 0
        d[:] = 0
        for s in range(tot):
            if s > 0:
                b, dix = _scan_next(d, sz, contrib, rad, b, dix)
            lb = b - b0
            if (not all_t and own[d[n - 1]] != t) or lb < 0 or lb >= nb:
                continue
            a0 = offsets[lb]
            # the two loops differ only in how slots are reached (the body is the same):
            # a branch inside the slot loop costs about 8% on the aircraft, a helper call
            # far more
            if grouped:
                ng = gcount[lb]
                for gi in range(ng):
                    g = glist[a0 + gi]
                    if not _covers(key, wtab, cov, g, d, dix):
                        continue
                    end = glist[a0 + gi + 1] if gi + 1 < ng else offsets[lb + 1]
                    for e in range(g, end):
                        for q in range(Q):
                            if delta[q, lc] != q2:
                                continue
                            cnt[q, e] -= 1
                            if cnt[q, e] == 0:
                                p = p0 + order[e]
                                i = p // M
                                if domain[q, i]:
                                    vi = value[q, i]
                                    if vi < 0:
                                        value[q, i] = level + 1
                                        found[t, k0] = q * N + i
                                        k0 += 1
                                        allowed[q, p] = True
                                    elif vi == level + 1:
                                        allowed[q, p] = True
            else:
                for e in range(a0, offsets[lb + 1]):
                    if _covers(key, wtab, cov, e, d, dix):
                        for q in range(Q):
                            if delta[q, lc] != q2:
                                continue
                            cnt[q, e] -= 1
                            if cnt[q, e] == 0:
                                p = p0 + order[e]
                                i = p // M
                                if domain[q, i]:
                                    vi = value[q, i]
                                    if vi < 0:
                                        value[q, i] = level + 1
                                        found[t, k0] = q * N + i
                                        k0 += 1
                                        allowed[q, p] = True
                                    elif vi == level + 1:
                                        allowed[q, p] = True
    return k0


@njit(cache=True, parallel=True)
def _reach_level_par(strides, npts, per, M, delta, lab, domain, offsets, order, key, wtab, cov,
                     rad, maxw, glist, gcount, grouped, b0, p0, reach_d, any_per, cnt, frontier,
                     nf, level, value, allowed, found, nfound):
    """One breadth-first level of the attractor on the product abstraction × monitor, for the
    pairs of one part (all pairs, or one tile).

    Product node (i, q): "at cell i, the monitor, having read i, is in q"; under input j its
    successors are (c, delta[q, lab[c]]) for c in box(i, j). The frontier holds the nodes of
    value ``level``; a pair fires when its last successor is won, and its cell gets
    ``level + 1`` if it had none.

    Parallel without atomics: the slots are dealt to the threads by blocks of buckets along the
    slowest dimension, and a thread decrements only its own slots' counters, so every counter
    has one writer. Several threads may give a cell the same value; each reports it in its own
    ``found`` row and :func:`_merge` keeps one queue entry per node. ``allowed[q, p]``: p fired
    while its cell was unwon or won on this very level, i.e. its largest successor value is
    value[q, i] - 1 (every successor strictly smaller: the permissive reach controller); each
    pair lies in one slot, so allowed has one writer too. Nothing depends on the number of
    threads or on how the pairs are split into parts.
    """
    Q, N = value.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    for t in prange(T):
        nfound[t] = _reach_level_scan(t, strides, npts, per, M, delta, lab, domain,
                      offsets, order, key, wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0,
                      reach_d, any_per, cnt, frontier, nf, level, value, allowed, found, nfound)
    return _touched(frontier, nf, N, b0, nb, reach_d, any_per)


@njit(cache=True, parallel=True)
def _reach_level_seq(strides, npts, per, M, delta, lab, domain, offsets, order, key, wtab, cov,
                     rad, maxw, glist, gcount, grouped, b0, p0, reach_d, any_per, cnt, frontier,
                     nf, level, value, allowed, found, nfound):
    """:func:`_reach_level_par` in one pass on the calling thread (every bucket, found row
    0), for small frontiers: there, waking the threads costs more than the level, and on a
    loaded machine a barrier per level stalls."""
    Q, N = value.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    for _ in prange(1):  # one chunk: compiled as the parallel body, run by one thread
        nfound[0] = _reach_level_scan(-1, strides, npts, per, M, delta, lab, domain, offsets,
                                      order, key, wtab, cov, rad, maxw, glist, gcount, grouped, b0,
                                      p0, reach_d, any_per, cnt, frontier, nf, level, value,
                                      allowed, found, nfound)
    return _touched(frontier, nf, N, b0, nb, reach_d, any_per)


@njit(cache=True)
def _touched(frontier, nf, N, b0, nb, reach_d, any_per):
    """Whether some frontier cell's scan meets the buckets of this part (its pages were read)."""
    if any_per:
        return nf > 0
    for f in range(nf):
        c = frontier[f] % N
        if not (c < b0 or c - reach_d >= b0 + nb):
            return True
    return False


@njit(cache=True)
def _merge(found, nfound, queued, frontier):
    """The next frontier: the nodes the threads found, once each, in id order (consecutive
    cells scan overlapping buckets, which then stay in cache). Returns its length."""
    Q, N = queued.shape
    nf = 0
    for t in range(found.shape[0]):
        for k in range(nfound[t]):
            node = found[t, k]
            if not queued[node // N, node % N]:
                queued[node // N, node % N] = True
                frontier[nf] = node
                nf += 1
    frontier[:nf] = np.sort(frontier[:nf])
    return nf


@njit(cache=True, parallel=True)
def _choose(value, allowed, M):
    """The smallest allowed input of each cell of positive value (-1 elsewhere)."""
    Q, N = value.shape
    choice = np.full((Q, N), -1, dtype=np.int32)
    for q in range(Q):
        for i in prange(N):
            if value[q, i] > 0:
                for j in range(M):
                    if allowed[q, i * M + j]:
                        choice[q, i] = j
                        break
    return choice


@njit(cache=True, parallel=True)
def _safety_init(gct, offsets, order, b0, p0, block, M):
    """Per-thread live-pair counts of the cells of one part: thread t counts the slots of the
    buckets it owns (see _owner)."""
    T, Q, N = gct.shape
    nb = len(offsets) - 1
    for t in prange(T):
        for lb in range(nb):
            if _owner(b0 + lb, block, T) == t:
                for e in range(offsets[lb], offsets[lb + 1]):
                    i = (p0 + order[e]) // M
                    for q in range(Q):
                        gct[t, q, i] += 1


@njit(cache=True, inline="always")
def _safety_level_scan(who, strides, npts, per, M, delta, lab, sure, offsets, order, key,
                       wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0, reach_d, any_per,
                       goodq, frontier, nf, alive, gct, found, nfound):
    """The share of thread ``who`` in :func:`_safety_level_par`, or every slot with
    ``who = -1`` (see :func:`_reach_level_scan`)."""
    w = np.int64(who)  # a prange index may be unsigned: one signed type for t
    all_t = w < 0  # -1: every bucket, on this thread (found row 0)
    t = w if w >= 0 else np.int64(0)
    n = len(strides)
    Q, N = alive.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    cc = np.empty(n, dtype=np.int64)
    sz = np.empty(n, dtype=np.int64)
    d = np.zeros(n, dtype=np.int64)
    contrib = np.empty((n, maxw.max()), dtype=np.int64)
    own = np.empty(maxw[n - 1], dtype=np.int64)
    k0 = nfound[t]
    for f in range(nf):
        node = frontier[f]
        c = node % N
        if not any_per and (c < b0 or c - reach_d >= b0 + nb):
            continue
        q2 = node // N
        lc = lab[c]
        tot = _scan_setup(c, strides, npts, per, maxw, cc, sz, contrib, own, T)
        b = c
        dix = 0
        d[:] = 0
        for s in range(tot):
            if s > 0:
                b, dix = _scan_next(d, sz, contrib, rad, b, dix)
            lb = b - b0
            if (not all_t and own[d[n - 1]] != t) or lb < 0 or lb >= nb:
                continue
            a0 = offsets[lb]
            if grouped:  # as in _reach_level: two loops, one body
                ng = gcount[lb]
                for gi in range(ng):
                    g = glist[a0 + gi]
                    if not _covers(key, wtab, cov, g, d, dix):
                        continue
                    end = glist[a0 + gi + 1] if gi + 1 < ng else offsets[lb + 1]
                    for e in range(g, end):
                        for q in range(Q):
                            if delta[q, lc] != q2 or not goodq[q, e]:
                                continue
                            goodq[q, e] = False
                            i = (p0 + order[e]) // M
                            if alive[q, i] and not sure[q, i]:
                                tw = own[d[n - 1]] if all_t else t  # the slot's owner
                                gct[tw, q, i] -= 1
                                if gct[tw, q, i] == 0 and (not all_t or _dead(gct, q, i)):
                                    found[t, k0] = q * N + i
                                    k0 += 1
            else:
                for e in range(a0, offsets[lb + 1]):
                    if _covers(key, wtab, cov, e, d, dix):
                        for q in range(Q):
                            if delta[q, lc] != q2 or not goodq[q, e]:
                                continue
                            goodq[q, e] = False
                            i = (p0 + order[e]) // M
                            if alive[q, i] and not sure[q, i]:
                                tw = own[d[n - 1]] if all_t else t  # the slot's owner
                                gct[tw, q, i] -= 1
                                if gct[tw, q, i] == 0 and (not all_t or _dead(gct, q, i)):
                                    found[t, k0] = q * N + i
                                    k0 += 1
    return k0


@njit(cache=True, parallel=True)
def _safety_level_par(strides, npts, per, M, delta, lab, sure, offsets, order, key, wtab, cov, rad,
                      maxw, glist, gcount, grouped, b0, p0, reach_d, any_per, goodq, frontier, nf,
                      alive, gct, found, nfound):
    """One level of dead nodes of the greatest fixed point, for the pairs of one part (see
    _reach_level): thread t alone clears the ``goodq`` bits of its slots and counts, in
    ``gct[t, q, i]``, the good slots of cell i among its own; a thread whose count of i reaches
    0 reports i, and :func:`_safety_merge` kills i when every thread's count is 0."""
    Q, N = alive.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    for t in prange(T):
        nfound[t] = _safety_level_scan(t, strides, npts, per, M, delta, lab, sure,
                      offsets, order, key, wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0,
                      reach_d, any_per, goodq, frontier, nf, alive, gct, found, nfound)
    return _touched(frontier, nf, N, b0, nb, reach_d, any_per)


@njit(cache=True, parallel=True)
def _safety_level_seq(strides, npts, per, M, delta, lab, sure, offsets, order, key, wtab, cov, rad,
                      maxw, glist, gcount, grouped, b0, p0, reach_d, any_per, goodq, frontier, nf,
                      alive, gct, found, nfound):
    """:func:`_safety_level_par` in one pass on the calling thread (every bucket, found row
    0; each live count decremented in its owner thread's row, so that the per-thread counts
    stay those of :func:`_safety_init`), for small frontiers (see :func:`_reach_level_seq`)."""
    Q, N = alive.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    for _ in prange(1):  # one chunk: compiled as the parallel body, run by one thread
        nfound[0] = _safety_level_scan(-1, strides, npts, per, M, delta, lab, sure, offsets, order,
                                       key, wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0,
                                       reach_d, any_per, goodq, frontier, nf, alive, gct, found,
                                       nfound)
    return _touched(frontier, nf, N, b0, nb, reach_d, any_per)


@njit(cache=True, inline="always")
def _dead(gct, q, i):
    """Every thread's count of live pairs of (q, i) is 0 (one pass reports a node once)."""
    for u in range(gct.shape[0]):
        if gct[u, q, i] != 0:
            return False
    return True


@njit(cache=True)
def _safety_merge(found, nfound, alive, gct, frontier):
    """Kill the reported cells whose live pairs are all gone; the next frontier, in id order."""
    Q, N = alive.shape
    T = gct.shape[0]
    nf = 0
    for t in range(found.shape[0]):
        for k in range(nfound[t]):
            node = found[t, k]
            q = node // N
            i = node % N
            if alive[q, i]:
                s = 0
                for u in range(T):
                    s += gct[u, q, i]
                if s == 0:
                    alive[q, i] = False
                    frontier[nf] = node
                    nf += 1
    frontier[:nf] = np.sort(frontier[:nf])
    return nf


@njit(cache=True)
def _safety_start(alive, sure, gct, frontier):
    """Cells without a live pair die at once; the first frontier is every dead node."""
    Q, N = alive.shape
    T = gct.shape[0]
    nf = 0
    for q in range(Q):
        for i in range(N):
            if alive[q, i] and not sure[q, i]:
                s = 0
                for t in range(T):
                    s += gct[t, q, i]
                if s == 0:
                    alive[q, i] = False
            if not alive[q, i]:
                frontier[nf] = q * N + i
                nf += 1
    return nf


@njit(cache=True, parallel=True)
def _safety_good(good, goodq, order, alive, p0, M):
    """good[q, p] for the pairs of one part: still good and its cell alive."""
    Q, E = goodq.shape
    for q in range(Q):
        for e in prange(E):
            p = p0 + order[e]
            good[q, p] = goodq[q, e] and alive[q, p // M]


@njit(cache=True, parallel=True)
def _pairs_inside_kernel(lo, hi, strides, npts, succ_off, succ, explicit, M, delta, lab, Z, c0,
                         c1, good):
    """good[q, p]: pair p of a cell c0 .. c1-1 is enabled and every successor
    (c, delta[q, lab[c]]) lies in Z."""
    Q, N = Z.shape
    for i in prange(c0, c1):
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
        idx = index or predecessor_index(boxes)
        v, c = ex_reach(boxes.succ_off, idx.pred_off, idx.pred, M, _lift(target, 1, N)[0],
                        _lift(domain, 1, N)[0], _lift(pair_ok, 1, N * M)[0])
        return ReachResult(v, c)
    mon = Monitor.trivial(N) if plain else monitor
    Q = mon.Q
    target, domain = _lift(target, Q, N), _lift(domain, Q, N)
    remote = getattr(boxes, "remote", None)
    if remote is not None:  # the tiles live on dask workers (dqverify.distributed)
        value, allowed = remote.reach(target, domain, pair_ok, mon)
    else:
        sweep = ReachSweep(boxes, _parts(boxes, index), mon, target, domain, pair_ok)
        queued = target.copy()
        frontier = np.zeros(Q * N, sweep.found.dtype)
        nf = first_frontier(target, frontier)
        level = 0
        while nf > 0:
            sweep.level(frontier, nf, level)
            nf = _merge(sweep.found, sweep.nfound, queued, frontier)
            level += 1
        _flush(boxes)
        value, allowed = sweep.value, sweep.allowed
    choice = _choose(value, allowed, M)
    if plain:
        return ReachResult(value[0], choice[0], allowed[0])
    return ReachResult(value, choice, allowed)


def first_frontier(mask, frontier) -> int:
    """The nodes of ``mask`` (Q, N) in id order into ``frontier``; returns their number."""
    nodes = np.flatnonzero(mask.ravel())
    frontier[:len(nodes)] = nodes
    return len(nodes)


class ReachSweep:
    """The state of :func:`reach` on some parts of an abstraction (all of them in process, or
    the tiles a dask worker holds, :mod:`dqverify.distributed`): counters, values and the
    permissive bits of the parts' pairs, and the ``found`` rows of one level. ``level``
    processes one breadth-first level of a frontier given from outside; the caller merges the
    found nodes (:func:`_merge`) into the next frontier. Only the values of the parts' own
    cells and the bits of their own pairs are written."""

    def __init__(self, boxes, parts, mon, target, domain, pair_ok):
        N, M = boxes.n_cells, boxes.n_inputs
        Q = mon.Q
        self.boxes, self.parts, self.mon, self.M = boxes, parts, mon, M
        self.domain = _lift(domain, Q, N)
        pair_ok = _lift(pair_ok, Q, N * M)
        self.value = np.full((Q, N), -1, dtype=np.int32)
        self.value[_lift(target, Q, N)] = 0
        self.allowed = np.zeros((Q, N * M), dtype=np.bool_)
        T = numba.get_num_threads()
        ndt = _node_dtype(Q * N)
        self.found = np.empty((T, Q * N), dtype=ndt)
        self.nfound = np.zeros(T, dtype=np.int64)
        self.cnts = []
        for part in parts:
            cnt = _scratch(boxes, part, "cnt", (Q, len(part.order)), _counter_dtype(part.maxw))
            _reach_init(cnt, pair_ok, part.order, part.key, part.wtab, part.c0 * M)
            _release(boxes, cnt)
            self.cnts.append(cnt)
        self.reach_ds = [_reach_d(boxes.grid, part) for part in parts]
        self.choose = _LevelChooser(_reach_level_par, _reach_level_seq)

    def level(self, frontier, nf, level) -> None:
        g, M, mon, boxes = self.boxes.grid, self.M, self.mon, self.boxes
        strides, npts, per = g.strides, g.npts, g.periodic_mask
        any_per = bool(per.any())
        self.nfound[:] = 0
        for part, cnt, rd in zip(self.parts, self.cnts, self.reach_ds):
            if self.choose(nf, strides, npts, per, M, mon.delta, mon.lab, self.domain,
                           part.offsets, part.order, part.key, part.wtab, part.cov, part.rad,
                           part.maxw, part.glist, part.gcount, part.grouped, part.b0,
                           part.c0 * M, rd, any_per, cnt, frontier, nf, level, self.value,
                           self.allowed, self.found, self.nfound):
                _release(boxes, cnt, part.offsets, part.order, part.key, part.glist,
                         part.gcount)


#: frontiers shorter than this are always processed on one thread
PAR_MIN_FRONTIER = 32


class _LevelChooser:
    """Picks, level by level, the parallel or the one-thread kernel of a fixed point by their
    measured cost per frontier node, kept per size class (powers of 2 of the frontier length):
    on a quiet machine the threads win from a few dozen nodes on; on a loaded one a barrier
    per level can stall for a scheduler slice, and the one-thread pass wins. Both kernels make
    the same writes, so the result does not depend on the choice. Every 32nd level of a class
    tries the other kernel, so the estimates follow a changing load."""

    def __init__(self, par, seq):
        self.fns = (par, seq)
        self.cost = {}  # (size class, 0 par / 1 seq) -> seconds per node (moving average)
        self.count = {}

    def __call__(self, nf, *args):
        if nf < PAR_MIN_FRONTIER:
            return self.fns[1](*args)
        if numba.get_num_threads() < 2:  # one thread: no barrier to stall on, and the
            return self.fns[0](*args)  # parallel kernel's outlined body is compiled tighter
        c = int(nf).bit_length()
        k = self.count.get(c, 0)
        self.count[c] = k + 1
        cp, cs = self.cost.get((c, 0)), self.cost.get((c, 1))
        if cp is None:
            m = 0
        elif cs is None:
            m = 1
        else:
            m = 0 if cp <= cs else 1
            if k % 32 == 31:
                m = 1 - m
        t0 = time.perf_counter()
        r = self.fns[m](*args)
        dt = (time.perf_counter() - t0) / nf
        old = self.cost.get((c, m))
        self.cost[(c, m)] = dt if old is None else 0.7 * old + 0.3 * dt
        return r


def _node_dtype(nodes: int):
    return np.int32 if nodes < 2 ** 31 else np.int64


def _reach_d(grid, part) -> int:
    """The largest flat-id distance from a cell back to a lower corner whose box covers it."""
    return int(sum((int(w) - 1) * int(s) for w, s in zip(part.maxw, grid.strides)))


def _scratch(boxes, part, name, shape, dtype):
    """A work array of one part: in memory, or memory-mapped in the tiles' spill folder (made
    once per part, shape and dtype, and reused)."""
    plan = getattr(boxes, "tiles", None)
    if plan is None or plan.spill is None:
        return np.empty(shape, dtype=dtype)
    cache = part.__dict__.setdefault("_scratch", {})
    k = (name, tuple(shape), np.dtype(dtype).str)
    if k not in cache:
        cache[k] = plan.spill.array(f"t{part.c0}_{name}_{len(cache)}", shape, dtype)
    return cache[k]


def _flush(boxes):
    plan = getattr(boxes, "tiles", None)
    if plan is not None and plan.spill is not None:
        plan.flush()


def _release(boxes, *arrays):
    """Tile data touched by a fixed point: its pages go back under the plan's budget."""
    plan = getattr(boxes, "tiles", None)
    if plan is not None:
        plan.touch(*arrays)


def _counter_dtype(maxw):
    """int16 counters when no box holds more than 32,767 cells (half the memory traffic)."""
    return np.int16 if int(np.prod(maxw.astype(np.float64))) < 2 ** 15 else np.int32


def _block(grid, idx) -> int:  # idx: a PredIndex (its maxw)
    """Buckets per ownership block: a slab of the slowest dimension as thick as the widest box
    in it, so that a cell's scan stays in one or two blocks and the blocks of a wave front are
    spread over the threads."""
    n = grid.n
    return int(grid.strides[n - 1]) * max(1, int(idx.maxw[n - 1]))


def reach_allowed(boxes, result: ReachResult, pair_ok=None) -> np.ndarray:
    """(N, M) inputs that strictly decrease the value (all progress inputs; plain games)."""
    N, M = boxes.n_cells, boxes.n_inputs
    if result.allowed is not None and result.allowed.ndim == 1:
        # the kernel's: it honoured the pair_ok that reach() was given
        a = result.allowed if pair_ok is None else result.allowed & np.asarray(pair_ok, bool)
        return a.reshape(N, M)
    if getattr(boxes, "remote", None) is not None:
        raise UnsupportedFormula("reach_allowed: the permissive table of a distributed run is "
                                 "the one its reach returned (result.allowed)")
    pair_ok = (np.ones(N * M, np.bool_) if pair_ok is None
               else np.ascontiguousarray(pair_ok, np.bool_))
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
        idx = index or predecessor_index(boxes)
        a, g = ex_safety(boxes.succ_off, idx.pred_off, idx.pred, M, _lift(safe, 1, N)[0].copy(),
                         _lift(sure, 1, N, default=False)[0].copy())
        return SafetyResult(a, g)
    mon = Monitor.trivial(N) if plain else monitor
    Q = mon.Q
    sure = _lift(sure, Q, N, default=False)
    safe = _lift(safe, Q, N)
    remote = getattr(boxes, "remote", None)
    if remote is not None:  # the tiles live on dask workers (dqverify.distributed)
        alive, good = remote.safety(safe, sure, mon)
    else:
        sweep = SafetySweep(boxes, _parts(boxes, index), mon, safe, sure)
        frontier = np.empty(Q * N, dtype=sweep.found.dtype)
        nf = sweep.start(frontier)
        while nf > 0:
            sweep.level(frontier, nf)
            nf = sweep.merge(frontier)
        sweep.gct = sweep.found = None
        good = np.zeros((Q, N * M), dtype=np.bool_)
        sweep.good(good)
        _flush(boxes)
        alive = sweep.alive
    return SafetyResult(alive[0], good[0]) if plain else SafetyResult(alive, good)


class SafetySweep:
    """The state of :func:`safety` on some parts of an abstraction (all in process, or a dask
    worker's tiles): per-thread live-pair counts of the parts' cells, the good bits of their
    slots, ``alive`` (exact for the parts' own cells) and one level's ``found`` rows.
    ``start`` writes the first frontier (every node dead from the start), ``level`` clears the
    pairs whose box meets a frontier node, ``merge`` kills the cells left without a live pair
    and writes them, in id order, as the next frontier."""

    def __init__(self, boxes, parts, mon, safe, sure):
        N, M = boxes.n_cells, boxes.n_inputs
        Q = mon.Q
        self.boxes, self.parts, self.mon, self.M = boxes, parts, mon, M
        self.sure = _lift(sure, Q, N, default=False)
        self.alive = _lift(safe, Q, N) | self.sure
        T = numba.get_num_threads()
        self.gct = np.zeros((T, Q, N), dtype=np.int32)
        self.goods = []
        for part in parts:
            _safety_init(self.gct, part.offsets, part.order, part.b0, part.c0 * M,
                         _block(boxes.grid, part), M)
            goodq = _scratch(boxes, part, "goodq", (Q, len(part.order)), np.bool_)
            goodq[...] = True
            _release(boxes, goodq, part.offsets, part.order)
            self.goods.append(goodq)
        self.found = np.empty((T, Q * N), dtype=_node_dtype(Q * N))
        self.nfound = np.zeros(T, dtype=np.int64)
        self.reach_ds = [_reach_d(boxes.grid, part) for part in parts]
        self.choose = _LevelChooser(_safety_level_par, _safety_level_seq)

    def start(self, frontier) -> int:
        return _safety_start(self.alive, self.sure, self.gct, frontier)

    def level(self, frontier, nf) -> None:
        g, M, mon, boxes = self.boxes.grid, self.M, self.mon, self.boxes
        strides, npts, per = g.strides, g.npts, g.periodic_mask
        any_per = bool(per.any())
        self.nfound[:] = 0
        for part, goodq, rd in zip(self.parts, self.goods, self.reach_ds):
            if self.choose(nf, strides, npts, per, M, mon.delta, mon.lab, self.sure,
                           part.offsets, part.order, part.key, part.wtab, part.cov, part.rad,
                           part.maxw, part.glist, part.gcount, part.grouped, part.b0,
                           part.c0 * M, rd, any_per, goodq, frontier, nf, self.alive, self.gct,
                           self.found, self.nfound):
                _release(boxes, goodq, part.offsets, part.order, part.key, part.glist,
                         part.gcount)

    def merge(self, frontier) -> int:
        return _safety_merge(self.found, self.nfound, self.alive, self.gct, frontier)

    def good(self, good) -> None:
        """good[q, p] for the parts' pairs: still good and the cell alive."""
        for part, goodq in zip(self.parts, self.goods):
            _safety_good(good, goodq, part.order, self.alive, part.c0 * self.M, self.M)
            _release(self.boxes, goodq, part.order)


def pairs_inside(boxes, Z, monitor=None) -> np.ndarray:
    """Enabled pairs whose successors all lie in ``Z``: (N·M,), or (Q, N·M) with a monitor."""
    N = boxes.n_cells
    plain = monitor is None
    _explicit(boxes, monitor)  # no monitors on explicit models yet
    mon = Monitor.trivial(N) if plain else monitor
    Z = _lift(Z, mon.Q, N)
    remote = getattr(boxes, "remote", None)
    if remote is not None:
        good = remote.pairs_inside(Z, mon)
    else:
        good = np.zeros((mon.Q, N * boxes.n_inputs), dtype=np.bool_)
        plan = getattr(boxes, "tiles", None)
        pairs_inside_ranges(boxes, Z, mon, plan.ranges if plan is not None else [(0, N)], good)
    return good[0] if plain else good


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
