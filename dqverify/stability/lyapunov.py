"""δ-GAS certificates and the conditions of Theorems 1 and 2.

A quadratic incremental Lyapunov function V(x₁, x₂) = (x₁ − x₂)ᵀ P (x₁ − x₂)
with rate κ > 0 certifies δ-GAS on a convex set X for the inputs U when

    Jᵀ P + P J ⪯ −2κ P     for all x ∈ X, u ∈ U   (J = ∂f/∂x (x, u)),

i.e. the P-weighted matrix measure μ_P(J) = λ_max(sym(T J T⁻¹)) ≤ −κ with
T = P^{1/2}. Along the segment between two states d/dt V ≤ −2κ V, hence
‖x₁(t) − x₂(t)‖ ≤ β(r, t) = sqrt(λ_max(P)/λ_min(P)) e^{−κt} r while both stay
in X.

* :func:`find_certificate` searches P and κ with casadi: starting points
  from Lyapunov equations of sampled Jacobians, refined by ipopt (nlpsol)
  maximizing κ subject to the inequality at the sampled (x, u), written as
  −(JᵀP + PJ + 2κP) = R Rᵀ with R lower triangular;
* :func:`prove_certificate` checks a candidate over the whole box, soundly:
  an interval enclosure Jc ± ΔJ of the Jacobian over a sub-box (outward
  rounded, :mod:`dqverify.systems.interval`) gives
  μ_P(J) ≤ λ_max(sym(T Jc T⁻¹)) + ‖ |T| ΔJ |T⁻¹| ‖₂ for every J in it (the
  spectral norm is monotone on nonnegative matrices); sub-boxes are split
  until every bound is ≤ −κ, or a sampled point violates the inequality (a
  counterexample), or the depth limit is reached (unproven). Sampling alone
  never certifies.

The inputs checked are the points of the input lattice (the inputs the
abstraction applies, held constant over a sampling period).

Theorem 1 (eq. 12): β(ε, τ) + ‖Λ‖ η_i + ‖Λ‖ μ_i / 2 ≤ ε for every region i;
Theorem 2 (eq. 18): β(ε, τ) + Ω_in^p Ω_out^{i−p} (‖Λ‖ η₀ + ‖Λ‖ μ₀ / 2) ≤ ε for
all p ≤ i. With the per-coordinate error bounds Λ_l of dqverify's quantizers
the Euclidean quantization error is at most ‖Λ‖₂ μ / 2, so ‖Λ‖₂ stands for the
paper's scalar Λ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..systems.interval import interval_eval

__all__ = ["Certificate", "find_certificate", "prove_certificate", "measure_bound",
           "theorem1", "theorem2", "lyapunov_equation"]


@dataclass
class Certificate:
    P: np.ndarray
    kappa: float
    proven: bool = False
    boxes_checked: int = 0
    counterexample: dict | None = None
    reason: str = ""
    samples: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def gain(self) -> float:
        w = np.linalg.eigvalsh(self.P)
        return float(math.sqrt(w.max() / w.min()))

    def beta(self, r, t) -> float:
        """β(r, t) = sqrt(λmax/λmin) e^{−κ t} r."""
        return self.gain * math.exp(-self.kappa * t) * r

    def to_dict(self) -> dict:
        return {"P": self.P.tolist(), "kappa": self.kappa, "proven": self.proven,
                "gain": self.gain, "boxes_checked": self.boxes_checked,
                "samples": self.samples, "counterexample": self.counterexample,
                "reason": self.reason}


def lyapunov_equation(A, Q=None) -> np.ndarray:
    """P with Aᵀ P + P A = −Q (Kronecker solve; Q = I by default)."""
    n = len(A)
    Q = np.eye(n) if Q is None else Q
    K = np.kron(np.eye(n), A.T) + np.kron(A.T, np.eye(n))
    P = np.linalg.solve(K, -Q.reshape(-1)).reshape(n, n)
    return (P + P.T) / 2


def _sqrtm(P):
    w, V = np.linalg.eigh(P)
    return (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T


def point_measure(P, J) -> float:
    """μ_P(J) = λ_max(sym(T J T⁻¹)), T = P^{1/2} (float arithmetic)."""
    T, Ti = _sqrtm(P)
    A = T @ J @ Ti
    return float(np.linalg.eigvalsh((A + A.T) / 2).max())


def batch_measure(P, Js) -> np.ndarray:
    """μ_P(J) for a stack of matrices Js (K×n×n)."""
    T, Ti = _sqrtm(P)
    A = T @ Js @ Ti
    return np.linalg.eigvalsh((A + np.swapaxes(A, 1, 2)) / 2)[:, -1]


def measure_bound(P, Jlo, Jhi) -> float:
    """An upper bound of μ_P(J) over the interval matrix [Jlo, Jhi], with a rounding margin."""
    T, Ti = _sqrtm(P)
    Jc = (Jlo + Jhi) / 2
    dJ = (Jhi - Jlo) / 2 + np.abs(Jc) * 1e-15
    A = T @ Jc @ Ti
    lam = np.linalg.eigvalsh((A + A.T) / 2).max()
    spread = np.linalg.norm(np.abs(T) @ dJ @ np.abs(Ti), 2)
    # margins for the floating-point square root / eigen-decomposition of P
    err = 1e-9 * (1 + np.abs(A).max() + spread)
    return float(lam + spread + err)


def _jacobian_samples(system, lo, hi, U, per_dim=5, seed=0):
    J_fn = system.jacobian_function()
    n = system.n
    axes = [np.linspace(lo[k], hi[k], per_dim) for k in range(n)]
    X = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=1)
    rng = np.random.default_rng(seed)
    X = np.vstack([X, lo + rng.random((4 * len(X), n)) * (hi - lo)])
    out = []
    F = J_fn.map(len(X))
    for u in np.atleast_2d(U):
        Js = np.asarray(F(X.T, np.repeat(u[None], len(X), 0).T)).T
        out.append((X, u, Js.reshape(len(X), n, n).transpose(0, 2, 1)))
    return out


def find_certificate(system, lo, hi, U, *, samples_per_dim=5, refine=True, tau=None,
                     slack=1e-3) -> Certificate:
    """Search a quadratic incremental Lyapunov function on the box [lo, hi] for inputs U.

    Without ``tau`` the rate κ is maximized; with ``tau`` the candidate with the smallest
    one-step factor sqrt(λmax/λmin) e^{−κτ} (what Theorems 1–2 need) is kept. The rate
    reported is the sampled one reduced by ``slack`` (relative), so that the proof has room.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = system.n
    data = _jacobian_samples(system, lo, hi, U, samples_per_dim)
    Js = np.concatenate([d[2] for d in data])
    keep = np.all(np.isfinite(Js.reshape(len(Js), -1)), axis=1)
    Js = Js[keep]
    cands = [np.eye(n)]
    for A in [Js.mean(axis=0)] + [d[2].mean(axis=0) for d in data]:
        try:
            P = lyapunov_equation(A)
            if np.all(np.linalg.eigvalsh(P) > 0):
                cands.append(P / np.trace(P))
        except np.linalg.LinAlgError:
            pass

    def kappa_of(P):
        return -float(batch_measure(P, Js).max())

    if refine and n <= 6:
        P0 = max(cands, key=kappa_of)
        P2, _ = _refine(P0, kappa_of(P0), Js)
        if P2 is not None:
            cands.append(P2)

    def score(P):
        k = kappa_of(P)
        if tau is None:
            return k
        if k <= 0:
            return -math.inf
        w = np.linalg.eigvalsh(P)
        return -(math.sqrt(w.max() / w.min()) * math.exp(-k * tau))

    best = max(cands, key=score)
    kap = kappa_of(best)
    kap = kap * (1 - slack) if kap > 0 else kap
    return Certificate(best, float(kap), samples=len(Js))


def _refine(P0, k0, Js, max_samples=60):
    """ipopt: maximize κ s.t. −(JᵀP + PJ + 2κP) = R Rᵀ at the sampled Jacobians, tr P = 1."""
    n = len(P0)
    if len(Js) > max_samples:  # keep the most binding samples
        order = np.argsort(-batch_measure(P0, Js))  # the largest measures first
        Js = Js[order[:max_samples]]
    tril = [(i, j) for i in range(n) for j in range(i + 1)]
    Lc = np.linalg.cholesky(P0 + 1e-12 * np.eye(n))
    x0, g, lbg, ubg = [], [], [], []
    Lv = ca.SX.sym("L", len(tril))
    kap = ca.SX.sym("k")
    L = ca.SX.zeros(n, n)
    for v, (i, j) in enumerate(tril):
        L[i, j] = Lv[v]
    P = L @ L.T
    x0 += [Lc[i, j] for i, j in tril] + [max(k0, -1.0)]
    Rs = []
    for J in Js:
        Rv = ca.SX.sym("R", len(tril))
        R = ca.SX.zeros(n, n)
        for v, (i, j) in enumerate(tril):
            R[i, j] = Rv[v]
        Mk = -(J.T @ P + P @ J + 2 * kap * P)
        Mnum = -(J.T @ P0 + P0 @ J + 2 * (k0 - 1e-6) * P0)
        try:
            Rn = np.linalg.cholesky(Mnum + 1e-9 * np.eye(n))
        except np.linalg.LinAlgError:
            Rn = np.eye(n) * 1e-3
        x0 += [Rn[i, j] for i, j in tril]
        Rs.append(Rv)
        E = Mk - R @ R.T
        g += [E[i, j] for i, j in tril]
        lbg += [0.0] * len(tril)
        ubg += [0.0] * len(tril)
    g.append(ca.trace(P))
    lbg.append(1.0)
    ubg.append(1.0)
    x = ca.vertcat(Lv, kap, *Rs)
    try:
        solver = ca.nlpsol("cert", "ipopt", {"x": x, "f": -kap, "g": ca.vertcat(*g)},
                           {"ipopt.print_level": 0, "print_time": False,
                            "ipopt.max_iter": 300, "ipopt.sb": "yes"})
        sol = solver(x0=x0, lbg=lbg, ubg=ubg)
    except RuntimeError:
        return None, None
    xs = np.asarray(sol["x"]).ravel()
    Ln = np.zeros((n, n))
    for v, (i, j) in enumerate(tril):
        Ln[i, j] = xs[v]
    Pn = Ln @ Ln.T
    if not np.all(np.linalg.eigvalsh(Pn) > 1e-12):
        return None, None
    return Pn / np.trace(Pn), float(xs[len(tril)])


def prove_certificate(system, cert: Certificate, lo, hi, U, *, max_boxes=20000,
                      max_depth=14) -> Certificate:
    """Prove JᵀP + PJ ⪯ −2κP on all of [lo, hi] × U by interval subdivision (see module doc)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = system.n
    J_fn = system.jacobian_function()
    P, kap = cert.P, cert.kappa
    if not kap > 0:
        cert.proven = False
        cert.reason = f"the best rate found is κ = {kap:.4g} <= 0: no contraction certificate"
        return cert
    checked = 0
    for u in np.atleast_2d(U):
        stack = [(lo.copy(), hi.copy(), 0)]
        while stack:
            batch = stack[-256:]
            del stack[-256:]
            BL = np.array([b[0] for b in batch])
            BH = np.array([b[1] for b in batch])
            Uu = np.repeat(u[None], len(batch), 0)
            enc = interval_eval(J_fn, [(BL, BH), (Uu, Uu)])[0]
            checked += len(batch)
            for k, (blo, bhi, depth) in enumerate(batch):
                Jlo = enc.lo[k].reshape(n, n).T
                Jhi = enc.hi[k].reshape(n, n).T
                if np.all(np.isfinite(Jlo)) and np.all(np.isfinite(Jhi)) and \
                        measure_bound(P, Jlo, Jhi) <= -kap:
                    continue
                c = (blo + bhi) / 2
                Jc = np.asarray(J_fn(c, u)).reshape(n, n).T
                if point_measure(P, Jc) > -kap * (1 - 1e-9):
                    cert.proven = False
                    cert.boxes_checked = checked
                    cert.counterexample = {"x": c.tolist(), "u": u.tolist(),
                                           "measure": point_measure(P, Jc), "needed": -kap}
                    cert.reason = "the inequality fails at a point"
                    return cert
                if depth >= max_depth or checked > max_boxes:
                    cert.proven = False
                    cert.boxes_checked = checked
                    cert.reason = (f"not proven within {max_boxes} boxes / depth {max_depth} "
                                   "(no counterexample found either)")
                    return cert
                w = int(np.argmax((bhi - blo) / np.maximum(hi - lo, 1e-300)))
                mid = (blo[w] + bhi[w]) / 2
                a_hi, b_lo = bhi.copy(), blo.copy()
                a_hi[w] = mid
                b_lo[w] = mid
                stack.append((blo, a_hi, depth + 1))
                stack.append((b_lo, bhi, depth + 1))
    cert.proven = True
    cert.boxes_checked = checked
    cert.reason = "proven on every sub-box by interval enclosures"
    return cert


def theorem1(cert: Certificate, epsilon, tau, Lambda, regions) -> dict:
    """Condition (12) per region: β(ε, τ) + ‖Λ‖η_i + ‖Λ‖μ_i/2 ≤ ε, with margins.

    ``regions``: iterable of (mu_i, eta_i).
    """
    L = float(np.linalg.norm(np.asarray(Lambda, float)))
    b = cert.beta(epsilon, tau)
    margins = [epsilon - (b + L * eta + L * mu / 2) for mu, eta in regions]
    failing = [i for i, m in enumerate(margins) if m < 0]
    return {"holds": bool(cert.proven and not failing), "beta": b, "margin_min": min(margins),
            "failing_regions": failing[:50], "regions": len(margins)}


def theorem2(cert: Certificate, epsilon, tau, Lambda, mu0, eta0, omega_in, omega_out) -> dict:
    """Condition (18): the largest number of net expansions it admits (None: unbounded)."""
    L = float(np.linalg.norm(np.asarray(Lambda, float)))
    b = cert.beta(epsilon, tau)
    base = L * eta0 + L * mu0 / 2
    room = epsilon - b
    if room < base:
        return {"holds": False, "beta": b, "margin": room - base, "max_expansions": -1}
    if omega_out <= 1:
        return {"holds": bool(cert.proven), "beta": b, "margin": room - base,
                "max_expansions": None}
    k = int(math.floor(math.log(room / base) / math.log(omega_out) + 1e-12))
    return {"holds": bool(cert.proven), "beta": b, "margin": room - base, "max_expansions": k,
            "omega_in": omega_in}
