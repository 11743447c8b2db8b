"""Controllers synthesized on a uniform abstraction, and their file format.

A :class:`Controller` maps the cell of the current state (and, for
``reach_safe``, a one-bit memory "goal reached") to the set of allowed
inputs. The file written by :meth:`Controller.save` is a numpy ``.npz``
archive described in ``docs/controller-format.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from .grid import UniformGrid

__all__ = ["Controller", "FORMAT_VERSION"]

FORMAT_VERSION = 1


@dataclass
class Controller:
    """Allowed inputs per cell.

    Attributes
    ----------
    grid : UniformGrid
    inputs : ndarray (M, m)
        Input values; allowed sets index its rows.
    kind : str
        The task kind ("safety", "reach", "until", "reach_safe").
    winning : ndarray (N,) bool
        Cells from which the specification is enforced.
    allowed : ndarray (N, M) bool
        Phase 0: inputs that keep the guarantee (reach kinds: inputs with all
        successors of strictly smaller value; safety: inputs with all
        successors winning).
    choice : ndarray (N,) int32
        A deterministic choice of phase 0 (-1: none, e.g. at targets).
    value : ndarray (N,) int32 or None
        Steps to the goal (reach kinds), -1 outside the domain.
    goal : ndarray (N,) bool or None
        Goal cells (reach kinds).
    safe_allowed : ndarray (N, M) bool or None
        Phase 1 of ``reach_safe``: inputs that keep the run in the invariant
        once the goal has been reached.
    """

    grid: UniformGrid
    inputs: np.ndarray
    kind: str
    winning: np.ndarray
    allowed: np.ndarray
    choice: np.ndarray
    value: np.ndarray | None = None
    goal: np.ndarray | None = None
    safe_allowed: np.ndarray | None = None

    @property
    def domain_size(self) -> int:
        return int(self.winning.sum())

    def cell(self, x) -> int:
        return int(self.grid.locate(np.asarray(x, float)[None])[0])

    def pick(self, cell: int, phase: int = 0) -> int:
        """A deterministic input index for ``cell`` (-1 if none)."""
        if cell < 0:
            return -1
        if phase == 1 and self.safe_allowed is not None:
            row = self.safe_allowed[cell]
            return int(np.argmax(row)) if row.any() else -1
        if self.choice[cell] >= 0:
            return int(self.choice[cell])
        row = self.allowed[cell]
        return int(np.argmax(row)) if row.any() else -1

    # ------------------------------------------------------------------ I/O
    def save(self, path) -> None:
        meta = {"format": "dqverify-controller", "version": FORMAT_VERSION, "kind": self.kind,
                "grid": self.grid.to_dict(), "n_inputs": int(len(self.inputs))}
        arrays = {
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
            "inputs": self.inputs,
            "winning": np.flatnonzero(self.winning).astype(np.int64),
            "allowed": np.packbits(self.allowed, axis=1),
            "choice": self.choice.astype(np.int32),
        }
        if self.value is not None:
            arrays["value"] = self.value.astype(np.int32)
        if self.goal is not None:
            arrays["goal"] = np.flatnonzero(self.goal).astype(np.int64)
        if self.safe_allowed is not None:
            arrays["safe_allowed"] = np.packbits(self.safe_allowed, axis=1)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    @classmethod
    def load(cls, path) -> "Controller":
        with np.load(path) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            if meta.get("format") != "dqverify-controller":
                raise ValueError(f"{path}: not a dqverify controller file")
            g = meta["grid"]
            grid = UniformGrid(np.array(g["first"]), np.array(g["eta"]), np.array(g["npts"]),
                               tuple(g.get("periodic", ())))
            N, M = grid.size, meta["n_inputs"]
            win = np.zeros(N, bool)
            win[z["winning"]] = True
            allowed = np.unpackbits(z["allowed"], axis=1, count=M).astype(bool)
            goal = None
            if "goal" in z:
                goal = np.zeros(N, bool)
                goal[z["goal"]] = True
            safe = (np.unpackbits(z["safe_allowed"], axis=1, count=M).astype(bool)
                    if "safe_allowed" in z else None)
            return cls(grid, z["inputs"], meta["kind"], win, allowed, z["choice"],
                       z["value"] if "value" in z else None, goal, safe)
