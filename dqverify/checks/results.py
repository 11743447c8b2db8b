"""The results of the independent checks, as typed records: what the controller check, the
closed-loop model check and the growth-bound sampling found. ``to_dict()`` gives the JSON-ready
form ``report.json`` holds; a field declared ``optional`` is left out there while it is None
(a counterexample only when there is one, the product's sizes only on the LTL route).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["BisimulationComparison", "ControllerCheck", "Execution", "GrowthCheck", "ModelCheck", "Record", "optional"]


def optional(default=None):
    """A field left out of :meth:`Record.to_dict` while it is None."""
    return field(default=default, metadata={"optional": True})


def _plain(v):
    """JSON-ready: records as dicts, numpy scalars and arrays as Python numbers and lists."""
    if isinstance(v, Record):
        return v.to_dict()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


class Record:
    """A check's result: its declared fields, and their JSON-ready dict (:meth:`to_dict`)."""

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.metadata.get("optional"):
                continue
            out[f.name] = _plain(v)
        return out


@dataclass(frozen=True)
class ControllerCheck(Record):
    """The certificate check of a controller on its abstraction.

    Fixed-point controllers (:func:`dqverify.checks.certify.certify`): every winning cell is
    re-checked against the abstraction by the kind's ranking function or invariant —
    ``checked`` cells, the first ``failed`` [memory, cell] pairs. Automaton controllers
    (:func:`dqverify.checks.automaton_loop.check_parity`): every cycle of the closed loop
    has an even largest priority — the loop's ``states``/``edges`` and, when it fails, ``why``
    with the dead end ``at`` or the lasso ``prefix``/``cycle``."""

    holds: bool
    method: str
    checked: int | None = optional()
    failed: list | None = optional()
    states: int | None = optional()
    edges: int | None = optional()
    why: str | None = optional()
    at: list | None = optional()
    prefix: list | None = optional()
    cycle: list | None = optional()
    note: str | None = optional()
    seconds: float = 0.0


@dataclass(frozen=True)
class ModelCheck(Record):
    """The closed loop from the initial state model-checked against the task or formula.

    The fixed-point route (:func:`dqverify.checks.modelcheck.model_check`) reports a
    ``counterexample`` dict (``reason``, ``prefix``, ``cycle``); the LTL route
    (:func:`dqverify.checks.automaton_loop.check_formula`) its ``method``, the Büchi
    automaton and product sizes and, on a violation, ``why``/``prefix``/``cycle``."""

    holds: bool
    states: int
    edges: int
    backend: str
    method: str | None = optional()
    buchi_states: int | None = optional()
    product_states: int | None = optional()
    product_edges: int | None = optional()
    counterexample: dict | None = optional()
    why: str | None = optional()
    prefix: list | None = optional()
    cycle: list | None = optional()
    seconds: float = 0.0


@dataclass(frozen=True)
class GrowthCheck(Record):
    """The growth bound sampled against the real dynamics
    (:func:`dqverify.checks.growth_check.sample_growth`): sampled ``pairs`` and ``points``,
    ``escapes`` from the successor boxes (the first as ``counterexample``), trajectories with
    ``undefined`` f, the nominal post's RK4 error per coordinate (``post_error``), the largest
    sampled deviation over the claimed bound (``ratio``) and the comparison with the automatic
    bound (``auto``, or None)."""

    pairs: int
    points: int
    escapes: int
    undefined: int
    counterexample: dict | None
    post_error: list
    ratio: list
    auto: str | None
    seconds: float
    #: under ``post = "validated"``: points of a smaller sample enclosed by interval Taylor
    #: steps (:func:`dqverify.checks.growth_check.enclose_sample`): {"pairs", "points",
    #: "escapes", "widest", "post_error", "seconds"}
    enclosed: dict | None = optional()


@dataclass(frozen=True)
class Execution(Record):
    """How a run was executed: ``mode`` "in-process", "tiled" (``tiles``), "factored" (the
    boxes as ``blocks`` block tables, assembled on the fly) or "dask" (the ``scheduler``, its
    ``workers``, the tiles, the fixed-point levels and actor calls the client drove, and per
    worker the seconds inside the levels and the peak memory). In memory on stored boxes, the
    memory guard's two figures: ``memory_bound_mb``, its bound before the abstraction (what
    ``dqverify check`` prints), and ``memory_estimate_mb``, the resident memory after the
    abstraction plus the synthesis arrays counted from the boxes."""

    mode: str = "in-process"
    blocks: int | None = optional()
    scheduler: str | None = optional()
    workers: int | None = optional()
    tiles: int | None = optional()
    fixed_point_levels: int | None = optional()
    actor_calls: int | None = optional()
    worker_level_seconds: list | None = optional()
    worker_peak_memory_mb: list | None = optional()
    memory_bound_mb: float | None = optional()
    memory_estimate_mb: float | None = optional()


@dataclass(frozen=True)
class BisimulationComparison(Record):
    """What the paper's bisimulation semantics gives on the same regions when it is not
    certified (``compare_bisimulation``): never ``certified``, ``why``, its precision, size and
    winning domain, whether the initial state is in it and, when it is, what its controller does
    on the real dynamics (``simulation``: steps, ok, visits, violations, the first one)."""

    certified: bool
    why: str
    epsilon: float
    states: int
    transitions: int
    domain: int
    initial_in_domain: bool | None
    simulation: dict | None = optional()
    seconds: float = 0.0

