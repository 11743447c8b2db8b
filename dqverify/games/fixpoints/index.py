"""The predecessor index: the enabled pairs bucketed by the lower corner of their successor
box (counting sort), and the scan of the buckets whose boxes may contain a cell. Nothing per
transition is stored (docs/architecture.md, "Storage")."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from ...abstractions.explicit import ExplicitModel, explicit_pred
from ...abstractions.tiles import release
from ...errors import UnsupportedFormula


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
    return boxes.backend.index(_index_local, boxes)  # a remote back-end indexes on its workers


def _index_local(boxes):
    """The index in process: one :class:`PredIndex`, or one per tile of a tiled back-end
    (its arrays kept in the back-end's storage)."""
    ranges = boxes.backend.tile_ranges()
    if ranges is None:
        return PredIndex(**_bucket(boxes.lo, boxes.hi, boxes.grid.strides), c0=0)
    M, parts = boxes.n_inputs, []
    for t, (c0, c1) in enumerate(ranges):
        lo, hi = boxes.lo[c0 * M:c1 * M], boxes.hi[c0 * M:c1 * M]
        a = _bucket(lo, hi, boxes.grid.strides)
        release(lo, hi)
        for name in ("offsets", "order", "key", "glist", "gcount"):
            a[name] = boxes.backend.keep(f"t{t}_{name}", a[name])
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
