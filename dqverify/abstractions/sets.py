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

from ..errors import InvalidSpec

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

    def inner(self, grid, z=None) -> np.ndarray:
        """Mask of cells lying entirely inside the set (each cell widened by ``z`` per
        coordinate: with a measurement error |x − x̃| ≤ z, every state measured in the cell)."""

        def axis_mask(b, k, x):
            lo, hi = b.lo[k], b.hi[k]
            clo, chi = grid.cell_bounds(k)
            if z is not None:
                clo, chi = clo - z[k], chi + z[k]
            ok = np.ones(len(x), dtype=bool)
            if np.isfinite(lo):
                ok &= lo <= clo
            if np.isfinite(hi):
                ok &= chi <= hi
            return ok
        return self._mask(grid, axis_mask)

    def outer(self, grid, z=None) -> np.ndarray:
        """Mask of cells touching the set (closed contact included), each cell widened by
        ``z`` per coordinate (see :meth:`inner`)."""

        def axis_mask(b, k, x):
            clo, chi = grid.cell_bounds(k)
            if z is not None:
                clo, chi = clo - z[k], chi + z[k]
            return ((b.lo[k] - TOUCH_MARGIN) <= chi) & (clo <= (b.hi[k] + TOUCH_MARGIN))
        return self._mask(grid, axis_mask)

    def within(self, grid, margin) -> np.ndarray:
        """Cells whose centre lies in the set shrunk by ``margin`` per coordinate (grown if
        negative): for margin ε, the ball of radius ε around the centre lies in the set;
        for margin −ε, a centre farther than ε from the set is outside this mask."""
        m = np.broadcast_to(np.asarray(margin, float), (grid.n,))

        def axis_mask(b, k, x):
            ok = np.ones(len(x), dtype=bool)
            if np.isfinite(b.lo[k]):
                ok &= (b.lo[k] + m[k]) <= x
            if np.isfinite(b.hi[k]):
                ok &= x <= (b.hi[k] - m[k])
            return ok
        return self._mask(grid, axis_mask)

    def inner_cells(self, lo, hi) -> np.ndarray:
        """:meth:`inner` for arbitrary cells given by their bounds (P×n each)."""
        out = np.zeros(len(lo), dtype=bool)
        for b in self.boxes:
            out |= np.all((np.asarray(b.lo) <= lo) & (hi <= np.asarray(b.hi)), axis=1)
        return out

    def outer_cells(self, lo, hi) -> np.ndarray:
        """:meth:`outer` for arbitrary cells given by their bounds (P×n each)."""
        out = np.zeros(len(lo), dtype=bool)
        for b in self.boxes:
            out |= np.all(((np.asarray(b.lo) - TOUCH_MARGIN) <= hi)
                          & (lo <= (np.asarray(b.hi) + TOUCH_MARGIN)), axis=1)
        return out

    def within_points(self, X, margin) -> np.ndarray:
        """:meth:`within` for arbitrary cell centres X (P×n)."""
        m = np.broadcast_to(np.asarray(margin, float), (X.shape[1],))
        out = np.zeros(len(X), dtype=bool)
        for b in self.boxes:
            blo, bhi = np.asarray(b.lo, float), np.asarray(b.hi, float)
            ok = np.where(np.isfinite(blo), (blo + m) <= X, True)
            ok &= np.where(np.isfinite(bhi), X <= (bhi - m), True)
            out |= np.all(ok, axis=1)
        return out

    def _mask(self, grid, axis_mask) -> np.ndarray:
        # a box condition is a product of per-axis conditions: evaluate it on the axes
        # (centres first + c*eta, as SCOTS's itox) and take the outer product
        out = np.zeros(grid.size, dtype=bool)
        for b in self.boxes:
            m = np.ones((1,) * grid.n, dtype=bool)
            for k in range(grid.n):
                shape = [1] * grid.n
                shape[grid.n - 1 - k] = int(grid.npts[k])  # dim 0 varies fastest
                m = m & axis_mask(b, k, grid.axis(k)).reshape(shape)
            out |= m.ravel()
        return out
