"""Tests of the parity game solver (dqverify.games.parity).

* Zielonka's winning regions agree with an independent brute-force solver on small
  random games (hypothesis and seeded numpy games): the brute force enumerates every
  positional strategy of Even and solves Odd's one-player game for each by looking for
  a reachable cycle whose maximal priority is odd (positional determinacy makes the
  union of the regions won this way Even's exact winning region);
* the returned strategies pass the independent checker, and the checker rejects
  corrupted solutions (wrong strategies, wrong regions, escaping opponents);
* hand-made games with known answers, a long chain that needs more stack levels than
  Python's recursion limit, a 200k-vertex random game, and malformed inputs.
"""
import itertools
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.games.parity import (ParityResult, _first_violation, check_strategy,
                                   compress_priorities, solve_parity)


# ----------------------------------------------------------------------------- helpers

def to_csr(adj):
    """Adjacency lists -> (succ_off, succ)."""
    off = np.zeros(len(adj) + 1, dtype=np.int64)
    off[1:] = np.cumsum([len(a) for a in adj])
    succ = np.array([w for a in adj for w in a], dtype=np.int32)
    return off, succ


def game_from(owner, prio, adj):
    off, succ = to_csr(adj)
    return np.array(owner, dtype=np.int8), np.array(prio, dtype=np.int64), off, succ


def random_game(V, max_deg, n_prio, seed):
    rng = np.random.default_rng(seed)
    deg = rng.integers(1, max_deg + 1, V)
    off = np.concatenate(([0], np.cumsum(deg))).astype(np.int64)
    succ = rng.integers(0, V, int(off[-1])).astype(np.int32)
    owner = rng.integers(0, 2, V).astype(np.int8)
    prio = rng.integers(0, n_prio, V)
    return owner, prio, off, succ


def closure(succ_mask, n):
    """Bitmask transitive closure (paths of length >= 1), Warshall."""
    reach = list(succ_mask)
    for k in range(n):
        bit = 1 << k
        rk = reach[k]
        for i in range(n):
            if reach[i] & bit:
                reach[i] |= rk
    return reach


def brute_force_even(owner, prio, adj):
    """Even's winning region (bitmask) by enumerating Even's positional strategies."""
    n = len(owner)
    full = (1 << n) - 1
    even_vs = [v for v in range(n) if owner[v] == 0]
    choices = [sorted(set(adj[v])) for v in even_vs]
    base = [0] * n
    for v in range(n):
        if owner[v] == 1:
            for w in adj[v]:
                base[v] |= 1 << w
    odd_levels = []
    for k in sorted({p for p in prio if p % 2 == 1}):
        low = sum(1 << v for v in range(n) if prio[v] <= k)
        at_k = [v for v in range(n) if prio[v] == k]
        odd_levels.append((low, at_k))
    won = 0
    for combo in itertools.product(*choices):
        sm = list(base)
        for v, c in zip(even_vs, combo):
            sm[v] = 1 << c
        # vertices lying on a cycle whose maximal priority is odd
        bad = 0
        for low, at_k in odd_levels:
            reach = closure([sm[u] & low if low >> u & 1 else 0 for u in range(n)], n)
            for w in at_k:
                if reach[w] >> w & 1:
                    bad |= 1 << w
        # Odd (who now controls every choice left) wins where such a vertex is reachable
        lose = bad
        changed = True
        while changed:
            changed = False
            for u in range(n):
                if not lose >> u & 1 and sm[u] & lose:
                    lose |= 1 << u
                    changed = True
        won |= full & ~lose
        if won == full:
            break
    return won


def win_mask(win):
    return sum(1 << v for v in range(len(win)) if win[v] == 0)


@st.composite
def small_games(draw, max_n=8, max_deg=3, max_prio=5):
    n = draw(st.integers(1, max_n))
    owner = draw(st.lists(st.integers(0, 1), min_size=n, max_size=n))
    prio = draw(st.lists(st.integers(0, max_prio), min_size=n, max_size=n))
    adj = [draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=max_deg))
           for _ in range(n)]
    return owner, prio, adj


def assert_solution(owner, prio, adj, res):
    assert res.win.dtype == np.int8 and res.strategy.dtype == np.int32
    assert win_mask(res.win) == brute_force_even(owner, prio, adj)
    assert check_strategy(*game_from(owner, prio, adj), res.win, res.strategy)


# ----------------------------------------------------------------------------- brute force

@settings(max_examples=400, deadline=None)
@given(small_games())
def test_matches_brute_force(g):
    owner, prio, adj = g
    assert_solution(owner, prio, adj, solve_parity(*game_from(owner, prio, adj)))


def test_matches_brute_force_seeded():
    rng = np.random.default_rng(13)
    for _ in range(1000):
        n = int(rng.integers(1, 9))
        owner = rng.integers(0, 2, n).tolist()
        prio = rng.integers(0, 6, n).tolist()
        adj = [rng.integers(0, n, int(rng.integers(1, 4))).tolist() for _ in range(n)]
        assert_solution(owner, prio, adj, solve_parity(*game_from(owner, prio, adj)))


@settings(max_examples=60, deadline=None)
@given(small_games())
def test_dual_game_swaps_winners(g):
    """Swapping the owners and shifting priorities by one swaps the winners."""
    owner, prio, adj = g
    res = solve_parity(*game_from(owner, prio, adj))
    dual = solve_parity(*game_from([1 - o for o in owner], [p + 1 for p in prio], adj))
    assert np.array_equal(dual.win, 1 - res.win)


@settings(max_examples=60, deadline=None)
@given(small_games(), st.integers(0, 7))
def test_checker_rejects_wrong_region(g, v):
    """Winning regions are unique: a solution with one winner flipped can never pass."""
    owner, prio, adj = g
    game = game_from(owner, prio, adj)
    res = solve_parity(*game)
    v %= len(owner)
    win = res.win.copy()
    win[v] ^= 1
    assert not check_strategy(*game, win, res.strategy)
    # ... whichever strategy is claimed at v
    for w in set(adj[v]):
        strat = res.strategy.copy()
        strat[v] = w if owner[v] == win[v] else -1
        assert not check_strategy(*game, win, strat)


# ----------------------------------------------------------------------------- hand-made

def test_single_vertices():
    for p in range(6):
        res = solve_parity([p % 2], [p], [0, 1], [0])
        assert res.win.tolist() == [p % 2]
        assert res.strategy.tolist() == [0]
        res = solve_parity([1 - p % 2], [p], [0, 1], [0])
        assert res.win.tolist() == [p % 2] and res.strategy.tolist() == [-1]


def test_choice_between_loops():
    # Even at 0 picks the loop of priority 2 (vertex 1) rather than priority 3 (vertex 2)
    g = game_from([0, 1, 1], [0, 2, 3], [[1, 2], [1], [2]])
    res = solve_parity(*g)
    assert res.win.tolist() == [0, 0, 1]
    assert res.strategy.tolist() == [1, -1, 2]  # Odd keeps its own loop at 2
    # with Odd choosing, Odd picks priority 3
    g = game_from([1, 1, 1], [0, 2, 3], [[1, 2], [1], [2]])
    res = solve_parity(*g)
    assert res.win.tolist() == [1, 0, 1]
    assert res.strategy.tolist() == [2, -1, 2]


def test_odd_cycle_beats_escape():
    # 0 (Even, 0) -> {3, 1}; 1 (Odd, p) -> {0, 4}; 3 loop priority 3; 4 loop priority 4
    adj = [[3, 1], [0, 4], [2], [3], [4]]
    res = solve_parity(*game_from([0, 1, 1, 1, 1], [0, 1, 0, 3, 4], adj))
    # Odd closes the cycle 0-1 of maximal priority 1 (vertex 2: an unreachable loop of 0)
    assert res.win.tolist() == [1, 1, 0, 1, 0]
    assert res.strategy.tolist() == [-1, 0, -1, 3, -1]
    res = solve_parity(*game_from([0, 1, 1, 1, 1], [0, 2, 0, 3, 4], adj))
    # now the cycle 0-1 has maximal priority 2: Even wins 0 and 1 by 0 -> 1
    assert res.win.tolist() == [0, 0, 0, 1, 0]
    assert res.strategy.tolist() == [1, -1, -1, 3, -1]


def test_top_priority_vertex_must_stay_in_region():
    """The classic subtle point: a top-priority vertex of the winner needs a successor in
    the winner's region (here 0 -> 2, not 0 -> 1), found in the current sub-game."""
    g = game_from([0, 1, 1], [2, 1, 0], [[1, 2], [1], [0]])
    res = solve_parity(*g)
    assert res.win.tolist() == [0, 1, 0]
    assert res.strategy.tolist() == [2, 1, -1]
    assert check_strategy(*g, res.win, res.strategy)
    assert not check_strategy(*g, res.win, np.array([1, 1, -1]))


def test_attractor_strategy_in_whole_region():
    """Even must use the attractor strategy towards the top priority 4 at vertex 0:
    the loop 0 -> 0 has priority 3, and 0 -> 1 -> 2 -> 0 sees 4."""
    g = game_from([0, 1, 1], [3, 0, 4], [[0, 1], [2], [0]])
    res = solve_parity(*g)
    assert res.win.tolist() == [0, 0, 0]
    assert res.strategy.tolist() == [1, -1, -1]
    assert check_strategy(*g, res.win, res.strategy)


def test_checker_rejections():
    def reason(g, win, strat):
        return _first_violation(*g, np.asarray(win), np.asarray(strat)) or ""

    # Even wins both by 0 -> 1 -> 0 (max 2); the self-loop at 0 (priority 1) loses.
    g = game_from([0, 0], [1, 2], [[0, 1], [0]])
    res = solve_parity(*g)
    assert res.win.tolist() == [0, 0] and res.strategy.tolist() == [1, 0]
    assert check_strategy(*g, res.win, res.strategy)
    assert not check_strategy(*g, res.win, [0, 0])  # stays in W_0 but loses
    assert "cycle of maximal priority 1" in reason(g, res.win, [0, 0])
    assert "not an edge" in reason(g, res.win, [1, 1])
    assert "no valid strategy" in reason(g, res.win, [1, -1])
    assert "0 or 1" in reason(g, [0, 2], res.strategy)
    # Even loops at 0 (priority 0), Odd at 1 (priority 1)
    g = game_from([0, 1], [0, 1], [[0, 1], [1]])
    assert check_strategy(*g, [0, 1], [0, 1])
    assert "leaves the winning region" in reason(g, [0, 1], [1, 1])
    assert "no valid strategy" in reason(g, [0, 1], [0, -1])
    assert "not owned by its winner" in reason(g, [0, 0], [0, 1])
    # Odd at 0 can escape Even's claimed region {0} to its own loop at 1
    g = game_from([1, 1], [0, 1], [[0, 1], [1]])
    assert "escapes the region" in reason(g, [0, 1], [-1, 1])
    assert check_strategy(*g, [1, 1], [1, 1])
    with pytest.raises(ValueError):
        check_strategy(*g, [0], [-1, -1])


def test_long_chain_beyond_recursion_limit():
    """Priorities decrease along a path, so Zielonka recurses once per priority."""
    n = 2500
    assert n > sys.getrecursionlimit()
    rng = np.random.default_rng(0)
    owner = rng.integers(0, 2, n).astype(np.int8)
    prio = np.arange(n, 0, -1) - 1  # vertex j has priority n - 1 - j, the last one 0
    off = np.arange(n + 1, dtype=np.int64)
    succ = np.minimum(np.arange(1, n + 1), n - 1).astype(np.int32)  # last one loops
    res = solve_parity(owner, prio, off, succ)
    assert res.max_depth >= n - 1
    assert (res.win == 0).all()  # every play ends in the loop of priority 0
    assert np.array_equal(res.strategy, np.where(owner == 0, succ, -1))


def test_compress_priorities():
    p = np.array([7, 0, 2, 3, 5, 8, 10, 0, 11])
    c = compress_priorities(p)
    assert np.array_equal(c % 2, p % 2)
    assert c.tolist() == [1, 0, 0, 1, 1, 2, 2, 0, 3]  # runs {0,2} {3,5,7} {8,10} {11}
    assert compress_priorities([5, 3, 1]).tolist() == [1, 1, 1]
    assert compress_priorities([4, 9]).tolist() == [0, 1]
    assert compress_priorities([]).tolist() == []
    # order-preserving up to merged runs
    for a, b in itertools.product(range(len(p)), repeat=2):
        if p[a] < p[b]:
            assert c[a] <= c[b]


def test_empty_game():
    res = solve_parity(np.zeros(0, np.int8), np.zeros(0, int), np.zeros(1, np.int64),
                       np.zeros(0, np.int32))
    assert isinstance(res, ParityResult) and res.win.size == 0 and res.strategy.size == 0


# ----------------------------------------------------------------------------- scale

def test_random_5k_checked():
    for seed, n_prio in ((1, 6), (2, 40)):
        g = random_game(5000, 3, n_prio, seed)
        res = solve_parity(*g)
        assert check_strategy(*g, res.win, res.strategy)


def test_random_200k():
    owner, prio, off, succ = g = random_game(200_000, 3, 8, 7)
    res = solve_parity(*g)
    win, strat = res.win, res.strategy
    assert set(np.unique(win).tolist()) <= {0, 1}
    # cheap structural checks of the solution (the full check is run on the 5k game)
    chooses = owner == win
    assert (strat[~chooses] == -1).all()
    vs = np.flatnonzero(chooses)
    assert (win[strat[vs]] == win[vs]).all()
    lo, hi = off[vs], off[vs + 1]
    # strategy[v] is one of v's successors (out-degree <= 3)
    ok = np.zeros(vs.size, dtype=bool)
    for j in range(3):
        idx = np.minimum(lo + j, hi - 1)
        ok |= succ[idx] == strat[vs]
    assert ok.all()
    src = np.repeat(np.arange(len(owner)), np.diff(off))
    opp = owner[src] != win[src]
    assert (win[succ[opp]] == win[src[opp]]).all()  # regions are traps for the opponents


# ----------------------------------------------------------------------------- errors

def test_dead_end_raises():
    # vertex 1 has no successor
    with pytest.raises(ValueError, match="at least one successor"):
        solve_parity([0, 1, 0], [0, 1, 2], [0, 1, 1, 2], [1, 0])
    with pytest.raises(ValueError, match="at least one successor"):
        check_strategy([0, 1, 0], [0, 1, 2], [0, 1, 1, 2], [1, 0], [0, 0, 0], [1, -1, 0])


def test_malformed_inputs():
    with pytest.raises(ValueError, match="owner"):
        solve_parity([0, 2], [0, 0], [0, 1, 2], [0, 1])
    with pytest.raises(ValueError, match="non-negative"):
        solve_parity([0, 1], [0, -1], [0, 1, 2], [0, 1])
    with pytest.raises(ValueError, match="succ_off"):
        solve_parity([0, 1], [0, 1], [0, 1], [0, 1])
    with pytest.raises(ValueError, match="successor ids"):
        solve_parity([0, 1], [0, 1], [0, 1, 2], [0, 2])
    with pytest.raises(ValueError, match="priority"):
        solve_parity([0, 1], [0], [0, 1, 2], [0, 1])
