"""Contraction certificates found where they exist (counterexample-guided search, κ backed off
to what the interval proof establishes), user metrics, and the weighted ∞-norm.

Random contracting systems with a known lower bound κ* of their rate: f = −a∘x + C g(x) + b u
with g ∈ {sin, cos, tanh} entrywise (|g'| ≤ 1), a_i > |C_ii| + Σ_{j≠i} (|C_ij| + |C_ji|)/2, so
that with P = I the symmetric part of the Jacobian has Gershgorin rows ≤ −κ*; optionally in
scaled coordinates z = S⁻¹x (then P = S² gives the same κ*). Every such system must be proven
with κ ≥ 0.95 κ* within the default budget; systems with an undamped oscillator block must be
refused with a counterexample.
"""

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from dqverify.stability.lyapunov import (Quadratic, WeightedInf, best_rate, certify,
                                         perron_weights)
from dqverify.systems.control import ControlSystem

G = [ca.sin, ca.cos, ca.tanh]


def contracting(seed, n, scaled):
    rng = np.random.default_rng(seed)
    C = rng.uniform(-1, 1, (n, n)) * rng.choice([0.0, 1.0], size=(n, n), p=[0.2, 0.8])
    margin = rng.uniform(0.2, 1.0, n)
    a = np.abs(np.diag(C)) + (np.abs(C).sum(0) + np.abs(C).sum(1) - 2 * np.abs(np.diag(C))) / 2 \
        + margin
    kstar = float(min(a[i] - abs(C[i, i]) - sum((abs(C[i, j]) + abs(C[j, i])) / 2
                                                 for j in range(n) if j != i) for i in range(n)))
    S = np.diag(rng.uniform(0.3, 3.0, n)) if scaled else np.eye(n)
    z = ca.SX.sym("z", n)
    u = ca.SX.sym("u", 1)
    x = ca.mtimes(ca.DM(S), z)
    b = rng.uniform(-1, 1, n)
    f = []
    for i in range(n):
        e = -a[i] * x[i] + b[i] * u[0]
        for j in range(n):
            if C[i, j]:
                e = e + C[i, j] * G[int(rng.integers(0, 3))](x[j])
        f.append(e)
    fz = ca.mtimes(ca.DM(np.linalg.inv(S)), ca.vertcat(*f))
    sysm = ControlSystem(z, u, fz, tuple(f"z{i}" for i in range(n)), ("u",))
    half = 2.0 / np.diag(S)
    return sysm, -half, half, kstar


def _check(seed, n, scaled):
    s, lo, hi, kstar = contracting(seed, n, scaled)
    cert = certify(s, lo, hi, [[-1.0], [0.0], [1.0]])
    assert cert.proven, cert.reason
    assert cert.kappa >= 0.95 * kstar, (cert.kappa, kstar, cert.metric)
    assert cert.sampled_kappa >= cert.kappa - 1e-9
    return cert


@pytest.mark.parametrize("seed,n,scaled", [(1, 2, False), (2, 3, False), (3, 2, True),
                                           (4, 3, True)])
def test_contracting_systems_are_proven(seed, n, scaled):
    _check(seed, n, scaled)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 31 - 1), st.sampled_from([2, 3]), st.booleans())
def test_contracting_systems_are_proven_many(seed, n, scaled):
    _check(seed, n, scaled)


def oscillating(seed, n):
    """An undamped oscillator block (x0, x1) with contracting rest: never contracting."""
    rng = np.random.default_rng(seed)
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", 1)
    w = rng.uniform(0.5, 2.0)
    f = [w * x[1], -w * x[0] + 0.1 * ca.sin(x[n - 1]) * (n > 2)]
    for i in range(2, n):
        f.append(-rng.uniform(1, 2) * x[i] + 0.3 * ca.tanh(x[0]) + u[0])
    return ControlSystem(x, u, ca.vertcat(*f), tuple(f"x{i}" for i in range(n)), ("u",))


@pytest.mark.parametrize("seed,n", [(0, 2), (1, 3)])
def test_oscillators_are_refused_with_a_counterexample(seed, n):
    s = oscillating(seed, n)
    cert = certify(s, -np.ones(n), np.ones(n), [[0.0]])
    assert not cert.proven
    assert cert.counterexample is not None and cert.counterexample["measure"] >= 0
    assert "no contraction" in cert.reason


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.sampled_from([2, 3]))
def test_oscillators_are_refused_many(seed, n):
    test_oscillators_are_refused_with_a_counterexample(seed, n)


def test_user_metric_is_checked_not_trusted():
    s, lo, hi, kstar = contracting(5, 2, False)
    ok = certify(s, lo, hi, [[0.0]], P=np.eye(2), kappa=0.9 * kstar)
    assert ok.proven and ok.kappa == pytest.approx(0.9 * kstar) and ok.source == "user"
    too_much = certify(s, lo, hi, [[0.0]], P=np.eye(2), kappa=10 * kstar)
    assert not too_much.proven and "not proven" in too_much.reason
    assert too_much.counterexample is not None  # a point where 10 κ* fails
    free = certify(s, lo, hi, [[0.0]], P=np.eye(2))  # no rate given: the best provable one
    assert free.proven and free.kappa >= 0.95 * kstar and free.metric == "quadratic"


def test_weighted_infinity_norm():
    """A one-way coupled cascade: certified in a weighted ∞-norm with Perron weights."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    f = ca.vertcat(-x[0] + 4 * ca.tanh(x[1]) + u[0], -2 * x[1] + 0.1 * ca.sin(x[0]))
    s = ControlSystem(x, u, f, ("a", "b"), ("u",))
    cert = certify(s, [-2, -2], [2, 2], [[0.0]], metric="weighted_inf")
    assert cert.proven and cert.metric == "weighted_inf" and cert.kappa > 0.5
    assert cert.weights is not None and cert.gain >= np.sqrt(2)
    d = cert.weights
    # the proof's bound really bounds the measure at sampled points
    m = WeightedInf(d)
    J = np.array([[[-1.0, 4.0], [0.1, -2.0]], [[-1.0, 0.0], [-0.1, -2.0]]])
    assert np.all(m.point(J) <= m.bound(J - 1e-12, J + 1e-12))
    both = certify(s, [-2, -2], [2, 2], [[0.0]])  # auto: the better metric is kept
    assert both.proven and both.kappa >= cert.kappa * 0.99 or both.metric == "quadratic"


def test_perron_weights_are_optimal_for_the_majorant():
    M = np.array([[[-3.0, 1.0, 0.5], [2.0, -4.0, 0.0], [0.0, 1.0, -2.0]]])
    d = perron_weights(M)
    lam = np.linalg.eigvals(np.array([[-3, 1, .5], [2, -4, 0], [0, 1, -2]])).real.max()
    assert WeightedInf(d).point(M)[0] == pytest.approx(lam, abs=1e-9)


def test_best_rate_is_monotone_in_the_budget():
    s, lo, hi, _ = contracting(7, 2, False)
    m = Quadratic(np.eye(2))
    small = best_rate(s, m, lo, hi, [[0.0]], max_boxes=50, tol=0.0)
    large = best_rate(s, m, lo, hi, [[0.0]], max_boxes=2000, tol=0.0)
    assert large["kappa"] >= small["kappa"] and large["kappa"] <= large["upper"] + 1e-12
