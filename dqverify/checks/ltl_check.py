"""An independent LTL model checker for finite closed-loop graphs.

This module re-checks, after the fact, controllers that the synthesizer claims correct.
It deliberately shares no code and no algorithm with the synthesis route (LTL ->
deterministic parity automaton -> parity game): it only uses the formula AST and parser of
:mod:`dqverify.games.formula`, and follows the textbook *automata-theoretic* approach to
LTL model checking with a **nondeterministic** Büchi automaton (Vardi & Wolper 1986;
Gerth, Peled, Vardi & Wolper 1995, "GPVW"; Baier & Katoen, *Principles of Model
Checking*, 2008, Sections 4.3-4.4 and 5.2).

Graph semantics
---------------
Nodes ``0..V-1``; successors of ``v`` are ``succ[succ_off[v]:succ_off[v+1]]`` (CSR).  Each
node ``v`` carries every letter ``sigma`` (bitmask over ``atoms``, bit ``k`` = ``atoms[k]``
true) with ``must[v] ⊆ sigma ⊆ may[v]``.  A path ``v0 v1 ...`` from an initial node with one
possible letter chosen at each visit (independently) gives a word ``sigma_0 sigma_1 ...``;
the graph satisfies ``phi`` iff every such word of every infinite path satisfies ``phi``
(standard LTL semantics on infinite words, ``X`` is the strong next).  A reachable node
without successors is a violation (``why == "dead end"``).

Step 1: negation normal form
----------------------------
``!phi`` is put into negation normal form over ``true``, ``false``, literals ``a`` / ``!a``,
``&``, ``|``, ``X``, ``U`` and ``R``, with the dualities ``!X p = X !p``, ``!(p U q) = !p R
!q``, ``!(p R q) = !p U !q``, ``F p = true U p``, ``G p = false R p``, ``p -> q = !p | q``,
``p <-> q = (p & q) | (!p & !q)``.  Subformulas are hash-consed (a DAG of integer ids, so
``<->`` does not blow up), with only semantic identities as simplifications (``X true =
true``, ``a U false = false``, ``false U b = b``, ``true R b = b``, ``a U a = a``, ...).
The pass is iterative (an explicit stack), so formulas of any depth are handled without
Python recursion.

Step 2: tableau (generalized Büchi automaton)
---------------------------------------------
The states are GPVW tableau nodes, i.e. the *elementary sets* of Baier & Katoen restricted
to what is needed: a set ``S`` of obligations (NNF formulas that must hold at the current
position) is *expanded* into fully expanded, locally consistent sets ``Old`` by the
expansion laws

* ``p & q``: both into ``Old``;  ``p | q``: branch ``p`` / ``q``;  ``X p``: ``p`` into
  ``Next``;
* ``p U q = q | (p & X(p U q))``: branch ``{q}`` / ``{p, Next: p U q}``;
* ``p R q = q & (p | X(p R q))``: branch ``{p, q}`` / ``{q, Next: p R q}``;
* literals accumulate into a positive mask ``P`` and a negative mask ``N`` (a branch
  with ``P ∩ N ≠ ∅`` or with ``false`` is dropped).

A tableau node is ``(P, N, Next, acc)``: it reads a letter ``sigma`` with ``P ⊆ sigma`` and
``sigma ∩ N = ∅`` (state-based labels), its successors are the expansions of ``Next``, and
``acc`` has one bit per ``U`` subformula ``u = p U q`` of the closure: bit ``u`` is set iff
``u ∉ Old`` or ``q ∈ Old`` (the generalized Büchi set ``F_u``; an ``F p`` is ``true U p``,
so it has its own set).  Initial nodes: the expansions of ``{!phi}``.  Nodes with the same
``(P, N, Next, acc)`` are merged (they have the same label, successors and acceptance).
Safe shortcuts: ``p | q`` is not branched when ``p`` or ``q`` is already in ``Old``; ``p U
q`` takes only the ``q`` branch when ``q ∈ Old``; and inside one expansion a node is
dropped when another one has a weaker label (``P' ⊆ P``, ``N' ⊆ N``), the same ``Next`` and
a superset of acceptance bits (any run through the dropped node can use the other one:
same predecessors, same successors, more acceptance).

*Soundness* (an accepting run on ``w`` implies ``w |= !phi``): by induction on formulas,
every formula in ``Old`` at position ``i`` holds at ``w_i w_{i+1} ...``.  The only
non-local case is ``u = p U q ∈ Old_i``: if ``q ∉ Old_i`` the expansion took the postpone
branch, so ``p ∈ Old_i`` and ``u ∈ Next_i ⊆ Old_{i+1}``; the chain ends at the first ``j >=
i`` with ``q ∈ Old_j``, which exists because the run visits ``F_u`` (``u ∉ Old`` or ``q ∈
Old``) infinitely often and ``u`` stays in ``Old`` along the chain.  *Completeness* (``w |=
!phi`` implies an accepting run): resolve each branch by the truth in ``w`` (take ``q``
for ``p U q`` whenever ``q`` holds now; a true disjunct for ``|``; ``{p, q}`` for ``p R q``
when ``p`` holds).  Every formula in ``Old`` is then true, so labels match, and a ``p U q``
in ``Old`` is true, so its ``q`` holds at some later position, where the ``q`` branch is
taken: every ``F_u`` is visited infinitely often.

Step 3: degeneralization (counter)
----------------------------------
An accepting run of the tableau eventually stays in one strongly connected component
``C`` of it, so acceptance is decided per SCC: for a cyclic ``C`` only the sets ``F_u``
that do not contain all of ``C`` matter (equal ones are merged), giving ``F_0..F_{m-1}``
for ``C``.  The Büchi automaton has states ``(node, i)``: the counter ``i`` waits for
``F_i`` of the node's SCC.  In state ``(n, i)`` let ``j >= i`` be the first index with ``n
∉ F_j`` (``j = m`` if none); the state is *accepting* iff ``j = m``, and successors in the
same SCC get counter ``0`` if accepting, else ``j``; successors in another SCC get counter
``0``.  Nodes of acyclic SCCs are visited at most once by any run: their states are not
accepting.  Soundness and completeness: a run changes SCC finitely often, so it ends in
one ``C`` with a counter that follows the usual counter construction (skipping the sets
the node already satisfies); accepting states are visited infinitely often iff the
counter completes infinitely many rounds iff each ``F_i`` of ``C`` (and trivially the
dropped ones, which contain ``C``) is visited infinitely often.  With ``m = 0`` every node
of ``C`` is accepting.  Only the states reachable from ``(initial, 0)`` are built; then
states from which no accepting cycle is reachable are removed (they accept nothing), so
an automaton for a valid ``phi`` (``!phi`` unsatisfiable) has no state.

Step 4: product and emptiness
-----------------------------
The product has nodes ``(v, q)`` (graph node, automaton state) such that some letter of
``v`` matches the label of ``q`` (``P_q ⊆ may[v]`` and ``N_q ∩ must[v] = ∅``; then
``must[v] | P_q`` is such a letter), initial nodes ``(v0, q0)``, and edges ``(v, q) -> (w,
q')`` for graph edges ``v -> w`` and automaton transitions ``q -> q'``.  Only the part
reachable from the initial nodes is built (numba, breadth-first, recording each node's BFS
parent; the node index is a dense array over ``V x Q`` or, when that is too large, an
open-addressing hash table).  *Correctness*: the graph violates ``phi`` iff some infinite
path ``v_0 v_1 ...`` and letters ``sigma_i`` possible at ``v_i`` give a word accepted by the
automaton, i.e. with an accepting run ``q_0 q_1 ...`` where ``q_i`` reads ``sigma_i``; then
every ``(v_i, q_i)`` is a product node and ``(v_i, q_i)_i`` an infinite product path
through accepting nodes infinitely often.  Conversely, from such a product path the
letters ``must[v_i] | P_{q_i}`` (chosen per visit, which the semantics allows) give a word
of the graph accepted by the automaton.  In a finite graph such a path exists iff a
reachable accepting product node lies on a cycle (in a non-trivial strongly connected
component: more than one node, or a self-loop).  SCCs: ``networkx.strongly_connected_components``
when the product has fewer than :data:`NX_EDGE_LIMIT` edges, else an iterative Tarjan in
numba (``backend="auto"``; ``"networkx"`` or ``"numba"`` force one); both give the same
verdicts (tested).

Counterexample: the accepting node ``s`` in a non-trivial SCC with the shortest BFS
distance from the initial nodes (ties: smallest id), the BFS path to it (``prefix``), and a
shortest cycle through ``s`` inside its SCC (``cycle``), projected to graph nodes, with the
letters ``must[v] | P_q``.  The word ``prefix . cycle^ω`` is then accepted by the automaton
for ``!phi`` (the product run repeats the cycle), so it violates ``phi``.

Limits: :class:`~dqverify.errors.ResourceLimit` when the automaton would have more than
:data:`MAX_NBA_STATES` states (tableau nodes or degeneralized states) or the product more
than :data:`MAX_PRODUCT_EDGES` edges (the construction stops as soon as the bound is
passed).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from numba import njit

from ..errors import FormulaError, InvalidSpec, ResourceLimit
from .graphs import tarjan as _tarjan_masked
from ..games.formula import (Always, And, Atom, Const, Eventually, Iff, Implies, Next, Not, Or,
                             Release, Until, parse_formula)

__all__ = ["Buchi", "LTLCheck", "negation_buchi", "check_ltl", "MAX_NBA_STATES",
           "MAX_PRODUCT_EDGES", "NX_EDGE_LIMIT"]

#: most states of the negation automaton (tableau nodes and degeneralized states)
MAX_NBA_STATES = 100_000
#: most edges of the reachable product
MAX_PRODUCT_EDGES = 50_000_000
#: products with fewer edges are analysed with networkx under ``backend="auto"``
NX_EDGE_LIMIT = 200_000
#: the product's node index is a dense array when (graph nodes) x (automaton states) is at
#: most this, else a hash table
DENSE_INDEX_LIMIT = 1 << 26
#: most atoms (letters are int64 bitmasks)
MAX_ATOMS = 62

# --------------------------------------------------------------------------- NNF DAG
_T, _F, _LIT, _AND, _OR, _X, _U, _R = range(8)
_SYM = {_AND: "&", _OR: "|", _U: "U", _R: "R"}


class _Table:
    """Hash-consed NNF formulas: ``nodes[i] = (op, a, b)``; children have smaller ids."""

    def __init__(self, atoms):
        self.atoms = atoms
        self.nodes = []
        self.index = {}
        self.TRUE = self._mk(_T)
        self.FALSE = self._mk(_F)

    def _mk(self, op, a=-1, b=-1):
        key = (op, a, b)
        i = self.index.get(key)
        if i is None:
            i = len(self.nodes)
            self.nodes.append(key)
            self.index[key] = i
        return i

    def lit(self, bit, positive):
        return self._mk(_LIT, bit, 1 if positive else 0)

    def _complementary(self, a, b):
        na, nb = self.nodes[a], self.nodes[b]
        return na[0] == _LIT and nb[0] == _LIT and na[1] == nb[1] and na[2] != nb[2]

    def conj(self, a, b):
        T, F = self.TRUE, self.FALSE
        if a == F or b == F or self._complementary(a, b):
            return F
        if a == T or a == b:
            return b
        if b == T:
            return a
        return self._mk(_AND, min(a, b), max(a, b))

    def disj(self, a, b):
        T, F = self.TRUE, self.FALSE
        if a == T or b == T or self._complementary(a, b):
            return T
        if a == F or a == b:
            return b
        if b == F:
            return a
        return self._mk(_OR, min(a, b), max(a, b))

    def next(self, a):
        if a in (self.TRUE, self.FALSE):  # X true = true, X false = false (infinite words)
            return a
        return self._mk(_X, a)

    def until(self, a, b):
        if b in (self.TRUE, self.FALSE) or a == b:  # a U true, a U false, a U a
            return b
        if a == self.FALSE:  # false U b = b
            return b
        return self._mk(_U, a, b)

    def release(self, a, b):
        if b in (self.TRUE, self.FALSE) or a == b:  # a R true, a R false, a R a
            return b
        if a == self.TRUE:  # true R b = b
            return b
        return self._mk(_R, a, b)

    def strings(self, upto=None):
        """Text of every node (children first, so one pass in id order)."""
        out = []
        for op, a, b in self.nodes[:upto]:
            if op == _T:
                s = "true"
            elif op == _F:
                s = "false"
            elif op == _LIT:
                s = self.atoms[a] if b else "!" + self.atoms[a]
            elif op == _X:
                s = f"X {out[a]}" if self.nodes[a][0] in (_T, _F, _LIT, _X) else f"X ({out[a]})"
            else:
                s = f"({out[a]} {_SYM[op]} {out[b]})"
            out.append(s)
        return out


def _children(node, pos):
    """(child, polarity) pairs needed for the NNF of ``node`` under polarity ``pos``."""
    if isinstance(node, Not):
        return ((node.arg, not pos),)
    if isinstance(node, (Next, Eventually, Always)):
        return ((node.arg, pos),)
    if isinstance(node, (And, Or, Until, Release)):
        return ((node.left, pos), (node.right, pos))
    if isinstance(node, Implies):
        return ((node.left, not pos), (node.right, pos))
    if isinstance(node, Iff):
        return ((node.left, True), (node.left, False), (node.right, True), (node.right, False))
    raise FormulaError(f"not a formula node: {type(node).__name__}")


def _to_nnf(ast, table, bit, positive):
    """NNF id of ``ast`` (``positive``) or of its negation; iterative post-order."""
    memo = {}
    stack = [(ast, positive, False)]
    while stack:
        node, pos, ready = stack.pop()
        key = (id(node), pos)
        if key in memo:
            continue
        if isinstance(node, Const):
            memo[key] = table.TRUE if bool(node.value) == pos else table.FALSE
            continue
        if isinstance(node, Atom):
            if node.name not in bit:
                raise FormulaError(f"atom {node.name!r} of the formula is not one of the atoms "
                                   f"({', '.join(table.atoms) or 'none'})")
            memo[key] = table.lit(bit[node.name], pos)
            continue
        kids = _children(node, pos)
        if not ready:
            stack.append((node, pos, True))
            stack.extend((c, p, False) for c, p in kids if (id(c), p) not in memo)
            continue
        m = [memo[(id(c), p)] for c, p in kids]
        t = table
        if isinstance(node, Not):
            r = m[0]
        elif isinstance(node, Next):
            r = t.next(m[0])
        elif isinstance(node, Eventually):
            r = t.until(t.TRUE, m[0]) if pos else t.release(t.FALSE, m[0])
        elif isinstance(node, Always):
            r = t.release(t.FALSE, m[0]) if pos else t.until(t.TRUE, m[0])
        elif isinstance(node, And):
            r = t.conj(*m) if pos else t.disj(*m)
        elif isinstance(node, Or):
            r = t.disj(*m) if pos else t.conj(*m)
        elif isinstance(node, Implies):  # !l | r ; negated: l & !r
            r = t.disj(*m) if pos else t.conj(*m)
        elif isinstance(node, Iff):
            lp, ln, rp, rn = m
            r = (t.disj(t.conj(lp, rp), t.conj(ln, rn)) if pos
                 else t.disj(t.conj(lp, rn), t.conj(ln, rp)))
        elif isinstance(node, Until):
            r = t.until(*m) if pos else t.release(*m)
        else:  # Release
            r = t.release(*m) if pos else t.until(*m)
        memo[key] = r
    return memo[(id(ast), positive)]


# --------------------------------------------------------------------------- tableau
def _expand(table, S, ubit, full):
    """Fully expanded nodes ``(P, N, Next, acc)`` of the obligation set ``S`` (GPVW)."""
    nodes = table.nodes
    found = {}
    stack = [(list(S), set(), 0, 0, set())]
    while stack:
        todo, old, P, N, nxt = stack.pop()
        ok = True
        while todo:
            f = todo.pop()
            if f in old:
                continue
            op, a, b = nodes[f]
            if op == _F:
                ok = False
                break
            old.add(f)
            if op == _T:
                continue
            if op == _LIT:
                if b:
                    P |= 1 << a
                else:
                    N |= 1 << a
                if P & N:
                    ok = False
                    break
            elif op == _AND:
                todo.append(a)
                todo.append(b)
            elif op == _OR:
                if a in old or b in old:
                    continue
                stack.append((todo + [b], set(old), P, N, set(nxt)))
                todo.append(a)
            elif op == _X:
                nxt.add(a)
            elif op == _U:
                if b in old:
                    continue
                stack.append((todo + [a], set(old), P, N, nxt | {f}))  # postpone
                todo.append(b)
            else:  # _R
                if a in old and b in old:
                    continue
                stack.append((todo + [b], set(old), P, N, nxt | {f}))  # postpone
                todo.append(a)
                todo.append(b)
        if not ok:
            continue
        acc = full
        for f in old:
            j = ubit.get(f)
            if j is not None and nodes[f][2] not in old:
                acc &= ~(1 << j)
        found[(P, N, frozenset(nxt), acc)] = None
    # drop nodes dominated by another one of the same expansion: weaker label, same Next,
    # at least the same acceptance bits (distinct keys, so domination is a partial order
    # and every dropped node is dominated by a kept, maximal one)
    keys = list(found)
    keep = []
    for i, (P, N, nxt, acc) in enumerate(keys):
        if not any(j != i and nxt2 == nxt and (P2 & ~P) == 0 and (N2 & ~N) == 0
                   and (acc & ~acc2) == 0
                   for j, (P2, N2, nxt2, acc2) in enumerate(keys)):
            keep.append(keys[i])
    return keep


def _closure_untils(table, root):
    """Until ids reachable from ``root`` (bit positions of the acceptance masks)."""
    seen, stack, out = {root}, [root], []
    while stack:
        f = stack.pop()
        op, a, b = table.nodes[f]
        if op == _U:
            out.append(f)
        if op in (_AND, _OR, _U, _R):
            kids = (a, b)
        elif op == _X:
            kids = (a,)
        else:
            kids = ()
        for c in kids:
            if c not in seen:
                seen.add(c)
                stack.append(c)
    out.sort()
    return {u: j for j, u in enumerate(out)}


def _limit(what, n, limit):
    raise ResourceLimit(f"the Büchi automaton of the negated formula needs more than "
                        f"{limit:,} states ({what}: {n:,} so far); limit {limit:,}")


@dataclass(eq=False)
class Buchi:
    """A Büchi automaton with state labels.

    State ``q`` reads a letter ``sigma`` (bitmask over ``atoms``) iff ``pos[q] ⊆ sigma``
    and ``sigma ∩ neg[q] = ∅``; its successors are ``succ[succ_off[q]:succ_off[q+1]]``;
    a run is accepting iff it visits ``accepting`` states infinitely often.  The run on
    ``sigma_0 sigma_1 ...`` is ``q_0 q_1 ...`` with ``q_0`` in ``initial``, each ``q_i``
    reading ``sigma_i`` and ``q_{i+1}`` a successor of ``q_i``.
    """

    atoms: tuple
    pos: np.ndarray
    neg: np.ndarray
    accepting: np.ndarray
    initial: np.ndarray
    succ_off: np.ndarray
    succ: np.ndarray
    #: states of the generalized (tableau) automaton before degeneralization
    tableau_nodes: int = 0
    #: most generalized Büchi sets of one SCC of the tableau (the counter's range)
    acceptance_sets: int = 0
    _info: tuple = field(default=(), repr=False)

    @property
    def n_states(self) -> int:
        return len(self.pos)

    @property
    def n_transitions(self) -> int:
        return len(self.succ)

    def describe(self, q) -> str:
        """The obligations passed on by state ``q`` (its ``Next`` set) and its counter."""
        table, nxt, counter = self._info[0], self._info[1][q], self._info[2][q]
        s = table.strings()
        lits = [self.atoms[k] for k in range(len(self.atoms)) if self.pos[q] >> k & 1]
        lits += ["!" + self.atoms[k] for k in range(len(self.atoms)) if self.neg[q] >> k & 1]
        return (f"[{' & '.join(lits) or 'true'}] next {{{', '.join(s[f] for f in sorted(nxt))}}}"
                f" counter {counter}{' accepting' if self.accepting[q] else ''}")

    def accepts(self, prefix, loop) -> bool:
        """Does the automaton accept ``prefix . loop^omega``?  Letters: bitmasks or sets of
        atom names.  (Plain Python, for tests and small checks.)"""
        word = [self._letter(x) for x in list(prefix) + list(loop)]
        n, k = len(word), len(prefix)
        if not loop:
            raise ValueError("the loop of a lasso word must not be empty")

        def reads(q, i):
            return (int(self.pos[q]) & ~word[i]) == 0 and (int(self.neg[q]) & word[i]) == 0

        G = nx.DiGraph()
        start = [(0, int(q)) for q in self.initial if reads(int(q), 0)]
        G.add_nodes_from(start)
        todo = list(start)
        while todo:
            i, q = todo.pop()
            j = i + 1 if i + 1 < n else k
            for q2 in self.succ[self.succ_off[q]:self.succ_off[q + 1]].tolist():
                if reads(q2, j):
                    new = (j, q2) not in G
                    G.add_edge((i, q), (j, q2))
                    if new:
                        todo.append((j, q2))
        for comp in nx.strongly_connected_components(G):
            v = next(iter(comp))
            if (len(comp) > 1 or G.has_edge(v, v)) and any(self.accepting[q] for _, q in comp):
                return True
        return False

    def _letter(self, x):
        if isinstance(x, (int, np.integer)):
            return int(x)
        bit = {a: k for k, a in enumerate(self.atoms)}
        m = 0
        for name in x:
            m |= 1 << bit[name]
        return m


def _check_atoms(atoms):
    if isinstance(atoms, str):
        raise InvalidSpec("atoms must be a sequence of names, not one string")
    atoms = tuple(atoms)
    for a in atoms:
        if not isinstance(a, str) or not a:
            raise InvalidSpec(f"atom names must be non-empty strings, got {a!r}")
    if len(set(atoms)) != len(atoms):
        raise InvalidSpec(f"duplicate atom names in {list(atoms)}")
    if len(atoms) > MAX_ATOMS:
        raise InvalidSpec(f"at most {MAX_ATOMS} atoms, got {len(atoms)}")
    return atoms


def _tableau(table, root, ubit, max_states):
    """The tableau (a generalized Büchi automaton) from the initial expansion of ``root``:
    (nodes, initial nodes, successors)."""
    full = (1 << len(ubit)) - 1
    gnodes, gid, cache = [], {}, {}

    def expansion(S):
        r = cache.get(S)
        if r is None:
            r = []
            for key in _expand(table, S, ubit, full):
                i = gid.get(key)
                if i is None:
                    i = len(gnodes)
                    if i >= max_states:
                        _limit("tableau nodes", i + 1, max_states)
                    gid[key] = i
                    gnodes.append(key)
                r.append(i)
            cache[S] = r
        return r

    ginit = expansion(frozenset([root]))
    gsucc = []
    while len(gsucc) < len(gnodes):
        gsucc.append(expansion(gnodes[len(gsucc)][2]))
    return gnodes, ginit, gsucc


def _scc_acceptance(gnodes, gsucc, ubit):
    """Acceptance sets per SCC of the tableau: an accepting run ends in one SCC C, and there
    only the sets F_u that do not contain all of C matter (equal ones merged). Returns (SCC of
    each node, per SCC its sets or None if acyclic, the largest number of sets)."""
    T = nx.DiGraph()
    T.add_nodes_from(range(len(gnodes)))
    T.add_edges_from((n, n2) for n, ss in enumerate(gsucc) for n2 in ss)
    scc_of = [0] * len(gnodes)
    relevant = []  # per SCC: list of node sets F_j restricted to the SCC, or None if acyclic
    for c, comp in enumerate(nx.strongly_connected_components(T)):
        for n in comp:
            scc_of[n] = c
        v = next(iter(comp))
        if len(comp) == 1 and not T.has_edge(v, v):
            relevant.append(None)
            continue
        sets = []
        for j in range(len(ubit)):
            inside = frozenset(n for n in comp if gnodes[n][3] >> j & 1)
            if len(inside) < len(comp) and inside not in sets:
                sets.append(inside)
        relevant.append(sets)
    m = max((len(r) for r in relevant if r is not None), default=0)
    return scc_of, relevant, m


def _degeneralize(ginit, gsucc, scc_of, relevant, max_states):
    """Degeneralization with a counter (reset to 0 when the run changes SCC): (states as
    (node, counter), successors, accepting flags, initial states)."""
    sid, states, succs, accepting = {}, [], [], []

    def state(n, i):
        k = sid.get((n, i))
        if k is None:
            k = len(states)
            if k >= max_states:
                _limit("degeneralized states", k + 1, max_states)
            sid[(n, i)] = k
            states.append((n, i))
        return k

    init = [state(n, 0) for n in ginit]
    while len(succs) < len(states):
        n, i = states[len(succs)]
        sets = relevant[scc_of[n]]
        if sets is None:  # visited at most once by any run: counter and flag irrelevant
            acc, i2 = False, 0
        else:
            j = i
            while j < len(sets) and n in sets[j]:
                j += 1
            acc = j == len(sets)
            i2 = 0 if acc else j
        accepting.append(acc)
        succs.append([state(n2, i2 if scc_of[n2] == scc_of[n] else 0) for n2 in gsucc[n]])
    return states, succs, accepting, init


def _live_states(succs, accepting, init):
    """The states from which an accepting cycle is reachable, renumbered in BFS order from
    the initial ones: (old ids in new order, old -> new)."""
    G = nx.DiGraph()
    G.add_nodes_from(range(len(succs)))
    G.add_edges_from((q, q2) for q, ss in enumerate(succs) for q2 in ss)
    good = set()
    for comp in nx.strongly_connected_components(G):
        v = next(iter(comp))
        if (len(comp) > 1 or G.has_edge(v, v)) and any(accepting[q] for q in comp):
            good |= comp
    todo = list(good)
    while todo:
        q = todo.pop()
        for p in G.predecessors(q):
            if p not in good:
                good.add(p)
                todo.append(p)
    # renumber the live states in BFS order from the initial ones
    order, new = [], {}
    dq = deque()
    for q in init:
        if q in good and q not in new:
            new[q] = len(order)
            order.append(q)
            dq.append(q)
    while dq:
        q = dq.popleft()
        for q2 in succs[q]:
            if q2 in good and q2 not in new:
                new[q2] = len(order)
                order.append(q2)
                dq.append(q2)
    return order, new


def negation_buchi(formula, atoms, *, max_states=MAX_NBA_STATES) -> Buchi:
    """Büchi automaton accepting exactly the words (over letters of ``atoms``) that
    violate ``formula`` (an AST of :mod:`dqverify.games.formula` or its text).

    Construction: NNF of ``!formula``, GPVW tableau with one generalized Büchi set per
    ``U`` subformula, counter degeneralization, removal of states that accept nothing
    (see the module docstring).  Raises :class:`~dqverify.errors.ResourceLimit` past
    ``max_states`` states and :class:`~dqverify.errors.FormulaError` for atoms not in
    ``atoms``.
    """
    atoms = _check_atoms(atoms)
    if isinstance(formula, str):
        formula = parse_formula(formula, atoms)
    table = _Table(atoms)
    root = _to_nnf(formula, table, {a: k for k, a in enumerate(atoms)}, False)
    ubit = _closure_untils(table, root)
    gnodes, ginit, gsucc = _tableau(table, root, ubit, max_states)
    scc_of, relevant, m = _scc_acceptance(gnodes, gsucc, ubit)
    states, succs, accepting, init = _degeneralize(ginit, gsucc, scc_of, relevant, max_states)
    order, new = _live_states(succs, accepting, init)
    off = np.zeros(len(order) + 1, np.int64)
    flat = []
    for k, q in enumerate(order):
        ss = sorted({new[q2] for q2 in succs[q] if q2 in new})
        flat.extend(ss)
        off[k + 1] = len(flat)
    g_of = [states[q][0] for q in order]
    return Buchi(
        atoms=atoms,
        pos=np.array([gnodes[n][0] for n in g_of], np.int64),
        neg=np.array([gnodes[n][1] for n in g_of], np.int64),
        accepting=np.array([accepting[q] for q in order], np.bool_),
        initial=np.array(sorted({new[q] for q in init if q in new}), np.int64),
        succ_off=off, succ=np.array(flat, np.int64),
        tableau_nodes=len(gnodes), acceptance_sets=m,
        _info=(table, tuple(gnodes[n][2] for n in g_of), tuple(states[q][1] for q in order)))


# --------------------------------------------------------------------------- numba kernels
@njit(cache=True)
def _dead_end(succ_off, succ, initial):
    """BFS over the graph from ``initial``: (closest reachable node without successors or
    -1, BFS parents: -1 at the sources, -2 unreached)."""
    V = len(succ_off) - 1
    parent = np.full(V, -2, np.int64)
    queue = np.empty(V, np.int64)
    h, t = 0, 0
    for s in initial:
        if parent[s] == -2:
            parent[s] = -1
            queue[t] = s
            t += 1
    while h < t:
        v = queue[h]
        h += 1
        if succ_off[v + 1] == succ_off[v]:
            return v, parent
        for e in range(succ_off[v], succ_off[v + 1]):
            w = succ[e]
            if parent[w] == -2:
                parent[w] = v
                queue[t] = w
                t += 1
    return -1, parent


@njit(cache=True, inline="always")
def _slot(table, key, mask):
    """Slot of ``key`` in a hash table of (key, value) int64 pairs (linear probing)."""
    h = key * 2654435761 + (key >> 31)
    h ^= h >> 17
    i = h & mask
    while True:
        k = table[2 * i]
        if k == -1 or k == key:
            return i
        i = (i + 1) & mask


@njit(cache=True)
def _rehash(table, newcap):
    t2 = np.full(2 * newcap, -1, np.int64)
    mask = newcap - 1
    for i in range(len(table) // 2):
        if table[2 * i] != -1:
            j = _slot(t2, table[2 * i], mask)
            t2[2 * j] = table[2 * i]
            t2[2 * j + 1] = table[2 * i + 1]
    return t2


@njit(cache=True)
def _product_initial(must, may, initial, Q, pos, neg, d_init, table, index, dense, nodes,
                     parent):
    """Insert the initial product nodes; returns their number."""
    n = 0
    mask = len(table) // 2 - 1
    for t in range(len(initial)):
        v = initial[t]
        for u in range(len(d_init)):
            q = d_init[u]
            if (pos[q] & ~may[v]) != 0 or (neg[q] & must[v]) != 0:
                continue
            key = v * Q + q
            if dense:
                if index[key] != -1:
                    continue
                index[key] = n
            else:
                i = _slot(table, key, mask)
                if table[2 * i] != -1:
                    continue
                table[2 * i] = key
                table[2 * i + 1] = n
            nodes[n] = key
            parent[n] = -1
            n += 1
    return n


# The two expansion loops below are the same but for the node index (kept apart: a
# run-time switch inside the edge loop made it several times slower).  Each expands
# product nodes head, head+1, ... breadth-first while the arrays have room (the caller
# grows them; no array is reassigned inside, which keeps the loop fast) and returns
# (head, n, ne, status, need): status 0 done, 1 grow for ``need`` more nodes/edges,
# 2 more than ``max_edges`` edges.
@njit(cache=True)
def _chunk_dense(graph, nba, index, out, head, n, ne, max_edges):
    succ_off, succ, must, may, Q = graph
    pos, neg, d_off, d_succ = nba
    nodes, parent, off, tgt = out
    ncap = len(nodes)
    ecap = len(tgt)
    while head < n:
        key = nodes[head]
        v = key // Q
        q = key % Q
        need = (succ_off[v + 1] - succ_off[v]) * (d_off[q + 1] - d_off[q])
        if n + need > ncap or ne + need > ecap:
            return head, n, ne, 1, need
        off[head] = ne
        for e in range(succ_off[v], succ_off[v + 1]):
            w = succ[e]
            mw = must[w]
            Mw = may[w]
            for f in range(d_off[q], d_off[q + 1]):
                q2 = d_succ[f]
                if (pos[q2] & ~Mw) != 0 or (neg[q2] & mw) != 0:
                    continue
                if ne >= max_edges:
                    return head, n, ne, 2, 0
                k2 = w * Q + q2
                node = index[k2]
                if node == -1:
                    node = n
                    index[k2] = n
                    nodes[n] = k2
                    parent[n] = head
                    n += 1
                tgt[ne] = node
                ne += 1
        head += 1
    return head, n, ne, 0, 0


@njit(cache=True)
def _chunk_hash(graph, nba, table, out, head, n, ne, max_edges):
    succ_off, succ, must, may, Q = graph
    pos, neg, d_off, d_succ = nba
    nodes, parent, off, tgt = out
    ncap = len(nodes)
    ecap = len(tgt)
    hcap = len(table) // 2
    mask = hcap - 1
    while head < n:
        key = nodes[head]
        v = key // Q
        q = key % Q
        need = (succ_off[v + 1] - succ_off[v]) * (d_off[q + 1] - d_off[q])
        if n + need > ncap or ne + need > ecap or 2 * (n + need) > hcap:
            return head, n, ne, 1, need
        off[head] = ne
        for e in range(succ_off[v], succ_off[v + 1]):
            w = succ[e]
            mw = must[w]
            Mw = may[w]
            for f in range(d_off[q], d_off[q + 1]):
                q2 = d_succ[f]
                if (pos[q2] & ~Mw) != 0 or (neg[q2] & mw) != 0:
                    continue
                if ne >= max_edges:
                    return head, n, ne, 2, 0
                k2 = w * Q + q2
                i = _slot(table, k2, mask)
                node = table[2 * i + 1]
                if node == -1:
                    node = n
                    table[2 * i] = k2
                    table[2 * i + 1] = n
                    nodes[n] = k2
                    parent[n] = head
                    n += 1
                tgt[ne] = node
                ne += 1
        head += 1
    return head, n, ne, 0, 0


def _grown(a, size):
    b = np.empty(size, a.dtype)
    b[:len(a)] = a
    return b


def _product(succ_off, succ, must, may, initial, nba, max_edges):
    """Reachable product graph (see the module docstring), breadth-first in numba.

    The node index maps ``v*Q + q`` to the product node id: a dense int32 array of
    ``V*Q`` entries when that is at most :data:`DENSE_INDEX_LIMIT`, else an open-addressing
    hash table of (key, id) pairs (linear probing, load at most 1/2).  Returns (key
    ``v*Q+q`` per node, CSR offsets, int32 targets, BFS parent per node (-1: initial)), or
    None past ``max_edges`` edges."""
    V, Q = len(succ_off) - 1, nba.n_states
    dense = V * Q <= DENSE_INDEX_LIMIT
    n0 = len(initial) * len(nba.initial)
    # first capacities from the graph's size (capped; grown by doubling when needed)
    ncap = max(1024, n0, min(V, 1 << 20))
    ecap = max(4096, min(len(succ), max_edges, 1 << 22))
    if dense:
        table, index = np.full(2, -1, np.int64), np.full(V * Q, -1, np.int32)
    else:
        table = np.full(2 << max(10, int(4 * n0).bit_length()), -1, np.int64)
        index = np.full(1, -1, np.int32)
    nodes, parent = np.empty(ncap, np.int64), np.empty(ncap, np.int64)
    off, tgt = np.zeros(ncap + 1, np.int64), np.empty(ecap, np.int32)
    n = _product_initial(must, may, initial, Q, nba.pos, nba.neg, nba.initial, table, index,
                         dense, nodes, parent)
    head = ne = 0
    while True:
        if dense:
            head, n, ne, status, need = _chunk_dense(
                (succ_off, succ, must, may, Q), (nba.pos, nba.neg, nba.succ_off, nba.succ), index,
                (nodes, parent, off, tgt), head, n, ne, max_edges)
        else:
            head, n, ne, status, need = _chunk_hash(
                (succ_off, succ, must, may, Q), (nba.pos, nba.neg, nba.succ_off, nba.succ), table,
                (nodes, parent, off, tgt), head, n, ne, max_edges)
        if status == 0:
            break
        if status == 2:
            return None
        if n + need > len(nodes):
            size = max(2 * len(nodes), n + need)
            nodes, parent, off = _grown(nodes, size), _grown(parent, size), \
                _grown(off, size + 1)
        if ne + need > len(tgt):
            tgt = _grown(tgt, max(min(2 * len(tgt), max_edges), ne + need))
        if not dense and 2 * (n + need) > len(table) // 2:
            table = _rehash(table, 1 << int(4 * (n + need)).bit_length())
    off[n] = ne
    return nodes[:n], off[:n + 1], tgt[:ne], parent[:n]


def _tarjan(off, tgt):
    """SCC id per node and number of SCCs: the closed-loop model checker's iterative Tarjan
    (:mod:`dqverify.checks.modelcheck`, no code shared with synthesis) on the whole graph."""
    return _tarjan_masked(off, tgt, np.ones(len(off) - 1, np.bool_))


@njit(cache=True)
def _nontrivial(off, tgt, comp, ncomp):
    """Per SCC: more than one node or a self-loop."""
    n = len(off) - 1
    size = np.zeros(ncomp, np.int64)
    out = np.zeros(ncomp, np.bool_)
    for a in range(n):
        size[comp[a]] += 1
        for e in range(off[a], off[a + 1]):
            if tgt[e] == a:
                out[comp[a]] = True
    for c in range(ncomp):
        if size[c] > 1:
            out[c] = True
    return out


@njit(cache=True)
def _cycle(off, tgt, comp, s):
    """A shortest cycle s -> ... -> s inside the SCC of s (node list starting at s)."""
    n = len(off) - 1
    c = comp[s]
    parent = np.full(n, -2, np.int64)
    queue = np.empty(n, np.int64)
    h, t = 0, 1
    queue[0] = s
    parent[s] = -1
    last = -1
    while h < t and last < 0:
        u = queue[h]
        h += 1
        for e in range(off[u], off[u + 1]):
            w = tgt[e]
            if w == s:
                last = u
                break
            if comp[w] == c and parent[w] == -2:
                parent[w] = u
                queue[t] = w
                t += 1
    k = 0
    v = last
    while v != -1:
        k += 1
        v = parent[v]
    out = np.empty(k, np.int64)
    v = last
    while v != -1:
        k -= 1
        out[k] = v
        v = parent[v]
    return out


@njit(cache=True)
def _depth(parent):
    """BFS depth per node from the parent array (parents come before children)."""
    d = np.zeros(len(parent), np.int64)
    for a in range(len(parent)):
        if parent[a] >= 0:
            d[a] = d[parent[a]] + 1
    return d


# --------------------------------------------------------------------------- checking
@dataclass
class LTLCheck:
    """Verdict of :func:`check_ltl`.

    On violation ``prefix``/``cycle`` are graph node ids and ``prefix_letters``/
    ``cycle_letters`` the letters (bitmasks over the atoms) chosen there: the word
    ``prefix_letters . cycle_letters^omega`` violates the formula (``why ==
    "dead end"``: ``prefix`` is a path to a node without successors, ``cycle`` empty).
    """

    holds: bool
    why: str = ""
    prefix: list = field(default_factory=list)
    cycle: list = field(default_factory=list)
    prefix_letters: list = field(default_factory=list)
    cycle_letters: list = field(default_factory=list)
    nba_states: int = 0
    product_nodes: int = 0
    product_edges: int = 0
    backend: str = ""


_VIOLATED = "a lasso run of the graph violates the formula"


def _array(x, name, V=None):
    a = np.asarray(x)
    if a.ndim != 1 or (a.size and not np.issubdtype(a.dtype, np.integer)):
        raise InvalidSpec(f"{name} must be a one-dimensional integer array")
    a = np.ascontiguousarray(a, dtype=np.int64)
    if V is not None and len(a) != V:
        raise InvalidSpec(f"{name} has {len(a)} entries for {V} nodes")
    return a


def _graph_arrays(succ_off, succ, must, may, initial, atoms):
    """The graph's arrays, checked: CSR offsets and successors, must ⊆ may letters within the
    atoms, initial nodes in range."""
    succ_off = _array(succ_off, "succ_off")
    if len(succ_off) < 1 or succ_off[0] != 0 or np.any(np.diff(succ_off) < 0):
        raise InvalidSpec("succ_off must start at 0 and not decrease (CSR offsets)")
    V = len(succ_off) - 1
    succ = _array(succ, "succ")
    if len(succ) != succ_off[-1]:
        raise InvalidSpec(f"succ has {len(succ)} entries, succ_off ends at {succ_off[-1]}")
    if len(succ) and (succ.min() < 0 or succ.max() >= V):
        raise InvalidSpec(f"successor ids must lie in 0..{V - 1}")
    must = _array(must, "must", V)
    may = _array(may, "may", V)
    if np.any(must & ~may):
        raise InvalidSpec("must must be a subset of may at every node")
    if V and (np.any(may < 0) or np.any(may >> len(atoms))):
        raise InvalidSpec(f"letters have bits beyond the {len(atoms)} atoms")
    initial = _array(initial, "initial")
    if len(initial) and (initial.min() < 0 or initial.max() >= V):
        raise InvalidSpec(f"initial node ids must lie in 0..{V - 1}")
    return succ_off, succ, must, may, initial


def _accepting_cycle_numba(off, tgt, acc, depth):
    """(s, the cycle through s) for the accepting product node s in a non-trivial SCC that
    is shallowest in the BFS tree, or None: numba SCCs."""
    comp, ncomp = _tarjan(off, tgt)
    cyc = _nontrivial(off, tgt, comp, ncomp)
    cand = acc & cyc[comp]
    if not cand.any():
        return None
    s = int(np.flatnonzero(cand)[np.argmin(depth[cand])])
    return s, _cycle(off, tgt, comp, s).tolist()


def _accepting_cycle_networkx(off, tgt, acc, depth):
    """As :func:`_accepting_cycle_numba` with networkx's SCCs and shortest paths (small
    products): the same node s (smallest depth, then id)."""
    n = len(off) - 1
    G = nx.DiGraph()
    G.add_nodes_from(range(n))
    src = np.repeat(np.arange(n), np.diff(off))
    G.add_edges_from(zip(src.tolist(), tgt.tolist()))
    best, best_comp = None, None
    for members in nx.strongly_connected_components(G):
        v = next(iter(members))
        if len(members) == 1 and not G.has_edge(v, v):
            continue
        ms = np.fromiter(members, np.int64, len(members))
        ms = ms[acc[ms]]
        if len(ms) == 0:
            continue
        m = ms[np.lexsort((ms, depth[ms]))[0]]
        if best is None or (depth[m], m) < (depth[best], best):
            best, best_comp = int(m), members
    if best is None:
        return None
    s = best
    if G.has_edge(s, s):
        return s, [s]
    sub = G.subgraph(best_comp)
    paths = nx.single_source_shortest_path(sub, s)
    u = min(sub.predecessors(s), key=lambda p: (len(paths[p]), p))
    return s, paths[u]


def check_ltl(formula, atoms, succ_off, succ, must, may, initial, *, backend="auto",
              max_nba_states=MAX_NBA_STATES, max_product_edges=MAX_PRODUCT_EDGES) -> LTLCheck:
    """Does every word of every infinite path of the graph from ``initial`` satisfy
    ``formula``?  See the module docstring for the graph semantics and the algorithm.

    ``formula``: an AST of :mod:`dqverify.games.formula`, its text, or a :class:`Buchi`
    made by :func:`negation_buchi` for the same ``atoms`` (to reuse it over many graphs).
    ``backend``: "auto", "networkx" or "numba" (the SCC computation).
    """
    atoms = _check_atoms(atoms)
    if backend not in ("auto", "networkx", "numba"):
        raise InvalidSpec(f"backend must be 'auto', 'networkx' or 'numba', got {backend!r}")
    if isinstance(formula, Buchi):
        if formula.atoms != atoms:
            raise InvalidSpec(f"the automaton is over atoms {list(formula.atoms)}, "
                              f"not {list(atoms)}")
        nba = formula
    else:
        nba = negation_buchi(formula, atoms, max_states=max_nba_states)
    succ_off, succ, must, may, initial = _graph_arrays(succ_off, succ, must, may, initial,
                                                       atoms)
    V = len(succ_off) - 1
    Q = nba.n_states
    out = LTLCheck(holds=True, nba_states=Q)

    dead, gparent = _dead_end(succ_off, succ, initial)
    if dead >= 0:
        path = []
        v = int(dead)
        while v != -1:
            path.append(v)
            v = int(gparent[v])
        path.reverse()
        out.holds, out.why = False, "dead end"
        out.prefix, out.prefix_letters = path, must[path].tolist()
        return out
    if Q == 0 or len(initial) == 0:
        out.backend = "numba" if backend == "numba" else "networkx"
        return out

    if len(initial) * len(nba.initial) > 1 << 30:
        raise ResourceLimit(f"{len(initial):,} initial nodes x {len(nba.initial):,} initial "
                            f"automaton states exceed {1 << 30:,} initial product nodes")
    built = _product(succ_off, succ, must, may, initial, nba, max_product_edges)
    if built is None:
        raise ResourceLimit(
            f"the product of the graph ({V:,} nodes, {len(succ):,} edges) with the negation "
            f"automaton ({Q:,} states) has more than {max_product_edges:,} edges; limit "
            f"{max_product_edges:,}")
    keys, off, tgt, parent = built
    n, ne = len(keys), len(tgt)
    out.product_nodes, out.product_edges = n, ne
    if backend == "auto":
        backend = "networkx" if ne < NX_EDGE_LIMIT else "numba"
    out.backend = backend
    gnode, qstate = keys // Q, keys % Q
    acc = nba.accepting[qstate]

    depth = _depth(parent)
    found = (_accepting_cycle_numba(off, tgt, acc, depth) if backend == "numba"
             else _accepting_cycle_networkx(off, tgt, acc, depth))
    if found is None:
        return out
    s, loop = found
    pre = []
    v = int(parent[s])
    while v != -1:
        pre.append(v)
        v = int(parent[v])
    pre.reverse()

    def letters(path):
        path = np.asarray(path, np.int64)
        return (must[gnode[path]] | nba.pos[qstate[path]]).tolist()

    out.holds, out.why = False, _VIOLATED
    out.prefix, out.cycle = gnode[pre].tolist(), gnode[loop].tolist()
    out.prefix_letters, out.cycle_letters = letters(pre), letters(loop)
    return out
