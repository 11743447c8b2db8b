"""Compiled kernels equal casadi's own evaluation."""
import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.systems.expr import FUNCTIONS, parse_expression
from dqverify.systems.kernels import compile_kernels
from dqverify.systems.control import ControlSystem


def _rand_rows(rng, lo, hi, P):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + rng.random((P, len(lo))) * (hi - lo)


@pytest.mark.parametrize("which", ["vehicle", "dcdc"])
def test_post_equals_casadi(which, vehicle_problem, dcdc_problem):
    p = vehicle_problem if which == "vehicle" else dcdc_problem
    k = compile_kernels(p.system, p.growth_kind, p.growth_fn)
    rng = np.random.default_rng(1)
    X = _rand_rows(rng, p.state_lower, p.state_upper, 2000)
    U = _rand_rows(rng, p.input_lower, p.input_upper, 2000)
    if which == "dcdc":
        U = np.round(U)  # the modes 1 and 2
    Y = k.post(X, U, p.tau, p.substeps)
    F = p.system.post_function(p.tau, p.substeps).map(len(X))
    Yc = np.asarray(F(X.T, U.T)).T
    assert np.max(np.abs(Y - Yc)) <= 1e-12
    R0 = p.state_eta / 2
    R = k.radius(R0, X, U, p.tau, p.substeps)
    from dqverify.systems.kernels import Kernels
    Rc = Kernels(p.system, p.growth_kind, "casadi", None, p.growth_fn).radius(R0, X, U, p.tau,
                                                                             p.substeps)
    assert np.max(np.abs(R - Rc)) <= 1e-12


def test_casadi_backend_matches(vehicle_problem, monkeypatch):
    p = vehicle_problem
    monkeypatch.setenv("DQVERIFY_KERNELS", "casadi")
    kc = compile_kernels(p.system, p.growth_kind, p.growth_fn)
    assert kc.backend == "casadi"
    monkeypatch.delenv("DQVERIFY_KERNELS")
    kn = compile_kernels(p.system, p.growth_kind, p.growth_fn)
    X = np.array([[1.0, 2.0, 0.3], [5.0, 5.0, -2.0]])
    U = np.array([[0.6, -0.3], [-0.9, 0.9]])
    assert np.allclose(kc.post(X, U, 0.3, 10), kn.post(X, U, 0.3, 10), atol=1e-12, rtol=0)


# every function of the expression language, every arithmetic operator and comparison: the
# generated numba code must compute what casadi computes, domain errors (NaN, ±inf) included
_FUNS = sorted(name for name, (arity, _) in FUNCTIONS.items() if arity == 1)
_FUNS2 = sorted(name for name, (arity, _) in FUNCTIONS.items() if arity == 2)
_OPS = ["+", "-", "*", "/", "^"]
_CMPS = ["<", "<=", ">", ">=", "==", "!="]


@st.composite
def small_expressions(draw, depth=3):
    if depth == 0 or draw(st.booleans()):
        return draw(st.sampled_from(["x0", "x1", "u0", "0.5", "2", "-1.25", "0"]))
    kind = draw(st.sampled_from(["bin", "fun", "fun2", "ifelse"]))
    a = draw(small_expressions(depth=depth - 1))
    if kind == "fun":
        return f"{draw(st.sampled_from(_FUNS))}({a})"
    b = draw(small_expressions(depth=depth - 1))
    if kind == "fun2":
        return f"{draw(st.sampled_from(_FUNS2))}({a}, {b})"
    if kind == "ifelse":
        return f"if_else({a} {draw(st.sampled_from(_CMPS))} {b}, {a}, {b})"
    return f"({a} {draw(st.sampled_from(_OPS))} {b})"


@given(small_expressions(), small_expressions())
@settings(deadline=None)  # the profile's examples (dev 40, ci 60): each one compiles a kernel
def test_generated_kernel_equals_casadi(e0, e1):
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    env = {"x0": x[0], "x1": x[1], "u0": u[0]}
    f = ca.vertcat(parse_expression(e0, env), parse_expression(e1, env))
    s = ControlSystem(x, u, f, ("x0", "x1"), ("u0",))
    k = compile_kernels(s)
    rng = np.random.default_rng(0)
    X = np.vstack([rng.uniform(-1, 1, (50, 2)), [[0, 0], [1, -1], [-1, 1], [0.5, 0]]])
    U = np.vstack([rng.uniform(-1, 1, (50, 1)), [[0], [1], [-1], [0]]])  # zeros, ±1: domain edges
    with np.errstate(all="ignore"):
        Y = k.rhs(X, U)
    Yc = s.evaluate(X, U)
    finite = np.isfinite(Yc)
    assert np.array_equal(finite, np.isfinite(Y)), (e0, e1)
    assert np.array_equal(np.isnan(Yc), np.isnan(Y)), (e0, e1)
    assert np.array_equal(Y[np.isinf(Yc)], Yc[np.isinf(Yc)]), (e0, e1)  # the same infinities
    assert np.allclose(Y[finite], Yc[finite], rtol=1e-12, atol=1e-12), (e0, e1)


@pytest.mark.parametrize("expr", ["max(acos((x0 + x0)), x0)", "max(x0, acos((x0 + x0)))",
                                  "min(log(x1), x0)", "min(x0, log(x1))",
                                  "min(log(x0), log(x1))"])
def test_min_max_ignore_a_nan_operand_as_casadi(expr):
    """casadi's fmin/fmax are C's (a NaN operand is ignored); the generated kernel must agree,
    in either argument position (Python's min/max keep a NaN only in first place). Found by
    test_generated_kernel_equals_casadi: max(acos(2 x0), x0)."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    env = {"x0": x[0], "x1": x[1], "u0": u[0]}
    s = ControlSystem(x, u, ca.vertcat(parse_expression(expr, env), x[0]), ("x0", "x1"),
                      ("u0",))
    X = np.random.default_rng(1).uniform(-1, 1, (64, 2))
    U = np.zeros((64, 1))
    with np.errstate(all="ignore"):
        Y = compile_kernels(s).rhs(X, U)
    Yc = s.evaluate(X, U)
    assert np.array_equal(np.isnan(Y), np.isnan(Yc))
    ok = np.isfinite(Yc)
    assert np.allclose(Y[ok], Yc[ok], rtol=1e-12, atol=1e-12)


def test_disabled_rows_do_not_depend_on_old_memory(dcdc_problem, monkeypatch):
    """The successor boxes are written into np.empty arrays: every entry of a disabled pair's
    row is written too (lo = [flag, 0, ...], hi = 0), so the arrays are the same whatever the
    memory held before. Shown with np.empty poisoned (found when a session fixture's boxes
    differed from a rebuild after an earlier run had dirtied the heap)."""
    import dqverify.symbolic as sy
    import dqverify.abstractions.uniform as uniform
    from dqverify.abstractions.grid import UniformGrid
    p = dcdc_problem
    grid = UniformGrid.scots(p.state_lower, p.state_upper, p.state_eta * 8, p.periodic)
    inputs = sy.input_lattice(p)
    kern = sy.problem_kernels(p, {})
    clean, _, _ = sy.uniform_abstraction(p, grid, inputs, kern)
    real_empty = np.empty

    def poisoned(shape, dtype=float, **kw):
        a = real_empty(shape, dtype=dtype, **kw)
        a.fill(77)
        return a
    monkeypatch.setattr(uniform.np, "empty", poisoned)  # numpy's, for the call below
    dirty, _, _ = sy.uniform_abstraction(p, grid, inputs, kern)
    off = clean.lo[:, 0] < 0
    assert off.any() and (~off).any()
    assert np.array_equal(clean.lo, dirty.lo) and np.array_equal(clean.hi, dirty.hi)
    assert not dirty.lo[off, 1:].any() and not dirty.hi[off].any()
