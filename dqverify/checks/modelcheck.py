"""Model checking of the closed loop (controller ∘ abstraction).

This is a second, independent verdict on every synthesized controller: it
does not reuse the synthesizer's fixed points, values or winning sets. The
closed loop from the initial abstract states is built as a graph whose
nodes are (cell, controller memory, monitor bit) and whose edges are all
abstract successors of the controller's input; then the formula is checked
with graph algorithms (strongly connected components, not fixed points):

* ``G p``: every reachable node satisfies p and none is a dead end;
* ``F q`` / ``p U q`` / ``G p & F q``: with a monitor bit "q visited", the
  part of the graph where q has not been visited has no cycle and no dead
  end (and satisfies p, for U);
* ``G F q_i``: no reachable strongly connected component with a cycle
  avoids some q_i;
* ``F G r``: every reachable strongly connected component with a cycle lies
  in r;
* ``G (a -> F b)``: with a monitor bit "a request is pending" (set where a
  may hold, cleared where b surely holds), no reachable cycle keeps it set.

A violation comes with a counterexample: a lasso (prefix and cycle of
abstract states with inputs) or a finite path to a dead end or a bad state.

Graph backends: the closed loop is first built as compact CSR arrays. Small
ones (at most ``NX_EDGE_LIMIT`` edges) are checked as a
``networkx.DiGraph`` with networkx's algorithms — the interface users
export and inspect (:func:`to_networkx`). Larger ones (a networkx edge costs
hundreds of bytes: the uniform vehicle patrol has 7·10⁵) are checked by the
same logic over a numba implementation of Tarjan's algorithm; the test
suite checks that both backends give the same verdicts.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from ..abstractions.succ import model_arrays, pair_count, pair_succ
from ..errors import DQVerifyError
from ..games.formula import Not
from .graphs import bfs_path, tarjan
from .results import ModelCheck

__all__ = ["ClosedLoop", "closed_loop", "model_check", "to_networkx", "NX_EDGE_LIMIT"]

NX_EDGE_LIMIT = 20_000


# ------------------------------------------------------------------ building
@njit(cache=True)
def _succ(lo, hi, strides, npts, succ_off, succ, explicit, p, buf):
    """Successor cells of pair p into buf (box or CSR representation); their count."""
    tot = pair_count(lo, hi, succ_off, explicit, p)
    for t in range(tot):
        buf[t] = pair_succ(lo, hi, strides, npts, succ_off, succ, explicit, p, t)
    return tot


@njit(cache=True)
def _monitor(f, c, goal, A, B):
    """Monitor bits after reading cell c: bit 0 "goal visited", bit 1+r "request r pending"."""
    f2 = (f & 1) | (1 if goal[c] else 0)
    for r in range(A.shape[0]):
        pend = ((f >> (1 + r)) & 1) | (1 if A[r, c] else 0)
        if B[r, c]:
            pend = 0
        f2 |= pend << (1 + r)
    return f2


@njit(cache=True)
def _build(model, M, N, K, choice, nxt, goal, A, B, init, max_nodes):
    lo, hi, strides, npts, succ_off, succ, explicit = model
    space = (2 ** (1 + A.shape[0])) * K * N
    local = np.full(space, -1, dtype=np.int32)  # node ids < max_nodes < 2^31
    cap = min(space, max_nodes, max(1 << 16, len(init)))  # grown by doubling (reachable part)
    nodes = np.empty(cap, dtype=np.int64)
    deg = np.zeros(cap + 1, dtype=np.int64)
    dead = np.zeros(cap, dtype=np.bool_)
    nn = 0
    for a in range(len(init)):
        v = init[a]
        if local[v] < 0:
            local[v] = nn
            nodes[nn] = v
            nn += 1
    maxbox = 1
    if explicit:
        for p in range(len(succ_off) - 1):
            if succ_off[p + 1] - succ_off[p] > maxbox:
                maxbox = succ_off[p + 1] - succ_off[p]
    else:
        for k in range(lo.shape[1]):
            maxbox *= npts[k]
    buf = np.empty(maxbox, dtype=np.int64)
    head = 0
    overflow = False
    # pass 1: discover nodes breadth first, count edges
    while head < nn:
        v = nodes[head]
        cell = v % N
        m = (v // N) % K
        f = v // (N * K)
        j = choice[m, cell]
        if j >= 0:
            tot = _succ(lo, hi, strides, npts, succ_off, succ, explicit, cell * M + j, buf)
        if j < 0 or tot == 0:
            dead[head] = True
            head += 1
            continue
        m2 = nxt[m, cell]
        deg[head + 1] = tot
        for t in range(tot):
            c = buf[t]
            w = (_monitor(f, c, goal, A, B) * K + m2) * N + c
            if local[w] < 0:
                if nn >= min(space, max_nodes):
                    overflow = True
                    break
                if nn >= len(nodes):
                    cap = min(2 * len(nodes), min(space, max_nodes))
                    grown = np.empty(cap, dtype=np.int64)
                    grown[:nn] = nodes[:nn]
                    nodes = grown
                    gd = np.zeros(cap + 1, dtype=np.int64)
                    gd[:nn + 1] = deg[:nn + 1]
                    deg = gd
                    gdd = np.zeros(cap, dtype=np.bool_)
                    gdd[:nn] = dead[:nn]
                    dead = gdd
                local[w] = nn
                nodes[nn] = w
                nn += 1
        if overflow:
            break
        head += 1
    for a in range(nn):
        deg[a + 1] += deg[a]
    targets = np.empty(deg[nn], dtype=np.int32)
    # pass 2: fill the adjacency
    for a in range(nn):
        if dead[a]:
            continue
        v = nodes[a]
        cell = v % N
        m = (v // N) % K
        f = v // (N * K)
        j = choice[m, cell]
        m2 = nxt[m, cell]
        tot = _succ(lo, hi, strides, npts, succ_off, succ, explicit, cell * M + j, buf)
        for t in range(tot):
            c = buf[t]
            targets[deg[a] + t] = local[(_monitor(f, c, goal, A, B) * K + m2) * N + c]
    return nodes[:nn], deg[:nn + 1], targets, dead[:nn], overflow


class ClosedLoop:
    """The reachable closed loop in CSR form.

    ``nodes[a]`` is the global id ``(monitor * K + memory) * N + cell`` of
    local node a (monitor bit 0: goal visited; bit 1 + r: request r pending); ``off``/``tgt`` the adjacency (local ids); ``dead[a]``: no input
    or the input is not enabled; ``init``: local ids of the initial nodes.
    """

    def __init__(self, nodes, off, tgt, dead, init, N, K, choice):
        self.nodes, self.off, self.tgt, self.dead, self.init = nodes, off, tgt, dead, init
        self.N, self.K = N, K
        self.cells = nodes % N
        self.memory = (nodes // N) % K
        self.monitor = nodes // (N * K)
        self.flag = self.monitor & 1
        self.input = choice[self.memory, self.cells]

    @property
    def n_nodes(self):
        return len(self.nodes)

    @property
    def n_edges(self):
        return len(self.tgt)


def closed_loop(controller, boxes, initial_cells, goal=None, responses=None,
                max_nodes=20_000_000) -> ClosedLoop:
    """Build the reachable closed loop from ``initial_cells`` (with their initial memory).

    ``goal`` (N bools): the cells of the monitor bit "goal visited" (reach
    kinds); ``responses``: list of (may-a, must-b) cell masks of G (a -> F b).
    """
    c = controller
    K, N = c.winning.shape
    goal_arr = np.ascontiguousarray(goal if goal is not None else np.zeros(N, bool), np.bool_)
    R = len(responses or ())
    A = np.zeros((R, N), np.bool_)
    B = np.zeros((R, N), np.bool_)
    for r, (a, b) in enumerate(responses or ()):
        A[r], B[r] = a, b
    init = []
    for cell in initial_cells:
        m = c.initial_memory(int(cell))
        if m < 0:
            raise DQVerifyError(f"cell {cell} is not in the winning domain: nothing to check")
        f = _monitor(0, int(cell), goal_arr, A, B)
        init.append((f * K + m) * N + int(cell))
    nodes, off, tgt, dead, overflow = _build(
        model_arrays(boxes), boxes.n_inputs, N, K,
        np.ascontiguousarray(c.choice, np.int32), np.ascontiguousarray(c.next_memory, np.int64),
        goal_arr, A, B, np.array(init, dtype=np.int64), max_nodes)
    if overflow:
        raise DQVerifyError(f"the closed loop has more than {max_nodes} reachable nodes")
    # the initial nodes were inserted first, without repetition
    pos = {int(v): a for a, v in enumerate(nodes[:len(set(init))].tolist())}
    init_local = np.array(sorted(pos[v] for v in set(init)), dtype=np.int64)
    return ClosedLoop(nodes, off, tgt, dead, init_local, N, K, c.choice)


def to_networkx(cl: ClosedLoop, centres=None) -> "networkx.DiGraph":
    """The closed loop as a networkx DiGraph (node = global id; attributes cell,
    memory, visited, input index and, with ``centres`` (N×n), the state's point)."""
    import networkx as nx  # imported where used: a large model check never needs it
    G = nx.DiGraph()
    for a, v in enumerate(cl.nodes.tolist()):
        attrs = {"cell": int(cl.cells[a]), "memory": int(cl.memory[a]),
                 "visited": int(cl.flag[a]), "input": int(cl.input[a]),
                 "dead": bool(cl.dead[a])}
        if centres is not None:
            x = centres[cl.cells[a]]
            for k, val in enumerate(x.tolist()):
                attrs[f"x{k}"] = val
        G.add_node(v, **attrs)
    src = np.repeat(cl.nodes, np.diff(cl.off))
    G.add_edges_from(zip(src.tolist(), cl.nodes[cl.tgt].tolist()))
    return G


# ------------------------------------------------------------------ backends
def _cyclic(off, tgt, comp, ncomp, mask):
    """Per component: does it contain a cycle (size > 1 or a self-loop)?"""
    sizes = np.bincount(comp[comp >= 0], minlength=ncomp)
    cyc = sizes > 1
    cyc[comp[_self_loops(off, tgt, mask)]] = True
    return cyc


@njit(cache=True)
def _self_loops(off, tgt, mask):
    """Nodes of ``mask`` with an edge to themselves (no per-edge temporary arrays)."""
    n = len(off) - 1
    out = np.empty(n, dtype=np.int64)
    k = 0
    for v in range(n):
        if mask[v]:
            for e in range(off[v], off[v + 1]):
                if tgt[e] == v:
                    out[k] = v
                    k += 1
                    break
    return out[:k]


class _CSRBackend:
    name = "csr (numba Tarjan)"

    def __init__(self, cl):
        self.cl = cl

    def components(self, mask):
        """(comp id per node, -1 outside mask; cyclic flag per component)."""
        cl = self.cl
        comp, ncomp = tarjan(cl.off, cl.tgt, mask)
        return comp, _cyclic(cl.off, cl.tgt, comp, ncomp, mask)

    def path(self, src, dst, mask):
        return bfs_path(self.cl.off, self.cl.tgt, src, dst, mask).tolist()

    def successors(self, v):
        return self.cl.tgt[self.cl.off[v]:self.cl.off[v + 1]].tolist()


class _NXBackend:
    name = "networkx"

    def __init__(self, cl):
        import networkx as nx
        self.cl = cl
        G = nx.DiGraph()
        G.add_nodes_from(range(cl.n_nodes))
        src = np.repeat(np.arange(cl.n_nodes), np.diff(cl.off))
        G.add_edges_from(zip(src.tolist(), cl.tgt.tolist()))
        self.G = G

    def components(self, mask):
        sub = self.G.subgraph(np.flatnonzero(mask).tolist())
        comp = np.full(self.cl.n_nodes, -1, dtype=np.int64)
        cyc = []
        import networkx as nx
        for cid, members in enumerate(nx.strongly_connected_components(sub)):
            members = list(members)
            comp[members] = cid
            v = members[0]
            cyc.append(len(members) > 1 or sub.has_edge(v, v))
        return comp, np.array(cyc, dtype=bool)

    def path(self, src, dst, mask):
        import networkx as nx
        sub = self.G.subgraph(np.flatnonzero(mask).tolist())
        try:
            return nx.shortest_path(sub, src, dst)
        except (nx.NetworkXNoPath, nx.NodeNotFound):
            return []

    def successors(self, v):
        return list(self.G.successors(v))


# ------------------------------------------------------------------ checking
def _describe(cl, controller, path):
    g = controller.grid
    out = []
    for a in path:
        cell = int(cl.cells[a])
        j = int(cl.input[a])
        out.append({"cell": cell, "memory": int(cl.memory[a]),
                    "centre": None if g is None else g.centres([cell])[0].tolist(),
                    "input": None if j < 0 or cl.dead[a] else controller.inputs[j].tolist()})
    return out


def model_check(controller, boxes, task, labels, initial_cells, *, backend="auto",
                max_nodes=20_000_000) -> ModelCheck:
    """Check that every run of the closed loop from ``initial_cells`` satisfies ``task``.

    ``labels(pred) -> N bools`` gives the cells of a state predicate (the
    same sound labelling as synthesis). ``backend``: "auto", "networkx" or
    "csr". Returns a :class:`~dqverify.checks.results.ModelCheck` (``holds``, ``states``,
    ``edges``, ``seconds``, ``backend`` and, on violation, ``counterexample``).
    """
    t0 = time.perf_counter()
    kind = task.kind
    reach_kind = kind in ("reach", "until", "reach_safe")
    goal = labels(task.goal) if task.goal is not None else None
    stay = labels(task.stay) if task.stay is not None else None
    responses = [(~labels(Not(a)), labels(b)) for a, b in task.responses]
    cl = closed_loop(controller, boxes, initial_cells, goal=goal if reach_kind else None,
                     responses=responses, max_nodes=max_nodes)
    if backend == "auto":
        backend = "networkx" if cl.n_edges <= NX_EDGE_LIMIT else "csr"
    be = _NXBackend(cl) if backend == "networkx" else _CSRBackend(cl)
    allnodes = np.ones(cl.n_nodes, bool)

    def path_to(v):
        for s in cl.init.tolist():
            p = be.path(s, v, allnodes)
            if p:
                return p
        return [v]

    def lasso(v, members):
        prefix = path_to(v)
        if v in be.successors(v):
            return prefix, [v, v]
        w = next(s for s in be.successors(v) if members[s])
        return prefix, [v] + be.path(w, v, members)

    def result(why=None, prefix=None, cycle=None):
        cx = None
        if why is not None:
            cx = {"reason": why, "prefix": _describe(cl, controller, prefix or [])}
            if cycle is not None:
                cx["cycle"] = _describe(cl, controller, cycle)
        return ModelCheck(holds=why is None, states=cl.n_nodes, edges=cl.n_edges,
                          backend=be.name, counterexample=cx,
                          seconds=round(time.perf_counter() - t0, 6))

    cells = cl.cells
    before = cl.flag == 0
    if stay is not None:
        bad = ~stay[cells]
        if kind == "until":
            bad &= before & ~goal[cells]
        if bad.any():
            return result("a reachable state violates the predicate to keep",
                          path_to(int(np.argmax(bad))))
    dead = cl.dead.copy()
    if kind in ("reach", "until"):
        dead &= before  # a run may stop once its goal has been visited
    if dead.any():
        return result("a reachable state has no enabled input (the run blocks or leaves the grid)",
                      path_to(int(np.argmax(dead))))

    def on_cycle(mask, extra=None):
        """A node on a cycle inside mask (and in extra), with its component."""
        comp, cyc = be.components(mask)
        if not len(cyc):
            return None
        hit = (comp >= 0) & cyc[np.maximum(comp, 0)]
        if extra is not None:
            hit &= extra
        if not hit.any():
            return None
        v = int(np.argmax(hit))
        return v, comp == comp[v]

    if reach_kind:
        found = on_cycle(before & ~goal[cells])
        if found:
            return result("a run can cycle forever without reaching the goal", *lasso(*found))
    if kind == "recurrence":
        for t in task.targets:
            found = on_cycle(~labels(t)[cells])
            if found:
                return result(f"a run can cycle forever without visiting {t}", *lasso(*found))
        for r, (a, b) in enumerate(task.responses):
            found = on_cycle(((cl.monitor >> (1 + r)) & 1) == 1)
            if found:
                return result(f"a request {a} can stay unanswered by {b} forever",
                              *lasso(*found))
    if kind == "persistence":
        found = on_cycle(allnodes, ~labels(task.persist)[cells])
        if found:
            return result(f"a run can leave {task.persist} infinitely often", *lasso(*found))
    return result()
