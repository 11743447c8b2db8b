"""Why a spec is unrealizable, and what to change: ``dqverify explain SPEC``.

:func:`explain` reads a solved :class:`~dqverify.solution.Solution` and gives an
:class:`Explanation`: **facts** the tool computes about this abstraction, **suggestions**
ranked by what the facts point to, and, where it is cheap, the suggestions **tried**: the spec
solved again with one change and what happened. Facts, in this order:

* the diagnosis of the run (:mod:`dqverify.checks.diagnose`): where the start lies, which
  conjunct of the formula alone has an empty domain or excludes the start, whether the start
  can make progress at all;
* **input authority**: per state coordinate, how far the inputs can move it in one period,
  from a sample of cells (the nominal post under every input, minus the cell's centre). A
  coordinate that no input moves by a cell keeps every cell's own value among the successors:
  neither reach nor braking can be forced in it, and a wider input range, a longer τ or a
  finer η on it is what changes that;
* **self-loops**: the share of enabled pairs whose successor box holds their own cell;
* sets of the formula that hold no whole cell (a target narrower than a cell);
* the nearest winning cell to the start, in cells;
* the pairs the between-samples proof disabled.

Every fact is about this abstraction: none is a proof that no controller exists for the real
system (the abstraction is conservative). The variants tried are solved as the spec is, without
simulation, and only when small (at most :data:`TRY_PAIRS` pairs each).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from .abstractions.refinement import WINNING, broken_regions, win_fractions
from .abstractions.uniform import TransitionBoxes
from .api import solve as _solve
from .checks.diagnose import formula_sets
from .errors import DQVerifyError
from .games.dpa import mask_letters, steady_pairs
from .games.fixpoints import pairs_inside, reach
from .games.formula import between_samples_obligation, label
from .io.spec import parse_spec

__all__ = ["Explanation", "explain", "input_authority", "TRY_PAIRS"]

log = logging.getLogger("dqverify.explain")

#: the most (cell, input) pairs of a variant that :func:`explain` solves to test a suggestion
TRY_PAIRS = 4_000_000
#: cells sampled for the input authority
SAMPLE_CELLS = 2000


@dataclass(frozen=True)
class Explanation:
    """Facts about a run, suggestions ranked by them, and the suggestions tried."""

    verdict: str
    facts: tuple = ()
    suggestions: tuple = ()
    tried: tuple = ()

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "facts": list(self.facts),
                "suggestions": list(self.suggestions), "tried": list(self.tried)}

    def lines(self) -> list:
        out = [f"explain: {self.verdict}"]
        out += [f"  fact: {f}" for f in self.facts]
        out += [f"  suggestion {i}: {s}" for i, s in enumerate(self.suggestions, 1)]
        out += [f"  tried: {t}" for t in self.tried]
        return out


@dataclass(frozen=True)
class _Authority:
    """Per state coordinate: the largest move any input gives it in one period from a typical
    cell (the median over sampled cells), in state units and in cells."""

    move: np.ndarray
    cells: np.ndarray


def input_authority(sol, sample: int = SAMPLE_CELLS, seed: int = 0):
    """The :class:`_Authority` of a uniform solution's inputs, or None (a dynamic model, no
    enabled cell)."""
    if sol.grid is None:
        return None
    p, g = sol.problem, sol.grid
    cells = np.flatnonzero(~np.asarray(sol.boxes.excluded, bool))
    if not len(cells):
        return None
    rng = np.random.default_rng(seed)
    U = np.asarray(sol.inputs, float)
    M = len(U)
    sample = max(50, min(sample, 400_000 // max(M, 1)))  # at most about 4·10⁵ posts
    if len(cells) > sample:
        cells = np.sort(rng.choice(cells, sample, replace=False))
    X = g.centres(cells)
    Xr = np.repeat(X, M, axis=0)
    Ur = np.tile(U, (len(X), 1))
    if p.system.discrete:
        Y = sol.kernels.post(Xr, Ur, 1.0, 1)
    else:
        Y = sol.kernels.post(Xr, Ur, p.tau, p.substeps)
    d = np.abs(Y - Xr).reshape(len(X), M, g.n)
    with np.errstate(invalid="ignore"):
        best = np.nanmax(np.where(np.isfinite(d), d, np.nan), axis=1)  # (cells, n)
    move = np.nanmedian(best, axis=0)
    return _Authority(move, move / g.eta)


def _self_loops(boxes) -> float | None:
    """The share of enabled pairs whose successor box holds their own cell."""
    g = boxes.grid
    M = boxes.n_inputs
    lo = np.asarray(boxes.lo)
    on = np.flatnonzero(lo[:, 0] >= 0)
    if not len(on):
        return None
    if len(on) > 200_000:
        on = np.random.default_rng(0).choice(on, 200_000, replace=False)
    own = g.coords(on // M)
    a = lo[on].astype(np.int64)
    b = np.asarray(boxes.hi)[on].astype(np.int64)
    width = (b - a) % g.npts
    inside = np.all(((own - a) % g.npts) <= width, axis=1)
    return float(inside.mean())


def _nearest_winning(sol):
    """(distance in cells, centre) of the winning cell nearest the initial cell, or None."""
    c0 = sol.initial_cell
    dom = np.flatnonzero(sol.controller.domain)
    if c0 is None or c0 < 0 or not len(dom) or sol.grid is None:
        return None
    g = sol.grid
    d = np.abs(g.coords(dom) - g.coords(np.array([c0]))[0])
    per = np.asarray(g.periodic, bool)
    d = np.where(per, np.minimum(d, g.npts - d), d)
    cheb = d.max(axis=1)
    i = int(np.argmin(cheb))
    return int(cheb[i]), g.centres(np.array([dom[i]]))[0]


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def _won(sol) -> bool:
    if sol.problem.initial is None:
        return sol.controller.domain_size > 0
    return bool(sol.realizable)


def _verdict(sol) -> str:
    if sol.problem.initial is None:
        return (f"the winning domain has {sol.controller.domain_size:,} states"
                if sol.controller.domain_size else "the winning domain is empty: unrealizable")
    if sol.realizable:
        return "the initial state is in the winning domain: nothing to explain"
    return (f"the initial state {_fmt(sol.problem.initial)} is not in the winning domain "
            f"({sol.controller.domain_size:,} states)")


def _stored(sol) -> bool:
    """Whether the run's successor boxes are rows in this process (in memory or in tiles):
    the facts that read boxes need them (block tables and dask workers keep none here)."""
    b = sol.boxes
    return (sol.grid is not None and type(b) is TransitionBoxes
            and b.backend.name in ("in-process", "tiled"))


def _facts(sol) -> tuple:
    """(facts, the coordinates no input moves by a cell, the sets holding no whole cell)."""
    p = sol.problem
    names = p.system.state_names
    facts = list(sol.diagnosis)
    slow = []
    auth = input_authority(sol)
    if auth is not None:
        for k, (m, c) in enumerate(zip(auth.move, auth.cells)):
            if np.isfinite(c) and c < 1.0 and sol.grid.npts[k] > 1:
                slow.append(k)
                facts.append(f"the inputs move {names[k]} by at most {m:.3g} per period from a "
                             f"typical cell ({c:.2f} cells of {sol.grid.eta[k]:g}): no input "
                             f"forces {names[k]} into another cell, so every cell keeps its own "
                             f"{names[k]} among its successors")
    stored = _stored(sol)
    if stored:
        share = _self_loops(sol.boxes)
        if share is not None and share > 0.5:
            facts.append(f"{share:.0%} of the enabled (cell, input) pairs keep their own cell "
                         "among their successors")
        if share is None:
            facts.append("no (cell, input) pair is enabled: every post leaves the state space "
                         "or is not finite")
    thin = [n for n in formula_sets(p) if n in sol.inner and not np.any(sol.inner[n])
            and n not in p.exclude]
    for n in thin:
        facts.append(f"the set {n} holds no whole cell: a run can be sure to be in it only at "
                     "a finer eta")
    if stored:
        facts += _safety_facts(sol)
    facts += _reach_facts(sol)
    near = _nearest_winning(sol)
    if near is not None and not sol.realizable:
        facts.append(f"the nearest winning cell is {near[0]} cells from the initial cell "
                     f"(centre {_fmt(near[1])})")
    chain = []
    if sol.grid is None:
        lines, chain = _chain_facts(sol)
        facts += lines
    if stored:
        facts += _wide_boxes(sol)
    pipes = sol.pipes
    if pipes is not None and pipes.disabled:
        preds, _ = between_samples_obligation(p.task, p.formula)
        what = " | ".join(f"({q})" for q in preds) if preds else "what must hold"
        facts.append(f"the between-samples proof disabled {pipes.disabled:,} of {pipes.pairs:,} "
                     f"pairs: their flow between samples may leave {what}")
    if sol.pipe_letters is not None:
        facts += _letter_facts(sol)
    return tuple(facts), slow, thin, chain


def _letter_facts(sol) -> list:
    """How many pairs the automaton keeps at fewer states because of the letters their flow
    may show between samples (:func:`dqverify.games.dpa.steady_pairs`), and the commonest
    such letters."""
    pl, dpa = sol.pipe_letters, sol.problem.task.automaton
    steady = steady_pairs(dpa, pl.shown, pl.landing)
    live = dpa.reachable()
    weak = np.flatnonzero(~steady[:, live].all(axis=1))
    if not len(weak):
        return []
    count = np.bincount(pl.combo[pl.combo >= 0], minlength=len(pl.shown))
    hit = int(count[weak].sum())
    if not hit:
        return []
    top = weak[np.argsort(-count[weak], kind="stable")][:2]
    names = lambda m: " | ".join(  # noqa: E731
        "{" + ", ".join(a for k, a in enumerate(dpa.atoms) if s >> k & 1) + "}"
        for s in mask_letters(m))
    shown = "; ".join(f"letters {names(pl.shown[k])} between samples, {names(pl.landing[k])} "
                      f"at the next sample ({int(count[k]):,} pairs)" for k in top)
    return [f"the letters between samples: {hit:,} of {int(count.sum()):,} pairs are kept at "
            f"only some automaton states, because their flow may show letters the sampled run "
            f"does not read (the commonest: {shown})"]


def _chain_facts(sol) -> list:
    """Where the region chain of a dynamic abstraction breaks: for each target the formula must
    reach (its goal, or each recurrence target), the backward reach to it (staying in what
    must hold) solved on the dynamic model alone, and the share of each region's states it
    wins; the regions just before and after each winning stretch of the chain
    (:func:`dqverify.abstractions.refinement.broken_regions`, the refinement's own rule) are
    where the handover breaks. (fact lines, the regions named)"""
    dm, p = sol.dm, sol.problem
    task = p.task
    targets = list(task.targets) if task.kind == "recurrence" else (
        [task.goal] if task.goal is not None else [])
    if not targets or dm is None:
        return [], []
    model = dm.model
    S = model.n_cells
    stay = None if task.stay is None else label(task.stay, sol.inner, sol.outer, S)
    L = len(dm.regions)
    out, named = [], []
    for t in targets:
        goal = label(t, sol.inner, sol.outer, S)
        if stay is not None:
            goal = goal & stay
        if not goal.any():
            out.append(f"no state of the dynamic model lies surely in {t}")
            continue
        won = reach(model, goal, domain=stay).winning
        frac = win_fractions(dm.offsets, won)
        winning = int((frac >= WINNING).sum())
        line = (f"reaching {t} on the dynamic model alone: {int(won.sum()):,} of {S:,} states "
                f"reach it; {winning} of the {L} regions win (at least {WINNING:.0%} of their "
                "states)")
        broken = [] if winning == L else broken_regions(frac, dm.next_region)
        if broken and len(broken) < L:
            parts = []
            for j in broken[:3]:
                r = dm.regions[j]
                nxt = int(dm.next_region[j])
                parts.append(f"region {j} (x in {_fmt(r.lo)} to {_fmt(r.hi)}, mu {r.mu:.3g}, "
                             f"{frac[j]:.0%} won) handing over to region {nxt} "
                             f"({frac[nxt] if 0 <= nxt < L else 0:.0%} won)")
                named.append(j)
            line += "; the chain breaks at " + "; ".join(parts)
        elif winning == 0:
            line += "; no region wins, the chain breaks everywhere"
        out.append(line)
    if sol.refinement:
        last = sol.refinement[-1]
        out.append(f"the chain was refined {len(sol.refinement) - 1} times"
                   + (f" and stopped: {last.stopped}" if getattr(last, "stopped", "") else ""))
    return out, named


def _wide_boxes(sol) -> list:
    """Coordinates whose successor boxes span most of the axis: the growth bound (or the
    spread of the post) is as wide as the state space there."""
    g, boxes = sol.grid, sol.boxes
    lo = np.asarray(boxes.lo)
    on = np.flatnonzero(lo[:, 0] >= 0)
    if not len(on):
        return []
    if len(on) > 200_000:
        on = np.random.default_rng(0).choice(on, 200_000, replace=False)
    width = ((np.asarray(boxes.hi)[on].astype(np.int64) - lo[on]) % g.npts) + 1
    med = np.median(width, axis=0)
    names = sol.problem.system.state_names
    return [f"a successor box spans {int(med[k])} of the {int(g.npts[k])} cells of {names[k]} "
            f"(the median over the enabled pairs): the growth bound over one period is about "
            f"as wide as the state space there (a shorter tau, or a smaller growth bound)"
            for k in range(g.n) if g.npts[k] > 2 and med[k] >= 0.5 * g.npts[k]]


def _safety_facts(sol) -> list:
    """For a formula that keeps a set (the ``stay`` of G p, p U q, G p & F q): the cells of the
    set from which every enabled input may leave it in one step, and where they are."""
    task = sol.problem.task
    if sol.grid is None or task.stay is None or task.kind == "automaton":
        return []
    g = sol.grid
    N = g.size
    S = label(task.stay, sol.inner, sol.outer, N) & ~np.asarray(sol.boxes.excluded, bool)
    if task.kind == "until" and task.goal is not None:
        S = S | label(task.goal, sol.inner, sol.outer, N)
    if not S.any():
        return [f"no cell lies surely in {task.stay}: nothing can be kept in it"]
    good = pairs_inside(sol.boxes, S).reshape(N, sol.boxes.n_inputs)
    lost = S & ~good.any(axis=1)
    if not lost.any():
        return []
    ids = np.flatnonzero(lost)
    coords = g.coords(ids)
    per = np.asarray(g.periodic, bool)
    edge = np.any(((coords == 0) | (coords == g.npts - 1)) & ~per, axis=1)
    near = _next_to(g, ~S)[ids] & ~edge
    rest = int(len(ids) - edge.sum() - near.sum())
    return [f"{len(ids):,} of the {int(S.sum()):,} cells that keep {task.stay} have no input "
            f"whose successors all stay in it: {int(edge.sum()):,} on the state space's edge, "
            f"{int(near.sum()):,} next to a cell outside the set, {rest:,} elsewhere (the safe "
            "set shrinks from there)"]


def _next_to(g, mask) -> np.ndarray:
    """Per cell, whether a neighbour (±1 cell on one coordinate; periodic ones wrap) is in
    ``mask`` (N,)."""
    coords = g.coords(np.arange(g.size))
    grid = np.zeros(tuple(int(v) for v in g.npts), bool)
    grid[tuple(coords.T)] = mask
    out = np.zeros_like(grid)
    for k in range(g.n):
        if g.periodic[k]:
            out |= np.roll(grid, 1, axis=k) | np.roll(grid, -1, axis=k)
            continue
        sl = [slice(None)] * g.n
        sr = [slice(None)] * g.n
        sl[k], sr[k] = slice(1, None), slice(None, -1)
        out[tuple(sl)] |= grid[tuple(sr)]
        out[tuple(sr)] |= grid[tuple(sl)]
    return out[tuple(coords.T)]


def _reach_facts(sol) -> list:
    """For a reach part: how far the backward reach from the target got."""
    ctrl = sol.controller
    if sol.grid is None or ctrl.kind not in ("reach", "until", "reach_safe") or ctrl.value is None:
        return []
    value = np.asarray(ctrl.value[0])
    won = value >= 0
    if not won.any():
        return ["the backward reach from the target wins no cell"]
    levels = int(value[won].max()) + 1
    return [f"the backward reach from the target stopped after {levels} level"
            f"{'s' * (levels != 1)} at {int(won.sum()):,} cells"]


def _empty_conjuncts(sol) -> list:
    return [d for d in sol.diagnosis if d.startswith("the conjunct")]


def _suggest(sol, slow, thin, chain=()) -> list:
    """(text, edit) pairs, most pointed-to first; ``edit(raw)`` changes a copy of the spec's
    tables for a trial (None: not tried)."""
    p = sol.problem
    names = p.system.state_names
    out = []
    auth = input_authority(sol) if slow else None
    g = sol.grid
    if g is not None:
        for k in range(g.n):
            if g.npts[k] == 1 and not g.periodic[k]:
                out.append((f"a finer eta on {names[k]}: it has a single grid point",
                            _eta_points(k, 40)))
    for n in thin:
        out.append((f"a finer eta, so that whole cells fit in {n}", _halve_all()))
    for k in slow:
        # a whole factor keeps the input lattice's points on multiples of its eta
        factor = int(min(max(np.ceil(1.25 / max(auth.cells[k], 1e-9)), 2), 10))
        out.append((f"widen the input range: it moves {names[k]} by {auth.cells[k]:.2f} cells "
                    f"per period at most; about x{factor:g} (every input bound times "
                    f"{factor:g}) moves it by more than a cell", _scale_inputs(factor)))
        out.append((f"a finer eta on {names[k]} ({sol.grid.eta[k]:g} -> "
                    f"{sol.grid.eta[k] / 2:g}), so that the inputs' move spans a cell",
                    _halve_eta(k)))
        if not p.system.discrete:
            out.append((f"a longer sampling period (tau {p.tau:g} -> {2 * p.tau:g}): the inputs "
                        f"move {names[k]} further per period", _scale_tau(2.0)))
    if chain:
        where = ", ".join(f"{j} (mu {sol.dm.regions[j].mu:.3g})" for j in dict.fromkeys(chain))
        out.append((f"a finer quantizer (half the mu) or wider regions where the chain breaks: "
                    f"regions {where}, so that each hands its states over surely", None))
    d = sol.problem.dynamic
    if chain and d is not None and not getattr(d, "refine", 0):
        out.append(("[abstraction.dynamic] refine = 3 (this spec sets 0): the tool then "
                    "enlarges or refines the regions where the chain breaks and solves again "
                    "(docs/dynamic.md, \"Refining the chain\")", _refine(3)))
    if sol.pipes is not None and (sol.pipes.disabled or sol.pipes.letter_classes):
        out.append(('between_samples = "sampled" keeps the pairs the between-samples proof '
                    "disabled or kept at fewer automaton states (a weaker guarantee: about the "
                    "sampling instants only)", _sampled))
    if not out and _empty_conjuncts(sol):
        out.append(("a finer eta everywhere (the conjunct named above is lost on this grid)",
                    _halve_all()))
    seen, uniq = set(), []
    for text, edit in out:
        if text not in seen:
            seen.add(text)
            uniq.append((text, edit))
    return uniq


def _scale_inputs(f):
    def edit(raw):
        sp = raw["input_space"]
        lo = np.asarray(sp["lower"], float)
        hi = np.asarray(sp["upper"], float)
        mid = (lo + hi) / 2
        sp["lower"] = (mid + (lo - mid) * f).tolist()
        sp["upper"] = (mid + (hi - mid) * f).tolist()
        return f"the input range x{f:g} ({_fmt(sp['lower'])} to {_fmt(sp['upper'])})"
    return edit


def _halve_eta(k):
    def edit(raw):
        eta = [float(v) for v in raw["state_space"]["eta"]]
        eta[k] /= 2
        raw["state_space"]["eta"] = eta
        return f"eta {_fmt(eta)}"
    return edit


def _refine(rounds):
    def edit(raw):
        raw.setdefault("abstraction", {}).setdefault("dynamic", {})["refine"] = rounds
        return f"refine = {rounds}"
    return edit


def _eta_points(k, points):
    def edit(raw):
        sp = raw["state_space"]
        eta = [float(v) for v in sp["eta"]]
        eta[k] = (float(sp["upper"][k]) - float(sp["lower"][k])) / points
        sp["eta"] = eta
        return f"eta {_fmt(eta)}"
    return edit


def _halve_all():
    def edit(raw):
        eta = [float(v) / 2 for v in raw["state_space"]["eta"]]
        raw["state_space"]["eta"] = eta
        return f"eta {_fmt(eta)}"
    return edit


def _scale_tau(f):
    def edit(raw):
        raw["sampling"]["tau"] = float(raw["sampling"]["tau"]) * f
        return f"tau {raw['sampling']['tau']:g}"
    return edit


def _sampled(raw):
    raw.setdefault("specification", {})["between_samples"] = "sampled"
    return 'between_samples = "sampled"'


def _try(sol, edit, solve) -> str | None:
    """Solve the spec again with ``edit``: what happened, in one line (None: a dynamic
    abstraction, not solved again)."""
    p = sol.problem
    raw = copy.deepcopy(p.raw)
    what = edit(raw)
    try:
        q = parse_spec(raw, p.file)
    except DQVerifyError as e:
        return f"{what}: not a valid spec ({e})"
    if q.kind != "uniform":  # a dynamic model is not solved again here (minutes)
        return None
    grid = q.state_grid()
    pairs = grid.size * q.input_grid().size
    if pairs > TRY_PAIRS:  # said, so that the user knows it was considered
        return f"{what}: not tried ({pairs:,} pairs, more than {TRY_PAIRS:,})"
    q = dataclasses.replace(q, max_memory=p.max_memory)
    quiet = logging.getLogger("dqverify")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # the variant's own notes are not the user's spec's
    try:
        s = solve(q, simulate=False)
    except DQVerifyError as e:
        return f"{what}: {e}"
    finally:
        quiet.setLevel(level)
    dom = s.controller.domain_size
    if q.initial is None:
        return f"{what}: winning domain {dom:,} states" + (" (realizable)" if dom else "")
    return (f"{what}: winning domain {dom:,} states, the initial state "
            + ("WON" if s.realizable else "still not won"))


def explain(sol, *, try_suggestions: bool = True, solve=None) -> Explanation:
    """The :class:`Explanation` of ``sol``: facts, suggestions ranked by them, and (with
    ``try_suggestions``, for specs given as files and small enough) each suggestion solved
    again. ``solve``: how a variant is solved (default :func:`dqverify.api.solve`)."""
    if _won(sol):
        return Explanation(_verdict(sol))
    facts, slow, thin, chain = _facts(sol)
    sugg = _suggest(sol, slow, thin, chain)
    tried = []
    if try_suggestions and sol.problem.raw and sol.problem.spec_from_data:
        solve = _solve if solve is None else solve
        for i, (text, edit) in enumerate(sugg[:4], 1):
            if edit is None:
                continue
            log.info("explain: trying suggestion %d (%s)", i, text.split(":")[0])
            got = _try(sol, edit, solve)
            if got is not None:
                tried.append(f"suggestion {i}, {got}")
    return Explanation(_verdict(sol), facts, tuple(t for t, _ in sugg), tuple(tried))
