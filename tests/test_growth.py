"""Growth bounds are sound: sampled points of a cell land in its successor cells."""
import casadi as ca
import numpy as np
from hypothesis import given, settings, strategies as st

from dqverify.abstractions.uniform import GrowthSpec, build_uniform
from dqverify.abstractions.grid import UniformGrid
from dqverify.systems.growth import auto_growth_table, expm
from dqverify.systems.interval import interval_eval
from dqverify.systems.kernels import compile_kernels
from dqverify.pipeline import input_lattice


def _fine_post(kern, X, U, tau):
    return kern.post(X, U, tau, 400)  # 40x finer than the abstraction's RK4


def _check_cells(problem, kind, n_cells, rng, small_grid=None):
    grid = small_grid or UniformGrid.scots(problem.state_lower, problem.state_upper,
                                           problem.state_eta)
    inputs = input_lattice(problem)
    kern = compile_kernels(problem.system, problem.growth_kind, problem.growth_fn)
    table = None
    if kind == "auto":
        z = grid.eta / 1e10
        table = auto_growth_table(problem.system, grid.first, grid.last, inputs, problem.tau,
                                  grid.eta / 2 + z)
    growth = GrowthSpec(kind, problem.growth_depends_on_state)
    tb = build_uniform(problem.system, kern, grid, inputs, problem.tau, problem.substeps, growth,
                       auto_table=table)
    en = tb.enabled()
    cells = rng.choice(grid.size, size=n_cells, replace=False)
    checked = 0
    for i in cells:
        for j in np.flatnonzero(en[i])[:6]:
            c = grid.centres([i])[0]
            pts = c + (rng.random((64, grid.n)) - 0.5) * grid.eta
            pts[:2 ** min(grid.n, 6)] = c + 0.5 * grid.eta * np.array(
                np.meshgrid(*[[-1, 1]] * grid.n, indexing="ij")).reshape(grid.n, -1).T[:64]
            Y = _fine_post(kern, pts, np.repeat(inputs[j][None], len(pts), 0), problem.tau)
            coords = np.floor((Y - grid.first + grid.eta / 2) / grid.eta).astype(int)
            lo = tb.lo[i * len(inputs) + j]
            hi = tb.hi[i * len(inputs) + j]
            assert np.all(coords >= lo) and np.all(coords <= hi), (i, j)
            checked += 1
    assert checked > 0
    return tb


def test_vehicle_scots_bound_sound(vehicle_problem):
    _check_cells(vehicle_problem, "map", 40, np.random.default_rng(3))


def test_dcdc_scots_bound_sound(dcdc_problem):
    _check_cells(dcdc_problem, "ode", 60, np.random.default_rng(4))


def test_dcdc_auto_bound_sound_and_close(dcdc_problem):
    p = dcdc_problem
    _check_cells(p, "auto", 60, np.random.default_rng(5))
    # f is linear per mode: the automatic Metzler bound is SCOTS's hand-written one
    g = UniformGrid.scots(p.state_lower, p.state_upper, p.state_eta)
    U = input_lattice(p)
    r0 = g.eta / 2 + g.eta / 1e10
    auto = auto_growth_table(p.system, g.first, g.last, U, p.tau, r0)
    hand = compile_kernels(p.system, p.growth_kind, p.growth_fn).radius(
        r0, np.zeros((len(U), 2)), U, p.tau, p.substeps)
    assert np.all(auto >= hand * (1 - 1e-9))
    assert np.allclose(auto, hand, rtol=1e-6)


def test_vehicle_auto_bound_sound(vehicle_problem):
    _check_cells(vehicle_problem, "auto", 30, np.random.default_rng(6))


def test_expm_matches_series():
    A = np.array([[-0.3, 0.2], [0.5, -1.0]])
    E = expm(A)
    S = np.eye(2)
    T = np.eye(2)
    for k in range(1, 60):
        T = T @ A / k
        S = S + T
    assert np.allclose(E, S, rtol=1e-13, atol=1e-15)


_OPS = ["+", "-", "*", "/"]
_FUNS = ["sin", "cos", "tan", "atan", "exp", "sqrt", "tanh", "abs"]


@st.composite
def expr_tree(draw, depth=3):
    x = ca.SX.sym("x", 2)
    return x, draw(_tree(x, depth))


def _tree(x, depth):
    leaf = st.sampled_from([x[0], x[1], ca.SX(0.5), ca.SX(-2.0), ca.SX(3.0)])
    if depth == 0:
        return leaf

    @st.composite
    def node(draw):
        k = draw(st.integers(0, 2))
        if k == 0:
            return draw(leaf)
        a = draw(_tree(x, depth - 1))
        if k == 1:
            f = draw(st.sampled_from(_FUNS))
            return {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "atan": ca.atan,
                    "exp": ca.exp, "sqrt": lambda v: ca.sqrt(ca.fabs(v)), "tanh": ca.tanh,
                    "abs": ca.fabs}[f](a)
        b = draw(_tree(x, depth - 1))
        op = draw(st.sampled_from(_OPS))
        return {"+": a + b, "-": a - b, "*": a * b, "/": a / b}[op]
    return node()


@given(expr_tree(), st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 2), st.floats(0, 2))
@settings(max_examples=80, deadline=None)
def test_interval_encloses_point_values(xe, a, b, wa, wb):
    x, e = xe
    f = ca.Function("f", [x], [e])
    lo = np.array([[a, b]])
    hi = np.array([[a + wa, b + wb]])
    enc = interval_eval(f, [(lo, hi)])[0]
    rng = np.random.default_rng(0)
    pts = lo + rng.random((200, 2)) * (hi - lo)
    pts = np.vstack([pts, lo, hi])
    with np.errstate(all="ignore"):
        vals = np.asarray(f.map(len(pts))(pts.T)).ravel()
    ok = np.isfinite(vals)
    assert np.all(vals[ok] >= enc.lo[0, 0]) and np.all(vals[ok] <= enc.hi[0, 0])
