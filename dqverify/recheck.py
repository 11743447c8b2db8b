"""``dqverify recheck DIR``: re-check a proof bundle (:mod:`dqverify.io.proof`) without the
synthesizer.

This module is the *trusted base* of a re-checked verdict, written apart from synthesis and
the checks: it imports nothing of dqverify, only numpy, and casadi to evaluate f and the
user's growth-bound expressions, rebuilt from the bundle's instruction lists with an
allow-list of arithmetic operations (a bundle never makes it load code). It

1. verifies the SHA-256 of every file the bundle lists;
2. recomputes, for every pair (memory, cell) the controller uses, the successor box: the
   cell's centre integrated by its own classical RK4 (``substeps`` steps of τ/substeps; one
   step of the map for discrete time), the growth bound r(τ) (``map``: the user's function at
   r₀ = η/2 + z; ``ode``: its RK4 flow; ``auto``: the declared table), widened by z plus the
   declared post error, and SCOTS's cell rule; the recomputed box must lie inside the
   bundle's box (containment on each axis, wrapping on periodic ones), and inside the grid
   on the other axes;
3. recomputes the cells' labels from the sets' boxes (a positive atom: the cell, widened by
   the measurement error, inside one box; a negated one: not touching any box, with a 10⁻¹⁰ contact margin);
   sets with ``where`` constraints keep their declared labels (reported as declared), and
   checks the invariants over states and inputs (``G ψ`` with input atoms) at every used
   (memory, cell, input);
4. re-checks the certificate on the bundle's boxes: for the fixed shapes the local
   conditions of a ranking function / invariant at every winning (memory, cell) — the kept
   predicate holds, every successor wins in the next memory, a ranked memory's value
   decreases strictly until a value-0 cell that lies in its goal, a patrol's next memory is
   the next target's; for automaton controllers the closed loop from the start cells over
   (cell, automaton state, letter) nodes has no dead end and no cycle whose largest
   priority is odd (per odd priority, the strongly connected components of the nodes of
   priority at most p contain no node of priority p with a cycle).

It answers a :class:`Recheck` (``holds`` and the reasons). Successor enumeration is one
vectorised pass per offset inside the widest box, never a loop per cell.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["recheck", "Recheck"]

#: closed contact between a cell and a box counts within this margin (relative, ≥ absolute)
CONTACT = 1e-10


@dataclass
class Recheck:
    """The answer: ``holds``; ``checked`` (what was re-checked), ``declared`` (what was taken
    from the bundle as declared), ``why`` (the first reasons of a refusal)."""

    holds: bool
    checked: list = field(default_factory=list)
    declared: list = field(default_factory=list)
    why: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"holds": self.holds, "checked": self.checked, "declared": self.declared,
                "why": self.why}


class _Refused(Exception):
    pass


def _load(folder: Path):
    doc = json.loads((folder / "bundle.json").read_text())
    if doc.get("format") != "dqverify-proof" or doc.get("version") != 1:
        raise _Refused("not a dqverify proof bundle of version 1")
    if not doc.get("rechecked", False):
        raise _Refused(f"the bundle is not re-checkable: {doc.get('not_rechecked_because')}")
    for name, want in doc["sha256"].items():
        path = folder / name
        if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != want:
            raise _Refused(f"{name}: missing or its SHA-256 differs from bundle.json's")
    with np.load(folder / "arrays.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return doc, arrays


#: the operations a bundle's functions may use (casadi's names), as casadi SX arithmetic
_UNARY = {"OP_ASSIGN": lambda a: a, "OP_NEG": lambda a: -a, "OP_SQ": lambda a: a * a,
          "OP_TWICE": lambda a: 2.0 * a, "OP_INV": lambda a: 1.0 / a,
          "OP_NOT": lambda a: _ca().logic_not(a), "OP_SIGN": lambda a: _ca().sign(a),
          "OP_FABS": lambda a: _ca().fabs(a)}
for _n in ("exp", "log", "sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "floor", "ceil",
           "erf", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "log1p", "expm1"):
    _UNARY["OP_" + _n.upper()] = (lambda name: lambda a: getattr(_ca(), name)(a))(_n)
_BINARY = {"OP_ADD": lambda a, b: a + b, "OP_SUB": lambda a, b: a - b,
           "OP_MUL": lambda a, b: a * b, "OP_DIV": lambda a, b: a / b,
           "OP_POW": lambda a, b: a ** b, "OP_CONSTPOW": lambda a, b: a ** b,
           "OP_LT": lambda a, b: a < b, "OP_LE": lambda a, b: a <= b,
           "OP_EQ": lambda a, b: a == b, "OP_NE": lambda a, b: a != b,
           "OP_AND": lambda a, b: _ca().logic_and(a, b),
           "OP_OR": lambda a, b: _ca().logic_or(a, b),
           "OP_IF_ELSE_ZERO": lambda a, b: _ca().if_else(a, b, 0)}
for _n in ("fmod", "copysign", "fmin", "fmax", "atan2", "hypot"):
    _BINARY["OP_" + _n.upper()] = (lambda name: lambda a, b: getattr(_ca(), name)(a, b))(_n)


def _ca():
    import casadi as ca  # the one dependency beyond numpy: f and the growth bound
    return ca


def _casadi(folder, name):
    """The bundle's function ``name`` (f.json, growth.json) rebuilt as a casadi SX Function
    from its instruction list, every operation from the allow-list above."""
    ca = _ca()
    prog = json.loads((folder / name).read_text())
    args = [ca.SX.sym(f"a{k}", int(m)) for k, m in enumerate(prog["inputs"])]
    outs = [ca.SX.zeros(int(m)) for m in prog["outputs"]]
    w = {}
    for op, o, i, c in prog["code"]:
        if op == "OP_INPUT":
            w[o] = args[i[0]][i[1]]
        elif op == "OP_OUTPUT":
            outs[o[0]][o[1]] = w[i[0]]
        elif op == "OP_CONST":
            w[o] = ca.SX(float(c))
        elif op in _UNARY and len(i) >= 1:
            w[o] = _UNARY[op](w[i[0]])
        elif op in _BINARY and len(i) >= 2:
            w[o] = _BINARY[op](w[i[0]], w[i[1]])
        else:
            raise _Refused(f"{name}: operation {op!r} is not one a bundle may use")
    return _Batched(ca.Function(name.split(".")[0], args, outs))


#: rows evaluated per casadi call, and its threads
CHUNK, THREADS = 1 << 16, 2


class _Batched:
    """A casadi Function with its ``map`` over a chunk of rows built once per chunk size (an
    RK4 of N steps evaluates it 4N times on the same sizes)."""

    def __init__(self, fn):
        self.fn, self.maps = fn, {}

    def mapped(self, size):
        if size not in self.maps:
            self.maps[size] = self.fn.map(size, "thread", THREADS)
        return self.maps[size]


def _eval(fn: _Batched, *args):
    """fn on rows (P×k each), vectorised by casadi's map in chunks: (P, n)."""
    P = len(args[0])
    out = np.empty((P, fn.fn.size1_out(0)))
    for a in range(0, P, CHUNK):
        b = min(P, a + CHUNK)
        r = fn.mapped(b - a)(*[np.ascontiguousarray(x[a:b].T) for x in args])
        out[a:b] = np.asarray(r, np.float64).reshape(-1, b - a).T
    return out


def _rk4(fn, s, extra, h, steps):
    """Classical RK4 of fn(state, *extra), in the operation order of the abstraction's."""
    for _ in range(steps):
        k1 = _eval(fn, s, *extra)
        k2 = _eval(fn, s + h / 2 * k1, *extra)
        k3 = _eval(fn, s + h / 2 * k2, *extra)
        k4 = _eval(fn, s + h * k3, *extra)
        s = s + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def _grid(doc):
    g = doc["grid"]
    first, eta = np.array(g["first"], float), np.array(g["eta"], float)
    npts, per = np.array(g["npts"], np.int64), np.array(g["periodic"], bool)
    strides = np.concatenate([[1], np.cumprod(npts[:-1])]).astype(np.int64)
    return first, eta, npts, per, strides


def _coords(ids, npts, strides):
    return (ids[:, None] // strides[None, :]) % npts[None, :]


def _boxes_ok(folder, doc, arrays, res):
    """Step 2: the recomputed box of every used pair inside the bundle's."""
    first, eta, npts, per, strides = _grid(doc)
    U = np.array(doc["inputs"], float)
    win, choice = arrays["winning"], arrays["choice"]
    q, c = np.nonzero(win & (choice >= 0))
    j = choice[q, c]
    if len(c) and (j.max() >= len(U) or j.min() < 0):
        raise _Refused("a choice names no input")
    co = _coords(c, npts, strides)
    X = first + co * eta
    u = U[j]
    f = _casadi(folder, "f.json")
    tau, steps = float(doc["tau"]), int(doc["substeps"])
    y = _eval(f, X, u) if doc["discrete"] else _rk4(f, X, (u,), tau / float(steps), steps)
    gr = doc["growth"]
    r0 = np.broadcast_to(np.array(gr["r0"], float), X.shape)
    if gr["kind"] == "auto":
        r = np.array(gr["table_declared"], float)[j]
        res.declared.append("the automatic growth bound r(tau) per input (numbers)")
    elif gr["kind"] == "map":
        r = _eval(_casadi(folder, "growth.json"), r0, X, u)
    elif gr["kind"] == "ode":
        r = _rk4(_casadi(folder, "growth.json"), np.array(r0), (X, u), tau / float(steps),
                 steps)
    else:
        raise _Refused(f"growth bound kind {gr['kind']!r} is not re-checked")
    w = np.array(doc["margin_z"], float) + np.array(doc["post_error_declared"], float)
    if np.any(w > np.array(doc["margin_z"], float)):
        res.declared.append("the proven bound on the RK4 error of the posts (numbers)")
    left, right = y - r - w, y + r + w
    if not (np.all(np.isfinite(left)) and np.all(np.isfinite(right)) and np.all(r >= 0)):
        raise _Refused("a post or a growth bound is not finite (or negative)")
    a = np.floor((left - first + eta / 2.0) / eta).astype(np.int64)
    b = np.floor((right - first + eta / 2.0) / eta).astype(np.int64)
    lo, hi = arrays["box_lo"][q, c], arrays["box_hi"][q, c]
    # the box inside the state space, strictly (a state on its outer edge has no cell)
    inside = (left > first - eta / 2.0) & (right < first + eta * (npts - 1) + eta / 2.0)
    if np.any(~inside[:, ~per]):
        k = int(np.flatnonzero((~inside[:, ~per]).any(axis=1))[0])
        raise _Refused(f"the successors of cell {int(c[k])} under input {int(j[k])} leave the "
                       "grid")
    wide = b - a + 1 >= npts  # a whole periodic axis: the bundle's box must be whole too
    off_a = np.where(per, np.mod(a - lo, npts), a - lo)
    span = hi - lo
    ok = np.where(per & wide, span >= npts - 1, (off_a >= 0) & (off_a + (b - a) <= span))
    if not ok.all():
        k = int(np.flatnonzero(~ok.all(axis=1))[0])
        raise _Refused(f"the successor box of cell {int(c[k])} (memory {int(q[k])}) under "
                       f"input {int(j[k])} is not inside the bundle's: recomputed "
                       f"{a[k].tolist()}..{b[k].tolist()}, bundle {lo[k].tolist()}.."
                       f"{hi[k].tolist()}")
    res.checked.append(f"{len(c)} successor boxes recomputed from f (RK4, {steps} steps) and "
                       f"the growth bound, each inside the bundle's")


def _labels(doc, arrays, res):
    """Step 3: inner/outer masks of every set, from its boxes (cells widened by the
    measurement error, ``label_margin``)."""
    first, eta, npts, per, strides = _grid(doc)
    N = int(np.prod(npts))
    co = _coords(np.arange(N), npts, strides)
    z = np.array(doc["label_margin"], float)
    clo = first + (co - 0.5) * eta - z
    chi = first + (co + 0.5) * eta + z
    inner, outer = {}, {}
    for name, boxes in doc["sets"].items():
        if name in doc["labels_declared"]:
            inner[name] = arrays[f"inner_{name}"].astype(bool)
            outer[name] = arrays[f"outer_{name}"].astype(bool)
            continue
        i = np.zeros(N, bool)
        o = np.zeros(N, bool)
        for lo, hi in boxes:
            lo, hi = np.array(lo, float), np.array(hi, float)
            i |= np.all((lo <= clo) & (chi <= hi), axis=1)
            m = CONTACT * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
            o |= np.all(((lo - m) <= chi) & (clo <= (hi + m)), axis=1)
        inner[name], outer[name] = i, o
    if doc["labels_declared"]:
        res.declared.append("the cell labels of the sets with where constraints: "
                            + ", ".join(doc["labels_declared"]))
    res.checked.append(f"the labels of {len(doc['sets'])} set(s) on {N} cells")
    return inner, outer


def _holds(expr, inner, outer, N, positive=True):
    """Cells (of N) where the predicate surely holds (negations pushed to the atoms);
    ``inner``/``outer`` may also be masks over any N items (the used pairs of
    :func:`_input_invariants`)."""
    if isinstance(expr, bool):
        return np.full(N, expr if positive else not expr)
    if isinstance(expr, str):
        if expr not in inner:
            raise _Refused(f"the predicate names an unknown set {expr!r}")
        return inner[expr].copy() if positive else ~outer[expr]
    op, *args = expr
    if op == "not":
        return _holds(args[0], inner, outer, N, not positive)
    a, b = (_holds(x, inner, outer, N, positive) for x in args)
    if op == "and":
        return (a & b) if positive else (a | b)
    if op == "or":
        return (a | b) if positive else (a & b)
    raise _Refused(f"unknown predicate operator {op!r}")


def _input_invariants(doc, arrays, inner, outer, res):
    """G ψ over states and inputs: at every used pair (memory, cell, input) ψ surely holds,
    its state atoms by the cell's labels, its input atoms at the input (each box grown by the
    set's lattice tolerance)."""
    invs = doc.get("input_invariants") or []
    if not invs:
        return
    U = np.array(doc["inputs"], float)
    win, choice = arrays["winning"], arrays["choice"]
    q, c = np.nonzero(win & (choice >= 0))
    j = choice[q, c]
    pin = {k: v[c] for k, v in inner.items()}
    pout = {k: v[c] for k, v in outer.items()}
    for name, s in doc["input_sets"].items():
        tol = np.array(s["tol"], float)
        m = np.zeros(len(U), bool)
        for lo, hi in s["boxes"]:
            m |= np.all((U >= np.array(lo, float) - tol) & (U <= np.array(hi, float) + tol),
                        axis=1)
        pin[name] = pout[name] = m[j]
    for psi in invs:
        bad = ~_holds(psi, pin, pout, len(c))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise _Refused(f"cell {int(c[k])} (memory {int(q[k])}) uses input {int(j[k])}, "
                           "where an invariant over states and inputs does not surely hold")
    res.checked.append(f"{len(invs)} invariant(s) over states and inputs at {len(c)} used "
                       "pairs")


def _successors(arrays, doc, q, c):
    """(pair index, successor cell) of every cell in the bundle's boxes of the pairs (q, c):
    one vectorised pass per offset inside the widest box."""
    first, eta, npts, per, strides = _grid(doc)
    lo, hi = arrays["box_lo"][q, c], arrays["box_hi"][q, c]
    span = hi - lo
    if len(c) and np.any(span < 0):
        raise _Refused("a used pair has an empty successor box")
    widest = span.max(axis=0) if len(c) else np.zeros(len(npts), np.int64)
    pid, succ = [], []
    for off in itertools.product(*[range(int(w) + 1) for w in widest]):
        off = np.array(off, np.int64)
        sel = np.all(off <= span, axis=1)
        x = lo[sel] + off
        x = np.where(per, np.mod(x, npts), x)
        if np.any((x < 0) | (x >= npts)):
            raise _Refused("a successor box leaves the grid")
        pid.append(np.flatnonzero(sel))
        succ.append((x * strides).sum(axis=1))
    return (np.concatenate(pid) if pid else np.zeros(0, np.int64),
            np.concatenate(succ) if succ else np.zeros(0, np.int64))


def _fixed(doc, arrays, inner, outer, res):
    """Step 4, fixed shapes: the local conditions of the certificate."""
    cert = doc["certificate"]
    win, choice, nxt = arrays["winning"], arrays["choice"], arrays["next_memory"]
    value, ranked, mode = arrays["value"], arrays["ranked"], arrays["mode_of"]
    K, N = win.shape
    keep = np.ones(N, bool) if cert["keep"] is None else _holds(cert["keep"], inner, outer, N)
    q, c = np.nonzero(win)
    if np.any(~keep[c]):
        k = int(np.flatnonzero(~keep[c])[0])
        raise _Refused(f"winning cell {int(c[k])} does not surely satisfy what is kept")
    v, j, m2 = value[q, c], choice[q, c], nxt[q, c]
    rk = ranked[q]
    if np.any(rk & (v < 0)):
        raise _Refused("a ranked winning cell has no value")
    at = rk & (v == 0)
    goal = np.zeros((K, N), bool)
    for m, gexpr in enumerate(cert["goals"]):
        if gexpr is not None:
            goal[m] = _holds(gexpr, inner, outer, N)
    if np.any(at & ~goal[q, c]):
        k = int(np.flatnonzero(at & ~goal[q, c])[0])
        raise _Refused(f"cell {int(c[k])} has value 0 in memory {int(q[k])} but is not surely "
                       "in its goal")
    terminal = at & (j < 0)
    if np.any(terminal) and not cert["terminal_ok"]:
        raise _Refused("a value-0 cell stops though the formula goes on")
    moving = ~terminal
    if np.any(moving & (j < 0)):
        raise _Refused("a winning cell has no input")
    if np.any(moving & ((m2 < 0) | (m2 >= K))):
        raise _Refused("a next memory is out of range")
    n_modes = int(mode.max()) + 1
    cyc = at & moving & bool(cert["cyclic"])
    if np.any(cyc & (mode[np.maximum(m2, 0)] != (mode[q] + 1) % n_modes)):
        raise _Refused("a patrol leaves a target for another than the next")
    same = rk & (v > 0)
    if np.any(same & (mode[np.maximum(m2, 0)] != mode[q])):
        raise _Refused("a ranked memory changes mode before its goal")
    qq, cc = q[moving], c[moving]
    pid, succ = _successors(arrays, doc, qq, cc)
    mm, vv = m2[moving][pid], v[moving][pid]
    bad = ~win[mm, succ]
    bad |= (rk[moving][pid] & (vv > 0)) & (value[mm, succ] >= vv)
    if bad.any():
        k = int(pid[np.flatnonzero(bad)[0]])
        raise _Refused(f"a successor of cell {int(cc[k])} (memory {int(qq[k])}) leaves the "
                       "winning set or does not decrease the ranking")
    res.checked.append(f"the certificate's local conditions at {len(c)} winning (memory, "
                       f"cell) pairs over {len(succ)} successors")


def _scc(n, src, dst):
    """Strongly connected components (labels) and whether each has a cycle; iterative."""
    order = np.argsort(src, kind="stable")
    src, dst = src[order], dst[order]
    off = np.zeros(n + 1, np.int64)
    np.add.at(off, src + 1, 1)
    off_a = np.cumsum(off)
    # the search itself on Python lists: element access to numpy arrays costs ~10x more
    off, nxt = off_a.tolist(), dst.tolist()
    index = [-1] * n
    low = [0] * n
    on = [False] * n
    comp_l = [-1] * n
    stack, counter, ncomp = [], 0, 0
    for root in range(n):
        if index[root] >= 0:
            continue
        work = [(root, off[root])]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on[root] = True
        while work:
            v, e = work[-1]
            if e < off[v + 1]:
                work[-1] = (v, e + 1)
                w = nxt[e]
                if index[w] < 0:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on[w] = True
                    work.append((w, off[w]))
                elif on[w]:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                while True:
                    w = stack.pop()
                    on[w] = False
                    comp_l[w] = ncomp
                    if w == v:
                        break
                ncomp += 1
    comp = np.array(comp_l, np.int64)
    size = np.bincount(comp, minlength=ncomp)
    cyclic = size > 1
    self_loop = src == dst
    cyclic[comp[src[self_loop]]] = True
    return comp, cyclic


def _automaton(doc, arrays, inner, outer, res):
    """Step 4, automaton controllers: the closed loop's parity condition."""
    aut = doc["automaton"]
    atoms = aut["atoms"]
    delta, pr = arrays["delta"], arrays["priority"]
    win, choice = arrays["winning"], arrays["choice"]
    Q, N = win.shape
    L = delta.shape[1]
    if L != 1 << len(atoms):
        raise _Refused("the automaton's letters do not match its atoms")
    must = np.zeros(N, np.int64)
    may = np.zeros(N, np.int64)
    for b, a in enumerate(atoms):
        if a not in inner:
            raise _Refused(f"atom {a!r} names no set of the bundle")
        must |= inner[a].astype(np.int64) << b
        may |= outer[a].astype(np.int64) << b
    letters = np.arange(L)
    everything = np.zeros(Q, bool)
    everything[aut["accepting_everything"]] = True
    # nodes (q, cell, letter) as q·N·L + cell·L + letter, built level by level
    start = np.flatnonzero(arrays["start_winning"])
    q0 = int(aut["initial"])
    fits = lambda cells: ((letters[None, :] & must[cells, None]) == must[cells, None]) & \
        ((letters[None, :] & ~may[cells, None]) == 0)  # noqa: E731
    r, s = np.nonzero(fits(start))
    cells, lets = start[r], letters[s]
    frontier = np.unique(delta[q0, lets] * N * L + cells * L + lets)
    seen = frontier
    srcs, dsts = [], []
    while len(frontier):
        q, rest = frontier // (N * L), frontier % (N * L)
        c = rest // L
        stop = everything[q] & win[q, c] & (choice[q, c] < 0)
        dead = ~(win[q, c] & ((choice[q, c] >= 0) | stop))
        if dead.any():
            k = int(np.flatnonzero(dead)[0])
            raise _Refused(f"a reachable node (cell {int(c[k])}, automaton state {int(q[k])}) "
                           "has no winning input")
        go = ~stop
        pid, succ = _successors(arrays, doc, q[go], c[go])
        qs = q[go][pid]
        rr, ss = np.nonzero(fits(succ))
        tgt = delta[qs[rr], letters[ss]] * N * L + succ[rr] * L + letters[ss]
        srcs.append(frontier[go][pid][rr])
        dsts.append(tgt)
        frontier = np.setdiff1d(tgt, seen)
        seen = np.union1d(seen, frontier)
    nodes = seen
    src = np.searchsorted(nodes, np.concatenate(srcs)) if srcs else np.zeros(0, np.int64)
    dst = np.searchsorted(nodes, np.concatenate(dsts)) if dsts else np.zeros(0, np.int64)
    npr = pr[nodes // (N * L)]
    for p in np.unique(npr[npr % 2 == 1]):
        keep = npr <= p
        e = keep[src] & keep[dst]
        ids = np.flatnonzero(keep)
        sub = np.full(len(nodes), -1, np.int64)
        sub[ids] = np.arange(len(ids))
        comp, cyclic = _scc(len(ids), sub[src[e]], sub[dst[e]])
        top = npr[ids] == p
        if np.any(top & cyclic[comp]):
            raise _Refused(f"the closed loop has a cycle whose largest priority is {int(p)} "
                           "(odd)")
    res.checked.append(f"the parity condition on the closed loop: {len(nodes)} nodes, "
                       f"{len(src)} edges from {len(start)} start cells")


def _initial(doc, arrays, res):
    """The verdict's claim about the initial state: "holds" needs its cell (SCOTS's rule) in
    the winning domain of an initial memory; other verdicts are the domain's certificate."""
    first, eta, npts, per, strides = _grid(doc)
    x = doc.get("initial_state")
    if doc["verdict"] != "holds":
        res.declared.append(f"the verdict {doc['verdict']!r}: the re-check covers the winning "
                            "domain's certificate, not that no controller exists elsewhere")
        return
    if x is None:
        res.checked.append("no initial state: the claim is the winning domain's")
        return
    x = np.array(x, float)
    lo = first - eta / 2.0
    x = np.where(per, lo + np.mod(x - lo, npts * eta), x)
    c = np.floor((x - first + eta / 2.0) / eta).astype(np.int64)
    if np.any((c < 0) | (c >= npts)):
        raise _Refused("the initial state is outside the grid")
    cell = int((c * strides).sum())
    if "automaton" in doc:
        ok = bool(arrays["start_winning"][cell])
    else:
        ok = bool((arrays["winning"][:, cell] & arrays["initial"]).any())
    if not ok:
        raise _Refused(f"the verdict is 'holds' but the initial state's cell {cell} is not in "
                       "the winning domain")
    res.checked.append(f"the initial state's cell {cell} is in the winning domain")


def recheck(folder) -> Recheck:
    """Re-check the proof bundle in ``folder`` (module docstring)."""
    folder = Path(folder)
    res = Recheck(False)
    try:
        doc, arrays = _load(folder)
        res.checked.append("the SHA-256 of " + ", ".join(sorted(doc["sha256"])))
        _boxes_ok(folder, doc, arrays, res)
        inner, outer = _labels(doc, arrays, res)
        _input_invariants(doc, arrays, inner, outer, res)
        if "automaton" in doc:
            _automaton(doc, arrays, inner, outer, res)
        else:
            _fixed(doc, arrays, inner, outer, res)
        _initial(doc, arrays, res)
        res.holds = True
    except _Refused as e:
        res.why.append(str(e))
    except (OSError, KeyError, ValueError, TypeError, IndexError) as e:
        res.why.append(f"a malformed bundle: {type(e).__name__}: {e}")
    return res
