"""Tiles of a uniform abstraction, spilled to disk under a memory budget.

When the in-memory estimate of a run exceeds ``--max-memory`` (``[execution] max_memory``),
the abstraction is built and solved in *tiles*: contiguous ranges of cell ids (slabs of the
slowest grid dimension), each owning the (cell, input) pairs of its cells.

* The successor boxes of all pairs live in two memory-mapped ``.npy`` files (rows in the
  global order ``i*M + j``, so a tile's boxes are one contiguous slice); the box kernel writes
  one tile at a time.
* Each tile has its own predecessor buckets (over the bucket range its boxes reach) and its
  own counters, memory-mapped too.
* Arrays per *cell* (values, winning sets, labels, the controller) stay in memory: they are
  smaller than the per-pair data by the number of inputs.

After a tile is processed its pages are handed back (``madvise(MADV_DONTNEED)`` on the mapping,
after ``msync`` where written): they stay in the page cache, not in the process's resident
memory, so the peak resident memory is about one tile's data plus the per-cell arrays.

The fixed points (:mod:`dqverify.games.fixpoints`) run one breadth-first level at a time over
all tiles; a pair belongs to the tile of its cell, so every write of a level (counters, values
of the tile's cells, the permissive bits of its pairs) is local to one tile, and the result —
values, winning sets, controller — is the in-memory one exactly (tested byte for byte).
"""

from __future__ import annotations

import mmap
import os
import shutil
import tempfile
import weakref
from dataclasses import dataclass

import numpy as np

__all__ = ["Spill", "release", "tile_ranges", "TilePlan", "plan_tiles"]


def release(*arrays) -> None:
    """Hand the resident pages of memory-mapped arrays back to the OS (no-op for RAM arrays);
    the data stay in the file (and the page cache)."""
    seen = set()
    for a in arrays:
        mm = getattr(a, "_mmap", None)
        if mm is None:
            base = getattr(a, "base", None)
            while base is not None and mm is None:
                mm = getattr(base, "_mmap", None)
                base = getattr(base, "base", None)
        if mm is None or id(mm) in seen:
            continue
        seen.add(id(mm))
        try:
            # a shared file mapping: dropping the page table entries keeps dirty pages in the
            # page cache (written back by the OS), so nothing needs flushing here
            mm.madvise(mmap.MADV_DONTNEED)
        except (ValueError, OSError, AttributeError):  # closed, or no madvise on this OS
            pass


@dataclass
class Spill:
    """A folder of memory-mapped arrays (removed by :meth:`close`)."""

    root: str = None
    _own: bool = False

    def __post_init__(self):
        if self.root is None:
            self.root = tempfile.mkdtemp(prefix="dqverify-tiles-")
            self._own = True
        else:  # a fresh folder inside the user's (made if missing), removed as a temporary one
            os.makedirs(self.root, exist_ok=True)
            self.root = tempfile.mkdtemp(prefix="dqverify-tiles-", dir=self.root)
            self._own = True
        # removed when the run's arrays are gone (open mappings outlive the files on POSIX)
        weakref.finalize(self, shutil.rmtree, self.root, True)

    def array(self, name: str, shape, dtype, fill=None) -> np.ndarray:
        """A new writeable memory-mapped array (``fill``: initial value, else undefined)."""
        path = os.path.join(self.root, name + ".npy")
        a = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=tuple(shape))
        if fill is not None:
            a[...] = fill
        return a

    def save(self, name: str, data: np.ndarray) -> np.ndarray:
        """``data`` written to the folder; returned memory-mapped read-only."""
        path = os.path.join(self.root, name + ".npy")
        np.save(path, np.ascontiguousarray(data))
        return np.load(path, mmap_mode="r")

    def reopen(self, a: np.ndarray) -> np.ndarray:
        """The file behind the writeable memory-mapped ``a``, flushed and mapped read-only."""
        a.flush()
        path = a.filename
        release(a)
        del a
        return np.load(path, mmap_mode="r")

    def close(self) -> None:
        if self._own:
            shutil.rmtree(self.root, ignore_errors=True)


def tile_ranges(N: int, cells: int) -> list:
    """Contiguous cell ranges [c0, c1) of at most ``cells`` cells covering 0..N-1."""
    cells = max(1, int(cells))
    return [(c0, min(N, c0 + cells)) for c0 in range(0, N, cells)]


@dataclass
class TilePlan:
    """How a run is split: ``ranges`` of cells, and where the tiles are spilled."""

    ranges: list
    spill: Spill
    budget: int = 0  # bytes (0: tiles forced by tile_cells, no budget)
    reason: str = ""
    #: bytes of tile data (memory-mapped index, counters, flags) that the fixed points may
    #: leave resident before handing pages back (None: no limit, the OS reclaims page cache
    #: as it needs; a budget plan sets it to the room its tiles were sized for)
    resident: int | None = None

    def __post_init__(self):
        self._held = {}

    @property
    def n_tiles(self) -> int:
        return len(self.ranges)

    def touch(self, *arrays) -> None:
        """The fixed points read or wrote ``arrays`` (memory-mapped tile data): their pages
        are handed back once the data touched since the last release exceed ``resident`` —
        not after every level, which would fault the same pages back in on the next one
        (a vehicle run in 8 tiles took 53 s of synthesis instead of 2.7 s that way)."""
        if self.resident is None:
            return
        for a in arrays:
            self._held[id(a)] = a
        if sum(int(a.nbytes) for a in self._held.values()) > self.resident:
            self.flush()

    def flush(self) -> None:
        """Hand back the pages of every array touched since the last release (at the end of
        a fixed point, so that the next stage starts from one tile's data)."""
        release(*self._held.values())
        self._held.clear()


#: bytes per (cell, input) pair that a tile keeps while it is processed: its successor boxes
#: (2n coordinates), bucket slots (pair id, width key, group start), counters and flags
def tile_pair_bytes(n: int, index_bytes: int, memory_states: int) -> int:
    return 2 * n * index_bytes + 4 + 2 + 4 + memory_states * 3


def fixed_bytes(cells: int, inputs: int, memory_states: int, threads: int) -> int:
    """Bytes kept in memory whatever the tiling: per cell (values, queues, per-thread buffers,
    labels, controller) and per pair (the permissive / good tables, 1 byte per memory state)."""
    return cells * (memory_states * (24 + 8 * threads) + 16) + cells * inputs * memory_states * 2


def plan_tiles(grid, inputs: int, index_bytes: int, memory_states: int, budget: int | None,
               tile_cells: int | None, spill_dir: str | None, threads: int,
               baseline: int = 350 << 20) -> TilePlan | None:
    """The tiling of a run, or None where it fits in memory.

    ``tile_cells`` forces tiles of that many cells (tests, and users who know better);
    otherwise tiles are used when the in-memory estimate exceeds ``budget``: the tile size
    is what leaves the per-cell arrays, the libraries (``baseline``) and two tiles in flight
    under the budget. Returns None also when no budget is given."""
    N, n = grid.size, grid.n
    slab = int(grid.strides[n - 1])  # cells per coordinate of the slowest dimension
    if tile_cells:
        return TilePlan(tile_ranges(N, tile_cells), Spill(spill_dir), 0,
                        f"[execution] tile_cells = {tile_cells}")
    if budget is None:
        return None
    per_pair = tile_pair_bytes(n, index_bytes, memory_states) + 12
    need = N * inputs * per_pair + fixed_bytes(N, inputs, memory_states, threads) + baseline
    if need <= budget:
        return None
    room = budget - baseline - fixed_bytes(N, inputs, memory_states, threads)
    if room <= 0:
        return TilePlan([], None, budget, "")  # caller refuses: the per-cell arrays do not fit
    cells = room // (2 * inputs * per_pair)
    cells = max(slab, (cells // slab) * slab) if cells >= slab else max(1, cells)
    return TilePlan(tile_ranges(N, cells), Spill(spill_dir), budget,
                    "in-memory estimate above the budget", resident=int(room))
