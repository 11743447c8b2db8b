"""Static quantizers q and the zoom quantizer Q_μ(z) = μ q(z/μ) (Section IV-A).

A static quantizer q: Rⁿ → 𝒬 (finite) is admissible for the theory when it
has a range M, an error bound Λ and a dead zone Λ₀ with M > Λ > 0, Λ₀ > 0 and

(i)   ‖z‖ ≤ M  ⇒ ‖q(z) − z‖ ≤ Λ          (bounded error without saturation)
(ii)  ‖z‖ > M  ⇒ ‖q(z)‖ > M − Λ          (saturation is detectable)
(iii) ‖z‖ ≤ Λ₀ ⇒ q(z) = 0                 (small signals are quantized to 0)

dqverify works with boxes, so the norm is taken per dimension (the
∞-norm of each coordinate, with a vector Λ = (Λ_1, …, Λ_n)): condition (i)
holds for the vector quantizer when it holds in every coordinate. This is
why the lattices here have spacing Λ_l μ per coordinate and no factor 1/√n:
the paper's √n makes Euclidean balls of radius Λμ/2 cover the region; with
the ∞-norm the boxes ±Λ_l μ/2 around the lattice points tile it exactly
(`docs/dynamic.md`).

:class:`UniformQuantizer` is eq. (6): q_l(z) = k Λ_l for
(k − 0.5)Λ_l ≤ z < (k + 0.5)Λ_l, k ∈ {−M, …, M}, saturated at ±M Λ_l; its
range is M Λ_l and its error bound Λ_l (the rounding error is at most
Λ_l/2), its dead zone any Λ₀ < Λ_l/2. :func:`check_conditions` checks
(i)–(iii) for any quantizer (exactly at the interval ends and on samples)
and raises :class:`~dqverify.errors.InvalidQuantizer` naming the violated
condition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import InvalidQuantizer

__all__ = ["Quantizer", "UniformQuantizer", "ZoomQuantizer", "check_conditions"]


@runtime_checkable
class Quantizer(Protocol):
    """A static quantizer with the parameters of Section IV-A.

    ``range`` (M), ``error`` (Λ) and ``dead_zone`` (Λ₀) are arrays of
    length n (one entry per coordinate); ``__call__(Z)`` maps rows of Z
    (P×n) to quantized rows; ``levels(l)`` lists coordinate l's values in
    increasing order. A quantizer that is to drive an abstraction also has
    ``edges(l)``: len(levels(l)) + 1 increasing boundaries, level j being the
    value of q on [edges[j], edges[j+1]] (its cell; the lattices of
    :mod:`dqverify.abstractions.dynamic` are products of these cells, zoomed by μ).
    """

    range: np.ndarray
    error: np.ndarray
    dead_zone: np.ndarray

    def __call__(self, Z) -> np.ndarray: ...

    def levels(self, l: int) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class UniformQuantizer:
    """Eq. (6) with step Λ_l per coordinate and M levels on each side of 0."""

    step: np.ndarray
    M: int
    dead_zone: np.ndarray

    def __init__(self, step, M: int, dead_zone=None):
        step = np.atleast_1d(np.asarray(step, dtype=np.float64))
        object.__setattr__(self, "step", step)
        object.__setattr__(self, "M", int(M))
        dz = 0.5 * step * (1 - 1e-9) if dead_zone is None else np.broadcast_to(
            np.asarray(dead_zone, dtype=np.float64), step.shape).copy()
        object.__setattr__(self, "dead_zone", dz)
        check_conditions(self)

    @property
    def range(self) -> np.ndarray:
        return self.M * self.step

    @property
    def error(self) -> np.ndarray:
        return self.step.copy()

    @property
    def n(self) -> int:
        return len(self.step)

    def index(self, Z) -> np.ndarray:
        """Integer levels k (P×n) of eq. (6), saturated to [−M, M]."""
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        k = np.floor(Z / self.step + 0.5)
        return np.clip(k, -self.M, self.M).astype(np.int64)

    def __call__(self, Z) -> np.ndarray:
        return self.index(Z) * self.step

    def levels(self, l: int) -> np.ndarray:
        return np.arange(-self.M, self.M + 1) * self.step[l]

    def edges(self, l: int) -> np.ndarray:
        """Boundaries of the cells of coordinate l's levels (2M + 2; the outer two are the
        ends of the saturating cells' unsaturated part, ±(M + 1/2)Λ_l)."""
        return (np.arange(-self.M, self.M + 2) - 0.5) * self.step[l]


def check_conditions(q, samples: int = 4096, seed: int = 0) -> None:
    """Check conditions (i)–(iii) of Section IV-A for quantizer ``q``.

    Parameters must satisfy M > Λ > 0 and Λ₀ > 0 per coordinate; then the
    three implications are checked coordinate by coordinate at the ends of
    the intervals (±M, ±Λ₀, just beyond ±M) and on random samples.
    Raises :class:`InvalidQuantizer` naming the condition and a witness.
    """
    M = np.atleast_1d(np.asarray(q.range, float))
    L = np.atleast_1d(np.asarray(q.error, float))
    L0 = np.atleast_1d(np.asarray(q.dead_zone, float))
    n = len(M)
    for l in range(n):
        if not (L[l] > 0 and M[l] > L[l]):
            raise InvalidQuantizer(f"coordinate {l}: need range M > error bound Λ > 0, got "
                                   f"M = {M[l]}, Λ = {L[l]}")
        if not L0[l] > 0:
            raise InvalidQuantizer(f"coordinate {l}: need a dead zone Λ₀ > 0, got {L0[l]}")
    rng = np.random.default_rng(seed)
    for l in range(n):
        def qz(v):
            Z = np.zeros((len(v), n))
            Z[:, l] = v
            return np.asarray(q(Z))[:, l]

        inside = np.concatenate([[-M[l], M[l], 0.0], rng.uniform(-M[l], M[l], samples)])
        err = np.abs(qz(inside) - inside)
        if np.any(err > L[l] * (1 + 1e-12)):
            z = inside[np.argmax(err)]
            raise InvalidQuantizer(f"condition (i) fails in coordinate {l}: |z| = {abs(z)} <= M = "
                                   f"{M[l]} but |q(z) - z| = {err.max()} > Λ = {L[l]}")
        big = np.concatenate([[np.nextafter(M[l], math.inf), -np.nextafter(M[l], math.inf)],
                              M[l] * (1 + rng.exponential(1.0, samples)) * rng.choice([-1, 1],
                                                                                      samples)])
        qb = np.abs(qz(big))
        if np.any(qb <= M[l] - L[l]):
            z = big[np.argmin(qb)]
            raise InvalidQuantizer(f"condition (ii) fails in coordinate {l}: |z| = {abs(z)} > M = "
                                   f"{M[l]} but |q(z)| = {qb.min()} <= M - Λ = {M[l] - L[l]}")
        small = np.concatenate([[L0[l], -L0[l], 0.0], rng.uniform(-L0[l], L0[l], samples)])
        qs = np.abs(qz(small))
        if np.any(qs != 0):
            z = small[np.argmax(qs)]
            raise InvalidQuantizer(f"condition (iii) fails in coordinate {l}: |z| = {abs(z)} <= "
                                   f"Λ₀ = {L0[l]} but q(z) = {qs.max()} != 0")


@dataclass(frozen=True, eq=False)
class ZoomQuantizer:
    """Q_μ(z) = μ q(z/μ) (eq. 6): range M μ, error bound Λ μ.

    Saturation is detectable by condition (ii): :meth:`saturated` is true
    exactly where ‖z/μ‖ > M in some coordinate.
    """

    q: object
    mu: float

    def __post_init__(self):
        if not self.mu > 0:
            raise InvalidQuantizer(f"the zoom parameter μ must be positive, got {self.mu}")

    def __call__(self, Z) -> np.ndarray:
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        return self.mu * np.asarray(self.q(Z / self.mu))

    def saturated(self, Z) -> np.ndarray:
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        return np.any(np.abs(Z / self.mu) > np.asarray(self.q.range), axis=1)

    @property
    def error(self) -> np.ndarray:
        return self.mu * np.asarray(self.q.error)

    @property
    def range(self) -> np.ndarray:
        return self.mu * np.asarray(self.q.range)

    def lattice(self, lo, hi) -> np.ndarray:
        """[S]_μ: the quantizer's values μ·level lying in the box S = [lo, hi] (P×n)."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        axes = []
        for l in range(len(lo)):
            v = self.mu * np.asarray(self.q.levels(l))
            axes.append(v[(v >= lo[l] - 1e-12 * (1 + abs(lo[l])))
                          & (v <= hi[l] + 1e-12 * (1 + abs(hi[l])))])
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1) if axes else np.zeros((1, 0))
