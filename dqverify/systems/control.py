"""Control systems Σ = (Rⁿ, U, 𝒰, f) carried by casadi, and their sampled posts.

A :class:`ControlSystem` holds the right-hand side ``f(x, u)`` as a casadi SX
column, the symbols it is written in, names, parameters (already substituted
as numbers) and bounds. A switched system with a finite mode set is the same
object whose ``f`` selects by the input value (casadi ``if_else``).

The sampled system T_τ(Σ) of the paper uses x(τ, x, u); dqverify computes it
with the fixed-step classical Runge–Kutta scheme, written exactly as SCOTS
v0.2 writes it (``x + h/2*k1`` ..., ``x + (h/6)*(k1 + 2 k2 + 2 k3 + k4)``), so
that grids replicated from SCOTS give the same transitions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import InvalidSpec
from .codegen import jumps_in

__all__ = ["ControlSystem", "rk4_expression", "symbols"]


def symbols(states, inputs) -> tuple:
    """(x, u, env): the column symbols of a system with these state and input names, and the
    environment name → symbol its expressions are read in."""
    x = ca.SX.sym("x", len(states))
    u = ca.SX.sym("u", len(inputs))
    env = {s: x[k] for k, s in enumerate(states)}
    env.update({s: u[k] for k, s in enumerate(inputs)})
    return x, u, env


def rk4_expression(rhs, x, u, tau: float, substeps: int):
    """The casadi expression of ``substeps`` RK4 steps of length tau/substeps.

    ``rhs(x, u)`` returns an SX column. The arithmetic follows SCOTS v0.2's
    ``runge_kutta_fixed4``.
    """
    h = tau / float(substeps)
    for _ in range(substeps):
        k1 = rhs(x, u)
        k2 = rhs(x + h / 2 * k1, u)
        k3 = rhs(x + h / 2 * k2, u)
        k4 = rhs(x + h * k3, u)
        x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@dataclass(frozen=True, eq=False)
class ControlSystem:
    """A continuous-time control system dx/dt = f(x, u), or (``discrete``) a discrete-time
    one x⁺ = f(x, u).

    Attributes
    ----------
    x, u : casadi.SX
        Column symbols of the state (n) and the input (m).
    f : casadi.SX
        Column of n expressions in ``x`` and ``u`` (parameters substituted): the vector
        field, or the map x⁺ of one step.
    state_names, input_names : tuple[str, ...]
    parameters : dict[str, float]
        The parameter values substituted into ``f`` (kept for reports).
    discrete : bool
        ``f`` is a difference equation: the post of one sampling period is f itself (no
        integration), and there is no motion between two steps.
    """

    x: ca.SX
    u: ca.SX
    f: ca.SX
    state_names: tuple
    input_names: tuple
    parameters: dict = field(default_factory=dict)
    discrete: bool = False

    def __post_init__(self):
        n, m = self.x.numel(), self.u.numel()
        if self.f.shape != (n, 1):
            raise InvalidSpec(f"f must be a column of {n} expressions, got shape {self.f.shape}")
        if len(self.state_names) != n or len(self.input_names) != m:
            raise InvalidSpec("state/input names do not match the symbol dimensions")
        free = ca.symvar(self.f)
        allowed = {s.name() for s in ca.symvar(ca.vertcat(self.x, self.u))}
        stray = [s.name() for s in free if s.name() not in allowed]
        if stray:
            raise InvalidSpec(f"f depends on symbols that are neither states nor inputs: {stray}")

    @classmethod
    def from_rhs(cls, rhs, states, inputs, parameters, discrete=False) -> "ControlSystem":
        """The system of ``rhs(x, u, parameters)`` (a ``dqverify.dynamics`` plugin's, a list of
        n SX expressions or an SX column). Raises TypeError when ``rhs`` fails or gives the
        wrong shape, with the reason."""
        x, u, _ = symbols(states, inputs)
        try:
            out = rhs(x, u, parameters)
            f = (ca.vertcat(*[ca.SX(e) for e in out]) if isinstance(out, (list, tuple))
                 else ca.SX(out))
        except Exception as e:  # third-party code: its failure is the reason
            raise TypeError(f"rhs(x, u, p) failed: {type(e).__name__}: {e}") from None
        if f.shape != (len(states), 1):
            raise TypeError(f"rhs must give {len(states)} expressions, got shape {f.shape}")
        return cls(x, u, f, tuple(states), tuple(inputs), dict(parameters), discrete)

    @classmethod
    def from_rows(cls, x, u, rows, states, inputs, parameters,
                  discrete=False) -> "ControlSystem":
        """The system dx_k/dt = rows[k] (x_k⁺ = rows[k] when ``discrete``), the rows written in
        the symbols ``x``, ``u`` of :func:`symbols`."""
        return cls(x, u, ca.vertcat(*[ca.SX(e) for e in rows]), tuple(states), tuple(inputs),
                   dict(parameters), discrete)

    def environment(self) -> dict:
        """Name → symbol (states, inputs) or value (parameters): what the spec's other
        expressions (sets, growth bounds) are read in."""
        env = {s: self.x[k] for k, s in enumerate(self.state_names)}
        env.update({s: self.u[k] for k, s in enumerate(self.input_names)})
        env.update(self.parameters)
        return env

    def jumps(self) -> list:
        """The discontinuous operations (floor, sign, comparisons, if_else on a condition, ...)
        through which f depends on the state (:func:`dqverify.systems.codegen.jumps_in`)."""
        return jumps_in(self.rhs_function(), 0)

    def shifted(self, offset) -> "ControlSystem":
        """The system f + offset (the nominal system of a disturbance box: its centre)."""
        return ControlSystem(self.x, self.u, self.f + ca.DM(np.asarray(offset, float)),
                             self.state_names, self.input_names, self.parameters,
                             self.discrete)

    def with_inputs(self, extra, names) -> "ControlSystem":
        """f + extra, ``extra`` (n) written in new input symbols appended to u and named
        ``names`` (the simulation's disturbance deviation δ)."""
        return ControlSystem(self.x, ca.vertcat(self.u, extra), self.f + extra,
                             self.state_names, tuple(self.input_names) + tuple(names),
                             self.parameters, self.discrete)

    @property
    def n(self) -> int:
        return self.x.numel()

    @property
    def m(self) -> int:
        return self.u.numel()

    def rhs_function(self) -> ca.Function:
        """casadi Function ``f(x, u) -> dx``."""
        return ca.Function("f", [self.x, self.u], [self.f], ["x", "u"], ["dx"])

    def rhs(self, x, u):
        """Substitute SX/MX/numeric ``x`` and ``u`` into ``f``."""
        return ca.substitute([self.f], [self.x, self.u], [x, u])[0]

    def jacobian_function(self) -> ca.Function:
        """casadi Function ``J(x, u) = ∂f/∂x`` (n×n, dense output)."""
        J = ca.densify(ca.jacobian(self.f, self.x))
        return ca.Function("J", [self.x, self.u], [ca.reshape(J, -1, 1)], ["x", "u"], ["J"])

    def post_function(self, tau: float, substeps: int) -> ca.Function:
        """casadi Function of the sampled post x(τ, x, u) (fixed-step RK4); f itself for a
        discrete-time system."""
        y = (self.f if self.discrete else
             rk4_expression(self.rhs, self.x, self.u, tau, substeps))
        return ca.Function("post", [self.x, self.u], [y], ["x", "u"], ["y"])

    def translation_invariant_dims(self) -> tuple:
        """State dimensions k such that f does not depend on x_k.

        For such k the flow commutes with translations along e_k:
        x(τ, x + s e_k, u) = x(τ, x, u) + s e_k, exactly for the true flow and
        for every Runge–Kutta scheme (their stages never read x_k). The
        abstraction uses this to compute one post per class of cells. For a map it is the
        k with f(x, u) − x independent of x_k (then f(x + s e_k, u) = f(x, u) + s e_k).
        """
        if self.discrete:  # ∂(f − x)/∂x_k ≡ 0: the Jacobian's column k is e_k, entry by entry
            if self.jumps():  # a jump in x has a zero derivative in casadi: no shortcut
                return ()
            J = ca.jacobian(self.f, self.x)
            return tuple(k for k in range(self.n)
                         if all(ca.SX(J[i, k] - (1.0 if i == k else 0.0)).is_zero()
                                for i in range(self.n)))
        dep = ca.which_depends(self.f, self.x, 1, False)
        return tuple(k for k in range(self.n) if not dep[k])

    def evaluate(self, X, U) -> np.ndarray:
        """Evaluate f at rows of X (P×n) and U (P×m) with casadi (reference path)."""
        F = self.rhs_function().map(len(X))
        return np.asarray(F(np.asarray(X, float).T, np.asarray(U, float).T)).T
