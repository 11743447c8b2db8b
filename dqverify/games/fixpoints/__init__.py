"""Fixed points on abstractions with box-shaped successor sets.

The games are played against the abstraction's nondeterminism: the
controller picks an input, the abstraction any successor cell of the box.
Both fixed points run as worklists with counters, as SCOTS does, so each
transition is touched a bounded number of times instead of once per
iteration:

* :func:`reach` — least fixed point μY. T ∪ (D ∩ CPre(Y)), in breadth-first
  order; a pair (i, j) fires when the last of its successors is won, and i
  gets the value 1 + (largest successor value). Values are the number of
  steps within which the target is reached, and the controller that keeps
  an input of strictly smaller successor values attains them.
* :func:`safety` — greatest fixed point νZ. S ∩ CPre(Z): a dead cell kills
  every pair whose box contains it; a cell dies when its last live pair
  does.

Predecessors are never stored: pairs are bucketed by the lower corner of
their successor box, and the pairs whose box contains cell c are found among
the buckets of the cells c − d, 0 ≤ d < (largest box width). This costs a
few bytes per pair instead of 4 bytes per transition.

Response formulas are played on the product of the abstraction with a
deterministic :class:`Monitor` (its state is read off the cells along the
run); every kernel takes the monitor, and the trivial one (one state) gives
the plain games. The results are checked independently by
:mod:`dqverify.checks.certify` and :mod:`dqverify.checks.modelcheck`.
"""

from .index import PredIndex, TiledIndex, global_buckets, predecessor_index
from .solve import (
                    PersistenceResult,
                    ReachResult,
                    RecurrenceResult,
                    SafetyResult,
                    pairs_inside,
                    pairs_inside_ranges,
                    persistence,
                    reach,
                    reach_allowed,
                    recurrence,
                    safety,
)
from .sweeps import Monitor, ReachSweep, SafetySweep, first_frontier

__all__ = ["PredIndex", "predecessor_index", "reach", "safety", "reach_allowed", "pairs_inside",
           "recurrence", "persistence", "Monitor", "ReachResult", "SafetyResult",
           "RecurrenceResult", "PersistenceResult", "ReachSweep", "SafetySweep",
           "first_frontier", "pairs_inside_ranges", "global_buckets", "TiledIndex"]
