"""The results of a run: :class:`Solution` (uniform abstraction) and :class:`DynamicSolution`
(dynamic quantization), with every field declared, and what both can do (verdict, report,
simulation, plot, export, files) in :class:`SolutionBase`.

The pipeline builds them (:mod:`dqverify.pipeline`); :func:`dqverify.api.solve` adds the
simulation and the conditions' results. Nothing is attached to a solution after it is built
that its class does not declare.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .abstractions.grid import UniformGrid
from .abstractions.pipes import PipeCheck, PipeLetters
from .abstractions.uniform import TransitionBoxes
from .checks.results import (
    BisimulationComparison,
    ControllerCheck,
    Execution,
    GrowthCheck,
    ModelCheck,
)
from .checks.simulate import Trajectory, simulate, write_csv
from .errors import DQVerifyError
from .games.controller import Controller
from .games.monitor import RuntimeMonitor, SuccessorModel
from .io.export import model_graph
from .io.files import write_atomic
from .io.plot import plot_solution
from .io.report import build_report
from .stability.conditions import ConditionsResult
from .symbolic import successor_model
from .systems.validated import PostError

__all__ = ["DynamicSolution", "Solution", "SolutionBase", "VERDICTS"]

#: verdict -> exit code of ``dqverify verify``
VERDICTS = {"holds": 0, "unrealizable": 1, "inconclusive": 3}


class SolutionBase:
    """What the uniform and dynamic solutions share: the verdict, the report, the simulation,
    the plot, the export and the files. Each subclass says what its abstraction is
    (:attr:`abstraction`), where the initial state is (:attr:`initial_cell`) and which files
    and trajectory columns its model adds (:meth:`_model_files`, :meth:`_trajectory_columns`).
    """

    @property
    def realizable(self):
        c = self.initial_cell
        if c is None:
            return None
        return bool(c >= 0 and self.controller.initial_memory(c) >= 0)

    @property
    def certified(self) -> bool:
        """Both independent checks on the abstraction agree with synthesis."""
        mc = self.closed_loop_check
        cc = self.certificate
        return cc is not None and cc.holds and (mc is None or mc.holds)

    #: the dynamic model T_{τ,μ̄,η̄}(Σ) with its regions, or None (uniform)
    dynamic_model = None
    #: the guide path of a dynamic abstraction (K×2), or None
    guide_path = None

    def centres(self) -> np.ndarray:
        """The points of the abstract states (N×n): the cell centres of the grid."""
        return self.grid.centres()

    def _trajectory_columns(self, traj) -> dict:
        return {}

    def _model_files(self, out: Path) -> dict:
        return {}

    @property
    def verdict(self) -> str:
        """``"holds"``, ``"unrealizable"`` or ``"inconclusive"`` (as ``dqverify verify``).

        Without an initial state the verdict is the domain's: ``"holds"`` when the winning
        domain is non-empty and the certificate check confirms it (the formula holds from every
        state of the domain; nothing is simulated or model-checked from a start),
        ``"unrealizable"`` when it is empty; ``"inconclusive"`` (exit 3) stays reserved for a
        check that disagrees."""
        if self.realizable is None:
            if self.certificate is None or not self.certificate.holds:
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
        rep = build_report(self, self.trajectory, files or {})
        if self.condition_results is not None:
            cond = self.condition_results.to_dict()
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
        return simulate(self, None if x0 is None else list(x0), steps)

    def model_check(self) -> ModelCheck | None:
        """The closed-loop model check from the initial state (strongly connected components of
        the closed loop, a path independent of the synthesizer): ``holds``, ``states``,
        ``edges``, a lasso ``counterexample`` when it fails; None when there is no initial
        state in the domain."""
        return self.closed_loop_check

    def plot(self, file=None, dims=(0, 1), fmt=None, show_input=None):
        """A matplotlib figure of the sets, the winning domain, the regions, the guide path
        and the trajectory, projected on the state coordinates ``dims`` (PNG or SVG to
        ``file`` when given: :mod:`dqverify.io.plot`)."""
        return plot_solution(self, self.trajectory, file=file, dims=dims, fmt=fmt,
                             show_input=show_input)

    def to_networkx(self, limit=None):
        """The abstraction as a networkx MultiDiGraph (small ones)."""
        return model_graph(self.abstraction, limit)

    def save(self, out, *, plot=False, plot_dims=(0, 1), plot_format="png",
             plot_input=None) -> dict:
        """Write ``report.json``, ``controller.npz``, ``trajectory.csv`` (when simulated),
        ``regions.json`` (dynamic) and ``plot.png`` / ``plot.svg`` (``plot=True``, projected
        on ``plot_dims``) into the folder ``out``, each atomically; returns the report
        written."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        p, traj = self.problem, self.trajectory
        if traj is not None:
            extra = {"memory": traj.memory.tolist()} if self.controller.n_memory > 1 else {}
            if traj.letters is not None:  # automaton controllers
                atoms = self.controller.automaton.atoms
                extra = {"automaton_state": traj.memory.tolist(),
                         "letter": ["+".join(a for k, a in enumerate(atoms) if (s >> k) & 1)
                                    for s in traj.letters.tolist()]}
            extra.update(self._trajectory_columns(traj))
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
        files.update(self._model_files(out))
        if traj is not None:
            files["trajectory"] = str(out / "trajectory.csv")
        if plot:
            f = out / f"plot.{plot_format}"
            self.plot(file=f, dims=tuple(plot_dims), fmt=plot_format, show_input=plot_input)
            files["plot"] = str(f)
        rep = self.report_dict(files)
        write_atomic(out / "report.json", json.dumps(rep, indent=2) + "\n")
        return rep


@dataclass
class Solution(SolutionBase):
    """The uniform abstraction of a problem (successor boxes on ``grid``) and its controller."""

    problem: object
    grid: UniformGrid
    inputs: np.ndarray
    kernels: object
    boxes: TransitionBoxes
    controller: Controller
    inner: dict
    outer: dict
    timings: dict = field(default_factory=dict)
    certificate: ControllerCheck | None = None
    #: the model check's result (see :meth:`model_check`)
    closed_loop_check: ModelCheck | None = None
    semantics: str = "refinement"
    #: the δ-GAS certificate and Theorems 1-2 when the semantics needed them
    conditions: ConditionsResult | None = None
    #: the growth-bound sampling check (:func:`dqverify.pipeline.check_growth_sampling`)
    growth_check: GrowthCheck | None = None
    #: (cell, input) pairs the formula's invariants over input atoms disabled, or None
    inputs_restricted: int | None = None
    #: the flow pipes of ``between_samples = "proven"`` (None: the guarantee is "sampled")
    pipes: PipeCheck | None = None
    #: the letters the flow pipes show between samples, per pair, where the automaton
    #: follows them (``between_samples = "proven"``; None elsewhere)
    pipe_letters: PipeLetters | None = None
    #: the proven error bound of the nominal posts (``[abstraction] post = "validated"``), or
    #: None (RK4 trusted, as in SCOTS)
    post: PostError | None = None
    #: why the default ``between_samples = "proven"`` was not applied on this run ("": it was,
    #: or the spec decided)
    between_fallback: str = ""
    #: why the initial state is not in the winning domain (:func:`dqverify.checks.diagnose`,
    #: then the facts of :func:`dqverify.explain.explain`)
    diagnosis: tuple = ()
    #: what to change, ranked by the facts, and the changes tried (:mod:`dqverify.explain`)
    suggestions: tuple = ()
    tried: tuple = ()
    #: how the run was executed (in process, tiled, dask)
    execution: Execution = field(default_factory=Execution)
    #: the closed loop on the real dynamics (:func:`dqverify.api.solve`)
    trajectory: Trajectory | None = None
    #: Theorems 1-2 of an explicit ``[conditions]`` table (:func:`dqverify.api.solve`)
    condition_results: ConditionsResult | None = None

    @property
    def abstraction(self):
        """The symbolic model: the successor boxes."""
        return self.boxes

    @property
    def initial_cell(self):
        p = self.problem
        return None if p.initial is None else self.controller.cell(p.initial)

    def successor_model(self) -> SuccessorModel:
        """What the runtime monitor recomputes the successor boxes from
        (:func:`dqverify.symbolic.successor_model`)."""
        return successor_model(self.problem, self.grid, self.inputs, self.kernels,
                               self.semantics, self.post)

    def monitor(self, fallback=None) -> RuntimeMonitor:
        """The controller with the runtime monitor
        (:class:`dqverify.games.monitor.RuntimeMonitor`):
        each step also checks that the measured state lies in the successor box predicted at
        the previous step; ``fallback(x, status, message)`` answers instead of an exception."""
        return RuntimeMonitor(self.controller, self.successor_model(), fallback)


@dataclass
class DynamicSolution(SolutionBase):
    """The dynamic abstraction of a problem and its controller (see
    :mod:`dqverify.abstractions.dynamic`)."""

    problem: object
    dm: object
    inputs: np.ndarray
    kernels: object
    controller: Controller
    inner: dict
    outer: dict
    path: np.ndarray
    timings: dict = field(default_factory=dict)
    certificate: ControllerCheck | None = None
    closed_loop_check: ModelCheck | None = None
    semantics: str = "refinement"
    conditions: ConditionsResult | None = None
    #: the uncertified comparison (``compare_bisimulation``)
    bisimulation: BisimulationComparison | None = None
    #: the flow pipes of ``between_samples = "proven"`` (None: the guarantee is "sampled")
    pipes: PipeCheck | None = None
    #: the letters the flow pipes show between samples, per pair of the dynamic model, where
    #: the automaton follows them (None elsewhere)
    pipe_letters: PipeLetters | None = None
    #: the proven error bound of the nominal posts (``[abstraction] post = "validated"``), or
    #: None (RK4 trusted, as in SCOTS)
    post: PostError | None = None
    #: the rounds of the chain's refinement (:class:`dqverify.abstractions.refinement.
    #: RefinementRound`), empty when the first chain was kept
    refinement: tuple = ()
    growth_check: GrowthCheck | None = None
    execution: Execution = field(default_factory=Execution)
    trajectory: Trajectory | None = None
    condition_results: ConditionsResult | None = None
    diagnosis: tuple = ()
    suggestions: tuple = ()
    tried: tuple = ()
    grid = None

    def monitor(self, fallback=None):
        """Not available: the runtime monitor recomputes boxes on a uniform grid, and a
        dynamic model's states live in its regions' lattices."""
        raise DQVerifyError("the runtime monitor needs a uniform abstraction (a dynamic "
                            "model's states live in its regions' lattices)")

    @property
    def abstraction(self):
        """The symbolic model: the dynamic model T_{τ,μ̄,η̄}(Σ)."""
        return self.dm

    @property
    def boxes(self):
        return self.dm.model

    @property
    def initial_cell(self):
        p = self.problem
        return None if p.initial is None else self.dm.locate(p.initial, 0)

    @property
    def dynamic_model(self):
        return self.dm

    @property
    def guide_path(self):
        return self.path

    def centres(self) -> np.ndarray:
        """The points of the abstract states: the region lattices' points."""
        return self.dm.centres

    def _trajectory_columns(self, traj) -> dict:
        return {"region": traj.region.tolist()}

    def _model_files(self, out: Path) -> dict:
        write_atomic(out / "regions.json", json.dumps(
            {**self.dm.chain_dict(), "guide_path": self.path.tolist()}) + "\n")
        return {"regions": str(out / "regions.json")}
