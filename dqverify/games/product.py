"""Parity games on the product of an abstraction with a deterministic parity automaton.

The game
--------
The abstraction (uniform successor boxes or explicit CSR rows, :mod:`dqverify.abstractions.succ`)
is combined with a :class:`~dqverify.games.dpa.DPA` over the atoms of the formula. Three kinds
of product nodes, all implicit (nothing is stored per edge):

* **pre** (c, q): the run is at cell c, the automaton has read the letters of the cells before
  c and is in q. The *environment* picks the letter σ of c among the letters the cell allows,
  and the play moves to post (c, δ(q, σ));
* **post** (c, q): the automaton has read c's letter; the *controller* picks an enabled input
  j and the play moves to pair (c, q, j). Its priority is the automaton's ``priority[q]``;
* **pair** (c, q, j): the *environment* picks a successor cell c′ of (c, j) and the play moves
  to pre (c′, q).

A run starts at pre (c₀, q₀). Pre and pair nodes take no part in the parity condition (every
cycle passes through post nodes, whose priorities decide), so the controller wins a play iff
the automaton's run on the letters chosen is accepting.

**Sound labels.** The letters a cell allows are the valuations σ with must ⊆ σ ⊆ may, where an
atom is in *must* when the cell lies inside its set (``inner``) and in *may* when it touches it
(``outer``): every point of the cell has one of these letters, whatever mix of positive and
negated occurrences the formula has. The environment choosing the letter covers every real
state in the cell, so a controller that wins the product game — and reads the *real* letter of
the measured state to move its automaton, as the runtime does — enforces the formula on every
trajectory the abstraction covers (refinement semantics: the abstraction over-approximates the
sampled system).

**Lazy product.** Only the nodes reachable from the pre nodes (c, q₀) of all cells are
built (:func:`_reachable`): usually a few automaton states per cell. The reachable set is
closed under successors, so the game restricted to it is the same game. Post nodes without an
enabled input lose (a dead end), with everything the environment can force into them.

The solver
----------
Zielonka's recursive algorithm (:mod:`dqverify.games.parity` explains it and its strategies),
with the sub-games as masks over the three layers and the attractors computed by one numba
worklist kernel (:func:`_attract`) that finds predecessors through the same bucketed
successor boxes as the fixed points of :mod:`dqverify.games.fixpoints` (or the inverse CSR of
an explicit model), with counters initialised on first touch. The recursion depth is the
number of priorities. The controller's positional strategy on post nodes is the controller:
memory = automaton state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from ..abstractions.succ import fill_succ, max_successors, model_arrays
from ..errors import ResourceLimit, UnsupportedFormula
from .dpa import DPA, steady_pairs
from .fixpoints.index import (
    PredIndex,
    _covers,
    _offset_code,
    _pred_bucket,
    _pred_setup,
    global_buckets,
    predecessor_index,
)

__all__ = ["ProductGame", "ProductResult", "letter_classes", "solve_product", "veto_tables",
           "MAX_PRIORITIES"]

#: most distinct priorities (Zielonka's recursion depth); translated automata have a few
MAX_PRIORITIES = 400


def letter_classes(atoms, inner: dict, outer: dict, N: int):
    """Per cell its class of allowed letters: ``cls`` (N,) int32 and per class the (must,
    may) bitmasks over ``atoms`` (bit k: atom k)."""
    must = np.zeros(N, np.int64)
    may = np.zeros(N, np.int64)
    for k, a in enumerate(atoms):
        i = np.asarray(inner[a], bool)
        o = np.asarray(outer[a], bool) | i  # a cell inside a set touches it
        must |= i.astype(np.int64) << k
        may |= o.astype(np.int64) << k
    key = must * (1 << len(atoms)) + may
    uniq, cls = np.unique(key, return_inverse=True)
    A = 1 << len(atoms)
    return cls.astype(np.int32).reshape(-1), (uniq // A).astype(np.int64), (uniq % A).astype(np.int64)


def veto_tables(dpa: DPA, pipe_letters=None) -> tuple:
    """(vc, vok) of the letters between samples (:class:`~dqverify.abstractions.pipes.
    PipeLetters`): ``vc`` (N·M,) each pair's letter class (−1: keep it nowhere), ``vok``
    (K, Q) where the class is steady at an automaton state
    (:func:`~dqverify.games.dpa.steady_pairs`). Without pipe letters an empty ``vc``: every
    enabled pair is kept at every state."""
    if pipe_letters is None:
        return np.zeros(0, np.int32), np.ones((1, dpa.n_states), np.bool_)
    ok = steady_pairs(dpa, pipe_letters.shown, pipe_letters.landing)
    return (np.ascontiguousarray(pipe_letters.combo, np.int32),
            np.ascontiguousarray(ok if len(ok) else np.zeros((1, dpa.n_states), bool)))


def class_letters(must, may, n_letters):
    """The letters of each class: a list of int arrays."""
    s = np.arange(n_letters)
    return [s[((s & mu) == mu) & ((s & ~ma) == 0)] for mu, ma in zip(must, may)]


def _tables(dpa: DPA, letters):
    """CSR tables: targets T[(cl, q)] = {δ(q, σ) : σ in class cl} and their inverse
    I[(cl, t)] = {q : t in T[(cl, q)]}."""
    Q = dpa.n_states
    C = len(letters)
    t_rows = [np.unique(dpa.delta[:, letters[cl]], axis=1) if len(letters[cl]) else
              np.zeros((Q, 0), np.int32) for cl in range(C)]
    T_off = np.zeros(C * Q + 1, np.int64)
    T = []
    inv = [[] for _ in range(C * Q)]
    k = 0
    for cl in range(C):
        for q in range(Q):
            ts = np.unique(t_rows[cl][q])
            T.append(ts)
            T_off[k + 1] = T_off[k] + len(ts)
            for t in ts:
                inv[cl * Q + int(t)].append(q)
            k += 1
    I_off = np.zeros(C * Q + 1, np.int64)
    for r in range(C * Q):
        I_off[r + 1] = I_off[r] + len(inv[r])
    I = np.array([q for r in inv for q in r], np.int32)
    return (T_off, np.concatenate(T).astype(np.int32) if T else np.zeros(0, np.int32),
            I_off, I)


@njit(cache=True, parallel=True)
def _post_round(lo, hi, strides, npts, succ_off, succ, explicit, M, N, nodes, width, pre_next):
    """Mark pre_next[q, c′] for the successors c′ of every pair of the post nodes ``nodes``
    (codes q·N + c). Threads only ever write True: the races are benign."""
    n = lo.shape[1]
    for x in prange(len(nodes)):
        q = nodes[x] // N
        c = nodes[x] - q * N
        buf = np.empty(width, dtype=np.int64)
        cur = np.empty(n, dtype=np.int64)
        for j in range(M):
            tot = fill_succ(lo, hi, strides, npts, succ_off, succ, explicit, c * M + j, buf, cur)
            for s in range(tot):
                pre_next[q, buf[s]] = True


@njit(cache=True)
def _pre_round(nodes, N, Q, cls, T_off, T, post):
    """Post nodes (c, t) of the new pre nodes ``nodes`` (codes q·N + c) not yet in ``post``:
    marked, and returned as codes t·N + c."""
    out = np.empty(len(nodes) * Q, dtype=np.int64)
    k = 0
    for x in range(len(nodes)):
        q = nodes[x] // N
        c = nodes[x] - q * N
        r = cls[c] * Q + q
        for y in range(T_off[r], T_off[r + 1]):
            t = T[y]
            if not post[t, c]:
                post[t, c] = True
                out[k] = t * N + c
                k += 1
    return out[:k]


def _reachable(arrays, M, cls, T_off, T, Q, q0, width):
    """Forward closure from the pre nodes (c, q0) of every cell: (pre, post) masks (Q, N),
    breadth-first by rounds, each round's post nodes expanded in parallel."""
    lo, hi, strides, npts, succ_off, succ, explicit = arrays
    N = len(cls)
    pre = np.zeros((Q, N), bool)
    post = np.zeros((Q, N), bool)
    pre[q0] = True
    new_pre = np.flatnonzero(pre.ravel()).astype(np.int64)
    while len(new_pre):
        new_post = _pre_round(new_pre, N, Q, cls, T_off, T, post)
        nxt = np.zeros((Q, N), bool)
        if len(new_post):
            _post_round(lo, hi, strides, npts, succ_off, succ, explicit, M, N, new_post, width,
                        nxt)
        nxt &= ~pre
        pre |= nxt
        new_pre = np.flatnonzero(nxt.ravel()).astype(np.int64)
    return pre, post


@njit(cache=True)
def _slot_mask(slot_pair, enabled, M, post):
    """pair[q, s]: the pair in slot s is enabled and belongs to a product post node."""
    Q = post.shape[0]
    S = len(slot_pair)
    pair = np.zeros((Q, S), dtype=np.bool_)
    for s in range(S):
        if not enabled[s]:
            continue
        i = slot_pair[s] // M
        for q in range(Q):
            pair[q, s] = post[q, i]
    return pair


@njit(cache=True)
def _attract(player, closed, model, index, letters, G, A, choice, buf):
    """Grow (Apost, Apair, Apre) — initially the target, inside G — to ``player``'s attractor
    inside the sub-game G. For player 0 (the controller) ``choice[q, c]`` receives the input
    that made post node (c, q) join (a well-founded order: the pair joined before it).

    Pair nodes live in *slots*: on a uniform model the bucket order of the predecessor index
    (slot e is pair ``slot_pair[e]``), so that the scans of a cell's predecessor buckets read
    the pair arrays sequentially; on an explicit model slot = pair id.

    ``closed``: every environment node of G has all its successors in G (the full game and
    the environment-trap complements of environment attractors); the controller's counters
    then start at the successor counts without enumerating them.

    The arrays travel as tuples (numba unpacks them at compile time): ``model`` = (lo, hi,
    strides, npts, per, succ_off, succ, explicit, M); ``index`` = (b_off, key, wtab, cov, rad,
    maxw, glist, gcount, grouped, p_off, p_pred, slot_pair, pair_slot): the predecessor index
    and the slots; ``letters`` = (cls, T_off, T, I_off, I): the letter classes; ``G`` and ``A``
    = (post, pair, pre) masks of the sub-game and of the growing attractor."""
    lo, hi, strides, npts, per, succ_off, succ, explicit, M = model
    (b_off, key, wtab, cov, rad, maxw, glist, gcount, grouped, p_off, p_pred, slot_pair,
     pair_slot) = index
    cls, T_off, T, I_off, I = letters
    Gpost, Gpair, Gpre = G
    Apost, Apair, Apre = A
    Q, N = Gpost.shape
    S = Gpair.shape[1]
    n = lo.shape[1]
    cpost = np.full((Q, N), -1, dtype=np.int32)
    cpre = np.full((Q, N), -1, dtype=np.int32)
    cpair = np.full((Q, S), -1, dtype=np.int32)
    # queue codes: 3·id + layer (0 post: q·N + c, 1 pre: q·N + c, 2 pair: q·S + slot)
    cap = 2 * Q * N + Q * S + 1
    queue = np.empty(cap, dtype=np.int64)
    head = 0
    tail = 0
    for q in range(Q):
        for c in range(N):
            if Apost[q, c]:
                queue[tail] = 3 * (q * N + c)
                tail += 1
            if Apre[q, c]:
                queue[tail] = 3 * (q * N + c) + 1
                tail += 1
        for e in range(S):
            if Apair[q, e]:
                queue[tail] = 3 * (q * S + e) + 2
                tail += 1
    cc = np.empty(n, dtype=np.int64)
    sz = np.empty(n, dtype=np.int64)
    d = np.empty(n, dtype=np.int64)
    cur = np.empty(n, dtype=np.int64)
    while head < tail:
        code = queue[head]
        head += 1
        layer = code % 3
        node = code // 3
        if layer == 0:  # post (c, t) joined: the pre nodes (c, q) with t among their letters
            t = node // N
            c = node - t * N
            r = cls[c] * Q + t
            for k in range(I_off[r], I_off[r + 1]):
                q = I[k]
                if not Gpre[q, c] or Apre[q, c]:
                    continue
                join = player == 1
                if not join:
                    if cpre[q, c] < 0:
                        r2 = cls[c] * Q + q
                        if closed:
                            cnt = T_off[r2 + 1] - T_off[r2]
                        else:
                            cnt = 0
                            for k2 in range(T_off[r2], T_off[r2 + 1]):
                                if Gpost[T[k2], c]:
                                    cnt += 1
                        cpre[q, c] = cnt
                    cpre[q, c] -= 1
                    join = cpre[q, c] == 0
                if join:
                    Apre[q, c] = True
                    queue[tail] = 3 * (q * N + c) + 1
                    tail += 1
        elif layer == 1:  # pre (c, q) joined: the pairs (i, q, j) with c among their successors
            q = node // N
            c = node - q * N
            if explicit:
                tot = 1
            else:
                tot = _pred_setup(c, strides, npts, per, maxw, cc, sz)
            for t in range(tot):
                if explicit:
                    b, a0, ng = 0, 0, 1
                else:
                    b = _pred_bucket(t, cc, sz, strides, npts, per, d)
                    dix = _offset_code(d, rad, cov)
                    a0 = b_off[b]
                    ng = gcount[b] if grouped else b_off[b + 1] - a0
                for gi in range(ng):
                    if explicit:
                        e0, e1 = p_off[c], p_off[c + 1]
                    else:
                        e0 = glist[a0 + gi] if grouped else a0 + gi
                        if not _covers(key, wtab, cov, e0, d, dix):
                            continue
                        if grouped:
                            e1 = glist[a0 + gi + 1] if gi + 1 < ng else b_off[b + 1]
                        else:
                            e1 = e0 + 1
                    for x in range(e0, e1):
                        e = p_pred[x] if explicit else x
                        if not Gpair[q, e] or Apair[q, e]:
                            continue
                        join = player == 1
                        if not join:
                            if cpair[q, e] < 0:
                                if closed and explicit:
                                    cnt = succ_off[slot_pair[e] + 1] - succ_off[slot_pair[e]]
                                elif closed:
                                    cnt = 1
                                    for k in range(n):
                                        cnt *= wtab[key[e], k] + 1
                                else:
                                    m = fill_succ(lo, hi, strides, npts, succ_off, succ,
                                                  explicit, slot_pair[e], buf, cur)
                                    cnt = 0
                                    for s in range(m):
                                        if Gpre[q, buf[s]]:
                                            cnt += 1
                                cpair[q, e] = cnt
                            cpair[q, e] -= 1
                            join = cpair[q, e] == 0
                        if join:
                            Apair[q, e] = True
                            queue[tail] = 3 * (q * S + e) + 2
                            tail += 1
        else:  # pair (i, q, j) joined: its post node (i, q)
            q = node // S
            e = node - q * S
            p = slot_pair[e]
            i = p // M
            if not Gpost[q, i] or Apost[q, i]:
                continue
            join = player == 0
            if join:
                choice[q, i] = p - i * M
            else:
                if cpost[q, i] < 0:
                    cnt = 0
                    for j in range(M):
                        s2 = pair_slot[i * M + j]
                        if s2 >= 0 and Gpair[q, s2]:
                            cnt += 1
                    cpost[q, i] = cnt
                cpost[q, i] -= 1
                join = cpost[q, i] == 0
            if join:
                Apost[q, i] = True
                queue[tail] = 3 * (q * N + i)
                tail += 1
    return Apost, Apair, Apre


@dataclass
class _Sub:
    """A sub-game: masks over the three layers."""

    post: np.ndarray
    pair: np.ndarray
    pre: np.ndarray
    closed: bool = False  # every environment node keeps all its successors inside

    def minus(self, o, closed=False):
        """self \\ o; ``closed`` when o is an environment attractor of a closed self."""
        return _Sub(self.post & ~o.post, self.pair & ~o.pair, self.pre & ~o.pre,
                    closed and self.closed)

    def union(self, o):
        return _Sub(self.post | o.post, self.pair | o.pair, self.pre | o.pre)

    def empty(self):
        return not (self.post.any() or self.pre.any() or self.pair.any())

    @classmethod
    def none(cls, like):
        return cls(np.zeros_like(like.post), np.zeros_like(like.pair), np.zeros_like(like.pre))


@dataclass
class ProductResult:
    """``win_pre`` / ``win_post`` (Q, N): nodes won by the controller; ``choice`` (Q, N): its
    input at won post nodes (-1 elsewhere); sizes and statistics."""

    win_pre: np.ndarray
    win_post: np.ndarray
    choice: np.ndarray
    stats: dict = field(default_factory=dict)


class ProductGame:
    """The product of ``model`` with ``dpa`` under the cell letters of ``inner``/``outer``."""

    def __init__(self, model, dpa: DPA, inner: dict, outer: dict, pipe_letters=None):
        t0 = time.perf_counter()
        self.model, self.dpa = model, dpa
        N, M = model.n_cells, model.n_inputs
        self.N, self.M, self.Q = N, M, dpa.n_states
        self.cls, self.must, self.may = letter_classes(dpa.atoms, inner, outer, N)
        self.letters = class_letters(self.must, self.may, dpa.n_letters)
        self.T_off, self.T, self.I_off, self.I = _tables(dpa, self.letters)
        self.arrays = model_arrays(model)
        lo, hi, strides, npts, succ_off, succ, explicit = self.arrays
        self.explicit = bool(explicit)
        idx = predecessor_index(model)
        P = N * M
        if self.explicit:
            self.bucket = (np.zeros(1, np.int64), np.zeros(1, np.int16),
                           np.zeros((1, 1), np.int64), np.zeros((0, 1), np.bool_),
                           np.ones(1, np.int64), np.ones(1, np.int64),
                           np.zeros(1, np.int32), np.zeros(1, np.int32), False)
            self.pred = (idx.pred_off, idx.pred)
            self.per = np.zeros(1, np.bool_)
            self.slot_pair = np.arange(P, dtype=np.int64)
            self.pair_slot = np.where(np.diff(succ_off) > 0, np.arange(P), -1).astype(np.int64)
        else:
            if not isinstance(idx, PredIndex):
                raise UnsupportedFormula("the automaton route does not run on a tiled "
                                         "abstraction yet: raise --max-memory (or drop "
                                         "[execution] tile_cells)")
            off, gcount = global_buckets(idx, N)
            self.bucket = (off, idx.key, idx.wtab, idx.cov, idx.rad, idx.maxw, idx.glist, gcount,
                           idx.grouped)
            self.pred = (np.zeros(2, np.int64), np.zeros(1, np.int32))
            self.per = model.grid.periodic_mask
            self.slot_pair = idx.order.astype(np.int64)
            self.pair_slot = np.full(P, -1, np.int64)
            self.pair_slot[self.slot_pair] = np.arange(len(self.slot_pair))
        self.buf = np.empty(max_successors(model, idx), np.int64)
        pre, post = _reachable(self.arrays, M, self.cls, self.T_off, self.T, self.Q,
                               dpa.initial, len(self.buf))
        enabled = (np.diff(succ_off) > 0) if self.explicit else np.ones(len(self.slot_pair), bool)
        pair = _slot_mask(self.slot_pair, enabled, M, post)
        vc, vok = veto_tables(dpa, pipe_letters)
        if len(vc):  # the letters between samples: a pair only where they are steady
            c = vc[self.slot_pair]
            pair &= (c >= 0)[None, :] & vok[np.maximum(c, 0)].T
        self.full = _Sub(post, pair, pre, True)  # closed under successors
        self.priority = dpa.priority.astype(np.int64)
        self.build_s = time.perf_counter() - t0

    def dense(self, pair) -> np.ndarray:
        """A pair mask in slot order → (Q, N, M) in cell and input order."""
        out = np.zeros((self.Q, self.N * self.M), bool)
        out[:, self.slot_pair] = pair
        return out.reshape(self.Q, self.N, self.M)

    # ------------------------------------------------------------------ attractors
    def attract(self, player, G: _Sub, target: _Sub, choice) -> _Sub:
        lo, hi, strides, npts, succ_off, succ, explicit = self.arrays
        A = _Sub(target.post & G.post, target.pair & G.pair, target.pre & G.pre)
        model = (lo, hi, strides, npts, self.per, succ_off, succ, explicit, self.M)
        index = (*self.bucket, *self.pred, self.slot_pair, self.pair_slot)
        letters = (self.cls, self.T_off, self.T, self.I_off, self.I)
        a, b, c = _attract(player, G.closed, model, index, letters, (G.post, G.pair, G.pre),
                           (A.post.copy(), A.pair.copy(), A.pre.copy()), choice, self.buf)
        self.n_attractors += 1
        return _Sub(a, b, c)

    # ------------------------------------------------------------------ Zielonka
    def _zielonka(self, G: _Sub, choice, depth):
        W = [_Sub.none(G), _Sub.none(G)]
        while G.post.any():
            qs = np.flatnonzero(G.post.any(axis=1))
            d = int(self.priority[qs].max())
            i = d % 2
            top = _Sub(G.post & (self.priority == d)[:, None], np.zeros_like(G.pair),
                       np.zeros_like(G.pre))
            A = self.attract(i, G, top, choice)
            sub = G.minus(A, closed=i == 1)
            Wsub = self._zielonka(sub, choice, depth + 1)
            opp = Wsub[1 - i]
            if opp.empty():
                if i == 0:  # top-priority controller nodes: any input that stays in G
                    tp = top.post
                    anyj = np.argmax(self.dense(G.pair), axis=2).astype(np.int32)
                    choice[tp] = anyj[tp]
                W[i] = W[i].union(G)
                return W
            B = self.attract(1 - i, G, opp, choice)
            W[1 - i] = W[1 - i].union(B)
            G = G.minus(B, closed=i == 0)
        if not G.empty():
            raise AssertionError("product game: a sub-game without post nodes is not empty")
        return W

    def solve(self) -> ProductResult:
        """Post nodes whose automaton state accepts every continuation are won outright (no
        input needed, ``choice`` −1: like a reached goal), with the controller's attractor to
        them; on the rest, post nodes without an enabled input lose, with the environment's
        attractor to them; Zielonka solves what remains. Both removals are attractors, so
        the winning regions are those of the whole game."""
        t0 = time.perf_counter()
        self.n_attractors = 0
        choice = np.full((self.Q, self.N), -1, np.int32)
        G = self.full
        if self.Q > 1 and len(np.unique(self.priority)) > MAX_PRIORITIES:
            raise ResourceLimit(f"the automaton has {len(np.unique(self.priority))} priorities; "
                                f"the parity game solver takes at most {MAX_PRIORITIES}")
        univ = self.dpa.verdicts() == 1
        sure = _Sub(G.post & univ[:, None], np.zeros_like(G.pair), np.zeros_like(G.pre))
        won = self.attract(0, G, sure, choice) if sure.post.any() else _Sub.none(G)
        choice[sure.post] = -1
        G = G.minus(won, closed=False) if sure.post.any() else G
        dead = G.post & ~self.dense(G.pair).any(axis=2)
        lost = self.attract(1, G, _Sub(dead, np.zeros_like(G.pair), np.zeros_like(G.pre)),
                            choice)
        W0 = self._zielonka(G.minus(lost, closed=True), choice, 0)[0].union(won)
        choice[~W0.post] = -1
        G = self.full
        pri = np.unique(self.priority[np.flatnonzero(G.post.any(axis=1))])
        stats = {"automaton_states": self.Q, "letter_classes": len(self.letters),
                 "product_post_nodes": int(G.post.sum()), "product_pre_nodes": int(G.pre.sum()),
                 "product_pairs": int(G.pair.sum()), "priorities": int(len(pri)),
                 "attractors": self.n_attractors, "build_s": round(self.build_s, 6),
                 "solve_s": round(time.perf_counter() - t0, 6)}
        return ProductResult(W0.pre, W0.post, choice, stats)


def solve_product(model, dpa: DPA, inner: dict, outer: dict) -> ProductResult:
    """Solve the parity game of ``model`` × ``dpa`` (see the module docstring)."""
    return ProductGame(model, dpa, inner, outer).solve()
