"""Closed-loop simulation of the real dynamics under a synthesized controller.

This is the independent check on the concrete system: the state is
integrated with RK4 at ``simulation.substeps`` steps per sampling period
(finer than the abstraction's; at least ``check_points``), the controller is
queried only at sampling instants with the cell of the measured state, and the
part of the specification that must hold at all times is checked after **every**
integration sub-step, not only at samples, on every route:

- formulas solved by the fixed points: the predicate kept at every step
  (``Task.stay``: the ``p`` of ``G p`` and of ``p U q``);
- formulas solved through a parity automaton: the letters that decide the
  formula false wherever they are read (:meth:`DPA.fatal_letters`; for
  ``F ((A | B) & F T) & G !(O1 | O2)`` every letter with O1 or O2).

Each sample is also checked against the abstraction: the new cell must be one
of the abstract successors of (cell, input) — a direct test of the growth
bound along the run.
"""

from __future__ import annotations

import csv
import io
import itertools
import logging
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..games.dpa import simulation_preorder
from ..games.formula import atoms, holds_at
from ..io.files import write_atomic
from ..systems.kernels import compile_kernels

log = logging.getLogger(__name__)

__all__ = ["Trajectory", "simulate", "write_csv"]


@dataclass
class Trajectory:
    times: np.ndarray
    states: np.ndarray  # (K+1, n)
    inputs: np.ndarray  # (K, m)
    cells: np.ndarray  # (K+1,)
    memory: np.ndarray  # (K+1,) controller memory at each sample
    reached: bool = False
    ok: bool = True
    violations: list = field(default_factory=list)
    abstraction_consistent: bool = True
    reason: str = ""
    visits: dict = field(default_factory=dict)
    visit_order: list = field(default_factory=list)
    responses: dict = field(default_factory=dict)
    #: (K+1, n) the measured states the controller saw (with a measurement error), or None
    measured: np.ndarray | None = None
    #: (K, n) the disturbance d applied during each period (with a [system] disturbance), or None
    disturbance: np.ndarray | None = None
    #: what was checked at every integration sub-step ("" when nothing must hold at all times)
    checked_always: str = ""
    #: integration sub-steps per period, each one checked
    checks_per_period: int = 0
    #: the smallest Euclidean distance of the run, at every sub-step, to each set the formula
    #: avoids at all times (None for a set with ``where`` constraints); see :class:`_Reader`
    clearance: dict = field(default_factory=dict)
    #: (K+1,) the region of the dynamic model at each sample (0 on a uniform abstraction)
    region: np.ndarray | None = None
    #: automaton controllers: the letter read at each sample, and what the finite word says
    #: about the formula (:func:`_automaton_verdict`)
    letters: np.ndarray | None = None
    automaton: dict | None = None
    #: bisimulation semantics: the largest distance between the real and the abstract state
    relation_max_distance: float | None = None
    #: the automaton's run on the flow's letters, sub-step by sub-step (:class:`_FlowWord`)
    flow_automaton: dict | None = None

    @property
    def steps(self):
        return len(self.inputs)


def _points_in(sets, X):
    """Membership of the rows of X in every named set."""
    return {name: s.contains(X) for name, s in sets.items()}


def _in_box(grid, lo, hi, cell):
    """Is ``cell`` in the (possibly wrapped) successor box [lo, hi]?"""
    c = grid.coords([cell])[0]
    d = np.where(grid.periodic_mask, np.mod(c - lo, grid.npts), c - lo)
    return bool(np.all((d >= 0) & (d <= hi - lo)))


class _GridTracker:
    """Abstract state of a uniform abstraction: the cell of the (wrapped) state — of the
    *measured* state x̃ = x + e, e uniform in [−z, z] (seeded), with a measurement error z."""

    def __init__(self, solution, seed=0):
        self.sol = solution
        self.grid = solution.grid
        z = solution.problem.measurement_error
        self.z = None if z is None else np.asarray(z, float)
        self.rng = np.random.default_rng(seed)
        self.measured = []

    def _cell(self, x):
        if self.z is None:
            return self.sol.controller.cell(x)
        xm = self.grid.wrap((x + self.rng.uniform(-self.z, self.z))[None])[0]
        self.measured.append(xm)
        return self.sol.controller.cell(xm)

    def start(self, x):
        x = self.grid.wrap(x[None])[0]
        return x, 0, self._cell(x)

    def step(self, x, region, c=None, j=None):
        x = self.grid.wrap(x[None])[0]
        return x, 0, self._cell(x)

    def for_sets(self, X):
        return X

    def is_successor(self, state, j, new):
        pair = state * len(self.sol.inputs) + j
        lo, hi = self.sol.boxes.rows_of([pair])
        return new >= 0 and _in_box(self.grid, lo[0], hi[0], new)


class _BisimTracker(_GridTracker):
    """Bisimulation semantics: the abstract state q runs by Δ₂(q, u) = Q(x(τ, q, u)) beside
    the concrete x; the largest ‖x − q‖ is recorded (Theorem 1 keeps it ≤ ε)."""

    def __init__(self, solution):
        super().__init__(solution)
        self.max_distance = 0.0

    def _dist(self, x, cell):
        q = self.grid.centres([cell])[0]
        d = self.grid.wrap(x[None])[0] - q
        if any(self.grid.periodic):
            per = self.grid.periodic_mask
            d[per] = (d[per] + self.grid.period[per] / 2) % self.grid.period[per] \
                - self.grid.period[per] / 2
        return float(np.linalg.norm(d))

    def start(self, x):
        x, r, c = super().start(x)
        if c >= 0:
            self.max_distance = self._dist(x, c)
        return x, r, c

    def step(self, x, region, c=None, j=None):
        x = self.grid.wrap(x[None])[0]
        succ = self.sol.boxes.successors(c, j)
        q = int(succ[0]) if len(succ) else -1
        if q >= 0:
            self.max_distance = max(self.max_distance, self._dist(x, q))
        return x, 0, q

    def is_successor(self, state, j, new):
        return new >= 0


class _BisimRegionTracker:
    """Bisimulation semantics on a dynamic model: q runs by Δ₂ (one successor) beside x."""

    def __init__(self, solution):
        self.sol = solution
        self.dm = solution.dm
        self.max_distance = 0.0

    def _dist(self, x, s):
        dm = self.dm
        q = dm.centres[s]
        return float(np.linalg.norm(dm.align(x, int(dm.state_region[s])) - q))

    def start(self, x):
        s = self.dm.locate(x, 0)
        if s >= 0:
            self.max_distance = self._dist(x, s)
        return x, 0, s

    def step(self, x, region, c=None, j=None):
        succ = self.dm.model.successors(c, j)
        s = int(succ[0]) if len(succ) else -1
        if s >= 0:
            self.max_distance = max(self.max_distance, self._dist(x, s))
            region = int(self.dm.state_region[s])
        return x, region, s

    def for_sets(self, X):
        return _RegionTracker.for_sets(self, X)

    def is_successor(self, state, j, new):
        return new >= 0


class _RegionTracker:
    """Abstract state of a dynamic abstraction: region by the choosing rule, then its cell."""

    def __init__(self, solution):
        self.sol = solution
        self.dm = solution.dm

    def start(self, x):
        return x, 0, self.dm.locate(x, 0)

    def step(self, x, region, c=None, j=None):
        region = self.dm.track(x, region)
        return x, region, self.dm.locate(x, region)

    def for_sets(self, X):
        dm, p = self.dm, self.sol.problem
        if dm.heading_dim is None:
            return X
        X = X.copy()  # the sets live in the state space's own range of the heading
        h = dm.heading_dim
        X[:, h] = p.state_lower[h] + np.mod(X[:, h] - p.state_lower[h], dm.period)
        return X

    def is_successor(self, state, j, new):
        return new >= 0 and new in self.dm.model.successors(state, j)


class _Disturbance:
    """The real dynamics dx/dt = f(x, u) + d with d(t) in the spec's disturbance box: d is held
    for one sampling period, a vertex of the box (each coordinate at one of its bounds, the
    worst cases of an additive disturbance) with probability 1/2 and uniform in the box
    otherwise; seeded, so runs repeat. The nominal system (f plus the box's centre) gets the
    deviation δ = d − centre as extra inputs of a separately compiled trace kernel."""

    def __init__(self, problem, seed=1):
        lo, hi = problem.disturbance
        self.centre, self.w = (lo + hi) / 2.0, (hi - lo) / 2.0
        sys = problem.system
        d = ca.SX.sym("d", sys.n)
        aug = sys.with_inputs(d, [f"d_{s}" for s in sys.state_names])
        self.kernels = compile_kernels(aug, "none")
        self.rng = np.random.default_rng(seed)
        self.applied = []

    def trace(self, x, u, tau, sub, checks):
        n = len(self.w)
        if self.rng.random() < 0.5:
            delta = self.w * self.rng.choice((-1.0, 1.0), size=n)
        else:
            delta = self.rng.uniform(-self.w, self.w)
        self.applied.append(self.centre + delta)
        return self.kernels.trace(x, np.concatenate([u, delta]), tau, sub, checks)


def _tracker_of(solution):
    """The abstract state's tracker: grid cells or regions, beside Δ₂ in the bisimulation
    semantics."""
    bisim = solution.semantics == "bisimulation"
    if solution.grid is None:  # a dynamic model: regions, then their cells
        return _BisimRegionTracker(solution) if bisim else _RegionTracker(solution)
    return _BisimTracker(solution) if bisim else _GridTracker(solution)


class _Reader:
    """The formula's predicates read on real states (rows of X): the sets' memberships, the
    automaton's letters, and what must hold at all times (``violations_in``)."""

    def __init__(self, solution, tr):
        self.p, self.tr, self.grid = solution.problem, tr, solution.grid
        self.task = self.p.task
        self.dpa = solution.controller.automaton
        if self.dpa is not None:
            self.aset = {a: self.p.sets[a] for a in self.dpa.atoms}
            self.fatal = self.dpa.fatal_letters()

    def sat(self, pred, X):
        X = np.atleast_2d(X)  # (a constant predicate gives one bool: broadcast it to the rows)
        v = holds_at(pred, _points_in(self.p.sets, self.tr.for_sets(X)))
        return np.broadcast_to(np.asarray(v, bool), (len(X),))

    def goal_here(self, pt) -> bool:
        return self.task.goal is not None and bool(self.sat(self.task.goal, pt)[0])

    def _atoms(self, P):
        return _points_in(self.aset, self.automaton_points(P))

    def automaton_points(self, P):
        """Rows of P as the automaton's letters read them: in the sets' range, periodic
        coordinates wrapped as the cells' labels read them."""
        X = self.tr.for_sets(np.atleast_2d(P))
        return self.grid.wrap(X) if self.grid is not None else X

    def always_points(self, P):
        """Rows of P as the check of what must hold at all times reads them (the automaton's
        wrapping on the automaton route, the sets' range for the stay predicate)."""
        if self.dpa is not None:
            return self.automaton_points(P)
        return self.tr.for_sets(np.atleast_2d(P))

    def letter_at(self, pt) -> int:
        """The automaton's letter of one real state (it reads one at every sample)."""
        inside = self._atoms(pt)
        return self.dpa.letter({a: bool(inside[a][0]) for a in self.dpa.atoms})

    def letters_at(self, P) -> np.ndarray:
        """The automaton's letters of the rows of P (the sub-steps between two samples)."""
        P = np.atleast_2d(P)
        if not len(P):
            return np.zeros(0, np.int64)
        return self.dpa.letters_of(self._atoms(P), len(P))

    def violations_in(self, P) -> np.ndarray:
        """Rows of P where what must hold at all times fails: the ``stay`` predicate (fixed
        points), or a letter that decides the formula false wherever it is read (automaton
        route; its tasks have no ``stay``)."""
        bad = np.zeros(len(np.atleast_2d(P)), bool)
        if self.task.stay is not None:
            bad |= ~self.sat(self.task.stay, P)
        if self.dpa is not None:
            bad |= self.fatal[self.dpa.letters_of(self._atoms(P), len(bad))]
        return bad

    def invariants_hold(self, x, u) -> bool:
        """The formula's invariants over input atoms at the real state x and the applied input
        u: the state atoms by the sets' exact membership, the input atoms by the input sets."""
        if not self.p.input_invariants:
            return True
        inside = _points_in(self.p.sets, self.tr.for_sets(np.atleast_2d(x)))
        for a, s in self.p.input_sets.items():
            inside[a] = s.contains(u)
        return all(bool(np.all(holds_at(f, inside))) for f in self.p.input_invariants)

    def avoided(self) -> list:
        """The sets the formula avoids at all times: an atom whose truth alone makes what
        must hold fail (every valuation with it violates ``stay``; every letter with it is
        fatal to the automaton)."""
        names = []
        if self.task.stay is not None:
            ats = sorted(atoms(self.task.stay))
            for a in ats:
                others = [b for b in ats if b != a]
                vals = [dict(zip(others, bits)) for bits in itertools.product(
                    (False, True), repeat=len(others))] if len(others) <= 10 else []
                if vals and not any(bool(holds_at(self.task.stay, {**v, a: True}))
                                    for v in vals):
                    names.append(a)
        elif self.dpa is not None:
            s = np.arange(self.dpa.n_letters)
            for k, a in enumerate(self.dpa.atoms):
                if self.fatal[(s >> k) & 1 == 1].all():
                    names.append(a)
        return [a for a in names if a in self.p.sets]

    def checked_always(self) -> str:
        if self.task.stay is not None:
            return str(self.task.stay)
        if self.dpa is not None and self.fatal.any():
            return (f"no letter that decides the formula false "
                    f"({int(self.fatal.sum())} of the automaton's {self.dpa.n_letters})")
        return ""


def simulate(solution, x0=None, max_steps=None) -> Trajectory:
    """Simulate the closed loop from ``x0`` (default: the spec's initial state).

    Reach kinds stop when the goal set is entered (``G p & F q`` goes on
    with the safety memory up to ``max_steps``); safety, patrolling and
    persistence run ``max_steps`` periods. For patrolling, entries into each
    target set are counted (``visits``) and listed in order (``visit_order``).
    With a dynamic abstraction the region is tracked by the choosing rule
    (stay while the state is in the region's ω-contraction, else move on) and
    recorded in ``traj.region``. With a ``[system] disturbance`` the real dynamics get a
    seeded disturbance in its box, held per period (:class:`_Disturbance`), recorded in
    ``traj.disturbance``. What must hold at all times is checked after every RK4 sub-step
    (:class:`_Reader`).
    """
    p = solution.problem
    dist = _Disturbance(p) if p.disturbance is not None else None
    ctrl, task = solution.controller, p.task
    tr = _tracker_of(solution)
    rd = _Reader(solution, tr)
    dpa = rd.dpa
    x, region, c = tr.start(np.asarray(p.initial if x0 is None else x0, dtype=float).copy())
    max_steps = p.max_steps if max_steps is None else max_steps
    # every RK4 sub-step is checked; a map has nothing between two steps
    checks = 1 if p.system.discrete else max(p.sim_substeps, p.sim_check_points)
    h_tau = p.tau / checks
    letters, violations = [], []
    flow = None
    if dpa is not None:  # the automaton reads the letter of the real state at every sample
        letters.append(rd.letter_at(x))
        m = int(dpa.delta[dpa.initial, letters[0]]) if c >= 0 and ctrl.domain[c] else -1
        univ = dpa.verdicts() == 1
        flow = _FlowWord(dpa, letters[0], solution)
    else:
        m = ctrl.initial_memory(c)
    if rd.violations_in(x)[0] and not (task.stay is not None and rd.goal_here(x)):
        violations.append((0.0, x.tolist()))
    states, inputs, cells, mems, times, regions = [x.copy()], [], [c], [m], [0.0], [region]
    visits = _Visits(task, rd, x)
    clear = _Clearance(p.sets, rd.avoided(), rd, x)
    consistent, reached, reason = True, False, ""
    last_log = time.perf_counter()
    for k in range(max_steps):
        if task.goal is not None and rd.goal_here(x):
            reached = True
            if task.kind in ("reach", "until"):
                break
        if c < 0 or m < 0 or not ctrl.winning[m, c]:
            reason = "the state left the winning domain"
            break
        j, m_next = ctrl.lookup(c, m)
        if dpa is not None and j < 0 and univ[m]:
            reached = True  # the automaton accepts every continuation: the formula holds
            break
        if j < 0:
            reason = "no input at the current cell"
            break
        u = solution.inputs[j]
        if not rd.invariants_hold(x, u):  # the input chosen here breaks G (...) over inputs
            violations.append((times[-1], x.tolist()))
        P = (dist.trace(x, u, p.tau, 1, checks) if dist is not None
             else solution.kernels.trace(x, u, p.tau, 1, checks))
        if not np.isfinite(P).all():
            reason = (f"the simulated state became non-finite (inf/NaN) in period {k + 1} "
                      f"(t = {times[-1]:g}..{times[-1] + p.tau:g}) under input {u.tolist()}")
            break
        if k and k % 1000 == 0 and time.perf_counter() - last_log > 2.0:
            last_log = time.perf_counter()
            log.info("simulation: %d of at most %d periods", k, max_steps)
        violations += [(times[-1] + (q + 1) * h_tau, P[q].tolist())
                       for q in np.flatnonzero(rd.violations_in(P))]
        clear.update(P)
        x, region, c_new = tr.step(P[-1].copy(), region, c, j)
        if not tr.is_successor(c, j, c_new):
            consistent = False
        if dpa is not None:
            letters.append(rd.letter_at(x))
            m_next = int(dpa.delta[m, letters[-1]])
            violations += flow.period(rd.letters_at(P[:-1]), letters[-1], m_next, times[-1],
                                      h_tau, P)
        visits.update(x)
        inputs.append(u.copy())
        states.append(x.copy())
        times.append((k + 1) * p.tau)
        cells.append(c_new)
        regions.append(region)
        c, m = c_new, m_next
        mems.append(m)
    else:
        if task.goal is not None and rd.goal_here(x):
            reached = True
    if task.goal is not None and not reached and not reason:
        reason = _unreached(ctrl, cells[0], max_steps)
    if not consistent and not reason:
        reason = "a sample left the abstract successors of (cell, input)"
    S = np.array(states)
    traj = Trajectory(np.array(times), S, np.array(inputs).reshape(-1, p.system.m),
                      np.array(cells), np.array(mems), reached, not violations and not reason,
                      violations, consistent, reason, visits.counts, visits.order,
                      _responses(task, rd, S))
    traj.region = np.array(regions)
    traj.checks_per_period = checks
    traj.checked_always = rd.checked_always()
    traj.clearance = clear.result()
    if dpa is not None:
        traj.letters = np.array(letters, np.int64)
        traj.flow_automaton = flow.result()
        if (flow.violated or flow.differ) and not traj.reason:
            traj.reason = flow.first
            traj.ok = False
    _finish(traj, solution, tr, dist, dpa, len(states), len(inputs))
    return traj


class _FlowWord:
    """The automaton run on the word of the *flow*, not only of the samples: between two
    samples it reads every change of letter at the integration sub-steps, then the next
    sample's letter unless it was the last change (a stuttering of the signal's word, which
    a formula without X cannot tell from it). A state that accepts no continuation is a
    violation in continuous time at that sub-step, on every route and under either
    ``between_samples``: the sampled run can miss it (a wall of ``!wall U target`` jumped
    between samples). Where the game followed
    the letters between samples (``between_samples = "proven"`` through the automaton,
    :class:`~dqverify.abstractions.pipes.PipeLetters`), the theorem of
    :func:`dqverify.games.dpa.steady_pairs` says the flow's run is at every sample in a state
    that simulates the sampled run's from the next letter on: anything else is reported as a
    violation (a soundness alarm)."""

    def __init__(self, dpa, first_letter, solution):
        self.dpa, self.v = dpa, dpa.verdicts()
        self.q = int(dpa.delta[dpa.initial, first_letter])
        self.last = int(first_letter)
        pipes = solution.pipes
        self.steady = bool(pipes is not None and pipes.letter_classes)
        self.sim = simulation_preorder(dpa) if self.steady else None
        self.violated = self.v[self.q] < 0
        self.changes = 0
        self.differ = 0
        self.first = None

    def period(self, between, sample_letter, m_next, t0, h, P) -> list:
        """Read one period: the sub-steps' letters ``between`` (the points P[:-1]), then the
        sample's; returns the violations found ((t, point) pairs)."""
        out = []
        d = self.dpa.delta
        changed = False
        for i, a in enumerate(np.asarray(between, np.int64).tolist()):
            if a != self.last:
                self.q, self.last = int(d[self.q, a]), a
                self.changes += 1
                changed = True
                if self.v[self.q] < 0 and not self.violated:
                    self.violated = True
                    self.first = ("the letters the flow shows between samples lead the "
                                  f"automaton to state {self.q}, which accepts no "
                                  f"continuation")
                    out.append((t0 + (i + 1) * h, P[i].tolist()))
        if not changed or sample_letter != self.last:  # a change read once, not twice
            self.q, self.last = int(d[self.q, sample_letter]), int(sample_letter)
        if self.v[self.q] < 0 and not self.violated:
            self.violated = True
            self.first = f"the automaton's state {self.q} accepts no continuation"
            out.append((t0 + len(P) * h, P[-1].tolist()))
        if (self.steady and m_next >= 0 and self.q != m_next
                and not self.sim[d[m_next], d[self.q]].all()):  # R′: simulates it from here
            self.differ += 1
            if self.differ == 1:
                self.first = self.first or (
                    f"soundness alarm: over the flow's letters the automaton is in state "
                    f"{self.q} at t = {t0 + len(P) * h:g}, the sampled run in {m_next} (the "
                    f"letters between samples were proven steady)")
                out.append((t0 + len(P) * h, P[-1].tolist()))
        return out

    def result(self) -> dict:
        return {"letter_changes_between_samples": self.changes,
                "final_state": self.q, "violated": bool(self.violated),
                "differs_from_sampled_run": self.differ, "note": self.first or ""}


class _Clearance:
    """The smallest distance of the run's sub-steps to each avoided set (0 when it entered)."""

    def __init__(self, sets, names, rd, x):
        self.sets, self.rd = sets, rd
        self.best = {a: np.inf for a in names}
        self.update(x)

    def update(self, P) -> None:
        X = self.rd.always_points(P)  # the points the violation check reads
        for a in self.best:
            d = self.sets[a].distance(X)
            self.best[a] = None if d is None or self.best[a] is None else \
                min(self.best[a], float(d.min()))

    def result(self) -> dict:
        return {a: (None if v is None else round(v, 9)) for a, v in self.best.items()}


class _Visits:
    """Entries into each target set of a patrol (``visits``), in order (``visit_order``)."""

    def __init__(self, task, rd, x):
        self.task, self.rd = task, rd
        self.names = [str(t) for t in task.targets]
        self.counts = {t: 0 for t in self.names}
        self.order = []
        self.inside = [bool(rd.sat(t, x)[0]) for t in task.targets]
        for t, here in zip(self.names, self.inside):
            if here:
                self.counts[t] += 1
                self.order.append(t)

    def update(self, x) -> None:
        for i, tp in enumerate(self.task.targets):
            now = bool(self.rd.sat(tp, x)[0])
            if now and not self.inside[i]:
                self.counts[self.names[i]] += 1
                self.order.append(self.names[i])
            self.inside[i] = now


def _unreached(ctrl, cell0, max_steps) -> str:
    reason = f"goal not reached within {max_steps} steps"
    m0 = ctrl.initial_memory(cell0) if cell0 >= 0 else -1
    bound = int(ctrl.value[m0, cell0]) if ctrl.value is not None and m0 >= 0 else -1
    if bound > max_steps:  # the run was cut short, not refuted
        reason += (f" (the controller guarantees it within {bound} steps from the initial "
                   "cell: raise max_steps or --max-steps)")
    return reason


def _responses(task, rd, S) -> dict:
    """G (a -> F b) at the samples of the real run: requests served, longest wait, pending."""
    resp = {}
    for a, b in task.responses:
        A, B = rd.sat(a, S), rd.sat(b, S)
        waits, start = [], None
        for k in range(len(S)):
            if A[k] and start is None:
                start = k
            if B[k] and start is not None:
                waits.append(k - start)
                start = None
        resp[f"{a} -> F {b}"] = {"requests_served": len(waits),
                                 "max_wait_steps": max(waits) if waits else 0,
                                 "pending_at_end": start is not None}
    return resp


def _finish(traj, solution, tr, dist, dpa, n_states, n_inputs) -> None:
    """The automaton's verdict on the finite word, what the controller measured, the
    disturbance applied and the bisimulation distance, into ``traj``."""
    if dpa is not None:
        traj.automaton = _automaton_verdict(dpa, traj)
        if (traj.flow_automaton or {}).get("violated"):  # decided false between samples
            traj.automaton["verdict"] = "violated"
            traj.automaton["between_samples"] = True
        if traj.automaton["verdict"] == "violated" and not traj.reason:
            traj.reason = (f"the formula is violated by the simulated prefix (automaton state "
                           f"{traj.automaton['violated_at_state']} at step "
                           f"{traj.automaton['violated_at_step']} accepts no continuation)")
            traj.ok = False
    if isinstance(tr, _GridTracker) and tr.z is not None:  # what the controller measured
        traj.measured = np.array(tr.measured[:n_states])
    if dist is not None:
        traj.disturbance = np.array(dist.applied[:n_inputs]).reshape(-1, solution.problem.system.n)
    if isinstance(tr, (_BisimTracker, _BisimRegionTracker)):
        traj.relation_max_distance = tr.max_distance
        eps = solution.problem.conditions.epsilon
        if tr.max_distance > eps and not traj.reason:
            traj.reason = f"the real state left the ε-relation ({tr.max_distance:.4g} > {eps})"
            traj.ok = False


def _automaton_verdict(dpa, traj) -> dict:
    """What the finite simulated word says about the formula: the automaton's run on the
    letters of the real samples decides it when it reaches a state from which every
    continuation is accepted ("satisfied") or none is ("violated"); else "undecided" (e.g.
    G F a on any finite prefix)."""
    v = dpa.verdicts()
    run = traj.memory[traj.memory >= 0]
    out = {"states_visited": sorted(set(int(q) for q in run)), "final_state":
           int(run[-1]) if len(run) else None, "verdict": "undecided"}
    bad = np.flatnonzero(v[run] < 0) if len(run) else []
    good = np.flatnonzero(v[run] > 0) if len(run) else []
    if len(bad):
        out.update(verdict="violated", violated_at_step=int(bad[0]),
                   violated_at_state=int(run[bad[0]]))
    elif len(good):
        out.update(verdict="satisfied", decided_at_step=int(good[0]))
    return out


def write_csv(path, traj: Trajectory, state_names, input_names, extra=None):
    """``t``, states, inputs (blank on the last row), one row per sampling instant; the
    rows are built in memory and written to ``path`` atomically."""
    fh = io.StringIO(newline="")
    w = csv.writer(fh)
    cols = ["t", *state_names, *input_names] + (list(extra) if extra else [])
    w.writerow(cols)
    for k, t in enumerate(traj.times):
        row = [repr(float(t))] + [repr(float(v)) for v in traj.states[k]]
        if k < len(traj.inputs):
            row += [repr(float(v)) for v in traj.inputs[k]]
        else:
            row += [""] * len(input_names)
        if extra:
            row += [extra[c][k] for c in extra]
        w.writerow(row)
    write_atomic(path, fh.getvalue())
