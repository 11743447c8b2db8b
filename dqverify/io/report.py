"""Reports of a verification run: a JSON-ready dict and a short text summary."""

from __future__ import annotations

import numpy as np

from ..abstractions.grid import UniformGrid
from ..games.formula import label
from ..resources import peak_memory

__all__ = ["peak_memory_mb", "build_report", "summary"]


def peak_memory_mb() -> float:
    """Peak resident memory of this process in MB (:func:`dqverify.resources.peak_memory`)."""
    return peak_memory() / 2 ** 20


def _bound(v):
    return float(v) if np.isfinite(v) else None


def _set_entry(ns) -> dict:
    """A named set for report.json: its boxes (per dimension [lo, hi], null for an infinite end,
    "any" for both) and its ``where`` constraints."""
    boxes = [[("any" if not (np.isfinite(a) or np.isfinite(b)) else [_bound(a), _bound(b)])
              for a, b in zip(box.lo, box.hi)] for box in ns.boxes]
    return {"boxes": boxes, "where": [c.text for c in ns.where]}


def _goal_in_domain(sol):
    """The winning cells that lie in the task's goal: the reach target (reach, until,
    reach-and-stay) or the set a persistence task stays in at last (F G p; counted on the
    cells that surely lie in it). None where the task has no single goal (safety, recurrence,
    automata): the report then says nothing about one."""
    ctrl, task = sol.controller, sol.problem.task
    if ctrl.kind in ("reach", "until", "reach_safe"):
        return int((ctrl.domain & ctrl.goal[0]).sum())
    if task.kind == "persistence" and sol.grid is not None:
        inside = label(task.persist, sol.inner, sol.outer, ctrl.domain.size)
        return int((ctrl.domain & np.asarray(inside, bool)).sum())
    return None


def build_report(sol, traj=None, files=None) -> dict:
    p = sol.problem
    ctrl = sol.controller
    domain = ctrl.domain_size
    goal_in = _goal_in_domain(sol)
    rep = {
        "spec": p.name,
        "file": p.file,
        "formula": str(p.formula) if not p.input_invariants else p.formula_text,
        "task": p.task.kind,
        "semantics": sol.semantics,
        "semantics_requested": p.semantics,
        "abstraction": p.kind,
        "time": "discrete" if p.system.discrete else "continuous",
        "warnings": list(p.warnings),
        "growth_bound": p.growth_kind,
        "states": int(sol.boxes.n_cells),
        "inputs": int(len(sol.inputs)),
        "excluded_cells": int(sol.boxes.excluded.sum()),
        "enabled_pairs": int(sol.boxes.enabled_count()),
        "measurement_error": (None if p.measurement_error is None
                              else [float(v) for v in p.measurement_error]),
        "disturbance": (None if p.disturbance is None else
                        {"lower": p.disturbance[0].tolist(), "upper": p.disturbance[1].tolist(),
                         "radius_in_growth_bound": p.disturbance_radius.tolist()}),
        "nonfinite_pairs": int((sol.dm if sol.grid is None else sol.boxes).nonfinite_pairs),
        "transitions": int(sol.boxes.n_transitions),
        "domain_size": domain,
        "goal_cells_in_domain": goal_in,
        "domain_size_without_goal": None if goal_in is None else domain - goal_in,
        "memory": list(ctrl.memory_names),
        "sets": {name: _set_entry(ns) for name, ns in p.sets.items()},
        "initial": None if p.initial is None else [float(v) for v in p.initial],
        "initial_cell": sol.initial_cell,
        "realizable": sol.realizable,
        "diagnosis": list(sol.diagnosis),
        "suggestions": list(sol.suggestions),
        "suggestions_tried": list(sol.tried),
        "controller_check": sol.certificate.to_dict(),
        "growth_check": None if sol.growth_check is None else sol.growth_check.to_dict(),
        "between_samples": _between_samples(sol),
        "post": _post(sol),
        "input_invariants": ({"invariants": [str(f) for f in p.input_invariants],
                              "state_formula": str(p.formula),
                              "pairs_disabled": sol.inputs_restricted}
                             if p.input_invariants else None),
        "timings": {k: round(v, 6) for k, v in sol.timings.items()},
        "peak_memory_mb": round(peak_memory_mb(), 1),
        "kernel_backend": sol.kernels.backend,
        "execution": sol.execution.to_dict(),
    }
    if p.task.kind == "automaton":
        a = p.task.automaton
        rep["automaton"] = {"source": p.task.source, "atoms": list(a.atoms),
                            "states": a.n_states,
                            "priorities": sorted(set(int(x) for x in a.priority)),
                            "product": ctrl.product_stats}
        if p.formula is None:
            rep["formula"] = None
    if sol.grid is not None:
        hull = sol.grid.hull()
        rep["grid"] = {"npts": sol.grid.npts.tolist(), "first": sol.grid.first.tolist(),
                       "eta": sol.grid.eta.tolist(), "periodic": list(sol.grid.periodic),
                       "cells_cover": [hull[0].tolist(), hull[1].tolist()]}
    else:
        dm = sol.dm
        mu_min = min(r.mu for r in dm.regions)
        fine = dm.finest_spacing(p.dynamic.Lambda)
        uni = UniformGrid.scots(p.state_lower, p.state_upper, fine, p.periodic).size
        rep["regions"] = len(dm.regions)
        rep["states_per_region"] = dm.states_per_region()
        rep["uniform_states"] = int(uni)
        rep["reduction"] = round(uni / max(1, dm.n_states), 3)
        rep["mu_range"] = [mu_min, max(r.mu for r in dm.regions)]
        rep["enabled_pairs_before_U2"] = int(rep["enabled_pairs"] if dm.pairs_before_u2 is None
                                             else dm.pairs_before_u2)
        rep["guide_path_length"] = round(float(np.linalg.norm(np.diff(sol.path[:, :2], axis=0),
                                                              axis=1).sum()), 3)
        rep["refinement"] = [r.to_dict() for r in sol.refinement]
        if sol.semantics == "bisimulation":
            rep["bisimulation"] = "used: certified by a proven δ-GAS certificate and Theorems 1-2"
        elif sol.bisimulation is not None:
            rep["bisimulation"] = sol.bisimulation.to_dict()
        else:
            rep["bisimulation"] = ("not built: refinement semantics used (set [abstraction] "
                                   "compare_bisimulation = true to solve the uncertified "
                                   "bisimulation semantics beside it)")
    if ctrl.kind == "recurrence":
        rep["recurrence_set"] = int(ctrl.recurrence_set.sum())
    if ctrl.iterations is not None:
        rep["outer_iterations"] = int(ctrl.iterations)
    if sol.closed_loop_check is not None:
        rep["model_check"] = sol.closed_loop_check.to_dict()
    if traj is not None:
        rep["simulation"] = {
            "steps": int(traj.steps),
            "reached_goal": bool(traj.reached),
            "ok": bool(traj.ok),
            "violations": [{"t": t, "state": x} for t, x in traj.violations[:20]],
            "abstraction_consistent": bool(traj.abstraction_consistent),
            "reason": traj.reason,
            "final_state": traj.states[-1].tolist(),
            "between_samples": {"checked": (
                "nothing: a discrete-time system has no motion between two steps (every step "
                "is checked)" if p.system.discrete else traj.checked_always
                or "nothing (no part of the formula must hold at all times)"),
                                "substeps_per_period": int(traj.checks_per_period)},
            "clearance": traj.clearance,
        }
        if traj.disturbance is not None and len(traj.disturbance):
            D = traj.disturbance
            rep["simulation"]["disturbance"] = {
                "applied": "held per period: a vertex of the box (probability 1/2) or uniform "
                           "in it, seeded",
                "min": D.min(axis=0).tolist(), "max": D.max(axis=0).tolist()}
        if traj.responses:
            rep["simulation"]["responses"] = traj.responses
        if traj.automaton is not None:
            rep["simulation"]["automaton"] = traj.automaton
        if traj.flow_automaton is not None:
            rep["simulation"]["automaton_between_samples"] = traj.flow_automaton
        if traj.relation_max_distance is not None:
            rep["simulation"]["relation_max_distance"] = traj.relation_max_distance
            rep["simulation"]["epsilon"] = p.conditions.epsilon
        if traj.visits:
            rep["visits"] = traj.visits
            rep["simulation"]["visit_order"] = traj.visit_order[:100]
    if files:
        rep["files"] = files
    return rep


def _between_samples(sol) -> dict:
    """Which guarantee the verdict carries between sampling instants."""
    p = sol.problem
    if p.system.discrete:
        return {"guarantee": "discrete time: nothing between steps"}
    pipes = getattr(sol, "pipes", None)
    if pipes is not None:
        return {**pipes.to_dict(), "rule": p.between_rule}
    rule = getattr(sol, "between_fallback", "") or p.between_rule
    if p.between_samples == "proven" and rule == "default":  # the pipes could not be enclosed
        rule = ("default \"proven\" fell back to \"sampled\": the flow pipes could not be "
                "enclosed (f not finite or unbounded on the state space), or would exceed the "
                "default's budget of pieces (see the log; an explicit between_samples = "
                "\"proven\" runs them)")
    return {"guarantee": "sampled", "rule": rule,
            "note": "the verdict is about the sampling instants; between them the simulation "
                    "checks every sub-step"}


def _post(sol) -> dict:
    """How the nominal post's integration error is accounted for (``[abstraction] post``)."""
    p = sol.problem
    if p.system.discrete:
        return {"method": "map", "note": "the post is f itself: no integration"}
    if sol.semantics == "bisimulation":
        return {"method": "rk4", "note": "bisimulation semantics: Δ₂(q, u) = Q(x(τ, q, u)), "
                                         "the RK4 post, no cover claimed", "rule": p.post_rule}
    pe = getattr(sol, "post", None)
    if pe is not None:
        eta = p.state_eta if sol.grid is not None else None
        return {**pe.to_dict(eta), "rule": p.post_rule}
    rule = p.post_rule
    if p.post == "validated":  # the default's bound could not be proven (logged)
        rule = ("default \"validated\" fell back to \"rk4\": no error bound could be proven "
                "on this state space (f or its fifth derivatives unbounded; see the log)")
    return {"method": "rk4", "rule": rule,
            "note": "the RK4 error is covered by the margin z only (as in SCOTS), not proven"}


def _post_line(po, enclosed=None) -> str:
    if po.get("method") == "validated":
        cells = (f" = {po['error_bound_cells']:.2g} cells"
                 if po.get("error_bound_cells") is not None else "")
        checked = (f"; {enclosed['points']} sampled posts checked against interval Taylor "
                   f"enclosures of the exact flow" if enclosed else "")
        return (f"  post: validated RK4, error at most {max(po['error_bound']):.3g}{cells} "
                f"(proven, added to every successor box; {po['seconds']:.3f} s{checked})")
    if po.get("method") == "rk4":
        if "bisimulation" in po.get("note", ""):
            return "  post: RK4 (the bisimulation semantics' Δ₂(q, u) = Q(x(τ, q, u)))"
        return "  post: RK4, its error covered by the margin z only (not proven; post = \"rk4\")"
    return ""


def _between_line(bs) -> str:
    if bs.get("guarantee") == "proven":
        return (f"  between samples: proven by flow pipes ({bs['pieces']} piece"
                f"{'s' * (bs['pieces'] != 1)} per period, "
                f"looseness {bs['looseness_cells']:.3g} cells; {bs['disabled']} of {bs['pairs']} "
                f"pairs disabled, {bs['seconds']:.3f} s)"
                + (f"; the automaton follows the letters between samples "
                   f"({bs['letter_classes']} letter classes)" if bs.get("letter_classes")
                   else ""))
    if bs.get("guarantee") == "sampled":
        rule = bs.get("rule") or ""
        return ("  between samples: not proven (\"sampled\": the verdict is about the sampling "
                "instants, the simulation checks between them"
                + (f"; {rule}" if rule.startswith("default") else "") + ")")
    return ""


def _refinement_line(rounds) -> str:
    """``  refinement: 3 rounds (domain 50594 -> 116583 states), the initial state won``."""
    doms = " -> ".join(str(r["domain"]) for r in rounds)
    moves = [f"{len(r['changed'])} {'enlarged' if r['move'] == 'enlarge' else 'finer'}"
             for r in rounds if r["changed"]]
    return (f"  refinement of the region chain: {len(rounds) - 1} round"
            f"{'s' * (len(rounds) != 2)} (regions changed: {', '.join(moves) or 'none'}; "
            f"domain {doms} states), "
            f"the initial state {'won' if rounds[-1]['initial_won'] else 'still not won'}"
            + (f"; stopped: {rounds[-1]['stopped']}" if rounds[-1].get("stopped") else ""))


def summary(rep: dict) -> str:
    t = rep["timings"]
    lines = [
        f"{rep['spec']}: {rep['formula']}  [{rep['task']}, {rep['semantics']} semantics]",
    ] + ([f"  dynamic quantization: {rep['regions']} regions, {rep['states']} states against "
          f"{rep['uniform_states']} uniform (reduction x{rep['reduction']})"]
         if "regions" in rep else []) + ([_refinement_line(rep["refinement"])]
                                         if rep.get("refinement") else []) + [
        f"  abstraction: {rep['states']} states x {rep['inputs']} inputs, "
        f"{rep['transitions']} transitions ({t.get('abstraction_s', 0):.3f} s)",
    ] + [line for line in (_post_line(rep.get("post") or {},
                                      (rep.get("growth_check") or {}).get("enclosed")),
                           _between_line(rep.get("between_samples") or {})) if line] + [
        f"  synthesis:   winning domain {rep['domain_size']} states "
        + ("" if rep.get("goal_cells_in_domain") is None else
           f"({rep['goal_cells_in_domain']} goal) ")
        + f"({t.get('synthesis_s', 0):.3f} s)",
    ]
    if rep["realizable"] is None:
        lines.append("  no initial state given: the verdict is the winning domain's ("
                     + ("non-empty: the formula holds from each of its states"
                        if rep["domain_size"] else "empty: unrealizable")
                     + "); nothing simulated or model-checked from a start")
    else:
        lines.append(f"  initial state {rep['initial']}: "
                     + ("in the winning domain" if rep["realizable"] else "NOT in the winning domain"))
    lines += [f"    why: {d}" for d in rep.get("diagnosis") or ()]
    lines += [f"  suggestion {i}: {t}" for i, t in enumerate(rep.get("suggestions") or (), 1)]
    lines += [f"  tried: {t}" for t in rep.get("suggestions_tried") or ()]
    if rep.get("suggestions") and not rep.get("suggestions_tried"):
        lines.append("  (dqverify explain solves the spec again with each suggestion and says "
                     "what happened)")
    cc = rep.get("controller_check") or {}
    if cc:
        n = cc.get("checked", cc.get("states", 0))
        lines.append(f"  independent check on the abstraction ({cc['method']}, {n} states): "
                     + ("nothing to check (the winning domain is empty)"
                        if not rep["domain_size"] and cc["holds"] else
                        "holds" if cc["holds"] else "FAILED"))
    mc = rep.get("model_check")
    if mc:
        lines.append(f"  model check of the closed loop ({mc['states']} states, {mc['edges']} edges): "
                     + ("holds" if mc["holds"] else "VIOLATED, counterexample in the report"))
    au = rep.get("automaton")
    if au:
        pr = au.get("product") or {}
        how = (f"a safety game solved on the fly in {pr['sweeps']} sweeps" if "sweeps" in pr
               else f"Zielonka on the fly: {pr['attractors']} attractors, {pr['levels']} "
               f"levels" if "levels" in pr else f"{pr.get('attractors', 0)} attractors")
        lines.append(f"  automaton ({au['source']}): {au['states']} states, priorities "
                     f"{au['priorities']}; product {pr.get('product_post_nodes', 0)} nodes, "
                     f"{how}")
    sim = rep.get("simulation")
    if sim:
        verdict = (sim.get("automaton") or {}).get("verdict")
        bs = sim.get("between_samples") or {}
        bs_checked = not str(bs.get("checked", "nothing")).startswith("nothing")
        lines.append(f"  simulation of the real dynamics: {sim['steps']} steps, "
                     + ("goal reached, " if sim["reached_goal"] else "")
                     + (("no violation" + (f" (checked at {bs['substeps_per_period']} "
                                           "sub-steps per period)" if bs_checked else
                                           " (discrete time: at every step)"
                                           if rep.get("time") == "discrete" else ""))
                        if sim["ok"] else f"FAILED ({sim['reason'] or 'violation'})")
                     + (f", formula {verdict} by the simulated prefix" if verdict else "")
                     + (f", visits {rep['visits']}" if rep.get("visits") else ""))
    lines.append(f"  total {t.get('total_s', 0):.3f} s (kernel compile/load {t.get('compile_s', 0):.3f} s), "
                 f"peak memory {rep['peak_memory_mb']} MB")
    return "\n".join(lines)
