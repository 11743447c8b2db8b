"""Independent checks of automaton controllers (formulas solved through a parity automaton).

The closed loop
---------------
:func:`closed_loop` builds the part of the closed loop reachable from the initial cells: a node
is (cell c, automaton state q, letter σ) — the run is at c, the state it measures has letter σ
(one of the letters c allows), and the controller's automaton, having read σ, is in q. Its
successors under the controller's input j = choice[q, c] are (c′, δ(q, σ′), σ′) for every
successor cell c′ of (c, j) and every letter σ′ that c′ allows. A node where the controller has
no winning input is a dead end. Each node carries its single letter, so every path of the graph
is a run of the abstraction with a word the real system may produce, and the automaton state
on it is exactly what the runtime computes.

Two checks, neither using the game solver
-----------------------------------------
* :func:`check_parity` (the *certificate*): every cycle of the closed loop must have an even
  largest automaton priority. For each odd priority p: in the subgraph of nodes of priority
  ≤ p, no strongly connected component with a cycle contains a node of priority p. This reuses
  the automaton, not the strategy's derivation.
* :func:`check_formula` (the *model check*): the LTL formula itself, through
  :func:`dqverify.checks.ltl_check.check_ltl` — the negation translated to a nondeterministic
  Büchi automaton by a construction of its own, product with the closed loop, emptiness by
  SCCs, a lasso counterexample when it fails. This shares no code with the translation to a
  parity automaton, so a wrong automaton (or a wrong HOA file) is caught here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit, types
from numba.typed import Dict

from ..abstractions.succ import fill_succ, max_successors, model_arrays
from ..errors import ResourceLimit
from .graphs import bfs_path, tarjan
from .ltl_check import check_ltl
from .results import ControllerCheck, ModelCheck

__all__ = ["AutomatonLoop", "closed_loop", "check_parity", "check_formula", "check_steady",
           "MAX_LOOP_NODES"]

#: most closed-loop nodes built
MAX_LOOP_NODES = 50_000_000


@njit(cache=True)
def _build(model, M, N, delta, q0, winning, choice, cls, l_off, l_let, init_cells, max_nodes, width):
    lo, hi, strides, npts, succ_off, succ, explicit = model
    Q, L = delta.shape
    ids = Dict.empty(key_type=types.int64, value_type=types.int64)
    # room for every initial node (a cell gives one per letter of its class), then doubled
    # as needed
    per = 1
    for k in range(len(l_off) - 1):
        per = max(per, l_off[k + 1] - l_off[k])
    size = max(1024, len(init_cells) * per)
    cell = np.empty(size, np.int64)
    state = np.empty(size, np.int64)
    letter = np.empty(size, np.int64)
    n = 0
    for c in init_cells:
        k = cls[c]
        for y in range(l_off[k], l_off[k + 1]):
            s = l_let[y]
            q = delta[q0, s]
            key = (q * L + s) * N + c
            if key not in ids:
                ids[key] = n
                cell[n] = c
                state[n] = q
                letter[n] = s
                n += 1
    n_init = n
    off = [0]
    tgt = []
    buf = np.empty(width, np.int64)
    cur = np.empty(lo.shape[1], np.int64)
    v = 0
    overflow = False
    while v < n:
        c, q = cell[v], state[v]
        if winning[q, c] and choice[q, c] >= 0:
            m = fill_succ(lo, hi, strides, npts, succ_off, succ, explicit, c * M + choice[q, c],
                          buf, cur)
            for t in range(m):
                c2 = buf[t]
                k = cls[c2]
                for y in range(l_off[k], l_off[k + 1]):
                    s = l_let[y]
                    q2 = delta[q, s]
                    key = (q2 * L + s) * N + c2
                    w = ids.get(key, -1)
                    if w < 0:
                        if n >= max_nodes:
                            overflow = True
                            break
                        w = n
                        ids[key] = n
                        if n == len(cell):
                            cell = np.concatenate((cell, np.empty(n, np.int64)))
                            state = np.concatenate((state, np.empty(n, np.int64)))
                            letter = np.concatenate((letter, np.empty(n, np.int64)))
                        cell[n] = c2
                        state[n] = q2
                        letter[n] = s
                        n += 1
                    tgt.append(w)
        off.append(len(tgt))
        v += 1
    out_off = np.array(off, np.int64)
    out_tgt = np.empty(len(tgt), np.int64)
    for i in range(len(tgt)):
        out_tgt[i] = tgt[i]
    return out_off, out_tgt, cell[:n].copy(), state[:n].copy(), letter[:n].copy(), n_init, \
        overflow


@dataclass
class AutomatonLoop:
    """The reachable closed loop: CSR ``off``/``tgt``; per node its ``cell``, automaton
    ``state`` and ``letter``; nodes ``0..n_init-1`` are the initial ones; ``dead`` marks the
    nodes where the controller has no winning input; ``any_node`` is the node "anything from
    here" (runs that reach it are accepted whatever follows), or -1."""

    off: np.ndarray
    tgt: np.ndarray
    cell: np.ndarray
    state: np.ndarray
    letter: np.ndarray
    n_init: int
    dead: np.ndarray
    seconds: float
    any_node: int = -1

    @property
    def n_nodes(self) -> int:
        return len(self.cell)

    @property
    def n_edges(self) -> int:
        return len(self.tgt)


def _class_letters(ctrl):
    L = ctrl.automaton.n_letters
    s = np.arange(L)
    rows = [s[((s & mu) == mu) & ((s & ~ma) == 0)] for mu, ma in zip(ctrl.class_must,
                                                                       ctrl.class_may)]
    off = np.zeros(len(rows) + 1, np.int64)
    off[1:] = np.cumsum([len(r) for r in rows])
    return off, np.concatenate(rows).astype(np.int64) if rows else np.zeros(0, np.int64)


def closed_loop(ctrl, model, initial_cells) -> AutomatonLoop:
    """The closed loop of the automaton controller ``ctrl`` on ``model`` from the cells
    ``initial_cells`` (automaton in its initial state before the first letter)."""
    t0 = time.perf_counter()
    arrays = model_arrays(model)
    l_off, l_let = _class_letters(ctrl)
    width = max_successors(model)
    off, tgt, cell, state, letter, n_init, overflow = _build(
        arrays, model.n_inputs, model.n_cells, ctrl.automaton.delta.astype(np.int64),
        ctrl.automaton.initial, ctrl.winning, ctrl.choice, ctrl.cell_class.astype(np.int64),
        l_off, l_let, np.asarray(initial_cells, np.int64), MAX_LOOP_NODES, width)
    if overflow:
        raise ResourceLimit(f"the closed loop has more than {MAX_LOOP_NODES} nodes")
    # where the automaton accepts every continuation the controller stops (choice −1): such a
    # node moves to one extra node, "anything from here", with every letter and a self loop
    univ = ctrl.automaton.verdicts() == 1
    stop = ctrl.winning[state, cell] & (ctrl.choice[state, cell] < 0) & univ[state]
    dead = ~(ctrl.winning[state, cell] & (ctrl.choice[state, cell] >= 0)) & ~stop
    n = len(cell)
    any_node = -1
    if stop.any():
        any_node = n
        counts = np.diff(off)
        counts[stop] = 1
        counts = np.append(counts, 1)
        new_off = np.zeros(n + 2, np.int64)
        new_off[1:] = np.cumsum(counts)
        new_tgt = np.empty(new_off[-1], np.int64)
        keep = ~stop
        src_rows = np.repeat(np.arange(n), np.diff(off))
        dst_pos = new_off[src_rows] + (np.arange(len(tgt)) - off[src_rows])
        sel = keep[src_rows]
        new_tgt[dst_pos[sel]] = tgt[sel]
        new_tgt[new_off[np.flatnonzero(stop)]] = any_node
        new_tgt[new_off[n]] = any_node
        off, tgt = new_off, new_tgt
        cell = np.append(cell, -1)
        state = np.append(state, -1)
        letter = np.append(letter, -1)
        dead = np.append(dead, False)
    return AutomatonLoop(off, tgt, cell, state, letter, int(n_init), dead,
                         time.perf_counter() - t0, any_node)


def _lasso(loop, mask, comp, members_mask, start_from):
    """(prefix, cycle) node lists: a path from an initial node to a node of members_mask and a
    cycle through it inside the component."""
    v = int(np.flatnonzero(members_mask)[0])
    allm = np.ones(loop.n_nodes, bool)
    prefix = []
    for s in range(loop.n_init):
        p = bfs_path(loop.off, loop.tgt, s, v, allm)
        if len(p):
            prefix = p.tolist()[:-1]
            break
    inside = comp == comp[v]
    cyc = []
    for e in range(loop.off[v], loop.off[v + 1]):
        w = int(loop.tgt[e])
        if inside[w] and mask[w]:
            back = bfs_path(loop.off, loop.tgt, w, v, inside & mask)
            if len(back):
                cyc = [v] + back.tolist()[:-1]
                break
    return prefix, cyc


def _describe(loop, nodes, atoms):
    out = []
    for v in nodes:
        if loop.state[v] < 0:
            out.append({"cell": None, "automaton_state": None, "letter": "any (accepted)"})
            continue
        s = int(loop.letter[v])
        out.append({"cell": int(loop.cell[v]), "automaton_state": int(loop.state[v]),
                    "letter": [a for k, a in enumerate(atoms) if (s >> k) & 1]})
    return out


def check_parity(loop: AutomatonLoop, dpa) -> ControllerCheck:
    """Every cycle of the closed loop has an even largest priority, and no dead end is
    reachable (the certificate of an automaton controller)."""
    t0 = time.perf_counter()

    def result(holds, seconds, **why):
        return ControllerCheck(holds=holds, method="parity condition on every cycle of the "
                               "closed loop (SCCs per odd priority)", states=loop.n_nodes,
                               edges=loop.n_edges, seconds=round(seconds, 6), **why)
    if loop.dead.any():
        v = int(np.flatnonzero(loop.dead)[0])
        return result(False, time.perf_counter() - t0, why="a reachable node has no winning "
                      "input", at=_describe(loop, [v], dpa.atoms))
    real = loop.state >= 0  # the "anything from here" node: runs there are accepted
    pri = np.where(real, dpa.priority[np.maximum(loop.state, 0)], -1)
    for p in sorted(int(x) for x in np.unique(pri[real]) if x % 2 == 1):
        mask = (pri <= p) & real
        comp, ncomp = tarjan(loop.off, loop.tgt, mask)
        src = np.repeat(np.arange(loop.n_nodes), np.diff(loop.off))
        inner = mask[src] & mask[loop.tgt] & (comp[src] == comp[loop.tgt])
        cyclic = np.zeros(ncomp, bool)
        cyclic[comp[src[inner]]] = True  # an edge inside a component: it has a cycle
        bad = (pri == p) & mask & (comp >= 0)
        bad &= cyclic[np.maximum(comp, 0)]
        if bad.any():
            prefix, cyc = _lasso(loop, mask, comp, bad, 0)
            return result(False, time.perf_counter() - t0,
                          why=f"a cycle whose largest automaton priority is {p} (odd)",
                          prefix=_describe(loop, prefix, dpa.atoms),
                          cycle=_describe(loop, cyc, dpa.atoms))
    return result(True, time.perf_counter() - t0 + loop.seconds)


def _simulates(dpa) -> set:
    """{(t, s)}: s simulates t (its priority at least as good for max-even parity, and every
    letter leads to related states), the greatest such relation by refinement over Python
    sets (written apart from :func:`dqverify.games.dpa.simulation_preorder`)."""
    def good(p):  # evens above odds, larger evens and smaller odds better
        return (1, p) if p % 2 == 0 else (0, -p)
    Q = dpa.n_states
    rel = {(t, s) for t in range(Q) for s in range(Q)
           if good(int(dpa.priority[s])) >= good(int(dpa.priority[t]))}
    changed = True
    while changed:
        changed = False
        for t, s in list(rel):
            if any((int(dpa.delta[t, a]), int(dpa.delta[s, a])) not in rel
                   for a in range(dpa.n_letters)):
                rel.discard((t, s))
                changed = True
    return rel


def _steady(dpa, q, shown, landing, rel=None) -> str:
    """"" when the letters ``shown`` between samples and ``landing`` at the next sample are
    steady at automaton state q, else why not: a search over (state, best priority passed,
    largest odd priority passed) with Python sets, written apart from
    :func:`dqverify.games.dpa.steady_pairs`, whose docstring states the condition."""
    rel = _simulates(dpa) if rel is None else rel
    L = [a for a in range(dpa.n_letters) if int(shown) >> a & 1]
    Lam = [a for a in range(dpa.n_letters) if int(landing) >> a & 1]
    pri = [int(x) for x in dpa.priority]
    good = [(1, p) if p % 2 == 0 else (0, -p) for p in pri]
    nxt = lambda s, a: int(dpa.delta[s, a])  # noqa: E731
    none = (-1, 0)

    def move(node, a):
        s, best, odd = node
        t = nxt(s, a)
        return (t, max(best, good[t]), max(odd, pri[t] if pri[t] % 2 else -1))
    seen, todo = {(q, none, -1)}, [(q, none, -1)]
    while todo:
        node = todo.pop()
        for a in L:
            m = move(node, a)
            if m not in seen:
                seen.add(m)
                todo.append(m)
    for sg in Lam:
        target = nxt(q, sg)
        top = max(pri[q], pri[target])
        before = {(q, none, -1)} | {move(node, a) for node in seen for a in L if a != sg}
        for node in sorted(before):
            s2, best, odd = move(node, sg)
            if not all((nxt(target, a), nxt(s2, a)) in rel for a in range(dpa.n_letters)):
                return (f"from state {q}, letters shown between samples and then {sg} lead to "
                        f"state {s2}, which does not simulate {target} (the sampled run's)")
            if best < good[target]:
                return (f"from state {q}, a path of letters shown between samples passes no "
                        f"priority as good as {pri[target]} (state {target}'s)")
            if odd > top:
                return (f"from state {q}, letters shown between samples pass the odd priority "
                        f"{odd}, above both samples' states")
    return ""


def check_steady(loop: AutomatonLoop, ctrl, pipe_letters, M: int) -> str:
    """"" when at every reachable node of the closed loop the controller's input keeps the
    automaton where the sampled run goes whatever letters the flow shows between samples
    (``between_samples = "proven"`` through the automaton), else why not (the first node)."""
    real = np.flatnonzero((loop.state >= 0) & ~loop.dead)
    if not len(real):
        return ""
    q, c = loop.state[real], loop.cell[real]
    j = ctrl.choice[q, c]
    use = j >= 0
    k = np.asarray(pipe_letters.combo)[c[use] * M + j[use]]
    if (k < 0).any():
        return "the controller uses a pair the flow pipes did not examine"
    rel = _simulates(ctrl.automaton)
    for kk, qq in np.unique(np.stack([k, q[use]], axis=1), axis=0).tolist():
        why = _steady(ctrl.automaton, qq, pipe_letters.shown[kk], pipe_letters.landing[kk], rel)
        if why:
            return why
    return ""


def check_formula(loop: AutomatonLoop, formula, atoms) -> ModelCheck:
    """The closed loop against the LTL ``formula`` by :mod:`dqverify.checks.ltl_check`."""
    t0 = time.perf_counter()
    must = loop.letter.astype(np.int64).copy()
    may = must.copy()
    anyv = loop.any_node
    if anyv >= 0:  # every continuation: every letter, forever
        must[anyv] = 0
        may[anyv] = (1 << len(atoms)) - 1
    r = check_ltl(formula, tuple(atoms), loop.off, loop.tgt, must, may,
                  np.arange(loop.n_init))
    why = {} if r.holds else {"why": r.why, "prefix": _describe(loop, r.prefix, atoms),
                              "cycle": _describe(loop, r.cycle, atoms)}
    return ModelCheck(holds=bool(r.holds), states=loop.n_nodes, edges=loop.n_edges,
                      backend=r.backend, method="LTL model check: the negation as a Büchi "
                      "automaton, product with the closed loop, SCC emptiness",
                      buchi_states=r.nba_states, product_states=r.product_nodes,
                      product_edges=r.product_edges, seconds=round(time.perf_counter() - t0, 6),
                      **why)
