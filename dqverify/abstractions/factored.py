"""Factored abstractions: the successor boxes of a decoupled system as one small table per block.

When the state coordinates split into blocks D_1, …, D_B and the inputs into U_1, …, U_B such
that f_k (k ∈ D_b) reads only x_{D_b} and u_{U_b} — casadi's Jacobian sparsity says so — the
sampled post of a cell under an input is, coordinate by coordinate, the post of the block's own
cell under the block's own input: the Runge–Kutta stages of a coordinate of D_b read only D_b
(the same arithmetic, so the same floating-point numbers), and the automatic growth bound
e^{Lτ} r₀ (+ the disturbance's term) has a block-diagonal L, so its coordinates of D_b depend on
u_{U_b} only. The successor box of the pair (c, u) is therefore the product of the blocks'
boxes of (c_{D_b}, u_{U_b}):

    box(c, u) = box_1(c_{D_1}, u_{U_1}) × … × box_B(c_{D_B}, u_{U_B}),

and the pair is enabled iff every block's box lies inside the space. OmegaThreads' quadrotor
(two double integrators, 4,844,401 cells × 100 inputs: 7.7 GB of stored boxes) becomes two
tables of 2,201 cells × 10 inputs (90 kB).

Exactness and soundness. Each block's table is computed with the *full* system's compiled
post, at the block's cell centres and inputs with the other coordinates held at one value (the
first cell's centre, the first input): the coordinates of D_b of that post are those of every
post that shares c_{D_b} and u_{U_b}. The radius of a block's coordinate under u_{U_b} is the
largest radius the full bound gives that coordinate over all inputs with the same u_{U_b}
(equal in exact arithmetic; the largest where rounding differs), so every factored box contains
the stored box of the same pair — equal to it on the tested systems (``tests/test_factored.py``
compares them pair by pair). Only the automatic growth bound (``kind = "auto"``) and the zero
radius are factored: a user's growth expressions are not analysed for their couplings. The
pipeline builds block tables in the refinement semantics only.

The boxes are never stored per pair: the fixed points of :mod:`dqverify.games.onthefly` (safety
automata, reach and until) assemble them inside their loops from the block tables
(:func:`factored_box`), a few integer reads per pair.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from numba import njit, prange

from .grid import UniformGrid
from .uniform import _index_dtype, dim_box

__all__ = ["Block", "FactoredBoxes", "decoupled_blocks", "build_factored", "factored_box",
           "single_block"]


def decoupled_blocks(system) -> tuple:
    """(blocks, reason): the finest split of the state and input coordinates into blocks
    (D_b, U_b) such that f_{D_b} reads only x_{D_b} and u_{U_b}, or (None, why not) where the
    system is one block."""
    n, m = system.n, system.m
    Jx = ca.jacobian(system.f, system.x).sparsity()
    Ju = ca.jacobian(system.f, system.u).sparsity()
    parent = list(range(n + m))  # union-find over states 0..n-1 and inputs n..n+m-1

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def join(a, b):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    for r, c in zip(*Jx.get_triplet()):
        join(r, c)
    for r, c in zip(*Ju.get_triplet()):
        join(r, n + c)
    groups = {}
    for a in range(n + m):
        groups.setdefault(find(a), []).append(a)
    blocks = []
    for members in groups.values():
        dims = tuple(a for a in members if a < n)
        ins = tuple(a - n for a in members if a >= n)
        if not dims:  # an input no coordinate reads: it joins the first block
            continue
        blocks.append((dims, ins))
    used = {i for _, ins in blocks for i in ins}
    idle = tuple(i for i in range(m) if i not in used)
    if idle:
        blocks[0] = (blocks[0][0], tuple(sorted(blocks[0][1] + idle)))
    blocks.sort()
    if len(blocks) < 2:
        names = system.state_names
        return None, (f"f couples every state variable ({', '.join(names)}): the Jacobian "
                      "has no block structure")
    return tuple(blocks), ""


@dataclass(frozen=True)
class Block:
    """One block's table: its state coordinates ``dims`` and input coordinates ``input_dims``,
    its cells (``npts`` per coordinate, the first fastest) and input values (``ipts``), and the
    boxes ``lo``/``hi`` of its (cell, input) pairs, row ``cell·M_b + input``, in the columns of
    the full state (the other columns unused); ``lo[row, dims[0]] < 0`` marks a pair whose box
    leaves the space (-1) or is not finite (-2)."""

    dims: tuple
    input_dims: tuple
    npts: np.ndarray
    ipts: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.npts))

    @property
    def n_inputs(self) -> int:
        return int(np.prod(self.ipts)) if len(self.ipts) else 1


@dataclass
class FactoredBoxes:
    """The transition relation of a uniform abstraction of a decoupled system as block tables
    (the module docstring). The same cells, inputs and pairs as
    :class:`~dqverify.abstractions.uniform.TransitionBoxes`, with the boxes assembled on
    demand."""

    grid: UniformGrid
    inputs: np.ndarray  # (M, m) input values
    blocks: tuple  # of Block
    input_block_index: np.ndarray  # (B, M) int64: the block input index of each full input
    excluded: np.ndarray  # (N,) bool: cells given no transitions
    n_transitions: int = 0
    nonfinite_pairs: int = 0
    timings: dict = field(default_factory=dict)

    @property
    def n_cells(self) -> int:
        return self.grid.size

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    def tables(self) -> tuple:
        """The numba form read by :func:`factored_box`: (strides, npts, bstride (B, n),
        row0 (B,), Mb (B,), jb (B, M), block_of (n,), first_dim (B,), LO, HI)."""
        g = self.grid
        n, B = g.n, len(self.blocks)
        bstride = np.zeros((B, n), np.int64)
        row0 = np.zeros(B, np.int64)
        Mb = np.zeros(B, np.int64)
        block_of = np.zeros(n, np.int64)
        first = np.zeros(B, np.int64)
        r = 0
        for b, blk in enumerate(self.blocks):
            s = 1
            for k, cnt in zip(blk.dims, blk.npts):
                bstride[b, k] = s
                s *= int(cnt)
                block_of[k] = b
            row0[b] = r
            Mb[b] = blk.n_inputs
            first[b] = blk.dims[0]
            r += blk.n_cells * blk.n_inputs
        LO = np.concatenate([blk.lo for blk in self.blocks])
        HI = np.concatenate([blk.hi for blk in self.blocks])
        return (g.strides, g.npts, bstride, row0, Mb, self.input_block_index, block_of, first,
                LO, HI)

    def box(self, i: int, j: int):
        """(lo, hi) coordinates (n,) of pair (i, j), or None where it is disabled."""
        lo = np.empty(self.grid.n, np.int64)
        hi = np.empty(self.grid.n, np.int64)
        rb = np.empty(len(self.blocks), np.int64)
        tabs = self.tables()
        if self.excluded[i]:
            return None
        _row_bases(int(i), tabs, rb)
        return (lo, hi) if factored_box(int(j), tabs, rb, lo, hi) else None

    def successors(self, i: int, j: int) -> np.ndarray:
        """Cell ids of the successors of (i, j) (empty when disabled)."""
        b = self.box(i, j)
        if b is None:
            return np.empty(0, dtype=np.int64)
        lo, hi = b
        ranges = [np.arange(lo[k], hi[k] + 1) % self.grid.npts[k] for k in range(self.grid.n)]
        mesh = np.meshgrid(*ranges, indexing="ij")
        ids = sum(m.ravel().astype(np.int64) * s for m, s in zip(mesh, self.grid.strides))
        return np.sort(ids)

    def rows(self, c0: int, c1: int) -> tuple:
        """The stored form (lo, hi) of the pairs of cells c0..c1-1 (rows (c1-c0)·M × n,
        disabled rows [-1 or -2, 0, …]) — what :func:`~dqverify.abstractions.uniform.
        build_uniform` writes for them."""
        M = self.n_inputs
        return self.rows_of(np.arange(c0 * M, c1 * M, dtype=np.int64))

    def rows_of(self, pairs) -> tuple:
        """(lo, hi) rows of the pairs ``pairs`` (ids i·M + j), as the stored form writes them
        (:meth:`~dqverify.abstractions.uniform.TransitionBoxes.rows_of`)."""
        pairs = np.asarray(pairs, np.int64).ravel()
        dt = _index_dtype(self.grid)
        lo = np.zeros((len(pairs), self.grid.n), dt)
        hi = np.zeros((len(pairs), self.grid.n), dt)
        _pairs_kernel(pairs, self.n_inputs, self.tables(), self.excluded, lo, hi)
        return lo, hi

    def enabled(self) -> np.ndarray:
        """(N, M) mask of enabled pairs (assembled: N·M bytes, for exports of small models)."""
        lo, _ = self.rows_of(np.arange(self.n_cells * self.n_inputs, dtype=np.int64))
        return (lo[:, 0] >= 0).reshape(self.n_cells, self.n_inputs)

    def enabled_count(self) -> int:
        """The number of enabled pairs."""
        return int(_count_pairs(self.tables(), self.excluded, self.n_inputs)[0])

    def nbytes(self) -> int:
        return sum(b.lo.nbytes + b.hi.nbytes for b in self.blocks) + self.excluded.nbytes


def single_block(boxes) -> tuple:
    """The :func:`factored_box` tables of stored boxes: one block holding every coordinate
    and input (the fixed points of :mod:`dqverify.games.onthefly` then read the stored rows;
    the tests compare both forms)."""
    g, M = boxes.grid, boxes.n_inputs
    n = g.n
    return (g.strides, g.npts, g.strides.astype(np.int64)[None, :].copy(),
            np.zeros(1, np.int64), np.array([M], np.int64),
            np.arange(M, dtype=np.int64)[None, :].copy(), np.zeros(n, np.int64),
            np.zeros(1, np.int64), boxes.lo, boxes.hi)


@njit(cache=True, inline="always")
def _row_bases(c, tabs, rb):
    """rb[b]: the first row of block b's table for the block cell of full cell c."""
    strides, npts, bstride, row0, Mb, jb, block_of, first, LO, HI = tabs
    B = len(row0)
    for b in range(B):
        cb = 0
        for k in range(len(strides)):
            cb += ((c // strides[k]) % npts[k]) * bstride[b, k]
        rb[b] = row0[b] + cb * Mb[b]


@njit(cache=True, inline="always")
def factored_box(j, tabs, rb, lo, hi):
    """The box of the pair (c, j) into lo/hi (n,), with ``rb`` from :func:`_row_bases` of c;
    False where some block disables it."""
    strides, npts, bstride, row0, Mb, jbt, block_of, first, LO, HI = tabs
    B = len(row0)
    for b in range(B):
        if LO[rb[b] + jbt[b, j], first[b]] < 0:
            return False
    for k in range(len(strides)):
        b = block_of[k]
        r = rb[b] + jbt[b, j]
        lo[k] = LO[r, k]
        hi[k] = HI[r, k]
    return True


@njit(cache=True, inline="always")
def _flag(j, tabs, rb):
    """The stored boxes' mark of a disabled pair: the status of its first failing coordinate
    (-1 outside the space, -2 not finite), as :func:`~dqverify.abstractions.uniform.
    _box_kernel` writes it (each block keeps its own first failing coordinate in ``HI``)."""
    strides, npts, bstride, row0, Mb, jbt, block_of, first, LO, HI = tabs
    flag = -1
    kmin = len(strides)
    for b in range(len(row0)):
        r = rb[b] + jbt[b, j]
        if LO[r, first[b]] < 0 and HI[r, first[b]] < kmin:
            kmin = HI[r, first[b]]
            flag = LO[r, first[b]]
    return flag


@njit(cache=True)
def _pairs_kernel(pairs, M, tabs, excluded, lo, hi):
    """lo/hi rows of the pairs ``pairs`` in the stored form (disabled: the mark in column 0)."""
    n = lo.shape[1]
    rb = np.empty(len(tabs[3]), np.int64)
    a = np.empty(n, np.int64)
    b = np.empty(n, np.int64)
    for x in range(len(pairs)):
        c = pairs[x] // M
        j = pairs[x] - c * M
        _row_bases(c, tabs, rb)
        if excluded[c]:
            lo[x, 0] = -1
        elif factored_box(j, tabs, rb, a, b):
            for k in range(n):
                lo[x, k] = a[k]
                hi[x, k] = b[k]
        else:
            lo[x, 0] = _flag(j, tabs, rb)


@njit(cache=True, parallel=True)
def _count_pairs(tabs, excluded, M):
    """(enabled pairs, transitions, pairs disabled for a post that is not finite) over the
    cells not excluded: one pass, a few integer reads per pair."""
    N = len(excluded)
    n = len(tabs[0])
    pairs = 0
    trans = 0
    nonfinite = 0
    for c in prange(N):
        if excluded[c]:
            continue
        rb = np.empty(len(tabs[3]), np.int64)
        a = np.empty(n, np.int64)
        b = np.empty(n, np.int64)
        _row_bases(c, tabs, rb)
        for j in range(M):
            if factored_box(j, tabs, rb, a, b):
                pairs += 1
                v = 1
                for k in range(n):
                    v *= b[k] - a[k] + 1
                trans += v
            elif _flag(j, tabs, rb) == -2:
                nonfinite += 1
    return pairs, trans, nonfinite


@njit(cache=True)
def _block_kernel(dims, post, rad, z, per, first, eta, upper, npts, lo, hi):
    """lo/hi rows of one block's table from its posts and radii (rows × n, only the block's
    columns read), by the stored boxes' own per-coordinate rule (:func:`dim_box`)."""
    R = post.shape[0]
    for r in range(R):
        status = 0
        for k in dims:
            status, a, b = dim_box(post[r, k], rad[r, k], z[k], per[k], first[k], eta[k],
                                   upper[k], npts[k])
            if status != 0:
                break
            lo[r, k] = a
            hi[r, k] = b
        if status != 0:  # the block's mark, and (in HI) its first failing coordinate
            for kk in dims:
                lo[r, kk] = 0
                hi[r, kk] = 0
            lo[r, dims[0]] = status
            hi[r, dims[0]] = k


def _input_coords(inputs) -> tuple:
    """(coords (M, m), values per coordinate): the input lattice as a product, or ValueError
    where it is not one (an input set that is not a full grid)."""
    inputs = np.atleast_2d(inputs)
    vals = [np.unique(inputs[:, i]) for i in range(inputs.shape[1])]
    coords = np.stack([np.searchsorted(v, inputs[:, i]) for i, v in enumerate(vals)], axis=1)
    if int(np.prod([len(v) for v in vals])) != len(inputs) or len(
            np.unique(coords, axis=0)) != len(inputs):
        raise ValueError("the input values are not a full product of per-coordinate values")
    return coords.astype(np.int64), vals


def build_factored(system, kernels, grid: UniformGrid, inputs, tau: float, substeps: int,
                   growth_kind: str, blocks, *, excluded=None, auto_table=None,
                   margin=None) -> FactoredBoxes:
    """The block tables of a decoupled system (``blocks`` from :func:`decoupled_blocks`):
    per block, the posts of its cell centres under its inputs with the full system's compiled
    post and the radii of the full growth bound (``auto_table`` (M, n) for ``growth_kind``
    "auto", zero for "zero"), turned into coordinates by the stored boxes' rule."""
    if growth_kind not in ("auto", "zero"):
        raise ValueError(f"growth bound kind {growth_kind!r} is not factored (only the "
                         "automatic bound and the zero radius are)")
    t0 = time.perf_counter()
    n, N = grid.n, grid.size
    inputs = np.ascontiguousarray(np.atleast_2d(inputs), dtype=np.float64)
    M = len(inputs)
    z = grid.eta / 1e10 if margin is None else np.asarray(margin, dtype=np.float64)
    excluded = np.zeros(N, bool) if excluded is None else np.asarray(excluded, bool)
    coords, vals = _input_coords(inputs)
    rad_full = (np.zeros((M, n)) if growth_kind == "zero"
                else np.asarray(auto_table, dtype=np.float64))
    x_base = grid.centres([0])[0]
    dt = _index_dtype(grid)
    out = []
    jbt = np.zeros((len(blocks), M), np.int64)
    for b, (dims, ins) in enumerate(blocks):
        npts = np.array([int(grid.npts[k]) for k in dims], np.int64)
        ipts = np.array([len(vals[i]) for i in ins], np.int64)
        Nb = int(np.prod(npts))
        Mb = int(np.prod(ipts)) if len(ins) else 1
        # block cell ids (first block coordinate fastest) and block input ids
        cb = np.arange(Nb)
        X = np.repeat(x_base[None], Nb, axis=0)
        rest = cb.copy()
        for k, cnt in zip(dims, npts):
            X[:, k] = grid.first[k] + (rest % cnt) * grid.eta[k]
            rest //= cnt
        jb = np.zeros(M, np.int64)
        s = 1
        for i, cnt in zip(ins, ipts):
            jb += coords[:, i] * s
            s *= int(cnt)
        jbt[b] = jb
        rep = np.array([int(np.flatnonzero(jb == v)[0]) for v in range(Mb)])  # one full input
        U = inputs[rep]  # per block input (the other coordinates: those of that input)
        rad = np.zeros((Mb, n))
        for v in range(Mb):  # the largest radius over the full inputs sharing u_{U_b}
            rad[v] = rad_full[jb == v].max(axis=0)
        XX = np.repeat(X, Mb, axis=0)
        UU = np.tile(U, (Nb, 1))
        post = np.ascontiguousarray(kernels.post(XX, UU, tau, substeps))
        lo = np.zeros((Nb * Mb, n), dt)
        hi = np.zeros((Nb * Mb, n), dt)
        _block_kernel(np.array(dims, np.int64), post, np.ascontiguousarray(np.tile(rad, (Nb, 1))),
                      z, grid.periodic_mask, grid.first, grid.eta, grid.last, grid.npts, lo, hi)
        out.append(Block(tuple(dims), tuple(ins), npts, ipts, lo, hi))
    fb = FactoredBoxes(grid, inputs, tuple(out), jbt, excluded)
    _, trans, nonfinite = _count_pairs(fb.tables(), excluded, M)
    fb.n_transitions, fb.nonfinite_pairs = int(trans), int(nonfinite)
    fb.timings["abstraction_s"] = time.perf_counter() - t0
    return fb
