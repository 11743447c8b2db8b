"""The symbolic model of a problem, built: its compiled kernels, the input lattice, the
cells' sound labels and the uniform abstraction T_{τ,η}(Σ) in either semantics.

Shared by the in-process pipeline (:mod:`dqverify.pipeline`), the dask workers
(:mod:`dqverify.distributed`) and the conditions (:mod:`dqverify.stability.conditions`), so
that each builds exactly the same model from the same Problem.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from .abstractions.factored import build_factored
from .abstractions.grid import UniformGrid
from .abstractions.sets import Box, NamedSet
from .abstractions.uniform import (
    GrowthSpec,
    TransitionBoxes,
    _box_kernel,
    _count_transitions,
    build_uniform,
    chosen_boxes,
)
from .errors import EnclosureError, InvalidSpec
from .games.fixpoints import predecessor_index, reach, reach_allowed, safety
from .games.formula import label
from .games.monitor import SuccessorModel
from .resources import check_memory, pairs_estimate
from .systems.growth import auto_growth_table
from .systems.kernels import compile_kernels, compile_seconds
from .systems.validated import PostError, rk4_error

log = logging.getLogger(__name__)

__all__ = ["auto_table_of", "cell_masks", "chosen_model", "factored_abstraction", "input_lattice",
           "input_restriction", "measurement_margin", "post_error_of", "problem_kernels",
           "successor_model", "uniform_abstraction", "uniform_labels", "warm_static_kernels"]


def cell_masks(sets: dict, grid: UniformGrid, z=None):
    """``inner`` and ``outer`` masks of every named set on ``grid`` (cells widened by the
    measurement error ``z`` when given)."""
    inner = {k: s.inner(grid, z) for k, s in sets.items()}
    outer = {k: s.outer(grid, z) for k, s in sets.items()}
    return inner, outer


def problem_kernels(problem, timings):
    """The problem's compiled kernels (loaded from the cache when possible), timed. A
    compilation says so on the log while it runs (:func:`dqverify.systems.kernels.
    compile_seconds` starts the watch)."""
    t = time.perf_counter()
    compile_seconds()  # start the clock (and the log's note) before the first compilation
    kern = compile_kernels(problem.system, problem.growth_kind, problem.growth_fn)
    # warm up inside the spaces: f need not be defined elsewhere (SCOTS's aircraft: 1/v)
    kern.warm_up(x=(problem.state_lower + problem.state_upper) / 2,
                 u=(problem.input_lower + problem.input_upper) / 2)
    warm_static_kernels()
    timings["compile_s"] = timings.get("compile_s", 0.0) + time.perf_counter() - t
    return kern


def input_lattice(problem) -> np.ndarray:
    """The input values (M×m): the centres of the input grid, after the resource guard."""
    ig = problem.input_grid()
    check_memory(pairs_estimate(1, ig.size, problem.system.n), f"{ig.size:.3g} inputs",
                 problem.max_memory, file=problem.file, key="input_space.eta")
    return ig.centres()


def measurement_margin(problem, grid) -> np.ndarray:
    """z of SCOTS's abstraction: the spec's measurement error, else η/10¹⁰ (SCOTS's default).
    The growth bound starts from r₀ = η/2 + z and successor boxes are post ± (r + z)."""
    if problem.measurement_error is not None:
        return np.asarray(problem.measurement_error, dtype=np.float64)
    return grid.eta / 1e10


def post_error_of(problem, lo, hi, inputs, substeps=None) -> PostError | None:
    """The proven RK4 error bound of ``[abstraction] post = "validated"`` for centres in the
    box [lo, hi] (:func:`dqverify.systems.validated.rk4_error`), None under "rk4". A bound
    that cannot be proven (f or a fifth derivative unbounded on the enclosures, e.g. an f
    that is not finite everywhere) is bad input naming the key when the spec asks for
    "validated"; under the default the post falls back to RK4 trusted, with a warning (the
    report then says "rk4" and why)."""
    if problem.post != "validated":
        return None
    try:
        return rk4_error(problem.system, lo, hi, inputs, problem.tau,
                         problem.substeps if substeps is None else substeps)
    except EnclosureError as e:
        if problem.post_explicit:
            raise InvalidSpec(str(e), file=problem.file, key="abstraction.post") from None
        log.warning("warning: no proven RK4 error bound (%s); the post's error is covered by "
                    "the margin z only, as under post = \"rk4\"", e)
        return None


def _error_bound(post_error, n) -> np.ndarray:
    """(n,): what the successor boxes are widened by for the post's integration error."""
    return np.zeros(n) if post_error is None else post_error.bound


def uniform_labels(problem, grid, semantics="refinement"):
    """(inner, outer, excluded): the sound labels of the cells of ``grid`` for the sets of
    ``problem``, and the cells given no transitions (SCOTS's avoid)."""
    if semantics == "bisimulation":
        # states are the cell centres q, related to x when ||x - q|| <= eps: a positive atom
        # must hold on the ball B(q, eps), a negated one must miss it
        eps = problem.conditions.epsilon
        inner = {k: s.within(grid, eps) for k, s in problem.sets.items()}
        outer = {k: s.within(grid, -eps) for k, s in problem.sets.items()}
    else:
        inner, outer = cell_masks(problem.sets, grid, problem.measurement_error)
    excluded = np.zeros(grid.size, dtype=bool)
    for name in problem.exclude:
        excluded |= outer[name]
    return inner, outer, excluded


def auto_table_of(problem, grid, inputs):
    """The automatic growth bound r(τ) per input (M, n), or None for the other kinds."""
    if problem.growth_kind != "auto":
        return None
    z = measurement_margin(problem, grid)
    return auto_growth_table(problem.system, grid.first, grid.last, inputs, problem.tau,
                             grid.eta / 2.0 + z, w=problem.disturbance_radius)


def uniform_abstraction(problem, grid, inputs, kern, semantics="refinement", tiles=None,
                        auto_table=None, excluded=None, post_error="auto", pipes=None):
    """The uniform abstraction of ``problem`` on ``grid``: (TransitionBoxes, inner, outer);
    ``auto_table`` (the automatic growth bound), ``excluded`` (the cells given no
    transitions) are computed when not given (a dask worker gets the client's tables);
    ``post_error`` is the post's proven error bound (:func:`post_error_of`), None for none,
    or "auto" to compute it here (a dask worker bounds the post's error itself); ``pipes``
    a :class:`~dqverify.abstractions.pipes.PipeFilter` applied as the boxes are built."""
    inner, outer, excl = uniform_labels(problem, grid, semantics)
    excluded = excl if excluded is None else excluded
    z = measurement_margin(problem, grid)
    if auto_table is None:
        auto_table = auto_table_of(problem, grid, inputs)
    growth = GrowthSpec(problem.growth_kind, problem.growth_depends_on_state)
    margin = z
    err = np.zeros(grid.n)
    if semantics == "bisimulation":  # Δ₂(q, u) = Q(x(τ, q, u)): one successor per pair
        growth, margin = GrowthSpec("zero"), np.zeros(grid.n)
    else:
        if isinstance(post_error, str):  # "auto"
            post_error = post_error_of(problem, grid.first, grid.last, inputs)
        err = _error_bound(post_error, grid.n)
    boxes = build_uniform(problem.system, kern, grid, inputs, problem.tau, problem.substeps,
                          growth, excluded=excluded, auto_table=auto_table, margin=margin,
                          tiles=tiles, post_error=err, pair_filter=pipes)
    return boxes, inner, outer


def chosen_model(problem, grid, inputs, kernels, ctrl, excluded, semantics="refinement",
                 post_error=None):
    """(boxes, controller view) for checking an automaton controller of a factored run: the
    boxes of the pairs it uses recomputed with the whole system's post at every cell centre
    (:func:`dqverify.abstractions.uniform.chosen_boxes`, no block table read), slot q of a cell
    holding its input of automaton state q; the view's ``choice`` names the slots."""
    bisim = semantics == "bisimulation"
    radius = (np.zeros((len(inputs), grid.n)) if bisim
              else auto_table_of(problem, grid, inputs))
    t = time.perf_counter()
    model = chosen_boxes(kernels, grid, inputs, ctrl.choice, problem.tau, problem.substeps,
                         radius, excluded=excluded,
                         margin=np.zeros(grid.n) if bisim else
                         measurement_margin(problem, grid) + _error_bound(post_error, grid.n))
    Q = ctrl.choice.shape[0]
    slot = np.where(ctrl.choice >= 0, np.arange(Q, dtype=np.int32)[:, None], -1)
    log.info("checks: the boxes of the %d chosen pairs recomputed from the whole system "
             "(%.3f s)", int((ctrl.choice >= 0).sum()), time.perf_counter() - t)
    return model, dataclasses.replace(ctrl, choice=slot.astype(np.int32))


def successor_model(problem, grid, inputs, kernels, semantics="refinement",
                    post_error=None) -> SuccessorModel:
    """What the runtime monitor recomputes a pair's successor box from
    (:class:`dqverify.games.monitor.SuccessorModel`): the rules of :func:`uniform_abstraction`
    — r(τ) from r₀ = η/2 + z (the automatic table, or the user's expressions at the centre),
    the box widened by z plus the proven post error; in the bisimulation semantics the cell of
    the post alone."""
    n = grid.n
    z = measurement_margin(problem, grid)
    bisim = semantics == "bisimulation"
    kind = "table" if bisim or problem.growth_kind in ("auto", "zero", "none") \
        else problem.growth_kind
    table = None
    if kind == "table":
        auto = None if bisim else auto_table_of(problem, grid, inputs)
        table = np.zeros((len(inputs), n)) if auto is None else np.asarray(auto, np.float64)
    margin = np.zeros(n) if bisim else z + _error_bound(post_error, n)
    return SuccessorModel(grid, np.asarray(inputs, np.float64), float(problem.tau),
                          int(problem.substeps), bool(problem.system.discrete),
                          problem.system.rhs_function(), kind, table,
                          None if kind == "table" else problem.growth_fn, grid.eta / 2.0 + z,
                          margin, kernels)


def factored_abstraction(problem, grid, inputs, kern, blocks, semantics="refinement",
                         post_error=None):
    """The abstraction of ``problem`` on ``grid`` as block tables of the decoupled ``blocks``
    (:func:`dqverify.abstractions.factored.build_factored`, the automatic growth bound):
    (FactoredBoxes, inner, outer). An input lattice that is no full product is bad input."""
    inner, outer, excluded = uniform_labels(problem, grid, semantics)
    try:
        boxes = build_factored(problem.system, kern, grid, inputs, problem.tau,
                               problem.substeps, "auto", blocks, excluded=excluded,
                               auto_table=auto_table_of(problem, grid, inputs),
                               margin=measurement_margin(problem, grid)
                               + _error_bound(post_error, grid.n))
    except ValueError as e:
        raise InvalidSpec(f"no factored abstraction: {e}", file=problem.file,
                          key="input_space") from None
    return boxes, inner, outer


def input_restriction(problem, inner, outer, inputs) -> np.ndarray | None:
    """(N, M) bools: the pairs (cell, input) at which every invariant ψ of the formula's input
    atoms (``problem.input_invariants``) holds at every point of the cell — the state atoms by
    the sound labels (``inner``/``outer``), the input atoms at the input (at the lattice's
    resolution, :class:`~dqverify.abstractions.sets.InputSet`). None without
    invariants. One labelling per distinct valuation of the input atoms, not per input."""
    if not problem.input_invariants:
        return None
    names = sorted(problem.input_sets)
    N = len(next(iter(inner.values()))) if inner else problem.state_grid().size
    vals = np.stack([problem.input_sets[a].contains(inputs) for a in names], axis=1)
    keys, which = np.unique(vals, axis=0, return_inverse=True)
    allowed = np.empty((N, len(inputs)), bool)
    for k, key in enumerate(keys):
        inn, out = dict(inner), dict(outer)
        for a, v in zip(names, key):
            inn[a] = out[a] = np.full(N, bool(v))
        col = np.ones(N, bool)
        for psi in problem.input_invariants:
            col &= label(psi, inn, out, N)
        allowed[:, which.ravel() == k] = col[:, None]
    return allowed


_WARM = False


def warm_static_kernels():
    """Compile (or load from numba's cache) the package's own kernels once."""
    global _WARM
    if _WARM:
        return
    g = UniformGrid.scots([0.0], [1.0], [0.5])
    lo = np.zeros((g.size, 1), dtype=np.int16)
    hi = np.zeros((g.size, 1), dtype=np.int16)
    tab = np.zeros((g.size, 1, 1))
    _box_kernel(0, g.size, 1, (g.strides, g.npts, g.periodic_mask, g.first, g.eta, g.eta / 1e10,
                               g.last, np.zeros(1, bool)),
                (g.strides, 0, tab, tab, True), np.zeros(g.size, bool), lo, hi)
    _count_transitions(lo, hi)
    tb = TransitionBoxes(g, np.zeros((1, 1)), lo, hi, np.zeros(g.size, bool))
    idx = predecessor_index(tb)
    r = reach(tb, np.array([True, False, False]), index=idx)
    reach_allowed(tb, r)
    safety(tb, np.ones(g.size, bool), index=idx)
    NamedSet("s", (Box((0.0,), (1.0,)),)).inner(g)
    _WARM = True
