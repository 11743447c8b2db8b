"""Deterministic parity automata over the letters of a formula's atoms.

A :class:`DPA` reads words over the alphabet 2^AP, AP = ``atoms`` (set names). Letter
index ``s`` (0 ≤ s < 2^|AP|) is the valuation in which atom ``atoms[k]`` holds iff bit k of
``s`` is set. The automaton is complete and deterministic: ``delta[q, s]`` is the state after
reading letter s in state q. Acceptance is **state-based max-even parity**, the convention of
:mod:`dqverify.games.parity`: a run q_0 q_1 q_2 … (q_{k+1} = delta[q_k, w_k]) is accepting iff
the largest ``priority`` seen infinitely often among q_1 q_2 … is even. ``initial`` is q_0,
the state before the first letter; the priority of q_0 itself never matters (it occurs once).

Produced by :func:`dqverify.games.automata.translate` (from LTL) and
:func:`dqverify.io.hoa.read_hoa` (from a file); consumed by the product games of
:mod:`dqverify.games.product` and stored in automaton controllers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DPA", "MAX_ATOMS", "MAX_STATES", "MAX_STEADY_NODES", "steady_nodes", "steady_pairs",
           "mask_letters", "simulation_preorder", "dominance_rank"]

#: most atoms of an automaton (letters are enumerated: 2^MAX_ATOMS of them)
MAX_ATOMS = 12
#: most states of an automaton used for synthesis
MAX_STATES = 4096


@dataclass(frozen=True, eq=False)
class DPA:
    atoms: tuple  # (A,) str
    delta: np.ndarray  # (Q, 2**A) int32
    priority: np.ndarray  # (Q,) int32, >= 0
    initial: int = 0
    names: tuple = ()  # optional state descriptions (e.g. the formula a state stands for)

    def __post_init__(self):
        A = len(self.atoms)
        d = np.asarray(self.delta)
        p = np.asarray(self.priority)
        if A > MAX_ATOMS:
            raise ValueError(f"an automaton has at most {MAX_ATOMS} atoms, got {A}")
        if len(set(self.atoms)) != A:
            raise ValueError(f"repeated atoms {list(self.atoms)}")
        if d.ndim != 2 or d.shape[1] != 2 ** A or d.shape[0] < 1:
            raise ValueError(f"delta must have shape (Q, {2 ** A}), got {d.shape}")
        Q = d.shape[0]
        if d.size and (d.min() < 0 or d.max() >= Q):
            raise ValueError("delta names a state outside 0..Q-1")
        if p.shape != (Q,) or (Q and p.min() < 0):
            raise ValueError(f"priority must be {Q} non-negative integers")
        if not 0 <= int(self.initial) < Q:
            raise ValueError(f"initial state {self.initial} outside 0..{Q - 1}")
        object.__setattr__(self, "delta", np.ascontiguousarray(d, dtype=np.int32))
        object.__setattr__(self, "priority", np.ascontiguousarray(p, dtype=np.int32))
        object.__setattr__(self, "atoms", tuple(self.atoms))
        object.__setattr__(self, "initial", int(self.initial))

    @property
    def n_states(self) -> int:
        return int(self.delta.shape[0])

    @property
    def n_letters(self) -> int:
        return int(self.delta.shape[1])

    def letter(self, valuation: dict) -> int:
        """The letter index of ``{atom: bool}`` (atoms missing from the dict are false)."""
        s = 0
        for k, a in enumerate(self.atoms):
            if valuation.get(a, False):
                s |= 1 << k
        return s

    def run(self, letters) -> np.ndarray:
        """States q_1 … q_n after reading the letter indices ``letters``."""
        q = self.initial
        out = np.empty(len(letters), np.int32)
        for i, s in enumerate(letters):
            q = int(self.delta[q, s])
            out[i] = q
        return out

    def accepts_lasso(self, prefix, loop) -> bool:
        """Whether ``prefix · loop^ω`` (lists of letter indices, ``loop`` non-empty) is
        accepted: run the prefix, then the loop until a loop-start state repeats, and take the
        largest priority on the repeating part."""
        if not len(loop):
            raise ValueError("the loop of a lasso word must not be empty")
        q = self.initial
        for s in prefix:
            q = int(self.delta[q, s])
        seen = {}
        pri = []
        while q not in seen:
            seen[q] = len(pri)
            best = -1
            for s in loop:
                q = int(self.delta[q, s])
                best = max(best, int(self.priority[q]))
            pri.append(best)
        return max(pri[seen[q]:]) % 2 == 0

    def reachable(self) -> np.ndarray:
        """Mask of the states reachable from ``initial``."""
        seen = np.zeros(self.n_states, bool)
        seen[self.initial] = True
        stack = [self.initial]
        while stack:
            q = stack.pop()
            for t in np.unique(self.delta[q]):
                if not seen[t]:
                    seen[t] = True
                    stack.append(int(t))
        return seen

    def fatal_letters(self) -> np.ndarray:
        """Mask of the letters that decide the formula false wherever they are read: from every
        reachable state that still accepts some word, reading the letter leads to a state that
        accepts none. For a formula these are the valuations that violate its invariant part
        (``G !(O1 | O2)``: every letter with O1 or O2); the closed-loop simulation checks them
        between samples, where the automaton itself reads nothing (a point of the real flow
        with such a letter violates every sampled word that would contain it)."""
        v = self.verdicts()
        live = self.reachable() & (v >= 0)
        if not live.any():
            return np.ones(self.n_letters, bool)
        return np.all(v[self.delta[live]] < 0, axis=0)

    def letters_of(self, inside: dict, rows: int) -> np.ndarray:
        """Letter indices of ``rows`` points given ``{atom: bool array}`` (atoms missing from
        the dict are false): the vector form of :meth:`letter`."""
        out = np.zeros(rows, np.int64)
        for k, a in enumerate(self.atoms):
            if a in inside:
                out |= np.asarray(inside[a], bool).astype(np.int64) << k
        return out

    def verdicts(self) -> np.ndarray:
        """Per state: +1 when every word is accepted from it (a finite prefix reaching it
        decides the formula true), -1 when none is (decided false), 0 otherwise.

        A state accepts some word iff it reaches a cycle whose largest priority is even: for
        each even p, a strongly connected component of the states of priority ≤ p that has a
        cycle and a state of priority p. Universality is emptiness of the complement
        (priorities + 1). Computed once per automaton (several stages ask)."""
        cached = self.__dict__.get("_verdicts")
        if cached is not None:
            return cached
        import networkx as nx
        g = nx.DiGraph()
        g.add_nodes_from(range(self.n_states))
        for q in range(self.n_states):
            g.add_edges_from((q, int(t)) for t in np.unique(self.delta[q]))

        def nonempty(pri):
            good = set()
            for p in sorted(set(int(x) for x in pri if x % 2 == 0)):
                sub = g.subgraph([q for q in range(self.n_states) if pri[q] <= p])
                for comp in nx.strongly_connected_components(sub):
                    cyc = len(comp) > 1 or any(sub.has_edge(q, q) for q in comp)
                    if cyc and any(pri[q] == p for q in comp):
                        good |= comp
            ok = np.zeros(self.n_states, bool)
            for q in good:
                ok[q] = True
                ok[list(nx.ancestors(g, q))] = True
            return ok

        some = nonempty(self.priority)
        some_not = nonempty(self.priority + 1)
        out = np.where(~some, -1, np.where(~some_not, 1, 0)).astype(np.int8)
        out.flags.writeable = False
        object.__setattr__(self, "_verdicts", out)  # frozen dataclass: a private cache
        return out


def mask_letters(mask) -> np.ndarray:
    """The letters (bit indices) of a 64-bit letter mask."""
    m = int(mask)
    return np.array([s for s in range(64) if m >> s & 1], np.int64)


#: most (state, best priority, largest odd priority) nodes of the search behind
#: :func:`steady_pairs`
MAX_STEADY_NODES = 4096


def dominance_rank(priority) -> np.ndarray:
    """The order of priorities by how good they are for acceptance (max-even parity): every
    even priority above every odd one, larger evens better, smaller odds better. A run whose
    priorities dominate another's position by position is accepting if the other is."""
    p = np.asarray(priority, np.int64)
    return np.where(p % 2 == 0, p + 1, -p)


def simulation_preorder(dpa: DPA) -> np.ndarray:
    """(Q, Q) bool ``R[t, s]``: s simulates t — the greatest relation in which s's priority
    dominates t's (:func:`dominance_rank`) and every letter leads to related states. Runs of s
    and t on any word then stay related, so s accepts every word t accepts."""
    rank = dominance_rank(dpa.priority)
    R = rank[None, :] >= rank[:, None]
    d = dpa.delta
    while True:
        nxt = R.copy()
        for a in range(dpa.n_letters):
            nxt &= R[np.ix_(d[:, a], d[:, a])]
        if (nxt == R).all():
            return R
        R = nxt


def steady_nodes(dpa: DPA) -> int:
    """The nodes :func:`steady_pairs` searches: (state, best priority passed, largest odd
    priority passed)."""
    pr = np.unique(dpa.priority)
    return dpa.n_states * (len(pr) + 1) * (int(np.sum(pr % 2 == 1)) + 1)


def steady_pairs(dpa: DPA, shown, landing) -> np.ndarray:
    """(K, Q) bool: for each class k of pairs — ``shown[k]``, the letters its flow pipe may
    show over the period (a 64-bit mask, :func:`dqverify.games.formula.box_letters`), and
    ``landing[k]``, those of its box at τ — and each automaton state q the automaton is in
    after the sample's letter (the controller's memory), whether the letters between samples
    are *steady*.

    Between two samples the flow shows a finite sequence of letter changes ℓ₁ … ℓ_m, each in
    ``shown``, the last the next sample's letter σ ∈ ``landing`` (m = 1 and ℓ₁ = σ when nothing
    changes: the sample's letter read again, as the sampled word does). Read from q it passes
    y₁ … y_m. With t = δ(q, σ) the sampled run's next state, R the simulation preorder
    (:func:`simulation_preorder`) and R′(t, s) ⇔ R(δ(t, a), δ(s, a)) for every letter a,
    steady means that for every σ and every such path:

    * (A) R′(t, y_m): from the next letter on, the path's end simulates t;
    * (B) some y_i has a priority that dominates t's;
    * (C) every odd priority among the y_i is at most max(priority(q), priority(t)).

    Then, by induction over the samples, the flow's automaton state R′-simulates the
    controller's at every sample, and each of the flow's states dominates the matching state
    of a path from the controller's; the largest priority the flow's run sees infinitely often
    is even whenever the sampled run's is (docs/soundness.md, "Letters between samples"). The
    paths are searched over (state, best priority passed, largest odd priority passed) nodes,
    at most :data:`MAX_STEADY_NODES` (ValueError beyond)."""
    shown = np.atleast_1d(np.asarray(shown, np.uint64))
    landing = np.atleast_1d(np.asarray(landing, np.uint64))
    Q, A = dpa.n_states, dpa.n_letters
    d = dpa.delta
    pr = dpa.priority.astype(np.int64)
    rank = dominance_rank(pr)
    ranks = np.unique(rank)  # level b: ranks[b - 1] the best passed (0: none yet)
    odds = np.unique(pr[pr % 2 == 1])  # level o: odds[o - 1] the largest odd passed
    Vb, Vo = len(ranks) + 1, len(odds) + 1
    N = Q * Vb * Vo
    if N > MAX_STEADY_NODES:
        raise ValueError(f"{N} search nodes, more than {MAX_STEADY_NODES}")
    bl = np.searchsorted(ranks, rank) + 1  # each state's rank level
    ol = np.where(pr % 2 == 1, np.searchsorted(odds, pr) + 1, 0)  # its odd level (0: even)
    R = simulation_preorder(dpa)
    R1 = np.ones((Q, Q), bool)  # R′
    for a in range(A):
        R1 &= R[np.ix_(d[:, a], d[:, a])]
    nodes = np.arange(N)
    ns, nb, no = nodes // (Vb * Vo), (nodes // Vo) % Vb, nodes % Vo
    start = np.zeros((Q, N), bool)
    start[np.arange(Q), np.arange(Q) * Vb * Vo] = True  # (q, none, none)

    def after(a):  # per node: the node after letter a
        t = d[ns, a]
        return (t * Vb + np.maximum(nb, bl[t])) * Vo + np.maximum(no, ol[t])

    def step(a):
        m = np.zeros((N, N), np.int32)
        m[nodes, after(a)] = 1
        return m
    top_odd = np.concatenate([[-1], odds])  # the odd value of each odd level
    top_rank = np.concatenate([[np.iinfo(np.int64).min], ranks])
    out = np.zeros((len(shown), Q), bool)
    for k in range(len(shown)):
        L, Lam = mask_letters(shown[k]), mask_letters(landing[k])
        L, Lam = L[L < A].tolist(), Lam[Lam < A].tolist()
        steps = {a: step(a) for a in L}
        Rn = start.copy()  # Rn[q, node]: a word over L leads q to the node
        while True:
            nxt = Rn.copy()
            for a in L:
                nxt |= (Rn.astype(np.int32) @ steps[a]) > 0
            if (nxt == Rn).all():
                break
            Rn = nxt
        Ri = Rn.astype(np.int32)
        ok = np.ones(Q, bool)
        for sg in Lam:
            before = start.copy()  # the paths' nodes before the final σ
            for a in L:
                if a != sg:
                    before |= (Ri @ steps[a]) > 0
            end = after(sg)  # per node: the node after σ
            es, eb, eo = end // (Vb * Vo), (end // Vo) % Vb, end % Vo
            t = d[:, sg]
            good = (R1[t[:, None], es[None, :]]  # (A)
                    & (top_rank[eb][None, :] >= rank[t][:, None])  # (B)
                    & (top_odd[eo][None, :] <= np.maximum(pr, pr[t])[:, None]))  # (C)
            ok &= np.all(~before | good, axis=1)
        out[k] = ok
    return out


def _one_hot(targets, Q) -> np.ndarray:
    """(Q, Q) int32: row s has a 1 in column targets[s]."""
    m = np.zeros((Q, Q), np.int32)
    m[np.arange(Q), targets] = 1
    return m
