"""The runtime monitor: is the measured state where the abstraction said it would be?

A controller is correct for the real system only as long as the system behaves as its model:
at every sample the measured state must lie in one of the successor cells the abstraction
gave the previous (cell, input) pair. :class:`SuccessorModel` recomputes that box for any
pair from the model itself — the nominal post of the cell's centre under the input (the same
RK4 scheme and substeps as the abstraction, or one step of a discrete-time map), the growth
bound r(τ) of the input (the automatic table, or the user's ``map``/``ode`` expressions at the
centre), the margin z plus the proven post error — with SCOTS's cell rule, so it needs no
stored table: the C runtime evaluates the same formulas (:mod:`dqverify.io.ccode`), and a
compressed controller keeps its small size with the monitor beside it.

The recomputed box is widened by :data:`TOLERANCE_CELLS` of a cell on each side: the
abstraction may have computed the post through translation invariance (the centre added
afterwards), and another libm may round a sine differently; a box bound that falls within
10⁻⁹ cells of a cell edge then still covers the stored box's cells. The monitor can thus
accept a state 10⁻⁹ cells beyond what the abstraction predicted, never refuse one inside it.

:class:`RuntimeMonitor` is the Python runtime with the monitor (the C runtime's ``NAME_step`` with
``--monitor``): before the controller answers, the measured state's cell must lie in the box
predicted at the previous step, else the step is *off model* (:class:`OffModel`, or the
caller's ``fallback``). The winning-domain check is the controller's own (``LOSING``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..abstractions.grid import UniformGrid
from ..errors import DQVerifyError
from .controller import OutOfDomain

__all__ = ["SuccessorModel", "RuntimeMonitor", "OffModel", "TOLERANCE_CELLS", "STATUS"]

#: how far (in cells) the recomputed box is widened on each side (module docstring)
TOLERANCE_CELLS = 1e-9

#: the runtime's return codes, as in the C header
STATUS = {"ok": 0, "done": 1, "outside": -1, "losing": -2, "off_model": -3}


class OffModel(OutOfDomain):
    """The measured state left the successor box the abstraction predicted for the previous
    (cell, input): the system does not behave as its model (a disturbance beyond the growth
    bound, a wrong model, a sensor fault)."""

    def __init__(self, message, cell_lo=None, cell_hi=None):
        super().__init__(message)
        self.cell_lo, self.cell_hi = cell_lo, cell_hi


@dataclass(frozen=True)
class SuccessorModel:
    """What the successor box of a (cell, input) pair is computed from (module docstring).

    ``radius``: ``"table"`` (``table`` (M, n), r(τ) per input: the automatic growth bound, or
    zeros in the bisimulation semantics) or ``"map"``/``"ode"`` (``growth_fn`` (r, x, u) → r(τ)
    or dr/dt, from ``r0`` at the cell's centre); ``margin`` (n,) is added on both sides (z and
    the proven post error; zero in the bisimulation semantics). ``kernels`` evaluates the
    post and the radius in Python (:func:`dqverify.systems.kernels.compile_kernels`)."""

    grid: UniformGrid
    inputs: np.ndarray
    tau: float
    substeps: int
    discrete: bool
    rhs_fn: object
    radius: str
    table: np.ndarray | None
    growth_fn: object
    r0: np.ndarray
    margin: np.ndarray
    kernels: object

    def __post_init__(self):
        if self.radius not in ("table", "map", "ode"):
            raise DQVerifyError(f"unknown radius kind {self.radius!r}")
        if not isinstance(self.grid, UniformGrid):
            raise DQVerifyError("the runtime monitor needs a uniform grid")

    def predict(self, cells, js) -> tuple:
        """(lo, hi) (P, n) int64: the integer cell coordinates of the successor boxes of the
        pairs (cells[p], js[p]); on a periodic coordinate lo is in [0, npts) and hi may run
        past the last cell (it wraps), on the others both are clipped to the grid."""
        g = self.grid
        cells = np.atleast_1d(np.asarray(cells, np.int64))
        js = np.atleast_1d(np.asarray(js, np.int64))
        X = g.centres(cells)
        U = np.ascontiguousarray(self.inputs[js], np.float64)
        y = self.kernels.post(np.ascontiguousarray(X), U, self.tau, self.substeps)
        if self.radius == "table":
            r = np.asarray(self.table, np.float64)[js]
        else:
            r = self.kernels.radius(np.ascontiguousarray(self.r0, np.float64),
                                    np.ascontiguousarray(X), U, self.tau, self.substeps)
        w = self.margin + TOLERANCE_CELLS * g.eta
        left, right = y - r - w, y + r + w
        h = g.eta / 2.0
        fa = np.floor((left - g.first + h) / g.eta)
        fb = np.floor((right - g.first + h) / g.eta)
        per = np.asarray(g.periodic_mask, bool)
        npts = g.npts.astype(np.float64)
        bad = ~(np.isfinite(fa) & np.isfinite(fb))
        fa = np.where(bad, 0.0, fa)
        fb = np.where(bad, npts - 1, fb)
        whole = per & (fb - fa + 1.0 >= npts)
        lo = np.where(per, np.where(whole, 0.0, np.mod(fa, npts)), np.clip(fa, 0, npts - 1))
        hi = np.where(per, np.where(whole, npts - 1, np.mod(fa, npts) + (fb - fa)),
                      np.clip(fb, 0, npts - 1))
        return lo.astype(np.int64), hi.astype(np.int64)

    def contains(self, lo, hi, coords) -> bool:
        """Whether the integer cell coordinates ``coords`` (n,) lie in the box [lo, hi] of
        :meth:`predict` (wrapping on periodic coordinates)."""
        n = self.grid.npts
        per = np.asarray(self.grid.periodic_mask, bool)
        off = np.where(per, np.mod(coords - lo, n), coords - lo)
        return bool(np.all((off >= 0) & (off <= hi - lo)))


class RuntimeMonitor:
    """The controller ``ctrl`` run with the runtime monitor of ``model`` (module docstring).

    :meth:`step` returns the input to apply (None: a reach goal is reached, nothing more is
    needed), raises :class:`OutOfDomain` outside the grid or the winning domain and
    :class:`OffModel` when the state left the predicted box. With ``fallback``, a callable
    ``fallback(x, status, message)`` (status: a key of :data:`STATUS` other than "ok"/"done"),
    its value is returned instead of raising, e.g. a safe stop; the monitor then disarms
    until the next successful step."""

    def __init__(self, ctrl, model: SuccessorModel, fallback=None):
        if ctrl.grid is None:
            raise DQVerifyError("the runtime monitor needs a controller on a uniform grid (a "
                                "dynamic model's states live in its regions' lattices)")
        self.ctrl, self.model, self.fallback = ctrl, model, fallback
        self.expected = None  # (lo, hi) of the previous step's pair
        self.fired = 0

    def reset(self) -> None:
        self.ctrl.reset()
        self.expected = None

    def _fail(self, x, status, message, exc):
        self.expected = None
        self.fired += status == "off_model"
        if self.fallback is None:
            raise exc
        return self.fallback(np.asarray(x, np.float64), status, message)

    def step(self, x):
        ctrl = self.ctrl
        x = np.asarray(x, np.float64).reshape(-1)
        c = int(ctrl.grid.locate(x[None])[0]) if np.all(np.isfinite(x)) else -1
        if c < 0:
            return self._fail(x, "outside", f"state {x.tolist()} is outside the grid",
                              OutOfDomain(f"state {x.tolist()} is outside the controller's "
                                          "grid"))
        if self.expected is not None:
            lo, hi = self.expected
            coords = ctrl.grid.coords([c])[0]
            if not self.model.contains(lo, hi, coords):
                msg = (f"state {x.tolist()} (cell coordinates {coords.tolist()}) is outside "
                       f"the successor box {lo.tolist()}..{hi.tolist()} predicted at the "
                       "previous step: the system does not behave as its model")
                return self._fail(x, "off_model", msg, OffModel(msg, lo, hi))
        try:
            j = ctrl.step_index(x)
        except OutOfDomain as e:
            return self._fail(x, "losing", str(e), e)
        if j < 0:
            self.expected = None
            return None
        lo, hi = self.model.predict([c], [j])
        self.expected = (lo[0], hi[0])
        return np.array(ctrl.inputs[j], dtype=np.float64)
