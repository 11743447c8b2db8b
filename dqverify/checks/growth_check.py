"""Growth bounds given by the user are checked by sampling, not trusted.

A ``kind = "map"`` or ``"ode"`` growth bound is the user's claim that every trajectory started
in a cell stays within r(τ) of the centre's; every verdict on a uniform abstraction rests on
it. Before synthesis, :func:`sample_growth` draws (cell, input) pairs of the abstraction
(seeded, uniformly over the enabled pairs), integrates from the corners of each cell, the
midpoints of its edges and random points inside it with a finer RK4 than the abstraction's
(``refine`` × its substeps), and looks up the cell each point lands in: a point outside the
pair's successor box is an escape, a counterexample to the abstraction
(:class:`~dqverify.errors.SoundnessAlarm`, exit 3). It also reports how much of the claimed
radius the samples use (the largest |x(τ) − x̄(τ)| / r per dimension) and, where the
automatic interval bound exists, which of the two is tighter.

The deviations from the centre's trajectory are measured with the same fine integrator and
added to the abstraction's nominal post: the check is about the growth bound, not about the
RK4 error of the nominal post (an assumption of the method, covered only by the margin z as in
SCOTS, reported as ``post_error``). Sampling can only refute a bound, never prove one (a bound that fails between samples
passes). The automatic bound (``kind = "auto"``) is proven by interval arithmetic; it is
sampled too, as a check of that machinery (no ratio or comparison is reported for it). The
real dynamics are sampled without the disturbance (a subset of the behaviours, so no false
alarm).
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from ..errors import DQVerifyError
from ..systems.growth import auto_growth_table
from ..systems.taylor import taylor_post
from .results import GrowthCheck

__all__ = ["sample_growth", "sample_dynamic", "enclose_sample", "DEFAULT_PAIRS",
           "ENCLOSED_PAIRS"]

#: (cell, input) pairs sampled by default
DEFAULT_PAIRS = 2000
#: (cell, input) pairs whose centre and corners are enclosed by interval Taylor steps
#: (:func:`enclose_sample`: about 0.3 ms a point on the vehicle, 0.9 ms on the aircraft)
ENCLOSED_PAIRS = 100


def _cell_points(n: int, rng, random_points: int) -> np.ndarray:
    """Offsets in units of the cell width, in [-1/2, 1/2]^n: corners, edge midpoints, random."""
    corners = np.array(list(itertools.product((-0.5, 0.5), repeat=n))) if n <= 8 else \
        rng.choice((-0.5, 0.5), size=(256, n))
    edges = []
    if n <= 6:
        for k in range(n):
            for rest in itertools.product((-0.5, 0.5), repeat=n - 1):
                e = list(rest)
                e.insert(k, 0.0)
                edges.append(e)
    pts = [corners] + ([np.array(edges)] if edges else [])
    if random_points:
        pts.append(rng.random((random_points, n)) - 0.5)
    return np.concatenate(pts)


def sample_growth(problem, grid, inputs, kern, boxes, margin, *, pairs=DEFAULT_PAIRS,
                  random_points=4, refine=4, seed=0, compare_auto=True) -> GrowthCheck:
    """Sample the abstraction's boxes against the real dynamics (see the module docstring);
    ``margin`` is the measurement margin z the boxes were widened by.

    Returns a :class:`~dqverify.checks.results.GrowthCheck`: ``escapes`` the number of sampled points outside their box, ``counterexample`` the first
    (cell, input, point, landing, box) or None, ``ratio`` the largest observed deviation over
    the claimed radius per dimension, ``auto`` a sentence comparing with the automatic bound
    (None where it is not computed)."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    M, n, N = len(inputs), grid.n, grid.size
    P = N * M
    cand = np.unique(rng.integers(0, P, size=min(P, 8 * pairs)))
    lo_c, hi_c = boxes.rows_of(cand)
    on = np.asarray(lo_c[:, 0]) >= 0
    cand, lo_c, hi_c = cand[on], lo_c[on], hi_c[on]
    if len(cand) > pairs:
        pick = np.sort(rng.choice(len(cand), size=pairs, replace=False))
        cand, lo_c, hi_c = cand[pick], lo_c[pick], hi_c[pick]
    if len(cand) == 0:
        return GrowthCheck(pairs=0, points=0, escapes=0, undefined=0, counterexample=None,
                           post_error=[0.0] * n, ratio=[0.0] * n, auto=None,
                           seconds=round(time.perf_counter() - t0, 6))
    cells, js = cand // M, cand % M
    offs = _cell_points(n, rng, random_points)
    K = len(offs)
    centres = grid.centres(cells)
    X = (centres[:, None, :] + offs[None, :, :] * grid.eta).reshape(-1, n)
    U = np.repeat(inputs[js], K, axis=0)
    Y, shift, Yn, post_error = _fine_posts(problem, kern, X, U, centres, inputs[js], refine,
                                           np.repeat(np.arange(len(cand)), K))
    lo = np.asarray(lo_c, np.int64)
    hi = np.asarray(hi_c, np.int64)
    lo_r = np.repeat(lo, K, axis=0)
    hi_r = np.repeat(hi, K, axis=0)
    # the landing cell, as the abstraction computes cell coordinates (SCOTS's xtoi)
    c = np.floor((Y - grid.first + grid.eta / 2.0) / grid.eta)
    inside = _landing_inside(grid, Y, lo_r, hi_r)
    finite = np.isfinite(Y).all(axis=1)
    # a trajectory along which f is not finite (outside its domain: sqrt of a negative number,
    # a pole) has no landing point; the model assumes f defined on the state space, so it is
    # counted and reported apart, not as an escape
    undefined = int(np.count_nonzero(~finite))
    bad = np.flatnonzero(~inside & finite)
    ce = None
    if len(bad):
        b = int(bad[0])
        a = b // K
        ce = {"cell": int(cells[a]), "input": inputs[js[a]].tolist(),
              "point": X[b].tolist(), "landed": (Y[b] + shift[a]).tolist(),
              "landed_cell": [None if not np.isfinite(v) else int(v) for v in c[b]],
              "box": [lo[a].tolist(), hi[a].tolist()]}
    with np.errstate(all="ignore"):
        dev = np.nanmax(np.where(np.isfinite(Y), np.abs(Y - np.repeat(Yn, K, axis=0)), np.nan)
                        .reshape(len(cand), K, n), axis=1)
        dev = np.where(np.isfinite(dev), dev, 0.0)
    ratio = [0.0] * n
    claimed = None
    if problem.growth_kind in ("map", "ode"):
        r0 = grid.eta / 2.0 + np.asarray(margin, float)  # as the abstraction starts it
        claimed = kern.radius(r0, centres, inputs[js], problem.tau, problem.substeps)
        with np.errstate(all="ignore"):
            q = np.where(claimed > 0, dev / claimed, np.where(dev > 0, np.inf, 0.0))
        ratio = [float(np.nanmax(q[:, k])) for k in range(n)]
    auto = None
    if compare_auto and claimed is not None:
        auto = _compare_auto(problem, grid, inputs, js, claimed)
    return GrowthCheck(pairs=int(len(cand)), points=int(len(X)), escapes=int(len(bad)),
                       undefined=undefined, counterexample=ce, post_error=post_error,
                       ratio=[round(v, 4) for v in ratio], auto=auto,
                       seconds=round(time.perf_counter() - t0, 6))


def _landing_inside(grid, Y, lo_r, hi_r) -> np.ndarray:
    """Per row of Y (points, rows of the boxes' cell ranges lo_r..hi_r): the cell it lands in,
    as the abstraction computes cell coordinates (SCOTS's xtoi), lies in the range."""
    c = np.floor((Y - grid.first + grid.eta / 2.0) / grid.eta)
    per = np.asarray(grid.periodic_mask, bool)
    npts = grid.npts.astype(np.int64)
    inside = np.isfinite(c).all(axis=1)
    for k in range(grid.n):
        ck = np.where(np.isfinite(c[:, k]), c[:, k], 0).astype(np.int64)
        if per[k]:
            inside &= np.mod(ck - lo_r[:, k], npts[k]) <= hi_r[:, k] - lo_r[:, k]
        else:
            inside &= (ck >= lo_r[:, k]) & (ck <= hi_r[:, k])
    return inside


def enclose_sample(problem, grid, inputs, kern, boxes, *, pairs=ENCLOSED_PAIRS,
                   seed=1) -> dict:
    """The abstraction against *proven* enclosures of the real flow, not a finer RK4
    (``post = "validated"``): for ``pairs`` enabled (cell, input) pairs (seeded), the centre and
    the corners of the cell are integrated by interval Taylor steps
    (:func:`dqverify.systems.taylor.taylor_post`: outward rounded, so the box holds the exact
    φ_τ, floating-point rounding included). An enclosure whose both ends land outside the
    pair's successor cells is a proven escape (one end outside: ``undecided``, counted). The
    nominal post of each centre (the abstraction's RK4, in floating point) must lie within the
    proven error bound of the exact flow: ``post_error`` is the largest distance per
    coordinate from a nominal post to its centre's enclosure, which the caller compares with
    the bound. Returns the record's dict (GrowthCheck ``enclosed``); ``escape``
    the first, or None."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    M, n = len(inputs), grid.n
    P = grid.size * M
    cand = np.unique(rng.integers(0, P, size=min(P, 8 * pairs)))
    lo_c, hi_c = boxes.rows_of(cand)
    on = np.asarray(lo_c[:, 0]) >= 0
    cand, lo_c, hi_c = cand[on][:pairs], np.asarray(lo_c[on][:pairs], np.int64), \
        np.asarray(hi_c[on][:pairs], np.int64)
    cells, js = cand // M, cand % M
    offs = np.concatenate([np.zeros((1, n)), _cell_points(n, rng, 0)])  # centre first
    K = len(offs)
    centres = grid.centres(cells)
    X = (centres[:, None, :] + offs[None, :, :] * grid.eta).reshape(-1, n)
    U = np.repeat(inputs[js], K, axis=0)
    lo, hi, ok = taylor_post(problem.system, X, X, U, problem.tau, problem.substeps)
    lo_r, hi_r = np.repeat(lo_c, K, axis=0), np.repeat(hi_c, K, axis=0)
    a_in, b_in = _landing_inside(grid, lo, lo_r, hi_r), _landing_inside(grid, hi, lo_r, hi_r)
    # both ends outside: the exact point is outside (the enclosure is far narrower than a
    # cell, so it cannot span the box); one end outside: not decided, counted
    bad = np.flatnonzero(ok & ~a_in & ~b_in)
    undecided = int(np.count_nonzero(ok & (a_in != b_in)))
    escape = None
    if len(bad):
        b = int(bad[0])
        a = b // K
        escape = {"cell": int(cells[a]), "input": inputs[js[a]].tolist(),
                  "point": X[b].tolist(), "enclosure": [lo[b].tolist(), hi[b].tolist()],
                  "box": [lo_c[a].tolist(), hi_c[a].tolist()]}
    with np.errstate(all="ignore"):
        nominal = kern.post(centres, inputs[js], problem.tau, int(problem.substeps))
    c_lo, c_hi, c_ok = lo[::K], hi[::K], ok[::K]
    gap = np.maximum(np.maximum(c_lo - nominal, nominal - c_hi), 0.0)  # to the nearest point
    gap = np.where(c_ok[:, None] & np.isfinite(gap), gap, 0.0)
    width = np.where(ok[:, None], hi - lo, 0.0)
    return {"pairs": int(len(cand)), "points": int(len(X)), "enclosed": int(ok.sum()),
            "escapes": int(len(bad)), "undecided": undecided, "escape": escape,
            "widest": [float(v) for v in width.max(axis=0)] if len(X) else [0.0] * n,
            "post_error": [float(v) for v in gap.max(axis=0)] if len(cand) else [0.0] * n,
            "seconds": round(time.perf_counter() - t0, 6)}


def _fine_posts(problem, kern, X, U, centres, Uc, refine, pair_of) -> tuple:
    """The sampled points' posts, measured as the abstraction would see them: (Y, shift, the
    centres' nominal posts, post_error). The claim under test is the growth bound's:
    |x(τ; x0) − x(τ; centre)| ≤ r(τ). The deviations are measured with one (fine) integrator
    (``refine`` × the substeps) and added to the abstraction's own nominal post (point k of
    pair ``pair_of[k]``), so the integration error of that post (an assumption of the method,
    covered only by the margin z as in SCOTS; reported as ``post_error``) does not count as an
    escape."""
    sub = max(1, int(problem.substeps) * int(refine))
    with np.errstate(all="ignore"):
        Y = kern.post(X, U, problem.tau, sub)
        Yc = kern.post(centres, Uc, problem.tau, sub)
        Yn = kern.post(centres, Uc, problem.tau, int(problem.substeps))
    shift = np.where(np.isfinite(Yc) & np.isfinite(Yn), Yc - Yn, 0.0)
    post_error = [float(v) for v in np.abs(shift).max(axis=0)]
    return Y - shift[pair_of], shift, Yn, post_error


def _compare_auto(problem, grid, inputs, js, claimed) -> str | None:
    """Which bound is tighter on the sampled pairs: the user's or the automatic interval one
    (proven, for the whole state space). None where the automatic one cannot be computed."""
    try:
        with np.errstate(all="ignore"):
            tab = auto_growth_table(problem.system, grid.first, grid.last, inputs, problem.tau,
                                    grid.eta / 2.0, w=problem.disturbance_radius)
    except (DQVerifyError, ArithmeticError, ValueError):
        return None
    a = tab[js]
    if not np.all(np.isfinite(a)):
        return None
    tol = 1e-9  # relative: the two bounds computed along different roundings
    user_tighter = np.mean(np.all(claimed <= a * (1 + tol), axis=1))
    auto_tighter = np.mean(np.all(a <= claimed * (1 + tol), axis=1))
    ratio = claimed / np.maximum(a, 1e-300)
    same = user_tighter == 1.0 and auto_tighter == 1.0
    verdict = ("the two are equal to a relative 1e-9" if same else
               "the user's is tighter" if user_tighter > auto_tighter else
               "the automatic one is tighter" if auto_tighter > user_tighter else "neither")
    return (f"user bound <= automatic (proven) bound in every dimension on {user_tighter:.0%} "
            f"of the sampled pairs, >= on {auto_tighter:.0%} ({verdict}; largest ratio "
            f"user/automatic {float(np.max(ratio)):.3g})")


def sample_dynamic(problem, dm, inputs, kern, *, pairs=DEFAULT_PAIRS, random_points=4,
                   refine=4, seed=0) -> GrowthCheck:
    """:func:`sample_growth` for a dynamic model (explicit successor lists over a chain of
    regions, :class:`~dqverify.abstractions.dynamic.DynamicModel`): the pairs are drawn in every
    region (``pairs`` spread evenly over the regions, uniformly among each region's enabled
    pairs), the points of each state's cell that lie in its region are integrated with the
    finer RK4, the choosing rule tracks each landing point into a region (stay while in
    S_i^ω, else the next region if it holds the point, else the previous one) and the cell
    it lands in must be one of the pair's successors. As for boxes, the deviations from the
    centre's fine trajectory are added to the nominal post, so the RK4 error of the nominal
    post is reported (``post_error``) and not counted as an escape. No radius is claimed per
    pair here (the successor lists are the claim): ``ratio`` is empty."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    m = dm.model
    S, M = m.n_cells, m.n_inputs
    L = len(dm.regions)
    n = dm.centres.shape[1]
    enabled = np.diff(m.succ_off) > 0
    per = max(2, -(-pairs // max(L, 1)))
    cand = []
    for i in range(L):  # a loop over regions, not cells: a few hundred at most
        p = np.flatnonzero(enabled[dm.offsets[i] * M:dm.offsets[i + 1] * M]) + dm.offsets[i] * M
        if len(p):
            cand.append(np.sort(rng.choice(p, size=min(per, len(p)), replace=False)))
    if not cand:
        return GrowthCheck(pairs=0, points=0, escapes=0, undefined=0, counterexample=None,
                           post_error=[0.0] * n, ratio=[], auto=None,
                           seconds=round(time.perf_counter() - t0, 6))
    cand = np.concatenate(cand)
    states, js = cand // M, cand % M
    reg = dm.state_region[states]
    clo, chi = dm.cell_bounds()
    clo, chi = clo[states], chi[states]
    centres = dm.centres[states]
    # a state's cell is half-open, as the lattices locate points: a point on a cell's upper
    # edge belongs to the next cell, so the upper corners and edges are taken just inside
    offs = np.minimum(_cell_points(n, rng, random_points), 0.5 - 1e-7)
    K = len(offs)
    X = ((clo + chi)[:, None, :] / 2.0 + offs[None, :, :] * (chi - clo)[:, None, :]).reshape(-1, n)
    own = np.repeat(reg, K)
    Rlo = np.array([r.lo for r in dm.regions])
    Rhi = np.array([r.hi for r in dm.regions])
    for i, r in enumerate(dm.regions):  # a region that spans the heading's period holds
        if r.wrap >= 0:  # every heading (Region.wrap)
            Rlo[i, r.wrap], Rhi[i, r.wrap] = -np.inf, np.inf
    keep = _in_box(_aligned(dm, X, own), Rlo[own], Rhi[own])  # x ∈ cell ∩ S_i
    pair_of = np.repeat(np.arange(len(cand)), K)[keep]
    X, own = X[keep], own[keep]
    U = inputs[js[pair_of]]
    Y, shift, _, post_error = _fine_posts(problem, kern, X, U, centres, inputs[js], refine,
                                          pair_of)
    finite = np.isfinite(Y).all(axis=1)
    undefined = int(np.count_nonzero(~finite))
    Y = np.where(finite[:, None], Y, 0.0)
    # the choosing rule (DynamicModel.track), vectorised
    w = np.broadcast_to(np.asarray(dm.omega, float), (n,))
    stay = _in_box(_aligned(dm, Y, own), Rlo[own] + w, Rhi[own] - w)
    nxt = dm.next_region[own]
    prv = (np.full(len(own), -1, np.int64) if dm.prev_region is None
           else dm.prev_region[own])
    in_next = _in_box(_aligned(dm, Y, nxt), Rlo[nxt], Rhi[nxt])
    pv = np.maximum(prv, 0)
    in_prev = (prv >= 0) & _in_box(_aligned(dm, Y, pv), Rlo[pv], Rhi[pv])
    to = np.where(stay, own, np.where(in_next | ~in_prev, nxt, pv))
    Ya = _aligned(dm, Y, to)
    landed = np.full(len(Y), -1, np.int64)
    inside = _in_box(Ya, Rlo[to], Rhi[to])
    for r in np.unique(to[inside]):  # one lattice lookup per region
        sel = np.flatnonzero(inside & (to == r))
        c = dm.lattices[r].locate(Ya[sel])
        landed[sel] = np.where(c >= 0, dm.offsets[r] + c, -1)
    # membership of (pair, landed state) in the pair's successor list
    start = m.succ_off[cand]
    lens = m.succ_off[cand + 1] - start
    idx = np.repeat(start - np.concatenate([[0], np.cumsum(lens)[:-1]]), lens) \
        + np.arange(int(lens.sum()))
    keys = np.sort(np.repeat(cand.astype(np.int64), lens) * S + m.succ[idx].astype(np.int64))
    probe = cand[pair_of].astype(np.int64) * S + landed
    pos = np.minimum(np.searchsorted(keys, probe), len(keys) - 1)
    ok = (landed >= 0) & (keys[pos] == probe)
    bad = np.flatnonzero(~ok & finite)
    ce = None
    if len(bad):
        b = int(bad[0])
        a = int(pair_of[b])
        ce = {"cell": int(states[a]), "region": int(reg[a]), "input": inputs[js[a]].tolist(),
              "point": X[b].tolist(), "landed": (Y[b] + shift[a]).tolist(),
              "landed_region": int(to[b]), "landed_cell": int(landed[b]),
              "cell_box": [clo[a].tolist(), chi[a].tolist()]}
    return GrowthCheck(pairs=int(len(cand)), points=int(len(X)), escapes=int(len(bad)),
                       undefined=undefined, counterexample=ce, post_error=post_error, ratio=[],
                       auto=None, seconds=round(time.perf_counter() - t0, 6))


def _aligned(dm, X, regions) -> np.ndarray:
    """X with each heading shifted by a multiple of the period towards its region's centre
    (:meth:`DynamicModel.align`, vectorised)."""
    if dm.heading_dim is None:
        return X
    h = dm.heading_dim
    c = np.array([r.centre[h] for r in dm.regions])[regions]
    Xa = X.copy()
    Xa[:, h] += dm.period * np.round((c - X[:, h]) / dm.period)
    return Xa


def _in_box(X, lo, hi) -> np.ndarray:
    return np.all((X >= lo) & (X <= hi), axis=1)
