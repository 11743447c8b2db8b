"""Interval Taylor enclosures of the flow (dqverify.systems.taylor) and their use as the
proven reference of the growth-bound sampling under ``post = "validated"`` (issue #26).

The oracle is mpmath's own Taylor-series ODE solver at 30 digits (``mpmath.odefun``), which
shares nothing with casadi or the interval arithmetic."""

import json

import mpmath
import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

import dqverify as dq
from dqverify.checks.growth_check import enclose_sample
from dqverify.cli import main
from dqverify.errors import EnclosureError
from dqverify.symbolic import input_lattice, problem_kernels, uniform_abstraction
from dqverify.systems.taylor import taylor_post

PENDULUM = """
name = "pendulum"
[system]
states = ["th", "w"]
inputs = ["u"]
[system.dynamics]
th = "w"
w = "-sin(th) - 0.3*w + u"
[sampling]
tau = 0.5
substeps = 5
[state_space]
lower = [-3, -3]
upper = [3, 3]
eta = [0.2, 0.2]
[input_space]
lower = [-1]
upper = [1]
eta = [0.5]
[growth_bound]
kind = "auto"
[sets.goal]
boxes = [[[-0.3, 0.3], [-0.3, 0.3]]]
[specification]
formula = "F goal"
initial = [2.0, 0.0]
"""


def _exact(rhs, x0, u, tau):
    """φ_τ(x0) by mpmath's Taylor-series solver at 30 digits."""
    with mpmath.workdps(30):
        sol = mpmath.odefun(lambda t, y: rhs(y, u), 0, [mpmath.mpf(float(v)) for v in x0])
        return [mpmath.mpf(v) for v in sol(mpmath.mpf(tau))]


def _pend(y, u):
    return [y[1], -mpmath.sin(y[0]) - mpmath.mpf("0.3") * y[1] + u]


@settings(max_examples=6, deadline=None, phases=[Phase.generate])  # the oracle is slow
@given(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0]))
def test_the_enclosure_holds_the_exact_flow(th, w, u):
    p = dq.problem_from_toml(PENDULUM)
    lo, hi, ok = taylor_post(p.system, [[th, w]], [[th, w]], [[u]], p.tau, p.substeps)
    assert ok[0]
    x = _exact(_pend, [th, w], mpmath.mpf(u), p.tau)
    for k in range(2):
        assert mpmath.mpf(lo[0, k]) <= x[k] <= mpmath.mpf(hi[0, k]), (k, lo, hi, x)
    assert np.all(hi - lo < 1e-4)  # h = 0.1, degree 4: a remainder of about 1e-7


def test_the_vehicle_enclosures_hold_the_exact_flow():
    """SCOTS's vehicle (atan, tan, cos, sin): random starts and inputs, each enclosure holds
    the 30-digit solution, and boxes of start points hold every start's flow."""
    p = dq.load_spec("specs/vehicle_reach_avoid.toml")
    rng = np.random.default_rng(3)
    X = rng.uniform(p.state_lower, p.state_upper, size=(4, 3))
    U = rng.uniform(p.input_lower, p.input_upper, size=(4, 2))
    lo, hi, ok = taylor_post(p.system, X, X, U, p.tau, p.substeps)
    assert ok.all()

    def rhs(y, u):
        a = mpmath.atan(mpmath.tan(u[1]) / 2)
        return [u[0] * mpmath.cos(a + y[2]) / mpmath.cos(a),
                u[0] * mpmath.sin(a + y[2]) / mpmath.cos(a), u[0] * mpmath.tan(u[1])]
    for r in range(4):
        x = _exact(rhs, X[r], [mpmath.mpf(float(v)) for v in U[r]], p.tau)
        assert all(mpmath.mpf(lo[r, k]) <= x[k] <= mpmath.mpf(hi[r, k]) for k in range(3))
    # a box of starts: its enclosure holds the enclosures of its corners
    blo, bhi, bok = taylor_post(p.system, X - 0.01, X + 0.01, U, p.tau, p.substeps)
    clo, chi, _ = taylor_post(p.system, X + 0.01, X + 0.01, U, p.tau, p.substeps)
    assert bok.all() and np.all(blo <= clo) and np.all(chi <= bhi)


def test_a_narrowed_enclosure_is_caught_by_the_oracle():
    """Fault injection: the Taylor remainder left out (one order too few kept, the rest
    dropped). On a step long enough for the remainder to matter the exact flow leaves the
    narrowed box, which the oracle sees; the full enclosure holds it."""
    import dqverify.systems.taylor as taylor
    p = dq.problem_from_toml(PENDULUM)
    x0, u = [2.0, 1.5], 1.0
    lo, hi, _ = taylor_post(p.system, [x0], [x0], [[u]], 1.0, 1, order=1)
    x = _exact(_pend, x0, mpmath.mpf(u), 1.0)
    assert all(mpmath.mpf(lo[0, k]) <= x[k] <= mpmath.mpf(hi[0, k]) for k in range(2))
    P, J, _ = taylor.taylor_functions(p.system, 1)
    mid = np.array(P(x0, [u], 1.0)).ravel()  # the polynomial alone, no remainder
    assert not all(abs(float(x[k]) - mid[k]) < 1e-9 for k in range(2))


def test_a_kink_is_refused():
    p = dq.problem_from_toml(PENDULUM.replace('w = "-sin(th) - 0.3*w + u"',
                                              'w = "-abs(th) - 0.3*w + u"'))
    with pytest.raises(EnclosureError, match="not smooth"):
        taylor_post(p.system, [[0.0, 0.0]], [[0.0, 0.0]], [[0.0]], p.tau, p.substeps)


def test_the_sampling_compares_with_proven_enclosures(tmp_path):
    """Under the default validated post the growth-bound check encloses the centres and
    corners of sampled pairs: no escape, the nominal posts within the bound; report.json
    carries the record and the summary says so."""
    f = tmp_path / "p.toml"
    f.write_text(PENDULUM)
    assert main(["verify", str(f), "--out", str(tmp_path / "o"), "-q"]) in (0, 1)
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    enc = rep["growth_check"]["enclosed"]
    assert enc["points"] == enc["enclosed"] > 0 and enc["escapes"] == 0
    assert max(enc["widest"]) < 1e-4
    assert max(enc["post_error"]) <= max(rep["post"]["error_bound"]) + 1e-9


def test_narrow_boxes_are_refuted_by_the_enclosures():
    """Fault injection: successor boxes shrunk to the nominal post's own cell (a growth bound
    of zero). The proven enclosures of the cells' corners leave them."""
    p = dq.problem_from_toml(PENDULUM)
    g, inputs = p.state_grid(), input_lattice(p)
    kern = problem_kernels(p, {})
    boxes, *_ = uniform_abstraction(p, g, inputs, kern, "refinement")
    ok = enclose_sample(p, g, inputs, kern, boxes)
    assert ok["escapes"] == 0

    class Shrunk:
        def rows_of(self, ids):
            lo, hi = boxes.rows_of(ids)
            lo, hi = np.array(lo), np.array(hi)
            mid = (lo + hi) // 2
            return np.where(lo >= 0, mid, lo), np.where(lo >= 0, mid, hi)
    bad = enclose_sample(p, g, inputs, kern, Shrunk())
    assert bad["escapes"] > 0 and bad["escape"]["enclosure"]
