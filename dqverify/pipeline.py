"""The one-direction pipeline: Problem → kernels → abstraction → controller.

:func:`solve` runs the stages and returns a :class:`Solution`;
:func:`dqverify.simulate.simulate` then checks the controller on the real
dynamics. Stage timings are measured here; long stages log progress
(``logging`` at INFO; the CLI prints it on stderr).
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .abstraction import GrowthSpec, TransitionBoxes, build_uniform
from .certify import certify
from .controller import Controller
from .errors import EnclosureError, InvalidSpec
from .formula import Not, label
from .grid import UniformGrid
from .modelcheck import model_check
from .resources import check_memory, describe_pairs, pairs_estimate
from .growth import auto_growth_matrices, auto_growth_table
from .kernels import compile_kernels
from .synthesis import (Monitor, persistence, predecessor_index, reach, reach_allowed,
                        recurrence, safety)

__all__ = ["Solution", "solve", "cell_masks"]

log = logging.getLogger(__name__)


class _Verdict:
    """Verdict properties shared by uniform and dynamic solutions (they define initial_cell)."""

    @property
    def realizable(self):
        c = self.initial_cell
        if c is None:
            return None
        return bool(c >= 0 and self.controller.initial_memory(c) >= 0)

    @property
    def certified(self) -> bool:
        """Both independent checks on the abstraction agree with synthesis."""
        mc = self.model_check
        return bool(self.certificate.get("holds", False)) and (mc is None or mc["holds"])


@dataclass
class Solution(_Verdict):
    problem: object
    grid: UniformGrid
    inputs: np.ndarray
    kernels: object
    boxes: TransitionBoxes
    controller: Controller
    inner: dict
    outer: dict
    timings: dict = field(default_factory=dict)
    certificate: dict = field(default_factory=dict)
    model_check: dict | None = None
    semantics: str = "refinement"
    conditions: dict | None = None

    @property
    def initial_cell(self):
        p = self.problem
        return None if p.initial is None else self.controller.cell(p.initial)



def cell_masks(sets: dict, grid: UniformGrid):
    """``inner`` and ``outer`` masks of every named set on ``grid``."""
    inner = {k: s.inner(grid) for k, s in sets.items()}
    outer = {k: s.outer(grid) for k, s in sets.items()}
    return inner, outer


def _choose_semantics(problem, regions=None, cert=None):
    """("refinement" | "bisimulation", conditions result or None) for the spec's semantics.

    ``bisimulation`` is accepted only with a proven δ-GAS certificate and Theorem 1 holding;
    otherwise the run stops (InvalidSpec, exit 2) naming the failed condition. ``auto``
    falls back to the refinement semantics.
    """
    from .conditions import check_conditions_of
    from .errors import InvalidSpec
    if problem.semantics == "refinement":
        return "refinement", None
    cond = check_conditions_of(problem, regions, cert)
    if cond["bisimulation_certified"]:
        return "bisimulation", cond
    if problem.semantics == "auto":
        log.info("semantics 'auto': the bisimulation conditions fail; using refinement")
        return "refinement", cond
    cert = cond["certificate"]
    if not cert["proven"]:
        why = f"no proven δ-GAS certificate ({cert['reason']}; best κ = {cert['kappa']:.4g})"
    else:
        t1 = cond["theorem1"]
        why = (f"Theorem 1 fails: margin {t1['margin_min']:.4g} "
               f"(β(ε,τ) = {t1['beta']:.4g}, ε = {cond['epsilon']}"
               + (f", regions {t1['failing_regions'][:10]}" if t1["regions"] > 1 else "") + ")")
    raise InvalidSpec(f"semantics 'bisimulation' refused: {why}", file=problem.file,
                      key="abstraction.semantics")


def _kernels(problem, timings):
    """The problem's compiled kernels (loaded from the cache when possible), timed."""
    t = time.perf_counter()
    kern = compile_kernels(problem.system, problem.growth_kind, problem.growth_fn)
    # warm up inside the spaces: f need not be defined elsewhere (SCOTS's aircraft: 1/v)
    kern.warm_up(x=(problem.state_lower + problem.state_upper) / 2,
                 u=(problem.input_lower + problem.input_upper) / 2)
    _warm_static_kernels()
    timings["compile_s"] = time.perf_counter() - t
    return kern


def input_lattice(problem) -> np.ndarray:
    """The input values (M×m): the centres of the input grid, after the resource guard."""
    ig = UniformGrid.scots(problem.input_lower, problem.input_upper, problem.input_eta)
    check_memory(pairs_estimate(1, ig.size, problem.system.n), f"{ig.size:.3g} inputs",
                 problem.max_memory, file=problem.file, key="input_space.eta")
    return ig.centres()


def memory_states(task) -> int:
    """Memory values of the controller of ``task`` (the Q of the synthesis arrays)."""
    if task.kind == "reach_safe":
        return 2
    if task.kind == "recurrence":
        return max(1, len(task.targets) + len(task.responses)) * 2 ** len(task.responses)
    return 1


def guard_uniform(problem, grid) -> None:
    """Refuse (before any allocation) a uniform abstraction larger than the memory limit."""
    ig = UniformGrid.scots(problem.input_lower, problem.input_upper, problem.input_eta)
    need = pairs_estimate(grid.size, ig.size, grid.n, 2 if grid.npts.max() < 32000 else 4,
                          memory_states(problem.task))
    key = "state_space.eta" if grid.size >= ig.size else "input_space.eta"
    check_memory(need, describe_pairs(grid.size, ig.size), problem.max_memory,
                 file=problem.file, key=key)


def solve(problem) -> Solution:
    """Build the uniform abstraction of ``problem`` and synthesize its controller."""
    t_start = time.perf_counter()
    timings = {}
    grid = UniformGrid.scots(problem.state_lower, problem.state_upper, problem.state_eta,
                             problem.periodic)
    guard_uniform(problem, grid)
    inputs = input_lattice(problem)
    log.info("grid %s = %d cells, %d inputs", "x".join(map(str, grid.npts)), grid.size, len(inputs))

    kern = _kernels(problem, timings)

    semantics, conditions = _choose_semantics(problem)
    t = time.perf_counter()
    with _enclosure_errors(problem):
        boxes, inner, outer = uniform_abstraction(problem, grid, inputs, kern, semantics)
    timings["abstraction_s"] = time.perf_counter() - t
    check_nonfinite(problem, boxes.nonfinite_pairs,
                    int((~boxes.excluded).sum()) * boxes.n_inputs)
    log.info("abstraction: %d transitions in %.3f s", boxes.n_transitions, timings["abstraction_s"])

    t = time.perf_counter()
    ctrl = synthesize(problem.task, boxes, inner, outer)
    timings["synthesis_s"] = time.perf_counter() - t
    log.info("synthesis (%s): domain %d cells in %.3f s", problem.task.kind, ctrl.domain_size,
             timings["synthesis_s"])
    timings["total_s"] = time.perf_counter() - t_start
    sol = Solution(problem, grid, inputs, kern, boxes, ctrl, inner, outer, timings)
    sol.semantics, sol.conditions = semantics, conditions
    _independent_checks(sol)
    return sol


@contextlib.contextmanager
def _enclosure_errors(problem):
    """An automatic growth bound that cannot be found is bad input naming the spec's keys."""
    try:
        yield
    except EnclosureError as e:
        raise InvalidSpec(f"the automatic growth bound cannot be computed: {e} (is f finite and "
                          "bounded on the state space for every input?)", file=problem.file,
                          key="growth_bound") from None


def nonfinite_expressions(problem, samples=512) -> list:
    """Names of the components of f that are inf/NaN at some of ``samples`` seeded random
    points of the state × input space (casadi's evaluation: an independent path)."""
    rng = np.random.default_rng(0)
    n, m = problem.system.n, problem.system.m
    X = problem.state_lower + rng.random((samples, n)) * (problem.state_upper - problem.state_lower)
    U = problem.input_lower + rng.random((samples, m)) * (problem.input_upper - problem.input_lower)
    with np.errstate(all="ignore"):
        F = problem.system.evaluate(X, U)
    bad = ~np.isfinite(F).all(axis=0)
    return [problem.system.state_names[k] for k in np.flatnonzero(bad)]


def check_nonfinite(problem, nonfinite: int, candidates: int) -> None:
    """Warn about pairs disabled for a non-finite post or growth bound; refuse (exit 2) when
    that is every pair: f is then undefined on the whole state space, not "unrealizable"."""
    if nonfinite == 0:
        return
    names = nonfinite_expressions(problem)
    where = (", ".join(f"system.dynamics.{s}" for s in names) if names else
             "the post over τ or the growth bound (f is finite at the sampled points)")
    if nonfinite >= candidates:
        raise InvalidSpec(f"f is not finite (inf or NaN) for any (cell, input) pair: "
                          f"{nonfinite} pairs; non-finite: {where}", file=problem.file,
                          key=f"system.dynamics.{names[0]}" if names else "system.dynamics")
    log.warning("warning: %d of %d (cell, input) pairs have a non-finite post or growth bound "
                "and were disabled (no transitions claimed); non-finite: %s", nonfinite,
                candidates, where)


def uniform_abstraction(problem, grid, inputs, kern, semantics="refinement"):
    """The uniform abstraction of ``problem`` on ``grid``: (TransitionBoxes, inner, outer)."""
    if semantics == "bisimulation":
        # states are the cell centres q, related to x when ||x - q|| <= eps: a positive atom
        # must hold on the ball B(q, eps), a negated one must miss it
        eps = problem.conditions["epsilon"]
        inner = {k: s.within(grid, eps) for k, s in problem.sets.items()}
        outer = {k: s.within(grid, -eps) for k, s in problem.sets.items()}
    else:
        inner, outer = cell_masks(problem.sets, grid)
    excluded = np.zeros(grid.size, dtype=bool)
    for name in problem.exclude:
        excluded |= outer[name]
    auto_table = None
    if problem.growth_kind == "auto":
        z = grid.eta / 1e10
        auto_table = auto_growth_table(problem.system, grid.first, grid.last, inputs,
                                       problem.tau, grid.eta / 2.0 + z)
    growth = GrowthSpec(problem.growth_kind, problem.growth_depends_on_state)
    margin = None
    if semantics == "bisimulation":  # Δ₂(q, u) = Q(x(τ, q, u)): one successor per pair
        growth, margin = GrowthSpec("zero"), np.zeros(grid.n)
    boxes = build_uniform(problem.system, kern, grid, inputs, problem.tau, problem.substeps,
                          growth, excluded=excluded, auto_table=auto_table, margin=margin)
    return boxes, inner, outer


def _independent_checks(sol) -> None:
    """The certificate check and the closed-loop model check of ``sol``'s controller."""
    t = time.perf_counter()
    task, model = sol.problem.task, sol.boxes
    N = model.n_cells

    def lab(pred):
        return label(pred, sol.inner, sol.outer, N)
    keep = None if task.stay is None else lab(task.stay)
    if keep is not None and task.kind == "until":
        keep = keep | lab(task.goal)  # p U q: p is needed only before q
    sol.certificate = certify(sol.controller, model, keep)
    sol.certificate["seconds"] = round(time.perf_counter() - t, 6)
    log.info("independent check of the controller (%s): %s", sol.certificate["method"],
             "holds" if sol.certificate["holds"] else "FAILED")
    if sol.realizable:
        sol.model_check = model_check(sol.controller, model, task, lab, [sol.initial_cell])
        log.info("model check of the closed loop: %d states, %d edges: %s (%.3f s)",
                 sol.model_check["states"], sol.model_check["edges"],
                 "holds" if sol.model_check["holds"] else "VIOLATED",
                 sol.model_check["seconds"])


def _first(mask2d):
    """First True column per row (-1 where none)."""
    return np.where(mask2d.any(axis=1), np.argmax(mask2d, axis=1), -1).astype(np.int32)


def synthesize(task, boxes: TransitionBoxes, inner: dict, outer: dict) -> Controller:
    """Solve the game of ``task`` (a :class:`dqverify.formula.Task`) on ``boxes``."""
    N, M = boxes.n_cells, boxes.n_inputs
    idx = predecessor_index(boxes)
    grid, inputs = boxes.grid, boxes.inputs
    lab = lambda pred: label(pred, inner, outer, N)  # noqa: E731
    stay = None if task.stay is None else lab(task.stay)
    zeros = np.zeros((1, N), np.int16)
    if task.kind == "safety":
        res = safety(boxes, stay, index=idx)
        good = res.good.reshape(N, M)
        return Controller(grid, inputs, "safety", res.winning[None], _first(good)[None], zeros,
                          ranked=np.array([False]), memory_names=("safe",), allowed=good)
    if task.kind in ("reach", "until"):
        goal = lab(task.goal)
        res = reach(boxes, goal, domain=stay, index=idx)
        return Controller(grid, inputs, task.kind, res.winning[None], res.choice[None], zeros,
                          res.value[None], np.array([True]), goal[None], ("reach",),
                          reach_allowed(boxes, res))
    if task.kind == "reach_safe":
        inv = safety(boxes, stay, index=idx)
        goal = lab(task.goal) & inv.winning
        res = reach(boxes, goal, domain=inv.winning, pair_ok=inv.good, index=idx)
        good = inv.good.reshape(N, M)
        safe_choice = _first(good)
        c0 = np.where(goal & res.winning, safe_choice, res.choice)
        nm0 = np.where(goal, 1, 0).astype(np.int16)
        winning = np.stack([res.winning, inv.winning])
        choice = np.stack([c0, safe_choice])
        nxt = np.stack([nm0, np.ones(N, np.int16)])
        value = np.stack([res.value, np.full(N, -1, np.int32)])
        return Controller(grid, inputs, "reach_safe", winning, choice, nxt, value,
                          np.array([True, False]), np.stack([goal, np.zeros(N, bool)]),
                          ("reach", "safe"), reach_allowed(boxes, res, pair_ok=inv.good),
                          initial=np.array([True, False]))
    if task.kind == "recurrence":
        return _recurrence_controller(task, boxes, lab, stay, idx)
    if task.kind == "persistence":
        res = persistence(boxes, lab(task.persist), stay, index=idx)
        ctrl = Controller(grid, inputs, "persistence", res.winning[None], res.choice[None], zeros,
                          ranked=np.array([False]), memory_names=("persist",), rank=res.rank)
        ctrl.iterations = res.iterations
        return ctrl
    raise AssertionError(f"unknown task kind {task.kind}")


def response_monitor(responses, lab, N) -> Monitor:
    """The monitor of G (a_r -> F b_r), r < R: one "pending" bit per response.

    After reading a cell, bit r is (bit_r or a_r) and not b_r. Sound
    labelling for the refinement semantics: a_r is registered where it *may*
    hold (cells not surely outside a_r), b_r only where it surely holds.
    """
    R = len(responses)
    may_a = [~lab(Not(a)) for a, _ in responses]
    must_b = [lab(b) for _, b in responses]
    cls = np.zeros(N, np.int64)
    for r in range(R):
        cls += (may_a[r].astype(np.int64) + 2 * must_b[r].astype(np.int64)) * 4 ** r
    Q, L = 2 ** R, 4 ** R
    delta = np.zeros((Q, L), np.int64)
    for q in range(Q):
        for c in range(L):
            nq = 0
            for r in range(R):
                a, b = (c >> (2 * r)) & 1, (c >> (2 * r + 1)) & 1
                pend = ((q >> r) & 1) | a
                nq |= (pend & (1 - b)) << r
            delta[q, c] = nq
    return Monitor(delta, cls, 0)


def _recurrence_controller(task, boxes, lab, stay, idx) -> Controller:
    """Patrolling (and response) controller; memory = (target index, monitor state read so far)."""
    N, M = boxes.n_cells, boxes.n_inputs
    mon = response_monitor(task.responses, lab, N) if task.responses else None
    Q = 1 if mon is None else mon.Q
    targets = [np.broadcast_to(lab(t), (Q, N)) for t in task.targets]
    for r in range(len(task.responses)):  # "bit r clear" is visited infinitely often
        idle = ((np.arange(Q) >> r) & 1) == 0
        targets.append(np.broadcast_to(idle[:, None], (Q, N)))
    rec = recurrence(boxes, [t if mon is not None else t[0] for t in targets], stay, index=idx,
                     monitor=mon)
    k = len(targets)
    exit_choice = _first(rec.exit_ok.reshape(Q * N, M)).reshape(Q, N)
    modes = [(r.value.reshape(Q, N), r.choice.reshape(Q, N)) for r in rec.modes]
    tgt = [t.reshape(Q, N) for t in targets]
    K = k * Q
    delta = mon.delta if mon is not None else np.zeros((1, 1), np.int64)
    labc = mon.lab if mon is not None else np.zeros(N, np.int64)
    cells = np.arange(N)
    winning = np.zeros((K, N), bool)
    choice = np.full((K, N), -1, np.int32)
    nxt = np.zeros((K, N), np.int16)
    value = np.full((K, N), -1, np.int32)
    goal = np.zeros((K, N), bool)
    for mode in range(k):
        val, ch = modes[mode]
        for qp in range(Q):
            m = mode * Q + qp
            qt = delta[qp, labc]  # monitor state after reading each cell
            v = val[qt, cells]
            at = v == 0
            winning[m] = v >= 0
            value[m] = v
            choice[m] = np.where(at, exit_choice[qt, cells], ch[qt, cells])
            nxt[m] = np.where(at, ((mode + 1) % k) * Q + qt, mode * Q + qt)
            goal[m] = tgt[mode][qt, cells]
    names = [f"to {t}" for t in task.targets] + [f"serve {a} -> F {b}" for a, b in task.responses]
    mem_names = tuple(f"{names[mm // Q]}" + (f" (pending {mm % Q:b})" if Q > 1 else "")
                      for mm in range(K))
    initial = (np.arange(K) % Q) == (mon.q0 if mon is not None else 0)
    ctrl = Controller(grid=boxes.grid, inputs=boxes.inputs, kind="recurrence", winning=winning,
                      choice=choice, next_memory=nxt, value=value, ranked=np.ones(K, bool),
                      goal=goal, memory_names=mem_names, initial=initial,
                      mode_of=np.arange(K) // Q)
    ctrl.recurrence_set = rec.Z if mon is None else rec.Z.any(axis=0)
    ctrl.iterations = rec.iterations
    return ctrl


_WARM = False


def _warm_static_kernels():
    """Compile (or load from numba's cache) the package's own kernels once."""
    global _WARM
    if _WARM:
        return
    from .sets import Box, NamedSet
    from .abstraction import _box_kernel, _count_transitions
    g = UniformGrid.scots([0.0], [1.0], [0.5])
    lo = np.zeros((g.size, 1), dtype=np.int16)
    hi = np.zeros((g.size, 1), dtype=np.int16)
    tab = np.zeros((g.size, 1, 1))
    _box_kernel(0, g.size, 1, g.strides, g.npts, g.periodic_mask, g.first, g.eta, g.eta / 1e10,
                g.last,
                np.zeros(1, bool), g.strides, 0, tab, tab, True, np.zeros(g.size, bool), lo, hi)
    _count_transitions(lo, hi)
    tb = TransitionBoxes(g, np.zeros((1, 1)), lo, hi, np.zeros(g.size, bool))
    idx = predecessor_index(tb)
    r = reach(tb, np.array([True, False, False]), index=idx)
    reach_allowed(tb, r)
    safety(tb, np.ones(g.size, bool), index=idx)
    NamedSet("s", (Box((0.0,), (1.0,)),)).inner(g)
    _WARM = True


# ----------------------------------------------------------------- dynamic
@dataclass
class DynamicSolution(_Verdict):
    """The dynamic abstraction of a problem and its controller (see :mod:`dqverify.dynamic`)."""

    problem: object
    dm: object
    inputs: np.ndarray
    kernels: object
    controller: Controller
    inner: dict
    outer: dict
    path: np.ndarray
    timings: dict = field(default_factory=dict)
    certificate: dict = field(default_factory=dict)
    model_check: dict | None = None
    semantics: str = "refinement"
    conditions: dict | None = None
    bisimulation: dict | None = None  # the uncertified comparison (compare_bisimulation)
    grid = None

    @property
    def boxes(self):
        return self.dm.model

    @property
    def initial_cell(self):
        p = self.problem
        return None if p.initial is None else self.dm.locate(p.initial, 0)



def _kinodynamic_path(problem, kernels) -> np.ndarray:
    """A closed trajectory of the sampled system (hybrid A*, :func:`guide.kinodynamic`): from
    the initial state through the ``visit`` sets and back to the initial position with the
    initial heading (within ``heading_tolerance``). Full states, K×n."""
    from .guide import kinodynamic
    d, g = problem.dynamic, problem.dynamic["guide"]
    inputs = input_lattice(problem)
    obstacles = [[[b.lo[0], b.hi[0]], [b.lo[1], b.hi[1]]]
                 for name in problem.exclude for b in problem.sets[name].boxes]
    hd = d["heading_dim"]
    x0 = np.asarray(problem.initial, float)

    def step(X, U):
        return kernels.post(X, U, problem.tau, problem.substeps)
    kw = dict(clearance=g["clearance"], resolution=g["resolution"], heading_dim=hd,
              reverse_cost=g["reverse_cost"], max_expansions=g["max_expansions"])
    legs, x = [x0[None]], x0
    for name in g["visit"]:
        b = problem.sets[name].boxes[0]
        lo, hi = np.array(b.lo[:2], float), np.array(b.hi[:2], float)
        m = np.minimum(g["resolution"], (hi - lo) / 4)  # end well inside the target
        leg = kinodynamic(x, lo + m, hi - m, problem.state_lower, problem.state_upper,
                          obstacles, step, inputs, **kw)
        legs.append(leg[1:])
        x = leg[-1]
    tol = g["resolution"]
    back = kinodynamic(x, x0[:2] - tol, x0[:2] + tol, problem.state_lower, problem.state_upper,
                       obstacles, step, inputs, goal_heading=None if hd is None else x0[hd],
                       heading_tolerance=g["heading_tolerance"], **kw)
    legs.append(back[1:])
    return np.vstack(legs)


def guide_path(problem, kernels=None) -> np.ndarray:
    """The guide path of a dynamic spec: waypoints, or A*/RRT* through the ``visit`` sets
    and back to the initial position (a closed loop), or a closed trajectory of the system
    (``kinodynamic``; needs the compiled ``kernels``)."""
    from .guide import astar, rrt_star
    d = problem.dynamic
    g = d["guide"]
    if g["kind"] == "waypoints":
        return g["points"]
    if g["kind"] == "kinodynamic":
        if kernels is None:
            kernels = _kernels(problem, {})
        return _kinodynamic_path(problem, kernels)
    start = np.asarray(problem.initial, float)[:2]
    stops = [start]
    for name in g["visit"]:
        b = problem.sets[name].boxes[0]
        stops.append(np.array([(b.lo[k] + b.hi[k]) / 2 for k in range(2)]))
    stops.append(start)
    obstacles = [[[b.lo[0], b.hi[0]], [b.lo[1], b.hi[1]]]
                 for name in problem.exclude for b in problem.sets[name].boxes]
    lo, hi = problem.state_lower[:2], problem.state_upper[:2]
    parts = []
    for k, (a, b) in enumerate(zip(stops[:-1], stops[1:])):
        if g["kind"] == "astar":
            seg = astar(a, b, lo, hi, obstacles, clearance=g["clearance"],
                        resolution=g["resolution"])
        else:
            seg = rrt_star(a, b, lo, hi, obstacles, clearance=g["clearance"],
                           seed=g["seed"] + k, iterations=g["iterations"])
        parts.append(seg if not parts else seg[1:])
    return np.vstack(parts)


def _bounds(problem):
    """The state space as (lo, hi), unbounded in its periodic coordinates."""
    per = np.asarray(problem.periodic, bool)
    return (np.where(per, -np.inf, problem.state_lower), np.where(per, np.inf, problem.state_upper))


def regions_of(problem, kernels=None, cert=None):
    """The guide path and the chosen regions of a dynamic spec: (path, regions).

    With a proven certificate ``cert`` (bisimulation semantics) the chooser is capped at
    μ₀ Ω_out^k, k the net expansions condition (18) of Theorem 2 admits."""
    from . import plugins
    d = problem.dynamic
    ch = plugins.load("dqverify.choosers", d["chooser"]).from_spec(problem)
    if cert is not None:
        from .lyapunov import theorem2
        c = problem.conditions
        if cert.kappa > 0 and c["omega_out"] > 1 and hasattr(ch, "mu_max"):
            t2 = theorem2(cert, c["epsilon"], problem.tau, c["Lambda"], c["mu0"], c["eta0"],
                          c["omega_in"], c["omega_out"])
            if t2["max_expansions"] is not None and t2["max_expansions"] >= 0:
                ch.mu_max = c["mu0"] * c["omega_out"] ** t2["max_expansions"]  # stay in (18)
    path = guide_path(problem, kernels)
    obstacles = [problem.sets[n] for n in problem.exclude]
    safe_sets = [problem.sets[n] for n in d["guide"].get("visit", [])]
    regions = ch.choose(path, obstacles, safe_sets)
    log.info("guide path of length %.2f: %d regions", float(np.linalg.norm(
        np.diff(path[:, :2], axis=0), axis=1).sum()), len(regions))
    return path, regions


def solve_dynamic(problem) -> DynamicSolution:
    """Regions along the guide path, the dynamic abstraction, synthesis and both checks."""
    t_start = time.perf_counter()
    timings = {}
    inputs = input_lattice(problem)
    kern = _kernels(problem, timings)
    cert = None
    if problem.semantics != "refinement":
        from .conditions import certificate_of
        cert = certificate_of(problem)
    t = time.perf_counter()
    path, regions = regions_of(problem, kern, cert)
    timings["regions_s"] = time.perf_counter() - t
    semantics, conditions = _choose_semantics(problem, [(r.mu, r.eta) for r in regions], cert)
    t = time.perf_counter()

    with _enclosure_errors(problem):
        dm, inner, outer = _dynamic_model(problem, regions, kern, inputs, semantics)
    timings["abstraction_s"] = time.perf_counter() - t
    check_nonfinite(problem, dm.nonfinite_pairs, dm.candidate_pairs)
    t = time.perf_counter()
    ctrl = synthesize(problem.task, dm.model, inner, outer)
    timings["synthesis_s"] = time.perf_counter() - t
    log.info("synthesis (%s) on the dynamic model: domain %d states in %.3f s",
             problem.task.kind, ctrl.domain_size, timings["synthesis_s"])
    timings["total_s"] = time.perf_counter() - t_start
    sol = DynamicSolution(problem, dm, inputs, kern, ctrl, inner, outer, path, timings)
    sol.semantics, sol.conditions = semantics, conditions
    _independent_checks(sol)
    if problem.compare_bisimulation:
        sol.bisimulation = _uncertified_bisimulation(problem, regions, kern, inputs, path)
    return sol


def _epsilon(problem) -> float:
    """The precision ε of the bisimulation semantics: [conditions]'s, else the dynamic one."""
    return (problem.dynamic["epsilon"] if problem.conditions is None
            else problem.conditions["epsilon"])


def _whole_space(problem, regions) -> bool:
    """One region, the state box, with the uniform quantizer's lattice equal to the spec's
    grid: the dynamic model is then the uniform abstraction itself."""
    from .quantizer import UniformQuantizer
    d = problem.dynamic
    return (len(regions) == 1 and isinstance(d["quantizer"], UniformQuantizer)
            and np.allclose(regions[0].lo, problem.state_lower)
            and np.allclose(regions[0].hi, problem.state_upper)
            and np.allclose(d["Lambda"] * regions[0].mu, problem.state_eta))


def _dynamic_model(problem, regions, kern, inputs, semantics):
    """The dynamic model over ``regions`` and its labels: (DynamicModel, inner, outer).

    A single region covering the state box on the spec's grid (the ``uniform`` chooser) is
    built by the uniform abstraction itself, so it reproduces it exactly (SCOTS's grid,
    periodic coordinates wrapped, successor boxes)."""
    from .dynamic import DynamicModel, build_dynamic, region_lattice
    from .errors import InvalidRegion, InvalidSpec
    d = problem.dynamic
    hd = d["heading_dim"]
    period = float(problem.state_upper[hd] - problem.state_lower[hd]) if hd is not None \
        else 2 * np.pi
    if _whole_space(problem, regions):
        grid = UniformGrid.scots(problem.state_lower, problem.state_upper, problem.state_eta,
                                 problem.periodic)
        guard_uniform(problem, grid)
        boxes, inner, outer = uniform_abstraction(problem, grid, inputs, kern, semantics)
        return DynamicModel.whole_space(regions[0], grid, boxes, d["omega"], hd, period), \
            inner, outer

    def auto(lo, hi, r0):  # local growth bound of one region
        return auto_growth_matrices(problem.system, lo, hi, inputs, problem.tau, r0)
    try:
        cells = 0
        for r in regions:  # a zoomed quantizer must cover its region without saturating
            cells += region_lattice(r, d["Lambda"], d["quantizer"]).size
    except InvalidRegion as e:
        raise InvalidSpec(str(e), file=problem.file, key="abstraction.dynamic.quantizer") \
            from None
    check_memory(pairs_estimate(cells, len(inputs), problem.system.n, 4,
                                memory_states(problem.task)),
                 f"{describe_pairs(cells, len(inputs))} in {len(regions)} regions",
                 problem.max_memory, file=problem.file, key="abstraction.dynamic.Lambda")
    dm = build_dynamic(problem.system, kern, regions, d["Lambda"], d["omega"], inputs,
                       problem.tau, problem.substeps, growth_kind=problem.growth_kind,
                       sets=problem.sets, exclude=problem.exclude, heading_dim=hd,
                       period=period, auto_tables=auto,
                       deterministic=semantics == "bisimulation",
                       bounds=_bounds(problem), quantizer=d["quantizer"],
                       input_reduction=d["input_reduction"],
                       growth_state=problem.growth_depends_on_state or None)
    if semantics == "bisimulation":  # sets eroded / dilated by ε, as for uniform grids
        eps = _epsilon(problem)
        inner = {k: dm.label_within(s, eps) for k, s in problem.sets.items()}
        outer = {k: dm.label_within(s, -eps) for k, s in problem.sets.items()}
    else:
        inner = {k: dm.label(s, "inner") for k, s in problem.sets.items()}
        outer = {k: dm.label(s, "outer") for k, s in problem.sets.items()}
    return dm, inner, outer


def _uncertified_bisimulation(problem, regions, kern, inputs, path) -> dict:
    """What the paper's bisimulation semantics (Δ₂(q, u) = Q_μ(x(τ, q, u)), sets eroded by ε)
    would give on the same regions, and why it is not certified: it is solved, but no
    controller of it is returned or trusted (Theorems 1–2 need a proven δ-GAS certificate)."""
    from .conditions import certificate_of
    t = time.perf_counter()
    eps = _epsilon(problem)
    dm, inner, outer = _dynamic_model(problem, regions, kern, inputs, "bisimulation")
    ctrl = synthesize(problem.task, dm.model, inner, outer)
    x0 = None if problem.initial is None else dm.locate(problem.initial, 0)
    cert = certificate_of(problem)
    why = (f"no proven δ-GAS certificate (best κ = {cert.kappa:.3g}: {cert.reason})"
           if not (cert.proven and cert.kappa > 0) else
           "refinement semantics requested (run `dqverify conditions` for Theorems 1–2)")
    out = {"certified": False, "why": why, "epsilon": eps, "states": dm.n_states,
           "transitions": dm.model.n_transitions, "domain": int(ctrl.domain_size),
           "initial_in_domain": None if x0 is None else bool(x0 >= 0 and ctrl.domain[x0])}
    if out["initial_in_domain"]:  # run its controller on the real dynamics: what it would do
        from .simulate import simulate
        sol = DynamicSolution(problem, dm, inputs, kern, ctrl, inner, outer, path)
        sol.semantics = "bisimulation"
        tr = simulate(sol)
        bad = tr.violations[0] if tr.violations else None
        out["simulation"] = {"steps": tr.steps, "ok": tr.ok, "visits": tr.visits,
                             "violations": len(tr.violations), "reason": tr.reason,
                             "first_violation": bad}
    out["seconds"] = round(time.perf_counter() - t, 3)
    log.info("bisimulation semantics (uncertified): domain %d of %d states, initial state %s",
             out["domain"], dm.n_states, "in" if out["initial_in_domain"] else "not in")
    return out
