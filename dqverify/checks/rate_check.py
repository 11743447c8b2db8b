"""A proven δ-GAS certificate is re-checked at sampled points before it is used.

The certificate's rate κ comes out of an interval proof (:mod:`dqverify.stability.lyapunov`);
Theorems 1–2 and the bisimulation semantics rest on it. :func:`sample_rate` evaluates the
Jacobian numerically (casadi, no interval arithmetic) at seeded random points of the state box
and the box's corners, for every input (at most ``max_inputs`` of them, evenly spread), and
computes the matrix measure of the certificate's metric with its own formulas:

* quadratic V = (x₁−x₂)ᵀP(x₁−x₂): μ_P(J) = λ_max(sym(Lᵀ J L⁻ᵀ)) with P = L Lᵀ (Cholesky, where
  the proof uses the symmetric square root);
* weighted ∞-norm max_i |x₁ᵢ − x₂ᵢ| / d_i (d the certificate's weights, the right Perron
  vector the search uses): μ(J) = max_i (J_ii + Σ_{j≠i} |J_ij| d_j / d_i).

For a discrete-time system x⁺ = f(x, u) the rate is that of one step: −ln of the induced norm
(the spectral norm of Lᵀ J L⁻ᵀ; the row sums max_i Σ_j |J_ij| d_j / d_i) divided by τ.

A point where μ > −κ refutes the certificate: :class:`~dqverify.errors.SoundnessAlarm`
(exit 3) with the point. Like every sampling it can only refute.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["sample_rate"]


def _measures(cert, Js, tau=None) -> np.ndarray:
    """−(rate) at each Jacobian: the matrix measure of the flow, or (``tau``: a map's step)
    ln(induced norm)/τ."""
    if cert.metric == "weighted_inf":
        d = np.asarray(cert.weights, float)
        R = np.abs(Js) * (d[None, None, :] / d[None, :, None])  # |J_ij| d_j / d_i
        if tau is not None:
            return np.log(np.maximum(R.sum(axis=2).max(axis=1), 1e-300)) / tau
        diag = np.einsum("kii->ki", Js)
        return (diag + R.sum(axis=2) - np.einsum("kii->ki", R)).max(axis=1)
    L = np.linalg.cholesky(np.asarray(cert.P, float))
    A = L.T @ Js @ np.linalg.inv(L.T)
    if tau is not None:
        return np.log(np.maximum(np.linalg.svd(A, compute_uv=False)[:, 0], 1e-300)) / tau
    return np.linalg.eigvalsh((A + np.swapaxes(A, 1, 2)) / 2)[:, -1]


def sample_rate(system, cert, lo, hi, U, *, points=512, max_inputs=64, seed=12345,
                tau=1.0) -> dict:
    """``{"points", "worst", "holds", "counterexample"}``: the largest measure found against
    −κ (see the module docstring)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = len(lo)
    X = lo + rng.random((points, n)) * (hi - lo)
    if n <= 10:
        X = np.vstack([X, np.array(list(itertools.product(*zip(lo, hi))))])
    U = np.atleast_2d(np.asarray(U, float))
    if len(U) > max_inputs:
        U = U[np.linspace(0, len(U) - 1, max_inputs).round().astype(int)]
    J_fn = system.jacobian_function().map(len(X))
    worst, ce = -np.inf, None
    for u in U:
        with np.errstate(all="ignore"):
            Js = np.asarray(J_fn(X.T, np.repeat(u[None], len(X), 0).T)).T
        Js = Js.reshape(len(X), n, n).transpose(0, 2, 1)
        ok = np.isfinite(Js).all(axis=(1, 2))
        if not ok.any():
            continue
        m = _measures(cert, Js[ok], tau if system.discrete else None)
        k = int(np.argmax(m))
        if m[k] > worst:
            worst = float(m[k])
            ce = {"x": X[ok][k].tolist(), "u": u.tolist(), "measure": worst}
    tol = 1e-9 * (1.0 + abs(cert.kappa))
    holds = bool(worst <= -cert.kappa + tol)
    return {"points": int(len(X) * len(U)), "worst": worst, "holds": holds,
            "counterexample": None if holds else ce}
