"""The proof bundle: what a third party needs to re-check a verdict without trusting the
synthesizer (``dqverify export SPEC --proof DIR``; re-checked by :mod:`dqverify.recheck`).

The folder holds

``bundle.json``
    the claim (the spec's name, the formula, its kind, the semantics), the grid, the inputs,
    τ and the RK4 substeps, the margin z, the post error bound (declared: proven by
    :mod:`dqverify.systems.validated`, not re-proven), the growth bound (``map``/``ode``: the
    user's expressions, re-evaluated; ``auto``: r(τ) per input, declared numbers), the sets'
    boxes (a set with ``where`` constraints: its cell labels declared), the predicates the
    certificate reads (what is kept at every step, the goal of each memory), the growth-bound
    sampling report (evidence), and the SHA-256 of every other file;
``f.json`` (and ``growth.json``)
    f(x, u) (and the growth bound's function) as casadi's straight-line instruction list
    (operation names, work-vector slots, constants): readable, and rebuilt by the re-checker
    from an allow-list of arithmetic operations, so a bundle never makes it load code;
``arrays.npz``
    the controller (winning sets, choices, next memories, initial memories, ranking values;
    for automaton controllers the automaton and the cells' letter classes), the successor
    box of every pair the controller uses and the declared labels.

Scope (issue #28): uniform abstractions in the refinement semantics. A dynamic or a
bisimulation-semantics run writes its bundle with ``"rechecked": false`` and the reason;
formula kinds the re-checker does not cover (persistence, responses) likewise.
"""

from __future__ import annotations

import hashlib
import json
from importlib import metadata
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import DQVerifyError
from ..games import formula as F
from ..symbolic import auto_table_of, chosen_model, measurement_margin
from ..systems.codegen import OP_NAMES, dense_element, instructions
from .files import write_atomic

__all__ = ["write_proof", "FORMAT"]

FORMAT = "dqverify-proof"


def _expr(p):
    """A state predicate as JSON: a set name, true/false, or ["not"|"and"|"or", ...]."""
    if isinstance(p, F.Const):
        return bool(p.value)
    if isinstance(p, F.Atom):
        return p.name
    if isinstance(p, F.Not):
        return ["not", _expr(p.arg)]
    if isinstance(p, F.And):
        return ["and", _expr(p.left), _expr(p.right)]
    if isinstance(p, F.Or):
        return ["or", _expr(p.left), _expr(p.right)]
    if isinstance(p, F.Implies):
        return ["or", ["not", _expr(p.left)], _expr(p.right)]
    if isinstance(p, F.Iff):
        a, b = _expr(p.left), _expr(p.right)
        return ["or", ["and", a, b], ["and", ["not", a], ["not", b]]]
    raise DQVerifyError(f"not a state predicate: {p}")


def _program(fn) -> dict:
    """An SX Function as JSON: its inputs' and outputs' dense sizes and its instructions
    [operation name, output slot, input slots, constant], inputs and outputs by dense
    element (column-major)."""
    code = []
    for op, o, i, c in instructions(fn):
        if op == ca.OP_INPUT:
            code.append(["OP_INPUT", o[0], [i[0], dense_element(fn.sparsity_in(i[0]), i[1])],
                         None])
        elif op == ca.OP_OUTPUT:
            code.append(["OP_OUTPUT", [o[0], dense_element(fn.sparsity_out(o[0]), o[1])],
                         [i[0]], None])
        else:
            code.append([OP_NAMES[op], o[0], list(i), None if c is None else float(c)])
    return {"inputs": [fn.sparsity_in(k).numel() for k in range(fn.n_in())],
            "outputs": [fn.sparsity_out(k).numel() for k in range(fn.n_out())], "code": code}


def _version() -> str:
    try:
        return metadata.version("dqverify")
    except metadata.PackageNotFoundError:  # a source tree that is not installed
        return "unknown"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _scope(sol) -> str:
    """Why the re-checker cannot check this bundle ("" when it can)."""
    task = sol.problem.task
    if getattr(sol, "grid", None) is None:
        return "a dynamic abstraction (regions with their own lattices)"
    if sol.semantics != "refinement":
        return "the bisimulation semantics (its certificate is Theorem 1/2's, not re-checked)"
    if task.kind == "persistence":
        return "persistence (F G p): its certificate proves the invariant part only"
    if task.kind == "recurrence" and task.responses:
        return "responses G (a -> F b): their monitor's memories are not re-checked"
    return ""


def _predicates(task, ctrl):
    """(keep, per memory the goal) as JSON predicates (None: no goal, an unranked memory)."""
    keep = None if task.stay is None else _expr(task.stay)
    if keep is not None and task.kind == "until":
        keep = ["or", keep, _expr(task.goal)]
    K = ctrl.n_memory
    if task.kind in ("reach", "until"):
        goals = [_expr(task.goal)]
    elif task.kind == "reach_safe":
        goals = [_expr(task.goal)] + [None] * (K - 1)
    elif task.kind == "recurrence":
        goals = [_expr(task.targets[int(ctrl.mode_of[m])]) for m in range(K)]
    else:
        goals = [None] * K
    return keep, goals


def _chosen_boxes(sol):
    """(lo, hi) (K, N, n) int32 of the pairs the controller uses (−1 where none)."""
    ctrl, b = sol.controller, sol.boxes
    K, N = ctrl.choice.shape
    n = sol.grid.n
    lo = np.full((K, N, n), -1, np.int32)
    hi = np.full((K, N, n), -1, np.int32)
    use = (ctrl.choice >= 0) & ctrl.winning
    if not hasattr(b, "lo") or b.lo is None:
        model, view = chosen_model(sol.problem, sol.grid, sol.inputs, sol.kernels, ctrl,
                                   b.excluded, sol.semantics, sol.post)
        M, pairs_j = model.n_inputs, view.choice
    else:
        model, M, pairs_j = b, b.n_inputs, ctrl.choice
    q, c = np.nonzero(use)
    rows = c * M + pairs_j[q, c].astype(np.int64)
    lo[q, c] = np.asarray(model.lo[rows], np.int32)
    hi[q, c] = np.asarray(model.hi[rows], np.int32)
    return lo, hi


def write_proof(sol, folder) -> Path:
    """Write the proof bundle of the uniform solution ``sol`` into ``folder``; returns the
    path of ``bundle.json``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    p, ctrl = sol.problem, sol.controller
    scope = _scope(sol)
    doc = {"format": FORMAT, "version": 1, "dqverify": _version(), "spec": p.name,
           "file": str(p.file), "formula": p.formula_text, "kind": p.task.kind,
           "semantics": sol.semantics, "verdict": sol.verdict,
           "rechecked": not scope, "not_rechecked_because": scope}
    if scope:
        write_atomic(folder / "bundle.json", json.dumps(doc, indent=1) + "\n")
        return folder / "bundle.json"
    g = sol.grid
    z = measurement_margin(p, g)
    err = np.zeros(g.n) if sol.post is None else np.asarray(sol.post.bound, float)
    growth = {"kind": p.growth_kind, "r0": (g.eta / 2.0 + z).tolist()}
    f_path = folder / "f.json"
    write_atomic(f_path, json.dumps(_program(p.system.rhs_function())) + "\n")
    files = {"f.json": f_path}
    if p.growth_kind == "auto":
        growth["table_declared"] = np.asarray(auto_table_of(p, g, sol.inputs)).tolist()
    elif p.growth_kind in ("map", "ode"):
        gp = folder / "growth.json"
        write_atomic(gp, json.dumps(_program(p.growth_fn)) + "\n")
        files["growth.json"] = gp
    sets, declared = {}, []
    for name, s in p.sets.items():
        sets[name] = [[list(map(float, b.lo)), list(map(float, b.hi))] for b in s.boxes]
        if s.where:
            declared.append(name)
    arrays = {"winning": ctrl.winning, "choice": ctrl.choice.astype(np.int64),
              "next_memory": ctrl.next_memory.astype(np.int64),
              "initial": np.asarray(ctrl.initial, bool)}
    arrays["box_lo"], arrays["box_hi"] = _chosen_boxes(sol)
    for name in declared:
        arrays[f"inner_{name}"] = sol.inner[name]
        arrays[f"outer_{name}"] = sol.outer[name]
    if ctrl.automaton is not None:
        dpa = ctrl.automaton
        arrays.update(delta=dpa.delta.astype(np.int64), priority=dpa.priority.astype(np.int64),
                      start_winning=np.asarray(ctrl.start_winning, bool))
        doc["automaton"] = {"atoms": list(dpa.atoms), "initial": int(dpa.initial),
                            "accepting_everything": (dpa.verdicts() == 1).nonzero()[0].tolist()}
    else:
        keep, goals = _predicates(p.task, ctrl)
        value = ctrl.value if ctrl.value is not None else np.full(ctrl.winning.shape, -1)
        ranked = ctrl.ranked if ctrl.ranked is not None else np.zeros(ctrl.n_memory, bool)
        arrays.update(value=np.asarray(value, np.int64), ranked=np.asarray(ranked, bool),
                      mode_of=np.asarray(ctrl.mode_of, np.int64))
        doc["certificate"] = {"keep": keep, "goals": goals,
                              "terminal_ok": ctrl.kind in ("reach", "until"),
                              "cyclic": ctrl.kind == "recurrence"}
    npz = folder / "arrays.npz"
    with open(npz, "wb") as fh:
        np.savez_compressed(fh, **{k: np.ascontiguousarray(v) for k, v in arrays.items()})
    files["arrays.npz"] = npz
    doc.update({
        "grid": {"first": g.first.tolist(), "eta": g.eta.tolist(), "npts": g.npts.tolist(),
                 "periodic": [bool(v) for v in g.periodic_mask]},
        "initial_state": None if p.initial is None else np.asarray(p.initial, float).tolist(),
        "inputs": np.asarray(sol.inputs, float).tolist(), "tau": float(p.tau),
        "substeps": int(p.substeps), "discrete": bool(p.system.discrete),
        "margin_z": z.tolist(), "post_error_declared": err.tolist(), "growth": growth,
        "label_margin": (np.zeros(g.n) if p.measurement_error is None else
                         np.broadcast_to(np.asarray(p.measurement_error, float), (g.n,))).tolist(),
        "sets": sets, "labels_declared": declared,
        # G ψ over states and inputs: every used pair must satisfy ψ (the input atoms at the
        # input, each box grown by its lattice tolerance)
        "input_invariants": [_expr(psi) for psi in p.input_invariants],
        "input_sets": {k: {"boxes": [[list(map(float, b.lo)), list(map(float, b.hi))]
                                     for b in v.boxes],
                           "tol": [float(t) for t in (v.tol or [0.0] * sol.inputs.shape[1])]}
                       for k, v in p.input_sets.items()},
        "growth_check": None if sol.growth_check is None else sol.growth_check.to_dict(),
        "sha256": {k: _sha(v) for k, v in files.items()}})
    write_atomic(folder / "bundle.json", json.dumps(doc, indent=1) + "\n")
    return folder / "bundle.json"
