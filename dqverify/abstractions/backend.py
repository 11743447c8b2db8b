"""Execution back-ends of a uniform abstraction: where its successor boxes live and where the
fixed points that read them run.

One protocol, :class:`Backend`, chosen once when the abstraction is built (the pipeline's
memory plan and ``--scheduler`` decide; :class:`~dqverify.abstractions.uniform.TransitionBoxes`
keeps it in its declared ``backend`` field). The fixed points (:mod:`dqverify.games.fixpoints`),
the certificate check (:mod:`dqverify.checks.certify`), the sweeps of
:mod:`dqverify.games.onthefly` and the product game ask it, and know no back-end by name:

- :class:`InMemory` — every array in process memory (the default);
- :class:`Tiled` — the boxes and the index in tiles, memory-mapped in a spill folder under a
  memory budget (:mod:`dqverify.abstractions.tiles`): cell ranges, spilled work arrays, pages
  handed back as they are read;
- ``DaskBackend`` (:mod:`dqverify.distributed`) — the tiles on dask workers: the fixed points,
  the certificate and the closed-loop view run there, level by level.

The operations a back-end may run elsewhere take the in-process implementation as their first
argument (``local``): the in-process back-ends call it, a remote one runs its own. A new
back-end (posts computed on the fly, the automaton route in tiles) is one new class.
"""

from __future__ import annotations

import numpy as np

from .tiles import TilePlan

__all__ = ["Backend", "InMemory", "Tiled"]


class Backend:
    """The protocol, with the in-process behaviour: nothing is tiled, work arrays are plain
    numpy arrays, and every operation runs its ``local`` implementation here."""

    name = "in-process"

    def tile_ranges(self):
        """The cell ranges [c0, c1) of the tiles, or None when the abstraction is one piece."""
        return None

    def cell_ranges(self, n_cells) -> list:
        """The cell ranges a pass over every cell visits one after the other."""
        ranges = self.tile_ranges()
        return ranges if ranges is not None else [(0, n_cells)]

    def keep(self, name, array):
        """``array`` in this back-end's storage (a spilled tile: memory-mapped)."""
        return array

    def scratch(self, key, shape, dtype) -> np.ndarray:
        """A work array of a fixed point; ``key`` names it (part, purpose) for reuse."""
        return np.empty(shape, dtype=dtype)

    def touch(self, *arrays) -> None:
        """Arrays a fixed point has read: a tiled back-end hands their pages back under its
        budget."""

    def flush(self) -> None:
        """The end of a fixed point: every page touched is handed back."""

    def index(self, local, boxes):
        return local(boxes)

    def reach(self, local, *args):
        return local(*args)

    def safety(self, local, *args):
        return local(*args)

    def pairs_inside(self, local, *args):
        return local(*args)

    def reach_allowed(self, local, *args):
        return local(*args)

    def certify(self, local, *args):
        return local(*args)

    def sweep_cells(self, local, model, letters):
        """Where the sweeps of :mod:`dqverify.games.onthefly` run their kernels: ``local``
        (:class:`~dqverify.games.onthefly.LocalCells`) over the cell ranges in process; the
        workers that hold the boxes for a remote back-end."""
        return local(model, letters)

    def closed_loop_view(self, controller, model):
        """The (controller, model) the closed-loop model check reads: the model itself in
        process; the chosen pairs' boxes gathered from a remote one."""
        return controller, model


class InMemory(Backend):
    """Every array in process memory."""


class Tiled(Backend):
    """The tiles of a :class:`~dqverify.abstractions.tiles.TilePlan`: the cell ranges, the
    spilled arrays (when the plan spills) and the page budget."""

    name = "tiled"

    def __init__(self, plan: TilePlan):
        self.plan = plan
        self._scratch = {}

    def tile_ranges(self):
        return self.plan.ranges

    def keep(self, name, array):
        if self.plan.spill is None:  # the tiles' arrays stay in memory
            return array
        return self.plan.spill.save(name, array)

    def scratch(self, key, shape, dtype) -> np.ndarray:
        if self.plan.spill is None:
            return np.empty(shape, dtype=dtype)
        k = (key, tuple(shape), np.dtype(dtype).str)
        if k not in self._scratch:  # made once per part, shape and dtype, and reused
            part, name = key
            n = sum(1 for x in self._scratch if x[0][0] == part)
            self._scratch[k] = self.plan.spill.array(f"t{part}_{name}_{n}", shape, dtype)
        return self._scratch[k]

    def touch(self, *arrays) -> None:
        self.plan.touch(*arrays)

    def flush(self) -> None:
        if self.plan.spill is not None:
            self.plan.flush()
