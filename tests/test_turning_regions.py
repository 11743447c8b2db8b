"""Regions that span the heading's whole period (Region.wrap) and open chains (guide
``closed = false``): the lattice wraps, the chooser keeps the window, the transition kernel
agrees with fine integration and with the independent growth-bound sampling, and a small
vehicle patrol whose first chain fails is repaired by the refinement loop and comes back
through the back handovers of an open chain."""
import numpy as np
import pytest

import dqverify as dq
from dqverify.abstractions.dynamic import region_lattice
from dqverify.abstractions.regions import EventChooser, Region, check_chain
from dqverify.cli import main
from dqverify.errors import InvalidRegion

from test_dynamic import _check_samples

PI = np.pi
LAM = np.array([0.2, 0.2, 2 * PI / 35])


def test_the_lattice_of_a_region_spanning_the_period_wraps():
    r = Region(np.array([0.0, 0.0, -PI]), np.array([1.0, 1.0, PI]), 1.0, 1.0, 0, wrap=2)
    g = region_lattice(r, LAM)
    assert g.npts[2] == 35 and g.periodic == (False, False, True)
    e = g.edges(2)
    assert np.isclose(e[0], -PI) and np.isclose(e[-1], PI)  # the cells tile one period
    for h in (-3.0, 0.1, 3.1):
        a, b = g.locate([[0.5, 0.5, h]])[0], g.locate([[0.5, 0.5, h + 2 * PI]])[0]
        assert a >= 0 and a == b
    assert r.contains([[0.5, 0.5, 17.0]])[0] and r.in_contraction([[0.5, 0.5, 17.0]], 0.1)[0]
    with pytest.raises(InvalidRegion, match="do not tile"):  # 0.2 rad cells do not tile 2π
        region_lattice(r, np.array([0.2, 0.2, 0.2]))
    half = Region(r.lo, r.hi, 0.5, 1.0, 0, wrap=2)  # a finer μ: twice the cells, still a period
    assert region_lattice(half, LAM).npts[2] == 70


def test_the_chooser_keeps_the_whole_period_whatever_mu():
    path = np.array([[0.5, 0.5], [4.0, 0.5], [4.0, 4.0]])
    ch = EventChooser(np.array([0.0, 0.0, -PI]), np.array([1.0, 1.0, PI]), 0.1, heading_dim=2,
                      omega_out=1.2, step=0.02)
    regs = ch.choose(path)
    assert len(regs) > 4
    assert all(r.wrap == 2 for r in regs)
    assert all(np.isclose(r.lo[2], -PI) and np.isclose(r.hi[2], PI) for r in regs)
    assert regs[-1].mu > regs[0].mu  # the positions scale with μ, the heading window does not
    check_chain(regs, ch.exits, 0.1)
    with pytest.raises(InvalidRegion, match="wider than the period"):
        EventChooser(np.array([0.0, 0.0, -4.0]), np.array([1.0, 1.0, 4.0]), 0.1,
                     heading_dim=2).choose(path)


SPEC = """
name = "vehicle_turn"
[system]
states = ["x1", "x2", "x3"]
inputs = ["u1", "u2"]
[system.definitions]
alpha = "atan(tan(u2)/2.0)"
[system.dynamics]
x1 = "u1*cos(alpha + x3)/cos(alpha)"
x2 = "u1*sin(alpha + x3)/cos(alpha)"
x3 = "u1*tan(u2)"
[sampling]
tau = 0.3
substeps = 10
[state_space]
lower = [0, 0, -3.141592653589793]
upper = [4, 3, 3.141592653589793]
eta = [0.2, 0.2, 0.17951958020513104]
periodic = [false, false, true]
[input_space]
lower = [-1, -1]
upper = [1, 1]
eta = [0.3, 0.3]
[growth_bound]
kind = "map"
[growth_bound.expressions]
r_x1 = "r_x1 + abs(u1)*sqrt(tan(u2)*tan(u2)/4.0 + 1)*r_x3*tau"
r_x2 = "r_x2 + abs(u1)*sqrt(tan(u2)*tan(u2)/4.0 + 1)*r_x3*tau"
[sets.wall]
boxes = [[[1.8, 2.2], [0.0, 1.8], "any"]]
[sets.r1]
boxes = [[[0.0, 0.6], [0.0, 0.6], "any"]]
[sets.r2]
boxes = [[[3.4, 4.0], [0.0, 0.6], "any"]]
[specification]
formula = "G !wall & G F r1 & G F r2"
initial = [0.3, 0.3, 0.0]
[abstraction]
kind = "dynamic"
semantics = "refinement"
exclude = ["wall"]
[abstraction.dynamic]
Lambda = [0.2, 0.2, 0.17951958020513104]
eta0 = 0.2
omega = 0.1
s0_lower = [0.0, 0.0, -3.141592653589793]
s0_upper = [1.2, 1.2, 3.141592653589793]
heading_dim = 2
refine = 6
[abstraction.dynamic.guide]
kind = "astar"
visit = ["r2"]
clearance = 0.3
closed = false
[simulation]
max_steps = 600
substeps = 50
"""


def _spec(tmp_path, text=SPEC):
    f = tmp_path / "turn.toml"
    f.write_text(text)
    return f


@pytest.fixture(scope="module")
def turning(tmp_path_factory):  # 20-30 s: the tests that use it are end-to-end
    return dq.solve(dq.load_spec(_spec(tmp_path_factory.mktemp("turn"))))


@pytest.mark.e2e
def test_an_open_chain_of_turning_regions_is_repaired_and_patrols(turning):
    """The guide ends at r2 and the chain is open (its last region is its own next). The
    chooser's chain wins nothing (the wall's corner breaks it); the loop enlarges the regions
    there until the car can turn round inside them and come back through the back handovers:
    verified, certified, simulated with both sets visited, and the last model's kernel agrees
    with fine integration (and with the pipeline's independent sampling of every region)."""
    sol = turning
    dm = sol.dm
    assert all(r.wrap == 2 for r in dm.regions)
    assert dm.next_region[-1] == len(dm.regions) - 1  # open: no handover back to S_1
    rounds = sol.refinement
    assert len(rounds) >= 2 and rounds[0].domain == 0 and not rounds[0].initial_won
    assert rounds[-1].initial_won and all(r.changed for r in rounds[:-1])
    assert sol.verdict == "holds" and sol.certified and sol.trajectory.ok
    visits = sol.report_dict()["visits"]
    assert visits["r1"] >= 2 and visits["r2"] >= 2
    assert sol.growth_check.escapes == 0 and sol.growth_check.points > 1000
    assert _check_samples(dm, sol.kernels, sol.inputs, sol.problem.tau, n_states=200) > 300
    # a state stays in a turning region whatever its heading (it never leaves by turning)
    x = dm.centres[dm.offsets[1]].copy()
    for h in (-3.1, 0.0, 3.1, 9.0):
        x[2] = h
        if dm.in_contraction(x, 1):
            assert dm.track(x, 1) == 1 and dm.locate(x, 1) >= 0


@pytest.mark.e2e
def test_a_wrong_wrap_in_the_kernel_is_caught(turning, monkeypatch):
    """Fault injection: successors whose heading index is not taken modulo the period (a
    kernel that clips instead of wrapping) leave successors out; the sampling check of dynamic
    models refutes the model."""
    from dqverify.checks.growth_check import sample_dynamic
    sol = turning
    dm, m = sol.dm, sol.dm.model
    g = dm.lattices[0]
    h_stride = int(g.npts[0] * g.npts[1])
    succ = m.succ.copy()
    top = (succ - dm.offsets[dm.state_region[succ]]) // h_stride  # heading index of each
    last = top == g.npts[2] - 1
    succ[last] -= h_stride  # the wrapped-around cell replaced by its neighbour
    monkeypatch.setattr(m, "succ", succ)
    res = sample_dynamic(sol.problem, dm, sol.inputs, sol.kernels)
    assert res.escapes > 0


@pytest.mark.parametrize("key, value, fragment", [
    ("closed", '"no"', "expected true or false"),
    ("s0_upper", "[1.2, 1.2, 4.0]", "wider than the heading's period"),
])
def test_spec_errors(tmp_path, capsys, key, value, fragment):
    text = SPEC
    if key == "closed":
        text = text.replace("closed = false", f"closed = {value}")
    else:
        text = text.replace("s0_upper = [1.2, 1.2, 3.141592653589793]", f"s0_upper = {value}")
    rc = main(["check", str(_spec(tmp_path, text))])
    err = capsys.readouterr().err
    assert rc == 2 and fragment in err and key in err
