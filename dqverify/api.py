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
import json
import time
from pathlib import Path

import casadi as ca

from .errors import InvalidSpec

__all__ = ["build_problem", "problem_from_toml", "solve", "conditions", "system_from_casadi",
           "SolutionAPI", "VERDICTS"]

#: verdict -> exit code of ``dqverify verify``
VERDICTS = {"holds": 0, "unrealizable": 1, "inconclusive": 3}


def problem_from_toml(text, file: str = "<toml>"):
    """A :class:`~dqverify.io.spec.Problem` from TOML text (``str`` or UTF-8 ``bytes``).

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
    from .io.spec import parse_spec_text
    return parse_spec_text(text, file=file)


def system_from_casadi(f, x=None, u=None, *, states=None, inputs=None, parameters=None):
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
    """
    from .systems.control import ControlSystem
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
    return ControlSystem(ca.SX(x), ca.SX(u), expr, states, inputs, dict(parameters or {}))


def build_problem(*, states=None, inputs=None, dynamics=None, system=None, tau, substeps=10,
                  state_space, input_space, sets=None, formula, initial=None, name="problem",
                  parameters=None, definitions=None, growth_bound=None, abstraction=None,
                  simulation=None, conditions=None, description="", disturbance=None,
                  route=None, formula_automaton=None):
    """A problem built in code, validated exactly as a spec file.

    Parameters
    ----------
    states, inputs : list of str
        Names, with ``dynamics`` a dict ``{state: expression text}`` in the safe expression
        language — or leave them out and pass ``system``.
    system : ControlSystem or casadi.Function, optional
        A system built with casadi (see :func:`system_from_casadi`) instead of expression text.
    tau, substeps : float, int
        Sampling period and RK4 substeps.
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
    initial : list of float, optional
        The initial state (needed for a verdict).
    growth_bound, abstraction, simulation, conditions : dict, optional
        The tables of the same names (``docs/spec-format.md``).

    Returns
    -------
    Problem

    Raises
    ------
    InvalidSpec
        Naming the key, as for a spec file.
    """
    from .io.spec import parse_spec
    doc = {"name": name, "description": description, "sampling": {"tau": tau, "substeps": substeps},
           "state_space": dict(state_space), "input_space": dict(input_space),
           "specification": {} if formula is None else {"formula": formula}}
    if route is not None:
        doc["specification"]["route"] = route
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
    if disturbance is not None:
        doc["system"]["disturbance"] = dict(disturbance)
    if sets:
        doc["sets"] = {k: (v if isinstance(v, dict) else {"boxes": v}) for k, v in sets.items()}
    for key, val in (("growth_bound", growth_bound), ("abstraction", abstraction),
                     ("simulation", simulation), ("conditions", conditions)):
        if val is not None:
            doc[key] = val
    return parse_spec(doc, file=f"<{name}>", system=prebuilt)


def solve(problem, *, max_memory=None, max_steps=None, simulate=True):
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

    Returns
    -------
    Solution
        With ``verdict``, ``report``, ``controller``, ``abstraction``, ``trajectory`` and the
        methods ``simulate``, ``model_check``, ``plot``, ``to_networkx``, ``save``.
    """
    from .checks.simulate import simulate as run_simulation
    from .pipeline import solve as solve_uniform
    from .pipeline import solve_dynamic
    from .resources import parse_size
    t0 = time.perf_counter()
    changes = {}
    if max_memory is not None:
        changes["max_memory"] = parse_size(max_memory)
    if max_steps is not None:
        changes["max_steps"] = int(max_steps)
    if changes:
        problem = dataclasses.replace(problem, **changes)
    dynamic = problem.kind == "dynamic"
    sol = solve_dynamic(problem) if dynamic else solve_uniform(problem)
    sol.trajectory = None
    if simulate and sol.realizable:
        t = time.perf_counter()
        sol.trajectory = run_simulation(sol)
        sol.timings["simulation_s"] = time.perf_counter() - t
    cond = getattr(sol, "conditions", None)  # computed already when the semantics needed it
    if cond is None and "conditions" in problem.raw:  # explicit [conditions]: Theorems 1-2
        from .stability.conditions import check_conditions_of
        cond = check_conditions_of(problem, None if not dynamic else
                                   [(r.mu, r.eta) for r in sol.dm.regions])
    if cond is not None:
        sol.timings["conditions_s"] = cond["seconds"]
    sol.condition_results = cond
    sol.timings["wall_s"] = time.perf_counter() - t0
    return sol


def conditions(problem) -> dict:
    """The δ-GAS certificate and Theorems 1–2 of ``problem`` (what ``dqverify conditions``
    prints), without building the abstraction.

    Returns
    -------
    dict
        ``certificate`` (P, κ, proven, reason), ``theorem1``/``theorem2`` when a certificate
        exists and the problem has ``[conditions]``, ``bisimulation_certified``.
    """
    from .stability.conditions import certificate_of, check_conditions_of
    regions = cert = None
    if problem.kind == "dynamic":
        from .pipeline import regions_of
        cert = certificate_of(problem)
        regions = [(r.mu, r.eta) for r in regions_of(problem, cert=cert)[1]]
    return check_conditions_of(problem, regions, cert)


class SolutionAPI:
    """Methods shared by the uniform and dynamic solutions (mixed into both)."""

    trajectory = None
    condition_results = None

    @property
    def abstraction(self):
        """The symbolic model: successor boxes (uniform) or the dynamic model."""
        return getattr(self, "dm", None) or self.boxes

    @property
    def verdict(self) -> str:
        """``"holds"``, ``"unrealizable"`` or ``"inconclusive"`` (as ``dqverify verify``).

        Without an initial state the verdict is the domain's: ``"holds"`` when the winning
        domain is non-empty and the certificate check confirms it (the formula holds from every
        state of the domain; nothing is simulated or model-checked from a start),
        ``"unrealizable"`` when it is empty; ``"inconclusive"`` (exit 3) stays reserved for a
        check that disagrees."""
        if self.realizable is None:
            if not self.certificate.get("holds", False):
                return "inconclusive"
            return "holds" if self.controller.domain_size > 0 else "unrealizable"
        if not self.realizable:
            return "unrealizable"
        tr = self.trajectory
        if not self.certified or (tr is not None and not tr.ok):
            return "inconclusive"
        return "holds"

    @property
    def exit_code(self) -> int:
        return VERDICTS[self.verdict]

    def report_dict(self, files=None) -> dict:
        from .io.report import build_report
        rep = build_report(self, self.trajectory, files or {})
        cond = self.condition_results
        if cond is not None:
            rep["certificate"] = cond["certificate"]
            for k in ("theorem1", "theorem2"):
                if k in cond:
                    rep[k] = cond[k]
            rep["bisimulation_certified"] = cond["bisimulation_certified"]
        rep["verdict"] = self.verdict
        return rep

    @property
    def report(self) -> dict:
        """The dict ``report.json`` holds (without the ``files`` written by :meth:`save`)."""
        return self.report_dict()

    def simulate(self, x0=None, steps=None):
        """The closed loop on the real dynamics from ``x0`` (default: the initial state) for at
        most ``steps`` periods; a :class:`~dqverify.checks.simulate.Trajectory`."""
        from .checks.simulate import simulate
        return simulate(self, None if x0 is None else list(x0), steps)

    def model_check(self) -> dict | None:
        """The closed-loop model check from the initial state (strongly connected components of
        the closed loop, a path independent of the synthesizer): ``holds``, ``states``,
        ``edges``, a lasso ``counterexample`` when it fails; None when there is no initial
        state in the domain."""
        return self.closed_loop_check

    def plot(self, file=None, dims=(0, 1)):
        """A matplotlib figure of the sets, regions, guide path and trajectory (PNG to
        ``file`` when given)."""
        from .io.plot import plot_solution
        return plot_solution(self, self.trajectory, file=file, dims=dims)

    def to_networkx(self, limit=None):
        """The abstraction as a networkx MultiDiGraph (small ones)."""
        return self.abstraction.to_networkx(limit)

    def save(self, out, *, plot=False) -> dict:
        """Write ``report.json``, ``controller.npz``, ``trajectory.csv`` (when simulated),
        ``regions.json`` (dynamic) and ``plot.png`` (``plot=True``) into the folder ``out``,
        each atomically; returns the report written."""
        from .checks.simulate import write_csv
        from .io.files import write_atomic
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        p, traj = self.problem, self.trajectory
        if traj is not None:
            extra = {"memory": traj.memory.tolist()} if self.controller.n_memory > 1 else {}
            if getattr(traj, "letters", None) is not None:  # automaton controllers
                atoms = self.controller.automaton.atoms
                extra = {"automaton_state": traj.memory.tolist(),
                         "letter": ["+".join(a for k, a in enumerate(atoms) if (s >> k) & 1)
                                    for s in traj.letters.tolist()]}
            if getattr(self, "dm", None) is not None:
                extra["region"] = traj.region.tolist()
            if traj.measured is not None:  # what the controller saw (measurement error)
                for k, s in enumerate(p.system.state_names):
                    extra[f"measured_{s}"] = [repr(float(v)) for v in traj.measured[:, k]]
            if traj.disturbance is not None:  # the disturbance held during each period
                for k, s in enumerate(p.system.state_names):
                    col = [repr(float(v)) for v in traj.disturbance[:, k]]
                    extra[f"disturbance_{s}"] = col + [""] * (len(traj.times) - len(col))
            write_csv(out / "trajectory.csv", traj, p.system.state_names,
                      p.system.input_names, extra or None)
        self.controller.save(out / "controller.npz")
        files = {"controller": str(out / "controller.npz"), "report": str(out / "report.json")}
        dm = getattr(self, "dm", None)
        if dm is not None:
            write_atomic(out / "regions.json", json.dumps(
                {**dm.chain_dict(), "guide_path": self.path.tolist()}) + "\n")
            files["regions"] = str(out / "regions.json")
        if traj is not None:
            files["trajectory"] = str(out / "trajectory.csv")
        if plot:
            self.plot(file=out / "plot.png")
            files["plot"] = str(out / "plot.png")
        rep = self.report_dict(files)
        write_atomic(out / "report.json", json.dumps(rep, indent=2) + "\n")
        return rep
