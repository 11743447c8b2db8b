"""A region chooser that sizes each region from the local growth bound.

The paper's strategy keeps the shape of S_0 and scales it by μ. This chooser instead asks,
for every new region, how far one sampling period can carry a cell's successor box:
d = τ·max|f| + r(τ) over the region (the automatic growth bound of dqverify, a sound bound
over the region box), and makes the region's half-width ``factor``·(d + ω) in each
coordinate, so that the ω-contraction always leaves room for a full step — regions shrink
where the dynamics is fast or uncertain and grow where it is slow. μ is kept at μ₀ (the
lattice spacing does not change), so every region is covered by the same quantizer.
"""

from dataclasses import dataclass

import numpy as np

from dqverify.abstractions.regions import EventChooser

__all__ = ["GrowthChooser"]


@dataclass
class GrowthChooser(EventChooser):
    """EventChooser whose S_0 shape comes from the growth bound (``factor`` x one step)."""

    factor: float = 2.5

    @classmethod
    def from_spec(cls, problem):
        # imported here, not at import time: `dqverify plugins` only needs the class
        from dqverify.pipeline import input_lattice
        from dqverify.systems.growth import auto_growth_table
        from dqverify.systems.interval import interval_eval
        d = problem.dynamic
        lo, hi = problem.state_lower, problem.state_upper
        U = input_lattice(problem)
        step = np.asarray(d["Lambda"], float) * d["mu0"]
        r = auto_growth_table(problem.system, lo, hi, U, problem.tau, step / 2).max(axis=0)
        f_fn = problem.system.rhs_function()
        speed = np.zeros(problem.system.n)
        for u in U:  # sup |f| over the state box, per input (interval enclosure, sound)
            F = interval_eval(f_fn, [(lo[None], hi[None]), (u[None], u[None])])[0]
            speed = np.maximum(speed, np.maximum(np.abs(F.lo[0]), np.abs(F.hi[0])))
        reach = problem.tau * speed + r
        omega = np.broadcast_to(np.asarray(d["omega"], float), reach.shape)
        half = cls.__dataclass_fields__["factor"].default * (reach + omega)
        if d["heading_dim"] is not None:  # the heading window keeps the spec's S_0 size
            h = d["heading_dim"]
            half[h] = (d["s0_upper"][h] - d["s0_lower"][h]) / 2
        centre = (d["s0_lower"] + d["s0_upper"]) / 2
        return cls(centre - half, centre + half, d["omega"], mu0=d["mu0"], eta0=d["eta0"],
                   omega_in=1.0, omega_out=1.0, heading_dim=d["heading_dim"], close_loop=True)
