"""What the fixed points allocate on stored boxes, array by array: the memory guard's estimate
after the abstraction (docs/performance.md, "The memory guard").

Before the abstraction the guard can only bound the run (every pair enabled, the widest
counters and keys, grouped buckets; :func:`dqverify.resources.pairs_estimate`). Once the boxes
and their predecessor index exist, what decides the synthesis arrays is known: the enabled
pairs E (the index's slots) and the largest box widths (the counters' dtype).
:func:`synthesis_bytes` adds up the arrays :mod:`.sweeps` and :mod:`.solve` allocate for each
fixed shape, at their dtypes, at the moment the most of them are alive.
"""

from __future__ import annotations

import numba
import numpy as np

from .sweeps import _counter_dtype, _node_dtype


def synthesis_bytes(index, pairs: int, kind: str, cells: int, *, monitor_states: int = 1,
                    modes: int = 1, threads: int | None = None) -> int:
    """Bytes the synthesis of the fixed shape ``kind`` allocates on stored boxes once their
    predecessor ``index`` (a :class:`~.index.PredIndex`, built and resident) exists.

    ``monitor_states``: the Q of the response monitor (recurrence); ``modes``: the attractors a
    recurrence keeps (one per target and response). Per slot of the index (an enabled pair):
    the counters, at the dtype the largest box asks for, or the good flags; per pair the
    permissive bits; per (monitor state, cell) the values, choices, queue flags, frontier and
    the threads' found rows; per memory state and cell the controller's arrays, per cell the
    monitor's label class (and for a recurrence the temporaries of its construction). Allocated
    bytes, not resident ones: pages of np.zeros that are never written stay out of the
    resident set, so the sum bounds it."""
    T = threads or numba.get_num_threads()
    P, E, N, Q = pairs, len(index.order), cells, monitor_states
    cb = np.dtype(_counter_dtype(index.maxw)).itemsize
    nd = np.dtype(_node_dtype(Q * N)).itemsize
    cells_ = Q * N * (4 + 4 + 1 + nd + T * nd + 2)  # value, choice, queued, frontier, found, masks
    reach = Q * E * cb + Q * P + cells_
    safety = Q * E + Q * P + Q * N * (2 + 4 * T + nd + T * nd)  # goodq, good, alive, gct, ...
    return _shape_bytes(kind, reach, safety, P, N, Q, modes)


def _shape_bytes(kind, reach, safety, P, N, Q=1, modes=1) -> int:
    """The fixed shape ``kind`` from the bytes of one attractor (``reach``) and one safety game
    (``safety``) at their largest: which of them are alive together, the permissive bits kept
    between them, and the controller's arrays (per memory state and cell) and the monitor's
    label classes (per cell)."""
    controller = 12 * max(Q * modes, 2) * N + 8 * N
    if kind in ("reach", "until"):
        work = reach
    elif kind == "safety":
        work = safety
    elif kind == "reach_safe":  # the invariant's good pairs stay while the attractor runs
        work = max(safety, P + reach + P)
    elif kind == "persistence":  # an attractor and a safety game alive together
        work = reach + safety
    elif kind == "recurrence":  # exit pairs, and every mode's attractor
        work = max(safety, Q * P + modes * (Q * P + 8 * Q * N) + reach)
        controller += 48 * N  # the int64 indexes and temporaries of the memory's construction
    else:
        raise ValueError(f"no layout for the fixed shape {kind!r}")
    return work + controller + SMALL_OBJECTS


#: the Python objects and small arrays of a synthesis, whatever its size
SMALL_OBJECTS = 2 ** 20


def explicit_synthesis_bytes(model, kind: str, *, modes: int = 1) -> int:
    """:func:`synthesis_bytes` for an explicit model (CSR successor rows, a dynamic
    abstraction): the inverse CSR of its transitions (a pair id per transition, an offset per
    state), int32 counters per pair for an attractor, good flags per pair for a safety game;
    explicit models take no response monitor."""
    P, N, T = len(model.succ_off) - 1, model.n_cells, len(model.succ)
    pred = 4 * T + 16 * (N + 1)  # pair ids, offsets and the fill cursors
    reach = 4 * P + P + 16 * N  # counters, the permissive bits, value, choice, queue
    safety = 2 * P + 12 * N  # good flags (and their copy), the live counts, the queue
    return pred + _shape_bytes(kind, reach, safety, P, N, modes=modes)
