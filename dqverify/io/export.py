"""Exports of abstractions and closed loops to GraphML and DOT (via networkx).

``dqverify export SPEC --graph FILE`` writes the closed loop (controller ∘
abstraction) reachable from the spec's initial state; ``--abstraction FILE``
writes the whole abstraction, for small ones only (a networkx edge costs
hundreds of bytes). The format follows the file extension: ``.graphml`` or
``.dot`` / ``.gv``.
"""

from __future__ import annotations

from pathlib import Path

import networkx as nx
import numpy as np

from ..abstractions.dynamic import DynamicModel
from ..abstractions.factored import FactoredBoxes
from ..checks.automaton_loop import closed_loop as automaton_loop
from ..checks.modelcheck import closed_loop, to_networkx
from ..errors import DQVerifyError
from ..games.formula import Not, label
from ..symbolic import chosen_model
from .files import atomic_path, write_atomic

__all__ = ["abstraction_graph", "closed_loop_graph", "model_graph", "write_graph",
           "ABSTRACTION_EDGE_LIMIT"]

ABSTRACTION_EDGE_LIMIT = 200_000


def abstraction_graph(boxes, limit=ABSTRACTION_EDGE_LIMIT, centres=None) -> nx.MultiDiGraph:
    """The abstraction as a MultiDiGraph: node = state id, one edge per (input, successor).

    ``centres`` (N×n) gives the states' points (default: the grid's cell centres)."""
    if boxes.n_transitions > limit:
        raise DQVerifyError(f"the abstraction has {boxes.n_transitions} transitions; exporting more "
                            f"than {limit} as a networkx graph is refused (export the closed loop "
                            "instead)")
    G = nx.MultiDiGraph()
    X = boxes.grid.centres() if centres is None else centres
    for i in range(boxes.n_cells):
        G.add_node(i, **{f"x{k}": float(v) for k, v in enumerate(X[i])},
                   excluded=bool(boxes.excluded[i]))
    M = boxes.n_inputs
    for p in np.flatnonzero(boxes.enabled().ravel()):
        i, j = divmod(int(p), M)
        for c in boxes.successors(i, j).tolist():
            G.add_edge(i, c, input=j)
    return G


def model_graph(model, limit=None) -> nx.MultiDiGraph:
    """A symbolic model as a MultiDiGraph: the uniform abstraction's successor boxes (or an
    explicit model) with the cell centres, or the dynamic model T_{τ,μ̄,η̄}(Σ) with each
    state's point and region (small models only: ``limit`` transitions)."""
    limit = ABSTRACTION_EDGE_LIMIT if limit is None else limit
    if isinstance(model, DynamicModel):
        G = abstraction_graph(model.model, limit, centres=model.centres)
        for s, r in enumerate(model.state_region.tolist()):
            G.nodes[s]["region"] = r
        return G
    return abstraction_graph(model, limit)


def closed_loop_graph(solution) -> nx.DiGraph:
    """The closed loop from the initial state of ``solution`` as a networkx DiGraph."""
    p = solution.problem
    if solution.initial_cell is None or not solution.realizable:
        raise DQVerifyError("the closed loop needs an initial state inside the winning domain")
    task = p.task
    if task.kind == "automaton":
        return _automaton_graph(solution)
    N = solution.boxes.n_cells

    def lab(pred):
        return label(pred, solution.inner, solution.outer, N)
    goal = lab(task.goal) if task.kind in ("reach", "until", "reach_safe") else None
    resp = [(~lab(Not(a)), lab(b)) for a, b in task.responses]
    cl = closed_loop(solution.controller, solution.boxes, [solution.initial_cell], goal=goal,
                     responses=resp)
    return to_networkx(cl, solution.centres())


def _automaton_graph(solution) -> nx.DiGraph:
    """The closed loop of an automaton controller: nodes (cell, automaton state, letter)."""
    ctrl = solution.controller
    model, view = solution.boxes, ctrl
    if isinstance(model, FactoredBoxes):  # the chosen pairs' boxes, from the whole system
        model, view = chosen_model(solution.problem, solution.grid, solution.inputs,
                                   solution.kernels, ctrl, model.excluded, solution.semantics,
                                   solution.post)
    loop = automaton_loop(view, model, [solution.initial_cell])
    centres = solution.centres()
    atoms = ctrl.automaton.atoms
    G = nx.DiGraph()
    for v in range(loop.n_nodes):
        c, s = int(loop.cell[v]), int(loop.letter[v])
        if c < 0:  # the automaton accepts every continuation from here
            G.add_node(v, cell=-1, automaton_state=-1, letter="any", centre="",
                       initial=False)
            continue
        G.add_node(v, cell=c, automaton_state=int(loop.state[v]),
                   letter="+".join(a for k, a in enumerate(atoms) if (s >> k) & 1),
                   centre=" ".join(f"{x:.6g}" for x in np.asarray(centres[c]).ravel()),
                   initial=bool(v < loop.n_init))
    src = np.repeat(np.arange(loop.n_nodes), np.diff(loop.off))
    G.add_edges_from(zip(src.tolist(), loop.tgt.tolist()))
    return G


def _dot(G, path):
    def attrs(d):
        items = [f'{k}="{v}"' for k, v in d.items()]
        return f" [{', '.join(items)}]" if items else ""
    lines = [f"digraph {'abstraction' if G.is_multigraph() else 'closed_loop'} {{"]
    for v, d in G.nodes(data=True):
        lines.append(f"  n{v}{attrs(d)};")
    edges = G.edges(data=True)
    for a, b, d in edges:
        lines.append(f"  n{a} -> n{b}{attrs(d)};")
    lines.append("}")
    write_atomic(path, "\n".join(lines) + "\n")


def abstraction_graph_of(solution):
    """The abstraction of a (uniform or dynamic) solution as a networkx graph."""
    dm = solution.dynamic_model
    return abstraction_graph(solution.boxes, centres=None if dm is None else dm.centres)


def write_graph(G, path) -> None:
    """Write ``G`` as GraphML (``.graphml``) or DOT (``.dot``, ``.gv``)."""
    ext = Path(path).suffix.lower()
    if ext == ".graphml":
        with atomic_path(path) as tmp:
            nx.write_graphml(G, tmp)
    elif ext in (".dot", ".gv"):
        _dot(G, path)
    else:
        raise DQVerifyError(f"{path}: unknown graph format {ext!r} (use .graphml, .dot or .gv)")
