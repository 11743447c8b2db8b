"""Hypothesis strategies for testing dqverify and its plugins (requires ``hypothesis``).

``small_games()`` draws a small abstraction (a :class:`~dqverify.abstraction.TransitionBoxes`
on a grid of at most ``max_cells`` cells, some dimensions periodic, some pairs disabled)
with random cell masks for the atoms ``a``, ``b``, ``t1``, ``t2``: the material of the
property tests that compare synthesis, certificates and model checking with brute force.
"""

from __future__ import annotations

import numpy as np

__all__ = ["small_games", "ATOMS"]

ATOMS = ("a", "b", "t1", "t2")


def small_games(max_cells=6, max_inputs=2):
    from hypothesis import strategies as st

    from .abstraction import TransitionBoxes
    from .grid import UniformGrid

    @st.composite
    def game(draw):
        n = draw(st.integers(1, 2))
        npts = [draw(st.integers(1, 3)) for _ in range(n)]
        while int(np.prod(npts)) > max_cells:
            npts[0] -= 1
        per = tuple(draw(st.booleans()) for _ in range(n))
        g = UniformGrid(np.zeros(n), np.ones(n), np.array(npts), per)
        N = g.size
        M = draw(st.integers(1, max_inputs))
        rng = np.random.default_rng(draw(st.integers(0, 2 ** 31)))
        lo = np.empty((N * M, n), np.int16)
        hi = np.empty((N * M, n), np.int16)
        for k in range(n):
            if per[k]:  # wrapped boxes, never wider than the circle
                lo[:, k] = rng.integers(0, npts[k], N * M)
                hi[:, k] = lo[:, k] + rng.integers(0, min(2, npts[k]), N * M)
            else:
                a = rng.integers(0, npts[k], N * M)
                lo[:, k] = a
                hi[:, k] = np.minimum(a + rng.integers(0, 2, N * M), npts[k] - 1)
        lo[rng.random(N * M) < 0.15, 0] = -1
        tb = TransitionBoxes(g, np.arange(M, dtype=float)[:, None], lo, hi, np.zeros(N, bool))
        masks = {name: rng.random(N) < draw(st.floats(0.2, 0.9)) for name in ATOMS}
        return tb, masks

    return game()
