"""The one-direction pipeline: Problem → kernels → abstraction → controller.

:func:`solve` runs the stages and returns a :class:`Solution`;
:func:`dqverify.simulate.simulate` then checks the controller on the real
dynamics. Stage timings are measured here; long stages log progress
(``logging`` at INFO; the CLI prints it on stderr).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .abstraction import GrowthSpec, TransitionBoxes, build_uniform
from .certify import certify
from .controller import Controller
from .formula import label
from .grid import UniformGrid
from .modelcheck import model_check
from .growth import auto_growth_table
from .kernels import compile_kernels
from .synthesis import (persistence, predecessor_index, reach, reach_allowed, recurrence,
                        safety)

__all__ = ["Solution", "solve", "cell_masks"]

log = logging.getLogger(__name__)


@dataclass
class Solution:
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

    @property
    def initial_cell(self):
        p = self.problem
        return None if p.initial is None else self.controller.cell(p.initial)

    @property
    def realizable(self):
        c = self.initial_cell
        if c is None:
            return None
        return bool(self.controller.initial_memory(c) >= 0)

    @property
    def certified(self) -> bool:
        """Both independent checks on the abstraction agree with synthesis."""
        mc = self.model_check
        return bool(self.certificate.get("holds", False)) and (mc is None or mc["holds"])


def cell_masks(sets: dict, grid: UniformGrid):
    """``inner`` and ``outer`` masks of every named set on ``grid``."""
    inner = {k: s.inner(grid) for k, s in sets.items()}
    outer = {k: s.outer(grid) for k, s in sets.items()}
    return inner, outer


def input_lattice(problem) -> np.ndarray:
    ig = UniformGrid.scots(problem.input_lower, problem.input_upper, problem.input_eta)
    return ig.centres()


def solve(problem) -> Solution:
    """Build the uniform abstraction of ``problem`` and synthesize its controller."""
    t_start = time.perf_counter()
    timings = {}
    grid = UniformGrid.scots(problem.state_lower, problem.state_upper, problem.state_eta,
                             problem.periodic)
    inputs = input_lattice(problem)
    log.info("grid %s = %d cells, %d inputs", "x".join(map(str, grid.npts)), grid.size, len(inputs))

    t = time.perf_counter()
    kern = compile_kernels(problem.system, problem.growth_kind, problem.growth_fn)
    kern.warm_up()
    _warm_static_kernels()
    timings["compile_s"] = time.perf_counter() - t

    t = time.perf_counter()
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
    boxes = build_uniform(problem.system, kern, grid, inputs, problem.tau, problem.substeps,
                          growth, excluded=excluded, auto_table=auto_table)
    timings["abstraction_s"] = time.perf_counter() - t
    log.info("abstraction: %d transitions in %.3f s", boxes.n_transitions, timings["abstraction_s"])

    t = time.perf_counter()
    ctrl = synthesize(problem.task, boxes, inner, outer)
    timings["synthesis_s"] = time.perf_counter() - t
    log.info("synthesis (%s): domain %d cells in %.3f s", problem.task.kind, ctrl.domain_size,
             timings["synthesis_s"])
    timings["total_s"] = time.perf_counter() - t_start
    sol = Solution(problem, grid, inputs, kern, boxes, ctrl, inner, outer, timings)
    t = time.perf_counter()
    task = problem.task
    keep = None if task.stay is None else label(task.stay, inner, outer, grid.size)
    if keep is not None and task.kind == "until":
        keep = keep | label(task.goal, inner, outer, grid.size)  # p U q: p needed before q
    sol.certificate = certify(ctrl, boxes, keep)
    sol.certificate["seconds"] = round(time.perf_counter() - t, 6)
    log.info("independent check of the controller (%s): %s", sol.certificate["method"],
             "holds" if sol.certificate["holds"] else "FAILED")
    if sol.realizable:
        sol.model_check = model_check(ctrl, boxes, task, lambda pr: label(pr, inner, outer,
                                                                          grid.size),
                                      [sol.initial_cell])
        log.info("model check of the closed loop: %d states, %d edges: %s (%.3f s)",
                 sol.model_check["states"], sol.model_check["edges"],
                 "holds" if sol.model_check["holds"] else "VIOLATED",
                 sol.model_check["seconds"])
    return sol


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
        targets = [lab(t) for t in task.targets]
        rec = recurrence(boxes, targets, stay, index=idx)
        k = len(targets)
        exit_choice = _first(rec.exit_ok.reshape(N, M))
        winning, choice, nxt, value, goal = [], [], [], [], []
        for m, r in enumerate(rec.modes):
            at = r.value == 0
            winning.append(r.winning)
            choice.append(np.where(at, exit_choice, r.choice))
            nxt.append(np.where(at, (m + 1) % k, m).astype(np.int16))
            value.append(r.value)
            goal.append(targets[m])
        names = tuple(f"to {t}" for t in task.targets)
        ctrl = Controller(grid, inputs, "recurrence", np.stack(winning), np.stack(choice),
                          np.stack(nxt), np.stack(value), np.ones(k, bool), np.stack(goal),
                          tuple(str(n) for n in names))
        ctrl.recurrence_set = rec.Z
        ctrl.iterations = rec.iterations
        return ctrl
    if task.kind == "persistence":
        res = persistence(boxes, lab(task.persist), stay, index=idx)
        ctrl = Controller(grid, inputs, "persistence", res.winning[None], res.choice[None], zeros,
                          ranked=np.array([False]), memory_names=("persist",), rank=res.rank)
        ctrl.iterations = res.iterations
        return ctrl
    raise AssertionError(f"unknown task kind {task.kind}")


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
