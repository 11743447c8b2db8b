"""Why a uniform problem is unrealizable: facts the tool computes, not guesses.

When the initial state is not in the winning domain, :func:`diagnose` says, in order:

* where the initial state is: outside every cell, in an excluded cell, or in a cell whose inputs
  are all disabled (every post leaves the grid, or is not finite);
* which conjunct of the formula alone already excludes the start: each top-level conjunct that
  is one of the fixed shapes (``G p``, ``F q``, ``G F q``, ...) is solved on its own on the
  same abstraction, and a conjunct whose own domain is empty or misses the initial cell is
  named with its domain size;
* whether the initial cell can make progress at all: when every enabled input keeps the cell
  among its own successors, no reach or recurrence goal can be forced from it in one step
  (the state moves less than a cell per period, or the growth bound covers the cell), which
  a finer grid in the slow coordinates or a longer sampling period changes;
* coordinates with a single grid point (an eta as wide as the state space).

Every line is a fact about this abstraction; none is a proof that no controller exists for the
real system (the abstraction is conservative).
"""

from __future__ import annotations

import logging
import re

import numpy as np

from ..errors import UnsupportedFormula
from ..games.formula import classify, conjuncts
from ..games.synthesize import synthesize

__all__ = ["diagnose", "diagnose_on_the_fly", "formula_sets", "grid_warnings"]

log = logging.getLogger(__name__)


def formula_sets(problem) -> list:
    """The names of the sets the formula reads, in the order the spec declares them."""
    text = str(problem.formula) if problem.formula is not None else ""
    return [n for n in problem.sets
            if re.search(rf"(?<![A-Za-z0-9_]){re.escape(n)}(?![A-Za-z0-9_])", text)]


def grid_warnings(problem, grid, input_grid) -> list:
    """Facts of a uniform spec's grids that make it hopeless or nearly so, known before any
    work (``dqverify check`` prints them, ``verify`` logs them before the abstraction): a state
    coordinate with a single grid point, an input coordinate with a single value where its
    range is wider, and a set the formula reads that is narrower than a cell on some
    coordinate (no run can be sure to be inside it)."""
    names, out = problem.system.state_names, []
    for k in range(grid.n):
        if grid.npts[k] == 1 and not grid.periodic[k]:
            out.append(f"{names[k]} has a single grid point (eta {float(grid.eta[k]):g} on "
                       f"[{float(problem.state_lower[k]):g}, {float(problem.state_upper[k]):g}]):"
                       " the abstraction cannot tell its values apart; a finer eta on it")
    for k, name in enumerate(problem.system.input_names):
        wide = float(problem.input_upper[k]) > float(problem.input_lower[k])
        if input_grid.npts[k] == 1 and wide:
            out.append(f"input {name} has a single value on [{float(problem.input_lower[k]):g}, "
                       f"{float(problem.input_upper[k]):g}] (eta {float(problem.input_eta[k]):g})"
                       ": the controller has no choice in it; a finer input eta")
    read = set(formula_sets(problem))
    for name, ns in problem.sets.items():
        if name in problem.exclude or name not in read:
            continue
        widths = [np.minimum(np.asarray(b.hi, float), problem.state_upper)
                  - np.maximum(np.asarray(b.lo, float), problem.state_lower) for b in ns.boxes]
        narrow = [k for k in range(grid.n) if not grid.periodic[k]
                  and all(w[k] < grid.eta[k] for w in widths)]
        for k in narrow[:1]:
            w = max(float(w[k]) for w in widths)
            out.append(f"the set {name} is narrower than a cell on {names[k]} (width {w:g}, "
                       f"eta {float(grid.eta[k]):g}): no cell lies inside it, so no run can be "
                       f"sure to be in it; a finer eta on {names[k]}")
    return out


def _conjunct_lines(problem, boxes, inner, outer, c0) -> list:
    conj = conjuncts(problem.formula) if problem.formula is not None else []
    if len(conj) < 2:
        return []
    log.info("unrealizable: solving the %d conjuncts of the formula alone to say why", len(conj))
    out = []
    for c in conj:
        try:
            task = classify(c)
        except UnsupportedFormula:
            continue
        ctrl = synthesize(task, boxes, inner, outer)
        size = ctrl.domain_size
        if size == 0:
            out.append(f"the conjunct {c} alone has an empty winning domain")
        elif not ctrl.domain[c0]:
            out.append(f"the conjunct {c} alone already excludes the initial cell (its domain: "
                       f"{size:,} cells)")
    return out


def _progress_line(boxes, c0) -> list:
    M = boxes.n_inputs
    rows = np.arange(c0 * M, (c0 + 1) * M)
    lo, hi = np.asarray(boxes.lo[rows]), np.asarray(boxes.hi[rows])
    on = lo[:, 0] >= 0
    if not on.any():
        return ["every input at the initial cell is disabled (its posts leave the grid or are "
                "not finite)"]
    coords = boxes.grid.coords(np.array([c0]))[0]
    npts = boxes.grid.npts
    inside = np.ones(M, bool)
    for k in range(boxes.grid.n):  # the cell's own coordinate within [lo, hi] (wrapping)
        width = (hi[:, k].astype(np.int64) - lo[:, k]) % npts[k]
        inside &= ((coords[k] - lo[:, k].astype(np.int64)) % npts[k]) <= width
    if np.all(inside[on]):
        return [f"every enabled input ({int(on.sum())} of {M}) keeps the initial cell among its "
                "own successors: no goal can be forced from it, the state moves less than a "
                "cell per period or the growth bound covers the cell (a finer eta in the slow "
                "coordinates, or a longer tau, changes that)"]
    return []


def diagnose(problem, boxes, inner, outer, initial_cell) -> tuple:
    """Facts about why the initial state is not in the winning domain (see the module
    docstring); an empty tuple when there is no initial state."""
    if problem.initial is None:
        return ()
    g = boxes.grid
    out = [f"coordinate {problem.system.state_names[k]} has a single grid point (eta "
           f"{g.eta[k]:g} on [{problem.state_lower[k]:g}, {problem.state_upper[k]:g}])"
           for k in range(g.n) if g.npts[k] == 1 and not g.periodic[k]]
    where = _start_line(boxes, initial_cell)
    if where:
        return tuple(out + [where])
    out += _progress_line(boxes, initial_cell)
    out += _conjunct_lines(problem, boxes, inner, outer, initial_cell)
    return tuple(out)


def _start_line(boxes, c0) -> str | None:
    """A start in no cell or in an excluded one, or None."""
    if c0 is None or c0 < 0:
        return "the initial state lies in no cell of the grid"
    if boxes.excluded[c0]:
        return "the initial state's cell touches an excluded set"
    return None


def diagnose_on_the_fly(problem, boxes, ctrl, initial_cell) -> tuple:
    """Why the initial state is lost in a game solved on the fly (a factored run,
    :mod:`dqverify.games.onthefly`), read off the controller's winning nodes, no game solved
    again: for a safety automaton, which letters of the initial cell the formula rejects at
    once and, for the automaton states the other letters lead to, how many inputs leave the
    state space and how many reach lost cells; for reach and until, how far the target's
    backward reach got."""
    if problem.initial is None:
        return ()
    c0 = initial_cell
    where = _start_line(boxes, c0)
    if where:
        return (where,)
    M = boxes.n_inputs
    lo, _ = boxes.rows_of(np.arange(c0 * M, (c0 + 1) * M, dtype=np.int64))
    off = int(np.count_nonzero(lo[:, 0] < 0))  # inputs whose boxes leave the space
    if ctrl.kind != "automaton":
        out = [f"the target's backward reach stopped after {ctrl.iterations} levels at "
               f"{int(ctrl.winning[0].sum()):,} cells ({int(ctrl.goal[0].sum()):,} of them in "
               "the target) without the initial cell"]
        if off == M:
            out.append("every input at the initial cell is disabled (its successor boxes "
                       "leave the state space)")
        return tuple(out)
    dpa = ctrl.automaton
    cl = ctrl.cell_class[c0]
    must, may = int(ctrl.class_must[cl]), int(ctrl.class_may[cl])
    verdict = dpa.verdicts()
    out = []

    def name(s):
        return "{" + ", ".join(a for k, a in enumerate(dpa.atoms) if s >> k & 1) + "}"
    letters = [s for s in range(dpa.n_letters) if (s & must) == must and (s & ~may) == 0]
    bad = [s for s in letters if verdict[dpa.delta[dpa.initial, s]] == -1]
    if bad:
        out.append("the formula is violated at the first sample wherever the initial state's "
                   "cell has the letter " + " or ".join(name(s) for s in bad[:4])
                   + (" (the cell touches those sets, so the abstraction allows these letters "
                      "there: a finer grid at their boundaries tells them apart)"
                      if len(letters) > 1 else ""))
    for t in sorted({int(dpa.delta[dpa.initial, s]) for s in letters} - {
            int(dpa.delta[dpa.initial, s]) for s in bad}):
        if ctrl.winning[t, c0] or verdict[t] == 1:
            continue
        out.append(f"in automaton state q{t} no input keeps the run safe from the initial cell: "
                   f"{off} of {M} inputs leave the state space, the other {M - off} reach "
                   "cells from which the environment forces a violation")
    return tuple(out)
