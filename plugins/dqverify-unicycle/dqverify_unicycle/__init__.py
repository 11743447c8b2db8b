"""A unicycle: dx/dt = k v cos(theta), dy/dt = k v sin(theta), dtheta/dt = w.

Registered as the ``dqverify.dynamics`` plugin ``unicycle``; ``k`` (a speed scale) is a
parameter a spec file may override in ``[system.parameters]``.
"""

import casadi as ca

__all__ = ["Unicycle"]


class Unicycle:
    states = ("x", "y", "theta")
    inputs = ("v", "w")
    parameters = {"k": 1.0}

    def rhs(self, x, u, p):
        return [p["k"] * u[0] * ca.cos(x[2]), p["k"] * u[0] * ca.sin(x[2]), u[1]]
