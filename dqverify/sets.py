"""Named sets (unions of boxes) and their sound labelling of grid cells.

A named set is a union of boxes; a box may leave a dimension unbounded
("any"). For a cell grid each atom gets two masks:

``inner``
    cells lying entirely inside the set: lo ≤ c − η/2 and c + η/2 ≤ hi
    in every bounded dimension (SCOTS's target rule);
``outer``
    cells touching the set: c inside the box grown by η/2 + 10⁻¹⁰
    (SCOTS's obstacle rule; the 10⁻¹⁰ absorbs the rounding of c).

A state predicate is labelled *soundly* by polarity: in negation normal form
a positive atom uses ``inner`` (every point of the cell is in the set), a
negated atom the complement of ``outer`` (no point of the cell is in it).
A cell labelled by a predicate then satisfies it at every one of its points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InvalidSpec

__all__ = ["Box", "NamedSet", "TOUCH_MARGIN"]

TOUCH_MARGIN = 1e-10


@dataclass(frozen=True)
class Box:
    """An axis-aligned box; ``lo``/``hi`` are tuples, ±inf for "any"."""

    lo: tuple
    hi: tuple

    def __post_init__(self):
        if len(self.lo) != len(self.hi):
            raise InvalidSpec("box bounds differ in length")
        for k, (a, b) in enumerate(zip(self.lo, self.hi)):
            if not a <= b:
                raise InvalidSpec(f"box dimension {k}: lower {a} exceeds upper {b}")

    @property
    def n(self):
        return len(self.lo)

    def contains(self, x) -> np.ndarray:
        x = np.atleast_2d(x)
        return np.all((x >= np.array(self.lo)) & (x <= np.array(self.hi)), axis=1)


@dataclass(frozen=True)
class NamedSet:
    """A union of :class:`Box` es with a name."""

    name: str
    boxes: tuple

    def contains(self, x) -> np.ndarray:
        x = np.atleast_2d(x)
        out = np.zeros(len(x), dtype=bool)
        for b in self.boxes:
            out |= b.contains(x)
        return out

    def inner(self, grid) -> np.ndarray:
        """Mask of cells lying entirely inside the set."""
        X = grid.centres()
        h = grid.eta / 2.0
        out = np.zeros(len(X), dtype=bool)
        for b in self.boxes:
            lo, hi = np.array(b.lo), np.array(b.hi)
            ok = np.ones(len(X), dtype=bool)
            for k in range(grid.n):
                if np.isfinite(lo[k]):
                    ok &= lo[k] <= (X[:, k] - h[k])
                if np.isfinite(hi[k]):
                    ok &= (X[:, k] + h[k]) <= hi[k]
            out |= ok
        return out

    def outer(self, grid) -> np.ndarray:
        """Mask of cells touching the set (closed contact included)."""
        X = grid.centres()
        c = grid.eta / 2.0 + TOUCH_MARGIN
        out = np.zeros(len(X), dtype=bool)
        for b in self.boxes:
            lo, hi = np.array(b.lo), np.array(b.hi)
            ok = np.ones(len(X), dtype=bool)
            for k in range(grid.n):
                ok &= ((lo[k] - c[k]) <= X[:, k]) & (X[:, k] <= (hi[k] + c[k]))
            out |= ok
        return out
