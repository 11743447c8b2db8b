"""Independent oracle: the closed loop of a controller on a box abstraction, by brute force.

Written from ``docs/controller-format.md``, ``docs/spec-format.md`` (the formula shapes), the
``TransitionBoxes`` docstring of ``dqverify/abstractions/uniform.py`` (how ``lo``/``hi`` encode
successor boxes) and the public fields of ``dqverify.games.controller.Controller`` only. It
shares no code with ``dqverify.checks`` or ``dqverify.games`` (fixpoints / synthesize): the
successor cells are enumerated with ``itertools.product``, the closed loop is a plain
breadth-first search over (cell, memory) nodes, cycles are found by pruning and by an
iterative Tarjan written here, and the winning sets are recomputed by textbook fixed points
over explicit successor lists.

Conventions (from the docs)
---------------------------
* Pair ``p = i*M + j`` (cell i, input j) is disabled when ``lo[p, 0] < 0``; otherwise its
  successors are the cells whose coordinate k lies in ``[lo[p, k], hi[p, k]]``, taken modulo
  ``npts[k]`` in a periodic dimension; flat id = ``sum_k coord[k] * strides[k]``.
* A run starts at cell i in the first memory k with ``initial[k]`` and ``winning[k, i]``;
  at every step with memory k at cell i it applies ``choice[k, i]`` and moves to memory
  ``next_memory[k, i]``. ``choice < 0`` means no input: allowed only at reached goals of reach
  formulas (the run is over). The runtime refuses (``OutOfDomain``) a cell outside
  ``winning[k]`` of the current memory, so such a node ends the run with a failure.

Every run of the closed loop is a path of the node graph (the memory is a function of the
cells read so far), so "every run satisfies phi" is decided on the finite graph:

* ``G p``: every reachable node is in p and can go on;
* ``F q`` / ``p U q``: in the part reached before q (through p for until), no node may be
  stuck and there may be no cycle;
* ``G F q``: no reachable cycle avoids q (pruning to the nodes with an infinite q-free path);
* ``F G r``: no reachable cycle goes through a non-r node (strongly connected components);
* ``G (a -> F b)``: no reachable a-and-not-b node starts an infinite b-free path.
"""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np

from dqverify.games.formula import label

__all__ = ["successors", "successor_table", "closed_loop", "Graph", "check_runs",
           "winning_cells", "domain_of", "labels_of"]


# ------------------------------------------------------------------ the abstraction
def successors(boxes, p) -> list:
    """Sorted successor cell ids of pair ``p`` (empty when the pair is disabled)."""
    lo = boxes.lo[p]
    hi = boxes.hi[p]
    if int(lo[0]) < 0:
        return []
    g = boxes.grid
    npts = [int(v) for v in g.npts]
    strides = [int(v) for v in g.strides]
    periodic = tuple(g.periodic) if g.periodic is not None else ()
    ranges = []
    for k in range(len(npts)):
        a, b = int(lo[k]), int(hi[k])
        if b < a:
            raise ValueError(f"pair {p}: empty box in dimension {k} ({a}..{b})")
        per = k < len(periodic) and bool(periodic[k])
        if per:
            if not 0 <= a < npts[k]:
                raise ValueError(f"pair {p}: periodic lower corner {a} not in 0..{npts[k]-1}")
            if b - a + 1 > npts[k]:
                raise ValueError(f"pair {p}: box wider than periodic dimension {k}")
            ranges.append([c % npts[k] for c in range(a, b + 1)])
        else:
            if a < 0 or b >= npts[k]:
                raise ValueError(f"pair {p}: box {a}..{b} leaves dimension {k} (0..{npts[k]-1})")
            ranges.append(list(range(a, b + 1)))
    ids = {sum(c * s for c, s in zip(coord, strides)) for coord in itertools.product(*ranges)}
    return sorted(ids)


def successor_table(boxes) -> list:
    """``table[i][j]``: successor ids of (i, j), or None when the pair is disabled."""
    N = int(boxes.grid.size)
    M = int(len(boxes.inputs))
    table = []
    for i in range(N):
        row = []
        for j in range(M):
            s = successors(boxes, i * M + j)
            row.append(s if s else None)
        table.append(row)
    return table


def labels_of(pred, masks, n_cells):
    """The cells labelled by a state predicate (``None``: every cell)."""
    if pred is None:
        return np.ones(n_cells, bool)
    return np.asarray(label(pred, masks, masks, n_cells), bool)


# ------------------------------------------------------------------ the closed loop
OK, TERMINAL, DISABLED, OUTSIDE, BAD_MEMORY = "ok", "terminal", "disabled", "outside", "bad_memory"


class Graph:
    """Reachable (cell, memory) nodes of a closed loop.

    ``nodes[n] = (cell, memory)``, ``succ[n]`` the successor node indices, ``status[n]`` one of
    ``ok`` (an enabled input is applied), ``terminal`` (choice < 0: the run stops),
    ``disabled`` (the chosen input is not enabled at the cell: the run is stuck),
    ``outside`` (``winning[memory, cell]`` is false: the runtime refuses the state) or
    ``bad_memory`` (the next memory is out of range). Only ``ok`` nodes have successors.
    ``starts`` are the start nodes, ``start_of`` the cell each came from.
    """

    def __init__(self):
        self.nodes = []
        self.index = {}
        self.succ = []
        self.status = []
        self.parent = []  # BFS tree, for counterexample paths
        self.starts = []

    def add(self, node, parent):
        n = self.index.get(node)
        if n is None:
            n = len(self.nodes)
            self.index[node] = n
            self.nodes.append(node)
            self.succ.append([])
            self.status.append(None)
            self.parent.append(parent)
            return n, True
        return n, False

    def path_to(self, n) -> list:
        out = []
        while n is not None:
            out.append(self.nodes[n])
            n = self.parent[n]
        return out[::-1]

    def __len__(self):
        return len(self.nodes)


def _initial_memories(controller, cell, all_initial):
    win = np.asarray(controller.winning, bool)
    init = (np.ones(win.shape[0], bool) if controller.initial is None
            else np.asarray(controller.initial, bool))
    ks = [k for k in range(win.shape[0]) if init[k] and win[k, cell]]
    return ks if all_initial else ks[:1]


def domain_of(controller) -> np.ndarray:
    """Cells with some initial memory that is winning there (where a run may start)."""
    win = np.asarray(controller.winning, bool)
    init = (np.ones(win.shape[0], bool) if controller.initial is None
            else np.asarray(controller.initial, bool))
    return win[init].any(axis=0)


def closed_loop(boxes, controller, start_cells, all_initial=False, table=None) -> Graph:
    """The reachable node graph from ``start_cells`` (each with its documented initial
    memory: the first k with ``initial[k]`` and ``winning[k, cell]``; with ``all_initial``
    every such k). Cells without a winning initial memory are skipped."""
    if table is None:
        table = successor_table(boxes)
    win = np.asarray(controller.winning, bool)
    choice = np.asarray(controller.choice)
    nxt = np.asarray(controller.next_memory)
    K, N = win.shape
    g = Graph()
    queue = deque()
    for c in start_cells:
        for k in _initial_memories(controller, int(c), all_initial):
            n, new = g.add((int(c), k), None)
            g.starts.append(n)
            if new:
                queue.append(n)
    while queue:
        n = queue.popleft()
        cell, mem = g.nodes[n]
        if not win[mem, cell]:
            g.status[n] = OUTSIDE
            continue
        j = int(choice[mem, cell])
        if j < 0:
            g.status[n] = TERMINAL
            continue
        if j >= len(table[cell]) or table[cell][j] is None:
            g.status[n] = DISABLED
            continue
        m2 = int(nxt[mem, cell])
        if not 0 <= m2 < K:
            g.status[n] = BAD_MEMORY
            continue
        g.status[n] = OK
        for c2 in table[cell][j]:
            n2, new = g.add((c2, m2), n)
            g.succ[n].append(n2)
            if new:
                queue.append(n2)
    return g


# ------------------------------------------------------------------ graph algorithms
def _reach(g, starts, expand):
    """Nodes reachable from ``starts``, expanding only nodes with ``expand(n)``."""
    seen = set(starts)
    queue = deque(starts)
    while queue:
        n = queue.popleft()
        if not expand(n):
            continue
        for m in g.succ[n]:
            if m not in seen:
                seen.add(m)
                queue.append(m)
    return seen


def _infinite_core(g, nodes):
    """The nodes of ``nodes`` with an infinite path inside ``nodes`` (greatest fixed point:
    repeatedly drop nodes without a successor left). Non-empty iff ``nodes`` has a cycle."""
    nodes = set(nodes)
    count = {n: sum(1 for m in g.succ[n] if m in nodes) for n in nodes}
    pred = {n: [] for n in nodes}
    for n in nodes:
        for m in g.succ[n]:
            if m in nodes:
                pred[m].append(n)
    queue = deque(n for n in nodes if count[n] == 0)
    alive = set(nodes)
    while queue:
        n = queue.popleft()
        if n not in alive:
            continue
        alive.discard(n)
        for p in pred[n]:
            if p in alive:
                count[p] -= 1
                if count[p] == 0:
                    queue.append(p)
    return alive


def _sccs(g, nodes):
    """Strongly connected components of the subgraph on ``nodes`` (iterative Tarjan)."""
    nodes = set(nodes)
    index, low, on = {}, {}, set()
    stack, out = [], []
    counter = 0
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter([m for m in g.succ[root] if m in nodes]))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter([m for m in g.succ[w] if m in nodes])))
                    advanced = True
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(comp)
    return out


def _on_cycle(g, comp, nodes):
    if len(comp) > 1:
        return True
    v = comp[0]
    return v in g.succ[v] and v in nodes


# ------------------------------------------------------------------ run semantics
class Violation(AssertionError):
    pass


def _fail(g, why, n, core=None):
    msg = f"{why}: node (cell, memory) = {g.nodes[n]}, status {g.status[n]}, path {g.path_to(n)}"
    if core:
        msg += f", then the cycle {_cycle_in(g, n, core)}"
    raise Violation(msg)


def _cycle_in(g, n, core):
    """A cycle inside ``core`` reached from ``n`` (every core node has a successor in it)."""
    order, seen = [], {}
    while n not in seen:
        seen[n] = len(order)
        order.append(n)
        n = min(m for m in g.succ[n] if m in core)
    return [g.nodes[m] for m in order[seen[n]:]]


def check_runs(g, task, masks, n_cells):
    """Raise :class:`Violation` unless every run of the closed loop ``g`` (from its starts)
    satisfies the formula of ``task``. Returns a short summary dict when it holds."""
    lab = lambda pred: labels_of(pred, masks, n_cells)  # noqa: E731
    cell = [c for c, _ in g.nodes]
    starts = list(g.starts)
    kind = task.kind
    ok = lambda n: g.status[n] == OK  # noqa: E731
    summary = {"nodes": len(g), "starts": len(starts)}

    if kind in ("reach", "until"):
        goal = lab(task.goal)
        stay = lab(task.stay) if kind == "until" else np.ones(n_cells, bool)
        before = _reach(g, starts, lambda n: not goal[cell[n]] and stay[cell[n]])
        pending = [n for n in before if not goal[cell[n]]]
        for n in sorted(pending):
            if not stay[cell[n]]:
                _fail(g, f"left {task.stay} before reaching {task.goal}", n)
            if not ok(n):
                _fail(g, f"run stops before reaching {task.goal}", n)
        for n in sorted(before):
            if goal[cell[n]] and g.status[n] == OUTSIDE:
                _fail(g, "goal cell reached outside the winning domain (runtime refuses it)", n)
        core = _infinite_core(g, pending)
        if core:
            _fail(g, f"a run cycles forever without reaching {task.goal}", min(core), core)
        summary["before_goal"] = len(pending)
        return summary

    # the other kinds: every run is infinite, so every reachable node must go on
    everything = _reach(g, starts, ok)
    stay = lab(task.stay)
    for n in sorted(everything):
        if not ok(n):
            _fail(g, "a run stops (no input, disabled input, or outside the domain)", n)
        if not stay[cell[n]]:
            _fail(g, f"a run leaves {task.stay}", n)

    if kind == "safety":
        return summary
    if kind == "reach_safe":
        goal = lab(task.goal)
        # the runs that have not visited the goal yet: from the starts through non-goal nodes
        before = _reach(g, starts, lambda n: not goal[cell[n]])
        core = _infinite_core(g, [n for n in before if not goal[cell[n]]])
        if core:
            _fail(g, f"a run never visits {task.goal}", min(core), core)
        return summary
    if kind == "recurrence":
        for q in task.targets:
            qq = lab(q)
            core = _infinite_core(g, [n for n in everything if not qq[cell[n]]])
            if core:
                _fail(g, f"a run visits {q} only finitely often", min(core), core)
        for a, b in task.responses:
            aa, bb = lab(a), lab(b)
            core = _infinite_core(g, [n for n in everything if not bb[cell[n]]])
            bad = [n for n in core if aa[cell[n]]]
            if bad:
                _fail(g, f"a request {a} is never answered by {b}", min(bad), core)
        return summary
    if kind == "persistence":
        r = lab(task.persist)
        for comp in _sccs(g, everything):
            if _on_cycle(g, comp, everything):
                bad = [n for n in comp if not r[cell[n]]]
                if bad:
                    _fail(g, f"a run leaves {task.persist} infinitely often", min(bad),
                          set(comp))
        return summary
    raise NotImplementedError(f"kind {kind!r} is not covered by this oracle")


# ------------------------------------------------------------------ winning sets (own fixed points)
def winning_cells(boxes, task, masks, table=None) -> np.ndarray:
    """The cells from which the formula of ``task`` can be enforced, by textbook fixed points
    on the explicit game (product with a monitor of pending requests for responses).

    Product state (cell, P): P = the requests pending *after* reading the cell,
    P' = (P | A(c')) - B(c'); G (a -> F b) holds on a run iff "b-request not pending" holds
    infinitely often. A run from cell c starts in (c, A(c) - B(c)).
    """
    N = int(boxes.grid.size)
    if table is None:
        table = successor_table(boxes)
    lab = lambda pred: labels_of(pred, masks, N)  # noqa: E731
    resp = list(task.responses)
    R = len(resp)
    A = [lab(a) for a, _ in resp]
    B = [lab(b) for _, b in resp]

    def upd(P, c):
        for r in range(R):
            if A[r][c]:
                P |= 1 << r
            if B[r][c]:
                P &= ~(1 << r)
        return P

    S = N << R  # state s = c * 2^R + P
    cellof = np.arange(S) >> R
    pend = np.arange(S) & ((1 << R) - 1)
    act_state, act_start, flat = [], [], []
    for s in range(S):
        c, P = int(cellof[s]), int(pend[s])
        for succ in table[c]:
            if succ is None:
                continue
            act_state.append(s)
            act_start.append(len(flat))
            flat.extend((c2 << R) | upd(P, c2) for c2 in succ)
    act_state = np.array(act_state, np.int64)
    act_start = np.array(act_start, np.int64)
    flat = np.array(flat, np.int64)

    def cpre(W):
        """States with an enabled input all of whose successors lie in W."""
        out = np.zeros(S, bool)
        if len(act_state):
            good = np.logical_and.reduceat(W[flat], act_start)
            out[act_state[good]] = True
        return out

    def lfp(f):
        W = np.zeros(S, bool)
        while True:
            W2 = f(W)
            if np.array_equal(W2, W):
                return W
            W = W2

    def gfp(f):
        W = np.ones(S, bool)
        while True:
            W2 = f(W)
            if np.array_equal(W2, W):
                return W
            W = W2

    stay = lab(task.stay)[cellof]
    kind = task.kind
    if kind == "safety":
        W = gfp(lambda W: stay & cpre(W))
    elif kind in ("reach", "until"):
        goal = lab(task.goal)[cellof]
        keep = stay if kind == "until" else np.ones(S, bool)
        W = lfp(lambda W: goal | (keep & cpre(W)))
    elif kind == "reach_safe":
        goal = lab(task.goal)[cellof]
        safe = gfp(lambda W: stay & cpre(W))
        W = lfp(lambda W: (goal & safe) | (stay & cpre(W)))
    elif kind == "recurrence":
        buchi = [lab(q)[cellof] for q in task.targets]
        buchi += [((pend >> r) & 1) == 0 for r in range(R)]
        if not buchi:
            buchi = [np.ones(S, bool)]
        Z = np.ones(S, bool)
        while True:
            cz = cpre(Z)
            Z2 = stay.copy()
            for Bk in buchi:
                hit = Bk & cz
                Z2 &= lfp(lambda Y, hit=hit: stay & (hit | cpre(Y)))
            if np.array_equal(Z2, Z):
                break
            Z = Z2
        W = Z
    elif kind == "persistence":
        r = lab(task.persist)[cellof]
        X = np.zeros(S, bool)
        while True:
            cx = cpre(X)
            Y = gfp(lambda Y, cx=cx: stay & ((r & cpre(Y)) | cx))
            if np.array_equal(Y, X):
                break
            X = Y
        W = X
    else:
        raise NotImplementedError(f"kind {kind!r} is not covered by this oracle")
    return np.array([W[(c << R) | upd(0, c)] for c in range(N)], bool)
