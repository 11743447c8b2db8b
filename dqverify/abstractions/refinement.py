"""Counterexample-guided refinement of a region chain (``[abstraction.dynamic] refine``).

A dynamic abstraction is realizable or not depending on the chain of regions the chooser
places along the guide path, not monotonically on its parameters (docs/dynamic.md, the open
track). When the synthesis leaves the initial state outside the winning domain, the chain is
broken somewhere: winning flows backwards along the chain (a state of S_i wins by moving, inside
S_i, to winning states of S_i or of the region it hands over to), so along the chain the
regions' winning fractions show where the backward winning set stops growing (the regions
just before a winning stretch) and where a winning stretch cannot go on (the regions just after
it). :func:`broken_regions` finds them; :func:`enlarge` makes those regions larger, about their
centre, and the pipeline rebuilds the model and solves again.

Soundness is unchanged: every round builds its model by :func:`dqverify.abstractions.dynamic.
build_dynamic` from the regions as they are, so it is a feedback refinement of the sampled
system like any other dynamic model, and the controller that is returned passes the same
independent checks. Enlarging a region about its centre keeps the choosing rules of the chain
(:func:`dqverify.abstractions.regions.check_chain`): an exit point in S_{i+1}^ω stays in the
larger region's ω-contraction, an exit point in S_i stays in S_i, and regions that met still
meet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks.results import Record
from .regions import Region

__all__ = ["RefinementRound", "win_fractions", "broken_regions", "enlarge",
           "DEFAULT_ROUNDS", "GROWTH", "WINNING"]

#: rounds of refinement when a dynamic spec does not say (``refine``)
DEFAULT_ROUNDS = 3
#: each round multiplies the width of a broken region by this, in every coordinate
GROWTH = 4.0 / 3.0
#: a region "wins" when at least this fraction of its states is in the winning domain
WINNING = 0.5
#: regions before a winning stretch and after it that a round changes
REACH = 3


@dataclass(frozen=True)
class RefinementRound(Record):
    """One round of the refinement loop: the model it solved (``states``, ``domain``, whether
    the initial state is won) and, when the round did not succeed, what the next one changes
    (``enlarged``: region indices, each ``growth`` times wider about its centre); ``stopped``:
    why the loop ended after this round without using its budget (the enlarged regions could
    not be built), or empty."""

    round: int
    regions: int
    states: int
    domain: int
    initial_won: bool
    enlarged: tuple = ()
    growth: float = 1.0
    stopped: str = ""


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


def enlarge(regions, indices, growth: float = GROWTH, *, heading_dim=None,
            period: float = 2 * np.pi) -> list:
    """``regions`` with those of ``indices`` ``growth`` times wider about their centre (μ, η,
    index and events kept); a heading window is not widened beyond half a turn."""
    out = list(regions)
    for i in indices:
        r = regions[i]
        c, half = r.centre, (r.hi - r.lo) / 2.0 * growth
        if heading_dim is not None:
            half[heading_dim] = min(half[heading_dim],
                                    max(period / 4.0, (r.hi - r.lo)[heading_dim] / 2.0))
        out[i] = Region(c - half, c + half, r.mu, r.eta, r.index, r.events)
    return out
