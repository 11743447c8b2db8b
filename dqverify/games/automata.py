"""LTL → deterministic parity automata, written in the project (no external translator).

The route, each step language preserving:

1. **Negation normal form** with simplification (:class:`_Formulas`): formulas are hash-consed
   into integer ids; ``F p = true U p``, ``G p = false R p``; constants are folded,
   conjunctions and disjunctions flattened and deduplicated, ``a & !a = false``, ``F F p = F p``,
   ``G G p = G p``, ``X true = true``.
2. **Tableau → transition-based generalized Büchi automaton (TGBA)**, the on-the-fly expansion
   of Gerth–Peled–Vardi–Wolper in Couvreur's transition-based form: a state is a set S of NNF
   formulas (their conjunction); expanding S for a letter gives moves (next set, marks) where
   ``p U q`` either holds now through ``q`` or is *postponed* (``p`` now, ``p U q`` next) and
   ``p R q`` either ends (``p`` and ``q``) or continues (``q`` now, ``p R q`` next). A move
   carries the mark of every until it does not postpone; a run is accepting iff every until
   mark occurs infinitely often. The language of state S is exactly the words satisfying ∧S.
   *Move reduction*: for each letter, a move m₂ = (next₂, marks₂) is dropped when another
   move m₁ on the same letter has next₁ ⊆ next₂ and marks₁ ⊇ marks₂. Expanding a subset of
   obligations is a sub-derivation of expanding the whole set, so the state next₁ simulates
   next₂ step by step with at least the same marks; any run through m₂ is matched, step by
   step, by a run of the reduced automaton through m₁ whose marks dominate at every step, so
   an accepting run stays accepting (also when the replacement is needed infinitely often).
3. **Degeneralization** to a transition-based Büchi automaton (TBA) with the usual counter over
   the k marks (a transition is accepting when the counter wraps).
4. **Determinization**: when the TBA is already deterministic (one move per letter; common after
   subsumption, e.g. ``G F a & G F b``) it *is* a deterministic Büchi automaton; otherwise
   **Safra–Piterman** trees (:func:`_safra`): ordered trees of nodes labelled by sets of TBA
   states, nodes indexed by age with compact renaming (Piterman 2007). One step on a letter:
   every node spawns a youngest child with the states reached through accepting transitions;
   labels move to their successors; a state stays only in the oldest branch (horizontal
   merge); empty nodes go; a node whose children cover its label loses them and is *green*
   (vertical merge); indices are compacted. With e the least index of a green node and f the
   least index of a removed (old) node, the transition has min-parity priority 2e if e < f,
   2f − 1 if f ≤ e, and an odd neutral priority otherwise. The word is accepted by the TBA iff
   the least priority seen infinitely often is even.
5. **State-based max-even parity** (:class:`~dqverify.games.dpa.DPA`): a DPA state is (tree,
   priority of the transition that entered it); priorities are mapped p ↦ C − p (C even), which
   turns min into max and keeps parities; then Moore minimization (partition refinement on
   priority and successors, which preserves the language of every state) and priority
   compression.

Correctness is tested, not assumed: ``tests/test_automata.py`` checks on random formulas that
the DPA accepts a lasso word iff the independent evaluator ``tests/oracles/ltl_lasso.py`` says
the formula holds on it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import ResourceLimit, UnsupportedFormula
from . import formula as F
from .dpa import DPA, MAX_ATOMS, MAX_STATES

__all__ = ["translate", "task_of", "TranslationStats", "MAX_TABLEAU_STATES",
           "MAX_SAFRA_STATES"]

#: most TGBA states of the tableau
MAX_TABLEAU_STATES = 20_000
#: most (tree, priority) states explored by determinization
MAX_SAFRA_STATES = 20_000

_T, _F, _AP, _AND, _OR, _X, _U, _R = range(8)


class _Formulas:
    """Hash-consed NNF formulas: an id per distinct (op, args)."""

    def __init__(self, atoms):
        self.atoms = tuple(atoms)
        self.index = {a: k for k, a in enumerate(self.atoms)}
        self.nodes = []  # id -> (op, a, b)
        self.ids = {}
        self.TRUE = self._mk((_T, None, None))
        self.FALSE = self._mk((_F, None, None))

    def _mk(self, key):
        i = self.ids.get(key)
        if i is None:
            i = len(self.nodes)
            self.nodes.append(key)
            self.ids[key] = i
        return i

    def op(self, i):
        return self.nodes[i][0]

    def ap(self, k, positive):
        return self._mk((_AP, k, bool(positive)))

    def conj(self, parts, op=_AND):
        unit, zero = (self.TRUE, self.FALSE) if op == _AND else (self.FALSE, self.TRUE)
        flat = set()
        for p in parts:
            if p == zero:
                return zero
            if p == unit:
                continue
            if self.op(p) == op:
                flat.update(self.nodes[p][1])
            else:
                flat.add(p)
        if op == _OR:  # p | F p = F p
            flat -= {p for p in flat if self.until(self.TRUE, p) in flat and
                     self.until(self.TRUE, p) != p}
        else:  # p & G p = G p
            flat -= {p for p in flat if self.release(self.FALSE, p) in flat and
                     self.release(self.FALSE, p) != p}
        lits = {}
        for p in flat:
            if self.op(p) == _AP:
                _, k, pos = self.nodes[p]
                if lits.setdefault(k, pos) != pos:
                    return zero  # a & !a, a | !a
        if not flat:
            return unit
        if len(flat) == 1:
            return next(iter(flat))
        return self._mk((op, frozenset(flat), None))

    def disj(self, parts):
        return self.conj(parts, _OR)

    def nxt(self, a):
        if a in (self.TRUE, self.FALSE):
            return a
        return self._mk((_X, a, None))

    def until(self, a, b):
        if b in (self.TRUE, self.FALSE) or a == self.FALSE:
            return b  # p U true = true, p U false = false, false U q = q
        if a == b:
            return b
        if a == self.TRUE and self.op(b) == _U and self.nodes[b][1] == self.TRUE:
            return b  # F F q = F q
        return self._mk((_U, a, b))

    def release(self, a, b):
        if b in (self.TRUE, self.FALSE) or a == self.TRUE:
            return b  # p R true = true, p R false = false, true R q = q
        if a == b:
            return b
        if a == self.FALSE and self.op(b) == _R and self.nodes[b][1] == self.FALSE:
            return b  # G G q = G q
        return self._mk((_R, a, b))

    def from_ast(self, f):
        """NNF of the formula AST (iterative: no Python recursion on deep formulas)."""
        out = {}
        stack = [(f, False, False)]
        while stack:
            node, neg, ready = stack.pop()
            key = (id(node), neg)
            if key in out:
                continue
            kids = self._children(node, neg)
            if not ready and kids:
                stack.append((node, neg, True))
                stack.extend((c, n, False) for c, n in kids if (id(c), n) not in out)
                continue
            out[key] = self._build(node, neg, [out[(id(c), n)] for c, n in kids])
        return out[(id(f), False)]

    @staticmethod
    def _children(node, neg):
        if isinstance(node, (F.Atom, F.Const)):
            return []
        if isinstance(node, F.Not):
            return [(node.arg, not neg)]
        if isinstance(node, (F.Next, F.Eventually, F.Always)):
            return [(node.arg, neg)]
        if isinstance(node, (F.And, F.Or, F.Until, F.Release)):
            return [(node.left, neg), (node.right, neg)]
        if isinstance(node, F.Implies):
            return [(node.left, not neg), (node.right, neg)]
        if isinstance(node, F.Iff):
            return [(node.left, False), (node.right, False), (node.left, True),
                    (node.right, True)]
        raise UnsupportedFormula(f"unknown formula node {node!r}")

    def _build(self, node, neg, k):
        if isinstance(node, F.Const):
            return self.FALSE if node.value == neg else self.TRUE
        if isinstance(node, F.Atom):
            if node.name not in self.index:
                raise UnsupportedFormula(f"atom {node.name!r} is not among {list(self.atoms)}")
            return self.ap(self.index[node.name], not neg)
        if isinstance(node, F.Not):
            return k[0]
        if isinstance(node, F.Next):
            return self.nxt(k[0])
        if isinstance(node, F.Eventually):
            return self.release(self.FALSE, k[0]) if neg else self.until(self.TRUE, k[0])
        if isinstance(node, F.Always):
            return self.until(self.TRUE, k[0]) if neg else self.release(self.FALSE, k[0])
        if isinstance(node, F.And):
            return self.disj(k) if neg else self.conj(k)
        if isinstance(node, F.Or):
            return self.conj(k) if neg else self.disj(k)
        if isinstance(node, F.Until):
            return self.release(k[0], k[1]) if neg else self.until(k[0], k[1])
        if isinstance(node, F.Release):
            return self.until(k[0], k[1]) if neg else self.release(k[0], k[1])
        if isinstance(node, F.Implies):  # !l | r, negated l & !r
            return self.conj([k[0], k[1]]) if neg else self.disj([k[0], k[1]])
        if isinstance(node, F.Iff):  # k = [l, r, !l, !r]
            if neg:
                return self.disj([self.conj([k[0], k[3]]), self.conj([k[2], k[1]])])
            return self.disj([self.conj([k[0], k[1]]), self.conj([k[2], k[3]])])
        raise UnsupportedFormula(f"unknown formula node {node!r}")

    def untils(self, root):
        """The until subformulas reachable from ``root``, in a fixed order."""
        seen, order, stack = set(), [], [root]
        while stack:
            i = stack.pop()
            if i in seen:
                continue
            seen.add(i)
            op, a, b = self.nodes[i]
            if op == _U:
                order.append(i)
            if op in (_AND, _OR):
                stack.extend(a)
            elif op == _X:
                stack.append(a)
            elif op in (_U, _R):
                stack.extend((a, b))
        return sorted(order)

    def text(self, i):
        op, a, b = self.nodes[i]
        if op == _T:
            return "true"
        if op == _F:
            return "false"
        if op == _AP:
            return ("" if b else "!") + self.atoms[a]
        if op in (_AND, _OR):
            j = " & " if op == _AND else " | "
            return "(" + j.join(sorted(self.text(p) for p in a)) + ")"
        if op == _X:
            return f"X {self.text(a)}"
        return f"({self.text(a)} {'U' if op == _U else 'R'} {self.text(b)})"


def _expand(fs, state, uidx):
    """Moves of the TGBA state ``state`` (frozenset of formula ids): a list of
    (pos, neg, next, postponed) with pos/neg atom bitmasks, next a frozenset, postponed a
    bitmask over the until indices ``uidx``."""
    nodes = fs.nodes
    out = []
    # branch: (todo list, done set, pos, neg, next set, postponed)
    stack = [(list(state), set(), 0, 0, frozenset(), 0)]
    while stack:
        todo, done, pos, neg, nx, post = stack.pop()
        dead = False
        while todo:
            i = todo.pop()
            if i in done:
                continue
            done.add(i)
            op, a, b = nodes[i]
            if op == _T:
                continue
            if op == _F:
                dead = True
                break
            if op == _AP:
                bit = 1 << a
                if b:
                    if neg & bit:
                        dead = True
                        break
                    pos |= bit
                else:
                    if pos & bit:
                        dead = True
                        break
                    neg |= bit
            elif op == _AND:
                todo.extend(a)
            elif op == _OR:
                alts = sorted(a)
                for alt in alts[1:]:
                    stack.append((todo + [alt], set(done), pos, neg, nx, post))
                todo.append(alts[0])
            elif op == _X:
                nx = nx | {a}
            elif op == _U:  # q now, or p now and p U q next (postponed)
                stack.append((todo + [a], set(done), pos, neg, nx | {i}, post | (1 << uidx[i])))
                todo.append(b)
            else:  # _R: p & q now, or q now and p R q next
                stack.append((todo + [b], set(done), pos, neg, nx | {i}, post))
                todo.extend((a, b))
        if not dead:
            out.append((pos, neg, nx, post))
    return out


@dataclass
class TranslationStats:
    """Sizes of the intermediate automata and the time taken."""

    tableau_states: int = 0
    marks: int = 0
    buchi_states: int = 0
    deterministic_buchi: bool = False
    safra_states: int = 0
    dpa_states: int = 0
    priorities: int = 0
    seconds: float = 0.0


def _tgba(fs, root, n_letters):
    """Explicit TGBA: states (frozensets), and per state and letter the subsumption-reduced
    list of (next state id, mark bitmask)."""
    untils = fs.untils(root)
    uidx = {u: k for k, u in enumerate(untils)}
    full = (1 << len(untils)) - 1
    init = frozenset([root])
    ids = {init: 0}
    states = [init]
    trans = []
    letters = np.arange(n_letters)
    k = 0
    while k < len(states):
        S = states[k]
        k += 1
        moves = _expand(fs, S, uidx)
        per_letter = [[] for _ in range(n_letters)]
        for pos, neg, nx, post in moves:
            ok = letters[((letters & pos) == pos) & ((letters & neg) == 0)]
            for s in ok:
                per_letter[s].append((nx, full & ~post))
        row = []
        for s in range(n_letters):
            cand = set(per_letter[s])
            keep = [(nx, mk) for nx, mk in cand  # drop moves simulated by another one
                    if not any(o <= nx and (om & mk) == mk and (o, om) != (nx, mk)
                               for o, om in cand)]
            lst = []
            for nx, mk in sorted(keep, key=lambda z: (len(z[0]), sorted(z[0]), z[1])):
                t = ids.get(nx)
                if t is None:
                    t = ids[nx] = len(states)
                    states.append(nx)
                    if len(states) > MAX_TABLEAU_STATES:
                        raise ResourceLimit(f"the formula's tableau exceeds "
                                            f"{MAX_TABLEAU_STATES} states")
                lst.append((t, mk))
            row.append(lst)
        trans.append(row)
    return states, trans, len(untils)


def _degeneralize(trans, k, n_letters):
    """TGBA with k marks → TBA: per state and letter a list of (target, accepting)."""
    if k <= 1:
        full = (1 << k) - 1
        return [[[(t, (mk & full) == full) for t, mk in row[s]] for s in range(n_letters)]
                for row in trans]
    ids = {(0, 0): 0}
    order = [(0, 0)]
    out = []
    i = 0
    while i < len(order):
        q, c = order[i]
        i += 1
        row = []
        for s in range(n_letters):
            lst = []
            for t, mk in trans[q][s]:
                j = c
                while j < k and (mk >> j) & 1:
                    j += 1
                acc = j == k
                if acc:
                    j = 0
                    while j < k and (mk >> j) & 1:
                        j += 1
                    if j == k:
                        j = 0
                key = (t, j)
                if key not in ids:
                    ids[key] = len(order)
                    order.append(key)
                lst.append((ids[key], acc))
            row.append(lst)
        out.append(row)
    return out


def _reduce(tba, n_letters):
    """Direct-simulation reduction of a TBA (initial state 0), language preserving.

    r *simulates* q when for every letter and transition q → q′ (accepting or not) there is
    r → r′ on the same letter, accepting if q's is, with r′ simulating q′ (greatest fixed
    point, computed with boolean matrix products). Mutually simulating states are merged, and a
    transition p → q₁ is dropped when p → q₂ on the same letter with q₂ simulating q₁ and
    accepting whenever p → q₁ is ("little brothers"). Both keep the language of every state
    (a run through the dropped or merged state is matched step by step, accepting steps by
    accepting steps)."""
    Q = len(tba)
    if Q <= 1 or n_letters * Q * Q > 4_000_000:  # cubic: skipped for large automata
        return tba
    T = np.zeros((n_letters, Q, Q), bool)
    A = np.zeros((n_letters, Q, Q), bool)
    for q in range(Q):
        for s in range(n_letters):
            for t, a in tba[q][s]:
                T[s, q, t] = True
                if a:
                    A[s, q, t] = True
    R = np.ones((Q, Q), bool)  # R[q, r]: r simulates q
    while True:
        Rn = R.copy()
        Ri = R.astype(np.float32)  # float products go to BLAS; the counts stay exact
        for s in range(n_letters):
            # M[q', r]: some r -> r' (any) with R[q', r']; Ma: with an accepting transition
            M = (Ri @ T[s].T.astype(np.float32)) > 0.5
            Ma = (Ri @ A[s].T.astype(np.float32)) > 0.5
            need_plain = T[s] & ~A[s]  # (q, q')
            bad = ((need_plain.astype(np.float32) @ (~M).astype(np.float32)) > 0.5) | \
                  ((A[s].astype(np.float32) @ (~Ma).astype(np.float32)) > 0.5)
            Rn &= ~bad
        if np.array_equal(Rn, R):
            break
        R = Rn
    rep = np.arange(Q)
    for q in range(Q):
        eq = np.flatnonzero(R[q] & R[:, q])
        rep[q] = eq[0] if q != 0 or not R[0, 0] else 0
    rep[0] = 0
    for q in range(1, Q):  # the initial state represents its class
        if R[q, 0] and R[0, q]:
            rep[q] = 0
    out = []
    keep = sorted(set(rep.tolist()))
    idx = {q: k for k, q in enumerate(keep)}
    for q in keep:
        row = []
        for s in range(n_letters):
            moves = {}
            for t, a in tba[q][s]:
                t2 = int(rep[t])
                moves[t2] = moves.get(t2, False) or a
            lst = [(t, a) for t, a in moves.items()
                   if not any(o != t and R[t, o] and (b or not a) for o, b in moves.items())]
            row.append([(idx[t], a) for t, a in sorted(lst)])
        out.append(row)
    return out


def _safra(tba, n_letters, stats):
    """Safra–Piterman determinization of a TBA with initial state 0.

    A tree is a tuple of nodes in age order, each (parent index or -1, frozenset label);
    the empty tuple is the rejecting sink. Returns (trees, delta (T, L) targets,
    prio (T, L) min-parity priorities, neutral)."""
    n = len(tba)
    succ = [[(frozenset(t for t, _ in tba[q][s]), frozenset(t for t, a in tba[q][s] if a))
             for s in range(n_letters)] for q in range(n)]
    neutral = 2 * (2 * n + 2) + 1

    def step(tree, s):
        m = len(tree)
        parent = [p for p, _ in tree]
        label = [set() for _ in range(m)]
        for v, (_, L) in enumerate(tree):  # labels move; new children: accepting successors
            for q in L:
                label[v] |= succ[q][s][0]
        new = []
        for v, (_, L) in enumerate(tree):
            acc = set()
            for q in L:
                acc |= succ[q][s][1]
            if acc:
                new.append((v, acc))
        for v, acc in new:
            parent.append(v)
            label.append(acc)
        M = len(parent)
        children = [[] for _ in range(M)]
        for v in range(1, M):
            children[parent[v]].append(v)  # in age order: older first
        if M:
            # horizontal merge, pre-order with older children first
            stack = [(0, frozenset())]
            while stack:
                v, blocked = stack.pop()
                label[v] -= blocked
                b = set(blocked)
                kids = []
                for c in children[v]:
                    kids.append((c, frozenset(b)))
                    b |= label[c] & label[v]  # children labels stay inside the parent's
                stack.extend(reversed(kids))
        alive = [bool(label[v]) for v in range(M)]
        for v in range(M):  # a node below an empty one is empty too
            if alive[v] and v > 0 and not alive[parent[v]]:
                alive[v] = False
        green = []
        # vertical merge, top-down (parents have smaller indices than children)
        for v in range(M):
            if not alive[v]:
                continue
            kids = [c for c in children[v] if alive[c]]
            if kids:
                cover = set()
                for c in kids:
                    cover |= label[c]
                if cover >= label[v]:
                    green.append(v)
                    stack = list(kids)
                    while stack:
                        c = stack.pop()
                        alive[c] = False
                        stack.extend(children[c])
        e = min(green) + 1 if green else None
        removed = [v for v in range(m) if not alive[v]]
        f = min(removed) + 1 if removed else None
        keep = [v for v in range(M) if alive[v]]
        rename = {v: r for r, v in enumerate(keep)}
        nt = tuple((rename[parent[v]] if parent[v] >= 0 else -1, frozenset(label[v]))
                   for v in keep)
        if e is not None and (f is None or e < f):
            pr = 2 * e
        elif f is not None:
            pr = 2 * f - 1
        else:
            pr = neutral
        return nt, pr

    init = ((-1, frozenset([0])),)
    ids = {init: 0}
    trees = [init]
    delta, prio = [], []
    i = 0
    while i < len(trees):
        t = trees[i]
        i += 1
        drow, prow = [], []
        for s in range(n_letters):
            nt, pr = step(t, s) if t else ((), neutral)
            if nt not in ids:
                ids[nt] = len(trees)
                trees.append(nt)
                if len(trees) > MAX_SAFRA_STATES:
                    raise ResourceLimit(f"determinizing the formula's automaton exceeds "
                                        f"{MAX_SAFRA_STATES} Safra trees")
            drow.append(ids[nt])
            prow.append(pr)
        delta.append(drow)
        prio.append(prow)
    stats.safra_states = len(trees)
    return np.array(delta, np.int64), np.array(prio, np.int64), neutral


def _state_based(delta, prio, q0, C):
    """Transition-priority (min-parity) automaton → state-based max-even DPA arrays: a state
    is (target, priority of the entering transition), priority C − p."""
    T, L = delta.shape
    ids = {}
    order = []
    start = (q0, C + 1)  # the initial state's priority is never read; keep it odd-neutral
    ids[start] = 0
    order.append(start)
    d = []
    i = 0
    while i < len(order):
        q, _ = order[i]
        i += 1
        row = []
        for s in range(L):
            key = (int(delta[q, s]), C - int(prio[q, s]))
            if key not in ids:
                ids[key] = len(order)
                order.append(key)
            row.append(ids[key])
        d.append(row)
    pri = np.array([p if k else 1 for k, (_, p) in enumerate(order)], np.int64)  # q0's: unread
    return np.array(d, np.int64), pri


def minimize(delta, priority, q0=0):
    """Moore partition refinement: the coarsest partition respecting priorities and
    successors (bisimulation of the deterministic automaton), restricted to the states
    reachable from ``q0``. Returns (delta, priority, q0) of the quotient."""
    delta = np.asarray(delta, np.int64)
    priority = np.asarray(priority, np.int64)
    Q = delta.shape[0]
    seen = np.zeros(Q, bool)
    seen[q0] = True
    stack = [q0]
    while stack:
        q = stack.pop()
        for t in np.unique(delta[q]):
            if not seen[t]:
                seen[t] = True
                stack.append(int(t))
    keep = np.flatnonzero(seen)
    remap = np.full(Q, -1, np.int64)
    remap[keep] = np.arange(len(keep))
    delta = remap[delta[keep]]
    priority = priority[keep]
    q0 = int(remap[q0])
    block = np.unique(priority, return_inverse=True)[1].astype(np.int64)
    while True:
        sig = np.concatenate([block[:, None], block[delta]], axis=1)
        _, nb = np.unique(sig, axis=0, return_inverse=True)
        nb = nb.reshape(-1).astype(np.int64)
        if nb.max() == block.max():
            block = nb
            break
        block = nb
    B = int(block.max()) + 1
    rep = np.zeros(B, np.int64)
    rep[block[::-1]] = np.arange(len(block))[::-1]  # first member of each block
    return block[delta[rep]], priority[rep], int(block[q0])


def normalize_priorities(delta, priority) -> np.ndarray:
    r"""Carton–Maceiras: the fewest priorities per strongly connected component that give every
    cycle the same parity of its largest priority (max-even). States on no cycle get 0 (their
    priority is read finitely often). Language preserving; helps :func:`minimize` merge.

    Recursively on an SCC S: let m be the largest priority in S, T its states of priority m;
    the SCCs of S \ T are normalized first, then T gets the least number of m's parity that is
    ≥ every new priority inside S \ T. A cycle through T has T's priority as its maximum
    before and after; a cycle avoiding T lies in one sub-SCC, normalized by induction.
    """
    import networkx as nx
    delta = np.asarray(delta, np.int64)
    priority = np.asarray(priority, np.int64)
    Q = delta.shape[0]
    new = np.zeros(Q, np.int64)
    g = nx.DiGraph()
    g.add_nodes_from(range(Q))
    for q in range(Q):
        g.add_edges_from((q, int(t)) for t in np.unique(delta[q]))
    # an explicit stack of (component, phase): phase 0 = split, phase 1 = assign the top
    stack = [(frozenset(c), 0, None) for c in nx.strongly_connected_components(g)]
    while stack:
        comp, phase, top = stack.pop()
        if phase == 0:
            if len(comp) == 1:
                q = next(iter(comp))
                if not g.has_edge(q, q):
                    new[q] = 0  # on no cycle
                    continue
            m = int(priority[list(comp)].max())
            T = frozenset(q for q in comp if priority[q] == m)
            stack.append((comp, 1, (T, m)))
            rest = g.subgraph(comp - T)
            stack.extend((frozenset(c), 0, None) for c in nx.strongly_connected_components(rest))
        else:
            T, m = top
            inner = [int(new[q]) for q in comp - T]
            lo = max(inner, default=0)
            v = lo if lo % 2 == m % 2 else lo + 1
            for q in T:
                new[q] = v
    return new


def _canonical(delta, priority, q0):
    """Renumber states in breadth-first order from q0 (a canonical form of the DPA)."""
    Q, L = delta.shape
    order = [q0]
    pos = {q0: 0}
    i = 0
    while i < len(order):
        q = order[i]
        i += 1
        for s in range(L):
            t = int(delta[q, s])
            if t not in pos:
                pos[t] = len(order)
                order.append(t)
    perm = np.array([pos[q] for q in range(Q)])
    inv = np.array(order)
    return perm[delta[inv]], priority[inv], 0


def _reduced(d, p, q0, rounds):
    """Minimization, then priority normalization and minimization alternated (each helps the
    other) until the state count is stable or ``rounds`` are done; canonical numbering."""
    d, p, q0 = minimize(d, p, q0)
    for _ in range(rounds):
        p = normalize_priorities(d, p)
        d2, p2, q0 = minimize(d, p, q0)
        done = d2.shape[0] == d.shape[0]
        d, p = d2, p2
        if done:
            break
    return _canonical(d, p, q0)


def simplify(dpa: DPA) -> DPA:
    """The same language with fewer states and priorities: priority normalization and Moore
    minimization until stable, canonical numbering (used on automata read from HOA files)."""
    return DPA(dpa.atoms, *_reduced(dpa.delta, dpa.priority, dpa.initial, 8))


def translate(formula, atoms=None, *, stats=None) -> DPA:
    """A deterministic parity automaton accepting exactly the words satisfying ``formula``.

    ``formula``: an AST of :mod:`dqverify.games.formula` or its text; ``atoms``: the alphabet
    (default: the formula's atoms, sorted). ``stats`` (a :class:`TranslationStats`) receives
    the sizes of the intermediate automata.
    """
    t0 = time.perf_counter()
    if isinstance(formula, str):
        formula = F.parse_formula(formula)
    atoms = tuple(sorted(F.atoms(formula))) if atoms is None else tuple(atoms)
    if len(atoms) > MAX_ATOMS:
        raise ResourceLimit(f"the formula has {len(atoms)} atoms; the automaton translation "
                            f"enumerates letters and takes at most {MAX_ATOMS}")
    st = stats if stats is not None else TranslationStats()
    fs = _Formulas(atoms)
    root = fs.from_ast(formula)
    L = 2 ** len(atoms)
    states, trans, k = _tgba(fs, root, L)
    st.tableau_states, st.marks = len(states), k
    tba = _reduce(_degeneralize(trans, k, L), L)
    st.buchi_states = len(tba)
    det = all(len(tba[q][s]) <= 1 for q in range(len(tba)) for s in range(L))
    st.deterministic_buchi = det
    if det:  # a deterministic Büchi automaton; state n is the rejecting sink
        n = len(tba)
        delta = np.full((n + 1, L), n, np.int64)
        prio = np.full((n + 1, L), 1, np.int64)  # min-parity: 0 accepting, 1 not
        for q in range(n):
            for s in range(L):
                if tba[q][s]:
                    t, a = tba[q][s][0]
                    delta[q, s] = t
                    prio[q, s] = 0 if a else 1
        C = 2
    else:
        delta, prio, neutral = _safra(tba, L, st)
        C = neutral + 1
    d, p = _state_based(delta, prio, 0, C)
    d, p, q0 = _reduced(d, p, 0, 4)
    if d.shape[0] > MAX_STATES:
        raise ResourceLimit(f"the formula's parity automaton has {d.shape[0]} states; at most "
                            f"{MAX_STATES} are used for synthesis")
    st.dpa_states = int(d.shape[0])
    st.priorities = int(len(np.unique(p)))
    st.seconds = time.perf_counter() - t0
    return DPA(atoms, d, p, q0)


def task_of(formula, route: str = "auto") -> "F.Task":
    """The task that solves ``formula``: for ``route`` "auto" the fixed shapes of
    :func:`~dqverify.games.formula.classify` by their fixed points, every other formula — and every formula for ``route`` "automaton" — through its
    deterministic parity automaton. Raises UnsupportedFormula or ResourceLimit (the
    translation's bounds)."""
    if route == "auto":
        try:
            return F.classify(formula)
        except UnsupportedFormula:
            pass
    return F.Task("automaton", automaton=translate(formula), source="translated")

