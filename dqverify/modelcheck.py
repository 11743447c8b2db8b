"""Model checking of the closed loop (controller ∘ abstraction) on networkx.

This is a second, independent verdict on every synthesized controller: it
does not reuse the synthesizer's fixed points, values or winning sets. The
closed loop from the initial abstract states is built as a
``networkx.DiGraph`` whose nodes are (cell, controller memory[, monitor])
and whose edges are all abstract successors of the controller's input;
then the formula is checked on the graph with graph algorithms:

* ``G p``: every reachable node satisfies p and none is a dead end;
* ``F q`` / ``p U q`` / ``G p & F q``: with a monitor bit "q visited", the
  part of the graph where q has not been visited is acyclic and has no dead
  end (and satisfies p before q, for U);
* ``G F q_i``: no reachable strongly connected component (with a cycle)
  avoids some q_i;
* ``F G r``: every reachable strongly connected component with a cycle lies
  in r.

A violation comes with a counterexample: a lasso (prefix and cycle of
abstract states with inputs) or a finite path to a dead end / bad state.
Only the reachable part is built, so the graph stays far smaller than the
abstraction (a networkx edge costs hundreds of bytes).
"""

from __future__ import annotations

import time

import networkx as nx
import numpy as np
from numba import njit

from .errors import DQVerifyError

__all__ = ["closed_loop_graph", "model_check", "ClosedLoop"]


@njit(cache=True)
def _expand(lo, hi, strides, npts, pairs):
    """Successor cells of each pair: (offsets, cells)."""
    P = len(pairs)
    n = lo.shape[1]
    off = np.zeros(P + 1, dtype=np.int64)
    for a in range(P):
        p = pairs[a]
        tot = 1
        for k in range(n):
            tot *= hi[p, k] - lo[p, k] + 1
        off[a + 1] = off[a] + tot
    out = np.empty(off[P], dtype=np.int64)
    for a in range(P):
        p = pairs[a]
        tot = off[a + 1] - off[a]
        for t in range(tot):
            rem = t
            c = 0
            for k in range(n):
                w = hi[p, k] - lo[p, k] + 1
                c += ((lo[p, k] + rem % w) % npts[k]) * strides[k]
                rem //= w
            out[off[a] + t] = c
    return off, out


class ClosedLoop:
    """The reachable closed loop: ``graph`` plus node decoding helpers.

    A node id is ``(flag * K + memory) * N + cell``; ``flag`` is the monitor
    bit of reach kinds ("goal visited"), 0 otherwise.
    """

    def __init__(self, graph, N, K, dead, inputs_of):
        self.graph = graph
        self.N, self.K = N, K
        self.dead = dead  # set of dead-end nodes
        self.inputs_of = inputs_of  # node -> input index (-1 none)

    def cell(self, v):
        return v % self.N

    def memory(self, v):
        return (v // self.N) % self.K

    def flag(self, v):
        return v // (self.N * self.K)


def closed_loop_graph(controller, boxes, initial_cells, goal=None, max_nodes=2_000_000):
    """Build the reachable closed loop from ``initial_cells`` (with their initial memory).

    ``goal`` (N bools): cells of the monitor "goal visited" (reach kinds).
    """
    c = controller
    K, N = c.winning.shape
    M = boxes.n_inputs
    g = boxes.grid
    track = goal is not None
    seen = np.zeros(2 * K * N if track else K * N, dtype=bool)
    init = []
    for cell in initial_cells:
        m = c.initial_memory(int(cell))
        if m < 0:
            raise DQVerifyError(f"cell {cell} is not in the winning domain: nothing to check")
        f = int(goal[cell]) if track else 0
        init.append((f * K + m) * N + int(cell))
    frontier = np.unique(np.array(init, dtype=np.int64))
    seen[frontier] = True
    G = nx.DiGraph()
    G.add_nodes_from(frontier.tolist())
    dead, inputs_of = set(), {}
    while len(frontier):
        cells = frontier % N
        mems = (frontier // N) % K
        flags = frontier // (N * K)
        j = c.choice[mems, cells]
        m2 = c.next_memory[mems, cells].astype(np.int64)
        pairs = cells * M + np.maximum(j, 0)
        ok = (j >= 0) & (boxes.lo[pairs, 0] >= 0)
        for v, jj in zip(frontier.tolist(), j.tolist()):
            inputs_of[v] = jj
        dead.update(frontier[~ok].tolist())
        src, pairs, m2, flags = frontier[ok], pairs[ok], m2[ok], flags[ok]
        off, dst = _expand(boxes.lo, boxes.hi, g.strides, g.npts, pairs)
        rep = np.repeat(np.arange(len(src)), np.diff(off))
        f2 = flags[rep] | goal[dst].astype(np.int64) if track else np.zeros(len(dst), np.int64)
        dnode = (f2 * K + m2[rep]) * N + dst
        G.add_edges_from(zip(src[rep].tolist(), dnode.tolist()))
        new = np.unique(dnode[~seen[dnode]])
        seen[new] = True
        frontier = new
        if G.number_of_nodes() > max_nodes:
            raise DQVerifyError(f"the closed loop has more than {max_nodes} reachable nodes")
    return ClosedLoop(G, N, K, dead, inputs_of), [int(v) for v in np.unique(init)]


def _lasso(cl, init, v, comp_nodes):
    G = cl.graph
    prefix = _path_from(cl, init, v)
    if G.has_edge(v, v):
        cycle = [v, v]
    else:
        sub = G.subgraph(comp_nodes)
        w = next(s for s in sub.successors(v))
        cycle = [v] + nx.shortest_path(sub, w, v)
    return prefix, cycle


def _path_from(cl, init, v):
    G = cl.graph
    for s in init:
        try:
            return nx.shortest_path(G, s, v)
        except nx.NetworkXNoPath:
            continue
    return [v]


def _describe(cl, controller, path):
    g = controller.grid
    out = []
    for v in path:
        cell = cl.cell(v)
        j = cl.inputs_of.get(v, -1)
        out.append({"cell": int(cell), "memory": int(cl.memory(v)),
                    "centre": g.centres([cell])[0].tolist(),
                    "input": None if j < 0 else controller.inputs[j].tolist()})
    return out


def _cyclic_components(G, nodes):
    """Strongly connected components of G[nodes] that contain a cycle."""
    sub = G.subgraph(nodes)
    for comp in nx.strongly_connected_components(sub):
        if len(comp) > 1:
            yield comp
        else:
            (v,) = comp
            if sub.has_edge(v, v):
                yield comp


def model_check(controller, boxes, task, labels, initial_cells, max_nodes=2_000_000) -> dict:
    """Check that every run of the closed loop from ``initial_cells`` satisfies ``task``.

    ``labels(pred) -> N bools`` gives the cells of a state predicate (the
    same sound labelling as synthesis). Returns a dict with ``holds``,
    ``states``, ``edges``, ``seconds`` and, on violation, ``counterexample``.
    """
    t0 = time.perf_counter()
    kind = task.kind
    goal = labels(task.goal) if task.goal is not None else None
    stay = labels(task.stay) if task.stay is not None else None
    cl, init = closed_loop_graph(controller, boxes, initial_cells,
                                 goal=goal if kind in ("reach", "until", "reach_safe") else None,
                                 max_nodes=max_nodes)
    G = cl.graph
    nodes = np.fromiter(G.nodes, dtype=np.int64, count=G.number_of_nodes())
    cells = nodes % cl.N
    verdict = {"holds": True, "states": G.number_of_nodes(), "edges": G.number_of_edges()}

    def fail(why, path=None, cycle=None):
        verdict["holds"] = False
        cx = {"reason": why}
        if path is not None:
            cx["prefix"] = _describe(cl, controller, path)
        if cycle is not None:
            cx["cycle"] = _describe(cl, controller, cycle)
        verdict["counterexample"] = cx
        return verdict

    def done():
        verdict["seconds"] = round(time.perf_counter() - t0, 6)
        return verdict

    reach_kind = kind in ("reach", "until", "reach_safe")
    before_goal = (nodes // (cl.N * cl.K)) == 0 if reach_kind else np.ones(len(nodes), bool)
    # the predicate to keep
    if stay is not None:
        must = before_goal if kind == "until" else np.ones(len(nodes), bool)
        bad = must & ~stay[cells]
        if kind == "until":
            bad &= ~goal[cells]
        if bad.any():
            v = int(nodes[np.argmax(bad)])
            fail("a reachable state violates the predicate to keep", _path_from(cl, init, v))
            return done()
    # dead ends: allowed only once a reach kind has visited its goal
    for v in cl.dead:
        if kind in ("reach", "until") and cl.flag(v) == 1:
            continue
        fail("a reachable state has no enabled input (the run blocks or leaves the grid)",
             _path_from(cl, init, v))
        return done()
    if reach_kind:
        open_nodes = nodes[before_goal & ~goal[cells]]
        for comp in _cyclic_components(G, open_nodes.tolist()):
            v = next(iter(comp))
            prefix, cycle = _lasso(cl, init, v, comp)
            fail("a run can cycle forever without reaching the goal", prefix, cycle)
            return done()
    if kind == "recurrence":
        for t in task.targets:
            tm = labels(t)
            for comp in _cyclic_components(G, nodes[~tm[cells]].tolist()):
                v = next(iter(comp))
                prefix, cycle = _lasso(cl, init, v, comp)
                fail(f"a run can cycle forever without visiting {t}", prefix, cycle)
                return done()
    if kind == "persistence":
        pm = labels(task.persist)
        for comp in _cyclic_components(G, nodes.tolist()):
            outside = [v for v in comp if not pm[cl.cell(v)]]
            if outside:
                prefix, cycle = _lasso(cl, init, outside[0], comp)
                fail(f"a run can leave {task.persist} infinitely often", prefix, cycle)
                return done()
    return done()
