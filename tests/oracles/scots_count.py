"""Independent oracle for SCOTS v0.2 abstraction sizes (cells, enabled pairs, transitions).

Written only from ``/work/shared/REFERENCE.md`` (sections 1, 2, 3 and 5) and the
numpy documentation, without looking at the ``dqverify`` implementation, so that
the transition counts it produces can be checked against a second, separately
derived computation.

Contents
--------
* :func:`scots_grid` -- the SCOTS grid rule of REFERENCE.md section 3 "Grid".
* :func:`rk4_fixed`, :class:`RK4Post`, :class:`RK4GrowthBound` -- SCOTS's
  ``runge_kutta_fixed4`` (fixed step ``h = tau/substeps``, classic four stages,
  ``x += h/6 (k1 + 2 k2 + 2 k3 + k4)``), vectorised over rows.
* :func:`scots_transition_count` -- the transition rule of REFERENCE.md section 3
  "Transitions", vectorised with numpy in chunks; optional *invariant
  dimensions* make the 130-million-pair aircraft example cheap while staying
  bit-faithful (see the function's docstring).
* The three reference systems, written directly from REFERENCE.md:
  :func:`dcdc_problem` (section 2), :func:`vehicle_problem` (section 1) and
  :func:`aircraft_problem` (section 5).

Command line::

    python tests/oracles/scots_count.py dcdc|vehicle|aircraft [--full] [--check N]

prints one JSON object ``{"example", "cells", "enabled_pairs", "transitions",
"seconds", ...}``.  ``--full`` disables the invariant-dimension shortcut (slow
for the aircraft, brute force over all 130 M pairs); ``--check N`` additionally
verifies the shortcut on ``N`` random (cell, input) pairs against the full RK4
post (bit-for-bit).

The module is importable by path (it does not need a package ``__init__``)::

    spec = importlib.util.spec_from_file_location("scots_count", path)
"""

import json
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

#: Closeness (in units of eta) under which a coordinate counts as lying "on"
#: a decision threshold (domain check or truncation boundary).  1e-9 is wider
#: than the margin z = eta/1e10 itself, so it also counts every pair that the
#: margin z was put there to resolve (e.g. zero-speed inputs, whose post is the
#: centre); 1e-12 is far above the rounding error of the post (~1e-15 eta)
#: and below z, so it isolates the pairs an ulp-level difference could flip.
NEAR_TOLS = (1e-9, 1e-12)


# ---------------------------------------------------------------------------
# Grid (REFERENCE.md section 3, "Grid")
# ---------------------------------------------------------------------------

def _llround(a: float) -> int:
    """C ``llround``: round to nearest, halfway cases away from zero.

    Done exactly on the double ``a`` (``a - trunc(a)`` is exact in binary
    floating point), unlike ``floor(a + 0.5)`` which can round up
    ``0.49999999999999994``.
    """
    t = math.trunc(a)
    frac = a - t
    if frac >= 0.5:
        t += 1
    elif frac <= -0.5:
        t -= 1
    return int(t)


def _sign(a: float) -> int:
    """``s`` of the grid rule.  ``s(0)`` is taken as +1; for a bound of 0 the
    rule gives the point 0 whichever sign is used, so the choice is moot."""
    return -1 if a < 0 else 1


def scots_grid_full(lb: Sequence[float], ub: Sequence[float], eta: Sequence[float]):
    """Per dimension ``(first, last, npts)`` as in REFERENCE.md section 3 "Grid".

    With ``delta = eta / 1e10`` and ``s`` the sign::

        first = s(lb) * llround(|lb|/eta + s(lb) (0.5 - delta)) * eta
        last  = s(ub) * llround(|ub|/eta - s(ub) (0.5 - delta)) * eta

    and the points are ``first, first + eta, ..., last`` (``npts`` of them,
    counted with the integer multipliers so that no rounding enters).
    Returns three numpy arrays (float, float, int64).
    """
    lb = np.atleast_1d(np.asarray(lb, dtype=float))
    ub = np.atleast_1d(np.asarray(ub, dtype=float))
    eta = np.atleast_1d(np.asarray(eta, dtype=float))
    first, last, npts = [], [], []
    for l, u, e in zip(lb.tolist(), ub.tolist(), eta.tolist()):
        d = e / 1e10
        sl, su = _sign(l), _sign(u)
        nl = sl * _llround(abs(l) / e + sl * (0.5 - d))
        nu = su * _llround(abs(u) / e - su * (0.5 - d))
        if nu < nl:
            raise ValueError(f"empty grid dimension: lb={l}, ub={u}, eta={e}")
        first.append(float(nl) * e)
        last.append(float(nu) * e)
        npts.append(nu - nl + 1)
    return np.array(first), np.array(last), np.array(npts, dtype=np.int64)


def scots_grid(lb: Sequence[float], ub: Sequence[float], eta: Sequence[float]):
    """``(first, npts)`` per dimension, REFERENCE.md section 3 "Grid".

    See :func:`scots_grid_full` for the formula; ``first`` is a float array,
    ``npts`` an int64 array.
    """
    first, _last, npts = scots_grid_full(lb, ub, eta)
    return first, npts


def grid_points(lb, ub, eta) -> np.ndarray:
    """All points of a (small) grid, e.g. an input grid, as a ``P x n`` array.

    Point ``i`` in a dimension is ``first + i * eta``; the first dimension
    varies fastest (the order is irrelevant to the counts).
    """
    first, npts = scots_grid(lb, ub, eta)
    eta = np.atleast_1d(np.asarray(eta, dtype=float))
    axes = [first[k] + np.arange(npts[k]) * eta[k] for k in range(len(first))]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel(order="F") for m in mesh], axis=1)


# ---------------------------------------------------------------------------
# Runge-Kutta (SCOTS runge_kutta_fixed4)
# ---------------------------------------------------------------------------

Rhs = Callable[[np.ndarray, np.ndarray], np.ndarray]


def rk4_increment(rhs: Rhs, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """One classic RK4 increment ``h/6 (k1 + 2 k2 + 2 k3 + k4)``.

    Same operation order as SCOTS's ``runge_kutta_fixed4``:
    ``tmp = x + h/2*k1``, ``tmp = x + h/2*k2``, ``tmp = x + h*k3``.
    """
    k1 = rhs(x, u)
    k2 = rhs(x + h / 2 * k1, u)
    k3 = rhs(x + h / 2 * k2, u)
    k4 = rhs(x + h * k3, u)
    return (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_fixed(rhs: Rhs, x: np.ndarray, u: np.ndarray, tau: float, substeps: int) -> np.ndarray:
    """``substeps`` fixed RK4 steps of size ``h = tau/substeps`` from ``x``
    (rows are independent states; ``x`` is not modified)."""
    h = tau / substeps
    x = np.array(x, dtype=float, copy=True)
    for _ in range(substeps):
        x = x + rk4_increment(rhs, x, u, h)
    return x


@dataclass
class RK4Post:
    """Vectorised post ``y = phi(tau, x, u)`` by :func:`rk4_fixed`.

    ``increments(x, u)`` returns the list of the ``substeps`` per-step
    increments ``d_s`` such that ``post(x, u) == ((x + d_1) + d_2) + ...``
    bit for bit; :func:`scots_transition_count` uses it for invariant
    dimensions.
    """

    rhs: Rhs
    tau: float
    substeps: int

    def __call__(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return rk4_fixed(self.rhs, x, u, self.tau, self.substeps)

    def increments(self, x: np.ndarray, u: np.ndarray) -> list[np.ndarray]:
        h = self.tau / self.substeps
        x = np.array(x, dtype=float, copy=True)
        out = []
        for _ in range(self.substeps):
            d = rk4_increment(self.rhs, x, u, h)
            out.append(d)
            x = x + d
        return out


@dataclass
class RK4GrowthBound:
    """Growth bound ``r' = g(r, u)`` (e.g. ``L(u) r + w``) integrated over
    ``tau`` with the same fixed RK4 with ``x`` held fixed (REFERENCE.md
    sections 2 and 5).  Called as ``radius(r0, x, u)``; ``x`` is unused."""

    rhs: Rhs  # rhs(r, u)
    tau: float
    substeps: int

    def __call__(self, r0: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return rk4_fixed(self.rhs, r0, u, self.tau, self.substeps)


# ---------------------------------------------------------------------------
# Transition counting (REFERENCE.md section 3, "Transitions")
# ---------------------------------------------------------------------------

@dataclass
class CountResult:
    """Result of :func:`scots_transition_count`."""

    cells: int
    inputs: int
    enabled_pairs: int
    transitions: int
    #: For each tolerance t of NEAR_TOLS: the (cell, input) pairs with at
    #: least one coordinate within t*eta of a decision threshold (domain check
    #: or a truncation boundary); only such pairs can be counted differently
    #: by an implementation whose post differs by a few ulps.  Counted over
    #: all pairs (obstacle cells excluded), enabled or not.
    near_boundary_pairs: dict
    obstacle_cells: int = 0
    extra: dict = field(default_factory=dict)


def _dim_eval(y, r, z, first, lo_b, hi_b, eta):
    """Per-coordinate part of the transition rule for one dimension.

    ``left = y - r - z``, ``right = y + r + z``; in-bounds iff
    ``left > first - eta/2`` and ``right < last + eta/2``; indices
    ``trunc((left - first + eta/2)/eta)`` .. ``trunc((right - first + eta/2)/eta)``.
    Returns ``(inbounds, width, dist)``: width is meaningful where in bounds;
    dist is the distance, in units of eta, to the nearest decision threshold.
    """
    left = y - r - z
    right = y + r + z
    inb = (left > lo_b) & (right < hi_b)
    ql = (left - first + eta / 2) / eta
    qr = (right - first + eta / 2) / eta
    width = (np.trunc(qr) - np.trunc(ql)).astype(np.int64) + 1
    dist = np.minimum(
        np.minimum(np.abs(ql - np.rint(ql)), np.abs(qr - np.rint(qr))),
        np.minimum(np.abs(left - lo_b), np.abs(right - hi_b)) / eta)
    return inb, width, dist


def scots_transition_count(
    post: Callable[[np.ndarray, np.ndarray], np.ndarray],
    radius: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    grid_lb: Sequence[float],
    grid_ub: Sequence[float],
    eta: Sequence[float],
    inputs: np.ndarray,
    z: Sequence[float],
    invariant_dims: Sequence[int] = (),
    *,
    avoid: Callable[[np.ndarray], np.ndarray] | None = None,
    chunk: int = 1 << 18,
) -> CountResult:
    """Count SCOTS v0.2 transitions, REFERENCE.md section 3 "Transitions".

    For every cell centre ``x = first + i*eta`` (grid of :func:`scots_grid`)
    that is not an obstacle cell (``avoid(x)`` false) and every input ``u``
    (rows of ``inputs``)::

        r0 = eta/2 + z
        r  = radius(r0, x, u)      # growth bound at the *pre-state* centre
        y  = post(x, u)
        left = y - r - z ; right = y + r + z

    If ``left <= first - eta/2`` or ``right >= last + eta/2`` in any dimension
    the pair is not enabled; otherwise it contributes
    ``prod_k (trunc((right-first+eta/2)/eta) - trunc((left-first+eta/2)/eta) + 1)``.

    ``post(x, u)`` and ``radius(r0, x, u)`` take ``P x n`` / ``P x m`` arrays.
    Returns a :class:`CountResult` (Python ints).

    Invariant dimensions
    --------------------
    ``invariant_dims`` lists coordinates ``k`` on which the vector field does
    not depend (e.g. the aircraft altitude, REFERENCE.md section 5: ``h' = v
    sin gamma``).  Then the non-invariant coordinates of the post, and the
    growth bound, are the same for all cells differing only in ``x_k``, so
    they are computed once per *class* (the cell with ``x_k = first_k``).
    The invariant coordinates are still evaluated per cell with the cell's
    own centre:

    * if ``post`` has an ``increments(x, u)`` method (:class:`RK4Post`), the
      per-substep RK4 increments of the class are added to each cell's centre
      in the same order as RK4 does (``((c + d_1) + d_2) + ...``).  Because
      the RK4 stages never *read* ``x_k`` (the right-hand side does not use
      it), these increments are bit-identical for every cell of the class, so
      the result is exactly the full per-cell RK4 post -- no rounding
      difference at all (``--check`` verifies this on random samples).
    * otherwise the displacement ``post(x) - x`` of the class is added to the
      centre; this equals the per-cell post only up to the rounding of the
      addition, so a pair lying exactly on a truncation or domain boundary
      could then differ by one cell (``near_boundary_pairs`` bounds how many).

    ``radius`` must not depend on the invariant coordinates (true for every
    growth bound derived from a Jacobian of such a field).  Obstacles
    (``avoid``) are not supported together with invariant dimensions.
    """
    first, last, npts = scots_grid_full(grid_lb, grid_ub, eta)
    eta = np.atleast_1d(np.asarray(eta, dtype=float))
    z = np.atleast_1d(np.asarray(z, dtype=float))
    inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
    n = len(first)
    lo_b = first - eta / 2
    hi_b = last + eta / 2
    r0 = eta / 2 + z
    ncells = int(np.prod(npts))
    inv = sorted(set(int(k) for k in invariant_dims))
    if inv and avoid is not None:
        raise NotImplementedError("avoid sets with invariant dimensions")
    if any(k < 0 or k >= n for k in inv):
        raise ValueError("invariant dimension out of range")

    total = 0
    enabled = 0
    near_pairs = {t: 0 for t in NEAR_TOLS}
    obstacle_cells = 0

    if not inv:
        # Plain path: every (cell, input) pair, in chunks of cells.
        obst_counted = False
        for j in range(inputs.shape[0]):
            for start in range(0, ncells, chunk):
                idx = np.arange(start, min(start + chunk, ncells))
                multi = np.unravel_index(idx, tuple(npts.tolist()))
                x = np.stack([first[k] + multi[k] * eta[k] for k in range(n)], axis=1)
                keep = np.ones(len(idx), dtype=bool)
                if avoid is not None:
                    keep = ~np.asarray(avoid(x), dtype=bool)
                    if not obst_counted:
                        obstacle_cells += int(np.count_nonzero(~keep))
                    x = x[keep]
                P = x.shape[0]
                if P == 0:
                    continue
                u = np.broadcast_to(inputs[j], (P, inputs.shape[1]))
                r = radius(np.broadcast_to(r0, (P, n)).copy(), x, u)  # pre-state centre
                y = post(x, u)
                ok = np.ones(P, dtype=bool)
                prod = np.ones(P, dtype=np.int64)
                dmin = np.full(P, np.inf)
                for k in range(n):
                    inb, w, dist = _dim_eval(y[:, k], r[:, k], z[k], first[k], lo_b[k], hi_b[k], eta[k])
                    ok &= inb
                    prod *= np.where(inb, w, 0)
                    dmin = np.minimum(dmin, dist)
                total += int(prod[ok].sum(dtype=np.int64))
                enabled += int(np.count_nonzero(ok))
                for t in NEAR_TOLS:
                    near_pairs[t] += int(np.count_nonzero(dmin < t))
            obst_counted = True
        return CountResult(ncells, inputs.shape[0], enabled, total, near_pairs, obstacle_cells)

    # Invariant path: classes over the non-invariant dimensions.
    var = [k for k in range(n) if k not in inv]
    nclass = int(np.prod(npts[var])) if var else 1
    inv_pts = int(np.prod(npts[inv]))
    # class chunk so that (classes x points of the largest invariant dim) stays moderate
    cchunk = max(1, min(nclass, (1 << 22) // int(max(npts[inv]))))
    centres = {k: first[k] + np.arange(npts[k]) * eta[k] for k in inv}
    has_inc = hasattr(post, "increments")
    for j in range(inputs.shape[0]):
        for start in range(0, nclass, cchunk):
            cidx = np.arange(start, min(start + cchunk, nclass))
            C = len(cidx)
            x = np.empty((C, n))
            if var:
                multi = np.unravel_index(cidx, tuple(npts[var].tolist()))
                for a, k in enumerate(var):
                    x[:, k] = first[k] + multi[a] * eta[k]
            for k in inv:
                x[:, k] = first[k]
            u = np.broadcast_to(inputs[j], (C, inputs.shape[1]))
            r = radius(np.broadcast_to(r0, (C, n)).copy(), x, u)
            if has_inc:
                incs = post.increments(x, u)
                y = x.copy()
                for d in incs:
                    y = y + d
            else:
                y = post(x, u)
                incs = None
            # non-invariant dims: one value per class
            okN = np.ones(C, dtype=bool)
            wN = np.ones(C, dtype=np.int64)
            dminN = np.full(C, np.inf)
            for k in var:
                inb, w, dist = _dim_eval(y[:, k], r[:, k], z[k], first[k], lo_b[k], hi_b[k], eta[k])
                okN &= inb
                wN *= np.where(inb, w, 0)
                dminN = np.minimum(dminN, dist)
            # invariant dims: per cell, factorised over dimensions
            sumw = np.ones(C, dtype=np.int64)
            cnt = np.ones(C, dtype=np.int64)
            nonnear_cnt = {t: np.ones(C, dtype=np.int64) for t in NEAR_TOLS}
            for k in inv:
                c = centres[k][None, :]
                if incs is not None:
                    yk = np.broadcast_to(c, (C, c.shape[1]))
                    for d in incs:
                        yk = yk + d[:, k][:, None]
                else:
                    yk = c + (y[:, k] - x[:, k])[:, None]
                inb, w, dist = _dim_eval(yk, r[:, k][:, None], z[k], first[k], lo_b[k], hi_b[k], eta[k])
                sumw *= np.where(inb, w, 0).sum(axis=1, dtype=np.int64)
                cnt *= inb.sum(axis=1, dtype=np.int64)
                for t in NEAR_TOLS:
                    nonnear_cnt[t] *= (dist >= t).sum(axis=1, dtype=np.int64)
            total += int((np.where(okN, wN, 0) * sumw).sum(dtype=np.int64))
            enabled += int((okN.astype(np.int64) * cnt).sum(dtype=np.int64))
            for t in NEAR_TOLS:
                nonnear = int(((dminN >= t).astype(np.int64) * nonnear_cnt[t]).sum(dtype=np.int64))
                near_pairs[t] += C * inv_pts - nonnear
    return CountResult(ncells, inputs.shape[0], enabled, total, near_pairs, 0,
                       {"exact_invariant_increments": has_inc})


def check_invariant_shortcut(post, radius, grid_lb, grid_ub, eta, inputs, invariant_dims,
                             samples: int = 10000, seed: int = 0) -> dict:
    """Compare, on random (cell, input) pairs, the full per-cell post and
    radius against the invariant-dimension reconstruction used by
    :func:`scots_transition_count` (class representative ``x_k = first_k``).
    Returns counts of pairs whose post / radius differ in any bit."""
    first, npts = scots_grid(grid_lb, grid_ub, eta)
    eta = np.atleast_1d(np.asarray(eta, dtype=float))
    inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
    n = len(first)
    rng = np.random.default_rng(seed)
    multi = np.stack([rng.integers(0, npts[k], samples) for k in range(n)], axis=1)
    x = first + multi * eta
    u = inputs[rng.integers(0, inputs.shape[0], samples)]
    r0 = np.broadcast_to(eta / 2, (samples, n)).copy()
    y_full = post(x, u)
    r_full = radius(r0.copy(), x, u)
    xr = x.copy()
    for k in invariant_dims:
        xr[:, k] = first[k]
    y_rec = post(xr, u)
    r_rec = radius(r0.copy(), xr, u)
    if hasattr(post, "increments"):
        incs = post.increments(xr, u)
        for k in invariant_dims:
            yk = x[:, k].copy()
            for d in incs:
                yk = yk + d[:, k]
            y_rec[:, k] = yk
    else:
        for k in invariant_dims:
            y_rec[:, k] = x[:, k] + (y_rec[:, k] - xr[:, k])
    return {
        "samples": samples,
        "post_mismatch": int(np.count_nonzero(np.any(y_full != y_rec, axis=1))),
        "radius_mismatch": int(np.count_nonzero(np.any(r_full != r_rec, axis=1))),
    }


# ---------------------------------------------------------------------------
# Reference systems
# ---------------------------------------------------------------------------

@dataclass
class Problem:
    """A reference abstraction problem: arguments for :func:`scots_transition_count`."""

    name: str
    post: Callable
    radius: Callable
    lb: np.ndarray
    ub: np.ndarray
    eta: np.ndarray
    inputs: np.ndarray
    z: np.ndarray
    invariant_dims: tuple = ()
    avoid: Callable | None = None

    def count(self, use_invariant: bool = True, **kw) -> CountResult:
        return scots_transition_count(
            self.post, self.radius, self.lb, self.ub, self.eta, self.inputs, self.z,
            self.invariant_dims if use_invariant else (), avoid=self.avoid, **kw)


# -- DC-DC boost converter, REFERENCE.md section 2 ---------------------------

_XC, _XL, _RC, _RL, _RO, _VS = 70.0, 3.0, 0.005, 0.05, 1.0, 1.0


def dcdc_rhs(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Switched affine dynamics of the boost converter (mode u in {1, 2})."""
    xc, xl, rc, rl, ro, vs = _XC, _XL, _RC, _RL, _RO, _VS
    x1, x2 = x[:, 0], x[:, 1]
    m1 = u[:, 0] == 1
    d1_1 = -(rl / xl) * x1 + vs / xl
    d2_1 = -x2 / (xc * (ro + rc))
    d1_2 = -(1 / xl) * (rl + ro * rc / (ro + rc)) * x1 - (1 / xl) * (ro / (5 * (ro + rc))) * x2 + vs / xl
    d2_2 = (1 / xc) * (5 * ro / (ro + rc)) * x1 - (1 / xc) * x2 / (ro + rc)
    return np.stack([np.where(m1, d1_1, d1_2), np.where(m1, d2_1, d2_2)], axis=1)


def dcdc_gb_rhs(r: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Growth bound: the same linear part with off-diagonal entries in absolute
    value (no affine term), REFERENCE.md section 2."""
    xc, xl, rc, rl, ro = _XC, _XL, _RC, _RL, _RO
    r1, r2 = r[:, 0], r[:, 1]
    m1 = u[:, 0] == 1
    d1_1 = -(rl / xl) * r1
    d2_1 = -r2 / (xc * (ro + rc))
    d1_2 = -(1 / xl) * (rl + ro * rc / (ro + rc)) * r1 + (1 / xl) * (ro / (5 * (ro + rc))) * r2
    d2_2 = (1 / xc) * (5 * ro / (ro + rc)) * r1 - (1 / xc) * r2 / (ro + rc)
    return np.stack([np.where(m1, d1_1, d1_2), np.where(m1, d2_1, d2_2)], axis=1)


def dcdc_problem() -> Problem:
    """DC-DC boost converter: tau = 0.5, RK4 5 substeps (post and growth
    bound), [1.15,1.55]x[5.45,5.85], eta = 2/4000, inputs {1, 2}, z = eta/1e10."""
    eta = np.array([2 / 4000, 2 / 4000])
    return Problem(
        "dcdc", RK4Post(dcdc_rhs, 0.5, 5), RK4GrowthBound(dcdc_gb_rhs, 0.5, 5),
        np.array([1.15, 5.45]), np.array([1.55, 5.85]), eta,
        np.array([[1.0], [2.0]]), eta / 1e10)


# -- Bicycle vehicle, REFERENCE.md section 1 ---------------------------------

_VEHICLE_TAU = 0.3

#: Obstacles (x1 range, x2 range), any heading -- REFERENCE.md section 1.
VEHICLE_OBSTACLES = np.array([
    [1.0, 1.2, 0.0, 9.0], [2.2, 2.4, 0.0, 5.0], [2.2, 2.4, 6.0, 10.0],
    [3.4, 3.6, 0.0, 9.0], [4.6, 4.8, 1.0, 10.0], [5.8, 6.0, 0.0, 6.0],
    [5.8, 6.0, 7.0, 10.0], [7.0, 7.2, 1.0, 10.0], [8.2, 8.4, 0.0, 8.5],
    [8.4, 9.3, 8.3, 8.5], [9.3, 10.0, 7.1, 7.3], [8.4, 9.3, 5.9, 6.1],
    [9.3, 10.0, 4.7, 4.9], [8.4, 9.3, 3.5, 3.7], [9.3, 10.0, 2.3, 2.5],
])


def vehicle_rhs(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """alpha = atan(tan(u2)/2); x1' = u1 cos(alpha+x3)/cos alpha,
    x2' = u1 sin(alpha+x3)/cos alpha, x3' = u1 tan u2."""
    alpha = np.arctan(np.tan(u[:, 1]) / 2.0)
    return np.stack([
        u[:, 0] * np.cos(alpha + x[:, 2]) / np.cos(alpha),
        u[:, 0] * np.sin(alpha + x[:, 2]) / np.cos(alpha),
        u[:, 0] * np.tan(u[:, 1]),
    ], axis=1)


def vehicle_radius(r: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """SCOTS's hand-written growth bound (section 1):
    c = |u1| sqrt(tan^2(u2)/4 + 1); r1 += c r3 tau; r2 += c r3 tau; r3 unchanged."""
    r = np.array(r, dtype=float, copy=True)
    c = np.abs(u[:, 0]) * np.sqrt(np.tan(u[:, 1]) * np.tan(u[:, 1]) / 4.0 + 1)
    r[:, 0] = r[:, 0] + c * r[:, 2] * _VEHICLE_TAU
    r[:, 1] = r[:, 1] + c * r[:, 2] * _VEHICLE_TAU
    return r


def vehicle_avoid(x: np.ndarray, eta=(0.2, 0.2)) -> np.ndarray:
    """Obstacle cells: centre inside a rectangle grown by eta/2 + 1e-10
    (closed), any heading -- section 1.  Such cells get no transitions."""
    c1 = eta[0] / 2.0 + 1e-10
    c2 = eta[1] / 2.0 + 1e-10
    out = np.zeros(x.shape[0], dtype=bool)
    for a, b, c, d in VEHICLE_OBSTACLES:
        out |= ((a - c1) <= x[:, 0]) & (x[:, 0] <= (b + c1)) & ((c - c2) <= x[:, 1]) & (x[:, 1] <= (d + c2))
    return out


def vehicle_problem() -> Problem:
    """Vehicle: tau = 0.3, RK4 10 substeps, [0,10]^2 x [-3.5,3.5], eta 0.2,
    inputs [-1,1]^2 with eta 0.3 (49), z = eta/1e10, obstacle cells excluded."""
    eta = np.array([0.2, 0.2, 0.2])
    return Problem(
        "vehicle", RK4Post(vehicle_rhs, _VEHICLE_TAU, 10), vehicle_radius,
        np.array([0.0, 0.0, -3.5]), np.array([10.0, 10.0, 3.5]), eta,
        grid_points([-1.0, -1.0], [1.0, 1.0], [0.3, 0.3]), eta / 1e10,
        avoid=lambda x: vehicle_avoid(x, eta))


# -- Aircraft landing, REFERENCE.md section 5 --------------------------------

def aircraft_rhs(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """c = 1.25 + 4.2 alpha, mg = 60000*9.81;
    v' = (T cos a - (2.7 + 3.08 c^2) v^2 - mg sin g)/60000,
    g' = (T sin a + 68.6 c v^2 - mg cos g)/(60000 v), h' = v sin g.
    The altitude h is never read (invariant dimension 2)."""
    v, g = x[:, 0], x[:, 1]
    T, a = u[:, 0], u[:, 1]
    mg = 60000 * 9.81
    c = 1.25 + 4.2 * a
    return np.stack([
        (T * np.cos(a) - (2.7 + 3.08 * c * c) * v * v - mg * np.sin(g)) / 60000,
        (T * np.sin(a) + 68.6 * c * v * v - mg * np.cos(g)) / (60000 * v),
        v * np.sin(g),
    ], axis=1)


def aircraft_gb_rhs(r: np.ndarray, u: np.ndarray) -> np.ndarray:
    """r' = L(u) r + w with w = (0.108, 0.002, 0), section 5."""
    a = u[:, 1]
    rv, rg = r[:, 0], r[:, 1]
    return np.stack([
        -0.00191867 * (2.7 + 3.08 * (1.25 + 4.2 * a) * (1.25 + 4.2 * a)) * rv + 9.81 * rg + 0.108,
        (0.002933 + 0.004802 * a) * rv + 0.003623 * rg + 0.002,
        0.07483 * rv + 83.22 * rg,
    ], axis=1)


def aircraft_problem() -> Problem:
    """Aircraft: tau = 0.25, RK4 5 substeps (post and growth bound), grid
    (58, -3pi/180, 0)..(83, 0, 56) with eta (25/362, 3pi/180/66, 56/334),
    inputs (0,0)..(32000, 8pi/180) with eta (32000, 9/8 pi/180),
    z = (0.0125, 0.0025 pi/180, 0.05); h is invariant."""
    pi = math.pi
    return Problem(
        "aircraft", RK4Post(aircraft_rhs, 0.25, 5), RK4GrowthBound(aircraft_gb_rhs, 0.25, 5),
        np.array([58.0, -3 * pi / 180, 0.0]), np.array([83.0, 0.0, 56.0]),
        np.array([25 / 362, 3 * pi / 180 / 66, 56 / 334]),
        grid_points([0.0, 0.0], [32000.0, 8 * pi / 180], [32000.0, 9.0 / 8.0 * pi / 180]),
        np.array([0.0125, 0.0025 * pi / 180, 0.05]),
        invariant_dims=(2,))


PROBLEMS = {"dcdc": dcdc_problem, "vehicle": vehicle_problem, "aircraft": aircraft_problem}


def main(argv: Sequence[str]) -> int:
    args = list(argv)
    if not args or args[0] not in PROBLEMS:
        print(f"usage: scots_count.py {'|'.join(PROBLEMS)} [--full] [--check N]", file=sys.stderr)
        return 2
    prob = PROBLEMS[args[0]]()
    use_inv = "--full" not in args
    t0 = time.perf_counter()
    res = prob.count(use_invariant=use_inv)
    secs = time.perf_counter() - t0
    first, npts = scots_grid(prob.lb, prob.ub, prob.eta)
    out = {
        "example": prob.name,
        "cells": res.cells,
        "enabled_pairs": res.enabled_pairs,
        "transitions": res.transitions,
        "seconds": round(secs, 3),
        "grid_points": npts.tolist(),
        "grid_first": first.tolist(),
        "inputs": res.inputs,
        "obstacle_cells": res.obstacle_cells,
        "near_boundary_pairs": {f"{t:g}": v for t, v in res.near_boundary_pairs.items()},
        "invariant_dims": list(prob.invariant_dims) if use_inv else [],
    }
    if "--check" in args and prob.invariant_dims:
        nchk = int(args[args.index("--check") + 1])
        out["invariant_check"] = check_invariant_shortcut(
            prob.post, prob.radius, prob.lb, prob.ub, prob.eta, prob.inputs,
            prob.invariant_dims, samples=nchk)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
