"""Uniform abstraction in the refinement semantics (SCOTS v0.2, exactly).

For every cell i that is not excluded and every input j, with
z = η/10¹⁰ and r = r(τ) the growth bound started from r₀ = η/2 + z,

    left  = x(τ, c_i, u_j) − r − z,   right = x(τ, c_i, u_j) + r + z;

if ``left ≤ first − η/2`` or ``right ≥ last + η/2`` in some dimension the
pair has no transitions (input j is not enabled at i); otherwise its
successors are the cells with integer coordinates in
``[trunc((left − first + η/2)/η), trunc((right − first + η/2)/η)]``.

A pair whose post or growth bound is not finite (f is inf/NaN somewhere on the way: a
division by zero, an overflow, a domain error — the kernels compute these as IEEE values)
is disabled too: no transition is claimed for it, which is sound (the controller never
uses it) and counted in ``TransitionBoxes.nonfinite_pairs`` (``lo[p, 0] = -2``).

Successor sets are stored as boxes of cell coordinates: ``lo`` and ``hi``,
arrays of shape (N·M, n) (int16 where the grid allows), row ``i*M + j``;
``lo[p, 0] = -1`` marks a disabled pair. In a periodic dimension the box
wraps: ``0 <= lo < npts``, ``hi = lo + width - 1`` may pass ``npts - 1``
and coordinates are taken modulo ``npts``; the width never exceeds
``npts`` (a box covering the circle is ``[0, npts - 1]``). The vehicle's 3.6·10⁷ transitions
take 53 MB this way instead of hundreds of MB as a list.

Soundness (feedback refinement): the successor box covers the growth-bound
over-approximation of the reachable set of the whole cell, so every
concrete transition from a point of cell i under u_j lands in a successor
cell (up to the integration error of the nominal post, see
:mod:`dqverify.systems.growth`).

Speed: posts are batch kernels (:mod:`dqverify.systems.kernels`); when f does not
depend on some state coordinates (the vehicle's position), one post per
class of cells is computed and translated (:meth:`ControlSystem.
translation_invariant_dims`), which is exact for the flow and for RK4.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from .backend import Backend, InMemory, Tiled
from .grid import UniformGrid
from .tiles import release

__all__ = ["TransitionBoxes", "GrowthSpec", "build_uniform", "chosen_boxes", "dim_box"]

log = logging.getLogger(__name__)


@dataclass
class GrowthSpec:
    """How r(τ) is obtained: ``kind`` in {"map", "ode", "auto"}.

    ``depends_on_state`` (n bools) says which state coordinates the bound
    reads (expression kinds); "auto" bounds are per input.
    """

    kind: str
    depends_on_state: tuple = ()


@dataclass
class TransitionBoxes:
    """The transition relation of a uniform abstraction as successor boxes."""

    grid: UniformGrid
    inputs: np.ndarray  # (M, m) input values
    lo: np.ndarray  # (N*M, n) int16/int32; lo[p,0] < 0: disabled (-2: post not finite)
    hi: np.ndarray
    excluded: np.ndarray  # (N,) bool: cells given no transitions
    n_transitions: int = 0
    timings: dict = field(default_factory=dict)
    #: pairs disabled because their post or growth bound is inf/NaN (no transition claimed)
    nonfinite_pairs: int = 0
    #: a :class:`~dqverify.abstractions.tiles.TilePlan` when lo/hi are memory-mapped tiles
    tiles: object = None
    #: where the boxes live and the fixed points run (:mod:`dqverify.abstractions.backend`):
    #: given by a remote builder, else :class:`Tiled` with ``tiles``, :class:`InMemory` without
    backend: Backend | None = None

    def __post_init__(self):
        if self.backend is None:
            self.backend = Tiled(self.tiles) if self.tiles is not None else InMemory()

    @property
    def n_cells(self) -> int:
        return self.grid.size

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    def enabled(self) -> np.ndarray:
        """(N, M) mask of enabled pairs."""
        return (self.lo[:, 0] >= 0).reshape(self.n_cells, self.n_inputs)

    def enabled_count(self) -> int:
        """The number of enabled pairs."""
        return int(np.count_nonzero(self.lo[:, 0] >= 0))

    def successors(self, i: int, j: int) -> np.ndarray:
        """Cell ids of the successors of (i, j) (empty when disabled)."""
        p = i * self.n_inputs + j
        if self.lo[p, 0] < 0:
            return np.empty(0, dtype=np.int64)
        ranges = [np.arange(self.lo[p, k], self.hi[p, k] + 1) % self.grid.npts[k]
                  for k in range(self.grid.n)]
        mesh = np.meshgrid(*ranges, indexing="ij")
        ids = sum(m.ravel().astype(np.int64) * s for m, s in zip(mesh, self.grid.strides))
        return np.sort(ids)

    def nbytes(self) -> int:
        return self.lo.nbytes + self.hi.nbytes + self.excluded.nbytes

    def box(self, i: int, j: int):
        """(lo, hi) coordinates (n,) of pair (i, j), or None where it is disabled."""
        p = i * self.n_inputs + j
        if self.lo[p, 0] < 0:
            return None
        return np.asarray(self.lo[p], np.int64), np.asarray(self.hi[p], np.int64)

    def rows_of(self, pairs) -> tuple:
        """(lo, hi) rows of the pairs ``pairs`` (ids i·M + j), as stored: the protocol the
        sampling checks read boxes through (:class:`~dqverify.abstractions.factored.
        FactoredBoxes` assembles them)."""
        pairs = np.asarray(pairs, np.int64)
        return np.asarray(self.lo[pairs]), np.asarray(self.hi[pairs])

    def restrict(self, allowed) -> int:
        """Disable the pairs where ``allowed`` (N×M bools) is False (the inputs an invariant
        over input atoms forbids at a cell): their rows become [-1, 0, ...] / 0 and the
        transition count is recounted. In-memory boxes only. Returns the pairs disabled."""
        off = np.flatnonzero(~np.asarray(allowed, bool).ravel() & (self.lo[:, 0] >= 0))
        disable_rows(self.lo, self.hi, off)
        self.n_transitions = int(_count_transitions(self.lo, self.hi))
        return int(len(off))


def disable_rows(lo, hi, rows) -> None:
    """Disable the pairs ``rows`` of the box arrays in place: [-1, 0, ...] / 0, as the kernels
    write a disabled pair (:func:`_disabled`)."""
    lo[rows] = 0
    hi[rows] = 0
    lo[rows, 0] = -1


@njit(cache=True, inline="always")
def _disabled(lo, hi, p, flag):
    """Row p of a disabled pair: ``flag`` (-1, or -2 where the post is not finite) in lo[p, 0]
    and zeros elsewhere — every entry written, so the arrays do not depend on what the memory
    held before (the rows of np.empty)."""
    lo[p, 0] = flag
    hi[p, 0] = 0
    for k in range(1, lo.shape[1]):
        lo[p, k] = 0
        hi[p, k] = 0


@njit(cache=True, inline="always")
def dim_box(y, rr, zk, perk, firstk, etak, upperk, nptsk):
    """The successor coordinates [a, b] of one dimension of one pair from its post ``y`` and
    radius ``rr``: (0, a, b), or (-1, 0, 0) where the box leaves the space, (-2, 0, 0) where
    the post or radius is not finite (or the radius negative). Shared by the stored boxes
    (:func:`_box_kernel`) and the block tables of a decoupled system
    (:mod:`dqverify.abstractions.factored`), so both write the same coordinates."""
    left = y - rr - zk
    right = y + rr + zk
    if not (np.isfinite(left) and np.isfinite(right) and rr >= 0.0):
        # a negative radius is no growth bound (a user's map can give one)
        return -2, 0, 0
    if perk:
        fa = np.floor((left - firstk + etak / 2.0) / etak)
        fb = np.floor((right - firstk + etak / 2.0) / etak)
        if fb - fa + 1.0 >= nptsk or abs(fa) > 4.0e15 or abs(fb) > 4.0e15:
            # the whole circle (also where the coordinate is too large for an exact
            # integer: covering every cell is the sound answer)
            return 0, 0, nptsk - 1
        a = int(fa)
        w = int(fb) - a + 1
        a = a % nptsk
        return 0, a, a + w - 1
    if not (left > firstk - etak / 2.0 and right < upperk + etak / 2.0):
        return -1, 0, 0
    return (0, int((left - firstk + etak / 2.0) / etak),
            int((right - firstk + etak / 2.0) / etak))


@njit(cache=True, parallel=True)
def _box_kernel(c0, c1, M, grid, posts, excluded, lo, hi):
    strides, npts, per, first, eta, z, upper, add_centre = grid
    red_strides, red_base, post_tab, rad_tab, rad_cellwise = posts
    n = len(npts)
    for i in prange(c0, c1):
        ridx = 0
        for k in range(n):
            ridx += ((i // strides[k]) % npts[k]) * red_strides[k]
        ridx -= red_base
        ri = ridx if rad_cellwise else 0
        for j in range(M):
            p = i * M + j
            if excluded[i]:
                _disabled(lo, hi, p, -1)
                continue
            status = 0
            for k in range(n):
                y = post_tab[ridx, j, k]
                if add_centre[k]:
                    y += first[k] + ((i // strides[k]) % npts[k]) * eta[k]
                status, a, b = dim_box(y, rad_tab[ri, j, k], z[k], per[k], first[k], eta[k],
                                       upper[k], npts[k])
                if status != 0:
                    break
                lo[p, k] = a
                hi[p, k] = b
            if status != 0:
                _disabled(lo, hi, p, status)


@njit(cache=True, parallel=True)
def _count_transitions(lo, hi):
    total = 0
    for p in prange(lo.shape[0]):
        if lo[p, 0] >= 0:
            v = 1
            for k in range(lo.shape[1]):
                v *= hi[p, k] - lo[p, k] + 1
            total += v
    return total


def _index_dtype(grid):
    return np.int16 if int(grid.npts.max()) < 32000 else np.int32


def build_uniform(system, kernels, grid: UniformGrid, inputs: np.ndarray, tau: float,
                  substeps: int, growth: GrowthSpec, *, excluded=None, auto_table=None,
                  margin=None, use_invariance=True, chunk_pairs=1 << 20, post_error=None,
                  tiles=None, pair_filter=None) -> TransitionBoxes:
    """Compute the successor boxes of every (cell, input) pair.

    Parameters
    ----------
    system : ControlSystem
    kernels : Kernels
        From :func:`dqverify.systems.kernels.compile_kernels` for ``system``.
    grid : UniformGrid
    inputs : ndarray (M, m)
    tau, substeps : sampling time and RK4 substeps of the post
    growth : GrowthSpec
    excluded : ndarray (N,) bool, optional
        Cells given no transitions (SCOTS's ``avoid``).
    auto_table : ndarray (M, n), optional
        r(τ) per input for ``growth.kind == "auto"``.
    margin : ndarray (n,), optional
        Measurement margin z (default η/10¹⁰ as SCOTS).
    use_invariance : bool
        Use translation invariance of f when present (exact; see module doc).
    post_error : ndarray (n,), optional
        A proven bound on the nominal post's integration error
        (:mod:`dqverify.systems.validated`), added to every successor box (not to r₀).
    tiles : TilePlan, optional
        Build into memory-mapped arrays of the plan's spill folder, one tile of cells at a
        time, handing each tile's pages back when it is written
        (:mod:`dqverify.abstractions.tiles`).
    pair_filter : callable, optional
        ``pair_filter(lo, hi, ranges)`` disables pairs in place once every post is written and
        before the transitions are counted: the flow pipes of ``between_samples = "proven"``
        (:class:`~dqverify.abstractions.pipes.PipeFilter`), on every back-end alike.
    """
    t0 = time.perf_counter()
    n, M, N = grid.n, len(inputs), grid.size
    inputs = np.ascontiguousarray(np.atleast_2d(inputs), dtype=np.float64)
    z = grid.eta / 1e10 if margin is None else np.asarray(margin, dtype=np.float64)
    r0 = grid.eta / 2.0 + z
    excluded = np.zeros(N, dtype=bool) if excluded is None else np.asarray(excluded, bool)
    lo, hi, ranges = _box_arrays(grid, M, tiles)
    gb_state = np.zeros(n, bool) if growth.kind in ("auto", "zero") else np.array(
        growth.depends_on_state or [True] * n, bool)
    inv = set(system.translation_invariant_dims()) if use_invariance else set()
    inv = {k for k in inv if not gb_state[k]}

    def radius_rows(X, U):
        if growth.kind == "auto":
            raise AssertionError
        return kernels.radius(r0, X, U, tau, substeps)

    rad_cellwise = growth.kind not in ("auto", "zero") and bool(gb_state.any())
    if growth.kind == "zero":  # deterministic: the cell of the post (bisimulation semantics)
        rad_const = np.zeros((1, M, n))
    elif growth.kind == "auto":
        rad_const = np.ascontiguousarray(np.asarray(auto_table, dtype=np.float64)[None])
    elif not rad_cellwise:
        X1 = np.repeat(grid.centres([0]), M, axis=0)
        rad_const = radius_rows(X1, inputs).reshape(1, M, n)
    else:
        rad_const = None
    zb = z if post_error is None else z + np.asarray(post_error, dtype=np.float64)
    job = _BoxJob(grid, inputs, tau, substeps, kernels, zb, excluded, lo, hi, ranges,
                  tiles is not None, rad_cellwise, rad_const, radius_rows)
    if inv:
        _boxes_by_class(job, inv)
    else:
        _boxes_by_chunk(job, chunk_pairs)
    if pair_filter is not None:
        pair_filter(lo, hi, ranges)
    T = nonfinite = 0
    for c0, c1 in ranges:  # one tile at a time (the whole grid in memory)
        a, b = lo[c0 * M:c1 * M], hi[c0 * M:c1 * M]
        T += int(_count_transitions(a, b))
        nonfinite += int(np.count_nonzero(a[:, 0] == -2))
        if tiles is not None:
            release(lo, hi)
    if tiles is not None and tiles.spill is not None:  # read-only from here on
        lo, hi = tiles.spill.reopen(lo), tiles.spill.reopen(hi)
    tb = TransitionBoxes(grid, inputs, lo, hi, excluded, T, nonfinite_pairs=nonfinite,
                         tiles=tiles)
    tb.timings["abstraction_s"] = time.perf_counter() - t0
    return tb


def _box_arrays(grid, M, tiles):
    """(lo, hi, cell ranges) to write the boxes into: in memory, or a plan's tiles."""
    n, N, dt = grid.n, grid.size, _index_dtype(grid)
    if tiles is None:
        return np.empty((N * M, n), dtype=dt), np.empty((N * M, n), dtype=dt), [(0, N)]
    if tiles.spill is None:  # some tiles, in memory (a dask worker's share): the rows of
        # other cells are never written, and their zero pages are never made resident
        return np.zeros((N * M, n), dtype=dt), np.zeros((N * M, n), dtype=dt), tiles.ranges
    return (tiles.spill.array("lo", (N * M, n), dt), tiles.spill.array("hi", (N * M, n), dt),
            tiles.ranges)


@dataclass
class _BoxJob:
    """What the two ways of filling the boxes share (:func:`build_uniform`)."""

    grid: UniformGrid
    inputs: np.ndarray
    tau: float
    substeps: int
    kernels: object
    z: np.ndarray
    excluded: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    ranges: list
    tiled: bool
    rad_cellwise: bool
    rad_const: np.ndarray | None
    radius_rows: object

    def kernel_grid(self, add_centre) -> tuple:
        g = self.grid
        return (g.strides, g.npts, g.periodic_mask, g.first, g.eta, self.z, g.last, add_centre)


def _boxes_by_class(job: _BoxJob, inv) -> None:
    """Translation invariance: one post per class of cells that differ only in invariant
    coordinates, the cell's centre added back in those."""
    grid, inputs, M, n = job.grid, job.inputs, len(job.inputs), job.grid.n
    keep = [k for k in range(n) if k not in inv]
    red_strides = np.zeros(n, dtype=np.int64)
    s = 1
    for k in keep:
        red_strides[k] = s
        s *= int(grid.npts[k])
    Nr = s
    rid = np.arange(Nr)
    Xr = np.zeros((Nr, n))
    rest = rid.copy()
    for k in reversed(keep):
        c = rest // red_strides[k]
        rest = rest - c * red_strides[k]
        Xr[:, k] = grid.first[k] + c * grid.eta[k]
    XX = np.repeat(Xr, M, axis=0)
    UU = np.tile(inputs, (Nr, 1))
    post_tab = job.kernels.post(XX, UU, job.tau, job.substeps).reshape(Nr, M, n)
    rad_tab = (job.rad_const if job.rad_const is not None
               else job.radius_rows(XX, UU).reshape(Nr, M, n))
    add_centre = np.array([k in inv for k in range(n)])
    post_tab, rad_tab = np.ascontiguousarray(post_tab), np.ascontiguousarray(rad_tab)
    for c0, c1 in job.ranges:
        _box_kernel(c0, c1, M, job.kernel_grid(add_centre),
                    (red_strides, 0, post_tab, rad_tab, job.rad_cellwise), job.excluded,
                    job.lo, job.hi)
        if job.tiled:
            release(job.lo, job.hi)
    log.info("posts: %d classes x %d inputs (invariant dims %s)", Nr, M, sorted(inv))


def _boxes_by_chunk(job: _BoxJob, chunk_pairs) -> None:
    """No invariance: the posts of every cell, a chunk of cells at a time."""
    grid, inputs, M, n = job.grid, job.inputs, len(job.inputs), job.grid.n
    cells_per_chunk = max(1, chunk_pairs // M)
    add_centre = np.zeros(n, dtype=bool)
    chunks = [(a, min(t1, a + cells_per_chunk)) for t0, t1 in job.ranges
              for a in range(t0, t1, cells_per_chunk)]
    for c0, c1 in chunks:
        post_tab = job.kernels.post_cells(grid, c0, c1, inputs, job.tau, job.substeps)
        if job.rad_const is not None:
            rad_tab = job.rad_const
        else:
            XX = np.repeat(grid.centres(np.arange(c0, c1)), M, axis=0)
            rad_tab = job.radius_rows(XX, np.tile(inputs, (c1 - c0, 1))).reshape(c1 - c0, M, n)
        _box_kernel(c0, c1, M, job.kernel_grid(add_centre),
                    (grid.strides, c0, post_tab, np.ascontiguousarray(rad_tab), job.rad_cellwise),
                    job.excluded, job.lo, job.hi)
        if job.tiled:
            release(job.lo, job.hi)
        log.debug("abstraction: cells %d..%d of %d", c0, c1, grid.size)


def chosen_boxes(kernels, grid: UniformGrid, inputs, choice, tau: float, substeps: int,
                 radius, *, excluded=None, margin=None, chunk_cells=1 << 16) -> TransitionBoxes:
    """The stored boxes of the pairs a controller uses, computed from the full system: slot q
    of cell c holds the pair (c, ``choice[q, c]``) (disabled where the choice is −1), so the
    result is a :class:`TransitionBoxes` with one "input" per row of ``choice`` (its
    ``inputs`` are NaN: a slot is no single input value). ``radius`` (M, n) is the growth
    bound per input (the automatic one, or zeros).

    This is the independent path of a factored abstraction's checks: the posts are those of
    the whole system at every cell centre (no block tables), the coordinates written by the
    same rule as :func:`build_uniform`."""
    choice = np.asarray(choice)
    K, N = choice.shape
    n = grid.n
    inputs = np.ascontiguousarray(np.atleast_2d(inputs), dtype=np.float64)
    z = grid.eta / 1e10 if margin is None else np.asarray(margin, dtype=np.float64)
    excluded = np.zeros(N, bool) if excluded is None else np.asarray(excluded, bool)
    dt = _index_dtype(grid)
    lo = np.zeros((N * K, n), dt)
    hi = np.zeros((N * K, n), dt)
    radius = np.asarray(radius, dtype=np.float64)
    gtuple = (grid.strides, grid.npts, grid.periodic_mask, grid.first, grid.eta, z, grid.last,
              np.zeros(n, bool))
    for c0 in range(0, N, chunk_cells):
        c1 = min(N, c0 + chunk_cells)
        ch = choice[:, c0:c1].T  # (cells, K)
        js = np.where(ch >= 0, ch, 0).ravel()
        X = np.repeat(grid.centres(np.arange(c0, c1)), K, axis=0)
        post = kernels.post(X, inputs[js], tau, substeps).reshape(c1 - c0, K, n)
        rad = radius[js].reshape(c1 - c0, K, n)
        _box_kernel(c0, c1, K, gtuple, (grid.strides, c0, np.ascontiguousarray(post),
                                        np.ascontiguousarray(rad), True), excluded, lo, hi)
    tb = TransitionBoxes(grid, np.full((K, inputs.shape[1]), np.nan), lo, hi, excluded)
    tb.restrict(choice.T >= 0)  # the slots without a choice: disabled, transitions counted
    return tb
