"""The numba kernels of the fixed points: one breadth-first level of the reach attractor and
of the safety fixed point (parallel without atomics, and on one thread), their initialisation,
merging and the permissive tables. The arrays a level kernel reads travel as three tuples:
``game`` (the product abstraction × monitor), ``part`` (one part's bucketed index) and ``work``
(the level's frontier, values and found rows)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ...abstractions.succ import pair_count, pair_succ
from .index import _covers, _owner, _scan_next, _scan_setup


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
def _reach_level_scan(who, game, part, work):
    """The share of thread ``who`` in :func:`_reach_level_par` (the slots it owns), or with
    ``who = -1`` every slot (:func:`_reach_level_seq`); returns the new length of its
    ``found`` row. (One integer for both: numba does not inline a call of 32 arguments.)"""
    strides, npts, per, any_per, M, delta, lab, domain = game
    offsets, order, key, wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0, reach_d = part
    cnt, frontier, nf, level, value, allowed, found, nfound = work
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
def _reach_level_par(game, part, work):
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

    The arrays travel as three tuples (numba unpacks them at compile time):

    - ``game`` = (strides, npts, per, any_per, M, delta, lab, domain): the grid, the monitor
      and the states allowed on the way (:func:`~dqverify.games.fixpoints.sweeps.game_tuple`);
    - ``part`` = (offsets, order, key, wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0,
      reach_d): one part's bucketed index (:class:`~dqverify.games.fixpoints.index.PredIndex`),
      its first pair and its scan distance (:func:`~dqverify.games.fixpoints.sweeps.part_tuple`);
    - ``work`` = (cnt, frontier, nf, level, value, allowed, found, nfound): the level's
      frontier and what it writes.
    """
    any_per, value = game[3], work[4]
    frontier, nf, found, nfound = work[1], work[2], work[6], work[7]
    offsets, b0, reach_d = part[0], part[10], part[12]
    Q, N = value.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    for t in prange(T):
        nfound[t] = _reach_level_scan(t, game, part, work)
    return _touched(frontier, nf, N, b0, nb, reach_d, any_per)


@njit(cache=True, parallel=True)
def _reach_level_seq(game, part, work):
    """:func:`_reach_level_par` in one pass on the calling thread (every bucket, found row
    0), for small frontiers: there, waking the threads costs more than the level, and on a
    loaded machine a barrier per level stalls."""
    any_per, value = game[3], work[4]
    frontier, nf, nfound = work[1], work[2], work[7]
    offsets, b0, reach_d = part[0], part[10], part[12]
    Q, N = value.shape
    nb = len(offsets) - 1
    for _ in prange(1):  # one chunk: compiled as the parallel body, run by one thread
        nfound[0] = _reach_level_scan(-1, game, part, work)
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
def _safety_level_scan(who, game, part, work):
    """The share of thread ``who`` in :func:`_safety_level_par`, or every slot with
    ``who = -1`` (see :func:`_reach_level_scan`)."""
    strides, npts, per, any_per, M, delta, lab, sure = game
    offsets, order, key, wtab, cov, rad, maxw, glist, gcount, grouped, b0, p0, reach_d = part
    goodq, frontier, nf, alive, gct, found, nfound = work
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
def _safety_level_par(game, part, work):
    """One level of dead nodes of the greatest fixed point, for the pairs of one part (see
    _reach_level): thread t alone clears the ``goodq`` bits of its slots and counts, in
    ``gct[t, q, i]``, the good slots of cell i among its own; a thread whose count of i reaches
    0 reports i, and :func:`_safety_merge` kills i when every thread's count is 0."""
    any_per = game[3]
    goodq, frontier, nf, alive, gct, found, nfound = work
    offsets, b0, reach_d = part[0], part[10], part[12]
    Q, N = alive.shape
    T = found.shape[0]
    nb = len(offsets) - 1
    for t in prange(T):
        nfound[t] = _safety_level_scan(t, game, part, work)
    return _touched(frontier, nf, N, b0, nb, reach_d, any_per)


@njit(cache=True, parallel=True)
def _safety_level_seq(game, part, work):
    """:func:`_safety_level_par` in one pass on the calling thread (every bucket, found row
    0; each live count decremented in its owner thread's row, so that the per-thread counts
    stay those of :func:`_safety_init`), for small frontiers (see :func:`_reach_level_seq`)."""
    any_per = game[3]
    goodq, frontier, nf, alive, gct, found, nfound = work
    offsets, b0, reach_d = part[0], part[10], part[12]
    Q, N = alive.shape
    nb = len(offsets) - 1
    for _ in prange(1):  # one chunk: compiled as the parallel body, run by one thread
        nfound[0] = _safety_level_scan(-1, game, part, work)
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
