"""Parity games on explicit graphs: Zielonka's algorithm with positional strategies.

Convention
----------
Two players, **Even** (player 0, the controller) and **Odd** (player 1, the
environment). Each vertex ``v`` has an owner ``owner[v]`` (0 or 1), who picks the
successor when the play is at ``v``, and a non-negative priority ``priority[v]``.
The winning condition is the **max-priority** parity condition: an infinite play
is won by Even iff the *largest* priority occurring infinitely often is *even*
(and by Odd otherwise). Edges are given in CSR form: the successors of ``v`` are
``succ[succ_off[v]:succ_off[v + 1]]``; every vertex needs at least one.

Parity games are positionally determined: every vertex is won by exactly one
player, and each player has a single memoryless (positional) strategy that wins
from every vertex of their winning region. :func:`solve_parity` returns both
regions and such strategies; :func:`check_strategy` verifies them independently.

Algorithm
---------
Priorities are first *compressed* (:func:`compress_priorities`): distinct
priorities are sorted and consecutive runs of equal parity are merged into one,
so the compressed priorities are ``0..d-1`` or ``1..d`` with alternating parities.
This is monotone and parity preserving, hence it does not change who wins any play,
and it makes ``d`` (the number of compressed priorities) as small as possible.

Zielonka's recursive algorithm on a sub-game ``G`` (here always a trap-closed
vertex set of the original graph, so every vertex of ``G`` keeps a successor in
``G``) reads::

    solve(G):
        loop:
            if G = ∅: return
            d ← max priority in G;  i ← d mod 2            # i likes d
            A ← Attr_i(P_d ∩ G, G)                          # i's attractor of the top
            (W'_0, W'_1) ← solve(G \\ A)                     # max priority < d there
            if W'_{1-i} = ∅:  G is won by i;  return
            B ← Attr_{1-i}(W'_{1-i}, G)
            B is won by 1-i;  G ← G \\ B                     # and loop

The second recursive call of the textbook version, ``solve(G \\ B)``, is the
``loop`` (a tail call), so the only true recursion is ``solve(G \\ A)`` whose
sub-game has strictly smaller maximal priority. The recursion is executed with an
**explicit stack** of frames (no Python recursion at all), so it works for any
number of priorities whatever ``sys.getrecursionlimit()`` is; the stack depth is
at most ``d``, the number of compressed priorities.

The nested sub-games on the stack form a chain ``G_0 ⊇ G_1 ⊇ … ⊇ G_top``; it is
encoded by one array ``depth[v] = max{j : v ∈ G_j}`` so that "``v`` is in the
sub-game of frame ``k``" is ``depth[v] >= k``. Each frame also keeps the vertex
list of its current sub-game (for the numpy work: maximal priority, the set
differences), which costs at most ``n·d`` integers in total.

Attractors are computed by a counter-based backward breadth-first search over a
predecessor CSR built once with numpy (``argsort``/``bincount``): a vertex of the
attracting player joins when one successor is in, a vertex of the opponent when
its counter of successors inside ``G`` that are not yet in drops to zero. The
counters are initialised lazily (the first time a vertex is reached), with
stamps instead of clearing, so an attractor costs time proportional to the
in-edges of the vertices it adds plus the out-edges of the opponent vertices it
touches, never ``O(n)`` for a small attractor. The search is a numba kernel.

Strategies (the classic subtle point)
-------------------------------------
Every vertex gets its final winner and strategy from exactly one place:

* ``B = Attr_{1-i}(W'_{1-i}, G)`` is won by ``1-i``: on ``W'_{1-i}`` player ``1-i``
  keeps the strategy of the recursive call (``W'_{1-i}`` is an ``i``-trap in ``G``
  because ``G \\ A`` is one, so that strategy stays winning in ``G``); on
  ``B \\ W'_{1-i}`` its vertices take the attractor strategy (the successor that
  made them join). Vertices of ``i`` in ``B`` have no choice that leaves ``B``.
* When ``W'_{1-i} = ∅`` the whole current ``G`` is won by ``i`` with: the
  recursive strategy on ``G \\ A`` (which ``i`` never has to leave, and which
  ``1-i`` can only leave into ``A``); the attractor strategy on ``A \\ P_d``
  (towards ``P_d``); and on the top-priority vertices ``P_d`` owned by ``i``
  *any* successor inside the current ``G`` (one exists since ``G`` is trap-closed).
  A play consistent with this strategy either stays in ``G \\ A`` from some point
  on, and is won by the recursive strategy, or visits ``P_d`` infinitely often,
  and its maximal recurring priority is ``d``, of parity ``i``.
* The complement ``G \\ B`` of an attractor is a ``(1-i)``-trap, so what the
  later iterations win for ``i`` in ``G \\ B`` stays won in ``G`` (``1-i``
  cannot escape), and what they win for ``1-i`` stays won too (``i`` can only
  escape into ``B``, which is won by ``1-i``).

By induction on (number of priorities, number of vertices) these strategies are
positional and winning from every vertex of the respective region in the whole
game; :func:`check_strategy` verifies exactly that, without trusting the solver.

Complexity
----------
Building the predecessor CSR is ``O(n + m)`` (``n`` vertices, ``m`` edges). Each
loop iteration of a frame does ``O(|G|)`` numpy work plus two attractors, each
``O(edges of G)`` at most. Zielonka's algorithm is exponential in the worst case,
``O(m · n^d)`` (Friedmann's families show the exponential lower bound), but it is
among the fastest solvers in practice and close to linear on random games and on
the products of abstractions with small parity automata. Memory is ``O(n + m)``
plus the stack of vertex lists, at most ``n`` entries per stack level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["ParityResult", "solve_parity", "check_strategy", "compress_priorities"]


@dataclass
class ParityResult:
    """Solution of a parity game.

    Attributes
    ----------
    win : numpy.ndarray
        ``(V,)`` int8, the winner of each vertex: 0 (Even) or 1 (Odd).
    strategy : numpy.ndarray
        ``(V,)`` int32. For every vertex owned by its winner, a successor realising a
        positional winning strategy of that player; -1 at the other vertices.
    max_depth : int
        Deepest level the explicit recursion stack reached (≤ number of compressed
        priorities); informative only.
    """

    win: np.ndarray
    strategy: np.ndarray
    max_depth: int = 0

    @property
    def even(self) -> np.ndarray:
        """Boolean mask of Even's winning region."""
        return self.win == 0

    @property
    def odd(self) -> np.ndarray:
        """Boolean mask of Odd's winning region."""
        return self.win == 1


# ----------------------------------------------------------------------------- validation

def _validate(owner, priority, succ_off, succ):
    """Convert the game to canonical dtypes and check it; raise ValueError if malformed."""
    owner = np.asarray(owner)
    priority = np.asarray(priority)
    succ_off = np.asarray(succ_off)
    succ = np.asarray(succ)
    if owner.ndim != 1:
        raise ValueError(f"owner must be one-dimensional, got shape {owner.shape}")
    V = owner.shape[0]
    if priority.shape != (V,):
        raise ValueError(f"priority must have shape ({V},) like owner, got {priority.shape}")
    if succ_off.shape != (V + 1,):
        raise ValueError(f"succ_off must have shape ({V + 1},), got {succ_off.shape}")
    if succ.ndim != 1:
        raise ValueError(f"succ must be one-dimensional, got shape {succ.shape}")
    for name, a in (("owner", owner), ("priority", priority), ("succ_off", succ_off),
                    ("succ", succ)):
        if a.size and not (np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_):
            raise ValueError(f"{name} must hold integers, got dtype {a.dtype}")
    if V and not np.isin(owner, (0, 1)).all():
        raise ValueError("owner must be 0 (Even) or 1 (Odd) at every vertex")
    if V and priority.min() < 0:
        raise ValueError("priorities must be non-negative")
    succ_off = succ_off.astype(np.int64)
    if succ_off[0] != 0 or succ_off[-1] != succ.shape[0]:
        raise ValueError(f"succ_off must start at 0 and end at len(succ) = {succ.shape[0]}, "
                         f"got {succ_off[0]} and {succ_off[-1]}")
    deg = np.diff(succ_off)
    if (deg < 0).any():
        raise ValueError("succ_off must be non-decreasing")
    dead = np.flatnonzero(deg == 0)
    if dead.size:
        shown = ", ".join(map(str, dead[:10])) + (", ..." if dead.size > 10 else "")
        raise ValueError(f"every vertex needs at least one successor; {dead.size} dead-end "
                         f"vertex(es): {shown}")
    if succ.size and (succ.min() < 0 or succ.max() >= V):
        raise ValueError(f"successor ids must lie in [0, {V})")
    return (owner.astype(np.int8), priority.astype(np.int64), succ_off,
            succ.astype(np.int32))


def compress_priorities(priority) -> np.ndarray:
    """Merge consecutive equal-parity priorities; keep order and parity.

    Parameters
    ----------
    priority : array_like of int
        Non-negative priorities.

    Returns
    -------
    numpy.ndarray
        int64 priorities ``c``: monotone (``priority[u] <= priority[v]`` implies
        ``c[u] <= c[v]``), parity preserving (``c ≡ priority (mod 2)``), equal exactly
        within a run of consecutive distinct priorities of one parity, and with distinct
        values ``p0, p0 + 1, …`` where ``p0`` is the parity of the smallest priority.
    """
    priority = np.asarray(priority, dtype=np.int64)
    if priority.size == 0:
        return priority.copy()
    vals, inv = np.unique(priority, return_inverse=True)
    par = vals & 1
    group = np.concatenate(([0], np.cumsum(par[1:] != par[:-1])))
    return (par[0] + group)[inv.reshape(-1)].astype(np.int64)


def _pred_csr(succ_off, succ, V):
    """Predecessor CSR (exact transpose, duplicates kept) by a stable argsort."""
    src = np.repeat(np.arange(V, dtype=np.int32), np.diff(succ_off))
    order = np.argsort(succ, kind="stable")
    pred = src[order]
    pred_off = np.zeros(V + 1, dtype=np.int64)
    np.cumsum(np.bincount(succ, minlength=V), out=pred_off[1:])
    return pred_off, pred


# ----------------------------------------------------------------------------- kernels

@njit(cache=True)
def _attract(p, target, level, depth, owner, succ_off, succ, pred_off, pred,
             count, cstamp, mark, stamp, strategy, queue):
    """Attractor of player ``p`` to ``target`` inside the sub-game ``depth >= level``.

    Marks the attractor with ``mark[v] = stamp`` and returns its vertices, the
    targets first. Non-target vertices of ``p`` get the successor that pulled them
    in as strategy, non-target vertices of the opponent get -1; targets are left.
    """
    tail = 0
    for t in target:
        mark[t] = stamp
        queue[tail] = t
        tail += 1
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        for e in range(pred_off[v], pred_off[v + 1]):
            u = pred[e]
            if depth[u] < level or mark[u] == stamp:
                continue
            if owner[u] == p:
                mark[u] = stamp
                strategy[u] = v
                queue[tail] = u
                tail += 1
            else:
                if cstamp[u] != stamp:
                    c = 0
                    for f in range(succ_off[u], succ_off[u + 1]):
                        if depth[succ[f]] >= level:
                            c += 1
                    count[u] = c
                    cstamp[u] = stamp
                count[u] -= 1
                if count[u] == 0:
                    mark[u] = stamp
                    strategy[u] = -1
                    queue[tail] = u
                    tail += 1
    return queue[:tail].copy()


@njit(cache=True)
def _stay_inside(vs, level, depth, succ_off, succ, strategy):
    """strategy[v] = some successor of v inside the sub-game ``depth >= level``."""
    for v in vs:
        for f in range(succ_off[v], succ_off[v + 1]):
            if depth[succ[f]] >= level:
                strategy[v] = succ[f]
                break


class _Frame:
    __slots__ = ("verts", "resume", "i", "A", "n_top", "sub")

    def __init__(self, verts):
        self.verts = verts  # current sub-game of this frame (int32 vertex ids)
        self.resume = False  # False: start a loop iteration; True: child solved self.sub
        self.i = 0
        self.A = None
        self.n_top = 0
        self.sub = None


# ----------------------------------------------------------------------------- solver

def solve_parity(owner, priority, succ_off, succ) -> ParityResult:
    """Solve a max-priority parity game with Zielonka's algorithm.

    Parameters
    ----------
    owner : array_like, shape (V,)
        0 where Even (the controller) picks the successor, 1 where Odd does.
    priority : array_like of int, shape (V,)
        Non-negative priorities; Even wins a play iff the largest priority seen
        infinitely often is even.
    succ_off : array_like of int, shape (V + 1,)
        CSR offsets: the successors of ``v`` are ``succ[succ_off[v]:succ_off[v+1]]``.
    succ : array_like of int, shape (E,)
        Successor vertex ids. Every vertex must have at least one successor.

    Returns
    -------
    ParityResult
        ``win`` (int8, 0/1 per vertex) and ``strategy`` (int32): for each vertex
        owned by its winner a successor of a positional winning strategy, -1 elsewhere.

    Raises
    ------
    ValueError
        If the arrays are malformed or some vertex has no successor.

    Notes
    -----
    Recursion is run on an explicit stack (depth ≤ number of compressed
    priorities), so Python's recursion limit plays no role.
    """
    owner, priority, succ_off, succ = _validate(owner, priority, succ_off, succ)
    V = owner.shape[0]
    win = np.full(V, -1, dtype=np.int8)
    strategy = np.full(V, -1, dtype=np.int32)
    if V == 0:
        return ParityResult(win, strategy, 0)
    prio = compress_priorities(priority)
    pred_off, pred = _pred_csr(succ_off, succ, V)

    depth = np.zeros(V, dtype=np.int64)  # v is in frame k's sub-game iff depth[v] >= k
    count = np.zeros(V, dtype=np.int64)
    cstamp = np.zeros(V, dtype=np.int64)
    mark = np.zeros(V, dtype=np.int64)
    queue = np.empty(V, dtype=np.int32)
    stamp = 0
    max_depth = 0

    stack = [_Frame(np.arange(V, dtype=np.int32))]
    while stack:
        k = len(stack) - 1
        max_depth = max(max_depth, k + 1)
        fr = stack[k]
        if not fr.resume:
            G = fr.verts
            if G.size == 0:
                stack.pop()
                continue
            pr = prio[G]
            d = int(pr.max())
            i = d & 1
            top = G[pr == d]
            stamp += 1
            A = _attract(i, top, k, depth, owner, succ_off, succ, pred_off, pred,
                         count, cstamp, mark, stamp, strategy, queue)
            sub = G[mark[G] != stamp]
            fr.i, fr.A, fr.n_top, fr.sub, fr.resume = i, A, top.size, sub, True
            if sub.size:
                depth[sub] = k + 1
                stack.append(_Frame(sub))
            continue

        # the child frame has solved fr.sub = G \ A (and restored depth to k there)
        i, G, sub = fr.i, fr.verts, fr.sub
        opp = sub[win[sub] == 1 - i]
        if opp.size == 0:
            # the whole sub-game G is won by i
            A = fr.A
            win[A] = i
            top = A[:fr.n_top]
            mine = top[owner[top] == i]
            _stay_inside(mine, k, depth, succ_off, succ, strategy)
            strategy[top[owner[top] != i]] = -1
            depth[G] = k - 1
            stack.pop()
            continue
        stamp += 1
        B = _attract(1 - i, opp, k, depth, owner, succ_off, succ, pred_off, pred,
                     count, cstamp, mark, stamp, strategy, queue)
        win[B] = 1 - i
        depth[B] = k - 1
        fr.verts = G[mark[G] != stamp]
        fr.A = fr.sub = None
        fr.resume = False

    assert (win >= 0).all()
    return ParityResult(win, strategy, max_depth)


# ----------------------------------------------------------------------------- checker

def _first_violation(owner, priority, succ_off, succ, win, strategy):
    """Return a description of why (win, strategy) is not a winning solution, or None."""
    import networkx as nx

    owner, priority, succ_off, succ = _validate(owner, priority, succ_off, succ)
    V = owner.shape[0]
    win = np.asarray(win)
    strategy = np.asarray(strategy)
    if win.shape != (V,) or strategy.shape != (V,):
        raise ValueError(f"win and strategy must have shape ({V},), got {win.shape} "
                         f"and {strategy.shape}")
    if V == 0:
        return None
    if not np.isin(win, (0, 1)).all():
        return "win must be 0 or 1 at every vertex"
    win = win.astype(np.int8)
    strategy = strategy.astype(np.int64)
    src = np.repeat(np.arange(V, dtype=np.int64), np.diff(succ_off))
    dst = succ.astype(np.int64)
    edge_keys = np.unique(src * V + dst)

    chooses = owner == win  # vertices whose owner is their winner
    bad = np.flatnonzero(~chooses & (strategy != -1))
    if bad.size:
        return f"vertex {bad[0]} is not owned by its winner but has strategy {strategy[bad[0]]}"
    vs = np.flatnonzero(chooses)
    s = strategy[vs]
    if (s < 0).any() or (s >= V).any():
        v = vs[(s < 0) | (s >= V)][0]
        return f"vertex {v} is owned by its winner but has no valid strategy ({strategy[v]})"
    not_edge = ~np.isin(vs * V + s, edge_keys)
    if not_edge.any():
        v = vs[not_edge][0]
        return f"strategy {v} -> {strategy[v]} is not an edge"
    leaves = win[s] != win[vs]
    if leaves.any():
        v = vs[leaves][0]
        return f"strategy {v} -> {strategy[v]} leaves the winning region of player {win[v]}"
    # opponents' vertices: every edge must stay in the region (the region is a trap)
    opp_edge = owner[src] != win[src]
    escape = opp_edge & (win[dst] != win[src])
    if escape.any():
        e = np.flatnonzero(escape)[0]
        return (f"vertex {src[e]} (owner {owner[src[e]]}) escapes the region of player "
                f"{win[src[e]]} by the edge {src[e]} -> {dst[e]}")

    # the one-player graphs: p's vertices keep strategy[v], the opponent's all edges
    for p in (0, 1):
        keep_src = np.concatenate((vs[win[vs] == p], src[opp_edge & (win[src] == p)]))
        keep_dst = np.concatenate((s[win[vs] == p], dst[opp_edge & (win[src] == p)]))
        region = np.flatnonzero(win == p)
        for kk in np.unique(priority[region]):
            if kk % 2 == p:
                continue
            # a cycle through a vertex of priority kk among vertices of priority <= kk
            low = priority <= kk
            sel = low[keep_src] & low[keep_dst]
            H = nx.DiGraph()
            H.add_nodes_from(region[low[region]].tolist())
            H.add_edges_from(zip(keep_src[sel].tolist(), keep_dst[sel].tolist()))
            for comp in nx.strongly_connected_components(H):
                hit = [v for v in comp if priority[v] == kk]
                if not hit:
                    continue
                if len(comp) > 1 or H.has_edge(hit[0], hit[0]):
                    return (f"player {1 - p} can force a cycle of maximal priority {kk} "
                            f"through vertex {hit[0]} in the region of player {p}")
    return None


def check_strategy(owner, priority, succ_off, succ, win, strategy) -> bool:
    """Verify independently that ``strategy`` wins from ``win``'s regions.

    For each player ``p`` with region ``W_p = {v : win[v] == p}``:

    * every vertex of ``W_p`` owned by ``p`` has ``strategy[v]`` a successor in ``W_p``,
      every other vertex has ``strategy[v] == -1``;
    * ``W_p`` is a trap for the opponent: none of the opponent's edges leaves it;
    * in the one-player graph on ``W_p`` (``p``'s vertices keep only their strategy
      edge, the opponent's keep all edges) every cycle has a maximal priority of
      ``p``'s parity. For each priority ``k`` of the wrong parity it checks, by a
      strongly-connected-component decomposition (networkx) of the subgraph of
      vertices of priority ≤ ``k``, that no component containing a vertex of
      priority ``k`` contains a cycle.

    Parameters
    ----------
    owner, priority, succ_off, succ
        The game, as for :func:`solve_parity`.
    win : array_like, shape (V,)
        Claimed winner (0 or 1) of each vertex.
    strategy : array_like, shape (V,)
        Claimed positional strategies (successor ids; -1 where the owner loses).

    Returns
    -------
    bool
        True iff both players' strategies are winning from every vertex of their
        claimed regions (which then are exactly the winning regions).

    Raises
    ------
    ValueError
        If the game is malformed or ``win``/``strategy`` have the wrong shape.
    """
    return _first_violation(owner, priority, succ_off, succ, win, strategy) is None
