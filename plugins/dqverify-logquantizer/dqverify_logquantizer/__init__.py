"""A logarithmic quantizer for dqverify (entry point ``dqverify.quantizers: log``).

Per coordinate l the levels are 0 and ±ℓ_j with ℓ_j = step_l · g^j, j = 0, …, M−1 (g > 1 the
growth factor). Level ℓ_j quantizes the interval [ℓ_j/(1+δ), ℓ_j/(1−δ)] with
δ = (g−1)/(g+1), so consecutive cells meet (ℓ_j/(1−δ) = ℓ_{j+1}/(1+δ)) and the *relative*
error is at most δ: cells are fine near 0 and coarse far from it. 0 quantizes the dead zone
|z| ≤ ℓ_0/(1+δ); beyond the range ℓ_{M−1}/(1−δ) the quantizer saturates at ±ℓ_{M−1}.

Section IV-A's parameters: range M_l = ℓ_{M−1}/(1−δ); error bound Λ_l = the largest absolute
error, max(ℓ_0/(1+δ), ℓ_{M−1} δ/(1−δ)), taken a hair larger so that condition (ii) holds
strictly (|q(z)| = ℓ_{M−1} > M_l − Λ_l when saturated); dead zone Λ₀ just inside
ℓ_0/(1+δ). :func:`dqverify.abstractions.quantizer.check_conditions` verifies (i)–(iii) on construction.
"""

from __future__ import annotations

import numpy as np

from dqverify.abstractions.quantizer import check_conditions

__all__ = ["LogQuantizer"]
__version__ = "0.1.0"


class LogQuantizer:
    """q(z) per coordinate: the level of the cell containing z (``edges``), saturated."""

    def __init__(self, step, M: int, growth: float = 1.5):
        step = np.atleast_1d(np.asarray(step, dtype=np.float64))
        if not np.all(step > 0):
            raise ValueError(f"step must be positive, got {step.tolist()}")
        if isinstance(M, bool) or int(M) != M or M < 1:
            raise ValueError(f"M (levels on each side of 0) must be a positive integer, got {M}")
        if not growth > 1:
            raise ValueError(f"growth must be > 1, got {growth}")
        self.step, self.M, self.growth = step, int(M), float(growth)
        d = (self.growth - 1) / (self.growth + 1)
        self.delta = d
        pos = step[None, :] * self.growth ** np.arange(self.M)[:, None]  # (M, n)
        top = pos[-1] / (1 - d)
        self._levels = np.vstack([-pos[::-1], np.zeros((1, len(step))), pos])  # (2M+1, n)
        inner = pos / (1 + d)  # lower edge of each positive cell; the first is the dead zone's
        e_pos = np.vstack([inner, top[None]])  # (M+1, n)
        self._edges = np.vstack([-e_pos[::-1], e_pos])  # (2M+2, n)
        self.range = top
        self.error = np.maximum(pos[0] / (1 + d), pos[-1] * d / (1 - d)) * (1 + 1e-6)
        self.dead_zone = pos[0] / (1 + d) * (1 - 1e-9)
        check_conditions(self)

    def levels(self, l: int) -> np.ndarray:
        return self._levels[:, l].copy()

    def edges(self, l: int) -> np.ndarray:
        return self._edges[:, l].copy()

    def __call__(self, Z) -> np.ndarray:
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        out = np.empty_like(Z)
        for l in range(Z.shape[1]):
            e, v = self._edges[:, l], self._levels[:, l]
            j = np.searchsorted(e, np.abs(Z[:, l]), side="right") - 1
            j = np.clip(j, len(v) // 2, len(v) - 1)  # |z| picks the cell; saturate beyond
            out[:, l] = np.sign(Z[:, l]) * v[j]
        return out
