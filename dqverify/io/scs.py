"""A permissive controller in SCOTS v0.2's ``.scs`` text format (``StaticController``), so that
SCOTS's own tools and dtControl read it.

The file is SCOTS's ``write_to_file(StaticController)``: a version line, the type, the state
and input ``UNIFORMGRID``s (dimension, eta, the first and the last grid point), then the
``WINNINGDOMAIN`` matrix: one line per winning state, its index followed by the indices of its
valid inputs. SCOTS numbers grid points with the first coordinate fastest; dqverify's uniform
grids are SCOTS's (the same first point, eta and strides), and the inputs are renumbered from
their coordinates on the input lattice. Only memoryless controllers fit the format (reach,
until and safety: the permissive sets of :attr:`Controller.permissive`).
"""

from __future__ import annotations

import io

import numpy as np

from ..errors import DQVerifyError
from .files import write_atomic

__all__ = ["write_scs", "scots_input_order"]


def _vector(out, name, values, fmt):
    out.write(f"#VECTOR:{name}\n#BEGIN:{len(values)}\n")
    for v in values:
        out.write(fmt(v) + "\n")
    out.write("#END\n")


def _grid(out, title, first, last, eta):
    out.write(f"#SCOTS:{title}\n#TYPE:UNIFORMGRID\n#MEMBER:DIM\n{len(first)}\n")
    f = lambda v: repr(float(v))  # noqa: E731  (round-trips: max_digits10)
    _vector(out, "ETA", eta, f)
    _vector(out, "LOWER_LEFT", first, f)
    _vector(out, "UPPER_RIGHT", last, f)


def scots_input_order(inputs) -> tuple:
    """(first, last, eta, index): the input lattice of the rows of ``inputs`` (M, m) as SCOTS
    sees it, and each row's SCOTS index (the first coordinate fastest)."""
    U = np.atleast_2d(np.asarray(inputs, float))
    first, last = U.min(axis=0), U.max(axis=0)
    eta = np.ones(U.shape[1])
    for k in range(U.shape[1]):
        vals = np.unique(U[:, k])
        if len(vals) > 1:
            eta[k] = float(np.min(np.diff(vals)))
    n = np.rint((last - first) / eta).astype(np.int64) + 1
    c = np.rint((U - first) / eta).astype(np.int64)
    stride = np.cumprod(np.concatenate([[1], n[:-1]]))
    if int(np.prod(n)) != len(U) or len(np.unique(c @ stride)) != len(U):
        raise DQVerifyError("the inputs are not a full lattice: SCOTS's format numbers a grid "
                            "of inputs")
    return first, last, eta, c @ stride


def write_scs(ctrl, path) -> str:
    """Write the permissive controller ``ctrl`` (one memory, a permissive table) to ``path``
    in SCOTS's StaticController format; returns the path."""
    if ctrl.grid is None or ctrl.permissive is None or ctrl.n_memory != 1:
        raise DQVerifyError(f"a {ctrl.kind!r} controller with {ctrl.n_memory} memories has no "
                            f"SCOTS StaticController form (one memory, a permissive table: "
                            f"reach, until and safety)")
    g = ctrl.grid
    ufirst, ulast, ueta, order = scots_input_order(ctrl.inputs)
    M = len(order)
    out = io.StringIO()
    out.write("#SCOTS:v0.2\n#TYPE:STATICCONTROLLER\n")
    _grid(out, "STATE_SPACE", g.first, g.first + (g.npts - 1) * g.eta, g.eta)
    _grid(out, "INPUT_SPACE", ufirst, ulast, ueta)
    out.write("#TYPE:WINNINGDOMAIN\n#SCOTS:i (state) j_0 ... j_n (valid inputs)\n")
    out.write(f"#MATRIX:DATA\n#BEGIN:{g.size} {M}\n")
    win = ctrl.winning[0]
    cells = np.flatnonzero(win)
    rows = np.zeros((len(cells), M), bool)  # columns in SCOTS's input order
    rows[:, order] = ctrl.permissive[cells]
    rows[~rows.any(axis=1)] = True  # reach goals: every input is fine there (done)
    r, j = np.nonzero(rows)  # row-major: each row's inputs in increasing order
    counts = np.bincount(r, minlength=len(cells))
    # one token per cell, one per input, one line end per cell, all formatted at once
    parts = np.empty(2 * len(cells) + len(j), dtype=object)
    start = np.concatenate([[0], np.cumsum(counts + 2)[:-1]])
    parts[start] = np.char.mod("%d ", cells).tolist()
    parts[start + counts + 1] = "\n"
    pos = np.repeat(start + 1, counts) + (np.arange(len(j)) - np.repeat(np.cumsum(counts)
                                                                         - counts, counts))
    parts[pos] = np.char.mod("%d ", j).tolist()
    out.write("".join(parts.tolist()))
    out.write("#END\n")
    write_atomic(path, out.getvalue())
    return str(path)
