"""Independent oracle: the quadrotor4d controller run on the exact dynamics, its formula
checked at every sample and between samples.

Written from ``docs/controller-format.md`` (the file, the cell numbering, the automaton
runtime), ``docs/ltl.md`` ("Controllers with automaton memory", "Labels") and the problem as
OmegaThreads states it (``examples/quadrotor4d``, restated in ``specs/quadrotor4d.toml``)
only. It does not import ``dqverify``: the controller file is read with ``numpy.load``, the
automaton is driven by letters computed here from the five boxes, and the dynamics are solved
in closed form.

The problem
-----------
State (x1, v1, x2, v2), input (u1, u2); x1' = v1, v1' = 9.8 u1, x2' = v2, v2' = 9.8 u2,
the input held constant over each sampling period tau = 0.1 (zero-order hold). Over one period,
for 0 <= t <= tau::

    x(t) = x + v t + 4.9 u t^2,        v(t) = v + 9.8 u t.

The simulation is done in exact rational arithmetic (``fractions.Fraction``): tau = 1/10 and
9.8 = 49/5 exactly, the initial state and the inputs are the floats given (exact binary
fractions), so the trajectory below is the true one of the continuous system under that input
sequence -- no integrator, no rounding. The controller *measures* ``float(x)`` (a rounding of
at most half an ulp, i.e. a measurement error of ~1e-16).

Sets (closed boxes over (x1, v1, x2, v2)); all five share v1, v2 in [-1, 1] and x2 in [0, 5]
and differ in x1 only:

====  =================
p0    x1 in [0, 1.5]
p3    x1 in [1.5, 1.501]
p1    x1 in [1.501, 3.499]
p4    x1 in [3.499, 3.5]
p2    x1 in [3.5, 5]
====  =================

The formula and what must hold forever
--------------------------------------
``phi = (((A -> G U5) & A) | ((p0 -> G U3) & p0)) & !p3`` with ``A = p1|p2|p4``,
``U5 = p0|p1|p2|p3|p4``, ``U3 = p0|p1|p3``. The only temporal operator is G, applied to state
predicates, and everything else is evaluated at the initial state x_0. So ``phi`` holds on a
run iff x_0 is not in p3 and

* if A(x_0): the first disjunct is ``G U5``; the second needs p0(x_0) and then ``G U3``, which
  implies ``G U5`` -- so the run must satisfy ``G U5``;
* else if p0(x_0): the first disjunct is false (A(x_0) is not true), the second is ``G U3``;
* else: phi is false whatever happens (an *initial-condition* violation).

(A and p0 are disjoint anyway: p0 has x1 <= 1.5 and A has x1 >= 1.501.)

The unions are boxes. Their x1 intervals are closed and consecutive ones share an endpoint
(1.5, 1.501, 3.499, 3.5), so

* U5 = p0|p1|p2|p3|p4 = [0, 5] x [-1, 1] x [0, 5] x [-1, 1];
* U3 = p0|p1|p3 = [0, 1.5] u [1.5, 1.501] u [1.501, 3.499] = [0, 3.499] in x1, the same box
  otherwise.

:func:`union_box` computes this from the boxes (and refuses a union that is not a box), and
the module asserts the two results above at import.

Because the required set is a box B = I_1 x ... x I_4, the continuous trajectory stays in B
over a period iff each coordinate's range over [0, tau] lies in its interval I_k. Each x_k(t)
is a polynomial of degree <= 2 in t, so its range over [0, tau] is spanned by its values at
t = 0, t = tau and, when the vertex t* = -v/(9.8 u) lies inside (0, tau), at t*
(value x - v^2 / (19.6 u)); the velocities are affine, so the endpoints suffice. This is an
exact test (not only a sufficient one), done on exact rationals. "G" is checked at every sample
and on every period in between; the sample x_0 is included (position 0 of the word).

The controller runtime (docs/controller-format.md, kind ``automaton``)
---------------------------------------------------------------------
* cell of x: ``c_k = floor((x_k - first_k + eta_k/2) / eta_k)`` (periodic coordinates wrapped
  into ``[first - eta/2, first - eta/2 + npts*eta)``), outside the grid when some c_k is not
  in ``0..npts_k-1``; id = ``c_0 + npts_0 (c_1 + npts_1 (c_2 + ...))``;
* packed bits most significant bit first (``np.unpackbits(..., axis=-1, count=N)``);
* the run starts in ``meta.automaton.initial`` at a cell with ``start_winning``;
* at every sample: the letter sigma of the measured state (bit b set iff x lies in the set
  ``atoms[b]``, tested here on the boxes directly), ``q = automaton_delta[q, sigma]`` *first*,
  then ``inputs[choice[q, cell]]``, with ``winning[q, cell]``. A cell outside the grid, a cell
  not in ``winning[q]`` or ``choice < 0`` is a refusal, reported as a failure (this formula is
  never decided by a finite prefix, so the "done" states of docs/ltl.md, where the controller
  stops with no input, cannot be reached by a correct controller).

The runtime also checks the cell's labels: the real letter must satisfy
``must <= sigma <= may`` (``class_must`` / ``class_may`` of ``cell_class[cell]``), which is what
docs/ltl.md ("Labels") promises for every point of a cell.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

__all__ = ["TAU", "SETS", "U5", "U3", "union_box", "required_union", "ControllerFile",
           "Refusal", "RunResult", "period_range", "check_period", "simulate",
           "pick_initial_states", "check_controller"]

# ------------------------------------------------------------------ the problem
TAU = Fraction(1, 10)
GRAVITY = Fraction(49, 5)          # 9.8
DIM = 4                            # (x1, v1, x2, v2)
POS_VEL = ((0, 1), (2, 3))         # (position, velocity) index pairs; input k drives pair k


def _box(x1lo, x1hi):
    lo = (Fraction(x1lo), Fraction(-1), Fraction(0), Fraction(-1))
    hi = (Fraction(x1hi), Fraction(1), Fraction(5), Fraction(1))
    return lo, hi


#: name -> (lo, hi), exact decimals of the problem statement
SETS = {
    "p0": _box("0", "1.5"),
    "p1": _box("1.501", "3.499"),
    "p2": _box("3.5", "5"),
    "p3": _box("1.5", "1.501"),
    "p4": _box("3.499", "3.5"),
}


def union_box(names) -> tuple:
    """The union of the named boxes as one box (lo, hi), or ValueError when it is not one.

    The boxes must agree in every coordinate but one, and their intervals in that coordinate,
    sorted, must each start at or before the end of the previous ones (closed intervals: a
    shared endpoint joins them)."""
    boxes = [SETS[n] for n in names]
    differ = [k for k in range(DIM) if len({(b[0][k], b[1][k]) for b in boxes}) > 1]
    if len(differ) > 1:
        raise ValueError(f"union of {names} differs in coordinates {differ}: not a box")
    lo, hi = list(boxes[0][0]), list(boxes[0][1])
    if differ:
        k = differ[0]
        ivs = sorted((b[0][k], b[1][k]) for b in boxes)
        a, b = ivs[0]
        for c, d in ivs[1:]:
            if c > b:
                raise ValueError(f"union of {names}: gap ({b}, {c}) in coordinate {k}")
            b = max(b, d)
        lo[k], hi[k] = a, b
    return tuple(lo), tuple(hi)


U5 = union_box(["p0", "p1", "p2", "p3", "p4"])
U3 = union_box(["p0", "p1", "p3"])
assert U5 == ((0, -1, 0, -1), (5, 1, 5, 1)), U5
assert U3 == ((0, -1, 0, -1), (Fraction("3.499"), 1, 5, 1)), U3


def inside(box, x) -> bool:
    """x (exact or float coordinates) in the closed box (lo, hi)."""
    lo, hi = box
    return all(lo[k] <= x[k] <= hi[k] for k in range(DIM))


def required_union(x0):
    """(name, box) of the union that must hold forever from the initial state x0, or
    (None, reason) when the initial-state part of the formula already fails (module doc)."""
    if inside(SETS["p3"], x0):
        return None, "initial state in p3 (the formula requires !p3)"
    if any(inside(SETS[n], x0) for n in ("p1", "p2", "p4")):
        return "p0|p1|p2|p3|p4", U5
    if inside(SETS["p0"], x0):
        return "p0|p1|p3", U3
    return None, "initial state in none of p0, p1, p2, p4"


# ------------------------------------------------------------------ the controller file
class Refusal(Exception):
    """The controller has no input here (outside the grid or the winning domain, choice -1)."""


class ControllerFile:
    """A ``controller.npz`` of kind ``automaton``, read as docs/controller-format.md says.

    ``ControllerFile.load(path)``; then ``start(x)``, ``step(x) -> (u, info)``. The arrays are
    plain attributes so that a test can corrupt them (fault injection)."""

    def __init__(self, meta, inputs, choice, winning, start_winning, delta, cell_class,
                 class_must, class_may):
        if meta.get("format") != "dqverify-controller" or meta.get("version") != 2:
            raise ValueError(f"not a version-2 dqverify controller: {meta.get('format')!r} "
                             f"{meta.get('version')!r}")
        if meta.get("kind") != "automaton":
            raise ValueError(f"controller kind {meta.get('kind')!r}, this oracle runs 'automaton'")
        g = meta["grid"]
        if g is None:
            raise ValueError("dynamic abstraction (no grid): not supported by this oracle")
        self.meta = meta
        self.first = [float(v) for v in g["first"]]
        self.eta = [float(v) for v in g["eta"]]
        self.npts = [int(v) for v in g["npts"]]
        self.periodic = [bool(v) for v in (g.get("periodic") or [False] * len(self.npts))]
        if len(self.npts) != DIM:
            raise ValueError(f"grid of dimension {len(self.npts)}, expected {DIM}")
        self.N = int(np.prod(self.npts))
        aut = meta["automaton"]
        self.atoms = list(aut["atoms"])
        unknown = [a for a in self.atoms if a not in SETS]
        if unknown:
            raise ValueError(f"atoms {unknown} are not sets of the quadrotor problem")
        self.q0 = int(aut["initial"])
        self.inputs = np.asarray(inputs, dtype=np.float64)
        self.choice = np.asarray(choice)
        self.winning = np.asarray(winning, dtype=bool)
        self.start_winning = np.asarray(start_winning, dtype=bool)
        self.delta = np.asarray(delta)
        self.cell_class = np.asarray(cell_class)
        self.class_must = np.asarray(class_must)
        self.class_may = np.asarray(class_may)
        K = self.delta.shape[0]
        if self.delta.shape != (K, 2 ** len(self.atoms)):
            raise ValueError(f"automaton_delta shape {self.delta.shape}, expected "
                             f"({K}, {2 ** len(self.atoms)})")
        for name, a, shape in (("choice", self.choice, (K, self.N)),
                               ("winning", self.winning, (K, self.N)),
                               ("start_winning", self.start_winning, (self.N,)),
                               ("cell_class", self.cell_class, (self.N,))):
            if a.shape != shape:
                raise ValueError(f"{name} has shape {a.shape}, expected {shape}")
        if self.inputs.shape != (int(meta["n_inputs"]), 2):
            raise ValueError(f"inputs shape {self.inputs.shape}")
        # the measured letter is tested on float boxes (the controller sees float states)
        self._fboxes = [tuple(tuple(float(v) for v in side) for side in SETS[a])
                        for a in self.atoms]
        self.q = None

    @classmethod
    def load(cls, path):
        z = np.load(Path(path), allow_pickle=False)
        meta = json.loads(bytes(z["meta"]).decode("utf-8"))
        N = int(np.prod(meta["grid"]["npts"])) if meta.get("grid") else 0
        return cls(meta, z["inputs"], z["choice"],
                   np.unpackbits(z["winning"], axis=-1, count=N),
                   np.unpackbits(z["start_winning"], axis=-1, count=N),
                   z["automaton_delta"], z["cell_class"], z["class_must"], z["class_may"])

    def stored_sets(self) -> dict:
        """``meta.automaton.sets`` as {name: [(lo, hi), ...]} of floats (for cross-checks)."""
        out = {}
        for name, boxes in self.meta["automaton"].get("sets", {}).items():
            out[name] = [(tuple(b[0]), tuple(b[1])) for b in boxes]
        return out

    # -- cells
    def locate(self, x):
        """Cell id of the (float) state x, or None outside the grid."""
        cid, stride = 0, 1
        for k in range(DIM):
            xk = float(x[k])
            e, f, n = self.eta[k], self.first[k], self.npts[k]
            if self.periodic[k]:
                base = f - e / 2
                xk = base + math.fmod(xk - base, n * e)
                if xk < base:
                    xk += n * e
            c = math.floor((xk - f + e / 2) / e)
            if not 0 <= c < n:
                return None
            cid += c * stride
            stride *= n
        return cid

    def coords(self, cid):
        c = []
        for n in self.npts:
            c.append(cid % n)
            cid //= n
        return c

    def centre(self, cid):
        return [f + c * e for f, c, e in zip(self.first, self.coords(cid), self.eta)]

    def cell_box(self, cid):
        ctr = self.centre(cid)
        return ([c - e / 2 for c, e in zip(ctr, self.eta)],
                [c + e / 2 for c, e in zip(ctr, self.eta)])

    # -- letters
    def letter(self, xf) -> int:
        """Bit b set iff the (float) state lies in the box of ``atoms[b]``."""
        s = 0
        for b, box in enumerate(self._fboxes):
            if inside(box, xf):
                s |= 1 << b
        return s

    # -- running
    def start(self, x):
        """Start a run at x: ``start_winning`` of its cell must be set."""
        i = self.locate(x)
        if i is None:
            raise Refusal(f"initial state {list(map(float, x))} outside the grid")
        if not self.start_winning[i]:
            raise Refusal(f"initial cell {i} not in start_winning")
        self.q = self.q0

    def step(self, x):
        """Automaton first, then the input: returns (u, info) or raises Refusal."""
        xf = [float(v) for v in x]
        i = self.locate(xf)
        if i is None:
            raise Refusal(f"measured state {xf} outside the grid")
        sigma = self.letter(xf)
        cls_ = int(self.cell_class[i])
        must, may = int(self.class_must[cls_]), int(self.class_may[cls_])
        if sigma & must != must or sigma & ~may:
            raise Refusal(f"label: letter {sigma:#b} of {xf} not within must {must:#b} / "
                          f"may {may:#b} of cell {i} (class {cls_})")
        q_prev = self.q
        self.q = q = int(self.delta[q_prev, sigma])
        if not self.winning[q, i]:
            raise Refusal(f"cell {i} not winning for automaton state {q} "
                          f"(from {q_prev} on letter {sigma:#b})")
        j = int(self.choice[q, i])
        if j < 0:
            raise Refusal(f"no input at (automaton state {q}, cell {i})")
        return self.inputs[j], {"cell": i, "letter": sigma, "q": q, "input": j}


# ------------------------------------------------------------------ the dynamics
def period_range(p, v, u, tau=TAU):
    """Exact (min, argmin, max, argmax) of p(t) = p + v t + (9.8/2) u t^2 over [0, tau]."""
    a = GRAVITY * u                     # p'' = a
    cands = [(p, Fraction(0)), (p + v * tau + a * tau * tau / 2, tau)]
    if a != 0:
        ts = -v / a
        if 0 < ts < tau:
            cands.append((p + v * ts + a * ts * ts / 2, ts))
    lo = min(cands, key=lambda c: c[0])
    hi = max(cands, key=lambda c: c[0])
    return lo[0], lo[1], hi[0], hi[1]


def flow(x, u, t=TAU):
    """The exact state after time t from x with the input u held."""
    y = list(x)
    for k, (ip, iv) in enumerate(POS_VEL):
        a = GRAVITY * u[k]
        y[ip] = x[ip] + x[iv] * t + a * t * t / 2
        y[iv] = x[iv] + a * t
    return y


def check_period(x, u, box, tau=TAU):
    """None when the trajectory from x under u stays in the closed box over [0, tau], else a
    description of the first coordinate that leaves it (value and time)."""
    lo, hi = box
    names = ("x1", "v1", "x2", "v2")
    for k, (ip, iv) in enumerate(POS_VEL):
        a = GRAVITY * u[k]
        # position: quadratic; velocity: affine (endpoints)
        pmin, tmin, pmax, tmax = period_range(x[ip], x[iv], u[k], tau)
        vend = x[iv] + a * tau
        vmin, vtmin = min((x[iv], Fraction(0)), (vend, tau), key=lambda c: c[0])
        vmax, vtmax = max((x[iv], Fraction(0)), (vend, tau), key=lambda c: c[0])
        for idx, mn, tmn, mx, tmx in ((ip, pmin, tmin, pmax, tmax),
                                      (iv, vmin, vtmin, vmax, vtmax)):
            if mn < lo[idx]:
                return f"{names[idx]} = {float(mn):.6g} < {float(lo[idx])} at t = {float(tmn):.4g}"
            if mx > hi[idx]:
                return f"{names[idx]} = {float(mx):.6g} > {float(hi[idx])} at t = {float(tmx):.4g}"
    return None


@dataclass
class RunResult:
    """One closed-loop run. ``step`` is the sample index of the first violation (None when
    ok); for a between-samples violation it is the period's first sample."""
    initial: list
    steps: int                 # periods completed
    ok: bool
    step: int | None = None
    reason: str | None = None
    union: str | None = None
    states: list = field(default_factory=list, repr=False)

    def __str__(self):
        head = f"x0 = {self.initial}: "
        if self.ok:
            return head + f"ok, {self.steps} steps, G({self.union})"
        return head + f"step {self.step}: {self.reason}"


def simulate(ctrl: ControllerFile, x0, steps: int, keep_states=False) -> RunResult:
    """Run the closed loop from x0 (floats) for ``steps`` periods and check the formula."""
    x = [Fraction(float(v)) for v in x0]
    init = [float(v) for v in x0]
    res = RunResult(initial=init, steps=0, ok=False)
    uname, box = required_union(x)
    if uname is None:
        res.step, res.reason = 0, f"initial condition: {box}"
        return res
    res.union = uname
    try:
        ctrl.start(x)
    except Refusal as e:
        res.step, res.reason = 0, f"controller refuses: {e}"
        return res
    for n in range(steps):
        if keep_states:
            res.states.append([float(v) for v in x])
        if not inside(box, x):                      # already covered by the period check
            res.step, res.reason = n, f"G({uname}) fails at the sample {[float(v) for v in x]}"
            return res
        try:
            u, _ = ctrl.step(x)
        except Refusal as e:
            res.step, res.reason = n, f"controller refuses: {e}"
            return res
        uq = [Fraction(float(v)) for v in u]
        why = check_period(x, uq, box)
        if why is not None:
            res.step = n
            res.reason = (f"G({uname}) fails between samples {n} and {n + 1} from "
                          f"{[float(v) for v in x]} under u = {[float(v) for v in u]}: {why}")
            return res
        x = flow(x, uq)
        res.steps = n + 1
    if keep_states:
        res.states.append([float(v) for v in x])
    res.ok = True
    return res


# ------------------------------------------------------------------ sampling initial states
def _boundary_cells(ctrl: ControllerFile, mask):
    """Cells of ``mask`` with a face neighbour outside it (or on the grid's edge)."""
    a = mask.reshape(ctrl.npts[::-1])           # axis d is coordinate DIM-1-d
    inner = a.copy()
    for ax in range(a.ndim):
        for sh in (1, -1):
            nb = np.zeros_like(a)
            src = [slice(None)] * a.ndim
            dst = [slice(None)] * a.ndim
            if sh == 1:
                src[ax], dst[ax] = slice(0, -1), slice(1, None)
            else:
                src[ax], dst[ax] = slice(1, None), slice(0, -1)
            nb[tuple(dst)] = a[tuple(src)]
            inner &= nb
    return np.flatnonzero((a & ~inner).ravel())


def pick_initial_states(ctrl: ControllerFile, k: int, seed: int = 0, boundary_fraction=0.5):
    """k initial states in distinct cells with ``start_winning`` (seeded): about
    ``boundary_fraction`` of the cells from the domain's boundary (a face neighbour not in
    it), the rest from the whole domain; alternately the cell's centre and a uniform point
    of the cell (resampled until the doc's cell formula puts it in that cell)."""
    rng = np.random.default_rng(seed)
    dom = np.flatnonzero(ctrl.start_winning)
    if len(dom) == 0:
        return []
    bnd = _boundary_cells(ctrl, ctrl.start_winning)
    nb = min(len(bnd), int(round(k * boundary_fraction)))
    cells = list(rng.choice(bnd, size=nb, replace=False)) if nb else []
    rest = np.setdiff1d(dom, cells)
    nr = min(len(rest), k - nb)
    if nr > 0:
        cells += list(rng.choice(rest, size=nr, replace=False))
    states = []
    for r, cid in enumerate(cells):
        cid = int(cid)
        if r % 2 == 0:
            x = ctrl.centre(cid)
        else:
            lo, hi = ctrl.cell_box(cid)
            for _ in range(100):
                x = [float(v) for v in rng.uniform(lo, hi)]
                if ctrl.locate(x) == cid:
                    break
            else:
                x = ctrl.centre(cid)
        if ctrl.locate(x) != cid:
            raise AssertionError(f"state {x} picked in cell {cid} is located in {ctrl.locate(x)}")
        states.append(x)
    return states


def check_controller(ctrl: ControllerFile, k: int = 200, steps: int = 300, seed: int = 0,
                     boundary_fraction=0.5):
    """Run the closed loop from k picked initial states; the list of failed RunResults."""
    fails = []
    for x0 in pick_initial_states(ctrl, k, seed, boundary_fraction):
        r = simulate(ctrl, x0, steps)
        if not r.ok:
            fails.append(r)
    return fails
