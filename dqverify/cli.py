"""Command line: ``dqverify verify SPEC [--out DIR]``, ``dqverify export SPEC --graph FILE``.

Exit codes: 0 the specification holds from the initial state (and the
simulation of the real dynamics confirms it); 1 unrealizable or violated;
2 bad input or usage; 3 inconclusive (the independent simulation check
disagrees with the synthesized guarantee).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from .errors import DQVerifyError

__all__ = ["main"]

EXIT_HOLDS, EXIT_VIOLATED, EXIT_BAD_INPUT, EXIT_INCONCLUSIVE = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors exit 2 with a message, as argparse does
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"dqverify: error: {message}\n")


def _parser():
    p = _Parser(prog="dqverify", description="Symbolic abstractions with dynamic quantization "
                                             "and correct-by-construction controllers.")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("verify", help="build, synthesize, model-check and simulate a spec file")
    v.add_argument("spec", help="path to a spec file (TOML)")
    v.add_argument("--out", default=None, help="output folder (default: out/<spec name>)")
    v.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    v.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    v.add_argument("--plot", action="store_true",
                   help="write DIR/plot.png: sets, regions coloured by μ, guide path, trajectory")
    c = sub.add_parser("conditions", help="δ-GAS certificate and Theorems 1-2 of a spec, "
                                          "without building the abstraction")
    c.add_argument("spec", help="path to a spec file (TOML)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    sub.add_parser("plugins", help="list the installed plugins (group, name, distribution, "
                                   "version, status)")
    e = sub.add_parser("export", help="export the closed loop or the abstraction as GraphML/DOT")
    e.add_argument("spec", help="path to a spec file (TOML)")
    e.add_argument("--graph", help="closed loop from the initial state (.graphml, .dot, .gv)")
    e.add_argument("--abstraction", help="the whole abstraction (small ones only)")
    e.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    return p


def _plugins() -> int:
    from .plugins import status
    rows = [(i.group, i.name, i.distribution, i.version, st) for i, st in status()]
    widths = [max(len(r[k]) for r in rows + [("group", "name", "distribution", "version", "")])
              for k in range(4)]
    print("  ".join(h.ljust(w) for h, w in zip(("group", "name", "distribution", "version"),
                                             widths)) + "  status")
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + "  " + r[4])
    return EXIT_HOLDS


def _conditions(args) -> int:
    from .conditions import certificate_of, check_conditions_of
    from .spec import load_spec

    problem = load_spec(args.spec)
    regions = cert = None
    if problem.kind == "dynamic":
        # the regions the bisimulation semantics would use: with the certificate, the chooser
        # keeps μ within the net expansions Theorem 2 admits (as `verify` does)
        from .pipeline import regions_of
        cert = certificate_of(problem)
        regions = [(r.mu, r.eta) for r in regions_of(problem, cert=cert)[1]]
    res = check_conditions_of(problem, regions, cert)
    if args.json:
        print(json.dumps(res, indent=2))
        return EXIT_HOLDS if res["bisimulation_certified"] else EXIT_VIOLATED
    cert = res["certificate"]
    print(f"{problem.name}: δ-GAS certificate V = (x1-x2)' P (x1-x2)")
    if cert["kappa"] > 0:
        print(f"  P = {cert['P']}, κ = {cert['kappa']:.6g}, sqrt(λmax/λmin) = {cert['gain']:.6g}")
    print(f"  proven: {cert['proven']} ({cert['reason']}; {cert['boxes_checked']} boxes)")
    if cert["counterexample"]:
        print(f"  counterexample: {cert['counterexample']}")
    t1, t2 = res.get("theorem1"), res.get("theorem2")
    if t1:
        print(f"  Theorem 1 (eq. 12), ε = {res['epsilon']}: β(ε,τ) = {t1['beta']:.6g}, "
              f"smallest margin {t1['margin_min']:.3g} over {t1['regions']} region(s): "
              + ("holds" if t1["holds"] else f"FAILS (regions {t1['failing_regions'][:10]})"))
    if t2:
        me = t2["max_expansions"]
        print("  Theorem 2 (eq. 18): " + ("fails for the initial region" if me == -1 else
                                          "any number of net expansions" if me is None else
                                          f"at most {me} net expansions (Ω_out)"))
    print("  bisimulation semantics: " + ("certified" if res["bisimulation_certified"]
                                           else "NOT certified"))
    return EXIT_HOLDS if res["bisimulation_certified"] else EXIT_VIOLATED


def _export(args) -> int:
    from .export import abstraction_graph_of, closed_loop_graph, write_graph
    from .pipeline import solve, solve_dynamic
    from .spec import load_spec

    if not args.graph and not args.abstraction:
        raise _BadUsage("export needs --graph FILE and/or --abstraction FILE")
    problem = load_spec(args.spec)
    sol = solve_dynamic(problem) if problem.kind == "dynamic" else solve(problem)
    if args.abstraction:
        G = abstraction_graph_of(sol)
        write_graph(G, args.abstraction)
        print(f"abstraction: {G.number_of_nodes()} nodes, {G.number_of_edges()} edges -> "
              f"{args.abstraction}")
    if args.graph:
        G = closed_loop_graph(sol)
        write_graph(G, args.graph)
        print(f"closed loop: {G.number_of_nodes()} nodes, {G.number_of_edges()} edges -> "
              f"{args.graph}")
    return EXIT_HOLDS


def _verify(args) -> int:
    from .pipeline import solve, solve_dynamic
    from .report import build_report, summary
    from .simulate import simulate, write_csv
    from .spec import load_spec

    t0 = time.perf_counter()
    problem = load_spec(args.spec)
    out = Path(args.out) if args.out else Path("out") / problem.name
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _BadUsage(f"cannot create the output folder {out}: {e.strerror}")
    dynamic = problem.kind == "dynamic"
    sol = solve_dynamic(problem) if dynamic else solve(problem)
    traj = None
    if sol.realizable:
        t = time.perf_counter()
        traj = simulate(sol)
        sol.timings["simulation_s"] = time.perf_counter() - t
        extra = {"memory": traj.memory.tolist()} if sol.controller.n_memory > 1 else {}
        if dynamic:
            extra["region"] = traj.region.tolist()
        write_csv(out / "trajectory.csv", traj, problem.system.state_names,
                  problem.system.input_names, extra or None)
    sol.controller.save(out / "controller.npz")
    files = {"controller": str(out / "controller.npz"), "report": str(out / "report.json")}
    if dynamic:
        (out / "regions.json").write_text(json.dumps(
            {"regions": [r.to_dict() for r in sol.dm.regions],
             "lattices": [g.to_dict() for g in sol.dm.lattices],
             "offsets": sol.dm.offsets.tolist(), "next_region": sol.dm.next_region.tolist(),
             "omega": sol.dm.omega.tolist(), "heading_dim": sol.dm.heading_dim,
             "guide_path": sol.path.tolist()}) + "\n")
        files["regions"] = str(out / "regions.json")
    if traj is not None:
        files["trajectory"] = str(out / "trajectory.csv")
    cond = getattr(sol, "conditions", None)  # computed already when the semantics needed it
    if cond is None and "conditions" in problem.raw:  # explicit [conditions]: Theorems 1-2
        from .conditions import check_conditions_of
        cond = check_conditions_of(problem, None if not dynamic else
                                   [(r.mu, r.eta) for r in sol.dm.regions])
    if cond is not None:
        sol.timings["conditions_s"] = cond["seconds"]
    if args.plot:
        from .plot import plot_solution
        plot_solution(sol, traj, file=out / "plot.png")
        files["plot"] = str(out / "plot.png")
    sol.timings["wall_s"] = time.perf_counter() - t0
    rep = build_report(sol, traj, files)
    if cond is not None:
        rep["certificate"] = cond["certificate"]
        for k in ("theorem1", "theorem2"):
            if k in cond:
                rep[k] = cond[k]
        rep["bisimulation_certified"] = cond["bisimulation_certified"]
    (out / "report.json").write_text(json.dumps(rep, indent=2) + "\n")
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
        print(f"  wrote {out}/report.json, controller.npz" + (", trajectory.csv" if traj else ""))
    if sol.realizable is None or not sol.realizable:
        return EXIT_VIOLATED if sol.realizable is False else EXIT_INCONCLUSIVE
    if not traj.ok or not sol.certified:
        return EXIT_INCONCLUSIVE
    return EXIT_HOLDS


class _BadUsage(Exception):
    pass


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if not getattr(args, "quiet", False):
        logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                            format="dqverify: %(message)s")
    try:
        if args.command == "verify":
            return _verify(args)
        if args.command == "export":
            return _export(args)
        if args.command == "conditions":
            return _conditions(args)
        if args.command == "plugins":
            return _plugins()
    except (DQVerifyError, _BadUsage) as e:
        print(f"dqverify: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
