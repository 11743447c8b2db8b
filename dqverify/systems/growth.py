"""Growth bounds: r(τ) ≥ |x(τ, x₀, u) − x(τ, x̄, u)| for all x₀ in a cell.

Three kinds, chosen in the spec file's ``[growth_bound]`` table:

``map``
    r(τ) written by the user as expressions of ``r_<state>``, the states,
    the inputs, the parameters and ``tau`` (SCOTS's vehicle bound is written
    exactly as SCOTS has it). Soundness is the user's claim.
``ode``
    dr/dt written by the user and integrated by the same RK4 scheme as the
    post, from r₀, with x fixed at the cell centre (SCOTS's DC-DC bound).
    Sound when the right-hand side is a Metzler majorant L(u) of the
    Jacobian over the reachable set, since then r(t) = e^{Lt} r₀ dominates
    the error (comparison lemma); the RK4 solution of a linear ODE with
    nonnegative L entries off the diagonal is the Taylor polynomial of
    e^{Lτ}, which is within the rounding of SCOTS's result.
``auto``
    Computed here, soundly: for each input u (a point of the input lattice)

    1. *a priori enclosure*: a box D ⊇ X with X ⊕ τ·[−F, F] ⊆ D, where F
       encloses |f(·, u)| over D (interval evaluation, rounded outward). A
       trajectory from x₀ ∈ X moves at speed at most F while in D, so it
       cannot reach the boundary of D before τ: it stays in D on [0, τ]. When no
       such D settles (τ·Lip(f) ≳ 1), [0, τ] is cut into k pieces, each enclosed from the
       previous piece's box, and D is their hull;
    2. *Metzler majorant*: L_kk = sup_D ∂f_k/∂x_k and
       L_kl = sup_D |∂f_k/∂x_l| (k ≠ l), from an interval enclosure of the
       Jacobian over D (casadi's symbolic Jacobian, interval evaluated);
    3. r(τ) = e^{Lτ} r₀ by the comparison lemma for the quasi-monotone
       system e' ≤ L e (Reissig, Weber & Rungger, IEEE TAC 2017, Thm. VIII.5),
       computed by scaling and squaring and inflated by a relative 10⁻⁹ to
       cover the rounding of the matrix exponential.

    Regions of a dynamic abstraction pass their own box for X, which gives
    local (tighter) bounds.

For a discrete-time system x⁺ = f(x, u) (``[system] time = "discrete"``) ``map`` gives r⁺
as for SCOTS, ``ode`` has no meaning (there is no flow), and ``auto`` is r⁺ = |J| r with |J|
the entrywise bound of an interval enclosure of the Jacobian over the state space
(:func:`map_growth_affine`; the mean-value theorem; exact for linear maps). The post is f
itself, with no integration error.

In all three kinds the nominal post x(τ, x̄, u) is the RK4 approximation;
as in SCOTS, its integration error is covered only by the measurement margin
z = η/10¹⁰ unless the spec adds a larger ``margin``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..errors import EnclosureError
from .interval import interval_eval

__all__ = ["expm", "metzler_bound", "a_priori_enclosure", "auto_growth_table",
           "auto_growth_matrices", "auto_growth_affine", "directed_enclosure", "growth_function",
           "map_growth_affine",
           "radius_symbols"]


def radius_symbols(n: int) -> ca.SX:
    """The column r (n) a user's growth bound is written in."""
    return ca.SX.sym("r", n)


def growth_function(kind, r, x, u, rows, w=None) -> tuple:
    """A user's growth bound as (casadi Function growth(r, x, u), the states it depends on).

    ``rows[k]`` is the expression of coordinate k, or None: unchanged for a ``kind`` "map"
    (r_k), a zero derivative for "ode". ``w`` (n) is a disturbance radius added to an ODE's
    derivative (dr/dt = the user's + w)."""
    g = [(r[k] if kind == "map" else ca.SX(0)) if e is None else ca.SX(e)
         for k, e in enumerate(rows)]
    if w is not None:
        g = [e + float(w[k]) for k, e in enumerate(g)]
    g = ca.vertcat(*g)
    fn = ca.Function("growth", [r, x, u], [g], ["r", "x", "u"], ["g"])
    return fn, tuple(bool(b) for b in ca.which_depends(g, x, 1, False))


def expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a degree-24 Taylor series."""
    A = np.asarray(A, dtype=np.float64)
    nrm = np.abs(A).sum(axis=0).max() if A.size else 0.0
    s = max(0, int(math.ceil(math.log2(nrm / 0.5))) if nrm > 0.5 else 0)
    B = A / (2.0 ** s)
    E = np.eye(len(A))
    term = np.eye(len(A))
    for k in range(1, 25):
        term = term @ B / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


class _NotSettled(EnclosureError):
    pass


def _enclosure_step(f_fn, lo, hi, u, tau, max_iter, w=None):
    """D ⊇ [lo, hi] with [lo, hi] ⊕ τ·[−F, F] ⊆ D, F ⊇ |f(D, u) + [−w, w]| (one piece of
    time; w the radius of an additive disturbance around the nominal f, or None)."""
    Dlo, Dhi = lo.copy(), hi.copy()
    w = 0.0 if w is None else np.asarray(w, float)
    for _ in range(max_iter):
        F = interval_eval(f_fn, [(Dlo[None], Dhi[None]), (u, u)])[0]
        speed = np.maximum(np.abs(F.lo[0] - w), np.abs(F.hi[0] + w))
        if not np.all(np.isfinite(speed)):
            raise EnclosureError("f is unbounded on the enclosure; cannot bound the reachable set")
        need_lo = np.nextafter(np.nextafter(lo - tau * speed, -np.inf), -np.inf)
        need_hi = np.nextafter(np.nextafter(hi + tau * speed, np.inf), np.inf)
        if np.all(need_lo >= Dlo) and np.all(need_hi <= Dhi):
            return Dlo, Dhi
        grow = 0.1 * tau * speed + 1e-12 * (1 + np.abs(hi - lo))
        Dlo = np.minimum(Dlo, need_lo - grow)
        Dhi = np.maximum(Dhi, need_hi + grow)
        if not (np.all(np.isfinite(Dlo)) and np.all(np.isfinite(Dhi))):
            break
    raise _NotSettled("a priori enclosure did not converge (the reachable set may be unbounded)")


def a_priori_enclosure(f_fn: ca.Function, lo, hi, u, tau, *, max_iter=50, max_pieces=256,
                       w=None):
    """A box D ⊇ [lo, hi] containing every trajectory from [lo, hi] on [0, τ].

    ``f_fn(x, u)`` is casadi's f; ``u`` a point (one input value). [0, τ] is cut into
    k = 1, 2, 4, … ≤ ``max_pieces`` equal pieces until every piece settles: the enclosure
    D_i of piece i starts from D_{i−1} (which contains the states at its start time), and D
    is the hull of the D_i. One piece needs roughly τ·Lip(f)/k < 1, so a fast or long
    sampling period is split instead of refused. Returns (D_lo, D_hi). Raises
    :class:`EnclosureError` if f is unbounded or no split settles (e.g. finite escape time
    within τ).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    u = np.asarray(u, float)[None, :]
    k = 1
    while True:
        try:
            Dlo, Dhi, Xlo, Xhi = lo.copy(), hi.copy(), lo, hi
            for _ in range(k):
                Xlo, Xhi = _enclosure_step(f_fn, Xlo, Xhi, u, tau / k, max_iter, w)
                Dlo, Dhi = np.minimum(Dlo, Xlo), np.maximum(Dhi, Xhi)
            return Dlo, Dhi
        except _NotSettled:
            if k >= max_pieces:
                raise
            k *= 2


def directed_enclosure(f_fn, lo, hi, U, h, max_iter=50, w=None) -> tuple:
    """(Dlo, Dhi, settled): per row, a box D ⊇ [lo, hi] with [lo, hi] + [0, h]·F ⊆ D and
    F ⊇ f(D, u) (interval hull, outward rounded): then every trajectory from [lo, hi] stays in
    D for a time h (Picard–Lindelöf: x(t) − x₀ = ∫ f lies in t·F while x stays in D), for
    the rows that settle within ``max_iter`` rounds. Only the directions f can take widen D,
    so a moving system's piece reaches ahead of its start box, not behind it. ``w`` (n): the
    radius of an additive disturbance around the nominal f (F widened by ±w), or None."""
    Dlo, Dhi = lo.copy(), hi.copy()
    settled = np.zeros(len(lo), bool)
    live = np.arange(len(lo))
    for _ in range(max_iter):
        if not len(live):
            break
        F = interval_eval(f_fn, [(Dlo[live], Dhi[live]), (U[live], U[live])])[0]
        finite = np.all(np.isfinite(F.lo) & np.isfinite(F.hi), axis=1)
        wv = 0.0 if w is None else np.asarray(w, float)
        down = np.where(finite[:, None], np.minimum(F.lo - wv, 0.0), 0.0)  # x(t) ∈ x₀ + [0, h]·F
        up = np.where(finite[:, None], np.maximum(F.hi + wv, 0.0), 0.0)
        need_lo = np.nextafter(np.nextafter(lo[live] + h * down, -np.inf), -np.inf)
        need_hi = np.nextafter(np.nextafter(hi[live] + h * up, np.inf), np.inf)
        ok = finite & np.all(need_lo >= Dlo[live], axis=1) & np.all(need_hi <= Dhi[live], axis=1)
        settled[live[ok]] = True
        tiny = 1e-12 * (1 + np.abs(hi[live] - lo[live]))  # slack only where f may point
        keep = finite & ~ok
        rows = live[keep]
        Dlo[rows] = np.minimum(Dlo[rows], need_lo[keep] + 0.1 * h * down[keep] - tiny[keep])
        Dhi[rows] = np.maximum(Dhi[rows], need_hi[keep] + 0.1 * h * up[keep] + tiny[keep])
        live = rows
    return Dlo, Dhi, settled


def _jacobian_bounds(J_fn: ca.Function, n: int, Dlo, Dhi, U) -> tuple:
    """(Jlo, Jhi), each (M, n, n): an outward-rounded interval enclosure of the Jacobian over
    [Dlo_j, Dhi_j] × {U_j} per input row j."""
    Jv = interval_eval(J_fn, [(Dlo, Dhi), (U, U)])[0]
    # casadi reshape(J, -1, 1) is column-major: element k + n*l = J[k, l]
    return (Jv.lo.reshape(len(U), n, n).transpose(0, 2, 1),
            Jv.hi.reshape(len(U), n, n).transpose(0, 2, 1))


def metzler_bound(J_fn: ca.Function, n: int, Dlo, Dhi, U) -> np.ndarray:
    """L[j] (M×n×n): Metzler majorants of ∂f/∂x over D = [Dlo, Dhi] per input row.

    ``Dlo``/``Dhi`` are (M, n): one domain per input.
    """
    U = np.atleast_2d(np.asarray(U, float))
    Jlo, Jhi = _jacobian_bounds(J_fn, n, Dlo, Dhi, U)
    L = np.maximum(np.abs(Jlo), np.abs(Jhi))
    diag = np.arange(n)
    L[:, diag, diag] = Jhi[:, diag, diag]
    if not np.all(np.isfinite(L)):
        bad = np.argwhere(~np.isfinite(L))[0]
        raise EnclosureError(f"the Jacobian entry ({bad[1]},{bad[2]}) is unbounded for input row "
                             f"{bad[0]} on the enclosure")
    return L


def auto_growth_table(system, lo, hi, U, tau, r0, w=None) -> np.ndarray:
    """r(τ) per input row of U (M×m) for cells inside the box [lo, hi].

    Returns an (M, n) array: a sound growth bound for every cell of radius
    r0 whose centre lies in [lo, hi] (see the module docstring), under an additive
    disturbance of radius ``w`` around the nominal f when given.
    """
    Phi, g = auto_growth_affine(system, lo, hi, U, tau, r0, w)
    return Phi @ np.asarray(r0, float) + g


def auto_growth_matrices(system, lo, hi, U, tau, r0) -> np.ndarray:
    """(M, n, n) matrices Φ_u = e^{L_u τ} (rounded up) with r(τ) = Φ_u r for every cell of
    radius r ≤ r0 (per coordinate) whose centre lies in [lo, hi]: L_u bounds the Jacobian on
    an enclosure of the reach of the cells of radius r0, which contains the smaller cells'."""
    return auto_growth_affine(system, lo, hi, U, tau, r0)[0]


def auto_growth_affine(system, lo, hi, U, tau, r0, w=None) -> tuple:
    """(Φ, g): (M, n, n) and (M, n) with r(τ) = Φ_u r + g_u for every cell of radius r ≤ r0
    whose centre lies in [lo, hi], for dx/dt = f(x, u) + d with |d| ≤ w (g = 0 without w).

    The error e = x − x̄ against the nominal trajectory satisfies |e|' ≤ L_u |e| + w on the
    enclosure (the disturbance enters additively, the nominal one is f), so by the comparison
    lemma r(τ) = e^{L τ} r₀ + ∫₀^τ e^{L s} w ds. Both terms are read off one matrix exponential
    of the augmented matrix [[L, w], [0, 0]] τ, inflated by a relative 10⁻⁹ (rounding).
    """
    U = np.atleast_2d(np.asarray(U, float))
    if system.discrete:
        return map_growth_affine(system, lo, hi, U, r0, w)
    f_fn = system.rhs_function()
    J_fn = system.jacobian_function()
    r0 = np.asarray(r0, float)
    lo = np.asarray(lo, float) - r0
    hi = np.asarray(hi, float) + r0
    n = system.n
    wv = np.zeros(n) if w is None else np.asarray(w, float)
    Dlo = np.empty((len(U), n))
    Dhi = np.empty((len(U), n))
    for j, u in enumerate(U):  # one small enclosure per input value (M of them)
        Dlo[j], Dhi[j] = a_priori_enclosure(f_fn, lo, hi, u, tau, w=w)
    L = metzler_bound(J_fn, n, Dlo, Dhi, U)
    A = np.zeros((n + 1, n + 1))
    A[:n, n] = wv
    Phi = np.empty((len(U), n, n))
    g = np.empty((len(U), n))
    for j in range(len(U)):
        A[:n, :n] = L[j]
        E = expm(A * tau) * (1.0 + 1e-9)
        Phi[j], g[j] = E[:n, :n], np.maximum(E[:n, n], 0.0)
    return Phi, g


def map_growth_affine(system, lo, hi, U, r0, w=None) -> tuple:
    """(Φ, g) of a discrete-time system x⁺ = f(x, u) (+ d, |d| ≤ w): r⁺ = Φ_u r + g_u for every
    cell of radius r ≤ r0 whose centre lies in [lo, hi].

    For x in the cell [x̄ − r, x̄ + r] the mean-value theorem along the segment from x̄ to x
    (inside the cell, which is convex) gives |f_i(x, u) − f_i(x̄, u)| ≤ Σ_j sup|∂f_i/∂x_j| r_j,
    the sup over the cell; it is bounded by the interval enclosure of the Jacobian over
    [lo − r0, hi + r0] × {u}: Φ_u = |J|, rounded up by a relative 10⁻⁹, and g_u = w. For a
    linear map (J = A constant) Φ r = |A| r is the exact box hull of A times the cell.
    """
    U = np.atleast_2d(np.asarray(U, float))
    r0 = np.asarray(r0, float)
    n = system.n
    jumps = system.jumps()
    if jumps:  # casadi differentiates them as 0 (or branch by branch): |J| would miss the jump
        raise EnclosureError(f"the map jumps in the state through {', '.join(jumps)}: the "
                             "mean-value bound r+ = |J| r does not hold across a jump; write a "
                             "'map' growth bound that covers it, or a continuous f")
    D_lo = np.broadcast_to(np.asarray(lo, float) - r0, (len(U), n)).copy()
    D_hi = np.broadcast_to(np.asarray(hi, float) + r0, (len(U), n)).copy()
    Jlo, Jhi = _jacobian_bounds(system.jacobian_function(), n, D_lo, D_hi, U)
    Phi = np.maximum(np.abs(Jlo), np.abs(Jhi)) * (1.0 + 1e-9)
    if not np.all(np.isfinite(Phi)):
        bad = np.argwhere(~np.isfinite(Phi))[0]
        raise EnclosureError(f"the Jacobian entry ({bad[1]},{bad[2]}) of the map is unbounded "
                             f"for input row {bad[0]} on the state space")
    g = np.zeros((len(U), n)) if w is None else np.tile(np.asarray(w, float), (len(U), 1))
    return Phi, g

