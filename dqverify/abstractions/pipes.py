"""Flow pipes: every trajectory of a cell over the whole sampling period, enclosed.

``[specification] between_samples = "proven"`` (issue #26, item 1). A symbolic model
speaks of the sampled system: its successor box covers the states at τ, and nothing is said
about the states in between. A flow pipe covers them too. For a cell X = c ± r₀ and an input
u, the period is cut into k pieces [t_q, t_{q+1}] (t_q = qτ/k). Two facts make the pipe:

* at t_q every state of the cell lies in B_q = x(t_q; c, u) ± (r(t_q) + z): the nominal post
  of the centre at t_q (RK4, as every post of the tool, with the same z) and the automatic
  growth bound r(t) = Φ_u(t) r₀ + g_u(t). That bound comes from a Metzler bound of the
  Jacobian on an a priori enclosure of the state space's reach over [0, t_q]
  (:func:`dqverify.systems.growth.auto_growth_affine`). It is sound at every t, whatever
  growth bound the spec uses for τ;
* every trajectory from B_q stays, over [t_q, t_{q+1}], in the a priori enclosure D_q ⊇ B_q
  with B_q ⊕ (τ/k)·[−F, F] ⊆ D_q, F ⊇ |f(D_q, u)|, by outward-rounded interval evaluation
  of f (:func:`_enclose`, the batched form of the automatic growth bound's enclosure step).

So the pipe ∪_q D_q contains x(t) for every start in the cell and every t ∈ [0, τ]. A pair
whose pipe meets a cell that may violate what must hold at all times (the formula's ``stay``,
with the goal for ``p U q``) or an excluded cell, or leaves the state space, is disabled. A
pair whose enclosure does not settle is disabled too (no claim is made for it). Disabling
pairs only removes choices, so the model stays a feedback refinement of the sampled system,
and now also one whose every enabled pair keeps the trajectory safe between samples.
The number of pieces is chosen so that a piece widens its start box by at most half a cell
(at most :data:`MAX_PIECES`). The widening actually reached is reported as the looseness, in
cells.
"""

from __future__ import annotations

import time
import numpy as np

from ..checks.results import PipeCheck
from ..systems.growth import auto_growth_affine
from ..systems.interval import interval_eval

__all__ = ["PipeCheck", "MAX_PIECES", "pieces_for", "flow_pipes", "disable_unsafe_pairs"]

#: the most pieces a period is cut into
MAX_PIECES = 64
#: pairs per batch of the pipe computation (bounds the temporaries)
BATCH = 1 << 16


def _speed(f_fn, lo, hi, U) -> np.ndarray:
    """An upper bound of |f| over the box [lo, hi], per input row of U: (M, n)."""
    M = len(U)
    F = interval_eval(f_fn, [(np.repeat(lo[None], M, 0), np.repeat(hi[None], M, 0)), (U, U)])[0]
    return np.maximum(np.abs(F.lo), np.abs(F.hi))


def pieces_for(f_fn, lo, hi, U, tau, eta) -> int:
    """The pieces of [0, τ] for which a piece widens a box by at most half a cell, from a bound
    of |f| over the state space (at least 1, at most :data:`MAX_PIECES`)."""
    sp = _speed(f_fn, np.asarray(lo, float), np.asarray(hi, float), np.atleast_2d(U))
    if not np.all(np.isfinite(sp)):
        return MAX_PIECES
    need = float(np.max(tau * sp.max(axis=0) / (np.asarray(eta, float) / 2.0)))
    return int(min(MAX_PIECES, max(1, np.ceil(need))))


def _enclose(f_fn, lo, hi, U, h, max_iter=50) -> tuple:
    """(Dlo, Dhi, settled): per row, a box D ⊇ [lo, hi] with [lo, hi] ⊕ h·[−F, F] ⊆ D and
    F ⊇ |f(D, u)| (every trajectory from [lo, hi] stays in D for a time h), for the rows that
    settle within ``max_iter`` rounds."""
    Dlo, Dhi = lo.copy(), hi.copy()
    settled = np.zeros(len(lo), bool)
    live = np.arange(len(lo))
    for _ in range(max_iter):
        if not len(live):
            break
        F = interval_eval(f_fn, [(Dlo[live], Dhi[live]), (U[live], U[live])])[0]
        speed = np.maximum(np.abs(F.lo), np.abs(F.hi))
        finite = np.all(np.isfinite(speed), axis=1)
        speed = np.where(finite[:, None], speed, 0.0)
        need_lo = np.nextafter(np.nextafter(lo[live] - h * speed, -np.inf), -np.inf)
        need_hi = np.nextafter(np.nextafter(hi[live] + h * speed, np.inf), np.inf)
        ok = finite & np.all(need_lo >= Dlo[live], axis=1) & np.all(need_hi <= Dhi[live], axis=1)
        settled[live[ok]] = True
        grow = 0.1 * h * speed + 1e-12 * (1 + np.abs(hi[live] - lo[live]))
        keep = finite & ~ok
        rows = live[keep]
        Dlo[rows] = np.minimum(Dlo[rows], need_lo[keep] - grow[keep])
        Dhi[rows] = np.maximum(Dhi[rows], need_hi[keep] + grow[keep])
        live = rows
    return Dlo, Dhi, settled


def flow_pipes(problem, kern, centres, r0, U, pair_input, pieces, growth) -> tuple:
    """The pipes of the pairs (centre, input) as k boxes each: (lo, hi), each (P, k, n),
    ``settled`` (P,) and the widening of the pieces beyond their start boxes (P, n, the
    largest over the pieces). ``growth[q]`` = (Φ, g) of the automatic bound at t_q for every
    input; ``pair_input`` indexes U. ``r0`` (n,) is the cells' half-width."""
    P, n = centres.shape
    k = pieces
    h = problem.tau / k
    f_fn = problem.system.rhs_function()
    Uc = U[pair_input]
    lo = np.empty((P, k, n))
    hi = np.empty((P, k, n))
    settled = np.ones(P, bool)
    widen = np.zeros((P, n))
    z = r0 * 2e-10  # the tool's allowance for the post's integration error (as for τ)
    for q in range(k):
        t = q * h
        if q == 0:
            x, r = centres, np.broadcast_to(r0, (P, n))
        else:
            sub = max(1, int(np.ceil(problem.substeps * q / k)))
            x = kern.post(centres, Uc, t, sub)
            Phi, g = growth[q]
            r = np.einsum("pkl,l->pk", Phi[pair_input], r0) + g[pair_input]
        Blo, Bhi = x - r - z, x + r + z
        Dlo, Dhi, ok = _enclose(f_fn, Blo, Bhi, Uc, h)
        lo[:, q], hi[:, q] = Dlo, Dhi
        settled &= ok & np.all(np.isfinite(x), axis=1)
        widen = np.maximum(widen, np.maximum(Blo - Dlo, Dhi - Bhi))
    return lo, hi, settled, widen


def _box_has(sat, lo, hi) -> np.ndarray:
    """Per row, whether the index box [lo, hi] (inclusive, inside the grid) holds a marked
    cell: inclusion–exclusion on the summed-area table ``sat`` (shape npts + 1)."""
    n = lo.shape[1]
    total = np.zeros(len(lo), np.int64)
    for corner in range(1 << n):
        idx, sign = [], 1
        for k in range(n):
            if corner >> k & 1:
                idx.append(lo[:, k])
                sign = -sign
            else:
                idx.append(hi[:, k] + 1)
        total += sign * sat[tuple(idx)]
    return total > 0


def _summed(mask, npts) -> np.ndarray:
    a = mask.reshape(tuple(int(m) for m in npts[::-1])).T.astype(np.int64)  # axis k = coord k
    for k in range(a.ndim):
        a = np.cumsum(a, axis=k)
    return np.pad(a, [(1, 0)] * a.ndim)


def _touches(grid, sat, lo, hi) -> np.ndarray:
    """Per row of boxes (B, n): does the box meet a marked cell, or leave the grid (in a
    coordinate that is not periodic)? Cells are closed: a box touching one meets it."""
    e0 = grid.first - grid.eta / 2.0
    jlo = np.ceil((lo - e0) / grid.eta).astype(np.int64) - 1
    jhi = np.floor((hi - e0) / grid.eta).astype(np.int64)
    npts = np.asarray(grid.npts, np.int64)
    per = np.asarray(grid.periodic, bool)
    bad = np.zeros(len(lo), bool)
    for k in np.flatnonzero(~per):
        bad |= (lo[:, k] < e0[k]) | (hi[:, k] > e0[k] + npts[k] * grid.eta[k])
    jlo = np.where(per, jlo, np.maximum(jlo, 0))
    jhi = np.where(per, jhi, np.minimum(jhi, npts - 1))
    parts = [(jlo, jhi, np.arange(len(lo)))]  # split periodic ranges that wrap
    for k in np.flatnonzero(per):
        nxt = []
        for a, b, rows in parts:
            full = b[:, k] - a[:, k] + 1 >= npts[k]
            a, b = a.copy(), b.copy()
            a[full, k], b[full, k] = 0, npts[k] - 1
            a0 = np.where(full, 0, np.mod(a[:, k], npts[k]))
            b0 = np.where(full, npts[k] - 1, a0 + (b[:, k] - a[:, k]))
            wraps = b0 >= npts[k]
            a1, b1 = a.copy(), b.copy()
            a1[:, k], b1[:, k] = a0, np.minimum(b0, npts[k] - 1)
            nxt.append((a1, b1, rows))
            if wraps.any():
                a2, b2 = a[wraps].copy(), b[wraps].copy()
                a2[:, k], b2[:, k] = 0, b0[wraps] - npts[k]
                nxt.append((a2, b2, rows[wraps]))
        parts = nxt
    for a, b, rows in parts:
        bad[rows] |= _box_has(sat, a, b)
    return bad


def disable_unsafe_pairs(problem, grid, boxes, kern, avoid) -> PipeCheck:
    """Disable (in place) every enabled pair of the stored ``boxes`` whose flow pipe meets a
    cell of ``avoid`` (the cells that may violate what must hold at all times, and the
    excluded ones) or leaves the state space; returns the :class:`PipeCheck`."""
    t0 = time.perf_counter()
    U = np.asarray(boxes.inputs, float)
    M = len(U)
    r0 = grid.eta / 2.0
    f_fn = problem.system.rhs_function()
    lo_s, hi_s = grid.first - r0, grid.first + (grid.npts - 1) * grid.eta + r0
    k = pieces_for(f_fn, lo_s, hi_s, U, problem.tau, grid.eta)
    growth = [None] + [auto_growth_affine(problem.system, grid.first, grid.first
                                          + (grid.npts - 1) * grid.eta, U, q * problem.tau / k,
                                          r0) for q in range(1, k)]
    sat = _summed(np.asarray(avoid, bool), grid.npts)
    pairs = np.flatnonzero(boxes.lo[:, 0] >= 0)
    allowed = np.ones((grid.size, M), bool)
    unsettled = 0
    loose = 0.0
    for a in range(0, len(pairs), BATCH):
        p = pairs[a:a + BATCH]
        cells, js = p // M, p % M
        C = grid.centres(cells)
        lo, hi, ok, widen = flow_pipes(problem, kern, C, r0, U, js, k, growth)
        P, _, n = lo.shape
        bad = ~ok | _touches(grid, sat, lo.reshape(-1, n), hi.reshape(-1, n)).reshape(P, k).any(1)
        if ok.any():
            loose = max(loose, float(np.max(widen[ok] / grid.eta)))
        allowed.ravel()[p[bad]] = False
        unsettled += int((~ok).sum())
    disabled = boxes.restrict(allowed) if not allowed.all() else 0
    return PipeCheck(k, int(len(pairs)), disabled, unsettled, round(loose, 4),
                     round(time.perf_counter() - t0, 4))
