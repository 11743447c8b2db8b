"""The full-LTL example specs: verified, both closed-loop checks hold, and the real
trajectory does what the formula says on its finite prefix (checked here from the samples'
set memberships, not from the controller's automaton)."""

from pathlib import Path

import numpy as np
import pytest

import dqverify

SPECS = Path(__file__).resolve().parent.parent / "specs"


def _solve(name):
    sol = dqverify.solve(dqverify.load_spec(SPECS / f"{name}.toml"))
    assert sol.controller.kind == "automaton"
    assert sol.realizable and sol.certified, (sol.certificate, sol.closed_loop_check)
    assert sol.trajectory.ok, sol.trajectory.reason
    return sol


def _inside(sol, name):
    return sol.problem.sets[name].contains(sol.trajectory.states)


def test_ordering_visits_a_before_b():
    sol = _solve("integrator_ordering")
    a, b, block = (_inside(sol, s) for s in ("a", "b", "block"))
    assert a.any() and b.any() and not block.any()
    assert np.argmax(a) < np.argmax(b)  # the first a comes before the first b
    assert not b[:np.argmax(a)].any()


def test_response_with_a_start():
    sol = _solve("integrator_response")
    t1, t2, o = (_inside(sol, s) for s in ("t1", "t2", "o"))
    assert t1.any() and not o.any()
    first, last = np.argmax(t1), len(t1) - 1 - np.argmax(t1[::-1])
    assert t2[first:].any()
    # every t1 visit but possibly the run's last one is answered by a later t2
    served = [t2[k:].any() for k in np.flatnonzero(t1)]
    assert all(served[:-1]) or not len(served)
    assert last >= first


def test_avoid_until_recharge():
    sol = _solve("integrator_recharge")
    low, work, charge, o = (_inside(sol, s) for s in ("low", "work", "charge", "o"))
    assert low.any() and work.any() and charge.any() and not o.any()
    for k in np.flatnonzero(low):  # !work U charge from every low sample
        w = np.flatnonzero(work[k:])
        c = np.flatnonzero(charge[k:])
        if len(w):
            assert len(c) and c[0] < w[0], f"work at {k + w[0]} before charging after low at {k}"


@pytest.mark.slow
def test_vehicle_sequence():
    sol = _solve("vehicle_sequence")
    r1, m, r2 = (_inside(sol, s) for s in ("r1", "m", "r2"))
    i1 = np.argmax(r1)
    assert r1.any() and m[i1:].any()
    im = i1 + np.argmax(m[i1:])
    assert r2[im:].any()
