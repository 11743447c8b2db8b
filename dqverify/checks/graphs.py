"""Graph kernels shared by the model checkers: strongly connected components (iterative
Tarjan) and shortest paths (BFS), on graphs in CSR form (``off``, ``tgt``) restricted to a
node mask. Compiled with numba; no Python loop per node or edge."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["bfs_path", "tarjan"]


@njit(cache=True)
def tarjan(off, tgt, mask):
    """SCC ids of the subgraph induced by ``mask`` (-1 outside); iterative Tarjan."""
    n = len(off) - 1
    index = np.full(n, -1, dtype=np.int64)
    low = np.zeros(n, dtype=np.int64)
    onstack = np.zeros(n, dtype=np.bool_)
    comp = np.full(n, -1, dtype=np.int64)
    stack = np.empty(n, dtype=np.int64)
    sp = 0
    cstack = np.empty(n, dtype=np.int64)  # call stack: node
    estack = np.empty(n, dtype=np.int64)  # next edge position
    counter = 0
    ncomp = 0
    for s in range(n):
        if not mask[s] or index[s] >= 0:
            continue
        top = 0
        cstack[0] = s
        estack[0] = off[s]
        index[s] = counter
        low[s] = counter
        counter += 1
        stack[sp] = s
        sp += 1
        onstack[s] = True
        while top >= 0:
            v = cstack[top]
            e = estack[top]
            if e < off[v + 1]:
                estack[top] = e + 1
                w = tgt[e]
                if not mask[w]:
                    continue
                if index[w] < 0:
                    index[w] = counter
                    low[w] = counter
                    counter += 1
                    stack[sp] = w
                    sp += 1
                    onstack[w] = True
                    top += 1
                    cstack[top] = w
                    estack[top] = off[w]
                elif onstack[w]:
                    if index[w] < low[v]:
                        low[v] = index[w]
            else:
                if low[v] == index[v]:
                    while True:
                        sp -= 1
                        w = stack[sp]
                        onstack[w] = False
                        comp[w] = ncomp
                        if w == v:
                            break
                    ncomp += 1
                top -= 1
                if top >= 0:
                    u = cstack[top]
                    if low[v] < low[u]:
                        low[u] = low[v]
    return comp, ncomp


@njit(cache=True)
def bfs_path(off, tgt, src, dst, mask):
    """Shortest path src -> dst inside mask (list of local ids; empty if none)."""
    n = len(off) - 1
    parent = np.full(n, -2, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    h, t = 0, 0
    queue[t] = src
    t += 1
    parent[src] = -1
    found = src == dst
    while h < t and not found:
        v = queue[h]
        h += 1
        for e in range(off[v], off[v + 1]):
            w = tgt[e]
            if mask[w] and parent[w] == -2:
                parent[w] = v
                if w == dst:
                    found = True
                    break
                queue[t] = w
                t += 1
    if not found:
        return np.empty(0, dtype=np.int64)
    path = []
    v = dst
    while v != -1:
        path.append(v)
        v = parent[v]
    out = np.empty(len(path), dtype=np.int64)
    for i in range(len(path)):
        out[i] = path[len(path) - 1 - i]
    return out
