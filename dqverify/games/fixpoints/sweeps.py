"""The state of one fixed point over some parts of an abstraction (all of them in process,
the tiles of a tiled run, or the tiles a dask worker holds): :class:`ReachSweep`,
:class:`SafetySweep`, the monitor of response formulas, and the choice between the parallel
and the one-thread level kernel."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from .kernels import (
    _reach_init,
    _reach_level_par,
    _reach_level_seq,
    _safety_good,
    _safety_init,
    _safety_level_par,
    _safety_level_seq,
    _safety_merge,
    _safety_start,
)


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


def _lift(a, Q, shape_last, dtype=np.bool_, default=True):
    """(X,) -> (Q, X) for the plain game; (Q, X) unchanged."""
    if a is None:
        return np.full((Q, shape_last), default, dtype=dtype)
    a = np.asarray(a, dtype=dtype)
    if a.ndim == 1:
        a = np.broadcast_to(a, (Q, a.shape[0]))
    return np.ascontiguousarray(a)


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
        self.part_ts = [part_tuple(boxes.grid, part, M) for part in parts]
        self.choose = _LevelChooser(_reach_level_par, _reach_level_seq)

    def level(self, frontier, nf, level) -> None:
        game = game_tuple(self.boxes.grid, self.M, self.mon, self.domain)
        self.nfound[:] = 0
        for part, pt, cnt in zip(self.parts, self.part_ts, self.cnts):
            work = (cnt, frontier, nf, level, self.value, self.allowed, self.found, self.nfound)
            if self.choose(nf, game, pt, work):
                _release(self.boxes, cnt, part.offsets, part.order, part.key, part.glist,
                         part.gcount)


def game_tuple(grid, M, mon, states) -> tuple:
    """The ``game`` tuple of the level kernels: (strides, npts, per, any_per, M, delta, lab,
    states), ``states`` the domain (reach) or the sure states (safety)."""
    per = grid.periodic_mask
    return (grid.strides, grid.npts, per, bool(per.any()), M, mon.delta, mon.lab, states)


def part_tuple(grid, part, M) -> tuple:
    """The ``part`` tuple of the level kernels for one part's index (a :class:`PredIndex`):
    its buckets and slots, its first pair ``c0 * M`` and its scan distance."""
    return (part.offsets, part.order, part.key, part.wtab, part.cov, part.rad, part.maxw,
            part.glist, part.gcount, part.grouped, part.b0, part.c0 * M, _reach_d(grid, part))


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
    """A work array of one part, from the abstraction's back-end (in memory, or a spilled tile
    made once per part, shape and dtype and reused)."""
    return boxes.backend.scratch((part.c0, name), shape, dtype)


def _flush(boxes):
    boxes.backend.flush()


def _release(boxes, *arrays):
    """Tile data touched by a fixed point: its pages go back under the back-end's budget."""
    boxes.backend.touch(*arrays)


def _counter_dtype(maxw):
    """int16 counters when no box holds more than 32,767 cells (half the memory traffic)."""
    return np.int16 if int(np.prod(maxw.astype(np.float64))) < 2 ** 15 else np.int32


def _block(grid, idx) -> int:  # idx: a PredIndex (its maxw)
    """Buckets per ownership block: a slab of the slowest dimension as thick as the widest box
    in it, so that a cell's scan stays in one or two blocks and the blocks of a wave front are
    spread over the threads."""
    n = grid.n
    return int(grid.strides[n - 1]) * max(1, int(idx.maxw[n - 1]))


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
        self.part_ts = [part_tuple(boxes.grid, part, M) for part in parts]
        self.choose = _LevelChooser(_safety_level_par, _safety_level_seq)

    def start(self, frontier) -> int:
        return _safety_start(self.alive, self.sure, self.gct, frontier)

    def level(self, frontier, nf) -> None:
        game = game_tuple(self.boxes.grid, self.M, self.mon, self.sure)
        self.nfound[:] = 0
        for part, pt, goodq in zip(self.parts, self.part_ts, self.goods):
            work = (goodq, frontier, nf, self.alive, self.gct, self.found, self.nfound)
            if self.choose(nf, game, pt, work):
                _release(self.boxes, goodq, part.offsets, part.order, part.key, part.glist,
                         part.gcount)

    def merge(self, frontier) -> int:
        return _safety_merge(self.found, self.nfound, self.alive, self.gct, frontier)

    def good(self, good) -> None:
        """good[q, p] for the parts' pairs: still good and the cell alive."""
        for part, goodq in zip(self.parts, self.goods):
            _safety_good(good, goodq, part.order, self.alive, part.c0 * self.M, self.M)
            _release(self.boxes, goodq, part.order)
