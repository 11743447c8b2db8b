"""Finite-memory controllers on a uniform abstraction, and their file format.

A :class:`Controller` has K memory values (K = 1: memoryless). At a
sampling instant with memory m and the cell i of the measured state it
applies input ``choice[m, i]`` and moves to memory ``next_memory[m, i]``:

* safety, reach, until, persistence: K = 1;
* ``G p & F q``: memory 0 "goal not yet visited", 1 "visited" (then safety);
* patrolling ``G p & G F q_1 & ... & G F q_k``: memory m = the target to
  visit next; on a cell of target m (value 0) it leaves with an input whose
  successors stay in the recurrence set and switches to m + 1 mod k.

``value[m, i]`` is the ranking used by the independent check
(:mod:`dqverify.certify`): within a ranked memory it decreases strictly at
every step until a value-0 cell, which lies in the memory's goal. The file
written by :meth:`Controller.save` is described in
``docs/controller-format.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from .grid import UniformGrid

__all__ = ["Controller", "FORMAT_VERSION"]

FORMAT_VERSION = 2


@dataclass
class Controller:
    """A finite-memory controller.

    Attributes
    ----------
    grid : UniformGrid
    inputs : ndarray (M, m)
    kind : str
        The task kind (see :class:`dqverify.formula.Task`).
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
    allowed : ndarray (N, M) bool or None
        All inputs that keep the guarantee from memory 0 (reach and safety
        kinds), for users who want a permissive controller.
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
    allowed: np.ndarray | None = None
    rank: np.ndarray | None = None
    initial: np.ndarray | None = None
    mode_of: np.ndarray | None = None

    def __post_init__(self):
        if self.initial is None:
            self.initial = np.ones(self.winning.shape[0], dtype=bool)
        if self.mode_of is None:
            self.mode_of = np.arange(self.winning.shape[0])

    @property
    def n_memory(self) -> int:
        return int(self.winning.shape[0])

    @property
    def domain(self) -> np.ndarray:
        """Cells winning with some initial memory."""
        return self.winning[self.initial].any(axis=0)

    @property
    def domain_size(self) -> int:
        return int(self.domain.sum())

    def cell(self, x) -> int:
        return int(self.grid.locate(np.asarray(x, float)[None])[0])

    def initial_memory(self, cell: int) -> int:
        """The first memory value winning at ``cell`` (-1 if none)."""
        if cell < 0:
            return -1
        w = np.flatnonzero(self.winning[:, cell] & self.initial)
        return int(w[0]) if len(w) else -1

    def step(self, cell: int, memory: int):
        """(input index, next memory); input -1 when there is none."""
        if cell < 0 or memory < 0:
            return -1, memory
        return int(self.choice[memory, cell]), int(self.next_memory[memory, cell])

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
        if self.allowed is not None:
            arrays["allowed"] = np.packbits(self.allowed, axis=1)
        if self.rank is not None:
            arrays["rank"] = self.rank.astype(np.int32)
        from .files import save_npz
        save_npz(path, arrays)  # atomic, and the same bytes for the same controller

    @classmethod
    def load(cls, path) -> "Controller":
        with np.load(path) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            if meta.get("format") != "dqverify-controller" or meta.get("version") != FORMAT_VERSION:
                raise ValueError(f"{path}: not a dqverify controller file of version {FORMAT_VERSION}")
            g = meta["grid"]
            grid = None if g is None else UniformGrid(
                np.array(g["first"]), np.array(g["eta"]), np.array(g["npts"]),
                tuple(g.get("periodic", ())))
            M = meta["n_inputs"]
            N = z["choice"].shape[1]

            def bits(name, count):
                return np.unpackbits(z[name], axis=1, count=count).astype(bool)
            return cls(
                grid, z["inputs"], meta["kind"], bits("winning", N), z["choice"],
                z["next_memory"],
                z["value"] if "value" in z else None,
                z["ranked"] if "ranked" in z else None,
                bits("goal", N) if "goal" in z else None,
                tuple(meta.get("memory", ())),
                bits("allowed", M) if "allowed" in z else None,
                z["rank"] if "rank" in z else None,
                z["initial"], z["mode_of"])
