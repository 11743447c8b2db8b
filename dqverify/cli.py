"""Command line: ``dqverify verify SPEC [--out DIR]``, ``dqverify export SPEC --graph FILE``.

Exit codes: 0 the specification holds from the initial state (and the
simulation of the real dynamics confirms it; without an initial state: the winning
domain is non-empty and certified); 1 unrealizable or violated (without an initial
state: the domain is empty); 2 bad input or usage (also a problem beyond
``--max-memory`` even in tiles); 3 inconclusive (an independent check disagrees with the
synthesized guarantee, or refutes a claim it rests on: a soundness alarm) or an
internal error (a bug: rerun with ``--debug`` for the traceback); 130 interrupted.

Spec files are untrusted input (docs/security.md): every failure to read, parse or
validate one is a :class:`~dqverify.errors.DQVerifyError` printed as
``dqverify: error: FILE: [KEY] message`` with exit 2; outputs go to ``--out DIR`` or
``out/<name>`` with the name reduced to one safe path component, written atomically.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import re
import sys
import threading
import time
from pathlib import Path

from . import __version__
from .errors import DQVerifyError, InvalidSpec, SoundnessAlarm
from .plugins import status
from .resources import (MemoryLimit, check_memory, format_bytes, memory_limit, parse_scheduler,
                        parse_size)

# The stages are imported inside the commands that need them ("# deferred: start-up"): numpy,
# casadi, numba and networkx take from 0.15 s to about 1 s to load, and `dqverify --help` or a
# usage error answers in a few hundredths of a second without them.

__all__ = ["main", "entry"]

EXIT_HOLDS, EXIT_VIOLATED, EXIT_BAD_INPUT, EXIT_INCONCLUSIVE = 0, 1, 2, 3
EXIT_INTERNAL, EXIT_INTERRUPTED = 3, 130

log = logging.getLogger("dqverify")

# control and bidirectional-format characters are escaped before a message reaches the
# terminal (a spec's text must not move the cursor or reorder what the user reads)
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200b-\u200f\u202a-\u202e"
                      "\u2066-\u2069\ufeff]")


def _clean(text: str, limit: int = 4000) -> str:
    text = _CONTROL.sub(lambda m: f"\\u{ord(m.group()):04x}", str(text))
    return text if len(text) <= limit else text[:limit] + f" ... ({len(text) - limit} more characters)"


def _size(text):
    try:
        return MemoryLimit(parse_size(text), "--max-memory")
    except InvalidSpec as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _scheduler(text):
    try:
        return parse_scheduler(text, key=None)
    except InvalidSpec as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _common(p, spec=True):
    """Options every command that reads a spec has."""
    if spec:
        p.add_argument("spec", help="path to a spec file (TOML)")
        p.add_argument("--max-memory", type=_size, default=None, metavar="SIZE",
                       help="memory budget (e.g. 8GB, 500MiB; default: 80%% of the available "
                            "memory): a uniform problem estimated above it is solved in tiles "
                            "spilled to disk, and refused only when its per-cell arrays do "
                            "not fit ([execution] max_memory in the spec)")
        p.add_argument("--spill-dir", default=None, metavar="DIR",
                       help="folder for the memory-mapped tiles (default: a temporary folder, "
                            "removed after the run)")
        p.add_argument("--max-spec-size", type=_size, default=None, metavar="SIZE",
                       help="largest spec file read (default 1MiB)")
    p.add_argument("--debug", action="store_true",
                   help="print the traceback of an internal error")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors exit 2 with a message, as argparse does
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"dqverify: error: {message}\n")


def _plot_options(p, redraw=False):
    """The picture's options: of ``verify``/``explain``, or of ``plot`` (``redraw``)."""
    if not redraw:
        p.add_argument("--plot", action="store_true",
                       help="write DIR/plot.png: the winning domain, the sets, the start, the "
                            "regions coloured by μ, the guide path and the trajectory")
    p.add_argument("--plot-dims", default=None, metavar="X,Y",
                   help="the two state coordinates the plot shows (names or indices; default "
                        "the first two; the others are projected)")
    p.add_argument("--plot-format", choices=("png", "svg"), default="png",
                   help="the plot as PNG (default) or SVG")
    p.add_argument("--plot-input", default=None, metavar="U",
                   help="colour the winning domain by the input U the controller applies "
                        "first in each cell (a 2-D uniform grid)")


EXIT_HELP = """exit codes:
  0    the specification holds from the initial state (checked independently, simulated)
  1    unrealizable from the initial state (the "why" lines and suggestions say why)
  2    bad input or usage (the message names the file and the key)
  3    inconclusive: an independent check disagrees (a soundness alarm), or an internal error
  130  interrupted (Ctrl-C)

example:
  dqverify verify specs/vehicle_reach_avoid.toml --out out/vehicle --plot
  dqverify explain my_spec.toml      # why a spec is unrealizable, suggestions tried
"""


def _parser():
    p = _Parser(prog="dqverify", description="Symbolic abstractions with dynamic quantization "
                                             "and correct-by-construction controllers.")
    p.add_argument("--version", action="version", version=f"dqverify {__version__}")
    # every option a command reads, defined for all (a command without it leaves the default)
    p.set_defaults(spec=None, spill_dir=None, max_steps=None, scheduler=None, max_boxes=None,
                   max_depth=None, quiet=False, debug=False)
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("verify", help="build, synthesize, model-check and simulate a spec file",
                       epilog=EXIT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(v)
    v.add_argument("--scheduler", type=_scheduler, default=None, metavar="WHERE",
                   help="run the tiles on dask.distributed: local (2 workers), local:N, or "
                        "tcp://HOST:PORT of a running dask scheduler ([execution] scheduler; "
                        "needs pip install \"dqverify[dask]\")")
    v.add_argument("--max-steps", type=_positive_int, default=None, metavar="N",
                   help="simulate at most N sampling periods (overrides [simulation] max_steps)")
    v.add_argument("--out", default=None, help="output folder (default: out/<spec name>)")
    v.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    v.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    _plot_options(v)
    e = sub.add_parser("explain", help="verify a spec and, when it is unrealizable, say why "
                                       "(facts), what to change (suggestions) and what each "
                                       "change gives (the spec solved again)",
                       epilog=EXIT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(e)
    e.add_argument("--out", default=None, help="output folder (default: out/<spec name>); "
                                               "report.json holds the explanation")
    e.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    e.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    _plot_options(e)
    e.set_defaults(max_steps=None)
    w = sub.add_parser("warm-up", help="compile dqverify's kernels (and those of the specs "
                                       "given) into the on-disk cache, so that later runs "
                                       "start at once")
    w.add_argument("specs", nargs="*", help="spec files whose systems to compile as well")
    w.add_argument("--debug", action="store_true",
                   help="print the traceback of an internal error")
    pl = sub.add_parser("plot", help="redraw the picture of a run from the files it wrote "
                                     "(report.json, controller.npz, trajectory.csv), without "
                                     "solving again")
    pl.add_argument("folder", help="the output folder of a verify run")
    pl.add_argument("--spec", default=None, help="the spec file (default: the one report.json "
                                                 "names)")
    _plot_options(pl, redraw=True)
    pl.add_argument("--out", default=None, metavar="FILE",
                    help="the picture's file (default FOLDER/plot.png or .svg)")
    pl.add_argument("--debug", action="store_true",
                    help="print the traceback of an internal error")
    pl.set_defaults(max_spec_size=None, max_memory=None)
    c = sub.add_parser("conditions", help="δ-GAS certificate and Theorems 1-2 of a spec, "
                                          "without building the abstraction")
    _common(c)
    c.add_argument("--max-boxes", type=_positive_int, default=None, metavar="N",
                   help="boxes per interval proof run (overrides [conditions] max_boxes)")
    c.add_argument("--max-depth", type=_positive_int, default=None, metavar="D",
                   help="subdivision depth of the proof (overrides [conditions] max_depth)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    _common(sub.add_parser("plugins", help="list the installed plugins (group, name, "
                                           "distribution, version, status)"), spec=False)
    k = sub.add_parser("check", help="validate a spec file and estimate its size, without "
                                     "solving it (exit 0 when it is well formed)")
    _common(k)
    a = sub.add_parser("automaton", help="translate an LTL formula to a deterministic parity "
                                         "automaton and print its sizes (or write it as HOA)")
    a.add_argument("formula", help="the formula, e.g. \"F (a & F b) & G !o\"")
    a.add_argument("--atoms", default=None, metavar="A,B,...",
                   help="the alphabet (default: the formula's atoms, sorted)")
    a.add_argument("--out", default=None, metavar="FILE.hoa",
                   help="write the automaton in the Hanoi Omega-Automata format")
    a.add_argument("--hoa", action="store_true", help="print the HOA text on stdout")
    _common(a, spec=False)
    e = sub.add_parser("export", help="export the controller as C99 (--controller-c), the "
                                      "closed loop (--graph) or the abstraction "
                                      "(--abstraction) as GraphML/DOT")
    _common(e)
    e.add_argument("--graph", help="closed loop from the initial state (.graphml, .dot, .gv)")
    e.add_argument("--abstraction", help="the whole abstraction (small ones only)")
    e.add_argument("--controller-c", metavar="DIR",
                   help="the controller as self-contained C99 (NAME.h, NAME.c) in DIR")
    e.add_argument("--scs", metavar="FILE",
                   help="the permissive controller in SCOTS v0.2's StaticController format "
                        "(.scs: SCOTS's tools and dtControl read it; reach, until, safety)")
    e.add_argument("--compress", action="store_true",
                   help="with --controller-c: the controller compressed into decision trees "
                        "(one per memory value; uniform controllers), checked again by the "
                        "certificate check, the closed-loop model check and the simulation")
    e.add_argument("--monitor", action="store_true",
                   help="with --controller-c: the runtime monitor beside the controller "
                        "(NAME_monitor.c): each NAME_step also checks that the measured "
                        "state lies in the successor box predicted at the previous step "
                        "(NAME_OFF_MODEL otherwise, with the fallback hook)")
    e.add_argument("--c-name", default="dqv", help="prefix of the C files and functions")
    e.add_argument("--proof", metavar="DIR",
                   help="the proof bundle in DIR: what `dqverify recheck DIR` needs to re-check "
                        "the verdict without the synthesizer (docs/proof-bundle.md)")
    e.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    r = sub.add_parser("recheck", help="re-check a proof bundle (export --proof) with the small "
                                       "independent checker: exit 0 when it holds, 3 when not")
    r.add_argument("bundle", metavar="DIR", help="the folder export --proof wrote")
    r.add_argument("--json", action="store_true", help="print the answer as JSON")
    _common(r, spec=False)
    return p


def _plugins() -> int:
    rows = [(i.group, i.name, i.distribution, i.version, st) for i, st in status()]
    widths = [max(len(r[k]) for r in rows + [("group", "name", "distribution", "version", "")])
              for k in range(4)]
    print("  ".join(h.ljust(w) for h, w in zip(("group", "name", "distribution", "version"),
                                             widths)) + "  status")
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + "  " + r[4])
    return EXIT_HOLDS


def _load(args):
    """The spec of ``args`` with the command line's limits applied."""
    from .io.spec import load_spec  # deferred: start-up (numpy, casadi)
    problem = load_spec(args.spec, max_bytes=args.max_spec_size)
    if args.max_memory is not None:  # the command line overrides [execution] max_memory
        problem.max_memory = args.max_memory
    problem.spill_dir = args.spill_dir
    if args.max_steps is not None:
        problem.max_steps = args.max_steps
    if args.scheduler is not None:  # overrides [execution] scheduler
        if problem.kind != "uniform":
            raise InvalidSpec("--scheduler: distributed runs are available for the uniform "
                              "abstraction only", file=problem.file, key="abstraction.kind")
        problem.scheduler = args.scheduler
    return problem


def _outside_notes(problem, grid) -> list:
    """Where the state cells stick out of [state_space]: a cell centred on (or near) a bound
    reaches up to η/2 beyond it, and a closed loop may go there while it stays in its cells."""
    lo, hi = grid.hull()
    out = []
    for k, name in enumerate(problem.system.state_names):
        a, b = float(lo[k]), float(hi[k])
        lk, hk = float(problem.state_lower[k]), float(problem.state_upper[k])
        tol = 1e-9 * float(grid.eta[k])
        if grid.periodic[k]:
            continue
        if a < lk - tol or b > hk + tol:
            out.append(f"  note: the cells of {name} cover [{a:g}, {b:g}], beyond the state "
                       f"space [{lk:g}, {hk:g}]: a closed loop may reach there (up to eta/2 "
                       f"outside); origin = \"cells\" tiles the state space exactly instead")
        if a > lk + tol or b < hk - tol:
            out.append(f"  note: the cells of {name} cover [{a:g}, {b:g}], not all of the state "
                       f"space [{lk:g}, {hk:g}]: states outside the cells get no controller")
    return out


def _check(args) -> int:
    """Validate a spec and print its sizes and the memory estimate (nothing is built)."""
    # deferred imports load numba and networkx (about 1 s): --help and spec errors answer first
    from .pipeline import (  # deferred: start-up (numba)
        check_distributable, factored_route, guard_uniform, run_estimate, tile_plan,
        uniform_estimate)
    problem = _load(args)
    n, m = problem.system.n, problem.system.m
    print(_clean(f"{problem.file}: well formed ({problem.name!r}: {n} state "
                 f"variable{'s' * (n != 1)}, {m} input variable{'s' * (m != 1)}, formula "
                 f"{problem.formula_text!r}, task {problem.task.kind}, abstraction "
                 f"{problem.kind})"))
    if problem.kind == "uniform":
        from .checks.diagnose import grid_warnings  # deferred: start-up (numpy)
        grid = problem.state_grid()
        for line in grid_warnings(problem, grid, problem.input_grid()):
            print(_clean(f"  warning: {line}"))
        for line in _outside_notes(problem, grid):
            print(_clean(line))
        need, inputs = uniform_estimate(problem, grid)
        limit, source = memory_limit(problem.max_memory)
        print(f"  {grid.size:,} cells x {inputs:,} input value{'s' * (inputs != 1)}: at most "
              f"{format_bytes(need)} as stored boxes, every pair counted as enabled (limit "
              f"{format_bytes(limit)}, {source}; a run in memory counts again once the "
              f"boxes exist)")
        est, rep, blocks = run_estimate(problem, grid)
        if rep == "factored":
            names = problem.system.state_names
            print(f"  would run factored: {len(blocks)} independent blocks ("
                  + "; ".join(", ".join(names[k] for k in d) for d, _ in blocks)
                  + f"), boxes assembled on the fly: about {format_bytes(est)}")
            check_memory(est, "the factored run", problem.max_memory, file=problem.file)
            return EXIT_HOLDS
        if need > limit and problem.representation != "boxes":
            print(_clean(f"  no factored run (block tables, the game on the fly): "
                         f"{factored_route(problem, grid)[1]}"))
        plan = tile_plan(problem, grid)
        try:
            guard_uniform(problem, grid, plan)
            if plan is not None:
                print(f"  would run in {plan.n_tiles} tiles of at most "
                      f"{max(c1 - c0 for c0, c1 in plan.ranges):,} cells ({plan.reason})")
            if problem.scheduler is not None:
                check_distributable(problem)
                kind, where = problem.scheduler
                print("  would run on dask.distributed: " +
                      (f"a local cluster of {where} workers" if kind == "local" else where) +
                      " (one actor per worker, at least one tile each)")
        finally:
            if plan is not None and plan.spill is not None:
                plan.spill.close()
    else:
        ig = problem.input_grid()
        print(f"  {ig.size:,} inputs; the regions (and so the size) follow the guide path")
    return EXIT_HOLDS


def _conditions(args) -> int:
    import numpy as np

    from .api import conditions  # deferred: start-up (numba)
    problem = _load(args)
    budget = {key: value for key, value in (("max_boxes", args.max_boxes),
                                             ("max_depth", args.max_depth))
              if value is not None}
    if budget:  # the proof's budget: --max-boxes / --max-depth override [conditions]
        problem.certificate_options = dataclasses.replace(problem.certificate_options, **budget)
    # for a dynamic spec, on the regions the bisimulation semantics would use: with the
    # certificate, the chooser keeps μ within the net expansions Theorem 2 admits (as verify)
    res = conditions(problem)
    if args.json:
        print(json.dumps(res.to_dict(), indent=2))
        return EXIT_HOLDS if res.bisimulation_certified else EXIT_VIOLATED
    cert = res.certificate
    if cert.metric == "weighted_inf":
        print(f"{problem.name}: δ-GAS certificate max_i |x1_i - x2_i| / weights_i "
              f"({cert.source})")
        shown = f"weights = {np.round(cert.weights, 6).tolist()}"
    else:
        print(f"{problem.name}: δ-GAS certificate V = (x1-x2)' P (x1-x2) ({cert.source})")
        shown = f"P = {np.round(cert.P, 6).tolist()}"
    if cert.kappa > 0:
        print(f"  {shown}, κ = {cert.kappa:.6g} (sampled optimum "
              f"{cert.sampled_kappa:.6g}), gain {cert.gain:.6g}")
    print(f"  proven: {cert.proven} ({cert.reason}; {cert.boxes_checked} boxes, "
          f"{cert.rounds} round(s))")
    if cert.counterexample:
        print(f"  counterexample: {cert.counterexample}")
    t1, t2 = res.theorem1, res.theorem2
    if t1 is not None and not t1.checked:
        print(f"  Theorem 1 (eq. 12): {t1.reason}")
        print("  Theorem 2 (eq. 18): not checked: no proven δ-GAS certificate")
    else:
        if t1 is not None:
            print(f"  Theorem 1 (eq. 12), ε = {res.epsilon}: β(ε,τ) = {t1.beta:.6g}, "
                  f"smallest margin {t1.margin_min:.3g} ({t1.quantity}, region "
                  f"{t1.worst_region} of {t1.regions}): "
                  + ("holds" if t1.holds else f"FAILS (regions {t1.failing_regions[:10]})"))
        if t2 is not None:
            me = t2.max_expansions
            print("  Theorem 2 (eq. 18): " + (
                f"fails for the initial region (margin {t2.margin:.4g} = {t2.quantity})"
                if me == -1 else "any number of net expansions" if me is None else
                f"at most {me} net expansions (Ω_out)"))
    print("  bisimulation semantics: " + ("certified" if res.bisimulation_certified
                                           else "NOT certified"))
    return EXIT_HOLDS if res.bisimulation_certified else EXIT_VIOLATED


def _export(args) -> int:
    from .io.ccode import write_c  # deferred: start-up (numpy, casadi)
    from .io.export import abstraction_graph_of, closed_loop_graph, write_graph  # deferred: start-up (numba)
    from .pipeline import solve, solve_dynamic  # deferred: start-up (numba)
    if args.compress and not args.controller_c:
        raise _BadUsage("--compress needs --controller-c DIR (the compressed controller is C)")
    if args.monitor and not args.controller_c:
        raise _BadUsage("--monitor needs --controller-c DIR (the monitor is C)")
    if not (args.graph or args.abstraction or args.controller_c or args.scs or args.proof):
        raise _BadUsage("export needs --graph FILE, --abstraction FILE, --controller-c DIR, "
                        "--scs FILE and/or --proof DIR")
    problem = _load(args)
    if problem.kind == "dynamic" and (args.proof or args.monitor):
        raise _BadUsage(f"{'--proof' if args.proof else '--monitor'} needs a uniform "
                        "abstraction (a dynamic model's states live in its regions' lattices)")
    if problem.scheduler is not None and (args.abstraction or args.graph or args.proof):
        # the graphs and the bundle read the successor boxes, which a distributed run leaves
        # on the workers
        log.info("export: [execution] scheduler ignored (the graphs and the proof bundle need "
                 "the abstraction in this process)")
        problem.scheduler = None
    sol = solve_dynamic(problem) if problem.kind == "dynamic" else solve(problem)
    if args.abstraction:
        G = abstraction_graph_of(sol)
        write_graph(G, args.abstraction)
        print(f"abstraction: {G.number_of_nodes()} nodes, {G.number_of_edges()} edges -> "
              f"{args.abstraction}")
    if args.scs:
        from .io.scs import write_scs  # deferred: start-up (numpy)
        print(f"SCOTS controller: {write_scs(sol.controller, args.scs)}")
    if args.proof:
        from .io.proof import write_proof  # deferred: start-up (numpy, casadi)
        bundle = write_proof(sol, args.proof)
        doc = json.loads(bundle.read_text())
        print(f"proof bundle: {bundle.parent}"
              + ("" if doc["rechecked"] else
                 f" (not re-checkable: {doc['not_rechecked_because']})"))
    if args.controller_c and args.compress:
        rc = _export_compressed(sol, args)
        if rc != EXIT_HOLDS:
            return rc
    elif args.controller_c:
        paths = write_c(sol.controller, args.controller_c, args.c_name, _monitor_of(sol, args))
        print(f"controller: {', '.join(str(p) for p in paths)}")
        _print_sizes(paths)
    if args.graph:
        G = closed_loop_graph(sol)
        write_graph(G, args.graph)
        print(f"closed loop: {G.number_of_nodes()} nodes, {G.number_of_edges()} edges -> "
              f"{args.graph}")
    return EXIT_HOLDS


def _export_compressed(sol, args) -> int:
    """``export --controller-c DIR --compress``: the decision trees, checked again; a tree that
    fails a check is a bug (exit 3)."""
    from .api import compress  # deferred: start-up (numba)
    from .io.ccode import write_tree_c  # deferred: start-up (numpy, casadi)
    if not sol.realizable:
        raise _BadUsage("nothing to compress: the initial state is not in the winning domain")
    try:
        c = compress(sol)
    except ValueError as e:
        raise _BadUsage(str(e)) from None
    trees = c.trees
    size = (f"a decision tree of {c.n_decisions} decisions (depth {trees[0].depth})"
            if len(trees) == 1 else
            f"{len(trees)} decision trees (one per memory value) of {c.n_decisions} decisions "
            f"in all (depth at most {max(t.depth for t in trees)})")
    print(f"compressed: {size} for the domain and the inputs, against a table of "
          f"{sol.grid.size} cells ({c.inputs_only.n_decisions} decisions for the inputs alone "
          f"on the first memory's domain); {c.seconds:.2f} s")
    mc = c.model_check
    print(f"  checked again: certificate {'holds' if c.certificate.holds else 'FAILED'}, "
          f"closed-loop model check "
          f"{'-' if mc is None else 'holds' if mc.holds else 'VIOLATED'}, simulation "
          f"{'-' if c.simulation_ok is None else 'ok' if c.simulation_ok else 'FAILED'}")
    if not c.verified:
        print("dqverify: error: the compressed controller fails an independent check (a bug "
              "of dqverify: please report it); nothing written", file=sys.stderr)
        return EXIT_INTERNAL
    paths = write_tree_c(c.controller, trees, args.controller_c, args.c_name,
                         _monitor_of(sol, args), stride=c.label_stride)
    print(f"controller: {', '.join(str(p) for p in paths)}")
    _print_sizes(paths)
    return EXIT_HOLDS


def _print_sizes(paths):
    """The flash the C takes: .text + .rodata at cc -std=c99 -Os, the monitor apart."""
    from .io.ccode import object_bytes  # deferred: start-up (numpy, casadi)
    sizes = [(p, object_bytes(p)) for p in paths if p.suffix == ".c"]
    if any(b is None for _, b in sizes):
        print("  size: not measured (no C compiler or no size tool on this machine)")
        return
    print("  size (.text + .rodata at cc -std=c99 -Os): " + ", ".join(
        f"{p.name} {b:,} B" for p, b in sizes))


def _recheck(args) -> int:
    """``dqverify recheck DIR``: the independent re-checker's answer (exit 0 / 3)."""
    from .recheck import recheck  # deferred: start-up (numpy, casadi)
    if not Path(args.bundle, "bundle.json").is_file():
        raise _BadUsage(f"{args.bundle}: no bundle.json (write one with dqverify export SPEC "
                        "--proof DIR)")
    res = recheck(args.bundle)
    if args.json:
        print(json.dumps(res.to_dict(), indent=1))
    else:
        print(f"recheck {args.bundle}: {'holds' if res.holds else 'REFUSED'}")
        for line in res.checked:
            print(f"  checked: {line}")
        for line in res.declared:
            print(f"  declared (taken from the bundle): {line}")
        for line in res.why:
            print(f"  why: {line}")
    return EXIT_HOLDS if res.holds else EXIT_INCONCLUSIVE


def _monitor_of(sol, args):
    """The successor model of ``--monitor`` (None without it; a dynamic spec is refused
    before it is solved)."""
    return sol.successor_model() if args.monitor else None


def _automaton(args) -> int:
    """``dqverify automaton FORMULA``: the translation's sizes, and the HOA text."""
    from .games.automata import TranslationStats, translate  # deferred: start-up (numpy, casadi)
    from .games.formula import parse_formula  # deferred: start-up (numpy, casadi)
    from .io.files import reason, write_atomic  # deferred: start-up (numpy, casadi)
    from .io.hoa import write_hoa  # deferred: start-up (numpy, casadi)
    atoms = None
    if args.atoms is not None:
        atoms = tuple(a.strip() for a in args.atoms.split(",") if a.strip())
        bad = [a for a in atoms if not re.fullmatch(r"[A-Za-z_][A-Za-z_0-9]*", a)
               or a in ("X", "F", "G", "U", "R", "true", "false")]
        if bad or len(set(atoms)) != len(atoms):
            raise _BadUsage(f"--atoms: expected distinct set names (identifiers), got "
                            f"{_clean(args.atoms, 200)!r}")
    f = parse_formula(args.formula, atoms)
    st = TranslationStats()
    dpa = translate(f, atoms, stats=st)
    text = write_hoa(dpa, name=_clean(args.formula, 200))
    if args.out:
        try:
            write_atomic(args.out, text)
        except (OSError, ValueError) as e:
            raise _BadUsage(f"cannot write {args.out}: {reason(e)}")
    if args.hoa:
        sys.stdout.write(text)
    else:
        print(f"{_clean(str(f))}: {dpa.n_states} states, {len(dpa.atoms)} atoms "
              f"({', '.join(dpa.atoms) or 'none'}), priorities "
              f"{sorted(set(int(p) for p in dpa.priority))} (max-even)")
        print(f"  tableau {st.tableau_states} states, {st.marks} until marks; Büchi automaton "
              f"{st.buchi_states} states ("
              + ("deterministic: no determinization" if st.deterministic_buchi
                 else f"Safra-Piterman: {st.safra_states} trees") + f"); {st.seconds:.3f} s")
        if args.out:
            print(f"  wrote {args.out}")
    return EXIT_HOLDS


def _verify(args) -> int:
    from .io.files import reason, safe_name  # deferred: start-up (numpy, casadi)
    from .io.report import summary  # deferred: start-up (numpy, casadi)
    from .api import solve  # deferred: start-up (numba)
    problem = _load(args)
    if args.out:
        out = Path(args.out)
    else:  # the spec's name is untrusted: one safe path component under out/
        out = Path("out") / safe_name(problem.name)
        if out.name != problem.name:
            log.info("output folder %s (the spec's name %s reduced to a safe file name)", out,
                     _clean(repr(problem.name), 120))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as e:
        raise _BadUsage(f"cannot create the output folder {out}: "
                        f"{reason(e)}")
    wants_plot = args.plot or args.plot_dims is not None or args.plot_input is not None
    if wants_plot and problem.system.n < 2:
        raise _BadUsage(f"a plot draws two state coordinates; {problem.name} has one "
                        "(leave out --plot)")
    if args.plot_input is not None and (problem.kind != "uniform" or problem.system.n != 2):
        raise _BadUsage("--plot-input colours the winning domain of a uniform grid in two "
                        f"state coordinates (a cell is then a pixel); {problem.name} has "
                        + (f"{problem.system.n} state coordinates" if problem.system.n != 2
                           else "a dynamic abstraction"))
    plot_input = _input_index(args.plot_input, problem)
    if problem.kind == "uniform":  # hopeless grids said before any work
        from .checks.diagnose import grid_warnings  # deferred: start-up (numpy)
        for line in grid_warnings(problem, problem.state_grid(), problem.input_grid()):
            log.warning("warning: %s", _clean(line))
    sol = solve(problem)
    lost = sol.realizable is False or (sol.realizable is None
                                       and sol.controller.domain_size == 0)
    if lost:  # why, what to change, and (explain) what each change gives
        from .explain import explain  # deferred: start-up (numba)
        e = explain(sol, try_suggestions=args.command == "explain")
        sol.diagnosis, sol.suggestions, sol.tried = e.facts, e.suggestions, e.tried
    dims = (0, 1)
    if args.plot_dims is not None:
        from .io.plot import parse_dims  # deferred: start-up (matplotlib is imported later)
        try:
            dims = parse_dims(args.plot_dims, problem.system.state_names)
        except DQVerifyError as e:
            raise _BadUsage(str(e)) from None
    from .progress import stage  # deferred: start-up
    with stage("writing the files"):
        rep = sol.save(out, plot=wants_plot, plot_dims=dims, plot_format=args.plot_format,
                       plot_input=plot_input)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(summary(rep))
        cx = (rep.get("model_check") or {}).get("counterexample")
        if cx:
            print(f"  counterexample: {cx['reason']}")
            for part in ("prefix", "cycle"):
                if part in cx:
                    cells = " -> ".join(str(s["cell"]) for s in cx[part][:30])
                    print(f"    {part}: {cells}{' ...' if len(cx[part]) > 30 else ''}")
        names = [Path(f).name for f in (rep.get("files") or {}).values()]
        print(f"  wrote {out}/" + ", ".join(dict.fromkeys(["report.json", *names])))
    return sol.exit_code


def _input_index(name, problem):
    """The index of the input coordinate ``name`` (a name or a 0-based index), or None."""
    if name is None:
        return None
    names = list(problem.system.input_names)
    if name in names:
        return names.index(name)
    if name.isdigit() and int(name) < len(names):
        return int(name)
    raise _BadUsage(f"--plot-input: {name!r} is no input coordinate (the inputs are "
                    f"{', '.join(names)})")


def _warm_up(args) -> int:
    """Compile the kernels into the cache (the first run's compilation, done once)."""
    from .api import warm_up  # deferred: start-up (numba)
    print("dqverify warm-up: solving a small problem under each kind of formula")
    quiet = logging.getLogger("dqverify")
    level = quiet.level
    quiet.setLevel(logging.WARNING)  # the small problems' own lines are not the point,
    kernels = logging.getLogger("dqverify.systems.kernels")  # the compilations' notes are
    klevel = kernels.level
    kernels.setLevel(logging.INFO)
    try:
        seconds = warm_up(args.specs)
    finally:
        quiet.setLevel(level)
        kernels.setLevel(klevel)
    print(f"  done in {seconds:.1f} s: later runs load the kernels from the cache")
    return EXIT_HOLDS


def _plot(args) -> int:
    """Redraw the picture of a run from its folder."""
    from .io.plot import parse_dims, plot_data_from_folder, render  # deferred: matplotlib
    folder = Path(args.folder)
    problem = _load(args) if args.spec else None
    data = plot_data_from_folder(folder, problem)
    names = data.problem.system.state_names
    if len(names) < 2:
        raise _BadUsage("a plot needs two state coordinates; this system has one")
    dims = parse_dims(args.plot_dims, names) if args.plot_dims else (0, 1)
    f = Path(args.out) if args.out else folder / f"plot.{args.plot_format}"
    render(data, f, dims=dims, fmt=f.suffix.lstrip(".") or args.plot_format,
           show_input=_input_index(args.plot_input, data.problem))
    print(f"  wrote {f}")
    return EXIT_HOLDS


class _BadUsage(Exception):
    """A command line that cannot be carried out (exit 2)."""

    file = None


def _internal(e: BaseException, debug: bool) -> int:
    """The last resort: an exception that is not a DQVerifyError is a bug of dqverify."""
    if debug:
        import traceback
        traceback.print_exception(e, file=sys.stderr)
    print(f"dqverify: internal error: {type(e).__name__}: {_clean(str(e), 300)} (this is a bug; "
          "rerun with --debug for the traceback and report it)", file=sys.stderr)
    return EXIT_INTERNAL


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    args = _parser().parse_args(argv)
    if not args.quiet:
        logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                            format="dqverify: %(message)s")
    debug = args.debug
    commands = {"verify": _verify, "explain": _verify, "plot": _plot, "warm-up": _warm_up,
                "export": _export, "conditions": _conditions, "recheck": _recheck,
                "check": _check, "automaton": _automaton, "plugins": lambda a: _plugins()}
    import numpy as np
    import contextlib
    from .progress import bars  # deferred: start-up
    shown = bars(sys.stderr) if not args.quiet and sys.stderr.isatty() \
        else contextlib.nullcontext()
    try:
        # inf/NaN are handled where they arise (disabled pairs, refused enclosures, a
        # stopped simulation): numpy's warnings would only be noise on the terminal
        with np.errstate(all="ignore"), shown:
            return commands[args.command](args)
    except SoundnessAlarm as e:  # a check refuted the abstraction: inconclusive, exit 3
        print(f"dqverify: soundness alarm: {_clean(str(e), 2000)}", file=sys.stderr)
        return EXIT_INCONCLUSIVE
    except (DQVerifyError, _BadUsage) as e:
        msg = str(e)
        spec = args.spec
        if spec is not None and e.file is None and not msg.startswith(spec):
            msg = f"{spec}: {msg}"  # every error names the file it is about
        print(f"dqverify: error: {_clean(msg)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("dqverify: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as e:  # an output path the user gave cannot be written
        print(f"dqverify: error: cannot write {_clean(getattr(e, 'filename', '') or '')}: "
              f"{e.strerror or e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError as e:  # the guard's estimate was too low: still the problem's size
        print(f"dqverify: error: out of memory ({_clean(str(e), 200) or 'MemoryError'}); "
              "the problem is larger than the memory estimate: lower --max-memory or "
              "coarsen eta", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as e:  # noqa: BLE001 - the last resort (a bug: tests treat it so)
        if _interrupted(e):  # Ctrl-C inside a compiled kernel surfaces as a SystemError
            print("dqverify: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        return _internal(e, debug)


_SIGINT_SEEN = threading.Event()


def _interrupted(e: BaseException) -> bool:
    """Was ``e`` caused by Ctrl-C? numba re-raises a KeyboardInterrupt that arrives during a
    kernel call as ``SystemError: ... returned a result with an exception set``, the
    interrupt in its context; the watchdog also records every SIGINT."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return _SIGINT_SEEN.is_set()


#: seconds between Ctrl-C and a forced exit when the main thread is inside a compiled kernel
INTERRUPT_GRACE_S = 1.0


def _interrupt_watchdog() -> None:
    """Exit 130 promptly on Ctrl-C even inside a long compiled (numba) kernel.

    Python runs signal handlers between bytecodes only; the C-level handler still writes the
    signal number to the wakeup fd at once. A daemon thread reads it and, if the main thread
    has not finished handling KeyboardInterrupt within INTERRUPT_GRACE_S, ends the process
    with 130. Output files are written atomically, so none is left truncated.
    """
    import signal
    import socket
    if threading.current_thread() is not threading.main_thread():
        return
    r, w = socket.socketpair()
    r.setblocking(True)
    w.setblocking(False)
    try:
        signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
    except (ValueError, OSError):
        return

    def watch():
        while True:
            data = r.recv(16)
            if data and signal.SIGINT in data:
                _SIGINT_SEEN.set()
                time.sleep(INTERRUPT_GRACE_S)
                sys.stderr.write("dqverify: interrupted\n")
                sys.stderr.flush()
                os._exit(EXIT_INTERRUPTED)
    threading.Thread(target=watch, name="dqverify-interrupt", daemon=True).start()
    _interrupt_watchdog.keep = (r, w)  # the sockets live as long as the process


def _quiet_unraisable(hook=sys.unraisablehook):
    """An unraisable-exception hook that drops KeyboardInterrupt without a traceback.

    Ctrl-C that lands inside a ctypes callback (numba's compiler calls back into Python from
    LLVM) cannot propagate: Python reports it through ``sys.unraisablehook``, which by default
    prints a traceback. The interrupt is not lost: the watchdog saw it on the wakeup fd and ends
    the process with exit 130. Every other unraisable exception goes to the previous hook.
    """
    def quiet(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _SIGINT_SEEN.set()
            return
        hook(unraisable)
    return quiet


def _record_and_raise(signum, frame):
    """Python's own Ctrl-C handler, except that it first records the interrupt. The record
    is set in the main thread before KeyboardInterrupt is raised, so when a compiled kernel
    or numba's compiler turns the interrupt into another exception (a SystemError, a KeyError
    from a half-filled dispatch table), the last-resort handler already knows it was Ctrl-C;
    the watchdog thread may not have run yet."""
    _SIGINT_SEEN.set()
    raise KeyboardInterrupt


def entry() -> None:
    """The ``dqverify`` console script. A Ctrl-C that arrives after the work is done (while
    the interpreter shuts down) no longer kills the process by the signal: it is ignored once
    ``main`` has returned, and the exit code is the run's."""
    import signal
    sys.unraisablehook = _quiet_unraisable()
    _interrupt_watchdog()
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _record_and_raise)
    code = EXIT_INTERRUPTED
    try:
        code = main()
    except KeyboardInterrupt:
        print("dqverify: interrupted", file=sys.stderr)
        code = EXIT_INTERRUPTED
    finally:
        for _ in range(3):  # a second Ctrl-C while switching the handler off
            try:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                break
            except KeyboardInterrupt:
                code = EXIT_INTERRUPTED
            except (ValueError, OSError):
                break
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
