"""Validated posts (issue #26, item 2): the proven bound on the RK4 error holds.

The bound of :func:`dqverify.systems.validated.rk4_error` is checked against integrations that
share no code with it: the compiled RK4 kernel with 2,000 steps per period (hypothesis, random
boxes, centres and inputs of a pendulum and of the bicycle vehicle, with a coarse RK4 so the
error is far above the rounding), and mpmath's arbitrary-precision Taylor integrator
(``mpmath.odefun``, 30 digits) for a few points. Spec handling: a non-smooth f is refused
under ``post = "validated"`` and falls back to ``"rk4"`` under the default.
"""

from __future__ import annotations

import json

import casadi as ca
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqverify.cli import main
from dqverify.systems.control import ControlSystem, symbols
from dqverify.systems.kernels import compile_kernels
from dqverify.systems.validated import rk4_error


def _pendulum():
    x, u, _ = symbols(["th", "om"], ["a"])
    return ControlSystem.from_rows(x, u, [x[1], -ca.sin(x[0]) - 0.3 * x[1] + u[0]],
                                   ["th", "om"], ["a"], {})


def _vehicle():
    x, u, _ = symbols(["x", "y", "th"], ["v", "s"])
    a = ca.atan(ca.tan(u[1]) / 2)
    return ControlSystem.from_rows(x, u, [u[0] * ca.cos(a + x[2]) / ca.cos(a),
                                          u[0] * ca.sin(a + x[2]) / ca.cos(a),
                                          u[0] * ca.tan(u[1])],
                                   ["x", "y", "th"], ["v", "s"], {})


SYSTEMS = {"pendulum": (_pendulum(), np.array([[-2.0, 2.0], [-2.0, 2.0]]),
                        np.array([[-1.0], [0.0], [1.0]])),
           "vehicle": (_vehicle(), np.array([[0.0, 10.0], [0.0, 10.0], [-3.4, 3.4]]),
                       np.array([[-1.0, -0.9], [1.0, 0.9], [0.6, 0.3]]))}
_KERN = {}


def _kern(name):
    if name not in _KERN:
        _KERN[name] = compile_kernels(SYSTEMS[name][0])
    return _KERN[name]


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(sorted(SYSTEMS)), data=st.data())
def test_rk4_error_bound_holds(name, data):
    """Random sub-boxes of centres, a coarse RK4 (1–3 steps of a period up to 0.4): at 200
    random centres and every input, the nominal post lies within the proven bound of a
    2,000-step integration (less 1e-12 for that one's own rounding)."""
    system, space, U = SYSTEMS[name]
    n = system.n
    a = np.array([data.draw(st.floats(lo, hi - 0.5)) for lo, hi in space])
    w = np.array([data.draw(st.floats(0.05, 1.0)) for _ in range(n)])
    lo, hi = a, np.minimum(a + w, space[:, 1])
    tau = data.draw(st.floats(0.1, 0.4))
    sub = data.draw(st.integers(1, 3))
    pe = rk4_error(system, lo, hi, U, tau, sub)
    rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 31)))
    X = lo + rng.random((200, n)) * (hi - lo)
    k = _kern(name)
    for j, u in enumerate(U):
        Uj = np.repeat(u[None], len(X), 0)
        err = np.abs(k.post(X, Uj, tau, sub) - k.post(X, Uj, tau, 2000))
        assert np.all(err <= pe.at_tau[j] + 1e-12), (name, j, err.max(0), pe.at_tau[j])
        assert np.all(pe.at_tau[j] <= pe.any_time[j] + 1e-300)


def _mp_flow(x0, u, tau):
    """The pendulum's flow at τ by mpmath's Taylor-series integrator, 30 digits."""
    with mpmath.workdps(30):
        f = mpmath.odefun(lambda t, y: [y[1], -mpmath.sin(y[0]) - mpmath.mpf("0.3") * y[1]
                                        + mpmath.mpf(u)], 0, [mpmath.mpf(x0[0]),
                                                              mpmath.mpf(x0[1])])
        return np.array([float(v) for v in f(mpmath.mpf(tau))])


def test_rk4_error_bound_against_mpmath():
    """Six points of the pendulum, four RK4 steps of a period 0.5: the exact flow (mpmath)
    lies within the bound of the nominal post. The bound is loose over a wide box (the interval
    extension of the fifth derivatives: about 10³ times the error here, docs/performance.md),
    and the test pins it within 5,000 times, so a bound that grows vacuous is caught."""
    system, _, U = SYSTEMS["pendulum"]
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    pe = rk4_error(system, lo, hi, U, 0.5, 4)
    k = _kern("pendulum")
    rng = np.random.default_rng(3)
    worst = np.zeros(2)
    for x0 in lo + rng.random((6, 2)) * (hi - lo):
        for j in (0, 2):
            y = k.post(x0[None], U[j][None], 0.5, 4)[0]
            err = np.abs(y - _mp_flow(x0, float(U[j][0]), 0.5))
            assert np.all(err <= pe.at_tau[j]), (x0, j, err, pe.at_tau[j])
            worst = np.maximum(worst, err / pe.at_tau[j])
    assert worst.max() > 1 / 5000, worst


SMOOTH = """
[system]
states = ["x"]
inputs = ["u"]
[system.dynamics]
x = "-x + u{extra}"
[sampling]
tau = 0.5
substeps = 2
[state_space]
lower = [-1.0]
upper = [1.0]
eta = [0.1]
[input_space]
lower = [-1.0]
upper = [1.0]
eta = [0.5]
[sets.goal]
boxes = [[[-0.2, 0.2]]]
[specification]
formula = "F goal"
initial = [0.8]
{abstraction}
"""


def _run(tmp_path, capsys, extra="", abstraction=""):
    spec = tmp_path / "s.toml"
    spec.write_text(SMOOTH.format(extra=extra, abstraction=abstraction))
    rc = main(["verify", str(spec), "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    rep = (json.loads((tmp_path / "o" / "report.json").read_text())
           if (tmp_path / "o" / "report.json").exists() else None)
    return rc, cap.out + cap.err, rep


def test_the_default_post_is_validated_and_says_so(tmp_path, capsys):
    rc, out, rep = _run(tmp_path, capsys)
    assert rc == 0, out[-2000:]
    assert rep["post"]["method"] == "validated" and rep["post"]["rule"].startswith("default")
    assert 0 < rep["post"]["error_bound"][0] < 1e-3
    assert "post: validated RK4" in out


@pytest.mark.parametrize("abstraction, rc_want, fragment", [
    ('[abstraction]\npost = "validated"', 2, "[abstraction.post]"),
    ("", 0, "fabs"),
])
def test_a_kinked_f_is_refused_or_falls_back(tmp_path, capsys, abstraction, rc_want, fragment):
    """f = −x + u + 0.01 |x| has a kink: "validated" asked for is bad input (exit 2, the key
    named); under the default the post is RK4 trusted, and the report says why."""
    rc, out, rep = _run(tmp_path, capsys, extra=" + 0.01*abs(x)", abstraction=abstraction)
    assert rc == rc_want, out[-2000:]
    if rc == 0:
        assert rep["post"]["method"] == "rk4" and fragment in rep["post"]["rule"]
        assert "post: RK4" in out
    else:
        assert fragment in out and "fabs" in out


def test_a_bad_post_value_is_named(tmp_path, capsys):
    rc, out, _ = _run(tmp_path, capsys, abstraction='[abstraction]\npost = "taylor"')
    assert rc == 2 and "[abstraction.post]" in out and "taylor" in out
