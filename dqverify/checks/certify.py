"""Independent check of a synthesized controller on the abstraction.

The games of :mod:`dqverify.games.fixpoints` are worklist algorithms; this module
checks their result directly against a certificate, with a different
algorithm (one parallel pass over the closed loop, no worklist). For every
memory m and cell i with ``winning[m, i]``:

* the state predicate to keep holds at i;
* in an *unranked* memory the chosen input is enabled and every successor c
  is winning in the next memory (an invariant of the closed loop);
* in a *ranked* memory with ``value[m, i] > 0`` the same, the next memory
  m' has the same mode and ``value[m', c] < value[m, i]`` (a ranking
  function: the mode's goal is reached within ``value[m, i]`` steps; with
  response conjuncts a memory is a (mode, monitor state) pair);
* a ranked cell with value 0 lies in the memory's goal; it is either
  terminal (reach kinds: the run has reached its goal) or its input leads
  into the next memory's winning set — for patrolling, the next mode must
  be the following one (cyclically), so every target is visited infinitely
  often (a response's target is "nothing pending").

Together these prove the formula for every run from a winning (cell,
memory) of the abstraction — for safety, reach, until, reach-and-stay and
patrolling. For persistence (F G p) the check proves the invariant part
only; the model checker (:mod:`dqverify.checks.modelcheck`) proves the rest.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..abstractions.succ import model_arrays, pair_count, pair_succ
from ..abstractions.tiles import release
from .results import ControllerCheck

__all__ = ["certify"]


@njit(cache=True, parallel=True)
def _check(model, M, ctrl, c0, c1, bad):
    """bad[m, i] for the cells c0 .. c1-1 (a tile, or all)."""
    lo, hi, strides, npts, succ_off, succ, explicit = model
    winning, choice, nxt, value, ranked, goal, keep, terminal_ok, cyclic, mode_of, n_modes = ctrl
    K, N = winning.shape
    for i in prange(c0, c1):
        for m in range(K):
            if not winning[m, i]:
                continue
            if not keep[i]:
                bad[m, i] = True
                continue
            v = value[m, i]
            j = choice[m, i]
            m2 = nxt[m, i]
            if ranked[m]:
                if v < 0:
                    bad[m, i] = True
                    continue
                if v == 0:
                    if not goal[m, i]:
                        bad[m, i] = True
                        continue
                    if j < 0:
                        if not terminal_ok:
                            bad[m, i] = True
                        continue
                    if cyclic and mode_of[m2] != (mode_of[m] + 1) % n_modes:
                        bad[m, i] = True
                        continue
                elif mode_of[m2] != mode_of[m]:
                    bad[m, i] = True
                    continue
            if j < 0:
                bad[m, i] = True
                continue
            p = i * M + j
            tot = pair_count(lo, hi, succ_off, explicit, p)
            if tot == 0:
                bad[m, i] = True
                continue
            for t in range(tot):
                c = pair_succ(lo, hi, strides, npts, succ_off, succ, explicit, p, t)
                if not winning[m2, c]:
                    bad[m, i] = True
                    break
                if ranked[m] and v > 0 and value[m2, c] >= v:
                    bad[m, i] = True
                    break
    return bad


def _certify_local(boxes, args):
    """bad[m, i] over every cell in process, one tile's pages resident at a time."""
    K, N = args[0].shape
    bad = np.zeros((K, N), dtype=np.bool_)
    arrays = model_arrays(boxes)
    tiled = boxes.backend.tile_ranges() is not None
    for c0, c1 in boxes.backend.cell_ranges(N):
        _check(arrays, boxes.n_inputs, args, c0, c1, bad)
        if tiled:
            release(boxes.lo, boxes.hi)
    return bad


def certify(controller, boxes, keep=None) -> ControllerCheck:
    """Check ``controller`` on ``boxes``: a :class:`~dqverify.checks.results.ControllerCheck`
    (``holds``, ``checked``, the first ``failed`` pairs, ``method``).

    ``keep`` (N bools) is the predicate every winning cell must satisfy
    (callers exempt the goal cells of ``p U q``).
    """
    c = controller
    K, N = c.winning.shape
    keep = np.ones(N, bool) if keep is None else np.ascontiguousarray(keep, bool)
    value = c.value if c.value is not None else np.full((K, N), -1, np.int32)
    ranked = c.ranked if c.ranked is not None else np.zeros(K, bool)
    goal = c.goal if c.goal is not None else np.zeros((K, N), bool)
    args = (np.ascontiguousarray(c.winning), np.ascontiguousarray(c.choice, np.int32),
            np.ascontiguousarray(c.next_memory, np.int16),
            np.ascontiguousarray(value, np.int32), np.ascontiguousarray(ranked, bool),
            np.ascontiguousarray(goal, bool), keep, c.kind in ("reach", "until"),
            c.kind == "recurrence", np.ascontiguousarray(c.mode_of, np.int64),
            int(np.max(c.mode_of)) + 1)
    bad = boxes.backend.certify(_certify_local, boxes, args)  # remote: on the workers
    failed = np.argwhere(bad)
    method = {"safety": "closed-loop invariant", "reach": "ranking function",
              "until": "ranking function", "reach_safe": "ranking function, then invariant",
              "recurrence": "cyclic ranking functions (one per target)",
              "persistence": "closed-loop invariant (F G part: see model_check)"}[c.kind]
    return ControllerCheck(holds=bool(len(failed) == 0), method=method,
                           checked=int(c.winning.sum()),
                           failed=[[int(m), int(i)] for m, i in failed[:20]])
