"""Independent check of a synthesized controller on the abstraction.

The games of :mod:`dqverify.synthesis` are worklist algorithms; this module
checks their result directly against the definition, with a different
algorithm (one pass over the closed loop, no worklist):

* reach kinds: ``value`` is a ranking function of the closed loop — for every
  winning non-goal cell i, the chosen input is enabled and every successor c
  is winning with ``value[c] < value[i]`` (so every run reaches the goal within
  ``value[i]`` steps); for ``until``/``reach_safe`` every winning non-goal cell
  also satisfies the predicate to keep;
* safety kinds: the winning set is an invariant of the closed loop — every
  winning cell satisfies the predicate and the chosen input's successors are
  all winning.

A controller that fails this check is never reported as correct.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["certify"]


@njit(cache=True, parallel=True)
def _check(lo, hi, strides, npts, M, winning, choice, value, goal, keep, use_rank):
    N = len(winning)
    bad = np.zeros(N, dtype=np.bool_)
    n = lo.shape[1]
    for i in prange(N):
        if not winning[i] or goal[i]:
            continue
        if not keep[i]:
            bad[i] = True
            continue
        j = choice[i]
        if j < 0:
            bad[i] = True
            continue
        p = i * M + j
        if lo[p, 0] < 0:
            bad[i] = True
            continue
        tot = 1
        for k in range(n):
            tot *= hi[p, k] - lo[p, k] + 1
        for t in range(tot):
            rem = t
            c = 0
            for k in range(n):
                w = hi[p, k] - lo[p, k] + 1
                c += ((lo[p, k] + rem % w) % npts[k]) * strides[k]
                rem //= w
            if not winning[c] or (use_rank and value[c] >= value[i]):
                bad[i] = True
                break
    return bad


def certify(controller, boxes, keep=None) -> dict:
    """Check ``controller`` on ``boxes``; returns ``{"holds", "checked", "failed"}``.

    ``keep`` (N bools) is the predicate the run must satisfy outside the goal
    (default: no constraint).
    """
    N = boxes.n_cells
    reach_kind = controller.value is not None
    keep = np.ones(N, bool) if keep is None else np.ascontiguousarray(keep, bool)
    goal = controller.goal if controller.goal is not None else np.zeros(N, bool)
    value = controller.value if reach_kind else np.zeros(N, np.int32)
    bad = _check(boxes.lo, boxes.hi, boxes.grid.strides, boxes.grid.npts, boxes.n_inputs,
                 np.ascontiguousarray(controller.winning), controller.choice.astype(np.int32),
                 value.astype(np.int32), np.ascontiguousarray(goal), keep, reach_kind)
    failed = np.flatnonzero(bad)
    return {"holds": bool(len(failed) == 0), "checked": int((controller.winning & ~goal).sum()),
            "failed": failed[:20].tolist(), "method": "ranking function" if reach_kind
            else "closed-loop invariant"}
