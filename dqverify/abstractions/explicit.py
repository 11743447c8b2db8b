"""Symbolic models with explicit successor lists (CSR), and their game kernels.

The dynamic abstraction (a union of local lattices, :mod:`dqverify.abstractions.dynamic`)
has far fewer states than a uniform grid but no global box structure, so
its transitions are stored as compressed rows: pair p = state·M + input has
the successors ``succ[succ_off[p]:succ_off[p+1]]`` (none: input disabled).
The kernels here are the explicit-graph twins of the box kernels of
:mod:`dqverify.games.fixpoints` (same worklist algorithms, predecessors from an
inverse CSR); the kernels that only read successors serve both forms through
:mod:`dqverify.abstractions.succ`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .backend import Backend, InMemory

__all__ = ["ExplicitModel", "ExplicitPred", "explicit_pred"]


@dataclass
class ExplicitModel:
    """Transitions as CSR rows per (state, input) pair.

    ``n_cells`` states (the name the synthesis code uses), ``inputs`` (M, m),
    ``succ_off`` (N·M + 1,) int64, ``succ`` (T,) int32. ``grid`` is None:
    states are located by the model's owner (e.g. region lattices).
    """

    n_cells: int
    inputs: np.ndarray
    succ_off: np.ndarray
    succ: np.ndarray
    excluded: np.ndarray
    grid: object = None
    timings: dict = field(default_factory=dict)
    #: explicit models are held in memory (:mod:`dqverify.abstractions.backend`)
    backend: Backend = field(default_factory=InMemory)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_transitions(self) -> int:
        return int(len(self.succ))

    def enabled(self) -> np.ndarray:
        return (np.diff(self.succ_off) > 0).reshape(self.n_cells, self.n_inputs)

    def enabled_count(self) -> int:
        return int(self.enabled().sum())

    def successors(self, i: int, j: int) -> np.ndarray:
        p = i * self.n_inputs + j
        return np.sort(self.succ[self.succ_off[p]:self.succ_off[p + 1]].astype(np.int64))

    def nbytes(self) -> int:
        return self.succ_off.nbytes + self.succ.nbytes


@dataclass
class ExplicitPred:
    """Inverse CSR: the pairs having state s as a successor."""

    pred_off: np.ndarray
    pred: np.ndarray


@njit(cache=True)
def _pred_csr(succ_off, succ, S):
    P = len(succ_off) - 1
    off = np.zeros(S + 1, dtype=np.int64)
    for t in range(len(succ)):
        off[succ[t] + 1] += 1
    for s in range(S):
        off[s + 1] += off[s]
    pred = np.empty(len(succ), dtype=np.int32)
    fill = off[:S].copy()
    for p in range(P):
        for t in range(succ_off[p], succ_off[p + 1]):
            s = succ[t]
            pred[fill[s]] = p
            fill[s] += 1
    return off, pred


def explicit_pred(model: ExplicitModel) -> ExplicitPred:
    off, pred = _pred_csr(model.succ_off, model.succ, model.n_cells)
    return ExplicitPred(off, pred)


@njit(cache=True)
def ex_reach(succ_off, pred_off, pred, M, target, domain, pair_ok):
    P = len(succ_off) - 1
    N = len(target)
    cnt = np.empty(P, dtype=np.int32)
    for p in range(P):
        d = succ_off[p + 1] - succ_off[p]
        cnt[p] = d if (d > 0 and pair_ok[p]) else -1
    value = np.full(N, -1, dtype=np.int32)
    choice = np.full(N, -1, dtype=np.int32)
    queue = np.empty(N, dtype=np.int64)
    head, tail = 0, 0
    for i in range(N):
        if target[i]:
            value[i] = 0
            queue[tail] = i
            tail += 1
    while head < tail:
        c = queue[head]
        head += 1
        for t in range(pred_off[c], pred_off[c + 1]):
            p = pred[t]
            cnt[p] -= 1
            if cnt[p] == 0:
                i = p // M
                if value[i] < 0 and domain[i]:
                    value[i] = value[c] + 1
                    choice[i] = p % M
                    queue[tail] = i
                    tail += 1
    return value, choice


@njit(cache=True)
def ex_safety(succ_off, pred_off, pred, M, safe, sure):
    P = len(succ_off) - 1
    N = len(safe)
    good = np.zeros(P, dtype=np.bool_)
    gc = np.zeros(N, dtype=np.int32)
    for p in range(P):
        if succ_off[p + 1] > succ_off[p]:
            good[p] = True
            gc[p // M] += 1
    alive = safe | sure
    queue = np.empty(N, dtype=np.int64)
    head, tail = 0, 0
    for i in range(N):
        if alive[i] and gc[i] == 0 and not sure[i]:
            alive[i] = False
        if not alive[i]:
            queue[tail] = i
            tail += 1
    while head < tail:
        c = queue[head]
        head += 1
        for t in range(pred_off[c], pred_off[c + 1]):
            p = pred[t]
            if not good[p]:
                continue
            good[p] = False
            i = p // M
            if alive[i] and not sure[i]:
                gc[i] -= 1
                if gc[i] == 0:
                    alive[i] = False
                    queue[tail] = i
                    tail += 1
    for p in range(P):
        if good[p] and not alive[p // M]:
            good[p] = False
    return alive, good


@njit(cache=True)
def _dedup_kernel(succ_off, succ, M, classes):
    """keep[p]: pair p is enabled and no earlier input of its state has the same successors
    (and the same ``classes`` entry, where it is not empty)."""
    P = len(succ_off) - 1
    keep = np.zeros(P, dtype=np.bool_)
    N = P // M
    for i in range(N):
        for j in range(M):
            p = i * M + j
            a, b = succ_off[p], succ_off[p + 1]
            if b == a:
                continue
            dup = False
            for j2 in range(j):
                p2 = i * M + j2
                if not keep[p2] or (len(classes) and classes[p2] != classes[p]):
                    continue
                a2, b2 = succ_off[p2], succ_off[p2 + 1]
                if b2 - a2 != b - a:
                    continue
                same = True
                for t in range(b - a):  # rows are filled in the same box order
                    if succ[a + t] != succ[a2 + t]:
                        same = False
                        break
                if same:
                    dup = True
                    break
            keep[p] = not dup
    return keep


def keep_pairs(model: ExplicitModel, keep) -> ExplicitModel:
    """``model`` with only the pairs where ``keep`` (N·M bools) holds enabled: the others'
    rows become empty (fewer choices, the same successors for the rest)."""
    keep = np.asarray(keep, bool)
    deg = np.diff(model.succ_off) * keep
    off = np.concatenate([[0], np.cumsum(deg)]).astype(np.int64)
    mask = np.repeat(keep, np.diff(model.succ_off))
    return ExplicitModel(model.n_cells, model.inputs, off, model.succ[mask].copy(),
                         model.excluded, model.grid, dict(model.timings))


def reduce_inputs(model: ExplicitModel, classes=None) -> ExplicitModel:
    """U₂ of Section IV-C: per state, one input for each distinct successor set.

    Inputs with the same successors are interchangeable in every game, so the winning sets
    are unchanged; transitions and pairs shrink. ``classes`` (N·M,): inputs are
    interchangeable only within a class too (the letters their flow pipes show between
    samples, :class:`~dqverify.abstractions.pipes.PipeLetters`), or None.
    """
    cls = np.zeros(0, np.int32) if classes is None else np.ascontiguousarray(classes, np.int32)
    return keep_pairs(model, _dedup_kernel(model.succ_off, model.succ, model.n_inputs, cls))
