"""A region chooser whose region *shape* comes from a growth bound.

The paper's strategy keeps the shape of S_0 and scales it by μ. This chooser instead sets the
shape of S_0 from how far one sampling period can carry a cell: d = τ·sup|f| + r(τ), where
sup|f| is an interval enclosure over the **whole state box** (not per region) and r(τ) the
automatic growth bound over the whole state box, both maximised over the inputs; the
region's half-width is ``factor``·(d + ω) in each coordinate (the heading window, if any,
keeps the spec's S_0 size), so that the ω-contraction always leaves room for a full step.

What it does *not* do (documented, not hidden): it computes that one shape once, so every
region has the same size wherever the dynamics is fast or slow; and it keeps μ = μ₀ with
Ω_in = Ω_out = 1 — the spec's ``omega_in`` / ``omega_out`` are ignored (a message says so when
they differ from 1), so the lattice spacing never changes and every region is covered by
the same quantizer. The regions then follow the paper's event rules (a)–(c) of Section IV-B
like the default chooser's.
"""

from dataclasses import dataclass

import numpy as np

from dqverify.abstractions.regions import EventChooser

__all__ = ["GrowthChooser"]


@dataclass
class GrowthChooser(EventChooser):
    """EventChooser whose S_0 shape comes from one growth bound over the whole state box
    (``factor`` x one step); μ fixed at μ₀ (see the module docstring)."""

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
        step = np.asarray(d.Lambda, float) * d.mu0
        r = auto_growth_table(problem.system, lo, hi, U, problem.tau, step / 2).max(axis=0)
        f_fn = problem.system.rhs_function()
        speed = np.zeros(problem.system.n)
        for u in U:  # sup |f| over the state box, per input (interval enclosure, sound)
            F = interval_eval(f_fn, [(lo[None], hi[None]), (u[None], u[None])])[0]
            speed = np.maximum(speed, np.maximum(np.abs(F.lo[0]), np.abs(F.hi[0])))
        reach = problem.tau * speed + r
        omega = np.broadcast_to(np.asarray(d.omega, float), reach.shape)
        half = cls.__dataclass_fields__["factor"].default * (reach + omega)
        if d.heading_dim is not None:  # the heading window keeps the spec's S_0 size
            h = d.heading_dim
            half[h] = (d.s0_upper[h] - d.s0_lower[h]) / 2
        if d.omega_in != 1.0 or d.omega_out != 1.0:
            import logging
            logging.getLogger("dqverify").info(
                "growth chooser: mu stays mu0 (omega_in = omega_out = 1); the spec's "
                "omega_in = %g, omega_out = %g are not used", d.omega_in, d.omega_out)
        centre = (d.s0_lower + d.s0_upper) / 2
        return cls(centre - half, centre + half, d.omega, mu0=d.mu0, eta0=d.eta0,
                   omega_in=1.0, omega_out=1.0, heading_dim=d.heading_dim, close_loop=True)
