"""Guide paths in the position plane: RRT* (Karaman & Frazzoli 2011), A*, or waypoints.

The dynamic abstraction places its regions along a guide path (the paper
plans it with RRT*, Fig. 2). :func:`rrt_star` is seeded, so the same seed
gives the same path and hence the same regions. Obstacles are boxes in the
plane, grown by ``clearance``; a segment is free when points sampled every
``resolution`` along it lie outside every grown box and inside the bounds.

RRT* samples the plane uniformly; in mazes with narrow passages (the
vehicle's 15 walls with 0.5-wide gaps once grown by the clearance) it needs
very many samples, so :func:`astar` — optimal on an 8-connected occupancy
grid, then shortcut — is offered beside it, and explicit waypoints.
"""

from __future__ import annotations

import heapq

import numpy as np

from .errors import DQVerifyError

__all__ = ["rrt_star", "astar", "segment_free", "shortcut", "path_length"]


def _inside_any(P, boxes):
    if not len(boxes):
        return np.zeros(len(P), bool)
    B = np.asarray(boxes, float)  # (K, 2, 2): [[xlo, xhi], [ylo, yhi]]
    inx = (P[:, None, 0] >= B[None, :, 0, 0]) & (P[:, None, 0] <= B[None, :, 0, 1])
    iny = (P[:, None, 1] >= B[None, :, 1, 0]) & (P[:, None, 1] <= B[None, :, 1, 1])
    return np.any(inx & iny, axis=1)


def segment_free(a, b, boxes, lo, hi, resolution=0.02) -> bool:
    """Is the segment a–b inside [lo, hi] and outside every box?"""
    a, b = np.asarray(a, float), np.asarray(b, float)
    k = max(2, int(np.ceil(np.linalg.norm(b - a) / resolution)) + 1)
    P = a + (b - a) * np.linspace(0, 1, k)[:, None]
    if np.any(P < lo) or np.any(P > hi):
        return False
    return not _inside_any(P, boxes).any()


def path_length(path) -> float:
    path = np.asarray(path, float)
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def shortcut(path, boxes, lo, hi, resolution=0.02):
    """Greedy shortcutting: from each kept point, jump to the farthest visible one."""
    path = np.asarray(path, float)
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not segment_free(path[i], path[j], boxes, lo, hi, resolution):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def rrt_star(start, goal, lo, hi, obstacles, *, clearance=0.0, seed=0, iterations=4000,
             step=0.6, radius=1.2, goal_tolerance=0.15, goal_bias=0.05,
             resolution=0.02) -> np.ndarray:
    """A collision-free path from ``start`` to ``goal`` (K×2), shortest found by RRT*.

    ``obstacles``: boxes [[xlo, xhi], [ylo, yhi]], grown by ``clearance``.
    Raises :class:`DQVerifyError` when no path is found within ``iterations``.
    """
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    grown = [[[b[0][0] - clearance, b[0][1] + clearance],
              [b[1][0] - clearance, b[1][1] + clearance]] for b in obstacles]
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    for name, p in (("start", start), ("goal", goal)):
        if _inside_any(p[None], grown)[0] or np.any(p < lo) or np.any(p > hi):
            raise DQVerifyError(f"the guide path's {name} {p.tolist()} is not free")
    nodes = np.zeros((iterations + 2, 2))
    parent = np.full(iterations + 2, -1, dtype=np.int64)
    cost = np.zeros(iterations + 2)
    nodes[0] = start
    n = 1
    best, best_cost = -1, np.inf
    for _ in range(iterations):
        target = goal if rng.random() < goal_bias else lo + rng.random(2) * (hi - lo)
        d = np.linalg.norm(nodes[:n] - target, axis=1)
        near = int(np.argmin(d))
        v = target - nodes[near]
        L = float(np.linalg.norm(v))
        if L == 0:
            continue
        new = nodes[near] + v * min(1.0, step / L)
        if _inside_any(new[None], grown)[0]:
            continue
        dn = np.linalg.norm(nodes[:n] - new, axis=1)
        cand = np.flatnonzero(dn <= radius)
        order = cand[np.argsort(cost[cand] + dn[cand])]
        par = -1
        for c in order:  # cheapest collision-free parent
            if segment_free(nodes[c], new, grown, lo, hi, resolution):
                par = int(c)
                break
        if par < 0:
            continue
        nodes[n] = new
        parent[n] = par
        cost[n] = cost[par] + dn[par]
        for c in cand:  # rewire the neighbourhood through the new node
            nc = cost[n] + dn[c]
            if nc < cost[c] and segment_free(new, nodes[c], grown, lo, hi, resolution):
                parent[c] = n
                cost[c] = nc
        dg = float(np.linalg.norm(new - goal))
        if dg <= goal_tolerance + step and segment_free(new, goal, grown, lo, hi, resolution):
            if cost[n] + dg < best_cost:
                best, best_cost = n, cost[n] + dg
        n += 1
    if best < 0:
        raise DQVerifyError(f"RRT* found no path from {start.tolist()} to {goal.tolist()} in "
                            f"{iterations} iterations (seed {seed})")
    path = [goal]
    v = best
    while v >= 0:
        path.append(nodes[v])
        v = parent[v]
    return shortcut(np.array(path[::-1]), grown, lo, hi, resolution)


def astar(start, goal, lo, hi, obstacles, *, clearance=0.0, resolution=0.05) -> np.ndarray:
    """Shortest 8-connected path on an occupancy grid of the plane, then shortcut (K×2)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    grown = [[[b[0][0] - clearance, b[0][1] + clearance],
              [b[1][0] - clearance, b[1][1] + clearance]] for b in obstacles]
    nx_, ny_ = (np.floor((hi - lo) / resolution).astype(int) + 1)
    gx = lo[0] + np.arange(nx_) * resolution
    gy = lo[1] + np.arange(ny_) * resolution
    P = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    free = ~_inside_any(P, grown).reshape(nx_, ny_)

    def idx(p):
        return tuple(np.clip(np.round((np.asarray(p) - lo) / resolution).astype(int), 0,
                             [nx_ - 1, ny_ - 1]))
    s, g = idx(start), idx(goal)
    for name, c in (("start", s), ("goal", g)):
        if not free[c]:
            raise DQVerifyError(f"the guide path's {name} is not free (clearance {clearance})")
    moves = [(dx, dy, float(np.hypot(dx, dy))) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
             if dx or dy]
    dist = {s: 0.0}
    parent = {s: None}
    heap = [(0.0, s)]
    while heap:
        f, c = heapq.heappop(heap)
        if c == g:
            break
        dc = dist[c]
        if f > dc + np.hypot(c[0] - g[0], c[1] - g[1]) + 1e-9:
            continue
        for dx, dy, w in moves:
            n = (c[0] + dx, c[1] + dy)
            if not (0 <= n[0] < nx_ and 0 <= n[1] < ny_) or not free[n]:
                continue
            if dx and dy and not (free[c[0] + dx, c[1]] and free[c[0], c[1] + dy]):
                continue  # no corner cutting
            nd = dc + w
            if nd < dist.get(n, np.inf):
                dist[n] = nd
                parent[n] = c
                heapq.heappush(heap, (nd + np.hypot(n[0] - g[0], n[1] - g[1]), n))
    if g not in parent:
        raise DQVerifyError(f"no free path from {list(start)} to {list(goal)} "
                            f"(clearance {clearance})")
    cells = []
    c = g
    while c is not None:
        cells.append(c)
        c = parent[c]
    path = lo + np.array(cells[::-1], float) * resolution
    path[0], path[-1] = start, goal
    return shortcut(path, grown, lo, hi, resolution / 2)
