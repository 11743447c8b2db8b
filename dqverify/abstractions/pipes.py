"""Flow pipes: every trajectory of a cell over the whole sampling period, enclosed.

``[specification] between_samples = "proven"`` (issue #26, item 1). A symbolic model
speaks of the sampled system: its successor box covers the states at τ, and nothing is said
about the states in between. A flow pipe covers them too. For a cell X = c ± r₀ and an input
u, the period is cut into k pieces [t_q, t_{q+1}] (t_q = qτ/k). Two facts make the pipe:

* at t_q every state of the cell lies in B_q = x(t_q; c, u) ± (r(t_q) + e + z): the nominal
  post of the centre at t_q (RK4, as every post of the tool, with the same z; e the proven
  bound on its error under ``post = "validated"``, :mod:`dqverify.systems.validated`, at
  every time up to τ, else 0 and the error trusted to z) and the automatic
  growth bound r(t) = Φ_u(t) r₀ + g_u(t) (g the share of a ``[system] disturbance`` of radius
  w, held or not over the period: the comparison lemma covers any measurable d with |d| ≤ w).
  That bound comes from a Metzler bound of the
  Jacobian on an a priori enclosure of the state space's reach over [0, t_q]
  (:func:`dqverify.systems.growth.auto_growth_affine`). It is sound at every t, whatever
  growth bound the spec uses for τ;
* every trajectory from B_q stays, over [t_q, t_{q+1}], in the a priori enclosure D_q ⊇ B_q
  with B_q + [0, τ/k]·F ⊆ D_q, F ⊇ f(D_q, u) ± w, by outward-rounded interval evaluation of f
  (:func:`~dqverify.systems.growth.directed_enclosure`, a batched and directed form of the
  automatic growth bound's enclosure step).

So the pipe ∪_q D_q contains x(t) for every start in the cell and every t ∈ [0, τ]. A pair
whose pipe may leave what must hold at all times (the formula's ``stay``, with the goal for
``p U q``, decided on the sets' own geometry by :func:`dqverify.games.formula.always_holds`)
is disabled. A
pair whose enclosure does not settle is disabled too (no claim is made for it). Disabling
pairs only removes choices, so the model stays a feedback refinement of the sampled system,
and now also one whose every enabled pair keeps the trajectory safe between samples.
The number of pieces is chosen so that a piece widens its start box by at most half a cell
(at most :data:`MAX_PIECES`). The widening actually reached is reported as the looseness, in
cells.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..systems.growth import auto_growth_affine, directed_enclosure as _enclose
from ..systems.interval import interval_eval
from ..errors import DQVerifyError
from .explicit import keep_pairs
from .uniform import disable_rows

__all__ = ["PipeCheck", "PipeLetters", "PipeBudget", "MAX_PIECES", "DEFAULT_BUDGET", "pieces_for", "flow_pipes", "unsafe_pairs",
           "PipeFilter", "keep_safe_pairs"]

#: the most pieces a period is cut into
MAX_PIECES = 64
#: pipe pieces (translation classes × pieces) the default ``between_samples`` spends at most:
#: about 4.4 µs each on this machine (DC-DC in the bisimulation semantics: 6·10⁷ in 260 s),
#: so about 20 s; beyond it the default falls back to "sampled" (an explicit "proven" runs)
DEFAULT_BUDGET = 4_000_000


class PipeBudget(DQVerifyError):
    """The flow pipes would take more pieces than the default's budget."""


def budget_message(classes: int, pieces: int, budget: int) -> str:
    """Why the default's budget stops the pipes: ``classes`` pipes of ``pieces`` pieces."""
    return (f"the flow pipes would compute {classes:,} pipes of {pieces} pieces "
            f"({classes * pieces:,} pieces, more than the default's {budget:,}: about "
            f"{classes * pieces * 4.4e-6:.0f} s); set between_samples = \"proven\" to run them")


#: pairs a :class:`PipeFilter` takes at a time (bounds its per-pair temporaries)
CHUNK_PAIRS = 1 << 20
#: pairs per batch of the pipe computation at 4 pieces in 3 dimensions (bounds the
#: temporaries: the batch shrinks with pieces × dimensions)
BATCH = 1 << 16


@dataclass(frozen=True)
class PipeCheck:
    """What the flow pipes proved (report.json ``between_samples``): ``pieces`` per period,
    the enabled ``pairs`` examined, those ``disabled`` (their pipe may leave what must hold
    at all times), those among them whose enclosure did not settle (``unsettled``), the
    largest widening of a piece beyond its start box (``looseness_cells``, in cells), and
    the time."""

    pieces: int
    pairs: int
    disabled: int
    unsettled: int
    looseness_cells: float
    seconds: float
    guarantee: str = "proven"
    #: the automaton follows the letters the pipes show (:class:`PipeLetters`): the classes
    #: of (letters shown, letters at τ) among the pairs (0: the route is not used)
    letter_classes: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PipeLetters:
    """The letters the flow pipes may show, per pair (the automaton's route of
    ``between_samples = "proven"``, :func:`dqverify.games.formula.letters_between`):
    ``combo`` (N·M,) int32, each examined pair's class (−1: a pair not examined, disabled
    anyway); per class ``shown`` (K,), the letters the pipe may show over the period, and
    ``landing`` (K,), those of its box at τ, as 64-bit masks
    (:func:`dqverify.games.formula.box_letters`). The games keep a pair at an automaton
    state only where :func:`dqverify.games.dpa.steady_pairs` says so."""

    combo: np.ndarray
    shown: np.ndarray
    landing: np.ndarray

    @property
    def n_classes(self) -> int:
        return int(len(self.shown))


class _LetterClasses:
    """The (shown, landing) classes met so far, numbered in order of first appearance."""

    def __init__(self):
        self.ids = {}
        self.shown, self.landing = [], []

    def number(self, shown, landing) -> np.ndarray:
        key = np.stack([shown, landing], axis=1)
        uk, inv = np.unique(key, axis=0, return_inverse=True)
        out = np.empty(len(uk), np.int32)
        for i, (a, b) in enumerate(uk.tolist()):
            k = self.ids.get((a, b))
            if k is None:
                k = self.ids[(a, b)] = len(self.shown)
                self.shown.append(a)
                self.landing.append(b)
            out[i] = k
        return out[inv.ravel()]

    def arrays(self) -> tuple:
        return np.array(self.shown, np.uint64), np.array(self.landing, np.uint64)


def _pipe_letters(letters, lo, hi, llo, lhi, margin) -> tuple:
    """(shown, landing) masks per pair of pipes (P, k, n) and landing boxes (P, n)."""
    P, k, n = lo.shape
    m = letters((lo - margin).reshape(-1, n), (hi + margin).reshape(-1, n)).reshape(P, k)
    return (np.bitwise_or.reduce(m, axis=1) if k else np.zeros(P, np.uint64),
            letters(llo - margin, lhi + margin))


def _speed(f_fn, lo, hi, U) -> np.ndarray:
    """An upper bound of |f| over the box [lo, hi], per input row of U: (M, n)."""
    M = len(U)
    F = interval_eval(f_fn, [(np.repeat(lo[None], M, 0), np.repeat(hi[None], M, 0)), (U, U)])[0]
    return np.maximum(np.abs(F.lo), np.abs(F.hi))


def pieces_for(f_fn, lo, hi, U, tau, eta, w=None) -> int:
    """The pieces of [0, τ] for which a piece widens a box by at most half a cell, from a bound
    of |f| (+ the disturbance radius ``w``) over the state space (at least 1, at most
    :data:`MAX_PIECES`)."""
    sp = _speed(f_fn, np.asarray(lo, float), np.asarray(hi, float), np.atleast_2d(U))
    if w is not None:
        sp = sp + np.asarray(w, float)
    if not np.all(np.isfinite(sp)):
        return MAX_PIECES
    need = float(np.max(tau * sp.max(axis=0) / (np.asarray(eta, float) / 2.0)))
    return int(min(MAX_PIECES, max(1, np.ceil(need))))


def flow_pipes(problem, kern, centres, r0, U, pair_input, pieces, growth,
               post_error=None, landing=False) -> tuple:
    """The pipes of the pairs (centre, input) as k boxes each: (lo, hi), each (P, k, n),
    ``settled`` (P,) and the widening of the pieces beyond their start boxes (P, n, the
    largest over the pieces). ``growth[q]`` = (Φ, g) of the automatic bound at t_q for every
    input, valid for cells up to the widest ``r0``; ``pair_input`` indexes U. ``r0``: the
    cells' half-widths, (n,) or per pair (P, n). ``post_error``: the proven error bound of
    the nominal posts at every time up to τ, per input (M, n), or None (RK4 trusted).
    ``landing``: also the box B_k at τ, (lo, hi) each (P, n), appended to the result (it
    needs ``growth[k]``, the bound at τ)."""
    P, n = centres.shape
    r0 = np.broadcast_to(np.asarray(r0, float), (P, n))
    k = pieces
    h = problem.tau / k
    f_fn = problem.system.rhs_function()
    Uc = U[pair_input]
    lo = np.empty((P, k, n))
    hi = np.empty((P, k, n))
    settled = np.ones(P, bool)
    widen = np.zeros((P, n))
    z = r0 * 2e-10  # the tool's margin for the rounding of the post (as for τ)
    if post_error is not None:
        z = z + np.asarray(post_error, float)[pair_input]
    for q in range(k):
        t = q * h
        if q == 0:
            x, r = centres, r0
        else:
            sub = max(1, int(np.ceil(problem.substeps * q / k)))
            x = kern.post(centres, Uc, t, sub)
            Phi, g = growth[q]
            r = np.einsum("pkl,pl->pk", Phi[pair_input], r0) + g[pair_input]
        Blo, Bhi = x - r - z, x + r + z
        Dlo, Dhi, ok = _enclose(f_fn, Blo, Bhi, Uc, h, w=problem.disturbance_radius)
        lo[:, q], hi[:, q] = Dlo, Dhi
        settled &= ok & np.all(np.isfinite(x), axis=1)
        widen = np.maximum(widen, np.maximum(Blo - Dlo, Dhi - Bhi))
    if not landing:
        return lo, hi, settled, widen
    x = kern.post(centres, Uc, problem.tau, problem.substeps)
    Phi, g = growth[k]
    r = np.einsum("pkl,pl->pk", Phi[pair_input], r0) + g[pair_input]
    settled &= np.all(np.isfinite(x), axis=1)
    return lo, hi, settled, widen, x - r - z, x + r + z


def unsafe_pairs(problem, kern, U, centres, r0, js, cls, lo_space, hi_space, eta,
                 holds, post_error=None, budget=None, letters=None) -> tuple:
    """Per pair (the centre (P, n) and half-widths ``r0`` (P, n) of its cell, its input index
    ``js`` (P,)) whether its flow pipe may leave what must hold at all times (``holds(lo, hi)``
    per box, :func:`dqverify.games.formula.always_holds`; None: nothing must). ``cls`` (P,):
    pairs of one class have the same input, the same half-widths and the same coordinates
    where f reads the state, so their pipes are translates: one pipe is computed per class and
    moved, widened by a billionth of a cell for the rounding of the move. ``[lo_space,
    hi_space]`` holds every centre; ``eta`` is the cell size the looseness is counted in;
    ``post_error`` (M, n) as for :func:`flow_pipes`. ``budget``: the most pieces (classes ×
    pieces per period) to compute, else :class:`PipeBudget` before any is (None: no limit).
    ``letters``: ``letters(lo, hi)`` of the automaton's atoms, or None.
    Returns (bad (P,), :class:`PipeCheck` without the disabled count, per pair its letter
    class (P,) int32 and the classes' (shown, landing) masks, or None without ``letters``)."""
    t0 = time.perf_counter()
    f_fn = problem.system.rhs_function()
    n = centres.shape[1]
    top_r0 = r0.max(axis=0) if len(r0) else np.asarray(eta, float) / 2
    w = problem.disturbance_radius
    k = pieces_for(f_fn, lo_space - top_r0, hi_space + top_r0, U, problem.tau, eta, w)
    _, first, cls = np.unique(cls, return_index=True, return_inverse=True)
    cls = cls.ravel()
    if budget is not None and len(first) * k > budget:
        raise PipeBudget(budget_message(len(first), k, budget))
    growth = [None] + [auto_growth_affine(problem.system, lo_space, hi_space, U,
                                          q * problem.tau / k, top_r0, w=w)
                       for q in range(1, k + (letters is not None))]
    rep = centres[first]  # one representative per class
    out = flow_pipes(problem, kern, rep, r0[first], U, js[first], k, growth, post_error,
                     landing=letters is not None)
    rlo, rhi, rok, rwiden = out[:4]
    loose = float(np.max(rwiden[rok] / eta)) if rok.any() else 0.0
    inv = np.zeros(n, bool)
    inv[list(problem.system.translation_invariant_dims())] = True
    bad = np.zeros(len(js), bool)
    classes = _LetterClasses() if letters is not None else None
    ids = np.empty(len(js), np.int32) if letters is not None else None
    step = max(1024, BATCH * 4 // (k * n))  # about 2 M coordinates per temporary (16 MB)
    for a in range(0, len(js), step):
        sel = slice(a, a + step)
        c = cls[sel]
        margin = (r0[sel] * 2e-9)[:, None, :]
        move = np.where(inv, centres[sel] - rep[c], 0.0)[:, None, :]  # (B, 1, n)
        lo = (rlo[c] + move - margin).reshape(-1, n)
        hi = (rhi[c] + move + margin).reshape(-1, n)
        b = np.zeros(len(lo), bool) if holds is None else ~holds(lo, hi)
        bad[sel] = b.reshape(-1, k).any(axis=1) | ~rok[c]
        if letters is not None:
            B = len(c)
            ids[sel] = classes.number(*_pipe_letters(  # the pieces carry the margin already
                letters, lo.reshape(B, k, n), hi.reshape(B, k, n),
                out[4][c] + move[:, 0] - margin[:, 0], out[5][c] + move[:, 0] + margin[:, 0],
                np.zeros(n)))
    check = PipeCheck(k, int(len(js)), 0, int((~rok[cls]).sum()), round(loose, 4),
                      round(time.perf_counter() - t0, 4),
                      letter_classes=0 if classes is None else len(classes.shown))
    return bad, check, None if classes is None else (ids, *classes.arrays())


def _class_key(js, coords, npts, inv) -> np.ndarray:
    """An integer per pair: its input and its cell's integer coordinates where f reads the
    state (``coords`` (P, n), ``npts`` per coordinate)."""
    key = np.asarray(js, np.int64)
    for d in np.flatnonzero(~inv):
        key = key * int(npts[d]) + np.asarray(coords[:, d], np.int64)
    return key


def _half_widths(problem, grid_half) -> np.ndarray:
    """The half-widths a pipe starts from: the cell's, widened by a measurement error z
    (``[abstraction] measurement_error``: the state is anywhere within z of its cell), as the
    abstraction widens them."""
    if problem.measurement_error is None:
        return grid_half
    return grid_half + np.asarray(problem.measurement_error, float)


class PipeFilter:
    """The flow pipes of a uniform grid's pairs, applied where the boxes are written: after
    the posts of every tile are filled and before their transitions are counted
    (:func:`dqverify.abstractions.uniform.build_uniform`), so the same code serves the boxes
    in memory, the tiles of a memory plan (memory-mapped or not) and the share of a dask
    worker. Every enabled pair whose pipe may leave what must hold at all times
    (``holds(lo, hi)``, :func:`dqverify.games.formula.always_holds`) is disabled in place.

    Pairs of one class (same input, same cell coordinates where f reads the state) have pipes
    that are translates of each other: the pipe is computed once per class, at the class's
    *canonical* centre (the translation-invariant coordinates at the grid's first centre), and
    moved, widened by a billionth of a cell for the rounding of the move. Canonical centres
    make the result independent of how the cells are split into tiles or workers. Pairs are
    taken :data:`CHUNK_PAIRS` at a time, so the per-pair temporaries are bounded whatever the
    grid; the pipes of the classes are kept only when some coordinate is translation invariant
    (otherwise every pair is its own class, and a pipe is dropped after its chunk).

    Construction computes what every tile shares (the pieces per period, the growth bounds at
    the pieces' ends: :class:`~dqverify.errors.EnclosureError` when they cannot be enclosed,
    before any box is built). ``budget``: the most pieces (classes × pieces per period) to
    compute; over it the filter leaves the boxes as they are and ``over_budget`` says why
    (the caller runs "sampled"). The filter visits the ranges it is given: a dask worker's
    build gives its own tiles."""

    def __init__(self, problem, grid, kern, inputs, holds, post_error=None, half=None,
                 budget=None, letters=None):
        self.problem, self.grid, self.kern, self.holds = problem, grid, kern, holds
        #: ``letters(lo, hi)`` of the automaton's atoms (:func:`~dqverify.games.formula.
        #: box_letters`): every pair's letter class is recorded (:class:`PipeLetters`)
        self.letters = letters
        self.classes = _LetterClasses()
        self.combo = None
        self.U = np.ascontiguousarray(np.atleast_2d(inputs), float)
        self.post = None if post_error is None else post_error.any_time
        self.budget = budget
        n = grid.n
        self.inv = np.zeros(n, bool)
        self.inv[list(problem.system.translation_invariant_dims())] = True
        self.r0 = _half_widths(problem, grid.eta / 2.0 if half is None
                               else np.asarray(half, float))
        self.top = grid.first + (grid.npts - 1) * grid.eta
        f_fn = problem.system.rhs_function()
        w = problem.disturbance_radius
        self.k = pieces_for(f_fn, grid.first - self.r0, self.top + self.r0, self.U,
                            problem.tau, grid.eta, w)
        self.growth = [None] + [auto_growth_affine(problem.system, grid.first, self.top,
                                                   self.U, q * problem.tau / self.k, self.r0,
                                                   w=w)
                                for q in range(1, self.k)]
        if letters is not None:  # the box at τ: its letters are the next sample's
            self.growth.append(auto_growth_affine(problem.system, grid.first, self.top,
                                                  self.U, problem.tau, self.r0, w=w))
        self.keys = np.empty(0, np.int64)  # the classes whose pipes are kept (sorted)
        self.lo = self.hi = self.llo = self.lhi = None
        self.ok = np.empty(0, bool)
        self.pairs = self.disabled = self.unsettled = 0
        self.loose = 0.0
        self.seconds = 0.0
        self.over_budget = None

    # ------------------------------------------------------------------ the pairs
    def _key(self, cells, js):
        return _class_key(js, self.grid.coords(cells), self.grid.npts, self.inv)

    def _chunks(self, lo, ranges):
        """The enabled pair ids of each chunk of the cells in ``ranges``."""
        M = len(self.U)
        step = max(1, CHUNK_PAIRS // M)
        for t0, t1 in ranges:
            for a in range(t0, t1, step):
                b = min(t1, a + step)
                en = np.flatnonzero(np.asarray(lo[a * M:b * M, 0]) >= 0)
                yield en + a * M

    def count_classes(self, lo, ranges) -> int:
        """The classes of the enabled pairs (each pair its own class without invariance)."""
        if not self.inv.any():
            return sum(len(p) for p in self._chunks(lo, ranges))
        M = len(self.U)
        seen = [np.unique(self._key(p // M, p % M)) for p in self._chunks(lo, ranges)]
        return len(np.unique(np.concatenate(seen))) if seen else 0

    def classes_bound(self, excluded) -> int:
        """An upper bound of :meth:`count_classes` before any box is built: the classes of
        every pair of a cell that is not ``excluded`` (N,)."""
        cells = np.flatnonzero(~np.asarray(excluded, bool))
        M = len(self.U)
        if not self.inv.any():
            return len(cells) * M
        key = _class_key(np.zeros(len(cells), np.int64), self.grid.coords(cells),
                         self.grid.npts, self.inv)
        return len(np.unique(key)) * M

    def _step(self, pipes=False) -> int:
        """Pairs per batch: about 2 M coordinates per temporary (16 MB) when moving and
        testing pipes; 8 times as many when computing them (fewer, larger numpy calls over
        the k pieces: each call's overhead is paid per piece)."""
        return max(1024, BATCH * (32 if pipes else 4) // (self.k * self.grid.n))

    def _pipes(self, centres, js):
        """flow_pipes of pairs at their canonical centres, in batches; the looseness noted.
        Returns (lo, hi, ok, llo, lhi): the landing boxes at τ where letters are recorded
        (else None)."""
        P, n, k = len(js), self.grid.n, self.k
        lo, hi = np.empty((P, k, n)), np.empty((P, k, n))
        ok = np.empty(P, bool)
        land = self.letters is not None
        llo, lhi = (np.empty((P, n)), np.empty((P, n))) if land else (None, None)
        step = self._step(pipes=True)
        for a in range(0, P, step):
            sel = slice(a, a + step)
            out = flow_pipes(self.problem, self.kern, centres[sel], self.r0, self.U, js[sel],
                             k, self.growth, self.post, landing=land)
            lo[sel], hi[sel], ok[sel], widen = out[:4]
            if land:
                llo[sel], lhi[sel] = out[4:]
            if ok[sel].any():
                self.loose = max(self.loose, float(np.max(widen[ok[sel]] / self.grid.eta)))
        return lo, hi, ok, llo, lhi

    def _keep_classes(self, cells, js, key) -> None:
        """The pipes of the classes among ``key`` not kept yet, computed and kept."""
        uk, first = np.unique(key, return_index=True)
        new = ~np.isin(uk, self.keys, assume_unique=True)
        if not new.any():
            return
        sel = first[new]
        canon = np.where(self.inv, self.grid.first, self.grid.centres(cells[sel]))
        lo, hi, ok, llo, lhi = self._pipes(canon, js[sel])
        keys = np.concatenate([self.keys, uk[new]])
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        join = lambda kept, a: (a if kept is None else np.concatenate([kept, a]))[order]  # noqa: E731
        self.lo, self.hi = join(self.lo, lo), join(self.hi, hi)
        self.ok = np.concatenate([self.ok, ok])[order]
        if llo is not None:
            self.llo, self.lhi = join(self.llo, llo), join(self.lhi, lhi)

    def _bad(self, cells, js) -> tuple:
        """Per pair whether its pipe may leave what must hold (or did not settle), and its
        letter class (None where letters are not recorded)."""
        g, n, k = self.grid, self.grid.n, self.k
        shared = bool(self.inv.any())
        if shared:
            key = self._key(cells, js)
            self._keep_classes(cells, js, key)
        bad = np.zeros(len(js), bool)
        ids = None if self.letters is None else np.empty(len(js), np.int32)
        step = self._step(pipes=not shared)
        margin = self.r0 * 2e-9
        for a in range(0, len(js), step):
            sel = slice(a, a + step)
            centres = g.centres(cells[sel])
            if shared:  # the class's pipe at its canonical centre, moved to the pair's
                c = np.searchsorted(self.keys, key[sel])
                lo, hi, ok = self.lo[c], self.hi[c], self.ok[c]
                move = np.where(self.inv, centres - g.first, 0.0)
                lo, hi = lo + move[:, None, :], hi + move[:, None, :]
                if ids is not None:
                    llo, lhi = self.llo[c] + move, self.lhi[c] + move
            else:  # every pair is its own class: its pipe, dropped after the batch
                lo, hi, ok, llo, lhi = self._pipes(centres, js[sel])
            if self.holds is not None:
                out = ~self.holds((lo - margin).reshape(-1, n), (hi + margin).reshape(-1, n))
                bad[sel] = out.reshape(-1, k).any(axis=1)
            if ids is not None:
                ids[sel] = self.classes.number(*_pipe_letters(self.letters, lo, hi, llo, lhi,
                                                              margin))
            bad[sel] |= ~ok
            self.unsettled += int((~ok).sum())
        return bad, ids

    def __call__(self, lo, hi, ranges) -> None:
        """Disable, in place in the rows ``lo``/``hi`` (N·M, n) of the cell ``ranges``, the
        enabled pairs whose pipe may leave what must hold at all times."""
        t0 = time.perf_counter()
        M = len(self.U)
        if self.budget is not None:
            C = self.count_classes(lo, ranges)
            if C * self.k > self.budget:
                self.over_budget = budget_message(C, self.k, self.budget)
                return
        if self.letters is not None and self.combo is None:
            self.combo = np.full(lo.shape[0], -1, np.int32)
        for pairs in self._chunks(lo, ranges):
            bad, ids = self._bad(pairs // M, pairs % M)
            if ids is not None:
                self.combo[pairs] = ids
            off = pairs[bad]
            disable_rows(lo, hi, off)
            self.pairs += len(pairs)
            self.disabled += len(off)
        self.seconds += time.perf_counter() - t0

    def check(self) -> PipeCheck:
        """What the filter proved, as the report gives it."""
        return PipeCheck(self.k, self.pairs, self.disabled, self.unsettled,
                         round(self.loose, 4), round(self.seconds, 4),
                         letter_classes=len(self.classes.shown))

    def letter_result(self):
        """The :class:`PipeLetters` of the pairs examined (None: letters not recorded)."""
        if self.letters is None:
            return None
        combo = self.combo if self.combo is not None else np.zeros(0, np.int32)
        return PipeLetters(combo, *self.classes.arrays())


def keep_safe_pairs(problem, model, centres, half, kern, holds, eta, post_error=None,
                    budget=None, letters=None) -> tuple:
    """The explicit ``model`` (the rows of a dynamic abstraction, before U₂ picks one input per
    successor set, since pipes differ per input) with every pair whose flow pipe may leave
    what must hold at all times disabled: (the model, the :class:`PipeCheck`, the
    :class:`PipeLetters` of its pairs where ``letters`` is given, else None). ``centres``
    and ``half`` (S, n): each state's cell, from its own region's lattice (its μ)."""
    M = model.n_inputs
    pairs = np.flatnonzero(np.diff(model.succ_off) > 0)
    states, js = pairs // M, pairs % M
    r0 = _half_widths(problem, half)[states]
    inv = np.zeros(centres.shape[1], bool)
    inv[list(problem.system.translation_invariant_dims())] = True
    rows = np.column_stack([js, r0, centres[states][:, ~inv]])
    _, key = np.unique(rows, axis=0, return_inverse=True)
    bad, check, lets = unsafe_pairs(
        problem, kern, np.asarray(model.inputs, float), centres[states], r0, js, key.ravel(),
        centres.min(axis=0), centres.max(axis=0), eta, holds,
        None if post_error is None else post_error.any_time, budget, letters)
    keep = np.ones(model.n_cells * M, bool)
    keep[pairs[bad]] = False
    out = keep_pairs(model, keep) if bad.any() else model
    found = None
    if lets is not None:
        combo = np.full(model.n_cells * M, -1, np.int32)
        combo[pairs] = lets[0]
        found = PipeLetters(combo, lets[1], lets[2])
    return out, replace(check, disabled=int(bad.sum())), found
