"""The one-direction pipeline: Problem → kernels → abstraction → controller.

:func:`solve` runs the stages and returns a :class:`Solution`;
:func:`dqverify.checks.simulate.simulate` then checks the controller on the real
dynamics. Stage timings are measured here; long stages log progress
(``logging`` at INFO; the CLI prints it on stderr).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time

import numpy as np

from . import plugins
from .abstractions.dynamic import DynamicModel, build_dynamic, region_lattice
from .abstractions.explicit import ExplicitModel
from .abstractions.factored import FactoredBoxes, decoupled_blocks
from .abstractions.guide import guide_path_of
from .abstractions.pipes import (
    CHUNK_PAIRS,
    DEFAULT_BUDGET,
    MAX_PIECES,
    PipeBudget,
    PipeCheck,
    PipeFilter,
    budget_message,
    keep_safe_pairs,
)
from .abstractions.quantizer import UniformQuantizer
from .abstractions.refinement import (
    GROWTH,
    ZOOM,
    ChainRefinement,
    RefinementRound,
    win_fractions,
)
from .abstractions.regions import AUTO_MU, coarsest_mu, first_region
from .abstractions.tiles import TilePlan, fixed_bytes, plan_tiles, release, tile_ranges
from .abstractions.uniform import _index_dtype
from .checks.automaton_loop import (
    check_formula,
    check_parity,
    check_steady,
    closed_loop,
)
from .checks.certify import certify
from .checks.diagnose import diagnose, diagnose_on_the_fly
from .checks.growth_check import enclose_sample, sample_dynamic, sample_growth
from .checks.modelcheck import model_check
from .checks.results import (
    BisimulationComparison,
    ControllerCheck,
    Execution,
    GrowthCheck,
)
from .checks.simulate import simulate
from .distributed import Cluster, solve_remote
from .errors import (
    EnclosureError,
    InvalidRegion,
    InvalidSpec,
    ResourceLimit,
    SoundnessAlarm,
    UnsupportedFormula,
)
from .games.automata import task_of
from .games.fixpoints import predecessor_index
from .games.fixpoints.memory import explicit_synthesis_bytes, synthesis_bytes
from .games.formula import (
    always_holds,
    between_samples_obligation,
    box_letters,
    label,
    letters_between,
)
from .games.onthefly import MAX_SWEEP_PRIORITIES, is_safety_automaton, sweep_priorities
from .games.synthesize import synthesize
from .progress import stage
from .resources import (
    LIBRARY_BASELINE,
    check_memory,
    describe_pairs,
    format_bytes,
    memory_limit,
    pairs_estimate,
    peak_memory,
    resident_memory,
)
from .solution import DynamicSolution, Solution
from .stability.conditions import certificate_of, check_conditions_of
from .stability.lyapunov import theorem2
from .symbolic import (
    auto_table_of,
    cell_masks,
    chosen_model,
    factored_abstraction,
    input_lattice,
    input_restriction,
    measurement_margin,
    post_error_of,
    problem_kernels,
    uniform_abstraction,
    uniform_labels,
)
from .systems.growth import auto_growth_affine
from .systems.kernels import compile_seconds

__all__ = ["DynamicSolution", "Solution", "cell_masks", "input_lattice", "solve", "solve_dynamic"]

log = logging.getLogger(__name__)


def _choose_semantics(problem, regions=None, cert=None):
    """("refinement" | "bisimulation", conditions result or None) for the spec's semantics.

    ``bisimulation`` is accepted only with a proven δ-GAS certificate and Theorem 1 holding;
    otherwise the run stops (InvalidSpec, exit 2) naming the failed condition. ``auto``
    falls back to the refinement semantics.
    """
    if problem.semantics == "refinement":
        return "refinement", None
    cond = check_conditions_of(problem, regions, cert)
    if cond.bisimulation_certified:
        return "bisimulation", cond
    if problem.semantics == "auto":
        log.info("semantics 'auto': the bisimulation conditions fail; using refinement")
        return "refinement", cond
    cert = cond.certificate
    if not cert.proven:
        why = f"no proven δ-GAS certificate ({cert.reason}; best κ = {cert.kappa:.4g})"
    elif cond.theorem1 is None:
        why = "no [conditions] table"
    else:
        t1 = cond.theorem1
        why = (f"Theorem 1 fails: margin {t1.margin_min:.4g} of {t1.quantity} "
               f"(β(ε,τ) = {t1.beta:.4g}, ε = {cond.epsilon}"
               + (f", regions {t1.failing_regions[:10]}" if t1.regions > 1 else "") + ")")
    raise InvalidSpec(f"semantics 'bisimulation' refused: {why}", file=problem.file,
                      key="abstraction.semantics")


def memory_states(task) -> int:
    """Memory values of the controller of ``task`` (the Q of the synthesis arrays)."""
    if task.kind == "reach_safe":
        return 2
    if task.kind == "recurrence":
        return max(1, len(task.targets) + len(task.responses)) * 2 ** len(task.responses)
    return 1


#: the product game's bytes per (automaton state, pair) at most: its pair flags and ids (bool and
#: int32 per state and pair), the attractors' copies of the flags, and the closed loop's model
#: check; measured 7.3 (vehicle3d_slow) and 14.5 (vehicle_sequence) by benchmarks/memory_guard.py
PRODUCT_BYTES_PER_PAIR = 16


#: bytes per cell of the factored route besides the per-state arrays: the cells' letter
#: classes and labels and their temporaries (np.unique over 64-bit keys), measured on
#: quadrotor4d (docs/performance.md, "Decoupled systems")
FACTORED_BYTES_PER_CELL = 64
#: bytes per (automaton state, cell) of the sweeps: the live flags of two sweeps and the
#: witnesses, the controller's inputs and winning flags (a factored run adds the checks' boxes
#: of the chosen pairs, 2 × n coordinates each, counted apart)
FACTORED_BYTES_PER_NODE = 13


#: bytes per (automaton state, cell) and recursion frame of Zielonka's sweeps: the frame's
#: sub-game, removed-attractor, top, attractor and winning masks (one byte each)
PARITY_BYTES_PER_NODE_FRAME = 10


#: bytes per (cell, input) pair, besides 16 per state coordinate, of the flow pipes' per-pair
#: arrays of a dynamic model (pair ids, inputs, the centres, integer coordinates and class
#: keys; :func:`dqverify.abstractions.pipes.keep_safe_pairs`), measured on vehicle_sequence
#: (benchmarks/memory_guard.py)
PIPE_BYTES_PER_PAIR = 16
#: bytes per pair of a :class:`~dqverify.abstractions.pipes.PipeFilter` chunk (pair ids,
#: cells, inputs, the enabled test and the verdicts), and of its batches (the pipes of a
#: batch, moved: bounded by the batch size whatever the grid)
FILTER_BYTES_PER_PAIR = 48
FILTER_BATCH_BYTES = 160 * 2 ** 20


def _pipe_bytes(problem, pairs: int, n: int) -> int:
    """The flow pipes' per-pair arrays of a dynamic model under ``between_samples =
    "proven"`` (0 otherwise)."""
    if problem.between_samples != "proven" or problem.system.discrete:
        return 0
    classes = 4 if letters_between(problem.task, problem.formula) else 0
    return (PIPE_BYTES_PER_PAIR + classes + 16 * n) * pairs


def _filter_bytes(problem, grid, M: int) -> int:
    """The :class:`PipeFilter` of a uniform run under ``between_samples = "proven"`` (0
    otherwise): a chunk of pairs, a batch, and the pipes kept per class where some coordinate
    is translation invariant (at most :data:`MAX_PIECES` boxes each)."""
    if problem.between_samples != "proven" or problem.system.discrete:
        return 0
    inv = np.zeros(grid.n, bool)
    inv[list(problem.system.translation_invariant_dims())] = True
    kept = 0
    if inv.any():
        classes = M * int(np.prod(grid.npts[~inv], dtype=np.float64))
        kept = classes * (MAX_PIECES * 16 * grid.n + 9)
    classes = 4 * grid.size * M if letters_between(problem.task, problem.formula) else 0
    return (FILTER_BYTES_PER_PAIR * min(grid.size * M, CHUNK_PAIRS) + FILTER_BATCH_BYTES
            + kept + classes)


def _sweep_bytes(Q: int, N: int, dpa=None) -> int:
    """The arrays of the sweeps (:mod:`dqverify.games.onthefly`) over Q automaton states
    (1 for reach) and N cells; for a parity automaton ``dpa`` that is not a safety automaton,
    also the masks of each of Zielonka's recursion frames (one per priority, and the
    outermost)."""
    need = FACTORED_BYTES_PER_CELL * N + FACTORED_BYTES_PER_NODE * Q * N
    if dpa is not None and not is_safety_automaton(dpa):
        need += PARITY_BYTES_PER_NODE_FRAME * (sweep_priorities(dpa) + 1) * Q * N
    return need


def _by_sweeps(task) -> bool:
    """The automaton of ``task`` is solved by sweeps on boxes (:mod:`dqverify.games.onthefly`):
    a safety automaton, or a parity automaton with few enough priorities."""
    return (task.kind == "automaton"
            and sweep_priorities(task.automaton) <= MAX_SWEEP_PRIORITIES)


def uniform_estimate(problem, grid) -> tuple:
    """(bytes, inputs) of a uniform run of ``problem`` on ``grid``: the libraries' baseline
    (:data:`dqverify.resources.LIBRARY_BASELINE`), the abstraction and synthesis arrays
    (:func:`dqverify.resources.pairs_estimate`). A formula solved through its automaton of Q
    states is solved by sweeps (:mod:`dqverify.games.onthefly`): the stored boxes and the
    per-cell and per-(automaton state, cell) arrays only (:func:`_sweep_bytes`); past
    :data:`~dqverify.games.onthefly.MAX_SWEEP_PRIORITIES` priorities, on the product game,
    whose per-(automaton state, pair) arrays are bounded by :data:`PRODUCT_BYTES_PER_PAIR`
    bytes each (docs/performance.md, "The memory guard")."""
    ig = problem.input_grid()
    idx = np.dtype(_index_dtype(grid)).itemsize
    task = problem.task
    if _by_sweeps(task):
        dpa = task.automaton
        need = (LIBRARY_BASELINE + 2 * grid.n * idx * grid.size * ig.size
                + _sweep_bytes(dpa.n_states, grid.size, dpa)
                + _filter_bytes(problem, grid, ig.size))
        return need, ig.size
    need = LIBRARY_BASELINE + pairs_estimate(grid.size, ig.size, grid.n, idx,
                                             memory_states(task))
    need += _filter_bytes(problem, grid, ig.size)
    if task.kind == "automaton":
        need += _product_bytes(task.automaton.n_states, grid.size * ig.size)
    return need, ig.size


def _product_bytes(Q: int, pairs: int) -> int:
    """The product game's arrays over Q automaton states and ``pairs`` (state, input) pairs:
    at most :data:`PRODUCT_BYTES_PER_PAIR` per (automaton state, pair), and 8 per pair."""
    return (Q * PRODUCT_BYTES_PER_PAIR + 8) * pairs


def tile_plan(problem, grid):
    """The tiling of a uniform run (:func:`dqverify.abstractions.tiles.plan_tiles`), or None
    where it runs in memory."""
    import numba
    ig = problem.input_grid()
    budget = problem.max_memory
    if budget is None and problem.tile_cells is None:
        need, _ = uniform_estimate(problem, grid)
        limit, _ = memory_limit(None)
        if need <= limit:
            return None
        budget = limit  # beyond the default limit: tiles rather than a refusal
    return plan_tiles(grid, ig.size, np.dtype(_index_dtype(grid)).itemsize,
                      memory_states(problem.task), budget, problem.tile_cells,
                      problem.spill_dir, numba.get_num_threads())


def guard_uniform(problem, grid, plan=None) -> None:
    """Refuse (before any allocation) a uniform abstraction larger than the memory limit: the
    whole in-memory estimate, or with ``plan`` (tiles) the arrays kept per cell and the free
    disk space for the spilled tiles."""
    need, inputs = uniform_estimate(problem, grid)
    key = "state_space.eta" if grid.size >= inputs else "input_space.eta"
    if plan is None:
        check_memory(need, describe_pairs(grid.size, inputs), problem.max_memory,
                     file=problem.file, key=key)
        return
    import numba
    if not plan.ranges:
        fixed = fixed_bytes(grid.size, inputs, memory_states(problem.task),
                            numba.get_num_threads())
        raise ResourceLimit(f"needs about {format_bytes(fixed)} in memory even when solved in "
                            f"tiles (the arrays kept per cell of {describe_pairs(grid.size, inputs)}"
                            f", besides about 350 MB for the libraries); limit "
                            f"{format_bytes(plan.budget)} ({memory_limit(problem.max_memory)[1]})",
                            file=problem.file,
                            key=key)
    if problem.task.kind == "automaton" and not _by_sweeps(problem.task):
        raise InvalidSpec(f"the automaton has {sweep_priorities(problem.task.automaton)} "
                          f"priorities: its game is solved on the product in memory, which "
                          f"does not run tiled; tiles take at most {MAX_SWEEP_PRIORITIES} "
                          f"(raise --max-memory or remove [execution] tile_cells)",
                          file=problem.file, key="specification.formula")
    if problem.scheduler is not None:
        return  # the tiles are spilled on the dask workers (the plan is redrawn for them)
    import shutil
    free = shutil.disk_usage(plan.spill.root).free
    if need > free:
        plan.spill.close()
        raise ResourceLimit(f"the tiles of {describe_pairs(grid.size, inputs)} need about "
                            f"{format_bytes(need)} of disk in {plan.spill.root}; "
                            f"{format_bytes(free)} free (--spill-dir)", file=problem.file,
                            key=key)


def factored_task(problem):
    """The task a factored run solves: reach and until by their levels, a formula solved
    through its automaton as it is, and every other fixed shape through its automaton
    (translated here: the sweeps solve any parity automaton, the other fixed points need
    stored boxes); None where the formula cannot be translated (an automaton file gives no
    fixed shape, so only a formula can be)."""
    task = problem.task
    if task.kind == "automaton" or task.kind in ("reach", "until"):
        return task
    if problem.formula is None:
        return None
    try:
        return task_of(problem.formula, "automaton")
    except (UnsupportedFormula, ResourceLimit):
        return None


def factored_route(problem, grid) -> tuple:
    """(blocks, "") where ``problem`` can run on a factored abstraction
    (:mod:`dqverify.abstractions.factored`, :mod:`dqverify.games.onthefly`), else (None, why
    not)."""
    task = factored_task(problem)
    if task is None:
        return None, (f"the fixed shape {problem.task.kind!r} has no automaton here (its "
                      "translation exceeds the translator's bounds)")
    if task.kind == "automaton" and not _by_sweeps(task):
        return None, (f"the automaton has {sweep_priorities(task.automaton)} priorities; a "
                      f"factored abstraction solves at most {MAX_SWEEP_PRIORITIES}")
    if problem.semantics != "refinement":
        return None, ("a factored abstraction is built in the refinement semantics only (yet), "
                      f"not {problem.semantics!r}")
    if problem.growth_kind != "auto":
        return None, ("a factored abstraction needs the automatic growth bound ([growth_bound] "
                      f'kind = "auto"), not kind {problem.growth_kind!r}')
    if problem.input_invariants:
        return None, "input sets in the formula are solved on stored boxes only"
    if problem.scheduler is not None or problem.tile_cells is not None:
        return None, "a factored abstraction runs in one process, untiled"
    blocks, why = decoupled_blocks(problem.system)
    if blocks is None:
        return None, why
    return blocks, ""


def factored_estimate(problem, grid) -> int:
    """Bytes of a factored run: the libraries' baseline, the per-cell and per-(automaton
    state, cell) arrays (:data:`FACTORED_BYTES_PER_CELL`, :data:`FACTORED_BYTES_PER_NODE`) and
    the boxes of the chosen pairs the independent checks recompute."""
    task = factored_task(problem)
    dpa = task.automaton if task.kind == "automaton" else None
    Q = 1 if dpa is None else dpa.n_states
    N, n = grid.size, grid.n
    idx = np.dtype(_index_dtype(grid)).itemsize
    return int(LIBRARY_BASELINE + _sweep_bytes(Q, N, dpa) + 2 * n * idx * Q * N)


def representation_of(problem, grid) -> tuple:
    """("boxes" | "factored", blocks): the representation a uniform run uses. Where the problem
    allows block tables (:func:`factored_route`), "auto" takes them for a formula solved
    through its automaton (the same winning region as on stored boxes at a fraction of the
    time and memory: quadrotor4d at η = (0.25, 0.2), 1.6 s and 247 MB against 14 s and
    1.75 GB), and for the fixed shapes where the stored boxes exceed the memory limit (in
    memory their fixed points also give the permissive table; on block tables the shapes
    other than reach and until go through their automaton). Under ``between_samples =
    "proven"`` an automaton formula too takes block tables only where the stored boxes exceed
    the memory limit: the flow pipes disable pairs of stored boxes, and block tables would make
    the default "sampled". "factored" asked for where it is not allowed is bad input."""
    if problem.representation == "boxes" or problem.kind != "uniform":
        return "boxes", None
    blocks, why = factored_route(problem, grid)
    if blocks is None:
        if problem.representation == "factored":
            raise InvalidSpec(f"no factored abstraction: {why}", file=problem.file,
                              key="execution.representation")
        return "boxes", None
    proven = problem.between_samples == "proven" and not problem.system.discrete
    if problem.representation == "factored" or (problem.task.kind == "automaton"
                                                 and not proven):
        return "factored", blocks
    need, _ = uniform_estimate(problem, grid)
    limit, _ = memory_limit(problem.max_memory)
    return ("factored", blocks) if need > limit else ("boxes", None)


def run_estimate(problem, grid) -> tuple:
    """(bytes, representation, blocks) of the run ``problem`` would make: the factored
    estimate (:func:`factored_estimate`) where :func:`representation_of` picks block tables,
    else the stored boxes' (:func:`uniform_estimate`). What ``dqverify check`` prints."""
    rep, blocks = representation_of(problem, grid)
    if rep == "factored":
        return factored_estimate(problem, grid), rep, blocks
    return uniform_estimate(problem, grid)[0], rep, None


def solve(problem) -> Solution:
    """Build the uniform abstraction of ``problem`` and synthesize its controller."""
    t_start, peak0 = time.perf_counter(), peak_memory()
    timings = {}
    grid = problem.state_grid()
    _, blocks = representation_of(problem, grid)  # blocks: the run is factored
    plan = None
    task = factored_task(problem) if blocks is not None else problem.task
    if task is not problem.task:
        log.info("the fixed shape %r is solved through its parity automaton on the block "
                 "tables", problem.task.kind)
        problem = dataclasses.replace(problem, task=task)
    if blocks is None:
        plan = tile_plan(problem, grid)
        guard_uniform(problem, grid, plan)
    else:
        check_memory(factored_estimate(problem, grid),
                     f"{describe_pairs(grid.size, problem.input_grid().size)} as "
                     f"{len(blocks)} block tables", problem.max_memory, file=problem.file)
    inputs = input_lattice(problem)
    log.info("grid %s = %d cells, %d inputs%s", "x".join(map(str, grid.npts)), grid.size,
             len(inputs), "" if blocks is None else (
                 f": factored into {len(blocks)} blocks (" + "; ".join(
                     "(" + ", ".join(problem.system.state_names[k] for k in d) + ")"
                     for d, _ in blocks) + ")"))
    if plan is not None:
        log.info("tiles: %d of at most %d cells, spilled to %s (%s)", plan.n_tiles,
                 max(c1 - c0 for c0, c1 in plan.ranges), plan.spill.root, plan.reason)

    kern = problem_kernels(problem, timings)

    semantics, conditions = _choose_semantics(problem)
    cluster = None
    if problem.scheduler is not None:
        cluster, plan = _start_cluster(problem, grid, plan)
    try:
        return _solve_uniform(problem, grid, inputs, kern, semantics, conditions, plan,
                              cluster, timings, t_start, blocks, peak0)
    finally:
        if cluster is not None:
            cluster.close()


def check_distributable(problem) -> None:
    """Refuse (exit 2) a distributed run that cannot be one: a system given as a Python object
    (the workers rebuild the problem from the spec), or a formula solved through an
    automaton."""
    if not problem.spec_from_data:
        raise InvalidSpec("a distributed run rebuilds the problem on each worker from the spec "
                          "text: give the system in the spec's [system] table (not as a Python "
                          "object)", file=problem.file, key="execution.scheduler")
    if problem.task.kind == "automaton" and not _by_sweeps(problem.task):
        raise InvalidSpec(f"the automaton has {sweep_priorities(problem.task.automaton)} "
                          f"priorities: its game is solved on the product in one process, "
                          f"which does not run distributed; dask runs take at most "
                          f"{MAX_SWEEP_PRIORITIES} (remove --scheduler / [execution] "
                          f"scheduler)", file=problem.file, key="specification.formula")


def _start_cluster(problem, grid, plan):
    """The dask cluster of ``problem.scheduler`` and the tiles of the run on it (the plan's,
    or one slab-aligned tile per worker)."""
    check_distributable(problem)
    cluster = Cluster(problem.scheduler)
    try:
        W = len(cluster.workers)
        if plan is None or plan.n_tiles < W:
            slab = int(grid.strides[grid.n - 1])
            per = -(-grid.size // W)
            per = max(slab, -(-per // slab) * slab) if grid.size >= W * slab else max(1, per)
            ranges = tile_ranges(grid.size, per)
        else:
            ranges = plan.ranges
        if plan is not None and plan.spill is not None:
            plan.spill.close()  # the tiles are spilled on the workers, not here
        plan = TilePlan(ranges, None, 0 if plan is None else plan.budget,
                        f"dask {cluster.name}")
        log.info("dask: %d tiles of at most %d cells on %d workers (%s)", plan.n_tiles,
                 max(c1 - c0 for c0, c1 in ranges), W, cluster.name)
    except BaseException:
        cluster.close()
        raise
    return cluster, plan


def _restrict_inputs(problem, boxes, inner, outer, inputs, plan, cluster) -> int | None:
    """The formula's invariants over input atoms: each cell keeps the inputs with which they
    hold at every point of it (:func:`dqverify.symbolic.input_restriction`); the others are
    disabled in the boxes. Returns the pairs disabled, or None without invariants."""
    if not problem.input_invariants:
        return None
    if plan is not None or cluster is not None:
        raise InvalidSpec("input sets in the formula are solved in memory only (yet): the "
                          "problem would run in tiles or on dask; raise --max-memory",
                          file=problem.file, key="specification.formula")
    off = boxes.restrict(input_restriction(problem, inner, outer, inputs))
    log.info("input invariants %s: %d (cell, input) pairs disabled",
             ", ".join(str(f) for f in problem.input_invariants), off)
    return off


def _letters(problem):
    """``letters(lo, hi)`` of the automaton's atoms where ``between_samples = "proven"``
    follows the automaton through the letters between samples (None elsewhere)."""
    if not letters_between(problem.task, problem.formula):
        return None
    return box_letters(problem.task.automaton.atoms, problem.sets, problem.periodic,
                       problem.state_lower, problem.state_upper)


def _always(problem):
    """``holds(lo, hi)`` of what must hold at all times between samples (the spec parser has
    refused the formulas for which there is none, :func:`between_samples_obligation`)."""
    preds, _ = between_samples_obligation(problem.task, problem.formula)
    return always_holds(preds, problem.sets, problem.periodic, problem.state_lower,
                        problem.state_upper)


def _pipes_apply(problem, blocks, cluster=None) -> tuple:
    """(the flow pipes run, why not under the default): ``between_samples = "proven"`` on
    stored boxes (in memory, in tiles, on dask workers). Block tables store no per-pair rows
    to disable: the spec's own "proven" is bad input there; the default falls back to
    "sampled", with a warning and the reason in the report. The letters between samples
    (:func:`_letters`) are recorded per pair in this process: not on dask workers."""
    if problem.between_samples != "proven" or problem.system.discrete:
        return False, ""
    where = ("block tables" if blocks is not None else
             "dask workers" if cluster is not None and _letters(problem) is not None else None)
    if where is None:
        return True, ""
    what = ("the flow pipes disable pairs of stored boxes" if blocks is not None else
            "the letters the flow shows between samples are recorded per pair in this "
            "process")
    if problem.between_rule != "default":
        raise InvalidSpec(f"between_samples = \"proven\": {what}, and this run uses {where}: "
                          f"raise the memory limit (or leave out the cluster), or use "
                          f"\"sampled\"", file=problem.file,
                          key="specification.between_samples")
    why = f"default \"proven\" fell back to \"sampled\": {what}, and this run uses {where}"
    log.warning("warning: %s", why)
    return False, why


def _pipe_filter(problem, grid, inputs, kern, semantics, post):
    """The :class:`PipeFilter` of a uniform run (None: the default fell back to "sampled",
    the enclosures failing, :func:`_pipes_or_fallback`)."""
    return _pipes_or_fallback(problem, lambda: PipeFilter(
        problem, grid, kern, inputs, _always(problem), post,
        _pipe_half(problem, grid.n, semantics), _budget(problem), _letters(problem)))


def _pipe_result(problem, filt):
    """The :class:`PipeCheck` of a filter that ran, or None where the default's budget
    stopped it (logged: the run is "sampled")."""
    if filt is None:
        return None
    if filt.over_budget is not None:
        log.warning("warning: default between_samples = \"proven\" falls back to "
                    "\"sampled\": %s", filt.over_budget)
        return None
    return filt.check()


def _remote_budget(problem, filt, excluded):
    """``filt`` where the default's budget allows the pipes of a dask run, else None (logged:
    "sampled"). The enabled pairs are known only on the workers, so the budget counts the
    classes of every pair of a cell that is not excluded (an upper bound)."""
    if filt.budget is None:
        return filt
    C = filt.classes_bound(excluded)
    if C * filt.k <= filt.budget:
        return filt
    log.warning("warning: default between_samples = \"proven\" falls back to \"sampled\": "
                "%s (at most, counted before the workers build the boxes)",
                budget_message(C, filt.k, filt.budget))
    return None


def _pipe_half(problem, n, semantics):
    """The half-widths the flow pipes start from: the cells' (None) in the refinement
    semantics; in the bisimulation semantics ε per coordinate, a box around the centre q that
    holds every state x with ‖x − q‖ ≤ ε (in any p-norm), the states related to q."""
    return None if semantics != "bisimulation" else np.full(n, _epsilon(problem))


def _budget(problem):
    """The pipes' budget: :data:`DEFAULT_BUDGET` pieces under the default, none when the spec
    asks for "proven"."""
    return DEFAULT_BUDGET if problem.between_rule == "default" else None


def _pipes_or_fallback(problem, build):
    """``build()`` (the flow pipes), or None under the default ``between_samples`` when their
    enclosures cannot be found (f not finite or unbounded somewhere on the state space) or
    they exceed the default's budget (:class:`PipeBudget`): the run is then "sampled", with a
    warning. The spec's own "proven" makes an enclosure failure bad input."""
    try:
        return build()
    except PipeBudget as e:
        log.warning("warning: default between_samples = \"proven\" falls back to \"sampled\": "
                    "%s", e)
        return None
    except EnclosureError as e:
        if problem.between_rule != "default":
            raise InvalidSpec(f"between_samples = \"proven\": the flow pipes cannot be "
                              f"enclosed: {e} (is f finite and bounded on the state space?); "
                              f"use \"sampled\"", file=problem.file,
                              key="specification.between_samples") from None
        log.warning("warning: default between_samples = \"proven\" falls back to \"sampled\": "
                    "the flow pipes cannot be enclosed (%s)", e)
        return None


def _post_error(problem, lo, hi, inputs, semantics, timings):
    """The proven error bound of the nominal posts (``post = "validated"``) for centres in
    [lo, hi], or None (``"rk4"``; the bisimulation semantics, whose Δ₂(q, u) = Q(x(τ, q, u))
    is the RK4 post by definition; a map); logged and timed as the stage ``post_s``."""
    if semantics != "refinement" or problem.system.discrete:
        return None
    t = time.perf_counter()
    pe = post_error_of(problem, lo, hi, inputs)
    if pe is not None:
        timings["post_s"] = time.perf_counter() - t
        log.info("validated post: the RK4 error is at most %s (proven, %d round%s, %.3f s)",
                 ", ".join(f"{v:.3g}" for v in pe.bound), pe.rounds, "s" * (pe.rounds != 1),
                 pe.seconds)
    return pe


def _log_pipes(pipes) -> None:
    log.info("flow pipes (%d pieces per period): %d of %d enabled pairs may leave what must "
             "hold at all times between samples, disabled (%.3f s)", pipes.pieces,
             pipes.disabled, pipes.pairs, pipes.seconds)


def _stage(timings, key, t, c) -> None:
    """timings[key]: the stage's wall time since ``t`` less the numba compilation that happened
    inside it (since ``compile_seconds()`` read ``c``), which goes to timings["compile_s"]:
    a first run's compilation is counted as compilation, never as synthesis."""
    comp = compile_seconds() - c
    timings[key] = time.perf_counter() - t - comp
    timings["compile_s"] = timings.get("compile_s", 0.0) + comp


def _solve_uniform(problem, grid, inputs, kern, semantics, conditions, plan, cluster, timings,
                   t_start, blocks=None, peak0: int = 0):
    """Abstraction, synthesis and checks of a uniform run: stored boxes (in memory, in the
    tiles of ``plan``, or on the dask ``cluster``) or, with ``blocks``, block tables whose
    games are solved on the fly."""
    proven, fallback = _pipes_apply(problem, blocks, cluster)
    post = _post_error(problem, grid.first, grid.last, inputs, semantics, timings)
    filt = _pipe_filter(problem, grid, inputs, kern, semantics, post) if proven else None
    t, c = time.perf_counter(), compile_seconds()
    with _enclosure_errors(problem), stage("building the abstraction"):
        if blocks is not None:
            boxes, inner, outer = factored_abstraction(problem, grid, inputs, kern, blocks,
                                                       semantics, post_error=post)
        elif cluster is None:
            boxes, inner, outer = uniform_abstraction(problem, grid, inputs, kern, semantics,
                                                      tiles=plan, post_error=post, pipes=filt)
        else:
            inner, outer, excluded = uniform_labels(problem, grid, semantics)
            if filt is not None:
                filt = _remote_budget(problem, filt, excluded)
            boxes = solve_remote(problem, grid, inputs, semantics, plan, cluster,
                                 auto_table_of(problem, grid, inputs), excluded,
                                 pipes=False if filt is None else
                                 _pipe_half(problem, grid.n, semantics))
            if filt is not None:
                filt = boxes.pipes  # the workers' checks, joined
    _stage(timings, "abstraction_s", t, c)
    pipes = filt if isinstance(filt, PipeCheck) else _pipe_result(problem, filt)
    pipe_letters = filt.letter_result() if pipes is not None and isinstance(
        filt, PipeFilter) else None
    if pipes is not None:  # the pipes ran inside the build: their time is their own stage
        _log_pipes(pipes)
        timings["pipes_s"] = pipes.seconds
        timings["abstraction_s"] = max(0.0, timings["abstraction_s"] - pipes.seconds)
    check_nonfinite(problem, boxes.nonfinite_pairs,
                    int((~boxes.excluded).sum()) * boxes.n_inputs)
    log.info("abstraction: %d transitions in %.3f s%s", boxes.n_transitions,
             timings["abstraction_s"], "" if blocks is None else
             f" ({len(blocks)} block tables, {boxes.nbytes():,} bytes)")
    with stage("sampling the growth bound"):
        growth_check = check_growth_sampling(problem, grid, inputs, kern, boxes, semantics, post)
    restricted = _restrict_inputs(problem, boxes, inner, outer, inputs, plan, cluster)

    t, c = time.perf_counter(), compile_seconds()
    memory, index = None, None
    if plan is None and cluster is None and blocks is None:  # stored boxes in memory
        with stage("indexing the transitions"):
            if problem.task.kind != "automaton":
                index = predecessor_index(boxes)
            memory = _guard_synthesis(problem, grid, boxes, index, peak0)
    with stage(f"synthesis ({problem.task.kind})"):
        ctrl = synthesize(problem.task, boxes, inner, outer, index=index,
                          pipe_letters=pipe_letters)
    del index
    _stage(timings, "synthesis_s", t, c)
    log.info("synthesis (%s%s): domain %d cells in %.3f s", problem.task.kind,
             "" if blocks is None else ", on the fly", ctrl.domain_size, timings["synthesis_s"])
    timings["total_s"] = time.perf_counter() - t_start
    sol = Solution(problem, grid, inputs, kern, boxes, ctrl, inner, outer, timings,
                   semantics=semantics, conditions=conditions, growth_check=growth_check,
                   inputs_restricted=restricted, pipes=pipes, post=post,
                   between_fallback=fallback, pipe_letters=pipe_letters)
    sol.controller.sets = sol.problem.sets  # letters on boundary cells (automaton memory)
    with stage("checking the controller independently"):
        _independent_checks(sol)
    if sol.realizable is False and cluster is None and plan is None:  # why, from facts
        sol.diagnosis = (diagnose(problem, boxes, inner, outer, sol.initial_cell)
                         if blocks is None else
                         diagnose_on_the_fly(problem, boxes, ctrl, sol.initial_cell))
    if cluster is not None:
        r = boxes.backend.tiles  # the RemoteTiles handle of the DaskBackend
        sol.execution = Execution(
            "dask", scheduler=cluster.name, workers=len(cluster.workers), tiles=plan.n_tiles,
            fixed_point_levels=r.levels, actor_calls=r.calls,
            worker_level_seconds=[round(v, 3) for v in r._all("busy_seconds")],
            worker_peak_memory_mb=[round(v, 1) for v in r._all("peak_mb")])
        r.close()
    elif plan is not None:
        sol.execution = Execution("tiled", tiles=plan.n_tiles)
    elif blocks is not None:
        sol.execution = Execution("factored", blocks=len(blocks))
    elif memory is not None:
        sol.execution = Execution(memory_bound_mb=round(memory[0] / MB, 1),
                                  memory_estimate_mb=round(memory[1] / MB, 1))
    return sol


MB = 2 ** 20


#: what the run allocates after the synthesis besides the closed loop it model-checks: the
#: modules imported late (the checks, the simulation, the report) and their small arrays
#: (benchmarks/memory_guard.py: at most 18 MB past the synthesis's estimate on the specs)
CHECKS_ALLOWANCE = 48 * MB


def _peak_since(peak0: int) -> int:
    """The process's peak resident memory if this run raised it above ``peak0`` (the peak
    when the run started), else 0: a run inside a larger process (a notebook, a pytest worker)
    must not count what the process did before it."""
    peak = peak_memory()
    return peak if peak > peak0 else 0


def synthesis_estimate(problem, model, index=None, peak0: int = 0) -> int:
    """The memory of the rest of a run on an in-memory ``model``, counted once it (and, for the
    fixed shapes on stored boxes, its predecessor ``index``) exists: the resident memory now
    (the libraries, the model, the labels, the index) plus the arrays the game will allocate
    (:func:`_game_bytes`), never below this run's peak so far (the abstraction's, which for
    a dynamic model's assembly of its rows can lie above what stays; :func:`_peak_since`),
    and :data:`CHECKS_ALLOWANCE`. Where the resident memory cannot be read: the bound before
    the abstraction (stored boxes), or the libraries' baseline and the rows (explicit)."""
    now = resident_memory()
    if now is None:
        if not isinstance(model, ExplicitModel):
            return uniform_estimate(problem, model.grid)[0]
        now = LIBRARY_BASELINE + model.nbytes()
    return max(now + _game_bytes(problem.task, model, index), _peak_since(peak0)) \
        + CHECKS_ALLOWANCE


def _game_bytes(task, model, index) -> int:
    """The arrays the game of ``task`` allocates on ``model``:
    :func:`dqverify.games.fixpoints.memory.synthesis_bytes` (fixed shapes on stored boxes) or
    :func:`~dqverify.games.fixpoints.memory.explicit_synthesis_bytes` (explicit models),
    :func:`_sweep_bytes` for automata solved by sweeps (boxes), :func:`_product_bytes` on the
    product game."""
    N, P = model.n_cells, model.n_cells * model.n_inputs
    explicit = isinstance(model, ExplicitModel)
    if task.kind == "automaton":
        dpa = task.automaton
        if _by_sweeps(task) and not explicit:
            return _sweep_bytes(dpa.n_states, N, dpa)
        return _product_bytes(dpa.n_states, P)
    Q, modes = 1, 1
    if task.kind == "recurrence":  # a monitor state per set of pending responses
        Q, modes = 2 ** len(task.responses), len(task.targets) + len(task.responses)
    if explicit:
        return explicit_synthesis_bytes(model, task.kind, modes=modes)
    return synthesis_bytes(index, P, task.kind, N, monitor_states=Q, modes=modes)


def _guard_explicit_synthesis(problem, model, peak0: int = 0) -> tuple:
    """The guard's look after a dynamic abstraction (:func:`synthesis_estimate`): (estimate,
    the predecessor index where it built one, for a one-region model over the whole space,
    which has boxes). Refuses (exit 2) above the limit. Before the abstraction only the
    regions' lattices are known, not the transitions."""
    index = None
    if not isinstance(model, ExplicitModel) and problem.task.kind != "automaton":
        index = predecessor_index(model)
    need = synthesis_estimate(problem, model, index, peak0)
    log.info("memory: about %s with the synthesis", format_bytes(need))
    check_memory(need, f"the synthesis on {model.n_cells:,} states × {model.n_inputs:,} inputs "
                 f"({model.n_transitions:,} transitions)", problem.max_memory,
                 file=problem.file, key="abstraction.dynamic.Lambda")
    return need, index


def _guard_synthesis(problem, grid, boxes, index, peak0: int = 0) -> tuple:
    """The guard's second look, between the abstraction (and the predecessor index) and the
    synthesis: (bound before the abstraction, estimate now); refuses (exit 2) a synthesis that
    would exceed the limit."""
    bound = uniform_estimate(problem, grid)[0]
    need = synthesis_estimate(problem, boxes, index, peak0)
    log.info("memory: about %s with the synthesis (estimated before the abstraction: %s)",
             format_bytes(need), format_bytes(bound))
    check_memory(need, f"the synthesis on {describe_pairs(grid.size, boxes.n_inputs)} "
                 f"({boxes.enabled_count():,} enabled pairs)", problem.max_memory,
                 file=problem.file)
    return bound, need


#: largest integration error of the nominal post (against a 4x finer RK4, at the sampled
#: centres) accepted, as a fraction of the cell width (the shipped specs: below 1e-7)
POST_ERROR_MAX = 0.01


def check_growth_sampling(problem, grid, inputs, kern, boxes, semantics,
                          post=None) -> GrowthCheck | None:
    """Sample the growth bound against the real dynamics before synthesis
    (:mod:`dqverify.checks.growth_check`): a user's (kind "map" or "ode") is a claim, the
    automatic one a proof by interval arithmetic that the sampling double-checks; a sampled
    point that leaves its successor box stops the run (:class:`SoundnessAlarm`, exit 3). None
    in the bisimulation semantics (it claims no cover). The same samples measure the RK4
    error of the nominal post (:func:`_post_error_alarm`; ``post`` its proven bound or
    None)."""
    if problem.growth_kind not in ("map", "ode", "auto") or semantics != "refinement":
        return None
    gc = sample_growth(problem, grid, inputs, kern, boxes, measurement_margin(problem, grid))
    log.info("growth bound sampled on %d pairs (%d points, %s): %d escapes (%.3f s)",
             gc.pairs, gc.points, "the map" if problem.system.discrete else "finer RK4",
             gc.escapes, gc.seconds)
    if gc.auto:
        log.info("growth bound against the automatic one: %s", gc.auto)
    if post is not None and not problem.system.discrete:
        gc = dataclasses.replace(gc, enclosed=_enclosed_check(problem, grid, inputs, kern,
                                                              boxes, post))
    _post_error_alarm(problem, gc, grid.eta, post, inputs, measurement_margin(problem, grid))
    if gc.escapes:
        ce = gc.counterexample
        raise SoundnessAlarm(
            f"{_refuted(problem)}: {gc.escapes} of {gc.points} sampled points "
            f"({gc.pairs} cells x inputs) leave their successor boxes; e.g. from "
            f"x = {_fmt(ce['point'])} in cell {ce['cell']} under u = {_fmt(ce['input'])} the "
            f"state lands at {_fmt(ce['landed'])} (cell coordinates {ce['landed_cell']}), "
            f"outside the box {ce['box'][0]}..{ce['box'][1]}: the bound must cover every "
            f"trajectory started in the cell", file=problem.file, key="growth_bound",
            check="growth-bound sampling")
    return gc


def _enclosed_check(problem, grid, inputs, kern, boxes, post) -> dict:
    """Under ``post = "validated"``: the sampled pairs against proven enclosures of the real
    flow (:func:`~dqverify.checks.growth_check.enclose_sample`). A proven escape, or a
    nominal post farther from its enclosure than the proven RK4 error bound and the rounding
    margin 2z, refutes the abstraction (:class:`SoundnessAlarm`, exit 3: a bug)."""
    with stage("enclosing sampled posts"):
        ec = enclose_sample(problem, grid, inputs, kern, boxes)
    log.info("sampled posts enclosed by interval Taylor steps: %d pairs, %d points, %d "
             "escapes, widest enclosure %s (%.3f s)", ec["pairs"], ec["points"], ec["escapes"],
             ", ".join(f"{v:.2g}" for v in ec["widest"]), ec["seconds"])
    if ec["escapes"]:
        e = ec["escape"]
        raise SoundnessAlarm(
            f"{_refuted(problem)}: from x = {_fmt(e['point'])} in cell {e['cell']} under "
            f"u = {_fmt(e['input'])} the exact flow lies in {_fmt(e['enclosure'][0])}.."
            f"{_fmt(e['enclosure'][1])} (proven by interval Taylor steps), not inside the "
            f"successor box {e['box'][0]}..{e['box'][1]}", file=problem.file,
            key="growth_bound", check="proven enclosure of the sampled posts")
    allowed = post.bound + 2.0 * np.asarray(measurement_margin(problem, grid), float)
    over = np.asarray(ec["post_error"], float) > allowed
    if over.any():
        k = int(np.argmax(over))
        raise SoundnessAlarm(
            f"the proven RK4 error bound is refuted (a bug of dqverify's validated post: "
            f"please report it): a nominal post lies {ec['post_error'][k]:.3g} from the "
            f"proven enclosure of the exact flow in {problem.system.state_names[k]}, beyond "
            f"the bound {post.bound[k]:.3g} and the rounding margin", file=problem.file,
            key="abstraction.post", check="integration error")
    return ec


def _refuted(problem) -> str:
    return ("the growth bound is refuted" if problem.growth_kind != "auto" else
            "the automatic growth bound is refuted (a bug of dqverify's interval enclosures: "
            "please report it)")


def _post_error_alarm(problem, gc, eta, post=None, inputs=None, z=None) -> None:
    """The nominal posts' RK4 error as the samples measure it (against a 4× finer RK4).
    Under ``post = "validated"`` (``post``, the proven bound) the measured difference must lie
    within the two proven bounds (the nominal's and the finer RK4's, computed here) and the
    rounding margin 2z: beyond them the bound is refuted (:class:`SoundnessAlarm`, exit 3, a
    bug). Under ``"rk4"``, above ``POST_ERROR_MAX`` of the cell width ``eta`` the boxes would
    rest on the integrator's error (exit 3). And the warning when f is not finite along some
    sampled trajectories."""
    if gc.undefined:
        log.warning("warning: f is not finite along %d of the %d sampled trajectories started "
                    "in cells with transitions (outside its domain); the abstraction assumes f "
                    "defined on the state space", gc.undefined, gc.points)
    if post is not None:
        fine = post_error_of(problem, post.lo, post.hi, inputs, 4 * post.substeps)
        allowed = post.bound + fine.bound + 2.0 * np.asarray(z, float)
        over = np.asarray(gc.post_error, float) > allowed
        if over.any():
            k = int(np.argmax(over))
            raise SoundnessAlarm(
                f"the proven RK4 error bound is refuted (a bug of dqverify's validated post: "
                f"please report it): the nominal posts differ from a {4 * post.substeps}-step "
                f"integration by {gc.post_error[k]:.3g} in {problem.system.state_names[k]}, "
                f"beyond the bounds {post.bound[k]:.3g} + {fine.bound[k]:.3g} and the rounding "
                f"margin", file=problem.file, key="abstraction.post", check="integration error")
        return
    rel = [e / h for e, h in zip(gc.post_error, eta)]
    if max(rel, default=0.0) > POST_ERROR_MAX:
        k = int(np.argmax(rel))
        raise SoundnessAlarm(
            f"the abstraction's nominal posts (RK4, {problem.substeps} step(s) per period) "
            f"differ from a {4 * problem.substeps}-step integration by up to "
            f"{gc.post_error[k]:.3g} in {problem.system.state_names[k]} ({rel[k]:.1%} of a "
            f"cell): the successor boxes would rest on the integrator's error, which only the "
            f"margin z covers; raise [sampling] substeps", file=problem.file,
            key="sampling.substeps", check="integration error")


def check_dynamic_sampling(problem, dm, inputs, kern, semantics) -> GrowthCheck | None:
    """:func:`check_growth_sampling` for a dynamic model over a chain of regions
    (:func:`dqverify.checks.growth_check.sample_dynamic`: pairs drawn in every region, landing
    points tracked by the choosing rule into a successor state): a point that lands outside the
    pair's successors stops the run (:class:`SoundnessAlarm`, exit 3)."""
    if problem.growth_kind not in ("map", "ode", "auto") or semantics != "refinement":
        return None
    gc = sample_dynamic(problem, dm, inputs, kern)
    log.info("growth bound sampled on %d pairs in %d regions (%d points, %s): %d escapes "
             "(%.3f s)", gc.pairs, len(dm.regions), gc.points,
             "the map" if problem.system.discrete else "finer RK4", gc.escapes, gc.seconds)
    spacing = dm.finest_spacing(problem.dynamic.Lambda)
    _post_error_alarm(problem, gc, spacing, dm.post, inputs, np.asarray(spacing) / 1e10)
    if gc.escapes:
        ce = gc.counterexample
        who = ("the growth bound, or the model's split of the successor boxes between the "
               "regions" if problem.growth_kind != "auto" else "a bug of dqverify's interval "
               "enclosures or of the model's split of the successor boxes between the regions: "
               "please report it")
        raise SoundnessAlarm(
            f"the dynamic model is refuted: {gc.escapes} of {gc.points} sampled points "
            f"({gc.pairs} states x inputs in {len(dm.regions)} regions) land outside their "
            f"successors; e.g. from x = {_fmt(ce['point'])} (state {ce['cell']}, region "
            f"{ce['region']}) under u = {_fmt(ce['input'])} the state lands at "
            f"{_fmt(ce['landed'])}, tracked into region {ce['landed_region']} (state "
            f"{ce['landed_cell']}), which is not a successor ({who})", file=problem.file,
            key="growth_bound",
            check="growth-bound sampling")
    return gc


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


@contextlib.contextmanager
def _enclosure_errors(problem):
    """An automatic growth bound that cannot be found is bad input naming the spec's keys."""
    try:
        yield
    except EnclosureError as e:
        hint = ("" if "jumps in the state" in str(e) else
                " (is f finite and bounded on the state space for every input, and the "
                "disturbance bounded reasonably?)" if problem.disturbance is not None else
                " (is f finite and bounded on the state space for every input?)")
        raise InvalidSpec(f"the automatic growth bound cannot be computed: {e}{hint}",
                          file=problem.file, key="growth_bound") from None


def nonfinite_expressions(problem, samples=512) -> list:
    """Names of the components of f that are inf/NaN at some of ``samples`` seeded random
    points of the state × input space (casadi's evaluation: an independent path)."""
    rng = np.random.default_rng(0)
    n, m = problem.system.n, problem.system.m
    X = problem.state_lower + rng.random((samples, n)) * (problem.state_upper - problem.state_lower)
    U = problem.input_lower + rng.random((samples, m)) * (problem.input_upper - problem.input_lower)
    with np.errstate(all="ignore"):
        F = problem.system.evaluate(X, U)
    bad = ~np.isfinite(F).all(axis=0)
    return [problem.system.state_names[k] for k in np.flatnonzero(bad)]


def check_nonfinite(problem, nonfinite: int, candidates: int) -> None:
    """Warn about pairs disabled for a non-finite post or growth bound; refuse (exit 2) when
    that is every pair: f is then undefined on the whole state space, not "unrealizable"."""
    if nonfinite == 0:
        return
    names = nonfinite_expressions(problem)
    where = (", ".join(f"system.dynamics.{s}" for s in names) if names else
             "the post over τ or the growth bound (f is finite at the sampled points)")
    if nonfinite >= candidates:
        key = (f"system.dynamics.{names[0]}" if names else
               "growth_bound" if problem.growth_kind in ("map", "ode") else "system.dynamics")
        raise InvalidSpec(f"no (cell, input) pair has a finite post and a valid (finite, "
                          f"non-negative) growth bound: {nonfinite} pairs; non-finite: {where}",
                          file=problem.file, key=key)
    log.warning("warning: %d of %d (cell, input) pairs have a non-finite post or an invalid "
                "(non-finite or negative) growth bound and were disabled (no transitions "
                "claimed); non-finite: %s", nonfinite, candidates, where)


def _automaton_checks(sol) -> None:
    """Automaton controllers: the parity condition on every cycle of the closed loop (the
    certificate) and the LTL model check of the closed loop (:mod:`dqverify.checks.automaton_loop`),
    both from the initial cell (or from every cell of the domain when the spec has no initial
    state)."""
    ctrl, p = sol.controller, sol.problem
    c0 = sol.initial_cell
    if c0 is None:
        cells = np.flatnonzero(ctrl.domain)
    else:
        cells = np.array([c0] if c0 >= 0 and ctrl.domain[c0] else [], np.int64)
    sol.closed_loop_check = None
    if not len(cells):
        sol.certificate = ControllerCheck(
            holds=True, method="parity condition on every cycle of the closed loop", states=0,
            edges=0, note="no initial state in the winning domain: nothing to check")
        return
    model, view = sol.boxes, ctrl
    if isinstance(model, FactoredBoxes):  # the chosen pairs' boxes, from the whole system
        model, view = chosen_model(sol.problem, sol.grid, sol.inputs, sol.kernels, ctrl,
                                   sol.boxes.excluded, sol.semantics, sol.post)
    else:  # in process the boxes themselves; from dask workers the chosen pairs' boxes
        view, model = model.backend.closed_loop_view(ctrl, model)
    loop = closed_loop(view, model, cells)
    sol.certificate = check_parity(loop, ctrl.automaton)
    if sol.pipe_letters is not None and sol.certificate.holds:  # letters between samples
        why = check_steady(loop, view, sol.pipe_letters, model.n_inputs)
        if why:
            sol.certificate = dataclasses.replace(
                sol.certificate, holds=False, why=f"between samples: {why}")
        else:
            sol.certificate = dataclasses.replace(
                sol.certificate, method=sol.certificate.method + "; the letters between "
                "samples steady at every node")
    log.info("independent check of the controller (%s): %s", sol.certificate.method,
             "holds" if sol.certificate.holds else "FAILED")
    if p.formula is not None:
        mc = check_formula(loop, p.formula, ctrl.automaton.atoms)
        sol.closed_loop_check = mc
        log.info("model check of the closed loop: %d states, %d edges: %s (%.3f s)",
                 mc.states, mc.edges, "holds" if mc.holds else "VIOLATED",
                 mc.seconds)


def _independent_checks(sol) -> None:
    """The certificate check and the closed-loop model check of ``sol``'s controller."""
    if sol.problem.task.kind == "automaton":
        _automaton_checks(sol)
        return
    t = time.perf_counter()
    task, model = sol.problem.task, sol.boxes
    N = model.n_cells
    ctrl = sol.controller
    if isinstance(model, FactoredBoxes):  # the chosen pairs' boxes, from the whole system
        model, ctrl = chosen_model(sol.problem, sol.grid, sol.inputs, sol.kernels, ctrl,
                                   model.excluded, sol.semantics, sol.post)

    def lab(pred):
        return label(pred, sol.inner, sol.outer, N)
    keep = None if task.stay is None else lab(task.stay)
    if keep is not None and task.kind == "until":
        keep = keep | lab(task.goal)  # p U q: p is needed only before q
    sol.certificate = dataclasses.replace(certify(ctrl, model, keep),
                                          seconds=round(time.perf_counter() - t, 6))
    log.info("independent check of the controller (%s): %s", sol.certificate.method,
             "holds" if sol.certificate.holds else "FAILED")
    if sol.realizable:
        ctrl, model = model.backend.closed_loop_view(ctrl, model)  # remote: the chosen pairs
        mc = model_check(ctrl, model, task, lab, [sol.initial_cell])
        if ctrl is not sol.controller and mc.counterexample:
            _real_inputs(mc.counterexample, sol.controller)
        if model.backend.tile_ranges() is not None:  # the pages of boxes it read
            release(model.lo, model.hi)
        sol.closed_loop_check = mc
        log.info("model check of the closed loop: %d states, %d edges: %s (%.3f s)",
                 mc.states, mc.edges, "holds" if mc.holds else "VIOLATED",
                 mc.seconds)


def _real_inputs(cx, controller) -> None:
    """A counterexample found on the closed-loop view of a distributed run names the chosen
    inputs by memory state: name the controller's inputs instead."""
    for part in ("prefix", "cycle"):
        for step in cx.get(part) or ():
            if step.get("input") is not None:
                j = int(controller.choice[step["memory"], step["cell"]])
                step["input"] = controller.inputs[j].tolist()


# ----------------------------------------------------------------- dynamic
def guide_path(problem, kernels=None) -> np.ndarray:
    """The guide path of a dynamic spec (:func:`dqverify.abstractions.guide.guide_path_of`);
    compiles the kernels when a kinodynamic guide needs them."""
    if problem.dynamic.guide.kind != "kinodynamic":
        return guide_path_of(problem)
    if kernels is None:
        kernels = problem_kernels(problem, {})
    return guide_path_of(problem, kernels, input_lattice(problem))


def _bounds(problem):
    """The state space as (lo, hi), unbounded in its periodic coordinates."""
    per = np.asarray(problem.periodic, bool)
    return (np.where(per, -np.inf, problem.state_lower), np.where(per, np.inf, problem.state_upper))


def regions_of(problem, kernels=None, cert=None):
    """The guide path and the chosen regions of a dynamic spec: (path, regions).

    With a proven certificate ``cert`` (bisimulation semantics) the chooser is capped at
    μ₀ Ω_out^k, k the net expansions condition (18) of Theorem 2 admits."""
    d = problem.dynamic
    if cert is not None:
        c = problem.conditions
        if cert.kappa > 0 and c.omega_out > 1:
            t2 = theorem2(cert, c.epsilon, problem.tau, c.Lambda, c.mu0, c.eta0, c.omega_in,
                          c.omega_out)
            if t2.max_expansions is not None and t2.max_expansions >= 0:  # stay in (18)
                d = dataclasses.replace(d, mu_max=c.mu0 * c.omega_out ** t2.max_expansions)
                problem = dataclasses.replace(problem, dynamic=d)
    if d.s0_lower is None:  # S_0 left out: sized from the dynamics at the initial state
        problem = _with_first_region(problem, kernels)
        d = problem.dynamic
    if d.mu0_auto:
        problem = _with_auto_mu0(problem, kernels)
        d = problem.dynamic
    ch = plugins.load("dqverify.choosers", d.chooser).from_spec(problem)
    path = guide_path(problem, kernels)
    obstacles = [problem.sets[n] for n in problem.exclude]
    safe_sets = [problem.sets[n] for n in d.guide.visit]
    regions = ch.choose(path, obstacles, safe_sets)
    top = max((r.mu for r in regions), default=0.0)
    if top > d.mu_max * (1 + 1e-12):  # a chooser that ignores the cap of Theorem 2
        raise InvalidSpec(f"chooser {d.chooser!r} chose μ = {top:g} above the cap "
                          f"μ_max = {d.mu_max:g} it was given (problem.dynamic.mu_max)",
                          file=problem.file, key="abstraction.dynamic.chooser")
    log.info("guide path of length %.2f: %d regions", float(np.linalg.norm(
        np.diff(path[:, :2], axis=0), axis=1).sum()), len(regions))
    return path, regions


def _with_auto_mu0(problem, kernels):
    """``problem`` with ``mu0 = "auto"`` chosen (:func:`dqverify.abstractions.regions.
    coarsest_mu`): the coarsest μ₀ whose successor boxes of the cell at S_0's centre, under
    every input, fit in S_0^ω (the growth bound of the spec, at that cell). A left-out S_0 is
    sized for μ₀ = 1 first."""
    d = problem.dynamic
    if kernels is None:
        kernels = problem_kernels(problem, {})
    U = input_lattice(problem)
    lo0, hi0 = np.asarray(d.s0_lower, float), np.asarray(d.s0_upper, float)
    c = (lo0 + hi0) / 2.0
    X = np.repeat(c[None], len(U), 0)
    post = kernels.post(X, U, problem.tau, problem.substeps)

    def boxes(mu):
        r0 = np.asarray(d.Lambda, float) * mu / 2.0
        if problem.growth_kind == "auto":
            Phi, g = auto_growth_affine(problem.system, c - r0, c + r0, U, problem.tau, r0,
                                        w=problem.disturbance_radius)
            rad = np.einsum("jkl,l->jk", Phi, r0) + g
        else:
            rad = kernels.radius(r0, X, U, problem.tau, problem.substeps)
        rad = np.where(rad >= 0, rad, np.nan)  # no bound: the box is not known
        return post - rad, post + rad
    hd = d.heading_dim
    wrap = -1
    if hd is not None and hi0[hd] - lo0[hd] >= (problem.state_upper[hd]
                                                 - problem.state_lower[hd]) * (1 - 1e-9):
        wrap = hd
    got = coarsest_mu(lo0, hi0, d.omega, boxes, wrap=wrap)
    if got is None:
        raise InvalidSpec(f"mu0 = \"auto\": for no μ₀ from {AUTO_MU[0]:g} down to "
                          f"{AUTO_MU[-1]:g} do the successor boxes of the cell at S_0's centre "
                          "fit in S_0's ω-contraction under every input: S_0 is too small for "
                          "one period's move (give a larger S_0, or mu0)",
                          file=problem.file, key="abstraction.dynamic.mu0")
    mu, over = got
    log.info("mu0 chosen: %g (the coarsest whose successor boxes at S_0's centre fit in "
             "S_0^ω%s)", mu, "" if over is None else
             f"; at {2 * mu:g} they reach {_fmt(over)} beyond it")
    return dataclasses.replace(problem, dynamic=dataclasses.replace(d, mu0=mu, mu0_auto=False))


def _with_first_region(problem, kernels):
    """``problem`` with an automatic S_0 (:func:`dqverify.abstractions.regions.first_region`):
    the posts of the initial state and of the corners of a cell Λμ₀ wide centred on it, under
    every input."""
    d = problem.dynamic
    if problem.initial is None:
        raise InvalidSpec("S_0 is sized at the initial state when s0_lower/s0_upper are left "
                          "out, and the spec gives none: add [specification] initial, or S_0",
                          file=problem.file, key="abstraction.dynamic.s0_lower")
    if not np.all(np.isfinite(problem.initial)):
        raise InvalidSpec("S_0 cannot be sized at a non-finite initial state",
                          file=problem.file, key="specification.initial")
    if kernels is None:
        kernels = problem_kernels(problem, {})
    x0 = np.asarray(problem.initial, float)
    U = input_lattice(problem)
    n, M = len(x0), len(U)
    half = np.asarray(d.Lambda, float) * d.mu0 / 2.0
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
    C = len(corners)
    X = np.vstack([np.repeat(x0[None], M, 0),
                   np.repeat(x0[None] + corners * half, M, 0)])
    UU = np.vstack([U, np.tile(U, (C, 1))])
    Y = kernels.post(X, UU, problem.tau, problem.substeps)
    Y0, Yc = Y[:M], Y[M:].reshape(C, M, n)  # rows: x0 under each input, then corner by corner
    if not (np.isfinite(Y0).all() and np.isfinite(Yc).all()):
        raise InvalidSpec("S_0 is sized from the posts of the initial state's cell, and f is "
                          "not finite there for some input: give s0_lower and s0_upper",
                          file=problem.file, key="abstraction.dynamic.s0_lower")
    move = np.abs(Y0 - x0).max(axis=0)
    spread = np.abs(Yc - Y0[None]).max(axis=(0, 1))
    hd = d.heading_dim
    period = (float(problem.state_upper[hd] - problem.state_lower[hd]) if hd is not None
              else 2 * np.pi)
    lo, hi = first_region(x0, d.Lambda, d.mu0, d.omega, move, spread, heading_dim=hd,
                          period=period)
    log.info("S_0 sized at the initial state: %s .. %s (moves up to %s per period, corners "
             "spread %s)", _fmt(lo), _fmt(hi), _fmt(move), _fmt(spread))
    return dataclasses.replace(problem, dynamic=dataclasses.replace(d, s0_lower=lo,
                                                                    s0_upper=hi))


def solve_dynamic(problem) -> DynamicSolution:
    """Regions along the guide path, the dynamic abstraction, synthesis and both checks."""
    t_start, peak0 = time.perf_counter(), peak_memory()
    timings = {}
    inputs = input_lattice(problem)
    kern = problem_kernels(problem, timings)
    cert = None
    if problem.semantics != "refinement":
        cert = certificate_of(problem)
    t = time.perf_counter()
    with stage("choosing the regions"):
        path, regions = regions_of(problem, kern, cert)
    timings["regions_s"] = time.perf_counter() - t
    semantics, conditions = _choose_semantics(problem, [(r.mu, r.eta) for r in regions], cert)
    dm, inner, outer, ctrl, memory, growth, rounds = _refine_chain(
        problem, regions, kern, inputs, semantics, timings, peak0)
    if len(rounds) > 1:
        log.info("refinement: %d round%s of the chain, the initial state %s", len(rounds) - 1,
                 "s" * (len(rounds) != 2),
                 "won" if rounds[-1].initial_won else
                 f"still not won (refine = {problem.dynamic.refine} rounds spent)")
    timings["total_s"] = time.perf_counter() - t_start
    sol = DynamicSolution(problem, dm, inputs, kern, ctrl, inner, outer, path, timings,
                          semantics=semantics, conditions=conditions, growth_check=growth,
                          pipes=dm.pipes, post=dm.post, pipe_letters=dm.pipe_letters,
                          refinement=tuple(rounds) if len(rounds) > 1 or rounds[-1].stopped
                          else ())
    sol.controller.sets = sol.problem.sets  # letters on boundary cells (automaton memory)
    sol.execution = Execution(memory_estimate_mb=round(memory / MB, 1))
    _independent_checks(sol)
    if problem.compare_bisimulation:
        sol.bisimulation = _uncertified_bisimulation(problem, dm.regions, kern, inputs, path)
    return sol


def _refine_chain(problem, regions, kern, inputs, semantics, timings, peak0: int = 0) -> tuple:
    """Solve the chain ``regions``; while the initial state is not won and rounds are left
    (``[abstraction.dynamic] refine``), change the regions where the chain breaks
    (:class:`dqverify.abstractions.refinement.ChainRefinement`) and solve again. Returns the
    last model's (dm, inner, outer, controller, memory estimate, growth check) and the rounds
    (:class:`~dqverify.abstractions.refinement.RefinementRound`)."""
    rounds, loop, last = [], None, None
    while True:
        t_round = time.perf_counter()
        try:
            res = _solve_chain(problem, regions, kern, inputs, semantics, timings, peak0,
                               reuse=None if last is None else last[0])
        except (InvalidRegion, InvalidSpec) as e:  # the spec itself passed in round 0
            if not rounds or isinstance(e, ResourceLimit):  # over the memory limit: exit 2
                raise
            # the changed regions cannot be built (e.g. a heading window too wide for the
            # successor boxes): the last model that was built and solved stands
            log.info("refinement stopped: the changed regions are refused (%s); the last "
                     "model is kept", e)
            rounds[-1] = dataclasses.replace(rounds[-1], changed=(), move="", growth=1.0,
                                             zoom=1.0, stopped=f"the changed regions are "
                                                               f"refused: {e}")
            return (*last, rounds)
        last = res
        dm, ctrl = res[0], res[3]
        x0 = None if problem.initial is None else dm.locate(problem.initial, 0)
        won = x0 is not None and x0 >= 0 and ctrl.initial_memory(x0) >= 0
        r = RefinementRound(len(rounds), len(regions), dm.n_states, int(ctrl.domain_size),
                            bool(won))
        if (won or x0 is None or semantics != "refinement" or len(regions) < 2
                or len(rounds) >= problem.dynamic.refine):
            rounds.append(r)
            return (*res, rounds)
        if loop is None:
            loop = ChainRefinement(dm.heading_dim, dm.period)
        loop.record(regions, ctrl.domain_size, win_fractions(dm.offsets, ctrl.domain),
                    dm.next_region)
        regions, base, move, changed = loop.next()
        rounds.append(dataclasses.replace(r, changed=changed, move=move, base=base,
                                          growth=GROWTH if move == "enlarge" else 1.0,
                                          zoom=ZOOM if move == "finer" else 1.0))
        log.info("refinement round %d: the initial state is not won (domain %d of %d states); "
                 "from round %d's chain, regions %s: %s", len(rounds) - 1, ctrl.domain_size,
                 dm.n_states, base, _ranges(changed),
                 f"enlarged x{GROWTH:.3g}" if move == "enlarge" else f"mu x{ZOOM:g}")
        timings["refinement_s"] = (timings.get("refinement_s", 0.0)
                                   + time.perf_counter() - t_round)


def _solve_chain(problem, regions, kern, inputs, semantics, timings, peak0: int = 0, *,
                 reuse=None) -> tuple:
    """One dynamic model over ``regions`` and its controller: (dm, inner, outer, controller,
    the memory guard's estimate, the growth-bound sampling of the model or None). ``reuse``:
    the previous round's model, whose rows of unchanged regions are taken over
    (:func:`dqverify.abstractions.dynamic.build_dynamic`)."""
    t, c = time.perf_counter(), compile_seconds()
    with _enclosure_errors(problem), stage("building the dynamic model"):
        dm, inner, outer = _dynamic_model(problem, regions, kern, inputs, semantics, reuse)
    _stage(timings, "abstraction_s", t, c)
    if dm.pipes is not None:
        _log_pipes(dm.pipes)
    check_nonfinite(problem, dm.nonfinite_pairs, dm.candidate_pairs)
    growth = (check_dynamic_sampling(problem, dm, inputs, kern, semantics)
              if isinstance(dm.model, ExplicitModel) else None)  # one region: sampled as boxes
    t, c = time.perf_counter(), compile_seconds()
    memory, index = _guard_explicit_synthesis(problem, dm.model, peak0)
    ctrl = synthesize(problem.task, dm.model, inner, outer, index=index,
                      pipe_letters=dm.pipe_letters)
    del index
    ctrl.chain = dm  # the runtime locates states in the regions the choosing rule tracks
    if dm.heading_dim is not None:  # letters of automaton controllers: the sets' heading range
        ctrl.heading_lower = float(problem.state_lower[dm.heading_dim])
    _stage(timings, "synthesis_s", t, c)
    log.info("synthesis (%s) on the dynamic model: domain %d states in %.3f s",
             problem.task.kind, ctrl.domain_size, timings["synthesis_s"])
    return dm, inner, outer, ctrl, memory, growth


def _ranges(ids) -> str:
    """``1-3, 7`` for [1, 2, 3, 7]."""
    out, ids = [], sorted(ids)
    k = 0
    while k < len(ids):
        j = k
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        out.append(str(ids[k]) if j == k else f"{ids[k]}-{ids[j]}")
        k = j + 1
    return ", ".join(out)


def _epsilon(problem) -> float:
    """The precision ε of the bisimulation semantics: [conditions]'s, else the dynamic one."""
    return (problem.dynamic.epsilon if problem.conditions is None
            else problem.conditions.epsilon)


def _whole_space(problem, regions) -> bool:
    """One region, the state box, with the uniform quantizer's lattice equal to the spec's
    grid: the dynamic model is then the uniform abstraction itself."""
    d = problem.dynamic
    return (len(regions) == 1 and isinstance(d.quantizer, UniformQuantizer)
            and np.allclose(regions[0].lo, problem.state_lower)
            and np.allclose(regions[0].hi, problem.state_upper)
            and np.allclose(d.Lambda * regions[0].mu, problem.state_eta))


def _dynamic_model(problem, regions, kern, inputs, semantics, reuse=None):
    """The dynamic model over ``regions`` and its labels: (DynamicModel, inner, outer).

    A single region covering the state box on the spec's grid (the ``uniform`` chooser) is
    built by the uniform abstraction itself, so it reproduces it exactly (SCOTS's grid,
    periodic coordinates wrapped, successor boxes)."""
    d = problem.dynamic
    hd = d.heading_dim
    period = float(problem.state_upper[hd] - problem.state_lower[hd]) if hd is not None \
        else 2 * np.pi
    proven = problem.between_samples == "proven" and not problem.system.discrete
    holds = _always(problem) if proven else None
    if _whole_space(problem, regions):
        grid = problem.state_grid()
        guard_uniform(problem, grid)
        post = _post_error(problem, grid.first, grid.last, inputs, semantics, {})
        filt = _pipe_filter(problem, grid, inputs, kern, semantics, post) if proven else None
        boxes, inner, outer = uniform_abstraction(problem, grid, inputs, kern, semantics,
                                                  post_error=post, pipes=filt)
        pipes = _pipe_result(problem, filt)  # logged by the caller
        check_growth_sampling(problem, grid, inputs, kern, boxes, semantics, post)
        dm = DynamicModel.whole_space(regions[0], grid, boxes, d.omega, hd, period)
        dm.pipes, dm.post = pipes, post
        dm.pipe_letters = filt.letter_result() if pipes is not None else None
        return dm, inner, outer
    # every centre of every region lies in the hull of the state box and the regions (a
    # region that grows past the state box in a refinement round widens it)
    post = _post_error(problem, np.minimum(problem.state_lower, [r.lo for r in regions]).min(0),
                       np.maximum(problem.state_upper, [r.hi for r in regions]).max(0), inputs,
                       semantics, {})

    def auto(lo, hi, r0):  # local growth bound of one region: (Φ, g), r(τ) = Φ r + g
        return auto_growth_affine(problem.system, lo, hi, inputs, problem.tau, r0,
                                  w=problem.disturbance_radius)
    try:
        cells = 0
        for r in regions:  # a zoomed quantizer must cover its region without saturating
            cells += region_lattice(r, d.Lambda, d.quantizer).size
    except InvalidRegion as e:
        raise InvalidSpec(str(e), file=problem.file, key="abstraction.dynamic.quantizer") \
            from None
    check_memory(pairs_estimate(cells, len(inputs), problem.system.n, 4,
                                memory_states(problem.task))
                 + _pipe_bytes(problem, cells * len(inputs), problem.system.n),
                 f"{describe_pairs(cells, len(inputs))} in {len(regions)} regions",
                 problem.max_memory, file=problem.file, key="abstraction.dynamic.Lambda")
    dm = build_dynamic(problem.system, kern, regions, d.Lambda, d.omega, inputs,
                       problem.tau, problem.substeps, growth_kind=problem.growth_kind,
                       sets=problem.sets, exclude=problem.exclude, heading_dim=hd,
                       period=period, auto_tables=auto,
                       deterministic=semantics == "bisimulation",
                       bounds=_bounds(problem), quantizer=d.quantizer,
                       input_reduction=d.input_reduction, cyclic=d.guide.closed,
                       growth_state=problem.growth_depends_on_state or None,
                       reuse=reuse if semantics == "refinement" else None,
                       post_error=post,
                       pair_filter=None if not proven else
                       lambda model, centres, half: _pipes_or_fallback(
                           problem, lambda: keep_safe_pairs(
                               problem, model, centres,
                               half if semantics != "bisimulation" else
                               np.full_like(half, _epsilon(problem)),
                               kern, holds, d.Lambda, post, _budget(problem),
                               _letters(problem)))
                       or (model, None, None))
    if semantics == "bisimulation":  # sets eroded / dilated by ε, as for uniform grids
        eps = _epsilon(problem)
        inner = {k: dm.label_within(s, eps) for k, s in problem.sets.items()}
        outer = {k: dm.label_within(s, -eps) for k, s in problem.sets.items()}
    else:
        inner = {k: dm.label(s, "inner") for k, s in problem.sets.items()}
        outer = {k: dm.label(s, "outer") for k, s in problem.sets.items()}
    return dm, inner, outer


def _uncertified_bisimulation(problem, regions, kern, inputs, path) -> BisimulationComparison:
    """What the paper's bisimulation semantics (Δ₂(q, u) = Q_μ(x(τ, q, u)), sets eroded by ε)
    would give on the same regions, and why it is not certified: it is solved, but no
    controller of it is returned or trusted (Theorems 1–2 need a proven δ-GAS certificate)."""
    t = time.perf_counter()
    eps = _epsilon(problem)
    dm, inner, outer = _dynamic_model(problem, regions, kern, inputs, "bisimulation")
    ctrl = synthesize(problem.task, dm.model, inner, outer)
    x0 = None if problem.initial is None else dm.locate(problem.initial, 0)
    cert = certificate_of(problem)
    why = (f"no proven δ-GAS certificate (best κ = {cert.kappa:.3g}: {cert.reason})"
           if not (cert.proven and cert.kappa > 0) else
           "refinement semantics requested (run `dqverify conditions` for Theorems 1–2)")
    inside = None if x0 is None else bool(x0 >= 0 and ctrl.domain[x0])
    sim = None
    if inside:  # run its controller on the real dynamics: what it would do
        sol = DynamicSolution(problem, dm, inputs, kern, ctrl, inner, outer, path,
                              semantics="bisimulation")
        tr = simulate(sol)
        bad = tr.violations[0] if tr.violations else None
        sim = {"steps": tr.steps, "ok": tr.ok, "visits": tr.visits,
               "violations": len(tr.violations), "reason": tr.reason, "first_violation": bad}
    log.info("bisimulation semantics (uncertified): domain %d of %d states, initial state %s",
             ctrl.domain_size, dm.n_states, "in" if inside else "not in")
    return BisimulationComparison(False, why, eps, dm.n_states, dm.model.n_transitions,
                                  int(ctrl.domain_size), inside, sim,
                                  round(time.perf_counter() - t, 3))
