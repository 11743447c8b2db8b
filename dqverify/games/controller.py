"""Finite-memory controllers on a uniform abstraction, and their file format.

A :class:`Controller` has K memory values (K = 1: memoryless). At a
sampling instant with memory m and the cell i of the measured state it
applies input ``choice[m, i]`` and moves to memory ``next_memory[m, i]``:

* safety, reach, until, persistence: K = 1;
* ``G p & F q``: memory 0 "goal not yet visited", 1 "visited" (then safety);
* patrolling ``G p & G F q_1 & ... & G F q_k``: memory m = the target to
  visit next; on a cell of target m (value 0) it leaves with an input whose
  successors stay in the recurrence set and switches to m + 1 mod k;
* kind "automaton" (any formula, :mod:`dqverify.games.product`): memory = the state of the
  deterministic parity automaton ``automaton``, moved by the *letter of the measured state*
  (which sets contain it), not by its cell: at a sample, q ← δ(q, letter(x)), then
  ``choice[q, cell]``. ``start_winning`` are the cells from which a run (automaton in its
  initial state before the first letter) is won. Letters are decided from the cell where its
  class is certain (``class_must == class_may``), else from the state and the sets.

``value[m, i]`` is the ranking used by the independent check
(:mod:`dqverify.checks.certify`): within a ranked memory it decreases strictly at
every step until a value-0 cell, which lies in the memory's goal. The file
written by :meth:`Controller.save` is described in
``docs/controller-format.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..abstractions.dynamic import DynamicModel
from ..abstractions.grid import UniformGrid
from ..abstractions.sets import Box, NamedSet
from ..errors import DQVerifyError
from ..io.files import save_npz
from .dpa import DPA


class OutOfDomain(DQVerifyError, ValueError):
    """A state outside the controller's grid or winning domain (no input is guaranteed)."""

__all__ = ["Controller", "FORMAT_VERSION", "OutOfDomain"]

FORMAT_VERSION = 2


@dataclass
class Controller:
    """A finite-memory controller.

    Attributes
    ----------
    grid : UniformGrid
    inputs : ndarray (M, m)
    kind : str
        The task kind (see :class:`dqverify.games.formula.Task`).
    winning : ndarray (K, N) bool
        ``winning[m, i]``: from cell i with memory m the specification is enforced.
    choice : ndarray (K, N) int32
        Input index to apply (-1: none; only at reached goals of reach kinds).
    next_memory : ndarray (K, N) int16
    value : ndarray (K, N) int32 or None
        Ranking (-1 where unranked); ``ranked[m]`` says which memories use it.
    ranked : ndarray (K,) bool
    goal : ndarray (K, N) bool or None
        Per memory, the cells a value 0 must lie in (goals / targets).
    memory_names : tuple of str
    permissive : ndarray (N, M) bool or None
        All inputs that keep the guarantee from memory 0 (reach and safety
        kinds), for users who want a permissive controller (:meth:`allowed`).
    rank : ndarray (N,) int32 or None
        Persistence only: the outer iteration a cell was won in.
    initial : ndarray (K,) bool or None
        Memories a run may start in (default: all; ``G p & F q``: only 0).
    mode_of : ndarray (K,) int or None
        The ranking mode of each memory (default: each memory its own). The
        value decreases along a mode; patrolling cycles through the modes.
        With response conjuncts a memory is (mode, monitor state).
    """

    grid: UniformGrid
    inputs: np.ndarray
    kind: str
    winning: np.ndarray
    choice: np.ndarray
    next_memory: np.ndarray
    value: np.ndarray | None = None
    ranked: np.ndarray | None = None
    goal: np.ndarray | None = None
    memory_names: tuple = ("",)
    permissive: np.ndarray | None = None
    rank: np.ndarray | None = None
    initial: np.ndarray | None = None
    mode_of: np.ndarray | None = None
    automaton: object = None  # games.dpa.DPA (kind "automaton")
    start_winning: np.ndarray | None = None  # (N,) bool
    cell_class: np.ndarray | None = None  # (N,) int: the letter class of each cell
    class_must: np.ndarray | None = None  # (C,) int bitmask: atoms surely true on the class
    class_may: np.ndarray | None = None  # (C,) int bitmask: atoms possibly true
    sets: dict | None = None  # name -> NamedSet, to decide letters on boundary cells
    #: a dynamic model's controller: the regions that locate and track states
    #: (:meth:`DynamicModel.from_chain_dict`), and the heading range's lower end
    chain: object = None
    heading_lower: float | None = None
    #: what synthesis reports: outer iterations of nested games, the product game's sizes
    iterations: int | None = None
    product_stats: dict | None = None
    #: the runtime's state (:meth:`reset`)
    _memory: object = field(default=None, init=False, repr=False)
    _region: object = field(default=None, init=False, repr=False)
    done: bool = field(default=False, init=False, repr=False)

    def __post_init__(self):
        if self.initial is None:
            self.initial = np.ones(self.winning.shape[0], dtype=bool)
        if self.mode_of is None:
            self.mode_of = np.arange(self.winning.shape[0])
        self.reset()

    @property
    def n_memory(self) -> int:
        return int(self.winning.shape[0])

    @property
    def domain(self) -> np.ndarray:
        """Cells winning with some initial memory."""
        if self.automaton is not None:
            return self.start_winning
        return self.winning[self.initial].any(axis=0)

    @property
    def domain_size(self) -> int:
        return int(self.domain.sum())

    def cell(self, x) -> int:
        return int(self.grid.locate(np.asarray(x, float)[None])[0])

    def initial_memory(self, cell: int) -> int:
        """The first memory value winning at ``cell`` (-1 if none). Automaton controllers: the
        automaton's initial state (before the first letter) where a run from ``cell`` is won."""
        if cell < 0:
            return -1
        if self.automaton is not None:
            return self.automaton.initial if self.start_winning[cell] else -1
        w = np.flatnonzero(self.winning[:, cell] & self.initial)
        return int(w[0]) if len(w) else -1

    def lookup(self, cell: int, memory: int):
        """(input index, next memory) of the tables; input -1 when there is none."""
        if cell < 0 or memory < 0:
            return -1, memory
        return int(self.choice[memory, cell]), int(self.next_memory[memory, cell])

    # -------------------------------------------------------------- runtime
    def reset(self) -> None:
        """Forget the memory: the next :meth:`step` starts a run (its memory is the first
        initial memory that wins at that state's cell; on a dynamic model, in region S_0)."""
        self._memory = None
        self._region = None
        self.done = False

    @property
    def region(self):
        """The region the runtime tracks (dynamic models; None before the first step)."""
        return self._region

    @property
    def memory(self):
        """The current memory value (None before the first step of a run)."""
        return self._memory

    def _cell_of(self, x, commit=False) -> int:
        """The abstract state of ``x``: its grid cell, or on a dynamic model its state in the
        region the choosing rule tracks (S_0 at the start of a run; ``commit`` moves the
        tracked region)."""
        chain = self.chain
        if self.grid is None and chain is None:
            raise OutOfDomain("this controller acts on the states of a dynamic model: load it "
                              "with its regions (Controller.load(path, regions='regions.json'))")
        n = self.grid.n if self.grid is not None else len(chain.regions[0].lo)
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if x.shape != (n,) or not np.all(np.isfinite(x)):
            raise OutOfDomain(f"expected a finite state of dimension {n}, got {x.tolist()}")
        if self.grid is not None:
            c = self.cell(x)
            if c < 0:
                raise OutOfDomain(f"state {x.tolist()} is outside the controller's grid")
            return c
        region = 0 if self.region is None else chain.track(x, self.region)
        c = chain.locate(x, region)
        if c < 0:
            raise OutOfDomain(f"state {x.tolist()} is outside region {region} (the regions "
                              "tracked by the choosing rule)")
        if commit:
            self._region = region
        return c

    def letter_of(self, x, cell: int) -> int:
        """The automaton letter of state ``x`` in ``cell``: bit k set iff x lies in the set
        ``automaton.atoms[k]``. Certain cells answer from their class; boundary cells need the
        sets (attached by the pipeline, or rebuilt from the file's boxes)."""
        k = int(self.cell_class[cell])
        must, may = int(self.class_must[k]), int(self.class_may[k])
        if must == may:
            return must
        if self.sets is None or any(a not in self.sets for a in self.automaton.atoms):
            raise OutOfDomain(f"cell {cell} lies on a set boundary and this controller file "
                              "cannot decide the letter of the state there (sets with `where` "
                              "constraints are not stored): pass letter= to step()")
        s = 0
        xx = self._for_sets(np.asarray(x, np.float64)[None])
        for b, a in enumerate(self.automaton.atoms):
            if (must >> b) & 1 or ((may >> b) & 1 and bool(self.sets[a].contains(xx)[0])):
                s |= 1 << b
        return s

    def _for_sets(self, X):
        """States brought into the range the sets (and the cells' labels) use: periodic
        coordinates wrapped into the grid's range, a dynamic model's heading into the state
        space's own range, as the simulation does."""
        if self.grid is not None:
            return self.grid.wrap(X)
        chain = self.chain
        if chain is None or chain.heading_dim is None:
            return X
        X = X.copy()
        h = chain.heading_dim
        lo = self.heading_lower
        if lo is None:  # the usual heading range [-period/2, period/2)
            lo = -chain.period / 2
        X[:, h] = lo + np.mod(X[:, h] - lo, chain.period)
        return X

    def _letter(self, x, c, letter):
        if letter is None:
            return self.letter_of(x, c)
        if isinstance(letter, dict):
            s = self.automaton.letter(letter)
        else:
            s = int(letter)
        if not 0 <= s < self.automaton.n_letters:
            raise OutOfDomain(f"letter {s} outside 0..{self.automaton.n_letters - 1}")
        k = int(self.cell_class[c])
        must, may = int(self.class_must[k]), int(self.class_may[k])
        if (s & must) != must or (s & ~may):
            raise OutOfDomain(f"letter {s} is not one the cell {c} allows (atoms surely true "
                              f"{must:b}, possibly true {may:b}): the state cannot have it")
        return s

    def _automaton_step(self, x, c, letter, advance):
        dpa = self.automaton
        prev = self.memory
        if prev is None:
            if not self.start_winning[c]:
                raise OutOfDomain(f"state {np.asarray(x).tolist()} (cell {c}) is not in the "
                                  "winning domain: no input enforces the specification from it")
            prev = dpa.initial
        q = int(dpa.delta[prev, self._letter(x, c, letter)])
        if not self.winning[q, c]:
            raise OutOfDomain(f"state {np.asarray(x).tolist()} (cell {c}) left the winning "
                              f"domain of automaton state {q}")
        if advance:
            self._memory = q
        return int(self.choice[q, c])

    def step(self, x, letter=None):
        """The input (array of m values) to apply at the measured state ``x``, advancing the
        memory; None when a reach goal is reached (nothing more is needed).

        Automaton controllers read the letter of ``x`` (``letter``: a dict {set: bool} or a
        letter index, when the caller knows it; else :meth:`letter_of`).

        Raises :class:`OutOfDomain` when ``x`` is outside the grid or the winning domain (no
        input is guaranteed to work there).
        """
        j = self.step_index(x, letter)
        if j < 0:
            return None
        return np.array(self.inputs[j], dtype=np.float64)

    def step_index(self, x, letter=None) -> int:
        """:meth:`step` as the index of the input in ``inputs`` (−1: nothing more is needed,
        ``done`` set), for runtimes that look the input's successors up (the monitor of
        :mod:`dqverify.games.monitor`)."""
        if self.automaton is not None:
            c = self._cell_of(x)
            j = self._automaton_step(x, c, letter, True)
            self._cell_of(x, commit=True)  # move the tracked region only after success
            if j < 0:  # the automaton accepts every continuation: nothing more is needed
                self.done = True
            return j
        c = self._cell_of(x, commit=True)
        m = self.memory
        if m is None:
            m = self.initial_memory(c)
            if m < 0:
                raise OutOfDomain(f"state {np.asarray(x).tolist()} (cell {c}) is not in the "
                                  "winning domain: no input enforces the specification from it")
        elif not self.winning[m, c]:
            raise OutOfDomain(f"state {np.asarray(x).tolist()} (cell {c}) left the winning "
                              f"domain of memory {m} ({self.memory_names[m]!r})")
        j, nm = self.lookup(c, m)
        self._memory = nm
        if j < 0:
            self.done = True
        return j

    def allowed(self, x) -> np.ndarray:
        """Every input (rows, M'×m) that keeps the guarantee at ``x`` from the current memory:
        the permissive table where the controller has one (safety and reach kinds, memory 0),
        else the one input :meth:`step` would apply. Does not advance the memory."""
        c = self._cell_of(x)
        if self.automaton is not None:
            j = self._automaton_step(x, c, None, False)
            return np.array(self.inputs[[j]] if j >= 0 else self.inputs[:0], dtype=np.float64)
        m = self.memory if self.memory is not None else self.initial_memory(c)
        if m < 0 or not self.winning[m, c]:
            raise OutOfDomain(f"state {np.asarray(x).tolist()} (cell {c}) is not in the "
                              "winning domain")
        if self.permissive is not None and m == 0:
            return np.array(self.inputs[np.flatnonzero(self.permissive[c])], dtype=np.float64)
        j = int(self.choice[m, c])
        return np.array(self.inputs[[j]] if j >= 0 else self.inputs[:0], dtype=np.float64)

    # ------------------------------------------------------------------ I/O
    def save(self, path) -> None:
        meta = {"format": "dqverify-controller", "version": FORMAT_VERSION, "kind": self.kind,
                "grid": None if self.grid is None else self.grid.to_dict(),
                "n_inputs": int(len(self.inputs)),
                "memory": list(self.memory_names)}
        arrays = {
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
            "inputs": self.inputs,
            "winning": np.packbits(self.winning, axis=1),
            "choice": self.choice.astype(np.int32),
            "next_memory": self.next_memory.astype(np.int16),
            "initial": self.initial.astype(bool),
            "mode_of": np.asarray(self.mode_of, np.int32),
        }
        if self.value is not None:
            arrays["value"] = self.value.astype(np.int32)
            arrays["ranked"] = self.ranked.astype(bool)
        if self.goal is not None:
            arrays["goal"] = np.packbits(self.goal, axis=1)
        if self.permissive is not None:
            arrays["allowed"] = np.packbits(self.permissive, axis=1)
        if self.rank is not None:
            arrays["rank"] = self.rank.astype(np.int32)
        if self.automaton is not None:
            a = self.automaton
            meta["automaton"] = {"atoms": list(a.atoms), "initial": a.initial,
                                 "sets": _boxes_of(self.sets, a.atoms),
                                 "heading_lower": self.heading_lower}
            arrays["automaton_delta"] = a.delta.astype(np.int32)
            arrays["automaton_priority"] = a.priority.astype(np.int32)
            arrays["start_winning"] = np.packbits(self.start_winning)
            arrays["cell_class"] = self.cell_class.astype(np.int32)
            arrays["class_must"] = self.class_must.astype(np.int64)
            arrays["class_may"] = self.class_may.astype(np.int64)
            arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        save_npz(path, arrays)  # atomic, and the same bytes for the same controller

    @classmethod
    def load(cls, path, regions=None) -> "Controller":
        """Read a controller file. A dynamic model's controller also needs its regions
        (``regions``: the ``regions.json`` written beside it, the default when it exists)."""
        ctrl = cls._load(path)
        if ctrl.grid is None:
            rp = Path(regions) if regions is not None else Path(path).with_name("regions.json")
            if rp.exists():
                ctrl.chain = DynamicModel.from_chain_dict(json.loads(rp.read_text()))
        return ctrl

    @classmethod
    def _load(cls, path) -> "Controller":
        with np.load(path) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            if meta.get("format") != "dqverify-controller" or meta.get("version") != FORMAT_VERSION:
                raise DQVerifyError(f"{path}: not a dqverify controller file of version "
                                    f"{FORMAT_VERSION}")
            g = meta["grid"]
            grid = None if g is None else UniformGrid(
                np.array(g["first"]), np.array(g["eta"]), np.array(g["npts"]),
                tuple(g.get("periodic", ())))
            M = meta["n_inputs"]
            N = z["choice"].shape[1]

            def bits(name, count):
                return np.unpackbits(z[name], axis=1, count=count).astype(bool)
            extra = {}
            if "automaton" in meta:
                am = meta["automaton"]
                extra = dict(
                    automaton=DPA(tuple(am["atoms"]), z["automaton_delta"],
                                  z["automaton_priority"], am["initial"]),
                    start_winning=np.unpackbits(z["start_winning"], count=N).astype(bool),
                    cell_class=z["cell_class"], class_must=z["class_must"],
                    class_may=z["class_may"], sets=_sets_from(am.get("sets") or {}))
            heading_lower = meta["automaton"].get("heading_lower") if "automaton" in meta else None
            ctrl = cls(
                grid, z["inputs"], meta["kind"], bits("winning", N), z["choice"],
                z["next_memory"],
                z["value"] if "value" in z else None,
                z["ranked"] if "ranked" in z else None,
                bits("goal", N) if "goal" in z else None,
                tuple(meta.get("memory", ())),
                bits("allowed", M) if "allowed" in z else None,
                z["rank"] if "rank" in z else None,
                z["initial"], z["mode_of"], **extra)
            ctrl.heading_lower = heading_lower
            return ctrl


def _boxes_of(sets, atoms) -> dict:
    """The boxes of the atoms' sets, for deciding letters after loading (sets with ``where``
    constraints are left out: the runtime then asks for the letter)."""
    out = {}
    for a in atoms:
        s = (sets or {}).get(a)
        if s is None or s.where:
            continue
        out[a] = [[[None if not np.isfinite(v) else float(v) for v in b.lo],
                   [None if not np.isfinite(v) else float(v) for v in b.hi]] for b in s.boxes]
    return out


def _sets_from(d: dict) -> dict:
    out = {}
    for name, boxes in d.items():
        bs = tuple(Box(tuple(-np.inf if v is None else v for v in lo),
                       tuple(np.inf if v is None else v for v in hi)) for lo, hi in boxes)
        out[name] = NamedSet(name, bs)
    return out
