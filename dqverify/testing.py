"""Conformance kit: contract test classes for plugins, and hypothesis strategies.

``DynamicsContract`` / ``QuantizerContract``: subclass one in a plugin's test suite, set
``plugin`` (the entry-point name), and pytest runs the contract's tests against it.

Strategies: ``boxes()`` (a box [lo, hi] in Rⁿ), ``lattices()`` (a uniform or rectilinear
grid), ``quantizer_params()`` ((step, M) for ``Q(step, M)``), ``small_systems()`` (a
ControlSystem with a few nonlinear terms), and ``small_games()``, which draws a small abstraction (a :class:`~dqverify.abstractions.uniform.TransitionBoxes`
on a grid of at most ``max_cells`` cells, some dimensions periodic, some pairs disabled)
with random cell masks for the atoms ``a``, ``b``, ``t1``, ``t2``: the material of the
property tests that compare synthesis, certificates and model checking with brute force.
``box_games()`` draws larger ones (up to a few hundred cells, three dimensions, wide and
wrapped boxes, excluded cells) from hypothesis primitives only, so that a failure shrinks to a
small game; it reports its shape with ``hypothesis.event``.
"""

from __future__ import annotations

import numpy as np

from .abstractions.dynamic import region_lattice
from .abstractions.grid import RectilinearGrid, UniformGrid
from .abstractions.quantizer import ZoomQuantizer, check_conditions
from .abstractions.regions import check_chain
from .abstractions.uniform import TransitionBoxes
from .cli import main
from .io.spec import load_spec
from .pipeline import guide_path
from .plugins import load
from .systems.control import ControlSystem
from .systems.expr import parse_expression
from .systems.kernels import compile_kernels

__all__ = ["boxes", "lattices", "quantizer_params", "small_systems", "small_games", "box_games",
           "ATOMS",
           "DynamicsContract", "QuantizerContract", "ChooserContract", "verify_spec"]


def verify_spec(spec, out, *flags):
    """Run ``dqverify verify SPEC --out OUT -q [flags]``: (exit code, report.json as a dict),
    for tests of a spec that uses a plugin."""
    import json
    from pathlib import Path

    rc = main(["verify", str(spec), "--out", str(out), "-q", *flags])
    return rc, json.loads((Path(out) / "report.json").read_text())

ATOMS = ("a", "b", "t1", "t2")


def boxes(n=None, bound=5.0, min_width=0.01, max_width=3.0):
    """A box (lo, hi) of arrays in [-bound, bound + max_width]ⁿ (n drawn in 1..3 if None)."""
    from hypothesis import strategies as st

    @st.composite
    def box(draw):
        k = draw(st.integers(1, 3)) if n is None else n
        lo = np.array([draw(st.floats(-bound, bound)) for _ in range(k)])
        w = np.array([draw(st.floats(min_width, max_width)) for _ in range(k)])
        return lo, lo + w
    return box()


def lattices(n=None, max_points=6):
    """A lattice: a :class:`~dqverify.abstractions.grid.UniformGrid` or a
    :class:`~dqverify.abstractions.grid.RectilinearGrid` (random increasing edges, a point in each cell)."""
    from hypothesis import strategies as st


    @st.composite
    def lattice(draw):
        k = draw(st.integers(1, 3)) if n is None else n
        npts = [draw(st.integers(1, max_points)) for _ in range(k)]
        if draw(st.booleans()):
            first = np.array([draw(st.floats(-3, 3)) for _ in range(k)])
            eta = np.array([draw(st.floats(0.05, 1.0)) for _ in range(k)])
            return UniformGrid(first, eta, np.array(npts))
        pts, edges = [], []
        for m in npts:
            e = np.cumsum([draw(st.floats(-3, 3))] + [draw(st.floats(0.05, 1.0))
                                                      for _ in range(m)])
            t = np.array([draw(st.floats(0.0, 0.95)) for _ in range(m)])  # off the upper edge
            edges.append(e)
            pts.append(e[:-1] + (e[1:] - e[:-1]) * t)
        return RectilinearGrid(tuple(pts), tuple(edges))
    return lattice()


def quantizer_params(n=None):
    """(step, M): a step per coordinate and a number of levels, for ``Q(step, M)``."""
    from hypothesis import strategies as st

    @st.composite
    def params(draw):
        k = draw(st.integers(1, 3)) if n is None else n
        return (np.array([draw(st.floats(0.01, 2.0)) for _ in range(k)]),
                draw(st.integers(2, 30)))
    return params()


def small_systems(max_states=3, max_inputs=2):
    """A :class:`~dqverify.systems.control.ControlSystem`: x_k' = a_k x_k + b_k sin(x_{k+1}) +
    c_k tanh(x_{k-1}) x_k + u_(k mod m), coefficients drawn (smooth, with cross terms)."""
    import casadi as ca
    from hypothesis import strategies as st

    @st.composite
    def system(draw):
        n = draw(st.integers(1, max_states))
        m = draw(st.integers(1, max_inputs))
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", m)
        env = {f"x{k}": x[k] for k in range(n)} | {f"u{k}": u[k] for k in range(m)}
        rows = []
        for k in range(n):
            a, b, c = (draw(st.floats(-1.5, 1.5)) for _ in range(3))
            text = (f"{a!r}*x{k} + {b!r}*sin(x{(k + 1) % n}) + {c!r}*tanh(x{(k - 1) % n})*x{k}"
                    f" + u{k % m}")
            rows.append(parse_expression(text, env))
        return ControlSystem(x, u, ca.vertcat(*rows), tuple(f"x{k}" for k in range(n)),
                             tuple(f"u{k}" for k in range(m)))
    return system()


def small_games(max_cells=6, max_inputs=2):
    """A small abstraction (at most ``max_cells`` cells, 1–2 dimensions, boxes at most 2 wide,
    some dimensions periodic, some pairs disabled, some cells excluded) with masks for
    ``ATOMS``: :func:`box_games` at that size, so it is drawn from hypothesis primitives and a
    failure shrinks."""
    return box_games(max_cells=max_cells, max_inputs=max_inputs, max_dims=2, max_width=2)


class DynamicsContract:
    """Conformance tests of a ``dqverify.dynamics`` plugin: subclass it and set ``plugin``.

    The plugin must load through its entry point, declare identifier names, and give one
    casadi expression per state, depending only on the states and inputs, finite at random
    points, whose compiled kernel equals casadi's evaluation.
    """

    plugin: str = ""

    def _load(self):
        return load("dqverify.dynamics", self.plugin)

    def _system(self):
        import casadi as ca

        plug = self._load()
        x = ca.SX.sym("x", len(plug.states))
        u = ca.SX.sym("u", len(plug.inputs))
        out = plug.rhs(x, u, dict(plug.parameters))
        f = ca.vertcat(*[ca.SX(e) for e in out]) if isinstance(out, (list, tuple)) else ca.SX(out)
        return ControlSystem(x, u, f, tuple(plug.states), tuple(plug.inputs),
                             dict(plug.parameters))

    def test_loads_and_declares_names(self):
        plug = self._load()
        assert len(plug.states) >= 1 and len(plug.inputs) >= 1, "declare states and inputs"
        for name in list(plug.states) + list(plug.inputs) + list(plug.parameters):
            assert name.isidentifier(), f"{name!r} is not an identifier"
        for k, v in plug.parameters.items():
            assert isinstance(v, (int, float)), f"parameter {k!r} must have a numeric default"

    def test_rhs_shape_and_symbols(self):
        s = self._system()  # ControlSystem checks the shape and the free symbols
        assert s.f.shape == (s.n, 1)

    def test_finite_and_kernel_equals_casadi(self):
        s = self._system()
        rng = np.random.default_rng(0)
        X = rng.uniform(-1, 1, (64, s.n))
        U = rng.uniform(-1, 1, (64, s.m))
        ref = s.evaluate(X, U)
        assert np.all(np.isfinite(ref)), "f must be finite on [-1, 1]^n x [-1, 1]^m"
        got = compile_kernels(s).rhs(X, U)
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-12), "compiled f differs from casadi"


class QuantizerContract:
    """Conformance tests of a ``dqverify.quantizers`` plugin (a class Q(step, M, **params)).

    Set ``plugin`` and optionally ``params``; the instance must satisfy conditions (i)-(iii)
    of Section IV-A, and the zoomed quantizer's error must stay within its bound.
    """

    plugin: str = ""
    params: dict = {}

    def _make(self):
        return load("dqverify.quantizers", self.plugin)(np.array([0.2, 0.5]), 8, **self.params)

    def test_conditions(self):
        check_conditions(self._make())

    def test_cells_match_the_quantizer(self):
        """With ``edges(l)``: q maps the inside of each cell to the cell's level, and every
        level lies in its cell (what the abstraction's lattices rely on)."""
        q = self._make()
        if not hasattr(q, "edges"):
            return
        n = len(np.atleast_1d(q.range))
        for l in range(n):
            v, e = np.asarray(q.levels(l), float), np.asarray(q.edges(l), float)
            assert len(e) == len(v) + 1, "edges(l) must have len(levels(l)) + 1 entries"
            assert np.all(np.diff(e) > 0) and np.all(np.diff(v) > 0), \
                "levels(l) and edges(l) must increase"
            assert np.all((e[:-1] <= v) & (v <= e[1:])), "each level must lie in its cell"
            mid = np.linspace(0.05, 0.95, 7)
            Zl = (e[:-1, None] + (e[1:] - e[:-1])[:, None] * mid[None]).ravel()
            Z = np.zeros((len(Zl), n))
            Z[:, l] = Zl
            got = np.asarray(q(Z))[:, l]
            assert np.allclose(got, np.repeat(v, len(mid))), \
                f"q does not map the inside of coordinate {l}'s cells to their levels"

    def test_zoom_error_bound(self):
        q = self._make()
        for mu in (0.5, 1.0, 3.0):
            Z = ZoomQuantizer(q, mu)
            rng = np.random.default_rng(1)
            X = rng.uniform(-1, 1, (256, 2)) * np.asarray(q.range) * mu
            assert np.all(np.abs(Z(X) - X) <= np.asarray(q.error) * mu * (1 + 1e-9))


class ChooserContract:
    """Conformance tests of a ``dqverify.choosers`` plugin: set ``plugin`` and ``spec`` (a
    dynamic spec file the chooser is tried on). The regions must chain by the rules of
    Section IV-B: each exit point lies in the current region and in the next one's
    ω-contraction, consecutive regions intersect, and their lattices cover them."""

    plugin: str = ""
    spec = None

    def _regions(self):
        p = load_spec(self.spec)
        ch = load("dqverify.choosers", self.plugin).from_spec(p)
        regs = ch.choose(guide_path(p), [p.sets[n] for n in p.exclude])
        return p, ch, regs

    def test_regions_chain(self):
        p, ch, regs = self._regions()
        assert len(regs) >= 1
        if hasattr(ch, "exits") and len(regs) > 1:
            check_chain(regs, ch.exits, p.dynamic.omega)

    def test_lattices_cover_regions(self):
        p, _, regs = self._regions()
        rng = np.random.default_rng(0)
        for r in regs[:50]:
            g = region_lattice(r, p.dynamic.Lambda)
            X = r.lo + rng.random((64, len(r.lo))) * (r.hi - r.lo)
            assert np.all(g.locate(X) >= 0)


def box_games(max_cells=300, max_inputs=3, max_dims=3, max_width=4):
    """A :class:`~dqverify.abstractions.uniform.TransitionBoxes` with atom masks, drawn from
    hypothesis primitives (no seed inside: every box, mask and flag shrinks).

    Grids of 1 to ``max_dims`` dimensions and at most ``max_cells`` cells, each dimension
    periodic or not; per pair a lower corner and widths up to ``max_width`` (clipped at a
    non-periodic edge, never wider than a periodic dimension), about a sixth of the pairs
    disabled, some cells excluded (no pair at all); masks for the atoms of ``ATOMS``.
    Returns ``(boxes, masks)``.
    """
    from hypothesis import event
    from hypothesis import strategies as st


    @st.composite
    def game(draw):
        n = draw(st.integers(1, max_dims))
        npts = draw(st.lists(st.integers(1, 12), min_size=n, max_size=n))
        while int(np.prod(npts)) > max_cells:
            k = int(np.argmax(npts))
            npts[k] -= 1
        per = tuple(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        g = UniformGrid(np.zeros(n), np.ones(n), np.array(npts), per)
        N = g.size
        M = draw(st.integers(1, max_inputs))
        P = N * M
        lo = np.empty((P, n), np.int16)
        hi = np.empty((P, n), np.int16)
        for k in range(n):
            a = np.array(draw(st.lists(st.integers(0, npts[k] - 1), min_size=P, max_size=P)))
            w = np.array(draw(st.lists(st.integers(0, max_width - 1), min_size=P, max_size=P)))
            lo[:, k] = a
            if per[k]:
                hi[:, k] = a + np.minimum(w, npts[k] - 1)
            else:
                hi[:, k] = np.minimum(a + w, npts[k] - 1)
        off = np.array(draw(st.lists(st.integers(0, 5), min_size=P, max_size=P))) == 0
        lo[off, 0] = -1
        excluded = np.array(draw(st.lists(st.integers(0, 9), min_size=N, max_size=N))) == 0
        lo[np.repeat(excluded, M), 0] = -1
        tb = TransitionBoxes(g, np.arange(M, dtype=float)[:, None], lo, hi, excluded)
        masks = {name: np.array(draw(st.lists(st.booleans(), min_size=N, max_size=N)))
                 for name in ATOMS}
        event(f"dims {n}, periodic {sum(per)}")
        event(f"cells {'<10' if N < 10 else '<50' if N < 50 else '<150' if N < 150 else '150+'}")
        event(f"inputs {M}")
        return tb, masks

    return game()
