"""Guide paths in the position plane: RRT* (Karaman & Frazzoli 2011), A*, or waypoints.

The dynamic abstraction places its regions along a guide path (the paper
plans it with RRT*, Fig. 2). :func:`rrt_star` is seeded, so the same seed
gives the same path and hence the same regions. Obstacles are boxes in the
plane, grown by ``clearance``; a segment is free when it misses every grown box and stays
inside the bounds (an exact slab test, all candidate segments of a point at once).

RRT* samples the plane uniformly; in mazes with narrow passages (the
vehicle's 15 walls with 0.5-wide gaps once grown by the clearance) it needs
very many samples, so :func:`astar` — optimal on an 8-connected occupancy
grid, then shortcut — is offered beside it, and explicit waypoints.

Geometric paths turn on the spot at their corners, which a car cannot do.
:func:`kinodynamic` plans with the sampled dynamics itself (hybrid A*: the
nodes are real states reached by applying lattice inputs for τ, pruned on a
grid of position × heading cells, guided by the obstacle-aware distance to
the goal), so the guide is a trajectory the system can follow and regions
placed along it rotate their heading windows with the motion.
"""

from __future__ import annotations

import heapq
import logging
import time

import numpy as np

from ..errors import DQVerifyError, InvalidSpec

log = logging.getLogger(__name__)

__all__ = ["rrt_star", "astar", "kinodynamic", "segment_free", "shortcut", "path_length",
           "guide_path_of", "MAX_GRID_CELLS"]

#: largest A* occupancy grid (cells)
MAX_GRID_CELLS = 4_000_000


def _plane_grid(lo, hi, resolution):
    """(nx, ny, points (nx·ny)×2) of the planning grid over [lo, hi], refused beyond
    MAX_GRID_CELLS (a spec's resolution is untrusted)."""
    cells = np.floor((hi - lo) / resolution) + 1
    if not float(np.prod(cells)) <= MAX_GRID_CELLS:
        raise InvalidSpec(f"the A* occupancy grid would have {float(np.prod(cells)):.3g} cells "
                          f"(resolution {resolution:g} over {(hi - lo).tolist()}); at most "
                          f"{MAX_GRID_CELLS:,}: coarsen the resolution",
                          key="abstraction.dynamic.guide.resolution")
    nx_, ny_ = cells.astype(int)
    gx = lo[0] + np.arange(nx_) * resolution
    gy = lo[1] + np.arange(ny_) * resolution
    return nx_, ny_, np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)


def _inside_any(P, boxes):
    if not len(boxes):
        return np.zeros(len(P), bool)
    B = np.asarray(boxes, float)  # (K, 2, 2): [[xlo, xhi], [ylo, yhi]]
    inx = (P[:, None, 0] >= B[None, :, 0, 0]) & (P[:, None, 0] <= B[None, :, 0, 1])
    iny = (P[:, None, 1] >= B[None, :, 1, 0]) & (P[:, None, 1] <= B[None, :, 1, 1])
    return np.any(inx & iny, axis=1)


def segment_free(a, b, boxes, lo, hi, resolution=None) -> bool:
    """Is the segment a–b inside [lo, hi] and outside every (closed) box? Exact (slab test);
    ``resolution`` is accepted for compatibility and ignored."""
    return bool(_segments_free(np.asarray(a, float), np.asarray(b, float)[None], boxes, lo, hi)[0])


def _segments_free(a, ends, boxes, lo, hi, resolution=None) -> np.ndarray:
    """:func:`segment_free` for the segments a–ends[j], all at once: a segment stays in the
    (convex) bounds when its ends do, and misses a box when the parameter intervals of its
    slabs [lo_k, hi_k] have no common point in [0, 1]."""
    ends = np.atleast_2d(np.asarray(ends, float))
    a = np.asarray(a, float)
    ok = np.all((ends >= lo) & (ends <= hi), axis=1) & bool(np.all((a >= lo) & (a <= hi)))
    if not len(boxes) or not len(ends):
        return ok
    B = np.asarray(boxes, float)  # (K, 2, 2)
    d = ends - a  # (J, 2)
    tmin = np.zeros((len(ends), len(B)))
    tmax = np.ones((len(ends), len(B)))
    for k in range(2):
        dk = d[:, k][:, None]
        blo, bhi = B[None, :, k, 0], B[None, :, k, 1]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # ±inf is right
            t1, t2 = (blo - a[k]) / dk, (bhi - a[k]) / dk
        flat = dk == 0  # parallel to the slab: inside it or never
        inside = (blo <= a[k]) & (a[k] <= bhi)
        lo_t = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        hi_t = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
        tmin = np.maximum(tmin, lo_t)
        tmax = np.minimum(tmax, hi_t)
    return ok & ~np.any(tmin <= tmax, axis=1)


def path_length(path) -> float:
    path = np.asarray(path, float)
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def shortcut(path, boxes, lo, hi, resolution=0.02):
    """Greedy shortcutting: from each kept point, jump to the farthest visible one."""
    path = np.asarray(path, float)
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        free = _segments_free(path[i], path[i + 2:], boxes, lo, hi, resolution)
        j = i + 2 + int(np.flatnonzero(free)[-1]) if free.any() else i + 1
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
    nx_, ny_, P = _plane_grid(lo, hi, resolution)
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


def _distance_to(goal_lo, goal_hi, lo, hi, grown, resolution):
    """8-connected obstacle-avoiding distance from every grid point of the plane to the goal box
    (Dijkstra from the free grid points inside it); +inf where unreachable."""
    nx_, ny_, P = _plane_grid(lo, hi, resolution)
    free = ~_inside_any(P, grown).reshape(nx_, ny_)
    ing = (np.all(P >= goal_lo, axis=1) & np.all(P <= goal_hi, axis=1)).reshape(nx_, ny_)
    dist = np.full((nx_, ny_), np.inf)
    heap = []
    for c in zip(*np.nonzero(ing & free)):
        dist[c] = 0.0
        heap.append((0.0, (int(c[0]), int(c[1]))))
    heapq.heapify(heap)
    moves = [(dx, dy, resolution * float(np.hypot(dx, dy))) for dx in (-1, 0, 1)
             for dy in (-1, 0, 1) if dx or dy]
    while heap:
        d, c = heapq.heappop(heap)
        if d > dist[c]:
            continue
        for dx, dy, w in moves:
            n = (c[0] + dx, c[1] + dy)
            if 0 <= n[0] < nx_ and 0 <= n[1] < ny_ and free[n] and d + w < dist[n]:
                dist[n] = d + w
                heapq.heappush(heap, (d + w, n))
    return dist


def kinodynamic(start, goal_lo, goal_hi, lo, hi, obstacles, step, inputs, *, clearance=0.0,
                resolution=0.1, heading_dim=None, heading_bins=36, reverse_cost=1.0,
                weight=2.0, max_expansions=200_000, goal_heading=None,
                heading_tolerance=np.pi) -> np.ndarray:
    """A trajectory of the sampled system from ``start`` into the goal box (hybrid A*).

    ``step(X, U)`` maps states (K×n) and inputs (K×m) to the states one sampling period later;
    positions are coordinates 0 and 1. Each expansion applies every input of ``inputs``; a
    successor is kept when the chord to it (sampled every resolution/2) stays clear of the
    obstacles grown by ``clearance`` and inside the bounds shrunk by ``clearance``/2, and when
    it improves the best cost of its position × heading cell. Costs count steps, plus
    ``reverse_cost`` for a step against the heading. With ``goal_heading`` the goal also asks
    the heading within ``heading_tolerance`` of it. Returns the states (K×n), start first;
    raises :class:`DQVerifyError` when the goal is not reached in ``max_expansions``.
    """
    lo, hi = np.asarray(lo, float)[:2], np.asarray(hi, float)[:2]
    start = np.asarray(start, float)
    U = np.asarray(inputs, float)
    grown = [[[b[0][0] - clearance, b[0][1] + clearance],
              [b[1][0] - clearance, b[1][1] + clearance]] for b in obstacles]
    blo, bhi = lo + clearance / 2, hi - clearance / 2
    glo, ghi = np.asarray(goal_lo, float)[:2], np.asarray(goal_hi, float)[:2]
    dist = _distance_to(glo, ghi, lo, hi, grown, resolution)
    vmax = float(np.max(np.linalg.norm(step(np.repeat(start[None], len(U), 0), U)[:, :2]
                                       - start[:2], axis=1)))
    if vmax <= 0:
        raise DQVerifyError("no input moves the position: cannot plan a guide trajectory")

    def h(P):
        k = np.clip(np.round((P - lo) / resolution).astype(int), 0, np.array(dist.shape) - 1)
        return dist[k[:, 0], k[:, 1]] / vmax

    ncell = np.floor((hi - lo) / resolution).astype(np.int64) + 3

    def keys(X):  # one integer per position × heading cell
        c = np.clip(np.floor((X[:, :2] - lo) / resolution).astype(np.int64) + 1, 0, ncell - 1)
        k = c[:, 0] * ncell[1] + c[:, 1]
        if heading_dim is None:
            return k
        hb = np.floor((X[:, heading_dim] % (2 * np.pi)) / (2 * np.pi) * heading_bins)
        return k * heading_bins + hb.astype(np.int64) % heading_bins

    if not np.isfinite(h(start[None, :2])[0]):
        raise DQVerifyError(f"the goal box {glo.tolist()}–{ghi.tolist()} cannot be reached from "
                            f"{start[:2].tolist()} (clearance {clearance})")
    nodes, parent, cost = [start], [-1], [0.0]
    best = {int(keys(start[None])[0]): 0.0}
    heap = [(weight * h(start[None, :2])[0], 0)]
    t = np.linspace(0.0, 1.0, 8)[1:]
    goal = -1
    t0 = time.perf_counter()
    for it in range(max_expansions):
        if it and it % 20000 == 0:
            log.info("kinodynamic guide: %d expansions, %d states (%.1f s)", it, len(nodes),
                     time.perf_counter() - t0)
        if not heap:
            break
        _, v = heapq.heappop(heap)
        x = nodes[v]
        if np.all(x[:2] >= glo) and np.all(x[:2] <= ghi) and (
                goal_heading is None or abs((x[heading_dim] - goal_heading + np.pi)
                                            % (2 * np.pi) - np.pi) <= heading_tolerance):
            goal = v
            break
        Y = step(np.repeat(x[None], len(U), 0), U)
        P = x[None, None, :2] + (Y[:, None, :2] - x[None, None, :2]) * t[None, :, None]
        ok = ~_inside_any(P.reshape(-1, 2), grown).reshape(len(U), -1).any(axis=1)
        ok &= np.all((P >= blo) & (P <= bhi), axis=(1, 2))
        ok &= np.all(np.isfinite(Y), axis=1)
        d = Y[:, :2] - x[None, :2]
        moved = np.linalg.norm(d, axis=1) > 1e-9
        ok &= moved
        c = np.ones(len(U))
        if heading_dim is not None and reverse_cost:
            th = x[heading_dim]
            back = d[:, 0] * np.cos(th) + d[:, 1] * np.sin(th) < 0
            c += reverse_cost * back
        hy = h(Y[:, :2])
        ky = keys(Y).tolist()
        for j in np.nonzero(ok & np.isfinite(hy))[0].tolist():
            g = cost[v] + c[j]
            kk = ky[j]
            if g < best.get(kk, np.inf) - 1e-12:
                best[kk] = g
                nodes.append(Y[j])
                parent.append(v)
                cost.append(g)
                heapq.heappush(heap, (g + weight * hy[j], len(nodes) - 1))
    if goal < 0:
        raise DQVerifyError(f"no trajectory into {glo.tolist()}–{ghi.tolist()} found in "
                            f"{max_expansions} expansions (clearance {clearance}; try a smaller "
                            "clearance or resolution)")
    out = []
    while goal >= 0:
        out.append(nodes[goal])
        goal = parent[goal]
    log.info("kinodynamic guide: %d steps into the goal, %d states expanded (%.1f s)",
             len(out) - 1, len(nodes), time.perf_counter() - t0)
    return np.array(out[::-1])


# --------------------------------------------------------------- a spec's guide
def _kinodynamic_path(problem, kernels, inputs) -> np.ndarray:
    """A closed trajectory of the sampled system (hybrid A*, :func:`guide.kinodynamic`): from
    the initial state through the ``visit`` sets and back to the initial position with the
    initial heading (within ``heading_tolerance``). Full states, K×n."""
    d, g = problem.dynamic, problem.dynamic.guide
    obstacles = [[[b.lo[0], b.hi[0]], [b.lo[1], b.hi[1]]]
                 for name in problem.exclude for b in problem.sets[name].boxes]
    hd = d.heading_dim
    x0 = np.asarray(problem.initial, float)

    def step(X, U):
        return kernels.post(X, U, problem.tau, problem.substeps)
    kw = dict(clearance=g.clearance, resolution=g.resolution, heading_dim=hd,
              reverse_cost=g.reverse_cost, max_expansions=g.max_expansions)
    legs, x = [x0[None]], x0
    for name in g.visit:
        b = problem.sets[name].boxes[0]
        lo, hi = np.array(b.lo[:2], float), np.array(b.hi[:2], float)
        m = np.minimum(g.resolution, (hi - lo) / 4)  # end well inside the target
        leg = kinodynamic(x, lo + m, hi - m, problem.state_lower, problem.state_upper,
                          obstacles, step, inputs, **kw)
        legs.append(leg[1:])
        x = leg[-1]
    if not g.closed:  # an open chain: the way back is the back handovers
        return np.vstack(legs)
    tol = g.resolution
    back = kinodynamic(x, x0[:2] - tol, x0[:2] + tol, problem.state_lower, problem.state_upper,
                       obstacles, step, inputs, goal_heading=None if hd is None else x0[hd],
                       heading_tolerance=g.heading_tolerance, **kw)
    legs.append(back[1:])
    return np.vstack(legs)


def guide_path_of(problem, kernels=None, inputs=None) -> np.ndarray:
    """The guide path of a dynamic spec: waypoints, or A*/RRT* through the ``visit`` sets
    and back to the initial position (a closed loop), or a closed trajectory of the system
    (``kinodynamic``: needs the compiled ``kernels`` and the input values ``inputs``). With
    ``closed = false`` the planned paths end at the last ``visit`` set."""
    d = problem.dynamic
    g = d.guide
    if g.kind == "waypoints":
        return g.points
    if g.kind == "kinodynamic":
        if kernels is None or inputs is None:
            raise ValueError("a kinodynamic guide needs the kernels and the input values")
        return _kinodynamic_path(problem, kernels, inputs)
    start = np.asarray(problem.initial, float)[:2]
    stops = [start]
    for name in g.visit:
        b = problem.sets[name].boxes[0]
        stops.append(np.array([(b.lo[k] + b.hi[k]) / 2 for k in range(2)]))
    if g.closed:
        stops.append(start)
    obstacles = [[[b.lo[0], b.hi[0]], [b.lo[1], b.hi[1]]]
                 for name in problem.exclude for b in problem.sets[name].boxes]
    lo, hi = problem.state_lower[:2], problem.state_upper[:2]
    parts = []
    for k, (a, b) in enumerate(zip(stops[:-1], stops[1:])):
        if g.kind == "astar":
            seg = astar(a, b, lo, hi, obstacles, clearance=g.clearance,
                        resolution=g.resolution)
        else:
            seg = rrt_star(a, b, lo, hi, obstacles, clearance=g.clearance,
                           seed=g.seed + k, iterations=g.iterations)
        parts.append(seg if not parts else seg[1:])
    return np.vstack(parts)
