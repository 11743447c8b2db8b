"""Spec files (TOML) → validated :class:`Problem`.

Every key is checked; an error names the file, the key and what was
expected (:class:`~dqverify.errors.InvalidSpec`). The file format is
documented in ``docs/spec-format.md``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
import reprlib
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..abstractions.grid import UniformGrid
from ..abstractions.quantizer import UniformQuantizer, check_conditions
from ..abstractions.refinement import DEFAULT_ROUNDS
from ..abstractions.regions import AUTO_MU
from ..abstractions.sets import Box, Constraint, InputSet, NamedSet
from ..errors import (
    AutomatonError,
    DQVerifyError,
    ExpressionError,
    FormulaError,
    InvalidQuantizer,
    InvalidSpec,
    ResourceLimit,
    UnsupportedFormula,
)
from ..games.automata import simplify, task_of
from ..games.dpa import MAX_STEADY_NODES, steady_nodes
from ..games.formula import (
    MAX_BOX_ATOMS,
    Task,
    atoms,
    between_samples_obligation,
    input_invariants,
    letters_between,
    parse_formula,
)
from ..plugins import PluginError, available, load, missing_message
from ..problem import (
    CertificateOptions,
    Conditions,
    DynamicOptions,
    GuideOptions,
    Problem,
)
from ..resources import MemoryLimit, parse_scheduler, parse_size
from ..systems.codegen import KINKS, jumps_in
from ..systems.control import ControlSystem, symbols
from ..systems.expr import depends_on, folded_away, parse_expression, top_comparison
from ..systems.growth import growth_function, radius_symbols
from .files import reason
from .hoa import read_hoa

log = logging.getLogger(__name__)

__all__ = ["load_spec", "parse_spec", "parse_spec_text", "MAX_SPEC_BYTES", "LIMITS"]

#: default largest spec file read (bytes); ``load_spec(max_bytes=...)``, ``--max-spec-size``
MAX_SPEC_BYTES = 1 << 20
#: values of [execution] representation (Problem.representation)
REPRESENTATIONS = ("auto", "boxes", "factored")

#: bounds on sizes and counts that keep every stage's cost finite (key -> largest value);
#: each is checked with an error naming the key (docs/security.md)
LIMITS = {
    "states": 16,               # state dimension n
    "inputs": 16,               # input dimension m
    "sets": 256,                # named sets
    "boxes": 4096,              # boxes of all sets together
    "constraints": 256,         # `where` constraints of all sets together
    "substeps": 100_000,        # RK4 substeps per sampling period
    "max_steps": 1_000_000,     # closed-loop simulation periods (about 50 µs each)
    "check_points": 10_000,     # samples per period checked in the simulation
    "instructions": 50_000,     # casadi instructions of f (and of a growth bound)
    "iterations": 100_000,      # RRT* iterations of a guide
    "max_expansions": 1_000_000,  # hybrid-A* expansions of a guide (it reports progress)
}

_SHOW = reprlib.Repr()
_SHOW.maxstring = _SHOW.maxother = 60
_SHOW.maxlist = _SHOW.maxdict = 8
_SHOW.maxlevel = 3


def _r(value) -> str:
    """A short, bounded repr of untrusted input for error messages (deep or huge values
    are elided, never recursed into)."""
    return _SHOW.repr(value)

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z_0-9]*$")
_RESERVED = {"X", "F", "G", "U", "R", "true", "false", "pi", "e", "tau"}

_TOP_KEYS = {"name", "description", "system", "sampling", "state_space", "input_space",
             "growth_bound", "sets", "specification", "abstraction", "simulation", "conditions",
             "execution"}


class _V:
    """Validation helpers bound to one file."""

    def __init__(self, file):
        self.file = file

    def fail(self, key, msg):
        raise InvalidSpec(msg, file=self.file, key=key)

    def table(self, d, key, required=True, full=None):
        """``d[key]``, a table; errors name ``full`` (the dotted path, default ``key``)."""
        full = key if full is None else full
        if key not in d:
            if required:
                self.fail(full, "missing table")
            return {}
        v = d[key]
        if not isinstance(v, dict):
            self.fail(full, f"expected a table, got {type(v).__name__}")
        return v

    def at_most(self, value, limit_key, full, what):
        """Refuse ``value`` above ``LIMITS[limit_key]`` (a :class:`ResourceLimit`)."""
        if value > LIMITS[limit_key]:
            raise ResourceLimit(f"{value} {what}: more than the limit of {LIMITS[limit_key]}",
                                file=self.file, key=full)

    def keys(self, d, prefix, allowed, required=()):
        for k in d:
            if k not in allowed:
                import difflib
                hint = difflib.get_close_matches(k, list(allowed), n=1)
                extra = f"; did you mean {_r(hint[0])}?" if hint else ""
                self.fail(f"{prefix}{k}", f"unknown key{extra} (allowed: {', '.join(sorted(allowed))})")
        for k in required:
            if k not in d:
                self.fail(f"{prefix}{k}", "missing required key")

    def number(self, d, key, full, *, positive=False, integer=False, default=None):
        if key not in d:
            if default is not None:
                return default
            self.fail(full, "missing required key")
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(full, f"expected a number, got {_r(v)}")
        if integer and not (isinstance(v, int) or float(v).is_integer()):
            self.fail(full, f"expected an integer, got {_r(v)}")
        if not math.isfinite(v):
            self.fail(full, f"expected a finite number, got {_r(v)}")
        if positive and not v > 0:
            self.fail(full, f"expected a positive number, got {_r(v)}")
        return int(v) if integer else float(v)

    def vector(self, d, key, full, n, *, positive=False):
        if key not in d:
            self.fail(full, "missing required key")
        v = d[key]
        if not isinstance(v, list) or len(v) != n:
            self.fail(full, f"expected a list of {n} numbers, got {_r(v)}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                self.fail(f"{full}[{i}]", f"expected a finite number, got {_r(x)}")
            if positive and not x > 0:
                self.fail(f"{full}[{i}]", f"expected a positive number, got {_r(x)}")
            out.append(float(x))
        return np.array(out)

    def names(self, d, key, full):
        if key not in d:
            self.fail(full, "missing required key")
        v = d[key]
        if not isinstance(v, list) or not v or not all(isinstance(s, str) for s in v):
            self.fail(full, f"expected a non-empty list of names, got {_r(v)}")
        for s in v:
            if not _IDENT.match(s) or s in _RESERVED:
                self.fail(full, f"{_r(s)} is not a usable name (identifier, not one of "
                                f"{', '.join(sorted(_RESERVED))})")
        if len(set(v)) != len(v):
            self.fail(full, f"duplicate names in {_r(v)}")
        return tuple(v)

    def expr(self, text, full, env):
        if not isinstance(text, str):
            self.fail(full, f"expected an expression string, got {_r(text)}")
        try:
            return parse_expression(text, env)
        except ExpressionError as e:
            self.fail(full, str(e))


def _parse_disturbance(v, sysd, n):
    """``[system] disturbance = { lower = [...], upper = [...] }`` -> (lower, upper) or None."""
    if "disturbance" not in sysd:
        return None
    d = sysd["disturbance"]
    key = "system.disturbance"
    if not isinstance(d, dict):
        v.fail(key, f"expected a table {{ lower = [...], upper = [...] }} of {n} numbers each, "
                    f"got {_r(d)}")
    v.keys(d, f"{key}.", {"lower", "upper"}, ("lower", "upper"))
    lo = v.vector(d, "lower", f"{key}.lower", n)
    hi = v.vector(d, "upper", f"{key}.upper", n)
    for k in range(n):
        if not lo[k] <= hi[k]:
            v.fail(f"{key}.lower[{k}]", f"lower bound {lo[k]} exceeds upper bound {hi[k]}")
    return np.asarray(lo, np.float64), np.asarray(hi, np.float64)


def _parse_where(v, body, full, system, env, periodic):
    """A set's ``where``: a list of comparisons over the states (and parameters)."""
    key = f"{full}.where"
    wl = body["where"]
    if not isinstance(wl, list) or not wl:
        v.fail(key, 'expected a non-empty list of constraints such as "v*sin(gam) >= -0.91"')
    out = []
    for k, text in enumerate(wl):
        e = v.expr(text, f"{key}[{k}]", env)
        if depends_on(e, system.u):
            v.fail(f"{key}[{k}]", "a set constraint may use the states and parameters, "
                                  f"not the inputs {', '.join(system.input_names)}")
        lost = folded_away(text, e, env, system.x, system.state_names)
        if lost:
            v.fail(f"{key}[{k}]", f"casadi simplified the constraint so that it no longer depends "
                                  f"on {', '.join(lost)} (e.g. sqrt(p - 1) >= 0 becomes true, "
                                  "although it is undefined for p < 1): write it without the "
                                  "identity, e.g. p >= 1")
        per = [system.state_names[d] for d in range(system.n) if periodic[d]
               and depends_on(e, system.x[d])]
        if per:
            v.fail(f"{key}[{k}]", f"a set constraint may not depend on the periodic coordinate "
                                  f"{', '.join(per)} (its cells wrap around; use boxes for it)")
        try:
            out.append(Constraint.from_expression(text, system.x, e, top_comparison(text)))
        except InvalidSpec as err:
            v.fail(f"{key}[{k}]", f"{err}, got {_r(text)}")
        _check_size(v, out[-1].fn, f"{key}[{k}]")
    return tuple(out)


_DYN_KEYS = {"chooser", "Lambda", "M", "mu0", "eta0", "omega", "omega_in", "omega_out",
             "s0_lower", "s0_upper", "heading_dim", "epsilon", "guide", "quantizer",
             "quantizer_params", "input_reduction", "refine"}
_GUIDE_KEYS = {"kind", "visit", "points", "clearance", "seed", "iterations", "resolution",
               "reverse_cost", "heading_tolerance", "max_expansions", "closed"}


def _parse_dynamic(v, ab, n, sets, slo, shi, seta, periodic):
    """The [abstraction.dynamic] table: quantizer, regions, chooser and guide path."""
    d = v.table(ab, "dynamic", full="abstraction.dynamic")
    pre = "abstraction.dynamic."
    if n < 2:
        v.fail("abstraction.kind", "the dynamic abstraction plans its guide path in the first two "
                                   "state coordinates: it needs at least 2 states")
    v.keys(d, pre, _DYN_KEYS, ("Lambda", "omega", "guide"))
    lam = v.vector(d, "Lambda", pre + "Lambda", n, positive=True)
    mu0_auto = d.get("mu0") == "auto"  # chosen by the pipeline (regions.AUTO_MU)
    if mu0_auto and d.get("quantizer", "uniform") != "uniform":
        v.fail(pre + "mu0", "mu0 = \"auto\" needs the uniform quantizer")
    mu0 = min(AUTO_MU) if mu0_auto else v.number(d, "mu0", pre + "mu0", positive=True,
                                                 default=1.0)
    span = np.maximum(np.abs(slo), np.abs(shi)) + 2 * seta
    q, qname, M = _parse_quantizer(v, d, pre, lam, mu0, span)
    om = d["omega"]
    omega = (v.vector(d, "omega", pre + "omega", n, positive=True) if isinstance(om, list)
             else np.full(n, v.number(d, "omega", pre + "omega", positive=True)))
    out = {
        "quantizer": q, "quantizer_name": qname, "Lambda": lam, "M": M,
        "mu0": 1.0 if mu0_auto else mu0, "mu0_auto": mu0_auto,
        "omega": omega,
        "eta0": v.number(d, "eta0", pre + "eta0", positive=True, default=1.0),
        "omega_in": v.number(d, "omega_in", pre + "omega_in", positive=True, default=1.0),
        "omega_out": v.number(d, "omega_out", pre + "omega_out", positive=True, default=1.0),
        # S_0 may be left out (both bounds): the pipeline sizes it (abstractions.regions.
        # first_region)
        "s0_lower": v.vector(d, "s0_lower", pre + "s0_lower", n) if "s0_lower" in d else None,
        "s0_upper": v.vector(d, "s0_upper", pre + "s0_upper", n) if "s0_upper" in d else None,
        "epsilon": v.number(d, "epsilon", pre + "epsilon", positive=True, default=1.0),
        "chooser": d.get("chooser", "event"),
        "input_reduction": d.get("input_reduction", "successors"),
        "refine": int(v.number(d, "refine", pre + "refine", integer=True,
                               default=DEFAULT_ROUNDS)),
    }
    if out["refine"] < 0:
        v.fail(pre + "refine", f"expected a number of rounds >= 0, got {out['refine']}")
    if not isinstance(out["input_reduction"], str) or \
            out["input_reduction"] not in ("successors", "eta", "none"):
        v.fail(pre + "input_reduction", f"expected 'successors', 'eta' or 'none', got "
                                        f"{_r(out['input_reduction'])}")
    names = available("dqverify.choosers")
    if not isinstance(out["chooser"], str) or out["chooser"] not in names:
        v.fail(pre + "chooser", missing_message("dqverify.choosers", out["chooser"], names))
    if not 0 < out["omega_in"] <= 1:
        v.fail(pre + "omega_in", f"expected a number in (0, 1], got {out['omega_in']}")
    if not out["omega_out"] >= 1:
        v.fail(pre + "omega_out", f"expected a number >= 1, got {out['omega_out']}")
    if (out["s0_lower"] is None) != (out["s0_upper"] is None):
        which = "s0_upper" if out["s0_upper"] is None else "s0_lower"
        v.fail(pre + which, "give both bounds of S_0 (s0_lower and s0_upper), or neither (then "
                            "S_0 is sized from the dynamics at the initial state)")
    if out["s0_lower"] is not None and np.any(out["s0_lower"] >= out["s0_upper"]):
        v.fail(pre + "s0_lower", "each lower bound of S_0 must be below its upper bound")
    if out["s0_lower"] is not None and np.any(2 * omega >= out["s0_upper"] - out["s0_lower"]):
        v.fail(pre + "omega", "the ω-contraction of S_0 is empty (2ω >= its width)")
    hd = d.get("heading_dim")
    if hd is not None and (isinstance(hd, bool) or not isinstance(hd, int) or not 0 <= hd < n):
        v.fail(pre + "heading_dim", f"expected a state index in 0..{n - 1}, got {_r(hd)}")
    if hd is not None and not periodic[hd]:
        v.fail(pre + "heading_dim", f"the heading coordinate {hd} must be declared periodic")
    if hd is not None and out["s0_lower"] is not None:
        period = float(shi[hd] - slo[hd])
        if out["s0_upper"][hd] - out["s0_lower"][hd] > period * (1 + 1e-9):
            v.fail(pre + "s0_upper", f"the heading window of S_0 is wider than the heading's "
                                     f"period {period:g} (one whole period makes every region "
                                     "span it)")
    out["heading_dim"] = hd
    out["guide"] = _parse_guide(v, d, pre, n, sets, slo, shi)
    return DynamicOptions(**out)


def _parse_quantizer(v, d, pre, lam, mu0, span):
    """The static quantizer q of [abstraction.dynamic]: (q, its name, M levels per side)."""
    qname = d.get("quantizer", "uniform")
    if qname == "uniform":
        levels = float(np.max(span / (lam * mu0)))
        if not levels < 2.0 ** 40:
            v.fail(pre + "Lambda", f"Lambda·mu0 = {(lam * mu0).tolist()} is too fine for the state "
                                   f"space (about {levels:.3g} quantizer levels)")
        M = v.number(d, "M", pre + "M", positive=True, integer=True,
                     default=int(np.ceil(levels)) + 2)
        if "quantizer_params" in d:
            v.fail(pre + "quantizer_params", "the uniform quantizer takes no parameters")
        try:
            q = UniformQuantizer(lam, M)
        except InvalidQuantizer as e:
            v.fail(pre + "Lambda", str(e))
    else:
        if "M" not in d:
            v.fail(pre + "M", f"quantizer {_r(qname)}: expected M, the number of levels on each "
                              "side of 0")
        M = v.number(d, "M", pre + "M", positive=True, integer=True)
        q = _plugin_quantizer(v, d, pre, qname, lam, M)
    return q, qname, M


def _parse_guide(v, d, pre, n, sets, slo, shi) -> GuideOptions:
    """[abstraction.dynamic.guide]: the kind, its budget and resolution, and the sets to visit
    (or the waypoints)."""
    g = v.table(d, "guide", full=pre + "guide")
    gp = pre + "guide."
    v.keys(g, gp, _GUIDE_KEYS, ("kind",))
    gk = g["kind"]
    if gk not in ("astar", "rrt_star", "waypoints", "kinodynamic"):
        v.fail(gp + "kind", f"expected 'astar', 'rrt_star', 'kinodynamic' or 'waypoints', "
                            f"got {_r(gk)}")
    guide = {"kind": gk,
             "clearance": v.number(g, "clearance", gp + "clearance", default=0.0),
             "seed": v.number(g, "seed", gp + "seed", integer=True, default=0),
             "iterations": v.number(g, "iterations", gp + "iterations", positive=True,
                                    integer=True, default=4000),
             "resolution": v.number(g, "resolution", gp + "resolution", positive=True,
                                    default=0.1 if gk == "kinodynamic" else 0.05),
             "reverse_cost": v.number(g, "reverse_cost", gp + "reverse_cost", default=1.0),
             "heading_tolerance": v.number(g, "heading_tolerance", gp + "heading_tolerance",
                                           positive=True, default=0.2),
             "max_expansions": v.number(g, "max_expansions", gp + "max_expansions",
                                        positive=True, integer=True, default=200_000)}
    v.at_most(guide["iterations"], "iterations", gp + "iterations", "iterations")
    extent = float(np.min(shi[:2] - slo[:2]))
    if not guide["resolution"] <= extent / 4:
        v.fail(gp + "resolution", f"expected at most a quarter of the state space's extent in "
                                  f"the plane ({extent / 4:g}), got {guide['resolution']:g}")
    v.at_most(guide["max_expansions"], "max_expansions", gp + "max_expansions", "expansions")
    if guide["reverse_cost"] < 0:
        v.fail(gp + "reverse_cost", f"expected a number >= 0, got {guide['reverse_cost']}")
    closed = g.get("closed", True)
    if not isinstance(closed, bool):
        v.fail(gp + "closed", f"expected true or false, got {_r(closed)}")
    guide["closed"] = closed
    if gk == "waypoints":
        pts = g.get("points")
        if (not isinstance(pts, list) or len(pts) < 2
                or not all(isinstance(p, list) and len(p) == 2 for p in pts)):
            v.fail(gp + "points", "expected a list of at least two [x, y] points")
        for i, p in enumerate(pts):
            for k, c in enumerate(p):
                if isinstance(c, bool) or not isinstance(c, (int, float)) or \
                        not slo[k] <= c <= shi[k]:
                    v.fail(f"{gp}points[{i}][{k}]", f"expected a number in the state space "
                                                   f"[{slo[k]}, {shi[k]}], got {_r(c)}")
        guide["points"] = np.array(pts, float)
    else:
        vis = g.get("visit")
        if not isinstance(vis, list) or not vis or \
                any(not isinstance(s, str) or s not in sets for s in vis):
            v.fail(gp + "visit", f"expected a list of set names from {sorted(sets)}, got {_r(vis)}")
        for s in vis:  # the guide aims at the centre of the set's first box (x, y)
            b = sets[s].boxes[0]
            for k in range(min(2, n)):
                c = (b.lo[k] + b.hi[k]) / 2
                if not (math.isfinite(b.lo[k]) and math.isfinite(b.hi[k])
                        and slo[k] <= c <= shi[k]):
                    v.fail(gp + "visit", f"the guide aims at the centre of the first box of "
                                         f"{s!r}, which must be bounded and lie in the state "
                                         f"space in coordinate {k} (got [{b.lo[k]}, {b.hi[k]}])")
        guide["visit"] = tuple(vis)
    return GuideOptions(**guide)


def _plugin_quantizer(v, d, pre, name, lam, M):
    """A ``dqverify.quantizers`` plugin built as Q(Lambda, M, **quantizer_params), checked
    against conditions (i)-(iii) and for the cells (``edges``) the lattices are made of."""
    if not isinstance(name, str) or name not in available("dqverify.quantizers"):
        v.fail(pre + "quantizer", missing_message("dqverify.quantizers", name,
                                                  available("dqverify.quantizers")))
    params = d.get("quantizer_params", {})
    if not isinstance(params, dict):
        v.fail(pre + "quantizer_params", f"expected a table of numbers, got {_r(params)}")
    for k, val in params.items():
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            v.fail(f"{pre}quantizer_params.{k}", f"expected a number, got {_r(val)}")
    try:
        cls = load("dqverify.quantizers", name)
        q = cls(lam, M, **params)
        check_conditions(q)
    except PluginError as e:
        v.fail(pre + "quantizer", str(e))
    except InvalidQuantizer as e:
        v.fail(pre + "quantizer", f"quantizer {_r(name)}: {e}")
    except (TypeError, ValueError) as e:
        v.fail(pre + "quantizer_params", f"quantizer {_r(name)} refused its parameters: {e}")
    except Exception as e:  # third-party code: report it, never a traceback
        v.fail(pre + "quantizer", f"quantizer {_r(name)} failed: {type(e).__name__}: {e}")
    if not (hasattr(q, "levels") and hasattr(q, "edges")):
        v.fail(pre + "quantizer", f"quantizer {_r(name)} has no levels(l)/edges(l): its cells are "
                                  "unknown, so it cannot make an abstraction's lattices")
    return q


def _parse_conditions(v, data, n, seta, dyn):
    """The [conditions] table: (Theorems 1-2's :class:`Conditions`, defaulting to
    [abstraction.dynamic]'s values, or None; the :class:`CertificateOptions`)."""
    if "conditions" not in data:
        if dyn is None:
            return None, CertificateOptions()
        return Conditions(dyn.epsilon, dyn.Lambda, dyn.mu0, dyn.eta0, dyn.omega_in,
                          dyn.omega_out), CertificateOptions()
    c = v.table(data, "conditions")
    pre = "conditions."
    v.keys(c, pre, {"epsilon", "Lambda", "mu0", "eta0", "omega_in", "omega_out", "metric", "P",
                    "weights", "kappa", "max_boxes", "max_depth"}, ("epsilon", "eta0"))
    out = {"epsilon": v.number(c, "epsilon", pre + "epsilon", positive=True),
           "Lambda": (v.vector(c, "Lambda", pre + "Lambda", n, positive=True) if "Lambda" in c
                      else (dyn.Lambda if dyn else seta.copy())),
           "mu0": v.number(c, "mu0", pre + "mu0", positive=True, default=1.0),
           "eta0": v.number(c, "eta0", pre + "eta0", positive=True),
           "omega_in": v.number(c, "omega_in", pre + "omega_in", positive=True, default=1.0),
           "omega_out": v.number(c, "omega_out", pre + "omega_out", positive=True,
                                 default=1.0)}
    if not 0 < out["omega_in"] <= 1:
        v.fail(pre + "omega_in", f"expected a number in (0, 1], got {out['omega_in']}")
    if not out["omega_out"] >= 1:
        v.fail(pre + "omega_out", f"expected a number >= 1, got {out['omega_out']}")
    return Conditions(**out), CertificateOptions(**_parse_certificate_options(v, c, pre, n))


def _parse_certificate_options(v, c, pre, n) -> dict:
    """The certificate keys of [conditions]: ``metric`` ("auto", "quadratic", "weighted_inf"),
    a user metric ``P`` (n×n, symmetric positive definite) or ``weights`` (n positive), a rate
    ``kappa`` the proof must establish, and the proof's budget ``max_boxes``/``max_depth``.
    A user metric is checked by the proof, never trusted."""
    out = {}
    metric = c.get("metric", "auto")
    if metric not in ("auto", "quadratic", "weighted_inf"):
        v.fail(pre + "metric", f"expected \"auto\", \"quadratic\" or \"weighted_inf\", got "
                               f"{_r(metric)}")
    out["metric"] = metric
    if "P" in c and "weights" in c:
        v.fail(pre + "P", "give P (quadratic metric) or weights (weighted ∞-norm), not both")
    if "P" in c:
        M = c["P"]
        if not (isinstance(M, list) and len(M) == n and all(isinstance(r, list) and len(r) == n
                                                             for r in M)):
            v.fail(pre + "P", f"expected a {n}x{n} matrix (list of {n} rows), got {_r(M)}")
        rows = [v.vector({"r": r}, "r", f"{pre}P[{i}]", n) for i, r in enumerate(M)]
        P = np.array(rows, float)
        if not np.allclose(P, P.T, rtol=1e-12, atol=1e-12 * np.abs(P).max()):
            v.fail(pre + "P", "expected a symmetric matrix")
        if not np.linalg.eigvalsh(P).min() > 0:
            v.fail(pre + "P", f"expected a positive definite matrix (smallest eigenvalue "
                              f"{np.linalg.eigvalsh(P).min():.4g})")
        if metric == "weighted_inf":
            v.fail(pre + "metric", "P is a quadratic metric")
        out["P"] = P
    if "weights" in c:
        out["weights"] = v.vector(c, "weights", pre + "weights", n, positive=True)
        if metric == "quadratic":
            v.fail(pre + "metric", "weights are a weighted ∞-norm metric")
    if "kappa" in c:
        if "P" not in c and "weights" not in c:
            v.fail(pre + "kappa", "a rate to prove needs its metric (P or weights)")
        out["kappa"] = v.number(c, "kappa", pre + "kappa", positive=True)
    out["max_boxes"] = v.number(c, "max_boxes", pre + "max_boxes", positive=True, integer=True,
                                default=20_000)
    if out["max_boxes"] > 10_000_000:
        v.fail(pre + "max_boxes", f"at most 10000000, got {out['max_boxes']}")
    out["max_depth"] = v.number(c, "max_depth", pre + "max_depth", positive=True, integer=True,
                                default=30)
    if out["max_depth"] > 200:
        v.fail(pre + "max_depth", f"at most 200, got {out['max_depth']}")
    return out


def _plugin_system(v, sysd):
    """A ControlSystem from a ``dqverify.dynamics`` plugin and [system.parameters]."""
    name = sysd["plugin"]
    if not isinstance(name, str):
        v.fail("system.plugin", f"expected a plugin name, got {_r(name)}")
    for k in ("states", "inputs", "dynamics", "definitions"):
        if k in sysd:
            v.fail(f"system.{k}", "not allowed with system.plugin (the plugin defines it)")
    try:
        plug = load("dqverify.dynamics", name)
    except DQVerifyError as e:
        v.fail("system.plugin", str(e))
    params = dict(plug.parameters)
    pd = sysd.get("parameters", {})
    if not isinstance(pd, dict):
        v.fail("system.parameters", "expected a table")
    for k in pd:
        if k not in params:
            v.fail(f"system.parameters.{k}", f"unknown parameter of plugin {_r(name)} (it has: "
                                             f"{', '.join(sorted(params)) or 'none'})")
        params[k] = v.number(pd, k, f"system.parameters.{k}")
    try:
        return ControlSystem.from_rhs(plug.rhs, tuple(plug.states), tuple(plug.inputs), params)
    except TypeError as e:
        v.fail("system.plugin", f"plugin {_r(name)}: {e}")


def _check_size(v, fn, key):
    """The compiled kernels are straight-line code: refuse functions too large to compile."""
    k = fn.n_instructions()
    if k > LIMITS["instructions"]:
        raise ResourceLimit(f"the expressions make {k} casadi instructions, more than the limit "
                            f"of {LIMITS['instructions']} (the kernels would take very long to "
                            "compile); simplify them or use definitions", file=v.file, key=key)


def _check_periodic(v, system, data, periodic):
    """f must repeat with the period of each periodic dimension (sampled check); for a map
    x⁺ = f(x, u) the periodic coordinates of x⁺ are compared modulo their periods."""
    if not any(periodic):
        return
    ss = data["state_space"]
    lo, hi = np.array(ss["lower"], float), np.array(ss["upper"], float)
    il, ih = np.array(data["input_space"]["lower"], float), np.array(data["input_space"]["upper"], float)
    rng = np.random.default_rng(0)
    X = lo + rng.random((256, system.n)) * (hi - lo)
    U = il + rng.random((256, system.m)) * (ih - il)
    f0 = system.evaluate(X, U)
    period = np.where(periodic, hi - lo, np.inf)
    for k in np.flatnonzero(periodic):
        X2 = X.copy()
        X2[:, k] += hi[k] - lo[k]
        f1 = system.evaluate(X2, U)
        d = f1 - f0
        if system.discrete:  # x⁺ on the circle: a whole period apart is the same point
            wrap = np.isfinite(period)
            d[:, wrap] -= period[wrap] * np.round(d[:, wrap] / period[wrap])
        err = np.nanmax(np.abs(d) / (1 + np.abs(f0)))
        if not err <= 1e-9:
            v.fail("state_space.periodic", f"dimension {k} ({system.state_names[k]}) is declared "
                                            f"periodic but f changes by {err:.3g} (relative) under a "
                                            f"shift by the period {hi[k] - lo[k]}")


#: largest HOA file read for ``formula_automaton``
MAX_HOA_BYTES = 10_000_000


def _parse_formula(v, spec, sets, file, input_sets=None):
    """(state formula AST or None, Task, formula text, input invariants) of the
    [specification] table.

    ``route = "auto"`` (default) solves the fixed shapes of :func:`classify` by their fixed
    points and every other formula through its deterministic parity automaton;
    ``route = "automaton"`` uses the automaton for every formula; ``formula_automaton`` names a
    HOA file whose automaton is used instead of translating (the formula, when also given, is
    what the closed loop is model-checked against). Input sets (``input_sets``) may appear in
    G (...) conjuncts only (:func:`~dqverify.games.formula.input_invariants`): they become
    invariants the game enforces by restricting each cell's inputs, and the formula solved is
    the state formula."""
    input_sets = input_sets or {}
    route = spec.get("route", "auto")
    if route not in ("auto", "automaton"):
        v.fail("specification.route", f"expected \"auto\" or \"automaton\", got {_r(route)}")
    if "formula" not in spec and "formula_automaton" not in spec:
        v.fail("specification", "expected a formula (or a formula_automaton file)")
    formula, ftext, task, inv = None, "", None, ()
    if "formula" in spec:
        ftext = spec["formula"]
        try:
            formula = parse_formula(ftext, set(sets) | set(input_sets))
            formula, inv = input_invariants(formula, input_sets)
        except (FormulaError, UnsupportedFormula) as e:
            v.fail("specification.formula", str(e))
    if inv and "formula_automaton" in spec:
        v.fail("specification.formula_automaton", "input sets in the formula are not "
                                                   "available with an automaton file")
    if "formula_automaton" in spec:
        hp = spec["formula_automaton"]
        if not isinstance(hp, str) or not hp:
            v.fail("specification.formula_automaton", f"expected a file name, got {_r(hp)}")
        base = Path(file).parent if file and not file.startswith("<") else Path(".")
        path = base / hp
        try:
            with open(path, "rb") as fh:
                raw = fh.read(MAX_HOA_BYTES + 1)
        except (OSError, ValueError) as e:
            v.fail("specification.formula_automaton",
                   f"cannot read {str(path)!r}: {reason(e)}")
        if len(raw) > MAX_HOA_BYTES:
            v.fail("specification.formula_automaton",
                   f"{str(path)!r} is larger than {MAX_HOA_BYTES} bytes")
        try:
            dpa = read_hoa(raw.decode("utf-8", errors="strict"), source=str(path),
                           names=set(sets))
        except UnicodeDecodeError as e:
            v.fail("specification.formula_automaton", f"{str(path)!r} is not UTF-8 text "
                                                      f"(byte {e.start})")
        except AutomatonError as e:
            v.fail("specification.formula_automaton", str(e))
        dpa = simplify(dpa)  # fewer states and priorities, the same language
        if formula is not None and not atoms(formula) <= set(dpa.atoms):
            v.fail("specification.formula_automaton",
                   f"the automaton's atoms {list(dpa.atoms)} miss the formula's "
                   f"{sorted(atoms(formula) - set(dpa.atoms))}")
        return formula, Task("automaton", automaton=dpa, source=str(path)), ftext, ()
    try:
        task = task_of(formula, route)
    except (UnsupportedFormula, ResourceLimit) as e:
        v.fail("specification.formula", str(e))
    return formula, task, ftext, inv


def load_spec(path, *, max_bytes: int | None = None) -> Problem:
    """Read and validate a spec file.

    The file is untrusted input: it must be at most ``max_bytes`` long (default
    :data:`MAX_SPEC_BYTES`), UTF-8 without NUL bytes, and TOML; any failure is an
    :class:`~dqverify.errors.InvalidSpec` naming the file.
    """
    path = Path(path)
    limit = MAX_SPEC_BYTES if max_bytes is None else int(max_bytes)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(limit + 1)
    except OSError as e:
        raise InvalidSpec(f"cannot read the file: {e.strerror or e}", file=str(path)) from None
    except ValueError as e:  # e.g. an embedded NUL in the path
        raise InvalidSpec(f"cannot read the file: {e}", file=str(path)) from None
    if len(raw) > limit:
        raise InvalidSpec(f"file larger than the limit of {limit} bytes (--max-spec-size)",
                          file=str(path))
    return parse_spec_text(raw, file=str(path))


def parse_spec_text(text, file: str = "<spec>") -> Problem:
    """Validate a spec given as TOML text (``str`` or UTF-8 ``bytes``)."""
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as e:
            raise InvalidSpec(f"not UTF-8 text (byte {e.start}: {e.reason}); spec files are "
                              "UTF-8 TOML", file=file) from None
    if not isinstance(text, str):
        raise InvalidSpec(f"expected TOML text, got {type(text).__name__}", file=file)
    if "\x00" in text:
        raise InvalidSpec(f"NUL byte at offset {text.index(chr(0))}: not a text file", file=file)
    if text.startswith("\ufeff"):
        text = text[1:]  # a UTF-8 byte-order mark
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InvalidSpec(f"not valid TOML: {e}", file=file) from None
    except RecursionError:
        raise InvalidSpec("not valid TOML here: arrays or tables nested too deeply",
                          file=file) from None
    return parse_spec(data, file=file)


@dataclass
class _System:
    """What the [system] table gives: the (nominal) system, the expression environment, the
    names and the disturbance box."""

    system: ControlSystem
    env: dict
    states: tuple
    inputs: tuple
    disturbance: tuple | None


@dataclass
class _Space:
    lower: np.ndarray
    upper: np.ndarray
    eta: np.ndarray
    periodic: tuple
    origin: np.ndarray | None = None
    warnings: tuple = ()


@dataclass
class _Growth:
    kind: str
    fn: object
    depends_on_state: tuple


@dataclass
class _Abstraction:
    kind: str
    dynamic: dict | None
    semantics: str
    exclude: list
    compare: object  # checked (a bool) in _cross_check, after the formula's route


@dataclass
class _Simulation:
    max_steps: int
    substeps: int
    check_points: int


@dataclass
class _Execution:
    max_memory: int | None
    tile_cells: int | None
    scheduler: tuple | None
    representation: str = "auto"


def _parse_system(v, data, system) -> _System:
    """[system]: states, inputs, parameters, definitions and dynamics (or a plugin, or a
    system built in code), the size limits, and the disturbance (the nominal system is f at
    the disturbance box's centre)."""
    sysd = v.table(data, "system", required=system is None)
    if system is not None:
        return_sys = system
    elif "plugin" in sysd:
        return_sys = _plugin_system(v, sysd)
    else:
        return_sys = None
    v.keys(sysd, "system.", {"states", "inputs", "parameters", "definitions", "dynamics",
                             "disturbance", "time"}
           | ({"plugin"} if return_sys else set()),
           () if return_sys else ("states", "inputs", "dynamics"))
    discrete = _parse_time(v, sysd, system)
    if return_sys is not None and return_sys.discrete != discrete:  # a plugin's rhs is the map
        return_sys = dataclasses.replace(return_sys, discrete=discrete)
    if return_sys:
        system = return_sys
        states, inputs = system.state_names, system.input_names
        env = system.environment()
    else:
        states = v.names(sysd, "states", "system.states")
        inputs = v.names(sysd, "inputs", "system.inputs")
        v.at_most(len(states), "states", "system.states", "states")
        v.at_most(len(inputs), "inputs", "system.inputs", "inputs")
        system, env = _system_from_table(v, sysd, states, inputs, discrete)
    v.at_most(system.n, "states", "system", "states")  # also for plugins and systems in code
    v.at_most(system.m, "inputs", "system", "inputs")
    _check_size(v, system.rhs_function(), "system.dynamics")
    disturbance = _parse_disturbance(v, sysd, system.n)
    if disturbance is not None:  # the nominal system: f at the disturbance box's centre
        system = system.shifted((disturbance[0] + disturbance[1]) / 2.0)
    return _System(system, env, tuple(states), tuple(inputs), disturbance)


def _parse_time(v, sysd, system) -> bool:
    """[system] time: "continuous" (dx/dt = f, the default) or "discrete" (x⁺ = f); a system
    built in code says it itself (the key must then agree)."""
    time = sysd.get("time", None)
    if time is not None and time not in ("continuous", "discrete"):
        v.fail("system.time", f"expected \"continuous\" or \"discrete\", got {_r(time)}")
    if system is not None:
        if time is not None and (time == "discrete") != system.discrete:
            v.fail("system.time", f"the system given in code is "
                                  f"{'discrete' if system.discrete else 'continuous'}-time")
        return system.discrete
    return time == "discrete"


def _system_from_table(v, sysd, states, inputs, discrete=False):
    """The system of a [system] table's expressions, and the environment of its names."""
    if set(states) & set(inputs):
        v.fail("system.inputs",
               f"names shared with the states: {sorted(set(states) & set(inputs))}")
    x, u, env = symbols(states, inputs)
    params = {}
    pd = v.table(sysd, "parameters", required=False, full="system.parameters")
    for k, val in pd.items():
        full = f"system.parameters.{k}"
        if not _IDENT.match(k) or k in _RESERVED or k in env:
            v.fail(full, "parameter names must be identifiers distinct from states, inputs and "
                         f"the reserved names {', '.join(sorted(_RESERVED))}")
        params[k] = v.number(pd, k, full)
        env[k] = params[k]
    dd = v.table(sysd, "definitions", required=False, full="system.definitions")
    for k, text in dd.items():
        full = f"system.definitions.{k}"
        if not _IDENT.match(k) or k in _RESERVED or k in env:
            v.fail(full, "definition names must be new identifiers")
        env[k] = v.expr(text, full, env)
    dyn = v.table(sysd, "dynamics", full="system.dynamics")
    v.keys(dyn, "system.dynamics.", set(states), states)
    rows = [v.expr(dyn[s], f"system.dynamics.{s}", env) for s in states]
    return ControlSystem.from_rows(x, u, rows, states, inputs, params, discrete), env


def _parse_sampling(v, data, discrete=False) -> tuple:
    """[sampling]: (τ, RK4 substeps per period). A discrete-time system needs no table: τ is
    then the length of one step (default 1, for the report's times) and nothing is
    integrated (substeps 1)."""
    samp = v.table(data, "sampling", required=not discrete)
    v.keys(samp, "sampling.", {"tau", "substeps"}, () if discrete else ("tau",))
    tau = v.number(samp, "tau", "sampling.tau", positive=True, default=1.0 if discrete else None)
    substeps = v.number(samp, "substeps", "sampling.substeps", positive=True, integer=True,
                        default=1 if discrete else 10)
    if discrete and substeps != 1:
        v.fail("sampling.substeps", f"a discrete-time system (system.time = \"discrete\") is "
                                    f"not integrated: expected 1 or no substeps, got {substeps}")
    v.at_most(substeps, "substeps", "sampling.substeps", "substeps")
    return tau, substeps


def _parse_space(v, data, key, dim, allow_periodic=False) -> _Space:
    """[state_space] or [input_space]: bounds, spacing (a usable grid), periodic axes."""
    d = v.table(data, key)
    v.keys(d, f"{key}.", {"lower", "upper", "eta", "origin"}
           | ({"periodic"} if allow_periodic else set()), ("lower", "upper", "eta"))
    lo = v.vector(d, "lower", f"{key}.lower", dim)
    hi = v.vector(d, "upper", f"{key}.upper", dim)
    eta = v.vector(d, "eta", f"{key}.eta", dim, positive=True)
    for k in range(dim):
        if lo[k] > hi[k]:
            v.fail(f"{key}.lower[{k}]", f"lower bound {lo[k]} exceeds upper bound {hi[k]}")
    per = d.get("periodic", [False] * dim)
    if not isinstance(per, list) or len(per) != dim or not all(isinstance(b, bool) for b in per):
        v.fail(f"{key}.periodic", f"expected a list of {dim} booleans, got {_r(per)}")
    default = None
    if d.get("origin", "zero") == "zero":
        try:
            default = UniformGrid.scots(lo, hi, eta, per)
        except InvalidSpec as e:
            v.fail(key, f"no usable grid: {e}")
    origin, notes = _parse_origin(v, d, key, lo, hi, eta, per, default)
    return _Space(lo, hi, eta, tuple(per), origin, notes)


def _parse_origin(v, d, key, lo, hi, eta, per, default) -> tuple:
    """``origin``: where the lattice is anchored — "zero" (SCOTS v0.2: the multiples of η, the
    default), "lower" (the lower bounds), "cells" (cells that tile [lower, upper] exactly:
    points lower + η/2 + kη, (upper − lower)/η an integer) or a list of numbers (points
    origin + kη). Returns
    (origin or None, warnings): without the key, a warning names each coordinate where the
    multiples of η drop a point that the lattice from the lower bound keeps inside
    [lower, upper]."""
    n = len(lo)
    if "origin" not in d:
        low = UniformGrid.lattice(lo, hi, eta, per, lo)
        notes = []
        for k in np.flatnonzero(low.npts > default.npts):
            pts = lambda g: f"{g.npts[k]} ({g.first[k]:g}, ..., {g.last[k]:g})"  # noqa: E731
            notes.append(f"[{key}] coordinate {k}: the lattice of multiples of eta = {eta[k]:g} "
                         f"has {pts(default)} points in [{lo[k]:g}, {hi[k]:g}], the one from "
                         f"the lower bound {pts(low)}: write origin = \"lower\" to use it, or "
                         f"origin = \"zero\" to keep SCOTS's anchoring without this warning")
        return None, tuple(notes)
    o = d["origin"]
    if o == "zero":
        return None, ()
    if o == "lower":
        origin = lo.copy()
    elif o == "cells":
        cells = (hi - lo) / eta
        bad = [k for k in range(n) if not per[k] and (
            cells[k] < 1 or abs(cells[k] - round(cells[k])) > 1e-9 * max(1.0, cells[k]))]
        if bad:
            k = bad[0]
            v.fail(f"{key}.origin", f"\"cells\" tiles [lower, upper] with cells of width eta: "
                                    f"(upper - lower)/eta must be a positive integer, got "
                                    f"{cells[k]:.6g} in coordinate {k}")
        origin = lo + eta / 2.0
    else:
        if not isinstance(o, list):
            v.fail(f"{key}.origin", f"expected \"zero\", \"lower\", \"cells\" or a list of "
                                    f"{n} numbers, got {_r(o)}")
        origin = v.vector(d, "origin", f"{key}.origin", n)
        for k in range(n):
            if per[k] and origin[k] != lo[k]:
                v.fail(f"{key}.origin[{k}]", f"coordinate {k} is periodic: its cells tile "
                                             f"[lower, upper) from the lower bound; write "
                                             f"{lo[k]:g} (or \"lower\")")
    try:
        UniformGrid.lattice(lo, hi, eta, per, origin)
    except InvalidSpec as e:
        v.fail(key, f"no usable grid: {e}")
    return origin, ()


def _parse_growth(v, data, sy: _System, tau) -> _Growth:
    """[growth_bound]: "auto", or the user's map / ODE in r (with the disturbance's radius
    added to an ODE)."""
    n = sy.system.n
    gbd = v.table(data, "growth_bound", required=False) or {"kind": "auto"}
    v.keys(gbd, "growth_bound.", {"kind", "expressions"}, ("kind",))
    kind = gbd["kind"]
    if kind not in ("auto", "map", "ode"):
        v.fail("growth_bound.kind", f"expected one of 'auto', 'map', 'ode', got {_r(kind)}")
    if kind == "ode" and sy.system.discrete:
        v.fail("growth_bound.kind", "a discrete-time system has no flow to integrate: use "
                                    "'auto' (from the map's Jacobian) or 'map' (r⁺ in closed "
                                    "form)")
    if kind not in ("map", "ode"):
        return _Growth(kind, None, tuple([False] * n))
    exprs = v.table(gbd, "expressions", full="growth_bound.expressions")
    rnames = [f"r_{s}" for s in sy.states]
    v.keys(exprs, "growth_bound.expressions.", set(rnames))
    r = radius_symbols(n)
    genv = dict(sy.env)
    genv.update({rn: r[k] for k, rn in enumerate(rnames)})
    genv["tau"] = tau
    rows = [v.expr(exprs[rn], f"growth_bound.expressions.{rn}", genv) if rn in exprs else None
            for rn in rnames]  # a row not given: unchanged (map), zero derivative (ode)
    w = None
    if sy.disturbance is not None:
        if kind == "map":
            v.fail("system.disturbance", "a disturbance needs growth_bound kind 'auto' or "
                                         "'ode' (a 'map' gives r(τ) in closed form and "
                                         "cannot account for it)")
        w = (sy.disturbance[1] - sy.disturbance[0]) / 2.0  # dr/dt = (the user's) + w
    gfn, depends = growth_function(kind, r, sy.system.x, sy.system.u, rows, w)
    _check_size(v, gfn, "growth_bound.expressions")
    return _Growth(kind, gfn, depends)


def _parse_sets(v, data, sy: _System, periodic, input_eta=None) -> tuple:
    """[sets.*]: boxes (±inf and "any" allowed) and ``where`` constraints, within the limits;
    a set with ``inputs`` is a box union over the inputs instead (an input atom). Returns
    (state sets, input sets)."""
    n = sy.system.n
    sets, input_sets = {}, {}
    sd = v.table(data, "sets", required=False)
    v.at_most(len(sd), "sets", "sets", "sets")
    counts = {"boxes": 0, "constraints": 0}
    for sname, body in sd.items():
        full = f"sets.{sname}"
        if not _IDENT.match(sname) or sname in _RESERVED:
            v.fail(full, f"set names must be identifiers, not one of {', '.join(sorted(_RESERVED))}")
        if not isinstance(body, dict):
            v.fail(full, "expected a table with key 'boxes' and/or 'where'")
        v.keys(body, f"{full}.", {"boxes", "where", "inputs"})
        if "inputs" in body:  # a set of inputs: its boxes are over the input coordinates
            if "boxes" in body or "where" in body:
                v.fail(f"{full}.inputs", "a set is over the states (boxes, where) or over the "
                                         "inputs (inputs), not both")
            tol = tuple(1e-9 * float(e) for e in input_eta) if input_eta is not None else ()
            input_sets[sname] = InputSet(sname, _parse_boxes(v, body, full, sy.system.m,
                                                             counts, "inputs"), tol)
            continue
        if "boxes" not in body and "where" not in body:
            v.fail(full, "expected 'boxes' (a list of boxes), 'where' (a list of constraints) "
                         "or both")
        where = (_parse_where(v, body, full, sy.system, sy.env, periodic) if "where" in body
                 else ())
        counts["constraints"] += len(where)
        v.at_most(counts["constraints"], "constraints", f"{full}.where", "constraints in all sets")
        sets[sname] = NamedSet(sname, _parse_boxes(v, body, full, n, counts), where)
    return sets, input_sets


def _parse_boxes(v, body, full, n, counts, key="boxes") -> tuple:
    """The boxes of one set (default: the whole space); ``key`` "inputs" for an input set."""
    bl = body.get(key, [["any"] * n])
    if not isinstance(bl, list) or not bl:
        v.fail(f"{full}.{key}", "expected a non-empty list of boxes, each a list of "
                                f"{n} entries [lo, hi] or \"any\"")
    boxes = []
    counts["boxes"] += len(bl)
    v.at_most(counts["boxes"], "boxes", f"{full}.{key}", "boxes in all sets")
    for bi, b in enumerate(bl):
        bk = f"{full}.{key}[{bi}]"
        if not isinstance(b, list) or len(b) != n:
            v.fail(bk, f"expected {n} entries ([lo, hi] or \"any\"), got {_r(b)}")
        lo, hi = [], []
        for k, iv in enumerate(b):
            if iv == "any":
                lo.append(-math.inf)
                hi.append(math.inf)
                continue
            if (not isinstance(iv, list) or len(iv) != 2
                    or any(isinstance(t, bool) or not isinstance(t, (int, float))
                           or math.isnan(t) for t in iv)):
                v.fail(f"{bk}[{k}]", f"expected [lo, hi] (numbers, ±inf allowed) or \"any\", "
                                     f"got {_r(iv)}")
            if iv[0] > iv[1]:
                v.fail(f"{bk}[{k}]", f"lower {iv[0]} exceeds upper {iv[1]}")
            lo.append(float(iv[0]))
            hi.append(float(iv[1]))
        boxes.append(Box(tuple(lo), tuple(hi)))
    return tuple(boxes)


def _parse_specification(v, data, sets, file, sy: _System, space: _Space, input_sets=None):
    """[specification]: (state formula AST, Task, formula text, initial state or None, input
    invariants)."""
    n = sy.system.n
    spec = v.table(data, "specification")
    v.keys(spec, "specification.", {"formula", "initial", "route", "formula_automaton",
                                    "between_samples"})
    formula, task, ftext, inv = _parse_formula(v, spec, sets, file, input_sets)
    initial = None
    if "initial" in spec:
        initial = v.vector(spec, "initial", "specification.initial", n)
        for k in range(n):
            if not space.periodic[k] and not space.lower[k] <= initial[k] <= space.upper[k]:
                v.fail(f"specification.initial[{k}]",
                       f"{initial[k]} lies outside the state space [{space.lower[k]}, "
                       f"{space.upper[k]}] ({sy.states[k]})")
    return formula, task, ftext, initial, inv


def _between_task(v, data, task, formula, ab, discrete):
    """The task under ``between_samples``: F G p and response conjuncts read their sets
    between samples in a way the fixed points' pipes do not decide, so where "proven" may
    apply (not asked "sampled", a flow, a translatable formula) they are solved through
    their automaton, which follows the letters between samples
    (:func:`~dqverify.games.formula.letters_between`). ``task`` unchanged elsewhere."""
    spec = data.get("specification") or {}
    if (discrete or task.kind == "automaton" or formula is None
            or spec.get("between_samples", "proven") != "proven"
            or not (task.kind == "persistence" or task.responses)):
        return task
    try:
        alt = task_of(formula, "automaton")
    except (UnsupportedFormula, ResourceLimit):
        return task  # "proven" then says why not
    fits = (len(alt.automaton.atoms) <= MAX_BOX_ATOMS
            and steady_nodes(alt.automaton) <= MAX_STEADY_NODES)
    return alt if fits else task


def _parse_between(v, data, task, formula, ab, discrete) -> tuple:
    """[specification] between_samples: ("proven" | "sampled", the rule that decided).
    "proven" (flow pipes) needs stored uniform boxes or a dynamic model, a formula whose truth
    at samples carries to all times (:func:`~dqverify.games.formula.between_samples_obligation`),
    in either semantics. It is the default where those hold (tiles,
    dask and block tables are decided by the pipeline, which knows where the boxes live);
    elsewhere the default is "sampled", and the rule says why. Asked for where it cannot
    hold, it is bad input naming the key."""
    key = "specification.between_samples"
    spec = data.get("specification") or {}
    why = None
    _, w = between_samples_obligation(task, formula)
    if w is not None:
        why = f"\"proven\" cannot be shown for this formula: {w}"
    elif letters_between(task, formula):
        if len(task.automaton.atoms) > MAX_BOX_ATOMS:
            why = (f"\"proven\" follows the automaton through the letters between samples "
                   f"(this formula reads them) for at most {MAX_BOX_ATOMS} sets, not "
                   f"{len(task.automaton.atoms)}")
        elif steady_nodes(task.automaton) > MAX_STEADY_NODES:
            why = (f"\"proven\" follows the automaton through the letters between samples "
                   f"(this formula reads them) by a search over at most {MAX_STEADY_NODES} "
                   f"(state, priority) nodes; this automaton has "
                   f"{steady_nodes(task.automaton)}")
    if "between_samples" not in spec:
        if discrete:
            return "sampled", "a discrete-time system: nothing happens between steps"
        if why is not None:
            return "sampled", f"default: {why}"
        return "proven", "default"
    b = spec["between_samples"]
    if b not in ("proven", "sampled"):
        v.fail(key, f"expected \"proven\" or \"sampled\", got {_r(b)}")
    if b == "proven" and why is not None:
        v.fail(key, f"{why}; use \"sampled\" (the simulation still checks every sub-step)")
    return b, "the spec's [specification] between_samples"


def _parse_abstraction(v, data, n, sets, space: _Space, initial) -> _Abstraction:
    """[abstraction]: kind (and the dynamic table), semantics, excluded sets (the initial
    state outside them), the bisimulation comparison and the measurement error (its own
    checks; the cross-table ones are in :func:`_cross_check`)."""
    ab = v.table(data, "abstraction", required=False)
    v.keys(ab, "abstraction.", {"semantics", "exclude", "kind", "dynamic",
                                "compare_bisimulation", "measurement_error", "post"})
    akind = ab.get("kind", "uniform")
    if akind not in ("uniform", "dynamic"):
        v.fail("abstraction.kind", f"expected 'uniform' or 'dynamic', got {_r(akind)}")
    dyn = (_parse_dynamic(v, ab, n, sets, space.lower, space.upper, space.eta, space.periodic)
           if akind == "dynamic" else None)
    semantics = ab.get("semantics", "refinement")
    if semantics not in ("refinement", "bisimulation", "auto"):
        v.fail("abstraction.semantics", f"expected 'refinement', 'bisimulation' or 'auto', "
                                        f"got {_r(semantics)}")
    exclude = ab.get("exclude", [])
    if not isinstance(exclude, list) or any(not isinstance(e, str) or e not in sets
                                            for e in exclude):
        v.fail("abstraction.exclude", f"expected a list of set names from {sorted(sets)}, "
                                      f"got {_r(exclude)}")
    if initial is not None:
        for e in exclude:
            if sets[e].contains(initial[None])[0]:
                v.fail("specification.initial", f"{initial.tolist()} lies in the excluded set "
                                                f"{e!r} ([abstraction] exclude)")
    return _Abstraction(akind, dyn, semantics, exclude, ab.get("compare_bisimulation", False))


def _parse_post(v, data, system) -> tuple:
    """[abstraction] post: ("validated" | "rk4", the rule that decided). The default is
    "validated" (a proven bound on the RK4 error, at the cost of one table per input) where f
    is smooth in the state, else "rk4" (the bound needs fifth derivatives)."""
    key = "abstraction.post"
    ab = data.get("abstraction") or {}
    kinks = [] if system.discrete else jumps_in(system.rhs_function(), 0, KINKS)
    if "post" not in ab:
        if kinks:
            return "rk4", (f"default: f is not smooth in the state ({', '.join(kinks)}), so "
                           f"the RK4 error is covered by the margin z only")
        return "validated", "default: f is smooth, the RK4 error is bounded and proven"
    b = ab["post"]
    if b not in ("validated", "rk4"):
        v.fail(key, f"expected \"validated\" or \"rk4\", got {_r(b)}")
    if b == "validated" and kinks:
        v.fail(key, f"\"validated\" needs f five times differentiable in the state; it has "
                    f"{', '.join(kinks)}: use \"rk4\"")
    return b, "the spec's [abstraction] post"


def _parse_simulation(v, data, substeps, discrete=False) -> _Simulation:
    """[simulation]: periods, RK4 substeps and check points per period (a discrete-time system
    has neither: it is simulated step by step)."""
    sim = v.table(data, "simulation", required=False)
    v.keys(sim, "simulation.", {"max_steps"} if discrete else
           {"max_steps", "substeps", "check_points"})
    max_steps = v.number(sim, "max_steps", "simulation.max_steps", positive=True, integer=True,
                         default=1000)
    if discrete:
        v.at_most(max_steps, "max_steps", "simulation.max_steps", "steps")
        return _Simulation(max_steps, 1, 1)
    sim_sub = v.number(sim, "substeps", "simulation.substeps", positive=True, integer=True,
                       default=max(substeps, 10))
    checks = v.number(sim, "check_points", "simulation.check_points", positive=True,
                      integer=True, default=10)
    v.at_most(max_steps, "max_steps", "simulation.max_steps", "steps")
    v.at_most(sim_sub, "substeps", "simulation.substeps", "substeps")
    v.at_most(checks, "check_points", "simulation.check_points", "check points")
    return _Simulation(max_steps, sim_sub, checks)


def _parse_execution(v, data, akind) -> _Execution:
    """[execution]: the memory budget, the tile size and the dask scheduler (uniform only)."""
    exe = v.table(data, "execution", required=False)
    v.keys(exe, "execution.", {"max_memory", "tile_cells", "scheduler", "representation"})
    representation = "auto"
    if "representation" in exe:
        representation = exe["representation"]
        if representation not in REPRESENTATIONS:
            v.fail("execution.representation", f"expected one of {', '.join(REPRESENTATIONS)}"
                   f", got {representation!r}")
        if representation != "auto" and akind != "uniform":
            v.fail("execution.representation", "the representation of the boxes is chosen "
                   "for the uniform abstraction only")
    max_memory = None
    if "max_memory" in exe:
        try:
            max_memory = MemoryLimit(parse_size(exe["max_memory"]),
                                     "[execution] max_memory in the spec")
        except InvalidSpec as e:
            v.fail("execution.max_memory", str(e))
    tile_cells = None
    if "tile_cells" in exe:
        tile_cells = v.number(exe, "tile_cells", "execution.tile_cells", positive=True,
                              integer=True)
    scheduler = None
    if "scheduler" in exe:
        try:
            scheduler = parse_scheduler(exe["scheduler"], file=None, key=None)
        except InvalidSpec as e:
            v.fail("execution.scheduler", str(e))
        if akind != "uniform":
            v.fail("execution.scheduler", "distributed runs are available for the uniform "
                   "abstraction only")
    if (max_memory is not None or tile_cells is not None) and akind != "uniform":
        v.fail("execution.tile_cells" if tile_cells is not None else "execution.max_memory",
               "tiled runs are available for the uniform abstraction only (a dynamic "
               "abstraction is small by construction)")
    return _Execution(max_memory, None if tile_cells is None else int(tile_cells), scheduler,
                      representation)


def _cross_check(v, data, sy: _System, space: _Space, ab: _Abstraction, formula, task,
                 inputs_used=False, initial=None):
    """The checks that need several tables: the route of response formulas on a dynamic
    abstraction, the bisimulation comparison, the semantics against the quantizer, the
    disturbance and the measurement error, automaton formulas. Returns (task, conditions,
    certificate options, measurement error)."""
    n = sy.system.n
    akind, dyn, semantics = ab.kind, ab.dynamic, ab.semantics
    if akind == "uniform" and initial is not None:  # it must lie in a cell of the grid
        lo, hi = UniformGrid.lattice(space.lower, space.upper, space.eta, space.periodic,
                                     space.origin).hull()
        for k in range(n):
            if not space.periodic[k] and not lo[k] <= initial[k] <= hi[k]:
                v.fail(f"specification.initial[{k}]",
                       f"{initial[k]} lies in no cell of the grid: its cells cover "
                       f"[{lo[k]:g}, {hi[k]:g}] in {sy.states[k]} (the lattice's origin and eta "
                       "leave the rest of the state space uncovered)")
    if akind == "dynamic" and task.kind != "automaton" and task.responses:
        # the response monitor's fixed points need successor boxes; on a dynamic abstraction
        # the formula is solved through its parity automaton instead (explicit models)
        try:
            task = task_of(formula, "automaton")
        except (UnsupportedFormula, ResourceLimit) as e:
            v.fail("specification.formula", str(e))
    compare = ab.compare
    if not isinstance(compare, bool):
        v.fail("abstraction.compare_bisimulation", f"expected true or false, got {_r(compare)}")
    if compare and (akind != "dynamic" or semantics != "refinement"):
        v.fail("abstraction.compare_bisimulation", "only with kind = \"dynamic\" and "
                                                   "semantics = \"refinement\" (it solves the "
                                                   "uncertified bisimulation semantics beside)")
    if semantics != "refinement" and dyn is not None and dyn.mu0_auto:
        v.fail("abstraction.dynamic.mu0", "mu0 = \"auto\" is chosen in the refinement semantics "
                                          "only (Theorems 1-2 are checked for a given μ₀)")
    if semantics != "refinement" and dyn is not None and dyn.quantizer_name != "uniform":
        v.fail("abstraction.semantics", f"{_r(semantics)} is checked (Theorems 1-2) for the "
                                        "uniform quantizer only; use \"refinement\" with "
                                        f"quantizer {_r(dyn.quantizer_name)}")
    if inputs_used and (akind != "uniform" or semantics != "refinement"):
        v.fail("specification.formula", "input sets in the formula are available for the "
                                        "uniform abstraction in the refinement semantics (yet)")
    conditions, cert_options = _parse_conditions(v, data, n, space.eta, dyn)
    if sy.disturbance is not None and (semantics != "refinement" or compare):
        v.fail("abstraction.semantics" if semantics != "refinement"
               else "abstraction.compare_bisimulation",
               "a [system] disturbance needs the refinement semantics (Theorems 1-2 are "
               "proved for systems without disturbances)")
    meas = _parse_measurement(v, data.get("abstraction") or {}, n, akind, semantics,
                              space.periodic)
    if task.kind == "automaton":
        if semantics != "refinement":
            v.fail("abstraction.semantics", "formulas solved through an automaton need the "
                                            "refinement semantics (the runtime reads the letter "
                                            "of the state it measures)")
        if meas is not None and np.any(meas > 0):
            v.fail("abstraction.measurement_error", "formulas solved through an automaton are "
                                                    "not supported with a measurement error yet "
                                                    "(the automaton would read the letters of "
                                                    "measured, not true, states)")
    if semantics in ("bisimulation", "auto"):
        if conditions is None:
            v.fail("abstraction.semantics", f"{_r(semantics)} needs a [conditions] table "
                                            "(epsilon, eta0, ...) for Theorems 1-2")
    return task, conditions, cert_options, meas


def _parse_measurement(v, ab, n, akind, semantics, periodic):
    """[abstraction] measurement_error: SCOTS's z (uniform, refinement, not periodic)."""
    if "measurement_error" not in ab:
        return None
    meas = v.vector(ab, "measurement_error", "abstraction.measurement_error", n)
    if np.any(meas < 0):
        v.fail("abstraction.measurement_error", "expected non-negative bounds |x - x̃| <= z")
    if akind != "uniform" or semantics != "refinement":
        v.fail("abstraction.measurement_error", "measurement errors are supported for the "
                                                "uniform abstraction in the refinement "
                                                "semantics (SCOTS's)")
    for k in range(n):
        if periodic[k] and meas[k] > 0:
            v.fail(f"abstraction.measurement_error[{k}]",
                   "a measurement error on a periodic coordinate is not supported yet (the "
                   "labels of cells widened across the period's edge would need to wrap)")
    return meas


def _warned(notes) -> tuple:
    """Log each warning of the spec (stderr, also with -q) and keep them for report.json."""
    for w in notes:
        log.warning("warning: %s", w)
    return tuple(notes)


def parse_spec(data: dict, file: str = "<spec>", system: ControlSystem | None = None) -> Problem:
    """Validate a spec given as a dict (the parsed TOML).

    ``system`` replaces the ``[system]`` table's states, inputs and dynamics by a system built
    in code (:func:`dqverify.api.system_from_casadi`); everything else is validated as usual.
    One function per table, in the order of the checks, then :func:`_cross_check` for what
    needs several tables.
    """
    if not isinstance(data, dict):
        raise InvalidSpec(f"expected a table of tables, got {type(data).__name__}", file=file)
    if system is not None and not isinstance(system, ControlSystem):
        raise InvalidSpec(f"expected a ControlSystem, got {type(system).__name__}", file=file,
                          key="system")
    v = _V(file)
    sysd = data.get("system")
    if isinstance(sysd, dict) and system is None:  # it decides which tables are required
        _parse_time(v, sysd, None)
    discrete = ((system is not None and system.discrete)
                or (isinstance(sysd, dict) and sysd.get("time") == "discrete"))
    v.keys(data, "", _TOP_KEYS, (() if system is not None else ("system",))
           + (() if discrete else ("sampling",))
           + ("state_space", "input_space", "specification"))
    name = data.get("name", Path(file).stem)
    if not isinstance(name, str):
        v.fail("name", f"expected a string, got {_r(name)}")
    sy = _parse_system(v, data, system)
    n = sy.system.n
    tau, substeps = _parse_sampling(v, data, sy.system.discrete)
    state = _parse_space(v, data, "state_space", n, allow_periodic=True)
    inp = _parse_space(v, data, "input_space", sy.system.m)
    _check_periodic(v, sy.system, data, state.periodic)
    growth = _parse_growth(v, data, sy, tau)
    sets, input_sets = _parse_sets(v, data, sy, state.periodic, inp.eta)
    formula, task, ftext, initial, inv = _parse_specification(v, data, sets, file, sy, state,
                                                              input_sets)
    ab = _parse_abstraction(v, data, n, sets, state, initial)
    sim = _parse_simulation(v, data, substeps, sy.system.discrete)
    exe = _parse_execution(v, data, ab.kind)
    task, conditions, cert_options, meas = _cross_check(v, data, sy, state, ab, formula, task,
                                                        bool(inv), initial)
    task = _between_task(v, data, task, formula, ab, sy.system.discrete)
    between, between_rule = _parse_between(v, data, task, formula, ab, sy.system.discrete)
    post, post_rule = _parse_post(v, data, sy.system)
    return Problem(
        between_samples=between, between_rule=between_rule, post=post, post_rule=post_rule,
        post_explicit="post" in (data.get("abstraction") or {}),
        conditions=conditions, certificate_options=cert_options,
        name=name, file=file, system=sy.system, tau=tau, substeps=substeps,
        state_lower=state.lower, state_upper=state.upper, state_eta=state.eta,
        periodic=state.periodic, input_lower=inp.lower, input_upper=inp.upper,
        input_eta=inp.eta, growth_kind=growth.kind, growth_fn=growth.fn,
        growth_depends_on_state=growth.depends_on_state, sets=sets, formula=formula,
        formula_text=ftext, task=task, exclude=tuple(ab.exclude), semantics=ab.semantics,
        initial=initial, kind=ab.kind, dynamic=ab.dynamic, max_steps=sim.max_steps,
        compare_bisimulation=ab.compare, measurement_error=meas, disturbance=sy.disturbance,
        sim_substeps=sim.substeps, max_memory=exe.max_memory, tile_cells=exe.tile_cells,
        scheduler=exe.scheduler, spec_from_data=system is None,
        representation=exe.representation,
        sim_check_points=sim.check_points, description=str(data.get("description", "")),
        state_origin=state.origin, input_origin=inp.origin, input_sets=input_sets,
        input_invariants=inv, raw=data,
        # a dynamic abstraction lays its own lattices (multiples of Λμ): the state grid's
        # anchoring concerns it only through the "uniform" chooser
        warnings=_warned((state.warnings if ab.kind == "uniform" else ()) + inp.warnings))
