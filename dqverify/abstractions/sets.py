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

A set may also carry **constraints** (:class:`Constraint`, the spec's ``where``): the set is
the union of its boxes intersected with every constraint ``g(x) ⋈ h(x)`` (⋈ one of
``< <= > >=``). Constraints are decided on a whole cell by the outward-rounded interval
evaluator (:mod:`dqverify.systems.interval`), on the cell widened by z and by a relative
:data:`TOUCH_MARGIN` (the rounding of the cell bounds): ``inner`` needs every constraint *proven* on
the cell, ``outer`` drops a cell only where some constraint is *proven false* on it. A cell where
the evaluator cannot decide is therefore outside ``inner`` and inside ``outer``, the
conservative label for both polarities; interval overestimation can only cost cells, never
soundness.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import InvalidSpec
from ..systems.interval import interval_eval

__all__ = ["Box", "Constraint", "InputSet", "NamedSet", "TOUCH_MARGIN"]

TOUCH_MARGIN = 1e-10
#: boxes per interval evaluation of a constraint (bounds the temporary arrays)
CONSTRAINT_CHUNK = 1 << 18

@dataclass(frozen=True, eq=False)
class Constraint:
    """A state constraint ``lhs ⋈ rhs`` (⋈ one of < <= > >=) from a spec's ``where``.

    ``fn`` is a casadi SX Function x (n) -> the comparison's truth value (1 or 0); ``text`` is
    the source, kept for reports and plots.
    """

    text: str
    fn: ca.Function

    @classmethod
    def from_expression(cls, text: str, x: ca.SX, e: ca.SX, relation: str | None) -> "Constraint":
        """Wrap the parsed ``e`` of ``text`` over the state symbols ``x``; ``relation`` is the
        top-level comparison of the text (:func:`dqverify.systems.expr.top_comparison`), and
        anything but < <= > >= is refused (:class:`InvalidSpec`). casadi may have folded a
        comparison to a constant (``0*p <= 0``): that is a constraint that always or never
        holds."""
        if relation not in ("<", "<=", ">", ">="):
            raise InvalidSpec("expected a comparison of two expressions with one of "
                              "< <= > >=, e.g. \"v*sin(gam) >= -0.91\"")
        return cls(text, ca.Function("where", [x], [ca.SX(e)], ["x"], ["holds"]))

    def decide(self, lo, hi) -> tuple:
        """(proven true, proven false) on the boxes [lo, hi] (P×n each), by the interval
        evaluator rounded outward; a box where neither is proven is undecided, and so is one
        where the expression may be undefined or infinite at some point (NaN compares false,
        which the enclosure of the defined part does not see)."""
        lo = np.atleast_2d(np.asarray(lo, np.float64))
        hi = np.atleast_2d(np.asarray(hi, np.float64))
        t = np.zeros(len(lo), dtype=bool)
        f = np.zeros(len(lo), dtype=bool)
        with np.errstate(all="ignore"):
            for a in range(0, len(lo), CONSTRAINT_CHUNK):
                b = min(len(lo), a + CONSTRAINT_CHUNK)
                (iv,), (undefined,) = interval_eval(self.fn, [(lo[a:b], hi[a:b])],
                                                    track_undefined=True)
                ok = ~undefined[:, 0]
                t[a:b] = ok & (iv.lo[:, 0] >= 1.0)
                f[a:b] = ok & (iv.hi[:, 0] <= 0.0)
        return t, f

    def holds(self, X) -> np.ndarray:
        """The constraint at the points X (P×n), evaluated in floating point."""
        X = np.atleast_2d(np.asarray(X, np.float64))
        if not len(X):
            return np.zeros(0, dtype=bool)
        with np.errstate(all="ignore"):
            v = np.asarray(self.fn.map(len(X))(X.T)).ravel()
        return v >= 1.0


def _padded(lo, hi):
    """The boxes [lo, hi] grown by the rounding margin (TOUCH_MARGIN relative to the larger
    end's magnitude, at least TOUCH_MARGIN)."""
    pad = TOUCH_MARGIN * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    return lo - pad, hi + pad


def _around(centres_of, half):
    """A ``bounds_of`` for :meth:`NamedSet._proven`: the boxes centre ± half."""
    def bounds(ids):
        c = centres_of(ids)
        return c - half, c + half
    return bounds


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
class InputSet:
    """A union of :class:`Box` es over the inputs (``[sets.NAME] inputs = [...]``): an input
    atom, true at a step when the input applied there lies in it. Inputs are lattice points
    computed as origin + kη in floating point (−0.9 + 7·0.2 = 0.5000000000000001): membership
    is read at the lattice's resolution, the boxes grown by ``tol`` (10⁻⁹ η per coordinate), so
    the points the user wrote on a bound belong to the set on both routes — the game's
    restriction and the simulation's check read the same membership."""

    name: str
    boxes: tuple
    tol: tuple = ()

    def contains(self, U) -> np.ndarray:
        U = np.atleast_2d(np.asarray(U, np.float64))
        tol = np.asarray(self.tol, np.float64) if self.tol else 0.0
        out = np.zeros(len(U), dtype=bool)
        for b in self.boxes:
            out |= np.all((U >= np.array(b.lo) - tol) & (U <= np.array(b.hi) + tol), axis=1)
        return out


@dataclass(frozen=True)
class NamedSet:
    """A union of :class:`Box` es with a name, intersected with the :class:`Constraint` s
    in ``where`` (none: the boxes alone)."""

    name: str
    boxes: tuple
    where: tuple = ()

    def distance(self, x) -> np.ndarray | None:
        """Euclidean distance of each row of ``x`` to the union of the boxes (0 inside), or
        None for a set with ``where`` constraints (no closed form)."""
        if self.where:
            return None
        x = np.atleast_2d(np.asarray(x, np.float64))
        out = np.full(len(x), np.inf)
        for b in self.boxes:
            gap = np.maximum(np.maximum(np.array(b.lo) - x, x - np.array(b.hi)), 0.0)
            out = np.minimum(out, np.sqrt((gap * gap).sum(axis=1)))
        return out

    def contains(self, x) -> np.ndarray:
        x = np.atleast_2d(x)
        out = np.zeros(len(x), dtype=bool)
        for b in self.boxes:
            out |= b.contains(x)
        for c in self.where:
            idx = np.flatnonzero(out)
            out[idx] = c.holds(x[idx])
        return out

    # -- constraints on cells: only the cells the boxes leave are evaluated --------------
    def _proven(self, mask, bounds_of, need):
        """Refine ``mask`` by the constraints: ``need="true"`` keeps the cells where every
        constraint is proven, ``need="not_false"`` drops those where one is proven false.
        ``bounds_of(ids)`` gives the boxes (lo, hi), k×n each, of the candidate ids; they are
        widened by the rounding margin before the decision."""
        if not self.where:
            return mask
        mask = np.array(mask, dtype=bool, copy=True)
        for c in self.where:
            idx = np.flatnonzero(mask)
            for a in range(0, len(idx), CONSTRAINT_CHUNK):
                part = idx[a:a + CONSTRAINT_CHUNK]
                lo, hi = bounds_of(part)
                lo, hi = _padded(lo, hi)
                t, f = c.decide(lo, hi)
                mask[part] = t if need == "true" else ~f
        return mask

    def _grid_proven(self, grid, mask, need, z=None):
        """:meth:`_proven` on grid cells, each widened by ``z`` (uniform and rectilinear
        grids)."""
        if not self.where:
            return mask
        axes = [grid.cell_bounds(k) for k in range(grid.n)]
        zz = np.zeros(grid.n) if z is None else np.broadcast_to(np.asarray(z, float), (grid.n,))

        def bounds(ids):
            c = grid.coords(ids)
            lo = np.stack([axes[k][0][c[:, k]] - zz[k] for k in range(grid.n)], axis=1)
            hi = np.stack([axes[k][1][c[:, k]] + zz[k] for k in range(grid.n)], axis=1)
            return lo, hi
        return self._proven(mask, bounds, need)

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
        return self._grid_proven(grid, self._mask(grid, axis_mask), "true", z=z)

    def outer(self, grid, z=None) -> np.ndarray:
        """Mask of cells touching the set (closed contact included), each cell widened by
        ``z`` per coordinate (see :meth:`inner`)."""

        def axis_mask(b, k, x):
            clo, chi = grid.cell_bounds(k)
            if z is not None:
                clo, chi = clo - z[k], chi + z[k]
            return ((b.lo[k] - TOUCH_MARGIN) <= chi) & (clo <= (b.hi[k] + TOUCH_MARGIN))
        return self._grid_proven(grid, self._mask(grid, axis_mask), "not_false", z=z)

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
        return self._proven(self._mask(grid, axis_mask), _around(grid.centres, np.abs(m)),
                            _margin_need(m))

    def inner_cells(self, lo, hi) -> np.ndarray:
        """:meth:`inner` for arbitrary cells given by their bounds (P×n each)."""
        out = np.zeros(len(lo), dtype=bool)
        for b in self.boxes:
            out |= np.all((np.asarray(b.lo) <= lo) & (hi <= np.asarray(b.hi)), axis=1)
        return self._cells_proven(out, lo, hi, "true")

    def outer_cells(self, lo, hi) -> np.ndarray:
        """:meth:`outer` for arbitrary cells given by their bounds (P×n each)."""
        out = np.zeros(len(lo), dtype=bool)
        for b in self.boxes:
            out |= np.all(((np.asarray(b.lo) - TOUCH_MARGIN) <= hi)
                          & (lo <= (np.asarray(b.hi) + TOUCH_MARGIN)), axis=1)
        return self._cells_proven(out, lo, hi, "not_false")

    def _cells_proven(self, mask, lo, hi, need):
        lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        return self._proven(mask, lambda ids: (lo[ids], hi[ids]), need)

    def within_points(self, X, margin) -> np.ndarray:
        """:meth:`within` for arbitrary cell centres X (P×n)."""
        m = np.broadcast_to(np.asarray(margin, float), (X.shape[1],))
        out = np.zeros(len(X), dtype=bool)
        for b in self.boxes:
            blo, bhi = np.asarray(b.lo, float), np.asarray(b.hi, float)
            ok = np.where(np.isfinite(blo), (blo + m) <= X, True)
            ok &= np.where(np.isfinite(bhi), X <= (bhi - m), True)
            out |= np.all(ok, axis=1)
        X = np.asarray(X, np.float64)
        return self._proven(out, _around(lambda ids: X[ids], np.abs(m)), _margin_need(m))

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


def _margin_need(m):
    """A margin ε ≥ 0 asks the constraints proven on c ± ε; −ε, not proven false there."""
    if np.all(m >= 0):
        return "true"
    if np.all(m <= 0):
        return "not_false"
    raise ValueError("a margin must not mix signs across coordinates")
