"""Discrete-time systems x⁺ = f(x, u) (``[system] time = "discrete"``, docs/spec-format.md).

The Gol–Lazar–Belta example is checked against its problem statement with an oracle that
shares no code with dqverify: the map x⁺ = [1 1; 0 1] x + [0.5; 1] u stepped in plain Python
from the trajectory's own states and inputs, the sets tested with comparisons.
"""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import dqverify as dq
from dqverify.cli import main

from conftest import SPECS

GLB = SPECS / "glb_discrete.toml"

#: the problem statement (Dionysos.jl's example): sets as [lo, hi] per coordinate
A_SET = [(-6.0, -5.0), (1.0, 2.0)]
B_SET = [(-5.0, -4.0), (-3.0, -2.0)]
T_SET = [(-0.5, 0.5), (-0.5, 0.5)]
O1 = [(-10.0, -5.0), (-10.0, -5.0)]
O2 = [(-5.0, 1.85), (-4.0, -3.0)]
X_BOX = [(-10.0, 1.85), (-10.0, 2.0)]


def _inside(x, box):
    return all(lo <= v <= hi for v, (lo, hi) in zip(x, box))


def _glb_map(x, u):
    return (x[0] + x[1] + 0.5 * u, x[1] + u)


def test_glb_discrete_verifies_and_its_trajectory_is_the_map(tmp_path):
    out = tmp_path / "o"
    assert main(["verify", str(GLB), "--out", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["time"] == "discrete" and rep["task"] == "automaton"
    assert rep["simulation"]["between_samples"]["substeps_per_period"] == 1
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    X = [(float(r["x1"]), float(r["x2"])) for r in rows]
    U = [float(r["u"]) for r in rows[:-1]]
    assert len(X) > 10
    for k, u in enumerate(U):  # every row is one step of the map from the previous one
        assert -2.0 <= u <= 2.0
        want = _glb_map(X[k], u)
        assert abs(want[0] - X[k + 1][0]) <= 1e-12 and abs(want[1] - X[k + 1][1]) <= 1e-12
    for x in X:
        assert _inside(x, X_BOX) and not _inside(x, O1) and not _inside(x, O2)
    first = next(i for i, x in enumerate(X) if _inside(x, A_SET) or _inside(x, B_SET))
    assert any(_inside(x, T_SET) for x in X[first:])  # (A | B), then T


def test_discrete_spec_errors(tmp_path):
    text = GLB.read_text()
    cases = [
        (text.replace('time = "discrete"', 'time = "hybrid"'), "[system.time]"),
        (text + "\n[sampling]\ntau = 1.0\nsubsteps = 4\n", "[sampling.substeps]"),
        (text.replace("max_steps = 200", "max_steps = 200\ncheck_points = 4"),
         "[simulation.check_points]"),
        (text.replace('kind = "auto"', 'kind = "ode"\n[growth_bound.expressions]\n'
                                       'r_x1 = "r_x1"'), "[growth_bound.kind]"),
    ]
    for body, key in cases:
        with pytest.raises(dq.InvalidSpec) as e:
            dq.problem_from_toml(body)
        assert key in str(e.value)
    cont = text.replace('time = "discrete"\n', "")  # an ODE needs its sampling period
    with pytest.raises(dq.InvalidSpec, match=r"\[sampling\] missing required key"):
        dq.problem_from_toml(cont)


def test_discrete_post_is_the_map_and_invariance_uses_f_minus_x():
    p = dq.load_spec(GLB)
    assert p.system.discrete and p.tau == 1.0 and p.substeps == 1
    # f − x = (x2 + u/2, u) depends on x2 only: the posts commute with shifts along x1
    assert p.system.translation_invariant_dims() == (0,)
    from dqverify.symbolic import problem_kernels
    k = problem_kernels(p, {})
    rng = np.random.default_rng(0)
    X = rng.uniform(-10, 2, (500, 2))
    U = rng.uniform(-2, 2, (500, 1))
    Y = k.post(X, U, p.tau, p.substeps)
    want = np.column_stack([X[:, 0] + X[:, 1] + 0.5 * U[:, 0], X[:, 1] + U[:, 0]])
    assert np.max(np.abs(Y - want)) <= 1e-12
    with pytest.raises(dq.DQVerifyError, match="no states between two steps"):
        k.trace(X[0], U[0], 1.0, 1, 4)


def test_map_growth_bound_is_abs_A_for_a_linear_map():
    """auto for x⁺ = A x + B u is r⁺ = |A| r (the exact box hull), up to the 1e-9 rounding."""
    from dqverify.systems.growth import auto_growth_affine
    p = dq.load_spec(GLB)
    Phi, g = auto_growth_affine(p.system, p.state_lower, p.state_upper,
                                np.array([[0.0], [1.5]]), p.tau, p.state_eta / 2)
    assert np.allclose(Phi, [[[1, 1], [0, 1]]] * 2, rtol=2e-9) and np.all(Phi >= [[1, 1], [0, 1]])
    assert not g.any()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_map_growth_bound_covers_a_nonlinear_map(seed):
    """x⁺ = (x1 + u1 cos x3, x2 + u1 sin x3, x3 + u2): every point of a cell lands in the box
    f(x̄, u) ± Φ r of the automatic bound (sampled, cells and inputs drawn by hypothesis)."""
    from dqverify.systems.growth import auto_growth_affine
    p = dq.load_spec(SPECS / "unicycle_discrete.toml")
    rng = np.random.default_rng(seed)
    r = p.state_eta / 2
    U = rng.uniform(-1, 1, (3, 2))
    Phi, g = auto_growth_affine(p.system, p.state_lower, p.state_upper, U, p.tau, r)
    c = rng.uniform(p.state_lower, p.state_upper)

    def f(x, u):
        return np.column_stack([x[:, 0] + u[0] * np.cos(x[:, 2]),
                                x[:, 1] + u[0] * np.sin(x[:, 2]), x[:, 2] + u[1]])
    for j, u in enumerate(U):
        pts = c + rng.uniform(-1, 1, (400, 3)) * r
        dev = np.abs(f(pts, u) - f(c[None], u))
        assert np.all(dev <= Phi[j] @ r + g[j] + 1e-12)


def test_build_problem_discrete():
    p = dq.build_problem(time="discrete", states=["x"], inputs=["u"],
                         dynamics={"x": "0.5*x + u"},
                         state_space={"lower": [-1], "upper": [1], "eta": [0.05]},
                         input_space={"lower": [-0.2], "upper": [0.2], "eta": [0.1]},
                         sets={"goal": [[[-0.1, 0.1]]]}, formula="F goal", initial=[0.9])
    sol = dq.solve(p)
    assert p.system.discrete and sol.verdict == "holds"
    xs = sol.trajectory.states[:, 0]
    us = sol.trajectory.inputs[:, 0]
    assert np.allclose(xs[1:], 0.5 * xs[:-1] + us, atol=1e-15)


CONTRACTING_MAP = """
name = "contracting_map"
[system]
time = "discrete"
states = ["x1", "x2"]
inputs = ["u"]
[system.dynamics]
x1 = "0.5*x1 + 0.1*sin(x2) + 0.2*u"
x2 = "0.6*x2 + 0.05*x1*x1 + 0.3*u"
[state_space]
lower = [-1.0, -1.0]
upper = [1.0, 1.0]
eta = [0.02, 0.02]
[input_space]
lower = [-1.0]
upper = [1.0]
eta = [0.5]
origin = "lower"
[sets.goal]
boxes = [[[0.3, 0.6], [0.3, 0.7]]]
[specification]
formula = "F goal"
initial = [-0.8, -0.8]
[abstraction]
semantics = "bisimulation"
[conditions]
epsilon = 0.1
eta0 = 0.02
"""


def test_map_certificate_and_bisimulation(tmp_path):
    """A contracting map: the certificate is the contraction of one step (κ = −ln ρ/τ, ρ the
    induced norm of the Jacobian), proven by interval enclosures; Theorem 1 holds and the
    bisimulation semantics verifies, its trajectory ε-related to the abstract states. The
    independent oracle: the spectral norm of J = [[0.5, 0.1 cos x2], [0.1 x1, 0.6]] over the
    box, by brute force on a fine grid, bounds ρ from below."""
    p = dq.problem_from_toml(CONTRACTING_MAP)
    res = dq.conditions(p)
    assert res.certificate.proven and res.bisimulation_certified
    rho = np.exp(-res.certificate.kappa * p.tau)
    worst = 0.0
    for a in np.linspace(-1, 1, 41):
        for b in np.linspace(-1, 1, 41):
            J = np.array([[0.5, 0.1 * np.cos(b)], [0.1 * a, 0.6]])
            worst = max(worst, np.linalg.norm(J, 2))
    assert worst <= rho <= worst * 1.01  # sound (at least the true worst), and tight
    spec = tmp_path / "m.toml"
    spec.write_text(CONTRACTING_MAP)
    out = tmp_path / "o"
    assert main(["verify", str(spec), "--out", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["semantics"] == "bisimulation" and rep["theorem1"]["holds"]
    assert rep["simulation"]["relation_max_distance"] <= 0.1


def test_sampled_check_refutes_a_false_map_rate():
    """The sampled re-check of a map certificate (its own formulas: Cholesky, singular values)
    refutes a rate larger than the map's contraction (the alarm shown to fire)."""
    from dqverify.checks.rate_check import sample_rate
    from dqverify.stability.lyapunov import Certificate
    p = dq.problem_from_toml(CONTRACTING_MAP)
    good = dq.conditions(p).certificate
    lo, hi = p.state_lower, p.state_upper
    U = np.array([[-1.0], [0.0], [1.0]])
    assert sample_rate(p.system, good, lo, hi, U, tau=p.tau)["holds"]
    bad = Certificate(good.P, good.kappa * 1.2, proven=True)
    chk = sample_rate(p.system, bad, lo, hi, U, tau=p.tau)
    assert not chk["holds"] and chk["counterexample"] is not None
    inf = Certificate(None, good.kappa * 1.5, proven=True, metric="weighted_inf",
                      weights=np.ones(2))
    assert not sample_rate(p.system, inf, lo, hi, U, tau=p.tau)["holds"]


def test_dionysos_unicycle_bound_misses_images_the_automatic_one_covers():
    """Dionysos's discrete unicycle example over-approximates a cell's image by
    f(x̄, u) ± (u1 r3, u1 r3, 0) (its growthbound_map). Two points of one cell (r = (0.05,
    0.05, 0.1)) map farther apart than that box; the automatic bound r⁺ = |J| r covers them."""
    from dqverify.systems.growth import auto_growth_affine

    def f(x, u):
        return np.array([x[0] + u[0] * np.cos(x[2]), x[1] + u[0] * np.sin(x[2]), x[2] + u[1]])
    r = np.array([0.05, 0.05, 0.1])
    u = np.array([0.8, 0.2])
    centre = np.array([0.0, 0.0, -np.pi / 2])
    corner = centre + np.array([0.05, 0.0, 0.1])
    dev = np.abs(f(corner, u) - f(centre, u))
    dionysos = np.array([u[0] * r[2], u[0] * r[2], 0.0])
    assert dev[0] > dionysos[0] and dev[2] > dionysos[2]  # outside its box
    p = dq.load_spec(SPECS / "unicycle_discrete.toml")
    Phi, g = auto_growth_affine(p.system, p.state_lower, p.state_upper, u[None], p.tau, r)
    assert np.all(dev <= Phi[0] @ r + g[0])


def test_translation_shortcut_is_exact_for_a_map():
    """The posts of a map computed once per class of cells (along the coordinates with
    ∂(f − x)/∂x_k ≡ 0) equal the posts of every cell computed one by one."""
    import dqverify.symbolic as sy
    from dqverify.abstractions.uniform import GrowthSpec, build_uniform
    p = dq.load_spec(GLB)
    g, U = p.state_grid(), sy.input_lattice(p)
    k = sy.problem_kernels(p, {})
    fast, _, _ = sy.uniform_abstraction(p, g, U, k)
    full = build_uniform(p.system, k, g, U, p.tau, p.substeps,
                         GrowthSpec(p.growth_kind, p.growth_depends_on_state),
                         excluded=fast.excluded, auto_table=sy.auto_table_of(p, g, U),
                         margin=sy.measurement_margin(p, g), use_invariance=False)
    assert np.array_equal(fast.lo, full.lo) and np.array_equal(fast.hi, full.hi)
    assert fast.n_transitions == full.n_transitions == 1060713


def test_a_map_that_jumps_in_the_state_is_refused():
    """casadi differentiates floor, sign and if_else as 0 (or branch by branch): the mean-value
    bound |J| r would miss the jump. Found by review: x⁺ = 0.5x + 1.5·[0.05 < x < 0.051]
    verified G safe although x = 0.0505 of the winning cell steps out of safe. Such a map is
    refused for the automatic bound, and gets no translation shortcut."""
    base = GLB.read_text()
    for expr, op in [('x1 + x2 + 0.5*u + 1.5*if_else(x1 > 0.05, 1, 0)', "if_else"),
                     ('x1 + x2 + 0.5*u - 10*floor(x1/4)', "floor"),
                     ('x1 + sign(x2) + 0.5*u', "sign")]:
        p = dq.problem_from_toml(base.replace('x1 = "x1 + x2 + 0.5*u"', f'x1 = "{expr}"'))
        assert op in p.system.jumps()
        assert p.system.translation_invariant_dims() == ()
        with pytest.raises(dq.InvalidSpec, match="jumps in the state through") as e:
            dq.solve(p, simulate=False)
        assert "[growth_bound]" in str(e.value)
    # a switch on the input is no jump in the state
    sw = dq.problem_from_toml(base.replace('x2 = "x2 + u"', 'x2 = "x2 + if_else(u > 0, u, 2*u)"'))
    assert sw.system.jumps() == []


@pytest.mark.e2e
def test_dionysos_unicycle_verifies_and_its_trajectory_is_the_map(tmp_path):
    """Dionysos's discrete unicycle with its published sets: the start reaches the target box
    while every state stays in X = {x1² − x2² ≤ 4, 4 x2² − x1² ≤ 16}; each row of
    trajectory.csv is one step of the published map from the previous row (the heading modulo
    2π), with an input in the published U = [−1, 1]²."""
    out = tmp_path / "o"
    assert main(["verify", str(SPECS / "unicycle_discrete.toml"), "--out", str(out), "-q"]) == 0
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    X = np.array([[float(r[k]) for k in ("x1", "x2", "x3")] for r in rows])
    U = np.array([[float(r["u1"]), float(r["u2"])] for r in rows[:-1]])
    assert np.all(np.abs(U) <= 1.0)
    for k, (a, b) in enumerate(U):
        x = X[k]
        want = np.array([x[0] + a * np.cos(x[2]), x[1] + a * np.sin(x[2]), x[2] + b])
        d = X[k + 1] - want
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        assert np.max(np.abs(d)) <= 1e-9, (k, d)
    assert np.all(X[:, 0] ** 2 - X[:, 1] ** 2 <= 4) and np.all(4 * X[:, 1] ** 2 - X[:, 0] ** 2 <= 16)
    goal = np.array([np.sqrt(32) / 3, np.sqrt(20) / 3])
    assert np.all(np.abs(X[-1, :2] - goal) <= 0.1)


def test_dynamic_abstraction_of_a_map(tmp_path):
    """The zoom quantizer's regions over a map: the patrol verifies, and every row of the
    trajectory is one step of x⁺ = x + 0.5 u that never enters the hole."""
    spec = Path(__file__).parent / "data" / "integrator_patrol_dynamic_discrete.toml"
    out = tmp_path / "o"
    assert main(["verify", str(spec), "--out", str(out), "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["abstraction"] == "dynamic" and rep["time"] == "discrete"
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    X = np.array([[float(r["p"]), float(r["q"])] for r in rows])
    U = np.array([[float(r["a"]), float(r["b"])] for r in rows[:-1]])
    assert np.allclose(X[1:], X[:-1] + 0.5 * U, atol=1e-12)
    hole = np.all((X >= 1.5) & (X <= 18.5), axis=1)
    assert not hole.any() and rep["visits"]["t1"] >= 2 and rep["visits"]["t2"] >= 2


def test_user_map_growth_bound_for_a_map():
    """kind = "map" gives r⁺ in closed form, as for SCOTS: |A| r written by hand gives the same
    abstraction as the automatic bound (which is |A| r up to its 1e-9 rounding)."""
    text = GLB.read_text().replace('[growth_bound]\nkind = "auto"', '[growth_bound]\nkind = "map"\n'
                                   '[growth_bound.expressions]\nr_x1 = "r_x1 + r_x2"\n'
                                   'r_x2 = "r_x2"')
    user = dq.solve(dq.problem_from_toml(text), simulate=False)
    auto = dq.solve(dq.load_spec(GLB), simulate=False)
    assert user.boxes.n_transitions == auto.boxes.n_transitions
    assert user.controller.domain_size == auto.controller.domain_size
    assert user.growth_check.escapes == 0
