"""Regions S_i, their ω-contractions, the discrete events and the choosers (Section IV-B).

A :class:`Region` is a box S_i with its zoom parameter μ_i and input
parameter η_i. Its ω-contraction S_i^ω = {x ∈ S_i : d(x, x') ≤ ω ⇒ x' ∈ S_i}
is, for a box, the box shrunk by ω on every side (the same for the
Euclidean and the ∞ metric; ω may be a vector, one entry per coordinate).

Discrete events (the paper's e = (a, b, c)):

* a — the state lies in S_i \\ S_i^ω (a new region must be chosen);
* b — S_i meets the obstacles 𝒪;
* c — S_i meets the safe set 𝒪_s (targets).

Update rules (8)–(9): μ_{i+1} = Ω_in μ_i if b or c, else Ω_out μ_i, with
Ω_in ∈ (0, 1] and Ω_out ≥ 1 (Ω_in = Ω_out = 1 keeps μ fixed, as in the
paper's example). Since ω is fixed and the regions scale with μ, the event
chooser does not contract μ below μ_0 · max(2.5 ω / half-width of S_0): a
smaller region would have an (almost) empty ω-contraction. The next region has the shape of S_0 scaled by
μ_{i+1}/μ_0, contains the exit point in its ω-contraction (hence meets
S_i) — :func:`check_chain` verifies exactly these rules.

Choosers (selected by name in the spec file, registered as entry points
``dqverify.choosers``):

* :class:`EventChooser` — the paper's strategy along a guide path;
* :class:`Remark1Chooser` — Remark 1: ω = Λμ (i.e. 1/(M+1) of the region
  half-width (M+1)Λμ), regions centre ± (M+1)Λμ;
* :class:`UniformChooser` — one region = the whole state box, μ fixed (the
  uniform abstraction).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidRegion

__all__ = ["Region", "contraction", "event_a", "event_b", "event_c", "update_mu",
           "EventChooser", "Remark1Chooser", "UniformChooser", "check_chain"]


@dataclass(frozen=True, eq=False)
class Region:
    """A chosen region: the box [lo, hi], μ_i, η_i and its index in the sequence.

    ``wrap`` is the periodic coordinate (the heading) in which the region spans the whole
    period, or -1: there [lo, hi] is one period, the region's lattice wraps around, and every
    value of that coordinate lies in the region and in its ω-contraction (a state never leaves
    the region by turning). Such a region lets a vehicle turn round inside it."""

    lo: np.ndarray
    hi: np.ndarray
    mu: float
    eta: float
    index: int = 0
    events: tuple = (0, 0, 0)  # (a, b, c) when the region was chosen
    wrap: int = -1

    @property
    def centre(self):
        return (self.lo + self.hi) / 2.0

    def _free(self, inside) -> np.ndarray:
        if self.wrap >= 0:
            inside[:, self.wrap] = True
        return np.all(inside, axis=1)

    def contains(self, X) -> np.ndarray:
        X = np.atleast_2d(X)
        return self._free((X >= self.lo) & (X <= self.hi))

    def contraction(self, omega) -> tuple:
        """(lo, hi) of S^ω (lo > hi in some coordinate when it is empty; in the ``wrap``
        coordinate S^ω is the whole period, whatever these bounds say)."""
        return contraction(self.lo, self.hi, omega)

    def in_contraction(self, X, omega) -> np.ndarray:
        lo, hi = self.contraction(omega)
        X = np.atleast_2d(X)
        return self._free((X >= lo) & (X <= hi))

    def meets(self, boxes) -> bool:
        """Does the region intersect one of ``boxes`` (a NamedSet's boxes)?"""
        for b in boxes:
            if _meet(self.lo, self.hi, np.array(b.lo), np.array(b.hi), self.wrap):
                return True
        return False

    def to_dict(self) -> dict:
        return {"index": self.index, "lo": self.lo.tolist(), "hi": self.hi.tolist(),
                "mu": self.mu, "eta": self.eta, "events": list(self.events), "wrap": self.wrap}


def _meet(alo, ahi, blo, bhi, wrap=-1) -> bool:
    """Do the boxes [alo, ahi] and [blo, bhi] intersect (any value of coordinate ``wrap``
    meets a region that spans its whole period)?"""
    ok = np.maximum(alo, blo) <= np.minimum(ahi, bhi)
    if wrap >= 0:
        ok[wrap] = True
    return bool(np.all(ok))


def contraction(lo, hi, omega):
    """The ω-contraction of the box [lo, hi]."""
    w = np.broadcast_to(np.asarray(omega, dtype=float), np.shape(lo))
    return np.asarray(lo) + w, np.asarray(hi) - w


def event_a(region: Region, x, omega) -> int:
    """1 if x ∈ S_i \\ S_i^ω."""
    return int(bool(region.contains(x)[0]) and not bool(region.in_contraction(x, omega)[0]))


def event_b(region: Region, obstacles) -> int:
    """1 if S_i ∩ 𝒪 ≠ ∅ (``obstacles``: NamedSets)."""
    return int(any(region.meets(o.boxes) for o in obstacles))


def event_c(region: Region, safe_sets) -> int:
    """1 if S_i ∩ 𝒪_s ≠ ∅."""
    return int(any(region.meets(s.boxes) for s in safe_sets))


def update_mu(mu: float, b: int, c: int, omega_in: float, omega_out: float) -> float:
    """Rules (8)–(9): contract (Ω_in) near obstacles or the safe set, else expand (Ω_out)."""
    if not (0 < omega_in <= 1):
        raise InvalidRegion(f"Ω_in must lie in (0, 1], got {omega_in}")
    if not omega_out >= 1:
        raise InvalidRegion(f"Ω_out must be at least 1, got {omega_out}")
    return mu * (omega_in if (b or c) else omega_out)


def check_chain(regions, exits, omega) -> None:
    """Verify the choosing rules along a region sequence.

    ``exits[i]`` is the point at which S_{i+1} was chosen: it must lie in
    S_i \\ S_i^ω and in S_{i+1}^ω, so S_{i+1} ∩ S_i ≠ ∅. Raises
    :class:`InvalidRegion` naming the region and the rule.
    """
    for i in range(len(regions) - 1):
        x = np.asarray(exits[i])
        a, b = regions[i], regions[i + 1]
        if not a.contains(x)[0]:
            raise InvalidRegion(f"region {i + 1} was chosen at a point outside region {i}")
        if not b.in_contraction(x, omega)[0]:
            raise InvalidRegion(f"the exit point of region {i} is not in the ω-contraction of "
                                f"region {i + 1}")
        if not _meet(a.lo, a.hi, b.lo, b.hi, max(a.wrap, b.wrap)):
            raise InvalidRegion(f"regions {i} and {i + 1} do not intersect")


@dataclass
class EventChooser:
    """The paper's event-based strategy along a guide path.

    Parameters
    ----------
    s0_lo, s0_hi : the first region S_0 (its shape is kept, scaled by μ/μ_0)
    omega : ω (scalar or per coordinate)
    mu0, eta0 : μ_0, η_0
    omega_in, omega_out : Ω_in ∈ (0, 1], Ω_out ≥ 1
    heading_dim : coordinate that follows the direction of the guide path
        (the vehicle's heading), or None
    path_dims : the coordinates the guide path lives in (default (0, 1))
    step : the path is walked in steps of this length
    angle_step : at the corners of the path the heading turns in steps of
        this angle (in place), so consecutive regions overlap in heading too
    close_loop : the path ends where it starts; the heading then turns back to
        S_0's (modulo 2π) so that the last region can hand over to S_0
    period : the period of the heading coordinate. An S_0 whose heading window is one
        whole period makes every region span it (:attr:`Region.wrap`): the regions then
        follow the path in position only and keep S_0's heading window whatever μ is
    mu_max : μ is never expanded beyond this (the bisimulation semantics sets it to
        μ_0 Ω_out^k with k the largest number of net expansions condition (18) admits)
    """

    s0_lo: np.ndarray
    s0_hi: np.ndarray
    omega: object
    mu0: float = 1.0
    eta0: float = 1.0
    omega_in: float = 1.0
    omega_out: float = 1.0
    heading_dim: int | None = None
    path_dims: tuple = (0, 1)
    step: float = 0.01
    angle_step: float = 0.02
    close_loop: bool = False
    mu_max: float = float("inf")
    period: float = 2 * np.pi
    exits: list = field(default_factory=list, repr=False)

    @classmethod
    def from_spec(cls, problem, **extra):
        """The chooser of a spec's ``[abstraction.dynamic]`` table."""
        d = problem.dynamic
        hd = d.heading_dim
        period = 2 * np.pi if hd is None else float(problem.state_upper[hd]
                                                       - problem.state_lower[hd])
        return cls(d.s0_lower, d.s0_upper, d.omega, mu0=d.mu0, eta0=d.eta0,
                   omega_in=d.omega_in, omega_out=d.omega_out, mu_max=d.mu_max,
                   heading_dim=hd, close_loop=d.guide.closed, period=period, **extra)

    def choose(self, path, obstacles=(), safe_sets=()) -> list:
        """Regions covering ``path``, S_0 first: a polyline in the path coordinates
        (K×len(path_dims)), or a trajectory of full states (K×n), whose heading is then
        followed as it is instead of being turned on the spot at corners."""
        s0_lo = np.asarray(self.s0_lo, float)
        s0_hi = np.asarray(self.s0_hi, float)
        half0 = (s0_hi - s0_lo) / 2.0
        w = np.broadcast_to(np.asarray(self.omega, float), half0.shape)
        if np.any(w >= half0):
            raise InvalidRegion("ω must be smaller than the half-widths of S_0 "
                                "(the ω-contraction would be empty)")
        hd = self.heading_dim
        h0 = None if hd is None else float((s0_lo[hd] + s0_hi[hd]) / 2)
        wrap = -1
        if hd is not None and s0_hi[hd] - s0_lo[hd] >= self.period * (1 - 1e-9):
            if s0_hi[hd] - s0_lo[hd] > self.period * (1 + 1e-9):
                raise InvalidRegion(f"the heading window of S_0 ({s0_hi[hd] - s0_lo[hd]:.6g}) is "
                                    f"wider than the period {self.period:.6g}")
            wrap = hd  # every region spans the heading's period: it follows the path in
            # position only
        path = np.asarray(path, float)
        if path.shape[1] == len(s0_lo):  # a trajectory of full states (kinodynamic guide)
            X = _walk_states(path, self.step, self.angle_step, hd)
        else:
            pts, heads = _walk(path, self.step, self.angle_step, h0, close=self.close_loop)
            X = np.repeat(((s0_lo + s0_hi) / 2.0)[None], len(pts), axis=0)
            X[:, list(self.path_dims)] = pts
            if hd is not None:
                X[:, hd] = heads
        if wrap >= 0:
            X[:, hd] = h0
        mu_floor = self.mu0 * float(np.max(2.5 * w / half0))
        first = Region(s0_lo, s0_hi, self.mu0, self.eta0, 0, wrap=wrap)
        first = Region(s0_lo, s0_hi, self.mu0, self.eta0, 0,
                       (0, event_b(first, obstacles), event_c(first, safe_sets)), wrap)
        regions, self.exits = [first], []
        cur = first
        for k in range(len(X)):
            x = X[k]
            if cur.in_contraction(x, w)[0]:
                continue
            b, c = cur.events[1], cur.events[2]
            # rules (8)-(9); μ is not contracted below the size at which S^ω would be
            # nearly empty (ω is fixed, the regions scale with μ)
            mu = max(update_mu(cur.mu, b, c, self.omega_in, self.omega_out), mu_floor)
            mu = min(mu, self.mu_max)  # e.g. the net expansions Theorem 2 admits
            half = half0 * mu / self.mu0
            wk = w
            room = 0.9 * (half - wk)
            # centre: towards the path ahead, as far as keeping x in the contraction allows
            k2 = k
            while k2 + 1 < len(X) and np.all(np.abs(X[k2 + 1] - x) <= room):
                k2 += 1
            centre = x + np.clip(X[min(k2 + 1, len(X) - 1)] - x, -room, room)
            lo, hi = centre - half, centre + half
            if wrap >= 0:  # the whole period, whatever μ
                lo[hd], hi[hd] = s0_lo[hd], s0_hi[hd]
            eta = self.eta0 * mu / self.mu0
            reg = Region(lo, hi, mu, eta, len(regions), wrap=wrap)
            reg = Region(lo, hi, mu, eta, len(regions),
                         (1, event_b(reg, obstacles), event_c(reg, safe_sets)), wrap)
            if not (cur.contains(x)[0] and reg.in_contraction(x, wk)[0]):
                raise InvalidRegion(f"cannot place region {len(regions)} so that the exit point "
                                    "is in its ω-contraction (walk the path in smaller steps)")
            self.exits.append(x)
            regions.append(reg)
            cur = reg
        return regions


@dataclass
class Remark1Chooser(EventChooser):
    """Remark 1: S_i = centre ± (M+1)Λμ_i, S_i^ω = centre ± MΛμ_i (ω = Λμ, i.e. 1/(M+1)
    of the half-width). ``Lambda`` (per coordinate) and ``M`` replace S_0's shape."""

    Lambda: np.ndarray = None
    M: int = 1

    @classmethod
    def from_spec(cls, problem):
        d = problem.dynamic
        levels = int(round(np.min((d.s0_upper - d.s0_lower) / 2 / (d.Lambda * d.mu0))))
        return EventChooser.from_spec.__func__(cls, problem, Lambda=d.Lambda,
                                                M=max(1, levels - 1))

    def choose(self, path, obstacles=(), safe_sets=()) -> list:
        lam = np.asarray(self.Lambda, float)
        centre = (np.asarray(self.s0_lo, float) + np.asarray(self.s0_hi, float)) / 2
        half = (self.M + 1) * lam * self.mu0
        self.s0_lo, self.s0_hi = centre - half, centre + half
        self.omega = lam * self.mu0
        return EventChooser.choose(self, path, obstacles, safe_sets)


@dataclass
class UniformChooser:
    """One region: the whole state box with μ fixed (the uniform abstraction)."""

    lo: np.ndarray
    hi: np.ndarray
    mu0: float = 1.0
    eta0: float = 1.0

    @classmethod
    def from_spec(cls, problem):
        d = problem.dynamic
        return cls(problem.state_lower, problem.state_upper, d.mu0, d.eta0)

    def choose(self, path=None, obstacles=(), safe_sets=()) -> list:
        r = Region(np.asarray(self.lo, float), np.asarray(self.hi, float), self.mu0, self.eta0, 0)
        return [Region(r.lo, r.hi, r.mu, r.eta, 0,
                       (0, event_b(r, obstacles), event_c(r, safe_sets)))]


def _walk(path, step, angle_step, h0=None, close=False):
    """Points every ``step`` along a polyline, with the (unwrapped) heading of the path.

    At a corner (and at the start, from the initial heading ``h0``) the
    heading turns in place in steps of at most ``angle_step``.
    """
    pts, heads = [], []
    prev = h0
    for a, b in zip(path[:-1], path[1:]):
        seg = b - a
        L = float(np.linalg.norm(seg))
        if L == 0:
            continue
        h = float(np.arctan2(seg[1], seg[0]))
        if prev is not None:
            h = prev + (h - prev + np.pi) % (2 * np.pi) - np.pi  # shortest turn
            turns = int(np.ceil(abs(h - prev) / angle_step))
            for t in range(1, turns):
                pts.append(a.copy())
                heads.append(prev + (h - prev) * t / turns)
        k = max(1, int(np.ceil(L / step)))
        for s in range(k):
            pts.append(a + seg * (s / k))
            heads.append(h)
        prev = h
    if close and h0 is not None and prev is not None:
        target = prev + (h0 - prev + np.pi) % (2 * np.pi) - np.pi  # h0 modulo 2π, nearest
        turns = int(np.ceil(abs(target - prev) / angle_step))
        for t in range(1, turns + 1):
            pts.append(path[-1].copy())
            heads.append(prev + (target - prev) * t / turns)
        prev = target
    pts.append(path[-1])
    heads.append(prev if prev is not None else 0.0)
    return np.array(pts), np.array(heads)


def _walk_states(X, step, angle_step, heading_dim=None):
    """Points along a trajectory of full states, linearly interpolated so that consecutive
    points are at most ``step`` apart in every coordinate (``angle_step`` in the heading,
    which is unwrapped first so that it turns the short way)."""
    X = np.array(X, float, copy=True)
    lim = np.full(X.shape[1], float(step))
    if heading_dim is not None:
        X[:, heading_dim] = np.unwrap(X[:, heading_dim])
        lim[heading_dim] = angle_step
    if len(X) < 2:
        raise InvalidRegion("the guide path has a single point: nothing to cover with regions "
                            "(is the guide's resolution coarser than the state space?)")
    d = np.abs(np.diff(X, axis=0))
    k = np.maximum(1, np.ceil(np.max(d / lim, axis=1))).astype(int)
    seg = np.repeat(np.arange(len(k)), k)
    frac = np.concatenate([np.arange(m) / m for m in k])
    out = X[seg] + (X[seg + 1] - X[seg]) * frac[:, None]
    return np.vstack([out, X[-1:]])


#: the zooms ``mu0 = "auto"`` tries, coarsest first (:func:`coarsest_mu`)
AUTO_MU = tuple(2.0 ** k for k in range(3, -6, -1))  # 8, 4, ..., 1/32


def coarsest_mu(s0_lo, s0_hi, omega, boxes, *, wrap=-1, candidates=AUTO_MU):
    """``mu0 = "auto"``: the coarsest μ₀ of ``candidates`` whose successor boxes fit in
    S_0^ω, the starting point of the refinement loop (which makes cells finer where the chain
    breaks). ``boxes(mu)`` gives the successor boxes (lo, hi), each (M, n), of the cell Λμ wide
    at S_0's centre under every input; the heading of an S_0 that spans its period (``wrap``)
    always fits. Returns (μ₀, how far the boxes of that μ₀ reach beyond S_0^ω per coordinate
    at the next coarser candidate, or None when the coarsest fits), or None when no candidate
    fits."""
    clo, chi = contraction(np.asarray(s0_lo, float), np.asarray(s0_hi, float), omega)
    over = None
    for mu in candidates:
        lo, hi = boxes(mu)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            continue
        out = np.maximum(np.max(clo - lo, axis=0), np.max(hi - chi, axis=0))
        if wrap >= 0:
            out[wrap] = -np.inf
        if np.all(out <= 0):
            return mu, over
        over = np.maximum(out, 0.0)
    return None


#: the automatic S_0 (:func:`first_region`) is this many times the least half-width
FIRST_REGION_SAFETY = 1.5


def first_region(x0, Lambda, mu0, omega, displacement, spread, *, heading_dim=None,
                 period: float = 2 * np.pi) -> tuple:
    """(lo, hi) of an automatic S_0 around the initial state ``x0``, for specs that leave
    ``s0_lower``/``s0_upper`` out.

    ``displacement`` (n,): the largest move of x0 in one period over the inputs;
    ``spread`` (n,): the largest distance between the posts of the corners of a cell Λμ₀ wide
    centred on x0 and x0's own. A successor box of a cell near the centre then reaches at most
    displacement + spread + Λμ₀/2 from it, so the half-width ω + that keeps the boxes of the
    cells near the centre inside the region, with the ω-contraction around them: the
    coarsest region the growth allows. It is taken ``FIRST_REGION_SAFETY`` times larger, at
    least 2.5 ω (below that the chooser's floor on μ would exceed μ₀), rounded up to whole
    cells, and a heading window at most a quarter of the period on each side. The refinement
    loop (:mod:`.refinement`) changes it if the chain it starts does not win."""
    x0 = np.asarray(x0, float)
    step = np.asarray(Lambda, float) * mu0
    w = np.broadcast_to(np.asarray(omega, float), x0.shape)
    h = FIRST_REGION_SAFETY * (w + np.asarray(displacement, float) + np.asarray(spread, float)
                               + step / 2.0)
    h = np.maximum(h, 2.5 * w)
    h = np.ceil(h / step - 1e-9) * step
    if heading_dim is not None:
        h[heading_dim] = min(h[heading_dim], period / 4.0)
    return x0 - h, x0 + h
