"""Interval Taylor enclosures of the flow: a proven box around φ_τ(x₀, u), rounding included.

The validated post (:mod:`dqverify.systems.validated`) bounds the error of the RK4 formula in
real arithmetic; the floating-point rounding of the RK4 arithmetic itself is left to the
margin z. This module encloses the exact flow with nothing left out: every operation is an
outward-rounded interval operation, so the box it returns holds the exact φ_τ(x₀, u) of every
start x₀ in the given box (for the points of :func:`dqverify.checks.growth_check`'s sample,
boxes of width 0).

One step of length h from a box X = m ± ρ (m its midpoint, ρ rounded up):

* **a priori enclosure** D ⊇ every trajectory from X over [0, h]
  (:func:`~dqverify.systems.growth.directed_enclosure`, Picard–Lindelöf);
* **Taylor polynomial** P(x, h) = x + Σ_{i=1..p} hⁱ Tᵢ(x) with Tᵢ = x⁽ⁱ⁾/i! (T₁ = f,
  T_{i+1} = (∂Tᵢ/∂x · f)/(i+1): casadi's symbolic derivatives), and the Lagrange remainder
  h^{p+1} T_{p+1}(ξ) with ξ on the trajectory, so in D, per component;
* **centred form** for the polynomial: P(X, h) ⊆ P(m, h) + |∂P/∂x(X, h)| · [−ρ, ρ] (the mean
  value theorem, with the interval Jacobian over X).

So X' = P(m, h) ± |J| ρ + h^{p+1} T_{p+1}(D) holds φ_h(X), every term interval-evaluated
(:func:`~dqverify.systems.interval.interval_eval`) and every sum rounded outward. The step h
is itself an interval [h⁻, h⁺] ∋ τ/N, so the N steps hold the flow at exactly τ. The boxes
grow like the interval Jacobian's norm per step (no Lohner QR): fine for the small boxes it
is used on (points, cells' centres), widths of about 10⁻¹² on the reference systems.

Needs f with p + 1 derivatives (an f with a kink or a jump is refused, as for the validated
post): :class:`~dqverify.errors.EnclosureError`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import EnclosureError
from .codegen import KINKS, jumps_in
from .growth import directed_enclosure
from .interval import interval_eval

__all__ = ["TAYLOR_ORDER", "taylor_functions", "taylor_post"]

#: the Taylor polynomial's degree p (the remainder is of order p + 1)
TAYLOR_ORDER = 4

_CACHE: dict = {}


def taylor_functions(system, order: int = TAYLOR_ORDER) -> tuple:
    """(P, vec ∂P/∂x, T_{p+1}) as casadi Functions: P(x, u, h) the Taylor polynomial of the
    flow of degree ``order``, its Jacobian in x flattened column by column, and the remainder's
    coefficient T_{p+1}(x, u) = x⁽ᵖ⁺¹⁾/(p+1)!. Cached per system."""
    key = (id(system), order)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is system:
        return hit[1]
    x, u, f = system.x, system.u, system.f
    bad = jumps_in(system.rhs_function(), 0, KINKS)
    if bad:
        raise EnclosureError(f"f is not smooth in the state ({', '.join(bad)}): the interval "
                             f"Taylor enclosure needs its derivatives up to order {order + 1}")
    h = ca.SX.sym("h")
    T = [f]
    for i in range(2, order + 2):
        T.append(ca.jtimes(T[-1], x, f) / i)
    P = x
    for i in range(order):
        P = P + h ** (i + 1) * T[i]
    fns = (ca.Function("taylor_p", [x, u, h], [P]),
           ca.Function("taylor_jp", [x, u, h], [ca.vec(ca.jacobian(P, x))]),
           ca.Function("taylor_rem", [x, u], [T[order]]))
    _CACHE[key] = (system, fns)
    return fns


def _down(a):
    return np.nextafter(a, -np.inf)


def _up(a):
    return np.nextafter(a, np.inf)


def taylor_post(system, lo, hi, U, tau: float, steps: int, order: int = TAYLOR_ORDER) -> tuple:
    """(lo, hi, ok): per row, a box that holds φ_τ(x₀, u) for every x₀ in [lo, hi] (rows, (P, n))
    under the input row of U (P, m), by ``steps`` interval Taylor steps of degree ``order``
    (module docstring); ``ok`` False where an a priori enclosure did not settle or a value is
    not finite (no claim for that row)."""
    Plo = np.array(np.atleast_2d(lo), float)
    Phi = np.array(np.atleast_2d(hi), float)
    U = np.ascontiguousarray(np.atleast_2d(U), float)
    B, n = Plo.shape
    p_fn, j_fn, r_fn = taylor_functions(system, order)
    f_fn = system.rhs_function()
    h = float(tau) / int(steps)
    h_lo, h_hi = _down(h * (1 - 2e-16)), _up(h * (1 + 2e-16))  # [h⁻, h⁺] ∋ τ/N exactly
    H = (np.full((B, 1), h_lo), np.full((B, 1), h_hi))
    c_lo, c_hi = _down(h_lo ** (order + 1) * (1 - 1e-15)), _up(h_hi ** (order + 1) * (1 + 1e-15))
    ok = np.ones(B, bool)
    for _ in range(int(steps)):
        Dlo, Dhi, settled = directed_enclosure(f_fn, Plo, Phi, U, h_hi)
        ok &= settled
        m = (Plo + Phi) / 2.0
        rho = _up(np.maximum(_up(Phi - m), _up(m - Plo)))
        Pm = interval_eval(p_fn, [(m, m), (U, U), H])[0]
        J = interval_eval(j_fn, [(Plo, Phi), (U, U), H])[0]
        absJ = np.maximum(np.abs(J.lo), np.abs(J.hi)).reshape(B, n, n, order="F")
        spread = _up(np.einsum("bij,bj->bi", absJ, rho) * (1 + 1e-14))
        R = interval_eval(r_fn, [(Dlo, Dhi), (U, U)])[0]
        with np.errstate(invalid="ignore"):  # inf · c: not finite, caught below
            rlo = _down(np.minimum(R.lo * c_lo, R.lo * c_hi))
            rhi = _up(np.maximum(R.hi * c_lo, R.hi * c_hi))
            Plo = _down(_down(Pm.lo - spread) + rlo)
            Phi = _up(_up(Pm.hi + spread) + rhi)
        fin = np.all(np.isfinite(Plo) & np.isfinite(Phi), axis=1)
        ok &= fin
        Plo = np.where(fin[:, None], Plo, -np.inf)
        Phi = np.where(fin[:, None], Phi, np.inf)
    return Plo, Phi, ok
