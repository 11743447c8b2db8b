"""The library face of dqverify: problems from files or from code, ``solve``, ``conditions``.

Everything here goes through the same validation as spec files (:func:`dqverify.io.spec.
parse_spec`): a problem built in Python gets the same checks and the same error messages
(:class:`~dqverify.errors.InvalidSpec` naming the key) as a TOML file.

Examples
--------
>>> import dqverify as dq
>>> problem = dq.load_spec("specs/dcdc_safety.toml")      # doctest: +SKIP
>>> sol = dq.solve(problem)                               # doctest: +SKIP
>>> sol.verdict, sol.report["domain_size"]                # doctest: +SKIP
('holds', 593089)
"""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np

from .checks.simulate import simulate as run_simulation
from .errors import InvalidSpec
from .games.compress import LOSING, allowed_labels, grow
from .games.compress import compress as tree_of
from .io.spec import load_spec, parse_spec, parse_spec_text
from .pipeline import _independent_checks, regions_of, solve_dynamic
from .pipeline import solve as solve_uniform
from .progress import listen, stage
from .resources import parse_size
from .solution import VERDICTS
from .stability.conditions import ConditionsResult, certificate_of, check_conditions_of
from .symbolic import problem_kernels
from .systems.control import ControlSystem

__all__ = ["build_problem", "problem_from_toml", "solve", "conditions", "system_from_casadi",
           "VERDICTS", "compress", "Compression"]


def problem_from_toml(text, file: str = "<toml>"):
    """A :class:`~dqverify.problem.Problem` from TOML text (``str`` or UTF-8 ``bytes``).

    Parameters
    ----------
    text : str or bytes
        A spec document (the format of ``docs/spec-format.md``).
    file : str
        The name errors refer to.

    Raises
    ------
    InvalidSpec
        As for a spec file: the key and what was expected.
    """
    return parse_spec_text(text, file=file)


def system_from_casadi(f, x=None, u=None, *, states=None, inputs=None, parameters=None,
                       discrete=False):
    """A :class:`~dqverify.systems.control.ControlSystem` from casadi objects.

    Parameters
    ----------
    f : casadi.SX or casadi.Function
        Either the column dx/dt as an SX expression in the symbols ``x`` and ``u``, or a
        Function ``f(x, u) -> dx`` (SX, or MX that can be expanded to SX).
    x, u : casadi.SX, optional
        The state and input symbols (columns) when ``f`` is an expression.
    states, inputs : sequence of str, optional
        Names (default ``x0, x1, ...`` and ``u0, ...``).
    parameters : dict, optional
        Values already substituted into ``f``, kept for the report.
    discrete : bool, optional
        ``f`` is the map x⁺ of a discrete-time system (default: the vector field dx/dt).
    """
    if isinstance(f, ca.Function):
        F = f.expand() if f.is_a("MXFunction") else f
        if F.n_in() != 2 or F.n_out() < 1:
            raise InvalidSpec("a casadi Function f(x, u) -> dx is expected (2 inputs, 1 output)",
                              key="system")
        n, m = F.size1_in(0) * F.size2_in(0), F.size1_in(1) * F.size2_in(1)
        x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
        expr = F(x, u)
        expr = expr[0] if isinstance(expr, (list, tuple)) else expr
    else:
        if x is None or u is None:
            raise InvalidSpec("an SX expression needs its state and input symbols x and u",
                              key="system")
        expr = f
    expr = ca.SX(expr)
    expr = ca.reshape(expr, expr.numel(), 1)
    n, m = x.numel(), u.numel()
    states = tuple(states) if states is not None else tuple(f"x{k}" for k in range(n))
    inputs = tuple(inputs) if inputs is not None else tuple(f"u{k}" for k in range(m))
    return ControlSystem(ca.SX(x), ca.SX(u), expr, states, inputs, dict(parameters or {}),
                         bool(discrete))


def build_problem(*, states=None, inputs=None, dynamics=None, system=None, tau=None,
                  substeps=None, state_space, input_space, sets=None, formula, initial=None,
                  name="problem", parameters=None, definitions=None, growth_bound=None,
                  abstraction=None, simulation=None, conditions=None, description="",
                  disturbance=None, route=None, formula_automaton=None, time=None,
                  execution=None, between_samples=None):
    """A problem built in code, validated exactly as a spec file.

    Parameters
    ----------
    states, inputs : list of str
        Names, with ``dynamics`` a dict ``{state: expression text}`` in the safe expression
        language — or leave them out and pass ``system``.
    system : ControlSystem or casadi.Function, optional
        A system built with casadi (see :func:`system_from_casadi`) instead of expression text.
    tau, substeps : float, int
        Sampling period and RK4 substeps (default 10); for a discrete-time system the length
        of a step (default 1) and nothing (1).
    time : str, optional
        ``"continuous"`` (default: ``dynamics`` gives dx/dt) or ``"discrete"`` (x⁺).
    state_space, input_space : dict
        ``{"lower": [...], "upper": [...], "eta": [...]}`` (``"periodic"`` for states).
    sets : dict, optional
        ``{name: [box, ...]}`` with a box a list of ``[lo, hi]`` or ``"any"`` per state, or
        ``{name: {"boxes": [...], "where": ["v*sin(gam) >= -0.91"]}}`` (constraints).
    disturbance : dict, optional
        ``{"lower": [...], "upper": [...]}``: a bounded additive disturbance on dx/dt.
    formula : str
        The LTL formula over the set names (None with ``formula_automaton``).
    route : str, optional
        ``"auto"`` (default: the fixed shapes by their fixed points, any other formula through
        its parity automaton) or ``"automaton"`` (every formula through its automaton).
    formula_automaton : str, optional
        A HOA file with the automaton to play against (docs/spec-format.md).
    between_samples : str, optional
        ``"proven"`` (the default where it holds: the verdict covers every instant, by flow
        pipes) or ``"sampled"`` (the sampling instants only; docs/soundness.md).
    initial : list of float, optional
        The initial state (needed for a verdict).
    growth_bound, abstraction, simulation, conditions, execution : dict, optional
        The tables of the same names (``docs/spec-format.md``); e.g. ``execution=
        {"representation": "boxes"}`` keeps stored boxes where a factored abstraction would
        be used.

    Returns
    -------
    Problem

    Raises
    ------
    InvalidSpec
        Naming the key, as for a spec file.
    """
    sampling = {k: v for k, v in (("tau", tau), ("substeps", substeps)) if v is not None}
    doc = {"name": name, "description": description, "state_space": dict(state_space),
           "input_space": dict(input_space),
           "specification": {} if formula is None else {"formula": formula}}
    if sampling or time != "discrete":
        doc["sampling"] = sampling
    if route is not None:
        doc["specification"]["route"] = route
    if between_samples is not None:
        doc["specification"]["between_samples"] = between_samples
    if formula_automaton is not None:
        doc["specification"]["formula_automaton"] = str(formula_automaton)
    if initial is not None:
        doc["specification"]["initial"] = [float(v) for v in initial]
    prebuilt = None
    if system is not None:
        prebuilt = system if not isinstance(system, ca.Function) else system_from_casadi(system)
        doc["system"] = {}
    else:
        sysd = {"states": list(states or []), "inputs": list(inputs or []),
                "dynamics": dict(dynamics or {})}
        if parameters:
            sysd["parameters"] = dict(parameters)
        if definitions:
            sysd["definitions"] = dict(definitions)
        doc["system"] = sysd
    if time is not None:
        doc["system"]["time"] = time
    if disturbance is not None:
        doc["system"]["disturbance"] = dict(disturbance)
    if sets:
        doc["sets"] = {k: (v if isinstance(v, dict) else {"boxes": v}) for k, v in sets.items()}
    for key, val in (("growth_bound", growth_bound), ("abstraction", abstraction),
                     ("simulation", simulation), ("conditions", conditions),
                     ("execution", execution)):
        if val is not None:
            doc[key] = val
    return parse_spec(doc, file=f"<{name}>", system=prebuilt)


def solve(problem, *, max_memory=None, max_steps=None, simulate=True, progress=None):
    """Build the abstraction, synthesize, check independently and simulate the real dynamics.

    Parameters
    ----------
    problem : Problem
        From :func:`load_spec`, :func:`problem_from_toml` or :func:`build_problem`.
    max_memory : int or str, optional
        Refuse problems estimated to need more bytes (``"8GB"`` works too); default 80% of the
        available memory.
    max_steps : int, optional
        Overrides the problem's simulation length.
    simulate : bool
        Run the closed loop on the real dynamics from the initial state (when realizable).
    progress : callable, optional
        ``progress(stage, seconds)``, called when a long stage starts (``seconds`` 0) and
        every few seconds while it runs (:mod:`dqverify.progress`); the same stages are on
        the ``dqverify`` log.

    Returns
    -------
    Solution
        With ``verdict``, ``report``, ``controller``, ``abstraction``, ``trajectory`` and the
        methods ``simulate``, ``model_check``, ``plot``, ``to_networkx``, ``save``.
    """
    t0 = time.perf_counter()
    changes = {}
    if max_memory is not None:
        changes["max_memory"] = parse_size(max_memory)
    if max_steps is not None:
        changes["max_steps"] = int(max_steps)
    if changes:
        problem = dataclasses.replace(problem, **changes)
    dynamic = problem.kind == "dynamic"
    with listen(progress):
        sol = solve_dynamic(problem) if dynamic else solve_uniform(problem)
        sol.trajectory = None
        if simulate and sol.realizable:
            t = time.perf_counter()
            with stage("simulating the real dynamics"):
                sol.trajectory = run_simulation(sol)
            sol.timings["simulation_s"] = time.perf_counter() - t
    cond = sol.conditions  # computed already when the semantics needed it
    if cond is None and "conditions" in problem.raw:  # explicit [conditions]: Theorems 1-2
        cond = check_conditions_of(problem, None if not dynamic else
                                   [(r.mu, r.eta) for r in sol.dm.regions])
    if cond is not None:
        sol.timings["conditions_s"] = cond.seconds
    sol.condition_results = cond
    sol.timings["wall_s"] = time.perf_counter() - t0
    return sol


def conditions(problem) -> ConditionsResult:
    """The δ-GAS certificate and Theorems 1–2 of ``problem`` (what ``dqverify conditions``
    prints), without building the abstraction.

    Returns
    -------
    ConditionsResult
        ``certificate`` (a :class:`~dqverify.stability.lyapunov.Certificate`: P or weights,
        κ, proven, reason), ``theorem1``/``theorem2`` when the problem has conditions,
        ``bisimulation_certified``; ``to_dict()`` is what ``dqverify conditions --json``
        prints.
    """
    regions = cert = None
    if problem.kind == "dynamic":
        cert = certificate_of(problem)
        regions = [(r.mu, r.eta) for r in regions_of(problem, cert=cert)[1]]
    return check_conditions_of(problem, regions, cert)


#: the small problem :func:`warm_up` solves under each formula: the tutorial's double integrator,
#: with an obstacle it can pass both ways so that every formula is realizable (an unrealizable
#: run would leave the model check's and the simulation's kernels uncompiled)
_WARM_SPEC = """
name = "warm_up"
[system]
states = ["p", "v"]
inputs = ["a"]
[system.dynamics]
p = "v"
v = "a"
[sampling]
tau = 0.5
[state_space]
lower = [0, -2]
upper = [10, 2]
eta = [0.1, 0.1]
[input_space]
lower = [-1]
upper = [1]
eta = [0.25]
[growth_bound]
kind = "auto"
[sets.obstacle]
boxes = [[[4, 5], [-0.8, 0.8]]]
[sets.target]
boxes = [[[8, 9], [-0.5, 0.5]]]
[sets.home]
boxes = [[[0.5, 2], [-0.5, 0.5]]]
[specification]
formula = "FORMULA"
initial = [1, 0]
[abstraction]
exclude = ["obstacle"]
[simulation]
max_steps = 60
"""

#: formulas covering the fixed points, the automaton route and the checks of each
WARM_FORMULAS = ("G !obstacle & F target", "!obstacle U target", "G !obstacle",
                 "G !obstacle & G F target & G F home", "F G target",
                 "F (target & F home) & G !obstacle", "G (target -> F home) & G F target")


def warm_up(specs=(), report=print) -> float:
    """Compile dqverify's own kernels into numba's on-disk cache by solving a small problem
    under each of :data:`WARM_FORMULAS`, then the kernels of each spec in ``specs`` (a spec's
    own system is compiled per system); returns the seconds spent. Later runs load the kernels
    from the cache instead of compiling them (``dqverify warm-up``)."""
    t0 = time.perf_counter()
    for f in WARM_FORMULAS:
        t = time.perf_counter()
        solve(problem_from_toml(_WARM_SPEC.replace("FORMULA", f), "<warm-up>"))
        report(f"  {f}: {time.perf_counter() - t:.1f} s")
    for path in specs:
        t = time.perf_counter()
        problem_kernels(load_spec(path), {})
        report(f"  the kernels of {path}: {time.perf_counter() - t:.1f} s")
    return time.perf_counter() - t0



@dataclasses.dataclass(frozen=True)
class Compression:
    """A controller compressed into decision trees and checked again (:func:`compress`):
    ``controller`` (the trees' choices as a :class:`~dqverify.games.controller.Controller`,
    certified by the synthesized values and winning sets, every choice passing their local
    test), ``trees`` (one per memory value or automaton state, over every cell: a label, DONE
    at a reach goal, or LOSING outside that memory's winning domain; a label ℓ ≥ 0 is input
    ℓ // ``label_stride`` with next memory ℓ % ``label_stride``, the stride 1 where the next
    memory is not the tree's to say: one memory, or an automaton's letters), and the
    independent checks of the compressed controller: ``certificate``, ``model_check`` (None
    without an initial state in the domain), ``simulation_ok`` (None when not simulated).
    ``verified`` is all of them."""

    controller: object
    trees: tuple
    label_stride: int
    #: the tree of the inputs alone over memory 0's domain (outside it don't-cares): what
    #: dtControl builds from a SCOTS controller, for comparison; the runtime uses ``trees``
    inputs_only: object
    certificate: object
    model_check: object
    simulation_ok: bool | None
    seconds: float

    @property
    def tree(self):
        """The first memory's tree (the only one of a memoryless controller)."""
        return self.trees[0]

    @property
    def n_decisions(self) -> int:
        return int(sum(t.n_decisions for t in self.trees))

    @property
    def verified(self) -> bool:
        return bool(self.certificate.holds
                    and (self.model_check is None or self.model_check.holds)
                    and self.simulation_ok is not False)

    def to_dict(self) -> dict:
        return {"trees": [t.to_dict() for t in self.trees], "label_stride": self.label_stride,
                "inputs_only_tree": self.inputs_only.to_dict(),
                "certificate": self.certificate.holds,
                "model_check": None if self.model_check is None else self.model_check.holds,
                "simulation": self.simulation_ok, "verified": self.verified,
                "seconds": round(self.seconds, 3)}


def compress(sol, simulate: bool = True) -> Compression:
    """Compress ``sol``'s controller (uniform, in memory: memoryless, memory or automaton)
    into one decision tree per memory value (:mod:`dqverify.games.compress`) and check the
    compressed controller again by the independent certificate check, the closed-loop model
    check and the simulation of the real dynamics, as the synthesized one was. Raises
    ValueError for the controllers not compressed (dynamic models)."""
    t0 = time.perf_counter()
    ctrl = sol.controller
    if sol.grid is None or ctrl.grid is None:
        raise ValueError("a controller on a dynamic model is not compressed: its states live "
                         "in its regions' lattices (compress uniform controllers)")
    K = ctrl.n_memory
    stride = 1 if ctrl.automaton is not None or K == 1 else K
    model = None if stride == 1 else sol.boxes
    g = sol.grid
    trees = tuple(tree_of(ctrl, m, model=model) for m in range(K))
    t1 = time.perf_counter()
    inputs_only = grow(g, *allowed_labels(ctrl, 0, model))
    inputs_only = dataclasses.replace(inputs_only, seconds=time.perf_counter() - t1)
    coords = g.coords(np.arange(g.size))
    lab = np.stack([t.predict(coords) for t in trees])  # (K, N)
    win = lab != LOSING
    inner = win & (lab >= 0)
    choice = np.where(inner, lab // stride, -1).astype(ctrl.choice.dtype)
    nxt = ctrl.next_memory if stride == 1 else np.where(
        inner, lab % stride, ctrl.next_memory).astype(ctrl.next_memory.dtype)
    small = dataclasses.replace(ctrl, choice=choice, permissive=None, winning=win,
                                next_memory=nxt,
                                value=None if ctrl.value is None else
                                np.where(win, ctrl.value, -1))
    twin = dataclasses.replace(sol, controller=small, trajectory=None)
    _independent_checks(twin)
    ok = None
    if simulate and sol.problem.initial is not None and twin.realizable:
        traj = twin.simulate()
        ok = bool(traj.ok)
    return Compression(small, trees, stride, inputs_only, twin.certificate,
                       twin.closed_loop_check, ok, time.perf_counter() - t0)
