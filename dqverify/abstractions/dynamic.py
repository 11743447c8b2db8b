"""The dynamic symbolic model T_{τ,μ̄,η̄}(Σ): a union of local lattices (Sections IV–V).

Regions S_0, S_1, … are chosen along a guide path (:mod:`dqverify.abstractions.regions`);
region i carries the lattice [S_i]_{μ_i} of the zoom quantizer (spacing
Λ_l μ_i per coordinate, cells = boxes ± Λ_l μ_i / 2; :mod:`dqverify.abstractions.quantizer`).
An abstract state is a pair (region i, lattice point of S_i).

Transitions, refinement semantics (sound for any system with a sound growth
bound). From state (i, q) under input u let B = x(τ, q, u) ± (r(τ) + z)
cover every concrete successor of the cell. The choosing rule decides in
which region the concrete successor x' lives: it stays in region i while
x' ∈ S_i^ω; otherwise it moves to the next region of the sequence if x' lies
in S_{i+1}, and back to the previous one if not (so that a manoeuvre can go
back and forth across a region boundary). Hence

* B ⊆ S_i^ω: the successors are the cells of [S_i]_{μ_i} meeting B;
* otherwise, if B ⊆ S_{i+1}: the cells of [S_i]_{μ_i} meeting B ∩ S_i^ω and
  the cells of [S_{i+1}]_{μ_{i+1}} meeting B;
* otherwise, if B ⊆ S_{i−1}: the cells of [S_i]_{μ_i} meeting B ∩ S_i^ω, of
  [S_{i+1}]_{μ_{i+1}} meeting B ∩ S_{i+1}, and of [S_{i−1}]_{μ_{i−1}} meeting B;
* otherwise the input is not enabled at (i, q).

Every concrete transition of a point of the cell is matched by an abstract
one (the relation is a feedback refinement), so controllers synthesized on
this model are correct for the real system run with the same region rule.
The sequence is closed into a cycle (the guide path returns to its start,
and the last region hands over to S_1, which lies ahead of S_0), so a
patrolling controller can go round for ever. Cells touching an excluded
set get no transitions.

The bisimulation semantics of the paper (Δ₂(q, u) = Q_{μ_i}(x(τ, q, u)),
deterministic) is only sound for δ-GAS systems under Theorem 1/2; it is not
built here for the vehicle, which is not δ-GAS.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from ..errors import InvalidRegion
from .explicit import ExplicitModel, reduce_inputs
from .grid import RectilinearGrid, UniformGrid
from .quantizer import UniformQuantizer
from .regions import Region

__all__ = ["DynamicModel", "region_lattice", "build_dynamic", "eta_inputs", "finest_spacing"]

log = logging.getLogger(__name__)


def region_lattice(region, Lambda, quantizer=None):
    """[S_i]_{μ_i}: the cells of the zoom quantizer Q_{μ_i} that meet S_i, so that the cells
    cover S_i (a region need not be aligned with the lattice; points inside S_i alone could
    leave a strip of S_i near its boundary uncovered).

    For the uniform quantizer (``quantizer`` None or uniform) a small :class:`UniformGrid` of
    the points k Λ_l μ_i with cells ± Λ_l μ_i / 2. For any other quantizer with per-coordinate
    ``levels(l)`` and cell ``edges(l)`` a :class:`RectilinearGrid` of the values μ_i·level
    whose cells μ_i·[edge_j, edge_j+1] meet S_i; a region reaching beyond the zoomed range
    (where q saturates) is refused."""
    if quantizer is not None and not isinstance(quantizer, UniformQuantizer):
        return _rectilinear_lattice(region, quantizer)
    step = np.asarray(Lambda, float) * region.mu
    kmin = np.ceil(region.lo / step - 0.5 - 1e-9)  # a point on a shared edge is located in
    # the upper cell: keep both cells at an edge (one extra state at worst)
    kmax = np.floor(region.hi / step + 0.5 + 1e-9)
    count = kmax - kmin + 1
    if region.wrap >= 0:  # the whole period, tiled from the window's lower bound: it wraps
        w = region.wrap
        cells = (region.hi[w] - region.lo[w]) / step[w]
        if abs(cells - round(cells)) > 1e-6:
            raise InvalidRegion(f"region {region.index} spans the period of coordinate {w} "
                                f"({region.hi[w] - region.lo[w]:.6g}), which its cells "
                                f"(Lambda·μ = {step[w]:.6g}) do not tile: choose Lambda and μ so "
                                "that a whole number of cells makes the period")
        count[w] = round(cells)
        npts = count.astype(np.int64)
        first = kmin * step
        first[w] = region.lo[w] + step[w] / 2.0
        return UniformGrid(first, step, npts, tuple(k == w for k in range(len(step))))
    if not np.all(count < 2.0 ** 40):
        raise InvalidRegion(f"region {region.index} would have about {float(np.prod(count)):.3g} "
                            f"lattice points (step Lambda·μ = {step.tolist()}): too fine")
    npts = count.astype(np.int64)
    if np.any(npts < 1):
        raise ValueError(f"region {region.index} contains no lattice point")
    return UniformGrid(kmin * step, step, npts)


def _rectilinear_lattice(region, q) -> RectilinearGrid:
    if region.wrap >= 0:
        raise InvalidRegion(f"region {region.index} spans the whole period of coordinate "
                            f"{region.wrap}, which needs the uniform quantizer (its cells must "
                            "tile the period)")
    pts, edges = [], []
    for k in range(len(region.lo)):
        v = region.mu * np.asarray(q.levels(k), float)
        e = region.mu * np.asarray(q.edges(k), float)
        if region.lo[k] < e[0] or region.hi[k] > e[-1]:
            raise InvalidRegion(f"region {region.index} leaves the range of the zoomed quantizer "
                                f"in coordinate {k} ([{e[0]:.6g}, {e[-1]:.6g}] at μ = "
                                f"{region.mu:.6g}): q would saturate there; give the quantizer "
                                "a larger range (M or Lambda)")
        j = np.nonzero((e[:-1] <= region.hi[k]) & (e[1:] >= region.lo[k]))[0]
        pts.append(v[j])
        edges.append(e[j[0]:j[-1] + 2])
    return RectilinearGrid(tuple(pts), tuple(edges))


def finest_spacing(regions, lattices, Lambda) -> np.ndarray:
    """Per coordinate, the spacing of the uniform grid as fine as the finest cell of the
    lattices (Λ μ_min for uniform lattices): the baseline a dynamic model is compared with."""
    if all(isinstance(g, UniformGrid) for g in lattices):
        return np.asarray(Lambda, float) * min(r.mu for r in regions)
    return np.min([[np.diff(g.edges(k)).min() for k in range(g.n)] for g in lattices], axis=0)


def _cell_bounds(lattices) -> tuple:
    """(lo, hi), each (S, n): the cells of the lattices, in state order."""
    lo, hi = [], []
    for g in lattices:
        c = g.coords(np.arange(g.size))
        lo.append(np.stack([g.cell_bounds(k)[0][c[:, k]] for k in range(g.n)], 1))
        hi.append(np.stack([g.cell_bounds(k)[1][c[:, k]] for k in range(g.n)], 1))
    return np.concatenate(lo), np.concatenate(hi)


@dataclass
class DynamicModel:
    """The union of the regions' lattices and its transitions (an :class:`ExplicitModel`)."""

    regions: list
    lattices: list  # UniformGrid per region
    offsets: np.ndarray  # (L+1,) first global state id of each region
    next_region: np.ndarray  # (L,)
    omega: np.ndarray
    heading_dim: int | None
    period: float
    model: ExplicitModel
    centres: np.ndarray  # (S, n)
    state_region: np.ndarray  # (S,)
    prev_region: np.ndarray | None = None  # (L,), -1 for S_0
    timings: dict = field(default_factory=dict)
    _bounds: tuple | None = field(default=None, repr=False)
    #: enabled pairs before the input reduction U₂, pairs disabled for a non-finite post, and
    #: the pairs of the cells not excluded (what the input reduction starts from)
    pairs_before_u2: int | None = None
    nonfinite_pairs: int = 0
    candidate_pairs: int | None = None
    #: per region, its enabled pairs before U₂ (what a rebuild that reuses the region's rows
    #: adds to ``pairs_before_u2``)
    region_pairs: np.ndarray | None = None
    #: the flow pipes' record (``between_samples = "proven"``), or None
    pipes: object = None
    #: the letters the pipes show between samples, per pair (a PipeLetters), or None
    pipe_letters: object = None
    #: the proven post error bound the radii were widened by (``post_error`` of
    #: build_dynamic, a PostError), or None
    post: object = None

    @classmethod
    def whole_space(cls, region, grid, boxes, omega, heading_dim, period) -> "DynamicModel":
        """The model of one region covering the state box on ``grid``: the uniform abstraction
        ``boxes`` (a TransitionBoxes, periodic coordinates wrapped) as it is."""
        n = grid.n
        omega = np.broadcast_to(np.asarray(omega, float), (n,)).copy()
        # the region is the union of the grid's cells (SCOTS's cells reach η/2 beyond the box)
        region = Region(grid.first - grid.eta / 2, grid.last + grid.eta / 2, region.mu,
                        region.eta, region.index, region.events)
        dm = cls([region], [grid], np.array([0, grid.size], np.int64), np.zeros(1, np.int64),
                 omega, heading_dim, float(period), boxes, grid.centres(),
                 np.zeros(grid.size, np.int64), prev_region=np.array([-1], np.int64))
        dm.pairs_before_u2 = int((boxes.lo[:, 0] >= 0).sum())
        dm.nonfinite_pairs = boxes.nonfinite_pairs
        dm.candidate_pairs = int((~boxes.excluded).sum()) * boxes.n_inputs
        return dm

    @property
    def n_states(self) -> int:
        return int(self.offsets[-1])

    def chain_dict(self) -> dict:
        """What locating and tracking a state needs (regions.json): regions, lattices,
        offsets, next/previous regions, ω, the heading and its period."""
        return {"regions": [r.to_dict() for r in self.regions],
                "lattices": [g.to_dict() for g in self.lattices],
                "offsets": self.offsets.tolist(), "next_region": self.next_region.tolist(),
                "prev_region": None if self.prev_region is None else self.prev_region.tolist(),
                "omega": self.omega.tolist(), "heading_dim": self.heading_dim,
                "period": self.period}

    @classmethod
    def from_chain_dict(cls, d: dict) -> "DynamicModel":
        """A model that locates and tracks states (:meth:`locate`, :meth:`track`) from
        :meth:`chain_dict`'s output; it has no transitions (``model`` is None)."""
        regions = [Region(np.array(r["lo"], float), np.array(r["hi"], float), float(r["mu"]),
                          float(r["eta"]), int(r["index"]), tuple(r.get("events", ())),
                          int(r.get("wrap", -1)))
                   for r in d["regions"]]
        lat = []
        for g in d["lattices"]:
            if "edges" in g:
                lat.append(RectilinearGrid(tuple(np.array(p, float) for p in g["points"]),
                                           tuple(np.array(e, float) for e in g["edges"])))
            else:
                lat.append(UniformGrid(np.array(g["first"], float), np.array(g["eta"], float),
                                       np.array(g["npts"], np.int64),
                                       tuple(g.get("periodic", ()))))
        prv = d.get("prev_region")
        return cls(regions, lat, np.array(d["offsets"], np.int64),
                   np.array(d["next_region"], np.int64), np.array(d["omega"], float),
                   d["heading_dim"], float(d.get("period", 2 * np.pi)), None,
                   np.empty((0, len(regions[0].lo))), np.empty(0, np.int64),
                   prev_region=None if prv is None else np.array(prv, np.int64))

    def finest_spacing(self, Lambda) -> np.ndarray:
        """See :func:`finest_spacing`."""
        return finest_spacing(self.regions, self.lattices, Lambda)

    def states_per_region(self) -> list:
        return np.diff(self.offsets).tolist()

    def align(self, x, i):
        """x with its heading shifted by a multiple of the period towards region i."""
        x = np.array(x, dtype=float, copy=True)
        if self.heading_dim is not None:
            h = self.heading_dim
            c = self.regions[i].centre[h]
            x[h] += self.period * np.round((c - x[h]) / self.period)
        return x

    def in_contraction(self, x, i) -> bool:
        return bool(self.regions[i].in_contraction(self.align(x, i), self.omega)[0])

    def in_region(self, x, i) -> bool:
        return bool(self.regions[i].contains(self.align(x, i))[0])

    def locate(self, x, i) -> int:
        """Global state id of x in region i (-1 when x is outside S_i)."""
        xa = self.align(x, i)
        if not self.regions[i].contains(xa)[0]:
            return -1
        c = self.lattices[i].locate(xa[None])[0]
        return -1 if c < 0 else int(self.offsets[i] + c)

    def track(self, x, i) -> int:
        """The choosing rule: stay in region i while x ∈ S_i^ω, else move to the next region
        if x lies in it, else back to the previous one."""
        if self.in_contraction(x, i):
            return i
        nx = int(self.next_region[i])
        if self.in_region(x, nx) or self.prev_region is None or self.prev_region[i] < 0:
            return nx
        pv = int(self.prev_region[i])
        return pv if self.in_region(x, pv) else nx

    def cell_bounds(self) -> tuple:
        """(lo, hi), each (S, n): the box of every state's cell (computed once)."""
        if self._bounds is None:
            self._bounds = _cell_bounds(self.lattices)
        return self._bounds

    def label_within(self, named_set, margin) -> np.ndarray:
        """States whose point lies in the set shrunk by ``margin`` (grown if negative)."""
        return named_set.within_points(self.centres, margin)

    def label(self, named_set, which) -> np.ndarray:
        """``inner``/``outer`` masks of a named set over all states (one vectorised test per
        box of the set, on the cells' bounds)."""
        if len(self.lattices) == 1:
            return getattr(named_set, which)(self.lattices[0])
        lo, hi = self.cell_bounds()
        return (named_set.inner_cells if which == "inner" else named_set.outer_cells)(lo, hi)


def _posts(system, kernels, centres, inputs, tau, substeps, growth_state=None) -> np.ndarray:
    """x(τ, q, u) for every state centre q and input u, (S, M, n).

    f does not read the translation-invariant coordinates (the vehicle's position), so the flow
    and every Runge–Kutta scheme commute with translations along them: one post per distinct
    value of the other coordinates, shifted by the centre (as the uniform builder does)."""
    S, n, M = len(centres), centres.shape[1], len(inputs)
    inv = np.zeros(n, bool)
    inv[list(system.translation_invariant_dims())] = True
    if growth_state is not None:
        inv &= ~np.asarray(growth_state, bool)
    if not inv.any():
        return kernels.post(np.repeat(centres, M, axis=0), np.tile(inputs, (S, 1)), tau,
                            substeps).reshape(S, M, n)
    keys, cls = np.unique(centres[:, ~inv], axis=0, return_inverse=True)
    X = np.zeros((len(keys), n))
    X[:, ~inv] = keys
    tab = kernels.post(np.repeat(X, M, axis=0), np.tile(inputs, (len(keys), 1)), tau,
                       substeps).reshape(len(keys), M, n)
    post = tab[cls.ravel()]
    post[:, :, inv] += centres[:, None, inv]
    return post


def eta_inputs(post, state_region, region_eta, Lambda) -> np.ndarray:
    """The paper's U₂(q) (Section IV-C): per state q, one input for each point y of the
    lattice [S_i]_{η_i} (spacing Λ_l η_i) that some post x(τ, q, u) rounds to, namely the
    first such input. Any u₁ then has a kept u₂ with ‖x(τ, q, u₁) − x(τ, q, u₂)‖ ≤ Λη_i (per
    coordinate). ``post`` (S, M, n); returns the kept pairs (S, M). Vectorised: one lexsort
    of (state, lattice point, input) and the first of each (state, point) group."""
    S, M, n = post.shape
    step = np.asarray(Lambda, float)[None, :] * np.asarray(region_eta, float)[state_region, None]
    key = np.floor(post / step[:, None, :] + 0.5)
    key = np.where(np.isfinite(key), key, np.iinfo(np.int64).max).astype(np.int64)
    key = key.reshape(S * M, n)
    st = np.repeat(np.arange(S), M)
    # primary key: the state, then the lattice point, then the input (the first one is kept)
    order = np.lexsort((np.tile(np.arange(M), S),) + tuple(key[:, k] for k in range(n - 1, -1, -1))
                       + (st,))
    ks, ss = key[order], st[order]
    first = np.ones(S * M, bool)
    first[1:] = (ss[1:] != ss[:-1]) | np.any(ks[1:] != ks[:-1], axis=1)
    keep = np.zeros(S * M, bool)
    keep[order[first]] = True
    return keep.reshape(S, M)


@njit(cache=True)
def _frame(Slo, Shi, r, hdim, period, cb, lo, hi):
    """Region r's box moved into the frame of a box whose heading centre is ``cb`` (shifted by
    a multiple of the period); returns the shift to add to go back to region r's frame."""
    lo[:] = Slo[r]
    hi[:] = Shi[r]
    shift = 0.0
    if hdim >= 0:
        shift = period * np.round(((Slo[r, hdim] + Shi[r, hdim]) / 2.0 - cb) / period)
        lo[hdim] -= shift
        hi[hdim] -= shift
    return shift


@njit(cache=True)
def _inside(Pl, Ph, Al, Ah):
    for k in range(len(Pl)):
        if Pl[k] < Al[k] or Ph[k] > Ah[k]:
            return False
    return True


@njit(cache=True)
def _minus(Pl, Ph, Al, Ah, outl, outh, Rl, Rh):
    """Closed boxes covering P \\ A (at most 2n, written to outl/outh); returns their number.
    ``Rl``/``Rh`` are scratch (no allocation in the pair loop)."""
    n = len(Pl)
    Rl[:] = Pl
    Rh[:] = Ph
    for k in range(n):
        if Rl[k] > Ah[k] or Rh[k] < Al[k]:  # disjoint: P minus A = P
            outl[0] = Pl
            outh[0] = Ph
            return 1
    cnt = 0
    for k in range(n):
        if Rl[k] < Al[k]:
            outl[cnt] = Rl
            outh[cnt] = Rh
            outh[cnt, k] = Al[k]
            cnt += 1
            Rl[k] = Al[k]
        if Rh[k] > Ah[k]:
            outl[cnt] = Rl
            outh[cnt] = Rh
            outl[cnt, k] = Ah[k]
            cnt += 1
            Rh[k] = Ah[k]
    return cnt


@njit(cache=True)
def _grow_hull(Hl, Hh, have, Pl, Ph, Al, Ah):
    """Hull ∪= P ∩ A; returns whether the hull is non-empty."""
    n = len(Pl)
    for k in range(n):
        if max(Pl[k], Al[k]) > min(Ph[k], Ah[k]):
            return have
    for k in range(n):
        a = max(Pl[k], Al[k])
        b = min(Ph[k], Ah[k])
        if not have:
            Hl[k] = a
            Hh[k] = b
        else:
            Hl[k] = min(Hl[k], a)
            Hh[k] = max(Hh[k], b)
    return True


@njit(cache=True)
def _cells(Hl, Hh, shift, r, hdim, Slo, Shi, E, eoff, npts, wrap, lo_, hi_):
    """Index box of region r's lattice cells meeting the hull (given in the frame of B).

    Cell j of axis k is the closed interval [e_j, e_{j+1}] of the edges E[eoff[r, k]:]: the
    cells meeting [a, b] are those with e_{j+1} >= a and e_j <= b (touching included), with
    [a, b] widened by a billionth of a cell: an edge and a bound that are the same number
    computed two ways (k·Λμ against a region's bound minus ω) can differ in the last bit, and
    a point on the bound is located in the cell beyond it (found by the sampling of dynamic
    models: integrator_patrol_zoom, x = 0.85 on the ω-contraction's edge).

    In the heading of a region that spans its period (``wrap[r]``) the cells repeat with the
    period: the index range may reach below 0 or beyond the last cell, and the caller takes
    it modulo the number of cells (all of them when the range is a period or more)."""
    for k in range(len(Hl)):
        m = npts[r, k]
        e = E[eoff[r, k]:eoff[r, k] + m + 1]
        tol = 1e-9 * (e[m] - e[0]) / m
        a = Hl[k] + (shift if k == hdim else 0.0) - tol
        b = Hh[k] + (shift if k == hdim else 0.0) + tol
        if k == hdim and wrap[r]:
            w = (e[m] - e[0]) / m  # cell j = [e_0 + j w, e_0 + (j+1) w], j modulo m
            lo_[k] = np.int64(np.floor((a - e[0]) / w))
            hi_[k] = np.int64(np.floor((b - e[0]) / w))
            if hi_[k] - lo_[k] + 1 >= m:
                lo_[k] = 0
                hi_[k] = m - 1
            continue
        a = max(a, Slo[r, k])
        b = min(b, Shi[r, k])
        lo_[k] = np.searchsorted(e[1:], a, side="left")
        hi_[k] = min(np.searchsorted(e[:-1], b, side="right") - 1, m - 1)


@njit(cache=True, parallel=True)
def _dyn_pairs(geo, states, count_only, counts, succ_off, succ):
    """Successor ids of every (state, input) pair by the rule of the module docstring.

    B is split into B ∩ S_i^ω (stays in region i), the part of B \\ S_i^ω inside S_{i+1}
    (moves on) and the rest, which must lie in S_{i−1} (moves back); each part is replaced by
    its box hull, clipped to its region, and the lattice cells meeting it are the successors.
    A part of B outside S_i^ω ∪ S_{i+1} ∪ S_{i−1}, or outside the state space [Xlo, Xhi],
    disables the input. ``geo`` = (post, rad, z, state_region, M, Slo, Shi, Clo, Chi, E, eoff,
    npts, offsets, nxt, prv, hdim, period, excluded, Xlo, Xhi, wrap): the posts and radii, the
    regions, their ω-contractions and lattices, the chain, the state space, and which regions
    span the heading's period (their bounds there are given ±4 periods wide, so that every
    box lies inside them in the heading, and their cells wrap).

    Two passes, parallel over the ``states`` to compute: ``count_only`` writes each pair's
    number of successors to ``counts``; the second pass writes them to ``succ`` from the
    offsets ``succ_off``."""
    for t in prange(len(states)):
        _state_pairs(states[t], geo, count_only, counts, succ_off, succ)


@njit(cache=True)
def _state_pairs(s, geo, count_only, counts, succ_off, succ):
    """The pairs of state s (see :func:`_dyn_pairs`); scratch arrays are its own."""
    (post, rad, z, state_region, M, Slo, Shi, Clo, Chi, E, eoff, npts, offsets, nxt, prv, hdim,
     period, excluded, Xlo, Xhi, wrap) = geo
    n = post.shape[2]
    lo_ = np.empty((3, n), np.int64)
    hi_ = np.empty((3, n), np.int64)
    Bl = np.empty(n)
    Bh = np.empty(n)
    Cl = np.empty(n)
    Ch = np.empty(n)
    Nl = np.empty(n)
    Nh = np.empty(n)
    Pvl = np.empty(n)
    Pvh = np.empty(n)
    Hl = np.empty((3, n))
    Hh = np.empty((3, n))
    pl = np.empty((2 * n, n))
    ph = np.empty((2 * n, n))
    ql = np.empty((2 * n, n))
    qh = np.empty((2 * n, n))
    Rl = np.empty(n)
    Rh = np.empty(n)
    have = np.zeros(3, np.bool_)
    reg = np.empty(3, np.int64)
    sh = np.zeros(3)
    i = state_region[s]
    for j in range(M):
        p = s * M + j
        total = 0 if count_only else succ_off[p]
        if count_only:
            counts[p] = 0
        if excluded[s]:
            continue
        ok = True
        for k in range(n):
            Bl[k] = post[s, j, k] - rad[s, j, k] - z[s, k]
            Bh[k] = post[s, j, k] + rad[s, j, k] + z[s, k]
            if not (np.isfinite(Bl[k]) and np.isfinite(Bh[k]) and rad[s, j, k] >= 0.0):
                ok = False  # non-finite, or a negative radius (no growth bound)
            if Bl[k] < Xlo[k] or Bh[k] > Xhi[k]:
                ok = False  # leaves the state space (as on uniform grids)
        if not ok:
            continue
        cb = (Bl[hdim] + Bh[hdim]) / 2.0 if hdim >= 0 else 0.0
        reg[0], reg[1], reg[2] = i, nxt[i], prv[i]
        sh[0] = _frame(Clo, Chi, i, hdim, period, cb, Cl, Ch)
        have[:] = False
        have[0] = _grow_hull(Hl[0], Hh[0], False, Bl, Bh, Cl, Ch)  # stays in region i
        if not _inside(Bl, Bh, Cl, Ch):
            sh[1] = _frame(Slo, Shi, reg[1], hdim, period, cb, Nl, Nh)
            if reg[2] >= 0:
                sh[2] = _frame(Slo, Shi, reg[2], hdim, period, cb, Pvl, Pvh)
            npc = _minus(Bl, Bh, Cl, Ch, pl, ph, Rl, Rh)
            for a in range(npc):  # the part of B that leaves S_i^ω
                have[1] = _grow_hull(Hl[1], Hh[1], have[1], pl[a], ph[a], Nl, Nh)
                if _inside(pl[a], ph[a], Nl, Nh):
                    continue
                if reg[2] < 0:
                    ok = False
                    break
                nq = _minus(pl[a], ph[a], Nl, Nh, ql, qh, Rl, Rh)
                for b in range(nq):  # ... and is not in S_{i+1}: back to S_{i-1}
                    if not _inside(ql[b], qh[b], Pvl, Pvh):
                        ok = False
                        break
                    have[2] = _grow_hull(Hl[2], Hh[2], have[2], ql[b], qh[b], Pvl, Pvh)
                if not ok:
                    break
            if not ok:
                continue  # a successor lies outside every region it could move to
        for part in range(1, 3):  # a neighbour that is region i itself (ends of the
            if have[part] and reg[part] == i:  # chain): merge into part 0
                have[0] = _grow_hull(Hl[0], Hh[0], have[0], Hl[part], Hh[part],
                                     Hl[part], Hh[part])
                have[part] = False
        if have[1] and have[2] and reg[1] == reg[2]:
            have[1] = _grow_hull(Hl[1], Hh[1], True, Hl[2], Hh[2], Hl[2], Hh[2])
            have[2] = False
        for part in range(3):
            if not have[part]:
                continue
            r = reg[part]
            _cells(Hl[part], Hh[part], sh[part], r, hdim, Slo, Shi, E, eoff, npts, wrap,
                   lo_[part], hi_[part])
            tot = 1
            for k in range(n):
                tot *= max(hi_[part, k] - lo_[part, k] + 1, 0)
            if not count_only:
                for t in range(tot):
                    rem = t
                    c = 0
                    stride = 1
                    for k in range(n):
                        w = hi_[part, k] - lo_[part, k] + 1
                        idx = lo_[part, k] + rem % w
                        if k == hdim and wrap[r]:
                            idx = ((idx % npts[r, k]) + npts[r, k]) % npts[r, k]
                        c += idx * stride
                        rem //= w
                        stride *= npts[r, k]
                    succ[total + t] = offsets[r] + c
            total += tot
        if count_only:
            counts[p] = total


def _radii(kernels, growth_kind, auto_tables, growth_state, centres, offsets, r0, inputs, tau,
           substeps) -> np.ndarray:
    """r(τ) of every (state, input) pair (S, M, n): the automatic bound per region on the hull
    of its cells' centres (each cell its own r0), or the user's map/ODE at the region's widest
    r0 (growth bounds are monotone in r0)."""
    S, n = centres.shape
    M, L = len(inputs), len(offsets) - 1
    rad = np.empty((S, M, n))
    if growth_kind == "auto":
        for i in range(L):  # local growth bounds: one per region, on the hull of its cells'
            a, b = offsets[i], offsets[i + 1]  # centres (covering cells reach beyond S_i)
            Phi, g = auto_tables(centres[a:b].min(axis=0), centres[a:b].max(axis=0),
                                 r0[a:b].max(axis=0))
            rad[a:b] = np.einsum("jkl,sl->sjk", Phi, r0[a:b]) + g[None]  # each cell its r0
        return rad
    for i in range(L):  # r0 differs per region (its lattice spacing); growth bounds are
        a, b = offsets[i], offsets[i + 1]  # monotone in r0: take the region's widest
        r0i = r0[a:b].max(axis=0)
        if growth_state is not None and not np.any(growth_state):  # r(τ) reads no state:
            rad[a:b] = kernels.radius(r0i, np.zeros((M, n)), inputs, tau, substeps)[None]
        else:
            rad[a:b] = kernels.radius(r0i, np.repeat(centres[a:b], M, axis=0),
                                      np.tile(inputs, (b - a, 1)), tau,
                                      substeps).reshape(b - a, M, n)
    return rad


def _check_heading(Slo, Shi, rad, z, hdim, period) -> None:
    """A successor box B is compared with each region in one shift of the heading (the one
    nearest B's centre), while the tracker shifts each point on its own; the two agree when a
    window's half-width plus half of B's heading width stays below half a period."""
    width = Shi[:, hdim] - Slo[:, hdim]
    width = width[width < period * (1 - 1e-9)]  # a region spanning the period wraps
    if not len(width):
        return
    hw = float(np.max(width)) / 2
    wb = float(np.nanmax(rad[:, :, hdim] + z[:, None, hdim], initial=0.0))
    if hw + wb >= period / 2:
        raise InvalidRegion(f"heading windows of half-width {hw:.4g} with successor boxes "
                            f"{2 * wb:.4g} wide in the heading reach half a period "
                            f"({period / 2:.4g}): the regions' headings are ambiguous")


def build_dynamic(system, kernels, regions, Lambda, omega, inputs, tau, substeps, *,
                  growth_kind, sets, exclude=(), heading_dim=None, period=2 * np.pi,
                  auto_tables=None, cyclic=True, close_to=None,
                  deterministic=False, bounds=None, quantizer=None,
                  input_reduction="successors", growth_state=None,
                  reuse=None, pair_filter=None, post_error=None) -> DynamicModel:
    """Build the dynamic symbolic model over ``regions`` (see the module docstring).

    ``bounds``: the state space (lo, hi); successors leaving it disable the input, as on
    uniform grids (the heading coordinate is periodic and never leaves it).
    ``quantizer``: the static quantizer q whose zoomed cells make the region lattices (None:
    the uniform one of step ``Lambda``); see :func:`region_lattice`.
    ``growth_state``: per coordinate, whether the ``map``/``ode`` growth bound reads that state
    coordinate (None: all); the posts are computed once per class of cells that differ only in
    coordinates neither f nor the bound reads (translation invariance), and a bound that reads
    no state once per region and input.
    ``input_reduction``: U₂ of Section IV-C — ``"successors"`` keeps one input per distinct
    successor set (winning sets unchanged), ``"eta"`` the paper's one input per point of the
    [S_i]_{η_i} lattice that the posts round to (:func:`eta_inputs`; fewer choices, so still
    sound in the refinement semantics), ``"none"`` keeps the spec's input lattice.

    ``post_error``: a proven bound on the nominal posts' integration error
    (a :class:`dqverify.systems.validated.PostError` for every centre of the regions, or None),
    its ``bound`` added to every radius (not to r₀); kept as ``DynamicModel.post``.

    ``auto_tables``: for ``growth_kind == "auto"`` a function (lo, hi, r0) -> (Φ, g), (M, n, n)
    and (M, n), with r(τ) = Φ_u r + g_u for cells of half-width r ≤ r0 inside [lo, hi] (g is
    the disturbance's share, 0 without one).

    ``reuse``: a model this function built before over a chain of as many regions, with the
    same arguments but ``regions`` (a round of the refinement loop). A state's successor row
    depends only on its own region, the two it may hand over to (S_{i+1}, S_{i−1}) and the
    arguments, so the rows of every region whose three regions are unchanged are taken from
    ``reuse`` as they are, their ids moved to the new offsets, and only the other regions'
    states go through the pair kernel (``tests/test_refinement.py`` checks the result
    against a model built from scratch, array for array).

    ``pair_filter(model, centres, half)`` -> (model, record, letters): disables pairs before U₂
    (``between_samples = "proven"``: :func:`dqverify.abstractions.pipes.keep_safe_pairs`);
    the record goes to ``DynamicModel.pipes``, the letters between samples (or None) to
    ``DynamicModel.pipe_letters``, and U₂ keeps inputs of different letter classes apart.
    """
    t0 = time.perf_counter()
    L = len(regions)
    n = system.n
    M = len(inputs)
    lat = [region_lattice(r, Lambda, quantizer) for r in regions]
    sizes = np.array([g.size for g in lat])
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    S = int(offsets[-1])
    centres = np.concatenate([g.centres() for g in lat])
    state_region = np.repeat(np.arange(L), sizes)
    omega = np.broadcast_to(np.asarray(omega, float), (n,)).copy()
    Slo = np.array([r.lo for r in regions])
    Shi = np.array([r.hi for r in regions])
    Clo, Chi = Slo + omega, Shi - omega
    npts = np.array([g.npts for g in lat], dtype=np.int64)
    axes = [g.edges(k) for g in lat for k in range(n)]  # cell edges, region-major
    eoff = np.concatenate([[0], np.cumsum([len(e) for e in axes])[:-1]]).reshape(L, n)
    E = np.concatenate(axes)
    half = np.concatenate([g.half_widths() for g in lat])  # (S, n): reach of each cell
    z = half * 2e-10
    # a closed guide path ends where it started: the last region (≈ S_0) hands over to S_1,
    # which lies ahead of S_0 along the path (a handover needs room beyond S_i^ω)
    last = (min(1, L - 1) if close_to is None else int(close_to)) if cyclic else L - 1
    nxt = np.array([i + 1 for i in range(L - 1)] + [last], np.int64)  # an open chain's last
    # region is its own next: the way back is the back handovers (S_{i-1})
    bounds_lo, bounds_hi = _cell_bounds(lat)
    excluded = np.zeros(S, bool)
    for name in exclude:
        excluded |= sets[name].outer_cells(bounds_lo, bounds_hi)
    post = _posts(system, kernels, centres, inputs, tau, substeps, growth_state)
    finite_post = np.isfinite(post).all(axis=2)  # pairs with a non-finite post get no
    # successors (the pair kernel disables them); counted below for the report
    if input_reduction not in ("successors", "eta", "none"):
        raise ValueError(f"unknown input reduction {input_reduction!r}")
    if input_reduction == "eta":  # dropped inputs get no successors (not enabled)
        keep = eta_inputs(post, state_region, [r.eta for r in regions], Lambda)
        post = np.where(keep[:, :, None], post, np.nan)
    r0 = half + z
    if deterministic:  # bisimulation semantics: Δ₂(q, u) = Q_{μ}(x(τ, q, u)), one successor
        rad, z = np.zeros((S, M, n)), np.zeros_like(z)
    else:
        rad = _radii(kernels, growth_kind, auto_tables, growth_state, centres, offsets, r0,
                     inputs, tau, substeps)
        if post_error is not None:
            rad = rad + post_error.bound
    nonfinite = int(np.count_nonzero(~(finite_post & (np.isfinite(rad) & (rad >= 0)).all(axis=2))
                                     & ~excluded[:, None]))
    hdim = -1 if heading_dim is None else int(heading_dim)
    if hdim >= 0:
        _check_heading(Slo, Shi, rad, z, hdim, period)
    prv = np.array([-1] + list(range(L - 1)), np.int64)
    Xlo, Xhi = np.full(n, -np.inf), np.full(n, np.inf)
    if bounds is not None:
        Xlo[:], Xhi[:] = bounds
        if hdim >= 0:
            Xlo[hdim], Xhi[hdim] = -np.inf, np.inf
    wrap = np.array([r.wrap >= 0 for r in regions], np.bool_)
    if wrap.any():
        if hdim < 0 or any(r.wrap not in (-1, hdim) for r in regions):
            raise InvalidRegion("a region spans the period of a coordinate that is not the "
                                "heading")
        Slo, Shi, Clo, Chi = Slo.copy(), Shi.copy(), Clo.copy(), Chi.copy()
        c = (Slo[wrap, hdim] + Shi[wrap, hdim]) / 2.0  # every box lies inside in the heading
        for A, sign in ((Slo, -1.0), (Shi, 1.0), (Clo, -1.0), (Chi, 1.0)):
            A[wrap, hdim] = c + sign * 4.0 * period
    args = (post, rad, z, state_region, M, Slo, Shi, Clo, Chi, E, eoff, npts, offsets, nxt,
            prv, hdim, float(period), excluded, Xlo, Xhi, wrap)
    if reuse is not None and not np.array_equal(
            np.zeros(n) if reuse.post is None else reuse.post.bound,
            np.zeros(n) if post_error is None or deterministic else post_error.bound):
        reuse = None  # rows widened by another error bound are not these rows
    clean = _reusable(reuse, regions, nxt, prv)  # regions whose rows are taken from reuse
    todo = np.flatnonzero(~clean[state_region]).astype(np.int64)
    counts = np.zeros(S * M, np.int64)
    _dyn_pairs(args, todo, True, counts, np.zeros(1, np.int64), np.zeros(1, np.int32))
    old = None if reuse is None else reuse.model
    for i in np.flatnonzero(clean):  # the reused rows' lengths (after U₂, which is per state
        a, b = offsets[i] * M, offsets[i + 1] * M  # and leaves reduced rows as they are)
        oa, ob = reuse.offsets[i] * M, reuse.offsets[i + 1] * M
        counts[a:b] = np.diff(old.succ_off[oa:ob + 1])
    succ_off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    T = int(succ_off[-1])
    succ = np.empty(T, np.int32)
    _dyn_pairs(args, todo, False, counts, succ_off, succ)
    per_state = (np.diff(succ_off) > 0).reshape(S, M).sum(axis=1)
    region_pairs = np.bincount(state_region, weights=per_state, minlength=L).astype(np.int64)
    for i in np.flatnonzero(clean):
        a, b = offsets[i] * M, offsets[i + 1] * M
        oa, ob = reuse.offsets[i] * M, reuse.offsets[i + 1] * M
        ids = old.succ[old.succ_off[oa]:old.succ_off[ob]].astype(np.int64)
        r = np.searchsorted(reuse.offsets, ids, side="right") - 1  # their old regions
        succ[succ_off[a]:succ_off[b]] = ids - reuse.offsets[r] + offsets[r]
        region_pairs[i] = reuse.region_pairs[i]
    model = ExplicitModel(S, np.asarray(inputs, float), succ_off, succ, excluded)
    pairs_before = int(region_pairs.sum())
    pipes = letters = None
    if pair_filter is not None:  # before U₂: a kept input must be one whose pipe is safe
        model, pipes, letters = pair_filter(model, centres, half)
    if input_reduction == "successors":  # U₂: one input per distinct successor set (and
        model = reduce_inputs(model, None if letters is None else letters.combo)  # letters)
    dm = DynamicModel(regions, lat, offsets, nxt, omega, heading_dim, float(period), model,
                      centres, state_region, prev_region=prv, _bounds=(bounds_lo, bounds_hi))
    dm.timings["abstraction_s"] = time.perf_counter() - t0
    dm.pairs_before_u2 = pairs_before
    dm.region_pairs = region_pairs
    dm.pipes = pipes
    dm.pipe_letters = letters
    dm.post = None if deterministic else post_error
    dm.nonfinite_pairs = nonfinite
    dm.candidate_pairs = int((~excluded).sum()) * M
    log.info("dynamic abstraction: %d regions, %d states, %d transitions (%.3f s%s)", L, S, T,
             dm.timings["abstraction_s"], f"; the rows of {int(clean.sum())} unchanged regions "
             "reused" if clean.any() else "")
    return dm


def _reusable(reuse, regions, nxt, prv) -> np.ndarray:
    """Per region of the new chain: are its rows those of ``reuse`` (itself and the regions
    it may hand over to unchanged: the same box, μ, η and wrap)?"""
    L = len(regions)
    if reuse is None or len(reuse.regions) != L or reuse.region_pairs is None \
            or reuse.model is None:
        return np.zeros(L, bool)
    same = np.array([a.mu == b.mu and a.eta == b.eta and a.wrap == b.wrap
                     and np.array_equal(a.lo, b.lo) and np.array_equal(a.hi, b.hi)
                     for a, b in zip(reuse.regions, regions)], bool)
    if not (np.array_equal(reuse.next_region, nxt) and reuse.prev_region is not None
            and np.array_equal(reuse.prev_region, prv)):
        return np.zeros(L, bool)
    return same & same[nxt] & np.where(prv >= 0, same[np.maximum(prv, 0)], True)
