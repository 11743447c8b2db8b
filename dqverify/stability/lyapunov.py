"""δ-GAS certificates and the conditions of Theorems 1 and 2.

A quadratic incremental Lyapunov function V(x₁, x₂) = (x₁ − x₂)ᵀ P (x₁ − x₂)
with rate κ > 0 certifies δ-GAS on a convex set X for the inputs U when

    Jᵀ P + P J ⪯ −2κ P     for all x ∈ X, u ∈ U   (J = ∂f/∂x (x, u)),

i.e. the P-weighted matrix measure μ_P(J) = λ_max(sym(T J T⁻¹)) ≤ −κ with
T = P^{1/2}. Along the segment between two states d/dt V ≤ −2κ V, hence
‖x₁(t) − x₂(t)‖ ≤ β(r, t) = sqrt(λ_max(P)/λ_min(P)) e^{−κt} r while both stay
in X.

* :func:`certify` is the counterexample-guided search and proof used by the pipeline
  (quadratic and weighted ∞-norm metrics, :func:`best_rate`: the largest rate the interval
  proof establishes within its budget); the two functions below are its older single-shot
  form, kept as a library API;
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

from ..checks.results import Record, optional
from ..systems.interval import interval_eval

__all__ = ["Certificate", "Theorem1Check", "Theorem2Check", "find_certificate", "prove_certificate", "measure_bound",
           "theorem1", "theorem2", "lyapunov_equation", "certify", "Quadratic", "WeightedInf",
           "best_rate", "DEFAULT_MAX_BOXES", "DEFAULT_MAX_DEPTH"]

#: default budget of the interval proof: boxes evaluated per proof run, and subdivision depth
DEFAULT_MAX_BOXES = 20_000
DEFAULT_MAX_DEPTH = 30


@dataclass
class Certificate:
    """A contraction certificate: the metric (``"quadratic"``: V = (x₁−x₂)ᵀP(x₁−x₂);
    ``"weighted_inf"``: ‖D⁻¹(x₁−x₂)‖∞ = max_i |x₁ᵢ − x₂ᵢ| / d_i with d = ``weights``, whose
    measure is max_i (J_ii + Σ_{j≠i} |J_ij| d_j / d_i)) and the rate κ.

    ``kappa`` is the rate the interval proof established (``proven``) or, when nothing was
    proven, the best rate found; ``sampled_kappa`` the rate on the samples for the same
    metric (an upper bound of what any proof can give: the gap shows how tight the proof is).
    """

    P: np.ndarray
    kappa: float
    proven: bool = False
    boxes_checked: int = 0
    counterexample: dict | None = None
    reason: str = ""
    samples: int = 0
    extra: dict = field(default_factory=dict)
    metric: str = "quadratic"
    weights: np.ndarray | None = None
    sampled_kappa: float | None = None
    source: str = "searched"
    rounds: int = 0

    @property
    def gain(self) -> float:
        """G with ‖x₁(t) − x₂(t)‖₂ ≤ G e^{−κt} ‖x₁(0) − x₂(0)‖₂: sqrt(λmax/λmin) of P, or
        sqrt(n)·max(D)/min(D) for the weighted ∞-norm."""
        if self.metric == "weighted_inf":
            d = np.asarray(self.weights, float)
            return float(math.sqrt(len(d)) * d.max() / d.min())
        w = np.linalg.eigvalsh(self.P)
        return float(math.sqrt(w.max() / w.min()))

    def beta(self, r, t) -> float:
        """β(r, t) = sqrt(λmax/λmin) e^{−κ t} r."""
        return self.gain * math.exp(-self.kappa * t) * r

    def to_dict(self) -> dict:
        return {"metric": self.metric, "source": self.source,
                "P": None if self.P is None else np.asarray(self.P).tolist(),
                "weights": None if self.weights is None else np.asarray(self.weights).tolist(),
                "kappa": self.kappa, "sampled_kappa": self.sampled_kappa,
                "proven": self.proven, "gain": self.gain, "boxes_checked": self.boxes_checked,
                "samples": self.samples, "rounds": self.rounds,
                "counterexample": self.counterexample, "reason": self.reason}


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
    cands = _quadratic_candidates(Js, tau, refine=refine)

    def kappa_of(P):
        return -float(batch_measure(P, Js).max())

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


@dataclass(frozen=True)
class Theorem1Check(Record):
    """Condition (12) of Theorem 1 over the regions: whether it was ``checked`` (not without a
    proven certificate: then ``reason``), whether it ``holds``, β(ε, τ), the smallest margin
    (``quantity``) and its region, the failing regions (first 50) and their number."""

    checked: bool
    holds: bool
    reason: str | None = optional()
    beta: float | None = optional()
    margin_min: float | None = optional()
    worst_region: int | None = optional()
    failing_regions: list | None = optional()
    regions: int | None = optional()
    quantity: str | None = optional()


@dataclass(frozen=True)
class Theorem2Check(Record):
    """Condition (18) of Theorem 2: whether it was ``checked`` (else ``reason``) and
    ``holds``, β(ε, τ), the ``margin`` of the first region and the largest number of net
    expansions it admits (``max_expansions``: None unbounded, -1 none)."""

    checked: bool
    holds: bool
    reason: str | None = None
    beta: float | None = None
    margin: float | None = None
    max_expansions: int | None = None
    omega_in: float | None = None
    quantity: str | None = None

    def to_dict(self) -> dict:
        if not self.checked:
            return {"checked": False, "holds": self.holds, "reason": self.reason}
        out = {"checked": True, "holds": self.holds, "beta": self.beta, "margin": self.margin,
               "max_expansions": self.max_expansions}
        if self.omega_in is not None:
            out["omega_in"] = self.omega_in
        out["quantity"] = self.quantity
        return out


def theorem1(cert: Certificate, epsilon, tau, Lambda, regions) -> Theorem1Check:
    """Condition (12) per region: β(ε, τ) + ‖Λ‖η_i + ‖Λ‖μ_i/2 ≤ ε, with margins.

    ``regions``: iterable of (mu_i, eta_i).
    """
    L = float(np.linalg.norm(np.asarray(Lambda, float)))
    b = cert.beta(epsilon, tau)
    margins = [epsilon - (b + L * eta + L * mu / 2) for mu, eta in regions]
    failing = [i for i, m in enumerate(margins) if m < 0]
    k = int(np.argmin(margins))
    return Theorem1Check(checked=True, holds=bool(cert.proven and not failing), beta=b,
                         margin_min=min(margins), worst_region=k,
                         failing_regions=failing[:50], regions=len(margins),
                         quantity="ε − (β(ε,τ) + ‖Λ‖η_i + ‖Λ‖μ_i/2)")


def theorem2(cert: Certificate, epsilon, tau, Lambda, mu0, eta0, omega_in,
             omega_out) -> Theorem2Check:
    """Condition (18): the largest number of net expansions it admits (None: unbounded)."""
    L = float(np.linalg.norm(np.asarray(Lambda, float)))
    b = cert.beta(epsilon, tau)
    base = L * eta0 + L * mu0 / 2
    room = epsilon - b
    q = "ε − β(ε,τ) − (‖Λ‖η₀ + ‖Λ‖μ₀/2)"
    if room < base:
        return Theorem2Check(True, False, beta=b, margin=room - base, max_expansions=-1,
                             quantity=q)
    if omega_out <= 1:
        return Theorem2Check(True, bool(cert.proven), beta=b, margin=room - base,
                             max_expansions=None, quantity=q)
    k = int(math.floor(math.log(room / base) / math.log(omega_out) + 1e-12))
    return Theorem2Check(True, bool(cert.proven), beta=b, margin=room - base, max_expansions=k,
                         omega_in=omega_in, quantity=q)


# ------------------------------------------------------------------ metrics and CEGIS
class Quadratic:
    """μ_P(J) = λ_max(sym(T J T⁻¹)), T = P^{1/2}: the rate of V = (x₁−x₂)ᵀP(x₁−x₂)."""

    name = "quadratic"

    def __init__(self, P):
        self.P = np.asarray(P, float)
        self.T, self.Ti = _sqrtm(self.P)

    def point(self, Js) -> np.ndarray:
        A = self.T @ Js @ self.Ti
        return np.linalg.eigvalsh((A + np.swapaxes(A, 1, 2)) / 2)[:, -1]

    def bound(self, Jlo, Jhi) -> np.ndarray:
        """Upper bounds of μ_P over the interval matrices [Jlo_k, Jhi_k] (see
        :func:`measure_bound`, batched)."""
        Jc = (Jlo + Jhi) / 2
        dJ = (Jhi - Jlo) / 2 + np.abs(Jc) * 1e-15
        A = self.T @ Jc @ self.Ti
        lam = np.linalg.eigvalsh((A + np.swapaxes(A, 1, 2)) / 2)[:, -1]
        spread = np.linalg.norm(np.abs(self.T) @ dJ @ np.abs(self.Ti), 2, axis=(1, 2))
        err = 1e-9 * (1 + np.abs(A).max(axis=(1, 2)) + spread)
        return lam + spread + err

    def norm_point(self, Js) -> np.ndarray:
        """‖T J T⁻¹‖₂ (the factor of V^{1/2} in one step of a map with Jacobian J)."""
        return np.linalg.norm(self.T @ Js @ self.Ti, 2, axis=(1, 2))

    def norm_bound(self, Jlo, Jhi) -> np.ndarray:
        """Upper bounds of ‖T J T⁻¹‖₂ over [Jlo_k, Jhi_k]: ‖T Jc T⁻¹‖₂ + ‖|T| ΔJ |T⁻¹|‖₂ (the
        triangle inequality, and the spectral norm is monotone on nonnegative matrices)."""
        Jc = (Jlo + Jhi) / 2
        dJ = (Jhi - Jlo) / 2 + np.abs(Jc) * 1e-15
        A = self.T @ Jc @ self.Ti
        spread = np.linalg.norm(np.abs(self.T) @ dJ @ np.abs(self.Ti), 2, axis=(1, 2))
        base = np.linalg.norm(A, 2, axis=(1, 2))
        return base + spread + 1e-9 * (1 + np.abs(A).max(axis=(1, 2)) + spread)

    def certificate(self, kappa, **kw) -> Certificate:
        return Certificate(self.P, kappa, metric="quadratic", **kw)


class WeightedInf:
    """The weighted ∞-norm ‖D⁻¹ x‖∞ = max_i |x_i| / d_i, D = diag(d):
    μ(J) = max_i (J_ii + Σ_{j≠i} |J_ij| d_j/d_i) (the matrix measure of D⁻¹ J D for ‖·‖∞). Over an interval matrix the bound takes the
    upper end of each diagonal entry and the largest magnitude of each off-diagonal one, which
    is exact for the enclosure; the sum is rounded up by a relative margin."""

    name = "weighted_inf"

    def __init__(self, d):
        self.d = np.asarray(d, float)
        self.R = self.d[None, :] / self.d[:, None]  # d_j / d_i
        self.off = ~np.eye(len(self.d), dtype=bool)

    def point(self, Js) -> np.ndarray:
        diag = np.diagonal(Js, axis1=1, axis2=2)
        off = (np.abs(Js) * self.R * self.off).sum(axis=2)
        return (diag + off).max(axis=1)

    def bound(self, Jlo, Jhi) -> np.ndarray:
        diag = np.diagonal(Jhi, axis1=1, axis2=2)
        mag = np.maximum(np.abs(Jlo), np.abs(Jhi))
        off = (mag * self.R * self.off).sum(axis=2)
        tot = diag + off
        err = 1e-12 * (1 + np.abs(diag) + off) * len(self.d)
        return (tot + err).max(axis=1)

    def norm_point(self, Js) -> np.ndarray:
        """‖D J D⁻¹‖∞ = max_i Σ_j |J_ij| d_j/d_i."""
        return (np.abs(Js) * self.R).sum(axis=2).max(axis=1)

    def norm_bound(self, Jlo, Jhi) -> np.ndarray:
        mag = np.maximum(np.abs(Jlo), np.abs(Jhi))
        tot = (mag * self.R).sum(axis=2)
        return (tot * (1 + 1e-12 * len(self.d)) + 1e-300).max(axis=1)

    def certificate(self, kappa, **kw) -> Certificate:
        return Certificate(None, kappa, metric="weighted_inf", weights=self.d, **kw)


class MapMetric:
    """The contraction of a map x⁺ = f(x, u) in a base metric (:class:`Quadratic` or
    :class:`WeightedInf`): along the segment between two states in a convex X,
    ‖T(f(x₁) − f(x₂))‖ ≤ sup ‖T J T⁻¹‖ ‖T(x₁ − x₂)‖, so one step of length τ contracts by the
    induced norm ρ and the rate is κ = −ln(ρ)/τ (β(r, t) = G e^{−κt} r at t = kτ). ``point``
    and ``bound`` return −κ like the matrix measures of the flow metrics."""

    def __init__(self, base, tau):
        self.base, self.tau, self.name = base, float(tau), base.name

    def point(self, Js) -> np.ndarray:
        return np.log(np.maximum(self.base.norm_point(Js), 1e-300)) / self.tau

    def bound(self, Jlo, Jhi) -> np.ndarray:
        return np.log(np.maximum(self.base.norm_bound(Jlo, Jhi), 1e-300)) / self.tau

    def certificate(self, kappa, **kw) -> Certificate:
        return self.base.certificate(kappa, **kw)


def perron_weights(Js, absolute=False) -> np.ndarray | None:
    """Weights d for :class:`WeightedInf` from the samples: the Metzler majorant M (diagonal
    J_ii, off-diagonal |J_ij|, largest over the samples) and d its right Perron vector, with
    which max_i (M d)_i / d_i is M's spectral abscissa, the best any weights give for M.
    ``absolute`` (maps): M = max |J| entrywise, whose Perron root bounds the induced norm."""
    n = Js.shape[1]
    M = np.abs(Js).max(axis=0)
    if not absolute:
        M[np.diag_indices(n)] = np.diagonal(Js, axis1=1, axis2=2).max(axis=0)
    shift = np.abs(M).max() + 1.0
    w, V = np.linalg.eig(M + shift * np.eye(n))  # nonnegative matrix: Perron root is real, largest
    k = int(np.argmax(w.real))
    d = np.abs(V[:, k].real)
    if not np.all(np.isfinite(d)) or d.min() <= 1e-9 * max(d.max(), 1e-300):
        return None
    return d / d.max()


@dataclass
class _Leaf:
    bound: float
    lo: np.ndarray
    hi: np.ndarray
    u: int
    depth: int


def best_rate(system, metric, lo, hi, U, *, max_boxes=DEFAULT_MAX_BOXES,
              max_depth=DEFAULT_MAX_DEPTH, target=None, tol=0.01, batch=64) -> dict:
    """The largest rate κ the interval proof establishes for ``metric`` on [lo, hi] × U
    within the budget: best-first subdivision that always splits the boxes with the worst
    bound, κ = −(largest bound over the leaves).

    Every evaluated box also gives its centre's exact measure: the largest of these bounds
    the achievable rate from above (``upper``), and its point is the worst point found
    (``worst``: the counterexample when ``upper`` ≤ 0, or the sample fed back by the CEGIS
    loop). Stops when the budget is spent, the depth limit is reached on a worst box, the
    proven rate is within ``tol`` (relative) of ``upper``, or the proven rate reaches
    ``target``.
    """
    import heapq
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = system.n
    J_fn = system.jacobian_function()
    U = np.atleast_2d(np.asarray(U, float))
    heap = []
    counter = 0
    evaluated = 0
    worst = {"measure": -math.inf, "x": None, "u": None}
    width = np.maximum(hi - lo, 1e-300)

    def evaluate(boxes):
        nonlocal evaluated, counter
        BL = np.array([b[0] for b in boxes])
        BH = np.array([b[1] for b in boxes])
        UU = U[[b[2] for b in boxes]]
        with np.errstate(all="ignore"):
            enc = interval_eval(J_fn, [(BL, BH), (UU, UU)])[0]
            Jlo = enc.lo.reshape(len(boxes), n, n).transpose(0, 2, 1)
            Jhi = enc.hi.reshape(len(boxes), n, n).transpose(0, 2, 1)
            finite = np.all(np.isfinite(Jlo) & np.isfinite(Jhi), axis=(1, 2))
            bd = np.full(len(boxes), math.inf)
            if finite.any():
                bd[finite] = metric.bound(Jlo[finite], Jhi[finite])
            C = (BL + BH) / 2
            Jc = np.asarray(J_fn.map(len(boxes))(C.T, UU.T)).T.reshape(len(boxes), n, n)
            Jc = Jc.transpose(0, 2, 1)
            ok = np.all(np.isfinite(Jc), axis=(1, 2))
            pm = np.full(len(boxes), -math.inf)
            if ok.any():
                pm[ok] = metric.point(Jc[ok])
        evaluated += len(boxes)
        k = int(np.argmax(pm))
        if pm[k] > worst["measure"]:
            worst.update(measure=float(pm[k]), x=C[k].tolist(), u=UU[k].tolist())
        for (blo, bhi, ui, dep), b in zip(boxes, bd):
            counter += 1
            heapq.heappush(heap, (-float(b), counter, _Leaf(float(b), blo, bhi, ui, dep)))

    roots = [(lo.copy(), hi.copy(), k, 0) for k in range(len(U))]
    for a in range(0, len(roots), 256):
        evaluate(roots[a:a + 256])
    reason = "budget"
    while True:
        top = heap[0][2]
        proven, upper = -top.bound, -worst["measure"]
        if target is not None and proven >= target:
            reason = "target"
            break
        if proven >= upper - tol * abs(upper):
            reason = "tight"
            break
        if evaluated + 2 >= max_boxes:
            break
        if top.depth >= max_depth:
            reason = "depth"
            break
        kids = []
        while heap and len(kids) < 2 * batch and evaluated + len(kids) + 2 <= max_boxes:
            leaf = heap[0][2]
            if leaf.depth >= max_depth:
                break
            heapq.heappop(heap)
            w = int(np.argmax((leaf.hi - leaf.lo) / width))
            mid = (leaf.lo[w] + leaf.hi[w]) / 2
            a_hi, b_lo = leaf.hi.copy(), leaf.lo.copy()
            a_hi[w] = mid
            b_lo[w] = mid
            kids.append((leaf.lo, a_hi, leaf.u, leaf.depth + 1))
            kids.append((b_lo, leaf.hi, leaf.u, leaf.depth + 1))
        if not kids:
            reason = "depth"
            break
        evaluate(kids)
    proven = -heap[0][2].bound
    return {"kappa": float(proven), "upper": float(-worst["measure"]), "worst": worst,
            "boxes": evaluated, "stop": reason}


def _map_candidates(Js, tau):
    """Quadratic metrics for a map from the samples: P = I, solutions of the discrete Lyapunov
    equation Aᵀ P A − P = −I for the mean and the worst sampled Jacobian (when stable), and the
    Perron diagonal scalings of |J|."""
    n = Js.shape[1]
    cands = [np.eye(n)]
    worst = Js[np.argmax(Quadratic(np.eye(n)).norm_point(Js))]
    for A in [Js.mean(axis=0), worst]:
        if np.max(np.abs(np.linalg.eigvals(A))) < 1:
            K = np.eye(n * n) - np.kron(A.T, A.T)
            try:
                P = np.linalg.solve(K, np.eye(n).ravel()).reshape(n, n)
                P = (P + P.T) / 2
                if np.all(np.linalg.eigvalsh(P) > 0):
                    cands.append(P / np.trace(P))
            except np.linalg.LinAlgError:
                pass
    d = perron_weights(Js, absolute=True)
    if d is not None:
        cands += [np.diag(d ** -2) / np.sum(d ** -2), np.diag(d ** 2) / np.sum(d ** 2)]
    return cands


def _quadratic_candidates(Js, tau, refine=True):
    """Quadratic metrics from the samples: P = I, Lyapunov solutions of the mean and the worst
    sampled Jacobian, Perron diagonal scalings, a diagonal pattern search and (``refine``) the
    ipopt refinement from the best of these."""
    n = Js.shape[1]
    cands = [np.eye(n)]
    for A in [Js.mean(axis=0), Js[np.argmax(Quadratic(np.eye(n)).point(Js))]]:
        try:
            P = lyapunov_equation(A)
            if np.all(np.linalg.eigvalsh(P) > 0):
                cands.append(P / np.trace(P))
        except np.linalg.LinAlgError:
            pass

    def kappa_of(P):
        return -float(Quadratic(P).point(Js).max())
    d = perron_weights(Js)
    if d is not None:
        cands += [np.diag(d ** 2) / np.sum(d ** 2), np.diag(d ** -2) / np.sum(d ** -2)]
    cands.append(_diagonal_search(Js, max(cands, key=kappa_of)))
    if refine and n <= 6:
        P0 = max(cands, key=kappa_of)
        P2, _ = _refine(P0, kappa_of(P0), Js)
        if P2 is not None:
            cands.append(P2)
    return cands


def _diagonal_search(Js, P0, iters=300):
    """A pattern search over diagonal scalings T = diag(e^s) applied to P0 (P = T P0 T):
    maximizes the sampled rate; derivative-free, a few hundred batched evaluations. Robust
    where the ipopt refinement does not converge (it then starts from here)."""
    n = Js.shape[1]
    T0, _ = _sqrtm(P0)

    def kap(sv):
        T = np.diag(np.exp(sv))
        P = T @ P0 @ T
        return -float(Quadratic(P).point(Js).max())
    sv = np.zeros(n)
    best = kap(sv)
    step = 1.0
    for _ in range(iters):
        improved = False
        for k in range(n):
            for sgn in (1.0, -1.0):
                t = sv.copy()
                t[k] += sgn * step
                v = kap(t)
                if v > best + 1e-12:
                    sv, best, improved = t, v, True
        if not improved:
            step /= 2
            if step < 1e-3:
                break
    T = np.diag(np.exp(sv))
    P = T @ P0 @ T
    return P / np.trace(P)


def _score(cert_kappa, gain, tau):
    """Candidates are compared by κ, or with a sampling period by the one-step factor
    gain·e^{−κτ} of Theorems 1–2 (smaller is better)."""
    if tau is None:
        return cert_kappa
    if not cert_kappa > 0:
        return -math.inf
    return -(gain * math.exp(-cert_kappa * tau))


def certify(system, lo, hi, U, *, tau=None, metric="auto", P=None, weights=None, kappa=None,
            max_boxes=DEFAULT_MAX_BOXES, max_depth=DEFAULT_MAX_DEPTH, rounds=4,
            samples_per_dim=5) -> Certificate:
    """Find and prove a contraction certificate on [lo, hi] × U (counterexample-guided).

    ``metric``: ``"quadratic"``, ``"weighted_inf"`` or ``"auto"`` (both; the better proven one
    is kept: larger κ, or with ``tau`` the smaller one-step factor). ``P`` / ``weights``: a
    user's metric, checked by the same proof and never trusted; ``kappa``: a user's rate, which
    the proof must then establish (else the certificate is refused with the rate it reached).

    Each round proposes metrics from the samples (for quadratic P: Lyapunov equations and the
    ipopt refinement; for the ∞-norm: the Perron weights of the samples' Metzler majorant),
    proves the largest rate it can for each (:func:`best_rate`, best-first subdivision within
    the budget), and adds the worst point each proof found to the samples; it stops when the
    proven rate is within 1% of the sampled one or after ``rounds`` rounds. The result is the
    largest κ the interval proof established (κ backed off from the sampled optimum by what the
    proof could show), with the sampled rate beside it; a system refused has its best rate and
    a counterexample point where the inequality fails for the metric, when one was found.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = system.n
    U = np.atleast_2d(np.asarray(U, float))
    data = _jacobian_samples(system, lo, hi, U, samples_per_dim)
    Js = np.concatenate([d[2] for d in data])
    Js = Js[np.all(np.isfinite(Js.reshape(len(Js), -1)), axis=1)]
    J_fn = system.jacobian_function()
    user = P is not None or weights is not None
    best, best_score, total, rnd = None, -math.inf, 0, 0
    tried_worst = []
    for rnd in range(1, (1 if user else rounds) + 1):
        metrics = []
        if P is not None:
            metrics.append(Quadratic(P))
        elif weights is not None:
            metrics.append(WeightedInf(weights))
        else:
            if metric in ("auto", "quadratic"):
                metrics += [Quadratic(c) for c in (_map_candidates(Js, tau) if system.discrete
                                                    else _quadratic_candidates(Js, tau))]
            if metric in ("auto", "weighted_inf"):
                d = perron_weights(Js, absolute=system.discrete)
                metrics += [WeightedInf(d)] if d is not None else []
                metrics.append(WeightedInf(np.ones(n)))
        if system.discrete:  # the induced norm of one step, not the matrix measure of a flow
            metrics = [MapMetric(m, 1.0 if tau is None else tau) for m in metrics]
        # prove only the most promising candidate of each kind (by the sampled rate)
        chosen = {}
        for m in metrics:
            k_s = -float(m.point(Js).max())
            g = m.certificate(1.0).gain
            sc = _score(k_s, g, tau)
            if m.name not in chosen or sc > chosen[m.name][0]:
                chosen[m.name] = (sc, k_s, m)
        new_pts = []
        for sc, k_s, m in chosen.values():
            r = best_rate(system, m, lo, hi, U, max_boxes=max_boxes, max_depth=max_depth,
                          target=kappa)
            total += r["boxes"]
            cert = m.certificate(r["kappa"], boxes_checked=r["boxes"], samples=len(Js),
                                 sampled_kappa=min(k_s, r["upper"]),
                                 source="user" if user else "searched")
            cert.extra = {"stop": r["stop"]}
            gain = cert.gain
            s = _score(r["kappa"], gain, tau)
            if best is None or s > best_score or (s == best_score and r["kappa"] > best.kappa):
                best, best_score = cert, s
                best.extra["worst"] = r["worst"]
            if r["worst"]["x"] is not None and r["worst"]["measure"] > -k_s:
                new_pts.append(r["worst"])  # a point the samples missed: feed it back
        if best.kappa > 0 and best.sampled_kappa is not None and \
                best.kappa >= 0.99 * best.sampled_kappa:
            break
        if not new_pts:
            break
        for w in new_pts:
            Jw = np.asarray(J_fn(np.asarray(w["x"]), np.asarray(w["u"]))).reshape(n, n).T
            if np.all(np.isfinite(Jw)):
                Js = np.concatenate([Js, Jw[None]])
                tried_worst.append(w)
    best.rounds = rnd
    best.boxes_checked = total
    worst = best.extra.get("worst") or {}
    if kappa is not None:
        if best.kappa >= kappa:
            best.kappa, best.proven = float(kappa), True
            best.reason = (f"the given rate κ = {kappa:.6g} is proven for the given metric on every "
                           "sub-box by interval enclosures")
        else:
            best.proven = False
            best.reason = (f"the given rate κ = {kappa:.6g} is not proven: the interval proof "
                           f"reached κ = {best.kappa:.6g} within {max_boxes} boxes")
            if worst.get("x") is not None and worst["measure"] > -kappa:
                best.counterexample = {"x": worst["x"], "u": worst["u"],
                                       "measure": worst["measure"], "needed": -kappa}
                best.reason += (f"; at x = {np.round(worst['x'], 6).tolist()} the measure is "
                                f"{worst['measure']:.6g} > −κ")
        return best
    if best.kappa > 0:
        best.proven = True
        best.reason = (f"proven by interval enclosures on every sub-box ({best.metric} metric): "
                       f"κ = {best.kappa:.6g}, sampled optimum {best.sampled_kappa:.6g}")
    else:
        best.proven = False
        if worst.get("x") is not None and worst["measure"] >= 0:
            best.counterexample = {"x": worst["x"], "u": worst["u"],
                                   "measure": worst["measure"], "needed": "< 0"}
            best.reason = (f"no contraction: at x = {np.round(worst['x'], 6).tolist()}, "
                           f"u = {worst['u']} the {best.metric} measure of the Jacobian is "
                           f"{worst['measure']:.4g} >= 0 (best proven κ {best.kappa:.4g})")
        else:
            best.reason = (f"no positive rate proven within {max_boxes} boxes / depth "
                           f"{max_depth} (best bound κ = {best.kappa:.4g}, sampled "
                           f"{best.sampled_kappa:.4g})")
    return best
