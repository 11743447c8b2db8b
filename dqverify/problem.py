"""The problem a run solves: :class:`Problem` and the typed records of its options —
:class:`DynamicOptions` with its :class:`GuideOptions` ([abstraction.dynamic]),
:class:`Conditions` and :class:`CertificateOptions` ([conditions]).

Records only: :mod:`dqverify.io.spec` fills them from a spec file (or
:func:`dqverify.api.build_problem` from Python objects), the stages read them. Every option
is a declared, documented field; none is a dict read by key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .abstractions.grid import UniformGrid
from .stability.lyapunov import DEFAULT_MAX_BOXES, DEFAULT_MAX_DEPTH
from .systems.control import ControlSystem

__all__ = ["CertificateOptions", "Conditions", "DynamicOptions", "GuideOptions", "Problem"]


@dataclass(frozen=True, eq=False)
class GuideOptions:
    """[abstraction.dynamic.guide]: how the guide path through the plane is planned.

    ``kind`` is "astar", "rrt_star", "kinodynamic" or "waypoints"; ``visit`` the names of the
    sets the path visits in order (the planners), ``points`` the K×2 waypoints ("waypoints").
    ``clearance`` is kept from the obstacles, ``resolution`` is the planners' grid step (and
    the kinodynamic goal tolerance), ``seed``/``iterations`` drive RRT*, ``reverse_cost``,
    ``heading_tolerance`` and ``max_expansions`` the kinodynamic search. ``closed``: the path
    returns to the start and the region chain is a loop (the last region hands over to S_1);
    False: the path ends at the last ``visit`` set and the chain is open, so a run comes back
    through the back handovers S_i → S_{i−1}."""

    kind: str
    visit: tuple = ()
    points: np.ndarray | None = None
    clearance: float = 0.0
    seed: int = 0
    iterations: int = 4000
    resolution: float = 0.05
    reverse_cost: float = 1.0
    heading_tolerance: float = 0.2
    max_expansions: int = 200_000
    closed: bool = True


@dataclass(frozen=True, eq=False)
class DynamicOptions:
    """[abstraction.dynamic]: the zoom quantizer Q_μ(z) = μ·q(z/μ) and the regions S_i.

    ``quantizer`` is the static quantizer q (``quantizer_name`` its spec name) with error
    bound ``Lambda`` (per coordinate) and ``M`` levels on each side of 0; ``mu0``/``eta0`` the
    first region's zoom and input step; ``omega`` the ω-contraction kept inside each region;
    ``omega_in``/``omega_out`` the contraction and expansion of μ between regions;
    ``s0_lower``/``s0_upper`` the first region S_0; ``epsilon`` the precision of Theorems
    1-2 when there is no [conditions] table; ``chooser`` the region chooser (a
    ``dqverify.choosers`` plugin); ``input_reduction`` "successors", "eta" or "none";
    ``heading_dim`` the periodic heading coordinate or None; ``guide`` the guide path; ``mu_max``
    the cap on μ the chooser keeps; ``refine`` the rounds of counterexample-guided refinement
    of the chain when the initial state is not won (:mod:`dqverify.abstractions.refinement`;
    0: the chooser's chain as it is)."""

    quantizer: object
    quantizer_name: str
    Lambda: np.ndarray
    M: int
    mu0: float
    omega: np.ndarray
    eta0: float
    omega_in: float
    omega_out: float
    s0_lower: np.ndarray
    s0_upper: np.ndarray
    epsilon: float
    chooser: str
    input_reduction: str
    heading_dim: int | None
    guide: GuideOptions
    #: the largest μ a region may have: unbounded, or μ₀ Ω_out^k in the bisimulation
    #: semantics (k the net expansions Theorem 2 admits; set by the pipeline)
    mu_max: float = float("inf")
    refine: int = 3  # abstractions.refinement.DEFAULT_ROUNDS (tests/test_refinement.py)
    #: ``mu0 = "auto"``: the pipeline chooses μ₀ (``mu0`` is 1 until then;
    #: :data:`dqverify.abstractions.regions.AUTO_MU`)
    mu0_auto: bool = False


@dataclass(frozen=True, eq=False)
class Conditions:
    """The quantities of Theorems 1-2 ([conditions], or the dynamic table's values): the
    precision ε, the quantizer's error bound Λ (per coordinate), μ₀, η₀, Ω_in and Ω_out."""

    epsilon: float
    Lambda: np.ndarray
    mu0: float = 1.0
    eta0: float = 1.0
    omega_in: float = 1.0
    omega_out: float = 1.0


@dataclass(frozen=True, eq=False)
class CertificateOptions:
    """How the δ-GAS certificate is searched and proven ([conditions] keys): the metric
    ("auto", "quadratic", "weighted_inf"), a user metric P or weights (checked by the proof,
    never trusted), the rate κ the proof must establish, and the proof's budget."""

    metric: str = "auto"
    P: np.ndarray | None = None
    weights: np.ndarray | None = None
    kappa: float | None = None
    max_boxes: int = DEFAULT_MAX_BOXES
    max_depth: int = DEFAULT_MAX_DEPTH


@dataclass
class Problem:
    """Everything a run needs, validated: the system and its sampling, the state and input
    grids, the growth bound, the named sets, the formula and its task, the abstraction's
    kind and options, the simulation and the execution ([execution]: memory limit, tiles,
    scheduler, spill folder)."""

    name: str
    file: str
    system: ControlSystem
    tau: float
    substeps: int
    state_lower: np.ndarray
    state_upper: np.ndarray
    state_eta: np.ndarray
    periodic: tuple
    input_lower: np.ndarray
    input_upper: np.ndarray
    input_eta: np.ndarray
    growth_kind: str
    growth_fn: object  # casadi Function (r, x, u) or None
    growth_depends_on_state: tuple
    sets: dict
    formula: object
    formula_text: str
    task: object
    exclude: tuple = ()
    semantics: str = "refinement"
    initial: np.ndarray | None = None
    kind: str = "uniform"
    #: the [abstraction.dynamic] options (kind "dynamic"), or None
    dynamic: DynamicOptions | None = None
    #: Theorems 1-2's quantities, or None (no [conditions] and no dynamic table)
    conditions: Conditions | None = None
    #: the δ-GAS certificate's search and proof options (``dqverify conditions --max-boxes``)
    certificate_options: CertificateOptions = field(default_factory=CertificateOptions)
    compare_bisimulation: bool = False
    max_steps: int = 1000
    sim_substeps: int = 10
    sim_check_points: int = 10
    #: ``[specification] between_samples``: "sampled" (the verdict is about the sampling
    #: instants; between them the simulation checks) or "proven" (flow pipes,
    #: :mod:`dqverify.abstractions.pipes`: what must hold at all times is proven between
    #: samples too)
    between_samples: str = "sampled"
    #: why ``between_samples`` is what it is (the spec's key, or the default's rule)
    between_rule: str = ""
    #: ``[abstraction] post``: "validated" (the RK4 post's integration error is bounded and
    #: added to every successor box, :mod:`dqverify.systems.validated`) or "rk4" (covered only
    #: by the margin z, as in SCOTS); ``post_rule`` says why (the spec, or the default's rule)
    post: str = "rk4"
    post_rule: str = ""
    #: the spec names ``post`` (a bound that cannot be proven is then bad input; under the
    #: default the post falls back to "rk4", logged and reported)
    post_explicit: bool = False
    description: str = ""
    raw: dict = field(default_factory=dict, repr=False)
    #: memory limit of the resource guard in bytes (None: a fraction of the available
    #: memory; see dqverify.resources)
    max_memory: int | None = None
    #: [execution] tile_cells: solve in tiles of this many cells (None: tiles only when the
    #: in-memory estimate exceeds max_memory; dqverify.abstractions.tiles)
    tile_cells: int | None = None
    #: [execution] scheduler / --scheduler: ("local", N) or ("address", "tcp://...") to run
    #: the tiles on a dask.distributed cluster (dqverify.distributed); None: in process
    scheduler: tuple | None = None
    #: whether ``raw`` alone defines the problem (False: a system object was given to
    #: parse_spec), i.e. whether dask workers can rebuild it from the parsed TOML
    spec_from_data: bool = True
    #: [execution] representation: how a uniform abstraction's boxes are kept — "boxes"
    #: (stored per pair), "factored" (block tables of a decoupled system, assembled on the
    #: fly: dqverify.abstractions.factored), or "auto" (factored where the problem allows it —
    #: a decoupled system, the automatic growth bound — for a safety automaton always, for
    #: reach and until where the stored boxes exceed the memory limit)
    representation: str = "auto"
    #: folder of the tiles' memory-mapped arrays (--spill-dir; None: a temporary folder)
    spill_dir: str | None = None
    #: SCOTS's measurement error bound z (n,), or None (z = η/10¹⁰ as SCOTS's default)
    measurement_error: np.ndarray | None = None
    #: bounds (lower, upper) of an additive disturbance d on dx/dt, or None. ``system`` is
    #: then the *nominal* system f + (lower + upper)/2 and the growth bounds add the radius
    #: w = (upper − lower)/2 (docs/soundness.md)
    disturbance: tuple | None = None
    #: where the state / input lattice is anchored: points origin + kη (``[state_space]
    #: origin``), or None for SCOTS's multiples of η
    state_origin: np.ndarray | None = None
    input_origin: np.ndarray | None = None
    #: what the parser warned about (the default anchoring dropping lattice points, ...)
    warnings: tuple = ()
    #: the sets over the inputs (name → InputSet), atoms of the formula's invariants
    input_sets: dict = field(default_factory=dict)
    #: the invariants ψ(x, u) of the formula's G (...) conjuncts over input atoms, enforced by
    #: restricting each cell's inputs (``formula`` is then the state formula)
    input_invariants: tuple = ()

    def state_grid(self) -> UniformGrid:
        """The uniform grid of the state space (its anchoring, its periodic coordinates)."""
        return UniformGrid.lattice(self.state_lower, self.state_upper, self.state_eta,
                                   self.periodic, self.state_origin)

    def input_grid(self) -> UniformGrid:
        """The input lattice's grid: its centres are the inputs the abstraction offers."""
        return UniformGrid.lattice(self.input_lower, self.input_upper, self.input_eta, None,
                                   self.input_origin)

    @property
    def disturbance_radius(self) -> np.ndarray | None:
        """w = (upper − lower)/2 of the disturbance, or None."""
        if self.disturbance is None:
            return None
        return (self.disturbance[1] - self.disturbance[0]) / 2.0
