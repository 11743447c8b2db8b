"""Counterexample-guided refinement of a region chain (``[abstraction.dynamic] refine``).

A dynamic abstraction is realizable or not depending on the chain of regions the chooser
places along the guide path, not monotonically on its parameters (docs/dynamic.md, the open
track). When the synthesis leaves the initial state outside the winning domain, the chain is
broken somewhere: winning flows backwards along the chain (a state of S_i wins by moving, inside
S_i, to winning states of S_i or of the region it hands over to), so along the chain the
regions' winning fractions show where the backward winning set stops growing (the regions
just before a winning stretch) and where a winning stretch cannot go on (the regions just after
it). :func:`broken_regions` finds them. Two moves change them: :func:`enlarge` makes them
larger about their centre, :func:`finer` halves their μ (a finer lattice in the same box).
:class:`ChainRefinement` picks the move (enlarging first, repeated while the winning domain
grows; after three rounds without growth they are undone and the finer μ is tried), and the
pipeline rebuilds the model and solves again.

Soundness is unchanged: every round builds its model by :func:`dqverify.abstractions.dynamic.
build_dynamic` from the regions as they are, so it is a feedback refinement of the sampled
system like any other dynamic model, and the controller that is returned passes the same
independent checks. Enlarging a region about its centre keeps the choosing rules of the chain
(:func:`dqverify.abstractions.regions.check_chain`): an exit point in S_{i+1}^ω stays in the
larger region's ω-contraction, an exit point in S_i stays in S_i, and regions that met still
meet; a finer μ leaves the boxes as they are.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .regions import Region

__all__ = ["RefinementRound", "ChainRefinement", "win_fractions", "broken_regions", "enlarge",
           "finer", "DEFAULT_ROUNDS", "GROWTH", "ZOOM", "WINNING"]

#: rounds of refinement when a dynamic spec does not say (``refine``)
DEFAULT_ROUNDS = 3
#: each round multiplies the width of a broken region by this, in every coordinate
GROWTH = 4.0 / 3.0
#: the other move: a broken region's μ is multiplied by this (its cells Λμ finer, its box kept)
ZOOM = 0.5
#: rounds of a move that do not grow the winning domain before it is undone
PATIENCE = 3
#: a region "wins" when at least this fraction of its states is in the winning domain
WINNING = 0.5
#: regions before a winning stretch and after it that a round changes
REACH = 3


@dataclass(frozen=True)
class RefinementRound:
    """One round of the refinement loop: the model it solved (``states``, ``domain``, whether
    the initial state is won) and, when the round did not succeed, what the next one changes:
    the ``changed`` regions of round ``base``'s chain (the last round's, or the round a move
    that did not help is undone to), by ``move`` "enlarge" (each ``growth``
    times wider about its centre) or "finer" (its μ times ``zoom``); ``stopped``: why the loop
    ended after this round without using its budget (the changed regions could not be built),
    or empty."""

    round: int
    regions: int
    states: int
    domain: int
    initial_won: bool
    changed: tuple = ()
    move: str = ""
    growth: float = 1.0
    zoom: float = 1.0
    base: int = 0
    stopped: str = ""

    def to_dict(self) -> dict:
        """JSON-ready (report.json's ``refinement`` entries)."""
        d = asdict(self)
        d["changed"] = [int(i) for i in self.changed]
        return d


def win_fractions(offsets, domain) -> np.ndarray:
    """The fraction of each region's states that lies in the winning ``domain`` (S,) bool;
    ``offsets`` (L+1,) the first state of each region."""
    offsets = np.asarray(offsets, np.int64)
    counts = np.diff(offsets)
    c = np.concatenate([[0], np.cumsum(np.asarray(domain, np.int64))])
    won = c[offsets[1:]] - c[offsets[:-1]]
    return np.where(counts > 0, won / np.maximum(counts, 1), 0.0)


def broken_regions(fractions, next_region, *, reach: int = REACH,
                   winning: float = WINNING) -> list:
    """The regions where the chain breaks: for every winning stretch (consecutive regions
    along the chain of fraction ≥ ``winning``), the ``reach`` regions before it that do not
    win (the backward winning set stops growing there) and the ``reach`` regions after it that
    do not (the stretch cannot go on). With no winning region at all: every region. ``next_region``
    (L,) the region each hands over to (a closed chain returns to an earlier one)."""
    f = np.asarray(fractions, float)
    L = len(f)
    win = f >= winning
    if not win.any():
        return list(range(L))
    nxt = np.asarray(next_region, np.int64)
    prev = [[] for _ in range(L)]
    for i in range(L):
        if nxt[i] != i and 0 <= nxt[i] < L:
            prev[int(nxt[i])].append(i)
    out = set()
    for i in np.flatnonzero(win):
        j = int(nxt[i])  # after the stretch: the losing regions it would hand over to
        for _ in range(reach):
            if j == i or not 0 <= j < L or win[j]:
                break
            out.add(j)
            j = int(nxt[j])
        front = [int(p) for p in prev[i] if not win[p]]  # before it: the losing predecessors
        for _ in range(reach):
            out.update(front)
            front = [int(p) for q in front for p in prev[q] if not win[p] and p not in out]
    return sorted(out)


class ChainRefinement:
    """The loop's memory: each round's regions and domain, and which move was tried from which
    round. A move is repeated on its own result (cumulatively) while the winning domain grows;
    after ``patience`` rounds of a move that did not grow it beyond its base's, those rounds
    are undone (the next round starts again from the base) and the other move is tried. When
    both were tried from a base, the last round becomes the base. The broken regions are those
    of the round the move is applied to; when no region is broken (every region mostly won,
    the initial state's cell not) the move changes the initial state's region."""

    MOVES = ("enlarge", "finer")

    def __init__(self, heading_dim=None, period: float = 2 * np.pi, patience: int = PATIENCE,
                 initial_region: int = 0):
        self.heading_dim, self.period, self.patience = heading_dim, period, patience
        self.initial_region = initial_region
        self.regions, self.domains, self.breaks = [], [], []
        self.base, self.move, self.since = 0, "enlarge", 0
        self.tried = {}

    def record(self, regions, domain: int, fractions, next_region) -> None:
        """The round just solved: its regions, domain size and per-region win fractions."""
        self.regions.append(list(regions))
        self.domains.append(int(domain))
        self.breaks.append(broken_regions(fractions, next_region))

    def next(self) -> tuple:
        """(the next round's regions, the round they are changed from, the move, the changed
        region indices) after a round that did not win."""
        r = len(self.domains) - 1
        start = r  # by default the move goes on from the last round
        if r > 0:
            if self.domains[r] > self.domains[self.base]:
                self.base, self.since = r, 0  # the move helped: go on from here with it
            else:
                self.since += 1
                if self.since >= self.patience:
                    self.tried.setdefault(self.base, set()).add(self.move)
                    left = [m for m in self.MOVES if m not in self.tried[self.base]]
                    if left:  # undo the rounds since the base, try the other move there
                        self.move, start = left[0], self.base
                    else:
                        self.base, self.move = r, "enlarge"
                    self.since = 0
        changed = tuple(self.breaks[start])
        if not changed:  # every region mostly won, the initial state's cell not: its region
            changed = (self.initial_region,)
        base = self.regions[start]
        if self.move == "enlarge":
            new = enlarge(base, changed, heading_dim=self.heading_dim, period=self.period)
        else:
            new = finer(base, changed)
        return new, start, self.move, changed


def finer(regions, indices, zoom: float = ZOOM) -> list:
    """``regions`` with those of ``indices`` zoomed in: μ multiplied by ``zoom`` (a lattice of
    cells Λμ that many times finer per coordinate), the box, η, index and events kept. The
    chain's rules are about the boxes only, so they hold as before."""
    out = list(regions)
    for i in indices:
        r = regions[i]
        out[i] = Region(r.lo, r.hi, r.mu * zoom, r.eta, r.index, r.events, r.wrap)
    return out


def enlarge(regions, indices, growth: float = GROWTH, *, heading_dim=None,
            period: float = 2 * np.pi) -> list:
    """``regions`` with those of ``indices`` ``growth`` times wider about their centre (μ, η,
    index and events kept); a heading window is not widened beyond half a turn, and one that
    spans the whole period (:attr:`Region.wrap`) stays as it is."""
    out = list(regions)
    for i in indices:
        r = regions[i]
        c, half = r.centre, (r.hi - r.lo) / 2.0 * growth
        if heading_dim is not None:
            half[heading_dim] = min(half[heading_dim],
                                    max(period / 4.0, (r.hi - r.lo)[heading_dim] / 2.0))
        if r.wrap >= 0:
            half[r.wrap] = (r.hi - r.lo)[r.wrap] / 2.0
        out[i] = Region(c - half, c + half, r.mu, r.eta, r.index, r.events, r.wrap)
    return out
