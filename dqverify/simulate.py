"""Closed-loop simulation of the real dynamics under a synthesized controller.

This is the independent check on the concrete system: the state is
integrated with RK4 at ``simulation.substeps`` steps per sampling period
(finer than the abstraction's), the controller is queried only at sampling
instants with the cell of the measured state, and the specification's state
predicates are checked at ``check_points`` instants inside every period (not
only at samples). Each sample is also checked against the abstraction: the
new cell must be one of the abstract successors of (cell, input) — a direct
test of the growth bound along the run.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field

import numpy as np

from .formula import holds_at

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


def simulate(solution, x0=None, max_steps=None) -> Trajectory:
    """Simulate the closed loop from ``x0`` (default: the spec's initial state).

    Reach kinds stop when the goal set is entered (``G p & F q`` goes on
    with the safety memory up to ``max_steps``); safety, patrolling and
    persistence run ``max_steps`` periods. For patrolling, entries into each
    target set are counted (``visits``) and listed in order (``visit_order``).
    """
    p = solution.problem
    ctrl = solution.controller
    task = p.task
    grid = solution.grid
    x = grid.wrap(np.asarray(p.initial if x0 is None else x0, dtype=float).copy()[None])[0]
    max_steps = p.max_steps if max_steps is None else max_steps
    checks = p.sim_check_points
    sub = max(1, p.sim_substeps // checks)
    h_tau = p.tau / checks
    stay = task.stay
    tnames = [str(t) for t in task.targets]
    M = len(solution.inputs)

    def sat(pred, X):
        return np.asarray(holds_at(pred, _points_in(p.sets, np.atleast_2d(X))))

    def goal_here(pt):
        return task.goal is not None and bool(sat(task.goal, pt)[0])

    c = ctrl.cell(x)
    m = ctrl.initial_memory(c)
    states, inputs, cells, mems, times = [x.copy()], [], [c], [m], [0.0]
    violations, visit_order = [], []
    visits = {t: 0 for t in tnames}
    inside = [bool(sat(t, x)[0]) for t in task.targets]
    for t, here in zip(tnames, inside):
        if here:
            visits[t] += 1
            visit_order.append(t)
    consistent, reached, reason = True, False, ""
    if stay is not None and not sat(stay, x)[0] and not goal_here(x):
        violations.append((0.0, x.tolist()))
    for k in range(max_steps):
        if task.goal is not None and goal_here(x):
            reached = True
            if task.kind in ("reach", "until"):
                break
        if c < 0 or m < 0 or not ctrl.winning[m, c]:
            reason = "the state left the winning domain"
            break
        j, m_next = ctrl.step(c, m)
        if j < 0:
            reason = "no input at the current cell"
            break
        u = solution.inputs[j]
        P = solution.kernels.trace(x, u, p.tau, sub, checks)
        if stay is not None:
            ok_pts = sat(stay, P)
            for s in np.flatnonzero(~ok_pts):
                violations.append((times[-1] + (s + 1) * h_tau, P[s].tolist()))
        x = grid.wrap(P[-1:])[0]
        c_new = ctrl.cell(x)
        pair = c * M + j
        if c_new < 0 or not _in_box(grid, solution.boxes.lo[pair], solution.boxes.hi[pair], c_new):
            consistent = False
        for i, tp in enumerate(task.targets):
            now = bool(sat(tp, x)[0])
            if now and not inside[i]:
                visits[tnames[i]] += 1
                visit_order.append(tnames[i])
            inside[i] = now
        inputs.append(u.copy())
        states.append(x.copy())
        times.append((k + 1) * p.tau)
        cells.append(c_new)
        c, m = c_new, m_next
        mems.append(m)
    else:
        if task.goal is not None and goal_here(x):
            reached = True
    if task.goal is not None and not reached and not reason:
        reason = f"goal not reached within {max_steps} steps"
    if not consistent and not reason:
        reason = "a sample left the abstract successors of (cell, input)"
    ok = not violations and not reason
    S = np.array(states)
    resp = {}
    for a, b in task.responses:  # G (a -> F b) at the samples of the real run
        A, B = sat(a, S), sat(b, S)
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
    return Trajectory(np.array(times), S,
                      np.array(inputs).reshape(-1, p.system.m), np.array(cells), np.array(mems),
                      reached, ok, violations, consistent, reason, visits, visit_order, resp)


def write_csv(path, traj: Trajectory, state_names, input_names, extra=None):
    """``t``, states, inputs (blank on the last row), one row per sampling instant."""
    with open(path, "w", newline="") as fh:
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


def simulate_dynamic(solution, x0=None, max_steps=None) -> Trajectory:
    """Closed loop of the real dynamics under a dynamic-abstraction controller.

    The region is tracked by the choosing rule (stay while the state is in the
    region's ω-contraction, else move to the next region); the abstract state
    is the lattice cell of the state in the current region. ``memory`` of the
    trajectory holds the controller memory, ``region`` (an attribute set here)
    the region at each sample.
    """
    p = solution.problem
    ctrl = solution.controller
    dm = solution.dm
    task = p.task
    x = np.asarray(p.initial if x0 is None else x0, dtype=float).copy()
    max_steps = p.max_steps if max_steps is None else max_steps
    checks = p.sim_check_points
    sub = max(1, p.sim_substeps // checks)
    h_tau = p.tau / checks
    stay = task.stay
    tnames = [str(t) for t in task.targets]
    M = len(solution.inputs)

    def sat(pred, X):
        X = np.atleast_2d(X)
        if dm.heading_dim is not None:  # the sets live in the state space's own range
            X = X.copy()
            h = dm.heading_dim
            lo = p.state_lower[h]
            X[:, h] = lo + np.mod(X[:, h] - lo, dm.period)
        return np.asarray(holds_at(pred, _points_in(p.sets, X)))

    region = 0
    s = dm.locate(x, region)
    m = ctrl.initial_memory(s) if s >= 0 else -1
    states, inputs, cells, mems, times, regions = [x.copy()], [], [s], [m], [0.0], [region]
    violations, visit_order = [], []
    visits = {t: 0 for t in tnames}
    inside = [bool(sat(t, x)[0]) for t in task.targets]
    consistent, reached, reason = True, False, ""
    for k in range(max_steps):
        if task.goal is not None and bool(sat(task.goal, x)[0]):
            reached = True
            if task.kind in ("reach", "until"):
                break
        if s < 0 or m < 0 or not ctrl.winning[m, s]:
            reason = "the state left the winning domain"
            break
        j, m_next = ctrl.step(s, m)
        if j < 0:
            reason = "no input at the current state"
            break
        u = solution.inputs[j]
        P = solution.kernels.trace(x, u, p.tau, sub, checks)
        if stay is not None:
            for q in np.flatnonzero(~sat(stay, P)):
                violations.append((times[-1] + (q + 1) * h_tau, P[q].tolist()))
        x = P[-1].copy()
        region = dm.track(x, region)
        s_new = dm.locate(x, region)
        pair = s * M + j
        if s_new < 0 or s_new not in dm.model.succ[dm.model.succ_off[pair]:
                                                   dm.model.succ_off[pair + 1]]:
            consistent = False
        for i, tp in enumerate(task.targets):
            now = bool(sat(tp, x)[0])
            if now and not inside[i]:
                visits[tnames[i]] += 1
                visit_order.append(tnames[i])
            inside[i] = now
        inputs.append(u.copy())
        states.append(x.copy())
        times.append((k + 1) * p.tau)
        cells.append(s_new)
        regions.append(region)
        s, m = s_new, m_next
        mems.append(m)
    if task.goal is not None and not reached and not reason:
        reason = f"goal not reached within {max_steps} steps"
    if not consistent and not reason:
        reason = "a sample left the abstract successors of (state, input)"
    ok = not violations and not reason
    traj = Trajectory(np.array(times), np.array(states),
                      np.array(inputs).reshape(-1, p.system.m), np.array(cells), np.array(mems),
                      reached, ok, violations, consistent, reason, visits, visit_order)
    traj.region = np.array(regions)
    return traj
