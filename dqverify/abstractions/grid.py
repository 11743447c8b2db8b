"""Uniform grids of cells, with SCOTS v0.2's exact conventions.

Grid points are integer multiples of η counted from 0 (not from the lower
bound); the cells are the boxes point ± η/2. Per dimension, with
δ = η/10¹⁰ and s = sign,

    first = s(lb)·llround(|lb|/η + s(lb)(0.5 − δ))·η
    last  = s(ub)·llround(|ub|/η − s(ub)(0.5 − δ))·η

A periodic dimension (an angle) is tiled from its lower bound instead, with
(ub − lb)/η cells that wrap around.

Cell ids are row-major with dimension 0 fastest: id = Σ_k c_k·NN_k with
NN_0 = 1, NN_k = NN_{k−1}·N_{k−1}, as SCOTS's ``UniformGrid``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidSpec

__all__ = ["UniformGrid", "llround", "MAX_POINTS_PER_DIM"]

#: most grid points in one dimension (cell coordinates stay exact in a double and an int64)
MAX_POINTS_PER_DIM = 2.0 ** 40


def llround(x: float) -> int:
    """C's llround: round half away from zero (exact for |x| < 2**52)."""
    a = abs(x)
    r = math.floor(a)
    if a - r >= 0.5:
        r += 1
    return int(r) if x >= 0 else -int(r)


def _sign(v):
    return int(v > 0) - int(v < 0)


def _strides(npts) -> np.ndarray:
    """Flat-id strides of a grid with ``npts`` points per dimension (dimension 0 fastest)."""
    return np.concatenate([[1], np.cumprod(np.asarray(npts, np.int64))[:-1]]).astype(np.int64)


def _coords(ids, strides, npts) -> np.ndarray:
    """Integer coordinates (…, n) of flat cell ids."""
    ids = np.asarray(ids, dtype=np.int64)
    return np.stack([(ids // s) % m for s, m in zip(strides, npts)], axis=-1)


def _periodic_tiles(lb, ub, eta, k) -> tuple:
    """(first centre, cells) of a periodic dimension: tiled from its lower bound (centres
    lb + η/2 + kη), exactly: (ub − lb)/η must be an integer."""
    period = ub - lb
    cells = llround(period / eta)
    if cells < 1 or abs(cells * eta - period) > 1e-9 * max(1.0, period):
        raise InvalidSpec(
            f"periodic dimension {k}: cells of width {eta} do not tile the period "
            f"{period} ({period / eta:.6g} cells); choose eta = period/N")
    return lb + eta / 2.0, cells


@dataclass(frozen=True, eq=False)
class UniformGrid:
    """A uniform grid: ``first`` (n,), ``eta`` (n,), ``npts`` (n,) int."""

    first: np.ndarray
    eta: np.ndarray
    npts: np.ndarray
    periodic: tuple = ()

    def __post_init__(self):
        if not self.periodic:
            object.__setattr__(self, "periodic", (False,) * len(self.eta))

    @property
    def periodic_mask(self) -> np.ndarray:
        return np.array(self.periodic, dtype=np.bool_)

    @property
    def period(self) -> np.ndarray:
        """npts·η per dimension (the period of the periodic ones)."""
        return self.npts * self.eta

    @classmethod
    def scots(cls, lb, ub, eta, periodic=None) -> "UniformGrid":
        """The grid SCOTS v0.2 lays over the box [lb, ub] with spacing eta.

        A periodic dimension is tiled from its lower bound instead (centres
        lb + η/2 + kη) and must be tiled exactly: (ub − lb)/η must be an
        integer N (e.g. [−π, π] with η = 2π/35: 35 cells); its cells wrap.
        """
        lb, ub, eta = (np.asarray(v, dtype=np.float64).ravel() for v in (lb, ub, eta))
        if not (len(lb) == len(ub) == len(eta)):
            raise InvalidSpec("lower, upper and eta must have the same length")
        first = np.empty_like(lb)
        npts = np.empty(len(lb), dtype=np.int64)
        for k in range(len(lb)):
            if not eta[k] > 0:
                raise InvalidSpec(f"eta[{k}] must be positive, got {eta[k]}")
            if lb[k] > ub[k]:
                raise InvalidSpec(f"lower[{k}] = {lb[k]} exceeds upper[{k}] = {ub[k]}")
            span = abs(lb[k]) / eta[k] + abs(ub[k]) / eta[k]
            if not span < MAX_POINTS_PER_DIM:
                raise InvalidSpec(f"dimension {k}: about {span:.3g} cells of width {eta[k]:g}, "
                                  f"more than the {MAX_POINTS_PER_DIM:.0e} a grid dimension may "
                                  "have")
            d = eta[k] / 1e10
            sl, su = _sign(lb[k]), _sign(ub[k])
            nl = llround(abs(lb[k]) / eta[k] + sl * (0.5 - d))
            nu = llround(abs(ub[k]) / eta[k] - su * (0.5 - d))
            count = su * nu - sl * nl + 1
            if count > MAX_POINTS_PER_DIM:
                raise InvalidSpec(f"dimension {k}: eta = {eta[k]:g} gives no usable grid on "
                                  f"[{lb[k]:g}, {ub[k]:g}]")
            npts[k] = max(count, 0)
            first[k] = float(sl) * float(nl) * eta[k]
            if npts[k] < 1:
                raise InvalidSpec(f"dimension {k}: no grid point lies in [{lb[k]}, {ub[k]}]")
        per = tuple(bool(b) for b in (periodic if periodic is not None else [False] * len(lb)))
        for k, pk in enumerate(per):
            if pk:
                first[k], npts[k] = _periodic_tiles(lb[k], ub[k], eta[k], k)
        return cls(first, eta.copy(), npts, per)

    @classmethod
    def lattice(cls, lb, ub, eta, periodic=None, origin=None) -> "UniformGrid":
        """The grid of spacing eta whose points are origin + kη inside [lb, ub] (up to a relative
        10⁻⁹ of η at the bounds); ``origin`` None is SCOTS's anchoring (:meth:`scots`: the
        multiples of η), a periodic dimension is tiled from its lower bound whatever the
        origin."""
        if origin is None:
            return cls.scots(lb, ub, eta, periodic)
        lb, ub, eta = (np.asarray(v, dtype=np.float64).ravel() for v in (lb, ub, eta))
        origin = np.asarray(origin, dtype=np.float64).ravel()
        per = tuple(bool(b) for b in (periodic if periodic is not None else [False] * len(lb)))
        first, npts = np.empty_like(lb), np.empty(len(lb), dtype=np.int64)
        for k in range(len(lb)):
            if not eta[k] > 0 or lb[k] > ub[k]:
                raise InvalidSpec(f"dimension {k}: expected eta > 0 and lower <= upper")
            if per[k]:
                first[k], npts[k] = _periodic_tiles(lb[k], ub[k], eta[k], k)
                continue
            if not abs(lb[k] - origin[k]) / eta[k] + abs(ub[k] - origin[k]) / eta[k] \
                    < MAX_POINTS_PER_DIM:
                raise InvalidSpec(f"dimension {k}: eta = {eta[k]:g} gives no usable grid on "
                                  f"[{lb[k]:g}, {ub[k]:g}]")
            i0 = math.ceil((lb[k] - origin[k]) / eta[k] - 1e-9)
            i1 = math.floor((ub[k] - origin[k]) / eta[k] + 1e-9)
            if i1 < i0:
                raise InvalidSpec(f"dimension {k}: no point origin + k*eta = {origin[k]:g} + "
                                  f"k*{eta[k]:g} lies in [{lb[k]}, {ub[k]}]")
            first[k] = origin[k] + i0 * eta[k]
            npts[k] = i1 - i0 + 1
        return cls(first, eta.copy(), npts, per)

    def hull(self) -> tuple:
        """(lo, hi): the box the cells cover (the outer cells' faces)."""
        return self.first - self.eta / 2.0, self.last + self.eta / 2.0

    @property
    def n(self) -> int:
        return len(self.eta)

    @property
    def size(self) -> int:
        return math.prod(int(v) for v in self.npts)  # exact: np.prod would wrap past 2^63

    @property
    def last(self) -> np.ndarray:
        return self.first + self.eta * (self.npts - 1)

    @property
    def strides(self) -> np.ndarray:
        return _strides(self.npts)

    def coords(self, ids) -> np.ndarray:
        """Integer coordinates (P, n) of cell ids."""
        return _coords(ids, self.strides, self.npts)

    def centres(self, ids=None) -> np.ndarray:
        """Cell centres (P, n), computed as SCOTS's ``itox``."""
        if ids is None:
            ids = np.arange(self.size)
        c = self.coords(ids)
        return self.first + c * self.eta

    def axis(self, k) -> np.ndarray:
        return self.first[k] + np.arange(self.npts[k]) * self.eta[k]

    def locate(self, x) -> np.ndarray:
        """Cell ids of points (P, n) as SCOTS's ``xtoi``; -1 outside the grid."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        x = self.wrap(x)
        ids = np.zeros(len(x), dtype=np.int64)
        ok = np.ones(len(x), dtype=bool)
        for k in range(self.n):
            d = x[:, k] - self.first[k]
            h = self.eta[k] / 2.0
            c = np.floor((d + h) / self.eta[k])
            if self.periodic[k]:
                # wrapped into [first - h, first - h + period]: every value has a cell (the
                # lower edge included; rounding may give the upper edge: the last cell)
                c = np.where(np.isfinite(c), c, -1.0)
                ok &= c >= 0
            else:
                ok &= (d > -h) & (d < self.npts[k] * self.eta[k] + h)
                ok &= (c >= 0) & (c < self.npts[k])
            ids += np.clip(c, 0, self.npts[k] - 1).astype(np.int64) * self.strides[k]
        return np.where(ok, ids, -1)

    def wrap(self, x) -> np.ndarray:
        """Points with periodic coordinates brought into the grid's range."""
        if not any(self.periodic):
            return x
        x = np.array(x, dtype=np.float64, copy=True)
        for k in np.flatnonzero(self.periodic_mask):
            lo = self.first[k] - self.eta[k] / 2.0
            x[..., k] = lo + np.mod(x[..., k] - lo, self.period[k])
        return x

    def edges(self, k) -> np.ndarray:
        """Boundaries of the cells along axis k (npts[k] + 1)."""
        return self.first[k] + (np.arange(self.npts[k] + 1) - 0.5) * self.eta[k]

    def cell_bounds(self, k) -> tuple:
        """(lower, upper) ends of the cells along axis k."""
        a = self.axis(k)
        return a - self.eta[k] / 2.0, a + self.eta[k] / 2.0

    def half_widths(self) -> np.ndarray:
        """Per cell (size, n): how far the cell reaches from its centre in each coordinate."""
        return np.broadcast_to(self.eta / 2.0, (self.size, self.n)).copy()

    def to_dict(self) -> dict:
        return {"first": self.first.tolist(), "eta": self.eta.tolist(),
                "npts": self.npts.tolist(), "periodic": list(self.periodic)}


@dataclass(frozen=True, eq=False)
class RectilinearGrid:
    """A product of non-uniform axes: per coordinate k, cell j is the closed interval
    [edges[k][j], edges[k][j+1]] and is represented by ``points[k][j]`` (a value of the
    quantizer, not necessarily the interval's midpoint). Same id order as :class:`UniformGrid`
    (coordinate 0 varies fastest); no periodic coordinates."""

    points: tuple
    bounds: tuple

    def __post_init__(self):
        for k, (p, e) in enumerate(zip(self.points, self.bounds)):
            if len(e) != len(p) + 1 or np.any(np.diff(e) <= 0) or np.any(p < e[:-1]) \
                    or np.any(p > e[1:]):
                raise ValueError(f"axis {k}: need increasing edges around each point")

    @property
    def n(self) -> int:
        return len(self.points)

    @property
    def npts(self) -> np.ndarray:
        return np.array([len(p) for p in self.points], dtype=np.int64)

    @property
    def size(self) -> int:
        return math.prod(int(v) for v in self.npts)  # exact: np.prod would wrap past 2^63

    @property
    def periodic(self) -> tuple:
        return (False,) * self.n

    @property
    def periodic_mask(self) -> np.ndarray:
        return np.zeros(self.n, dtype=np.bool_)

    @property
    def strides(self) -> np.ndarray:
        return _strides(self.npts)

    def coords(self, ids) -> np.ndarray:
        return _coords(ids, self.strides, self.npts)

    def axis(self, k) -> np.ndarray:
        return np.asarray(self.points[k], float)

    def edges(self, k) -> np.ndarray:
        return np.asarray(self.bounds[k], float)

    def cell_bounds(self, k) -> tuple:
        e = self.edges(k)
        return e[:-1], e[1:]

    def centres(self, ids=None) -> np.ndarray:
        c = self.coords(np.arange(self.size) if ids is None else ids)
        return np.stack([self.axis(k)[c[..., k]] for k in range(self.n)], axis=-1)

    def half_widths(self) -> np.ndarray:
        c = self.coords(np.arange(self.size))
        out = np.empty((self.size, self.n))
        for k in range(self.n):
            p, e = self.axis(k), self.edges(k)
            out[:, k] = np.maximum(p - e[:-1], e[1:] - p)[c[:, k]]
        return out

    def locate(self, x) -> np.ndarray:
        """Cell ids of points (P, n); -1 outside (a point on a shared edge goes up)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        ids = np.zeros(len(x), dtype=np.int64)
        ok = np.ones(len(x), dtype=bool)
        for k in range(self.n):
            e = self.edges(k)
            c = np.searchsorted(e, x[:, k], side="right") - 1
            c = np.where(x[:, k] == e[-1], len(e) - 2, c)
            ok &= (c >= 0) & (c < len(e) - 1)
            ids += np.clip(c, 0, len(e) - 2) * self.strides[k]
        return np.where(ok, ids, -1)

    def wrap(self, x) -> np.ndarray:
        return x

    def to_dict(self) -> dict:
        return {"points": [self.axis(k).tolist() for k in range(self.n)],
                "edges": [self.edges(k).tolist() for k in range(self.n)]}
