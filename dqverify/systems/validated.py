"""Validated posts: a proven bound on the integration error of the RK4 post.

``[abstraction] post = "validated"`` (issue #26, item 2). Every successor box of the tool is the
nominal post of the cell centre, x̂ = ψ^N(c) (N fixed RK4 steps of length h = τ/N), widened by
the growth bound r(τ). Under ``post = "rk4"`` the RK4 error |φ_τ(c) − x̂| is covered only by
the margin z = η/10¹⁰, as in SCOTS: trusted, not proven. Here it is bounded, per input u, for
every centre of a box R of centres at once (so the cost is the RK4 post plus one table):

1. **Local error.** For one step from a point y, E(s) = φ_s(y) − ψ_s(y) (the exact flow and the
   RK4 formula with step s, in real arithmetic) has E(0) = E'(0) = … = E⁽⁴⁾(0) = 0 (RK4 has
   order 4), so by Taylor's theorem |E(h)| ≤ h⁵/5! · sup_{s∈[0,h]} |E⁽⁵⁾(s)|. The fifth
   derivative is x⁽⁵⁾ = L_f⁴ f (Lie derivatives) at the exact point φ_s(y) minus ∂⁵ψ/∂s⁵ at
   (s, y). Both are casadi's symbolic derivatives, evaluated over boxes by outward-rounded
   interval arithmetic (:func:`dqverify.systems.interval.interval_eval`): L_f⁴ f over an a
   priori enclosure Y_h of the flow from Y over [0, h], ∂⁵ψ/∂s⁵ over Y × [0, h]. This needs f
   five times differentiable: an f with a jump or a kink (fabs, fmin, fmax, sign, if_else, …)
   is refused.
2. **Propagation.** Let y_j be the RK4 iterates and x_j = φ_{jh}(c). Telescoping,
   |x_N − y_N| ≤ Σ_j |φ_{(N−1−j)h}(φ_h(y_j)) − φ_{(N−1−j)h}(ψ(y_j))| ≤ Σ_j e^{L(N−1−j)h} ℓ,
   with L the Metzler bound of the Jacobian on an a priori enclosure of the reach of Y_h over
   [0, τ] (the comparison lemma of the automatic growth bound, :mod:`dqverify.systems.growth`)
   and ℓ the local bound of step 1; computed as e_{j+1} = e^{Lh} e_j + ℓ, rounded up.
3. **Where the iterates are.** Steps 1–2 need every y_j in Y. Y is the a priori enclosure of R
   over [0, τ] (which holds every x_j) widened by δ: the bound is accepted when every e_j ≤ δ,
   else δ grows and the bound is recomputed (a fixed point reached in one or two rounds, the
   errors being tiny).

For the flow pipes (times t_q < τ, reached with at most N steps of at most h) the same
recursion with L⁺ (L with its diagonal clipped at 0, so e^{L⁺t} grows with t) bounds the error
at every such time (``any_time``).

What stays outside the proof: the floating-point rounding of the RK4 arithmetic itself (a few
ulps of |x| per step), covered by the margin z as before. The bound is checked as well: the
growth-bound sampling compares the nominal post with a 4× finer RK4, and a difference beyond
the two proven bounds and z is a soundness alarm (:func:`dqverify.pipeline.check_growth_sampling`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..errors import EnclosureError
from .codegen import KINKS, jumps_in
from .growth import a_priori_enclosure, directed_enclosure, expm, metzler_bound
from .interval import interval_eval

__all__ = ["PostError", "rk4_error", "derivative_functions"]

#: rounds of widening the iterates' box before the bound is given up
MAX_ROUNDS = 8


@dataclass(frozen=True)
class PostError:
    """A proven bound on |φ_τ(c, u) − ψ^N(c, u)| for every centre c of a box and every input
    row u: ``at_tau`` (M, n); ``any_time`` (M, n) at every time up to τ reached by at most N
    RK4 steps of at most τ/N (the flow pipes'); ``local`` (M, n) the bound of one step;
    ``rounds`` of widening; the time taken; the box of centres ``lo``, ``hi`` and the
    ``substeps`` it holds for."""

    at_tau: np.ndarray
    any_time: np.ndarray
    local: np.ndarray
    rounds: int
    seconds: float
    lo: np.ndarray
    hi: np.ndarray
    substeps: int

    @property
    def bound(self) -> np.ndarray:
        """(n,): the largest bound over the inputs, what the successor boxes are widened by."""
        return self.at_tau.max(axis=0) if len(self.at_tau) else np.zeros(0)

    def to_dict(self, eta=None) -> dict:
        out = {"method": "validated", "error_bound": [float(v) for v in self.bound],
               "error_bound_any_time": [float(v) for v in self.any_time.max(axis=0)],
               "local_step_bound": [float(v) for v in self.local.max(axis=0)],
               "rounds": self.rounds, "seconds": round(self.seconds, 4)}
        if eta is not None:
            out["error_bound_cells"] = float(np.max(self.bound / np.asarray(eta, float)))
        return out


@lru_cache(maxsize=16)
def derivative_functions(system) -> tuple:
    """(∂⁵ψ/∂s⁵ (x, u, s), L_f⁴ f (x, u)) as casadi Functions, for one RK4 step of length s
    (``systems.control.rk4_expression``'s formula) and the fifth time derivative of the flow."""
    x, u, f = system.x, system.u, system.f
    s = ca.SX.sym("s")

    def rhs(y):
        return ca.substitute(f, x, y)
    k1 = f
    k2 = rhs(x + s / 2 * k1)
    k3 = rhs(x + s / 2 * k2)
    k4 = rhs(x + s * k3)
    d = x + s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    for _ in range(5):
        d = ca.jacobian(d, s)
    g = f
    for _ in range(4):
        g = ca.jtimes(g, x, f)
    return (ca.Function("rk4_d5", [x, u, s], [d]), ca.Function("flow_d5", [x, u], [g]))


def _enclosures(f_fn, lo, hi, U, t) -> tuple:
    """Per input row: an a priori enclosure of the flow from [lo_j, hi_j] over [0, t]: the
    batched directed one (:func:`~dqverify.systems.growth.directed_enclosure`, all rows at
    once), and for the rows it does not settle, :func:`a_priori_enclosure` (which cuts [0, t]
    into pieces)."""
    Dlo, Dhi, ok = directed_enclosure(f_fn, np.ascontiguousarray(lo, dtype=float),
                                      np.ascontiguousarray(hi, dtype=float), U, t)
    for j in np.flatnonzero(~ok):
        Dlo[j], Dhi[j] = a_priori_enclosure(f_fn, lo[j], hi[j], U[j], t)
    return Dlo, Dhi


def _up(a) -> np.ndarray:
    return np.nextafter(np.asarray(a, float) * (1.0 + 1e-12), np.inf)


def rk4_error(system, lo, hi, U, tau: float, substeps: int) -> PostError:
    """The proven RK4 error bound of the module docstring, for centres in the box [lo, hi]
    and the input rows of U (M, m). Raises :class:`EnclosureError` when f is not smooth, a
    derivative is unbounded on the enclosures, or the iterates' box does not settle."""
    t0 = time.perf_counter()
    U = np.atleast_2d(np.asarray(U, float))
    M, n = len(U), system.n
    if system.discrete:  # the post is f itself: no integration
        z = np.zeros((M, n))
        return PostError(z, z, z, 0, time.perf_counter() - t0, np.asarray(lo, float),
                         np.asarray(hi, float), int(substeps))
    f_fn = system.rhs_function()
    kinks = jumps_in(f_fn, 0, KINKS)
    if kinks:
        raise EnclosureError(f"f is not smooth in the state ({', '.join(kinks)}): the RK4 error "
                             f"bound needs its fifth derivatives; use post = \"rk4\"")
    d5_fn, g5_fn = derivative_functions(system)
    J_fn = system.jacobian_function()
    N = int(substeps)
    h = float(tau) / N
    lo = np.broadcast_to(np.asarray(lo, float), (M, n))
    hi = np.broadcast_to(np.asarray(hi, float), (M, n))
    Rlo, Rhi = _enclosures(f_fn, lo, hi, U, tau)  # every exact x_j, j ≤ N
    delta = 1e-9 * (1.0 + np.abs(Rlo) + np.abs(Rhi))
    S = (np.zeros((M, 1)), np.full((M, 1), h))
    for rounds in range(1, MAX_ROUNDS + 1):
        Ylo, Yhi = Rlo - delta, Rhi + delta
        Yhlo, Yhhi = _enclosures(f_fn, Ylo, Yhi, U, h)
        Dlo, Dhi = _enclosures(f_fn, Yhlo, Yhhi, U, tau)
        L = metzler_bound(J_fn, n, Dlo, Dhi, U)
        P = interval_eval(d5_fn, [(Ylo, Yhi), (U, U), S])[0]
        G = interval_eval(g5_fn, [(Yhlo, Yhhi), (U, U)])[0]
        e5 = np.maximum(np.abs(G.lo - P.hi), np.abs(G.hi - P.lo))
        if not np.all(np.isfinite(e5)):
            j, k = np.argwhere(~np.isfinite(e5))[0]
            raise EnclosureError(f"the fifth derivative of the flow is unbounded on the "
                                 f"enclosure (coordinate {system.state_names[k]}, input row "
                                 f"{j}): no RK4 error bound; use post = \"rk4\"")
        ell = _up(h ** 5 / 120.0 * _up(e5))
        Lp = L.copy()
        di = np.arange(n)
        Lp[:, di, di] = np.maximum(Lp[:, di, di], 0.0)
        E1 = np.array([expm(L[j] * h) for j in range(M)]) * (1.0 + 1e-9)
        E1p = np.array([expm(Lp[j] * h) for j in range(M)]) * (1.0 + 1e-9)
        e = np.zeros((M, n))
        ep = np.zeros((M, n))
        top = np.zeros((M, n))
        for _ in range(N):
            e = _up(np.einsum("jkl,jl->jk", np.maximum(E1, 0.0), e) + ell)
            ep = _up(np.einsum("jkl,jl->jk", E1p, ep) + ell)
            top = np.maximum(top, ep)
        if not np.all(np.isfinite(top)):
            raise EnclosureError("the RK4 error bound is not finite; use post = \"rk4\"")
        if np.all(top <= delta):
            return PostError(e, top, ell, rounds, time.perf_counter() - t0, lo[0].copy(),
                             hi[0].copy(), N)
        delta = 2.0 * top + delta
    raise EnclosureError("the RK4 iterates' enclosure did not settle (the error bound keeps "
                         "growing): raise [sampling] substeps, or use post = \"rk4\"")
