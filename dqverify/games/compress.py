"""Certified compression: a permissive controller determinized into a small decision tree.

A symbolic controller is a lookup table over the cells of its domain; its size is the field's
known deployment problem (issue #28). The games here leave, per cell, a *set* of inputs that
keep the guarantee (:attr:`~dqverify.games.controller.Controller.permissive`):

* reach and until: the inputs whose successors all have a smaller ranking value
  (:func:`dqverify.games.fixpoints.reach_allowed`), so any choice among them keeps the ranking
  argument (the value decreases along every run until the goal);
* safety: the inputs whose successors all stay in the invariant.

:func:`compress` builds an axis-aligned decision tree over the cells' integer coordinates
whose every leaf names **one input allowed on every domain cell that reaches it**, or LOSING
for the cells outside the domain (the runtime's domain test, in the same tree). So the
tree's controller is a choice inside the permissive controller on every cell, and correct by
the same argument; it is nevertheless checked again by the independent certificate check, the
closed-loop model check and the simulation (:meth:`dqverify.solution.Solution.compress`), and
a tree that fails one is a bug (exit 3).

The tree is grown greedily, top down, as dtControl does: a node whose cells share an allowed
label is a leaf; otherwise it is split at the threshold of one coordinate, chosen by one of
three criteria — the fewest cells without their side's most common label, the least entropy of
the sides' label frequencies, or dtControl's MaxFreq (each cell given its allowed label most
frequent in the node, then the least entropy) — counted for every coordinate and every
threshold at once from per-value label counts (no Python loop per cell or threshold). The
smallest of the three trees is kept, and a small one is searched again with one level of
lookahead at its root. Reach goals are the label ``DONE``.

Memory controllers get one tree per memory value, their labels an input and the next memory
(:func:`allowed_labels`); automaton controllers one tree per automaton state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..abstractions.succ import model_arrays, pair_count, pair_succ

__all__ = ["DecisionTree", "DONE", "LOSING", "compress", "grow", "grow_by", "allowed_labels"]

#: the label of reach goals: no input, the run is done
DONE = -2
#: the label of cells outside the winning domain
LOSING = -3


@dataclass(frozen=True)
class DecisionTree:
    """An axis-aligned decision tree over integer cell coordinates. Node i is a leaf when
    ``feature[i] < 0``, with ``label[i]`` (an input index, :data:`DONE` or :data:`LOSING`);
    else a cell goes to
    ``left[i]`` when its coordinate ``feature[i]`` is at most ``threshold[i]``, to ``right[i]``
    otherwise. Node 0 is the root."""

    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    label: np.ndarray
    seconds: float = 0.0

    @property
    def n_nodes(self) -> int:
        return int(len(self.feature))

    @property
    def n_decisions(self) -> int:
        return int(np.count_nonzero(self.feature >= 0))

    @property
    def depth(self) -> int:
        d = np.zeros(self.n_nodes, np.int64)
        for i in range(self.n_nodes):  # children come after their parent
            if self.feature[i] >= 0:
                d[self.left[i]] = d[self.right[i]] = d[i] + 1
        return int(d.max()) if self.n_nodes else 0

    def predict(self, coords) -> np.ndarray:
        """The labels of cells given by their integer coordinates (rows), all at once: every
        cell descends one level per round."""
        coords = np.atleast_2d(np.asarray(coords, np.int64))
        node = np.zeros(len(coords), np.int64)
        rows = np.arange(len(coords))
        while True:
            f = self.feature[node]
            inner = f >= 0
            if not inner.any():
                return self.label[node].astype(np.int64)
            r = rows[inner]
            go_left = coords[r, f[inner]] <= self.threshold[node[inner]]
            node[r] = np.where(go_left, self.left[node[inner]], self.right[node[inner]])

    def to_dict(self) -> dict:
        return {"nodes": self.n_nodes, "decisions": self.n_decisions, "depth": self.depth,
                "seconds": round(self.seconds, 6)}


def allowed_labels(ctrl, memory: int = 0, model=None) -> tuple:
    """(cells, allowed) of one memory of ``ctrl``: its domain cells (N_d,) and per cell the
    labels that keep the guarantee, (N_d, L + 1) bool, the last column :data:`DONE`.

    * One memory with a permissive table (reach, until, safety): L = M, the table's inputs.
    * Other memory controllers (reach-and-stay, patrolling, responses): label j·K + m′ is
      input j with next memory m′ (K memories), allowed where m′ is the table's next memory
      and input j passes the certificate's local test (:mod:`dqverify.checks.certify`) on the
      boxes of ``model``: every successor wins in m′ and, in a ranked memory above value 0,
      has a smaller value there. So the value function and the winning sets stay a
      certificate of every choice the tree makes.
    * Automaton controllers: only the controller's own input (their certificate is the
      parity condition on the closed loop, not a local one), L = M.
    """
    win = ctrl.winning[memory]
    cells = np.flatnonzero(win)
    M = len(ctrl.inputs)
    K = ctrl.n_memory
    if ctrl.automaton is None and not (ctrl.permissive is not None and K == 1):
        if model is None:
            raise ValueError(f"a {ctrl.kind!r} controller with {K} memories is compressed "
                             "with its abstraction's boxes (the solution's)")
        return cells, _memory_allowed(ctrl, memory, model, cells)
    allowed = np.zeros((len(cells), M + 1), bool)
    if ctrl.automaton is None:
        allowed[:, :-1] = ctrl.permissive[cells]
    done = ctrl.choice[memory, cells] < 0
    if ctrl.goal is not None and ctrl.automaton is None:
        done &= ctrl.goal[memory, cells]
    allowed[done, :] = False
    allowed[done, -1] = True
    stuck = ~allowed.any(axis=1)
    if stuck.any():  # the controller's own choice is always allowed
        j = ctrl.choice[memory, cells[stuck]]
        allowed[np.flatnonzero(stuck), np.where(j >= 0, j, allowed.shape[1] - 1)] = True
    return cells, allowed


@njit(cache=True, parallel=True)
def _local_test(arrays, M, m, winning, nxt, value, ranked, cells, out):
    """out[r, j]: input j at cell cells[r] of memory m passes the certificate's local test
    with the table's next memory (:func:`allowed_labels`)."""
    lo, hi, strides, npts, succ_off, succ, explicit = arrays
    for r in prange(len(cells)):
        i = cells[r]
        m2 = nxt[m, i]
        if m2 < 0:
            continue
        v = value[m, i]
        for j in range(M):
            p = i * M + j
            tot = pair_count(lo, hi, succ_off, explicit, p)
            if tot == 0:
                continue
            ok = True
            for t in range(tot):
                c = pair_succ(lo, hi, strides, npts, succ_off, succ, explicit, p, t)
                if not winning[m2, c] or (ranked[m] and v > 0 and value[m2, c] >= v):
                    ok = False
                    break
            out[r, j] = ok


def _memory_allowed(ctrl, memory, model, cells):
    """The (cell, input, next memory) labels of :func:`allowed_labels` for memory
    controllers."""
    K, N = ctrl.winning.shape
    M = len(ctrl.inputs)
    value = ctrl.value if ctrl.value is not None else np.full((K, N), -1, np.int32)
    ranked = ctrl.ranked if ctrl.ranked is not None else np.zeros(K, bool)
    ok = np.zeros((len(cells), M), bool)
    _local_test(model_arrays(model), M, memory, np.ascontiguousarray(ctrl.winning),
                np.ascontiguousarray(ctrl.next_memory, np.int64),
                np.ascontiguousarray(value, np.int64), np.ascontiguousarray(ranked, bool),
                cells.astype(np.int64), ok)
    nxt = ctrl.next_memory[memory, cells].astype(np.int64)
    own = ctrl.choice[memory, cells].astype(np.int64)
    allowed = np.zeros((len(cells), M * K + 1), bool)
    rows = np.arange(len(cells))
    # label j·K + m′ for every input j, m′ the cell's next memory
    labels = np.arange(M)[None, :] * K + np.maximum(nxt, 0)[:, None]
    allowed[rows[:, None], labels] = ok & (nxt >= 0)[:, None]
    done = own < 0
    allowed[done] = False
    allowed[done, -1] = True
    keep = ~done & (nxt >= 0)  # the controller's own choice passes (the certificate holds)
    allowed[rows[keep], own[keep] * K + nxt[keep]] = True
    return allowed


def _entropy(counts, n):
    """Per row, the entropy of the label frequencies ``counts`` (a multi-label count,
    normalised over the labels), times the rows ``n`` it stands for."""
    p = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return n * -np.where(p > 0, p * np.log2(p), 0.0).sum(axis=1)


def _best_split(coords, allowed, criterion="misclassified", dims=None):
    """(dimension, threshold) of the best split of these rows, or None when no coordinate
    varies: by ``criterion`` "misclassified" the fewest rows without their side's most common
    label (ties: the more balanced split), by "entropy" the least weighted entropy of the
    sides' label frequencies, by "maxfreq" (dtControl's MaxFreq) the least weighted entropy
    of the labels after each row is given its allowed label most frequent in this node."""
    n_rows, n_dims = coords.shape
    if criterion == "maxfreq":  # determinize in this node, then split on single labels
        freq = allowed.sum(axis=0)
        det = np.argmax(np.where(allowed, freq[None, :] + 1, 0), axis=1)
        allowed = np.zeros_like(allowed)
        allowed[np.arange(n_rows), det] = True
        criterion = "entropy"
    total = allowed.sum(axis=0)
    best = None
    for k in (range(n_dims) if dims is None else dims):
        v = coords[:, k]
        u, inv = np.unique(v, return_inverse=True)
        if len(u) < 2:
            continue
        counts = np.zeros((len(u), allowed.shape[1]), np.int64)
        np.add.at(counts, inv, allowed.astype(np.int64))
        sizes = np.bincount(inv, minlength=len(u))
        left = np.cumsum(counts, axis=0)[:-1]  # rows with v ≤ u[t]
        nl = np.cumsum(sizes)[:-1]
        right = total[None, :] - left
        if criterion == "entropy":
            score = _entropy(left, nl) + _entropy(right, n_rows - nl)
        else:
            err = (nl - left.max(axis=1)) + ((n_rows - nl) - right.max(axis=1))
            score = err * (n_rows + 1) + np.abs(2 * nl - n_rows)
        t = int(np.argmin(score))
        cand = (float(score[t]), k, int(u[t]))
        if best is None or cand[0] < best[0]:
            best = cand
    return None if best is None else best[1:]


def compress(ctrl, memory: int = 0, max_nodes: int = 1_000_000, model=None) -> DecisionTree:
    """The decision tree of memory ``memory`` of ``ctrl`` over every cell of the grid (module
    docstring): a domain cell gets one of its allowed inputs (or :data:`DONE`), every other
    cell :data:`LOSING` — one tree for the runtime's domain test and its input, which shares
    its splits between the two (on SCOTS's vehicle 7,426 decisions against 9,779 for two
    trees)."""
    t0 = time.perf_counter()
    cells, allowed = allowed_labels(ctrl, memory, model)
    N, M = ctrl.grid.size, allowed.shape[1] - 1
    every = np.zeros((N, M + 2), bool)  # inputs, LOSING, DONE (the last column)
    every[cells, :M] = allowed[:, :M]
    every[cells, M + 1] = allowed[:, M]
    outside = np.ones(N, bool)
    outside[cells] = False
    every[outside, M] = True
    tree = grow(ctrl.grid, np.arange(N), every, max_nodes)
    label = np.where(tree.label == M, LOSING, tree.label).astype(np.int32)
    return DecisionTree(tree.feature, tree.threshold, tree.left, tree.right, label,
                        time.perf_counter() - t0)


#: a greedy tree at most this many decisions large is searched once more with one level of
#: lookahead at its root (every criterion's best threshold on every coordinate)
LOOKAHEAD_DECISIONS = 64
CRITERIA = ("misclassified", "entropy", "maxfreq")


def grow(grid, cells, allowed, max_nodes: int = 1_000_000, lookahead: int = 1) -> DecisionTree:
    """The smallest of the greedy trees (:func:`grow_by`, every criterion) over ``cells``
    whose every leaf names a label allowed on all its cells: no criterion wins everywhere
    (SCOTS's DC-DC: 3 decisions by misclassification, 14 by entropy, 4 by MaxFreq; its vehicle:
    5,653, 4,874 and 3,959). A small tree is searched again with ``lookahead`` levels of
    lookahead: at its root every criterion's best split on every coordinate, its children
    grown the same way, the smallest kept (DC-DC: 2 decisions with one level)."""
    best = min((grow_by(grid, cells, allowed, c, max_nodes) for c in CRITERIA),
               key=lambda t: (t.n_nodes, t.depth))
    if lookahead <= 0 or not 0 < best.n_decisions <= LOOKAHEAD_DECISIONS:
        return best
    coords = grid.coords(cells).astype(np.int64)
    seen = set()
    for c in CRITERIA:
        for k in range(grid.n):
            split = _best_split(coords, allowed, c, dims=(k,))
            if split is None or split in seen:
                continue
            seen.add(split)
            go = coords[:, split[0]] <= split[1]
            a = grow(grid, cells[go], allowed[go], max_nodes, lookahead - 1)
            b = grow(grid, cells[~go], allowed[~go], max_nodes, lookahead - 1)
            if a.n_nodes + b.n_nodes + 1 < best.n_nodes:
                best = _join(split, a, b)
    return best


def _join(split, a: DecisionTree, b: DecisionTree) -> DecisionTree:
    """The tree whose root splits by ``split`` = (coordinate, threshold) with the preorder
    subtrees ``a`` (left) and ``b`` (right)."""
    na = a.n_nodes

    def shift(t, by):
        inner = t.feature >= 0
        return (np.where(inner, t.left + by, -1), np.where(inner, t.right + by, -1))
    al, ar = shift(a, 1)
    bl, br = shift(b, 1 + na)
    cat = np.concatenate
    return DecisionTree(cat([[split[0]], a.feature, b.feature]).astype(np.int16),
                        cat([[split[1]], a.threshold, b.threshold]).astype(np.int32),
                        cat([[1], al, bl]).astype(np.int32),
                        cat([[1 + na], ar, br]).astype(np.int32),
                        cat([[-1], a.label, b.label]).astype(np.int32))


def grow_by(grid, cells, allowed, criterion="misclassified",
            max_nodes: int = 1_000_000) -> DecisionTree:
    """The greedy tree over ``cells`` (their integer coordinates on ``grid``) whose every leaf
    names a label allowed on all its cells (``allowed`` (N_d, M + 1), the last column
    :data:`DONE`), split by ``criterion`` (:func:`_best_split`)."""
    coords = grid.coords(cells).astype(np.int64) if len(cells) else np.zeros(
        (0, grid.n), np.int64)
    M = allowed.shape[1] - 1
    feature, threshold, left, right, label = [], [], [], [], []

    def new():
        for a in (feature, threshold, left, right, label):
            a.append(-1)
        return len(feature) - 1
    root = new()
    stack = [(root, np.arange(len(cells)))]
    while stack:
        node, rows = stack.pop()
        if len(feature) > max_nodes:
            raise ValueError(f"the tree grew past {max_nodes} nodes")
        common = allowed[rows].all(axis=0) if len(rows) else np.ones(M + 1, bool)
        if common.any():
            # a leaf: the common label most often allowed in the whole domain (stable ties)
            j = int(np.flatnonzero(common)[0])
            label[node] = DONE if j == M else j
            continue
        split = _best_split(coords[rows], allowed[rows], criterion)
        if split is None:  # cells with the same coordinates and no common input: impossible
            raise AssertionError("two rows of one cell")
        k, thr = split
        go = coords[rows, k] <= thr
        a, b = new(), new()
        feature[node], threshold[node], left[node], right[node] = k, thr, a, b
        stack.append((b, rows[~go]))
        stack.append((a, rows[go]))
    order = _preorder(feature, left, right)
    return _renumber(order, feature, threshold, left, right, label, 0.0)


def _preorder(feature, left, right) -> list:
    out, stack = [], [0]
    while stack:
        i = stack.pop()
        out.append(i)
        if feature[i] >= 0:
            stack.append(right[i])
            stack.append(left[i])
    return out


def _renumber(order, feature, threshold, left, right, label, seconds) -> DecisionTree:
    """The tree with its nodes in preorder (children after parents)."""
    pos = np.empty(len(order), np.int64)
    pos[order] = np.arange(len(order))
    f = np.array(feature, np.int64)[order]
    lft = np.array(left, np.int64)[order]
    rgt = np.array(right, np.int64)[order]
    inner = f >= 0
    lft = np.where(inner, pos[np.maximum(lft, 0)], -1)
    rgt = np.where(inner, pos[np.maximum(rgt, 0)], -1)
    return DecisionTree(f.astype(np.int16), np.array(threshold, np.int64)[order].astype(np.int32),
                        lft.astype(np.int32), rgt.astype(np.int32),
                        np.array(label, np.int64)[order].astype(np.int32), seconds)
