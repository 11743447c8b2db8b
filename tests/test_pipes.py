"""Flow pipes (``between_samples = "proven"``, dqverify.abstractions.pipes): finely integrated
trajectories stay in their pipes at every sub-step, a narrowed pipe is caught, what must hold
at all times is decided on the sets' geometry (periodic headings included), and a thin wall
that a fast system jumps over between samples is crossed under "sampled" and routed around
under "proven"."""
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import dqverify as dq
import dqverify.abstractions.pipes as pipes
from dqverify.cli import main
from dqverify.games.formula import always_holds, between_samples_obligation
from dqverify.pipeline import input_lattice, problem_kernels
from dqverify.systems.growth import auto_growth_affine
from dqverify.systems.kernels import compile_kernels

ROOT = Path(__file__).resolve().parents[1]

CONTRACTING = """
name = "contracting"
[system]
states = ["x1", "x2"]
inputs = ["u1", "u2"]
[system.dynamics]
x1 = "-x1 + 0.5*sin(x2) + u1"
x2 = "-2*x2 + 0.3*cos(x1) + u2"
[sampling]
tau = 0.5
substeps = 5
[state_space]
lower = [-2, -2]
upper = [2, 2]
eta = [0.2, 0.2]
[input_space]
lower = [-1, -1]
upper = [1, 1]
eta = [0.5, 0.5]
[growth_bound]
kind = "auto"
[sets.block]
boxes = [[[-0.4, 0.4], [-2.0, -0.1]]]
[specification]
formula = "G !block"
"""

WALL = """
name = "thin_wall"
[system]
states = ["x", "y"]
inputs = ["a", "b"]
[system.dynamics]
x = "a"
y = "b"
[sampling]
tau = 1.0
substeps = 4
[state_space]
lower = [-2, -2]
upper = [2, 2]
eta = [0.1, 0.1]
[input_space]
lower = [-1, -1]
upper = [1, 1]
eta = [0.25, 0.25]
[growth_bound]
kind = "auto"
[sets.wall]
boxes = [[[-0.05, 0.05], [-2.0, 1.0]]]
[sets.target]
boxes = [[[1.0, 1.5], [-1.5, -1.0]]]
[specification]
formula = "G !wall & F target"
initial = [-1.2, -1.2]
between_samples = "proven"
[abstraction]
exclude = ["wall"]
[simulation]
max_steps = 60
substeps = 50
"""


def _problem(tmp_path, text, name="p.toml"):
    f = tmp_path / name
    f.write_text(text)
    return dq.load_spec(f), f


def _escapes(p, kern, grid, U, cells, js, starts, k, growth, fine=40, step=None) -> int:
    """Sub-steps (``fine`` RK4 steps per piece, all pairs at once) of trajectories from
    ``starts`` (one per pair, inside its cell) that lie outside their piece's box. ``step(x,
    u, h)``: one step of the real dynamics (default: the kernel's RK4 of the nominal f)."""
    lo, hi, ok, _ = pipes.flow_pipes(p, kern, grid.centres(cells), grid.eta / 2, U, js, k,
                                     growth)
    h = p.tau / (k * fine)
    x, Uc = starts.copy(), U[js]
    bad = 0
    for s in range(k * fine + 1):
        q = min(s // fine, k - 1)  # a piece's end point belongs to it and to the next
        qs = [q] + ([s // fine - 1] if s % fine == 0 and s else [])
        for qq in qs:
            inside = np.all((lo[:, qq] - 1e-12 <= x) & (x <= hi[:, qq] + 1e-12), axis=1)
            bad += int(np.count_nonzero(ok & ~inside))
        x = kern.post(x, Uc, h, 1) if step is None else step(x, Uc, h)
    return bad


def _pipe_setup(p, w=None):
    """(kernels, grid, inputs, pieces, growth tables at the t_q) for the pipes of ``p``'s grid,
    with the disturbance radius ``w`` in the pieces and the growth bounds (None: left out)."""
    kern = problem_kernels(p, {})
    grid, U = p.state_grid(), input_lattice(p)
    top = grid.first + (grid.npts - 1) * grid.eta
    k = pipes.pieces_for(p.system.rhs_function(), grid.first - grid.eta / 2,
                         top + grid.eta / 2, U, p.tau, grid.eta, w)
    growth = [None] + [auto_growth_affine(p.system, grid.first, top, U, q * p.tau / k,
                                          grid.eta / 2, w=w) for q in range(1, k)]
    return kern, grid, U, k, growth


@pytest.fixture(scope="module")
def contracting(tmp_path_factory):
    p, _ = _problem(tmp_path_factory.mktemp("pipes"), CONTRACTING)
    return (p, *_pipe_setup(p))


@given(st.data())
@settings(max_examples=15, deadline=None)
def test_trajectories_stay_in_their_pipes_at_every_substep(contracting, data):
    """Random cells, inputs and start points of a nonlinear system, integrated 40 sub-steps a
    piece: every sub-step lies in its piece's box."""
    p, kern, grid, U, k, growth = contracting
    cells = np.array(data.draw(st.lists(st.integers(0, grid.size - 1), min_size=3, max_size=8)))
    js = np.array([data.draw(st.integers(0, len(U) - 1)) for _ in cells])
    frac = np.array([[data.draw(st.floats(-0.5, 0.5)) for _ in range(2)] for _ in cells])
    starts = grid.centres(cells) + frac * grid.eta
    assert _escapes(p, kern, grid, U, cells, js, starts, k, growth) == 0


def test_a_narrowed_pipe_is_caught(contracting, monkeypatch):
    """Fault injection: pieces that do not widen beyond their start boxes (only the boxes at
    t_q) miss the states in between: the containment check above finds them."""
    p, kern, grid, U, k, growth = contracting
    monkeypatch.setattr(pipes, "_enclose", lambda f, lo, hi, U, h, max_iter=50, w=None:
                        (lo.copy(), hi.copy(), np.ones(len(lo), bool)))
    rng = np.random.default_rng(3)
    cells = rng.integers(0, grid.size, 6)
    js = rng.integers(0, len(U), 6)
    starts = grid.centres(cells) + rng.uniform(-0.5, 0.5, (6, 2)) * grid.eta
    assert _escapes(p, kern, grid, U, cells, js, starts, k, growth) > 0


HEADING = """
name = "heading"
[system]
states = ["x", "h"]
inputs = ["u"]
[system.dynamics]
x = "cos(h)"
h = "u"
[sampling]
tau = 0.5
[state_space]
lower = [0, -3.141592653589793]
upper = [2, 3.141592653589793]
eta = [0.1, 0.19634954084936207]
periodic = [false, true]
[input_space]
lower = [-1]
upper = [1]
eta = [0.5]
[growth_bound]
kind = "auto"
[sets.blk]
boxes = [[[0.5, 1.0], [2.5, 3.1]]]
[sets.goal]
boxes = [[[1.5, 2.0], "any"]]
[specification]
formula = "!blk U goal"
"""


@pytest.fixture(scope="module")
def heading(tmp_path_factory):
    p, _ = _problem(tmp_path_factory.mktemp("h"), HEADING)
    return always_holds(between_samples_obligation(p.task, p.formula)[0], p.sets, p.periodic,
                        p.state_lower, p.state_upper)


@given(st.data())
@settings(max_examples=60, deadline=None)
def test_what_must_hold_is_decided_on_the_sets_geometry(heading, data):
    """always_holds on boxes of a periodic heading (unwrapped, possibly a period wide): a box
    said to hold has no point in the block (checked on a grid of its points, headings wrapped)
    outside the goal (p U q), and a box clear of the block in x holds."""
    lo = np.array([[data.draw(st.floats(0.0, 1.9)), data.draw(st.floats(-8.0, 8.0))]])
    hi = lo + np.array([[data.draw(st.floats(0.0, 0.6)), data.draw(st.floats(0.0, 7.0))]])
    got = bool(heading(lo, hi)[0])
    xs = np.linspace(lo[0, 0], hi[0, 0], 9)
    hs = np.linspace(lo[0, 1], hi[0, 1], 41)
    wrapped = (hs + np.pi) % (2 * np.pi) - np.pi
    in_blk = ((xs[:, None] >= 0.5) & (xs[:, None] <= 1.0)
              & (wrapped[None] >= 2.5) & (wrapped[None] <= 3.1))
    in_goal = np.broadcast_to((xs[:, None] >= 1.5) & (xs[:, None] <= 2.0), in_blk.shape)
    if got:
        assert not np.any(in_blk & ~in_goal)
    if hi[0, 0] < 0.5 - 1e-6 or lo[0, 0] > 1.0 + 1e-6:
        assert got


@pytest.mark.e2e
def test_a_thin_wall_is_jumped_under_sampled_and_routed_around_under_proven(tmp_path):
    """A single integrator moving up to 1 per period and a wall 0.1 wide: under "sampled" the
    controller jumps it between samples and the simulation reports the crossing (exit 3);
    under "proven" the pipes disable those pairs, the controller goes round the wall's end,
    and the simulation finds nothing at any sub-step."""
    _, f = _problem(tmp_path, WALL)
    assert main(["verify", str(f), "--out", str(tmp_path / "proven")]) == 0
    rep = json.loads((tmp_path / "proven" / "report.json").read_text())
    bs = rep["between_samples"]
    assert bs["guarantee"] == "proven" and bs["disabled"] > 0 and bs["looseness_cells"] <= 1.0
    assert rep["simulation"]["ok"]
    g = tmp_path / "sampled.toml"
    g.write_text(WALL.replace('between_samples = "proven"', 'between_samples = "sampled"'))
    assert main(["verify", str(g), "--out", str(tmp_path / "sampled")]) == 3
    rep = json.loads((tmp_path / "sampled" / "report.json").read_text())
    assert rep["between_samples"]["guarantee"] == "sampled" and not rep["simulation"]["ok"]


@pytest.mark.parametrize("edit, fragment", [
    (('between_samples = "proven"', 'between_samples = "always"'), 'expected "proven"'),
    (('formula = "G !wall & F target"', 'formula = "F (target & X target) & G !wall"'),
     "X speaks of the next sample"),
    (('formula = "G !wall & F target"', 'formula = "(!wall U target) & G F (s1 | s2 | s3 | s4 '
      '| s5 | s6)"'), "for at most 6 sets, not 8"),
])
def test_between_samples_errors(tmp_path, capsys, edit, fragment):
    f = tmp_path / "p.toml"
    extra = "".join(f"[sets.s{i}]\nboxes = [[[{i / 10 - 2}, {i / 10 - 1.95}], \"any\"]]\n"
                    for i in range(1, 7))
    f.write_text(WALL.replace(*edit).replace("[specification]", extra + "[specification]"))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "between_samples" in err


WALL_U = WALL.replace('formula = "G !wall & F target"',
                      'formula = "(!wall U target) & G F target"')


@pytest.mark.e2e
def test_a_thin_wall_through_the_automaton(tmp_path):
    """``(!wall U target) & G F target`` goes through its automaton, where !wall must hold
    only before the target: under "sampled" the controller jumps the wall between samples
    and the simulation's run of the automaton on the flow's letters finds it (exit 3), an
    independent re-integration of trajectory.csv confirms the crossing; under "proven" the
    automaton follows the letters between samples, the run is verified, and the
    re-integrated flow never enters the wall before the target."""
    def crossing(out):  # the exact flow of x' = a, y' = b, inputs held per period
        rows = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
        for r0, r1 in zip(rows[:-1], rows[1:]):
            for s in np.linspace(0.0, 1.0, 201):
                x, y = r0["x"] + s * r0["a"], r0["y"] + s * r0["b"]
                if 1.0 <= x <= 1.5 and -1.5 <= y <= -1.0:
                    return False  # the target first: the wall is allowed after it
                if -0.05 <= x <= 0.05 and -2.0 <= y <= 1.0:
                    return True
        return False
    f = tmp_path / "p.toml"
    f.write_text(WALL_U)
    assert main(["verify", str(f), "--out", str(tmp_path / "proven")]) == 0
    rep = json.loads((tmp_path / "proven" / "report.json").read_text())
    assert rep["task"] == "automaton"
    assert rep["between_samples"]["guarantee"] == "proven"
    assert rep["between_samples"]["letter_classes"] > 0
    assert "letters between samples steady" in rep["controller_check"]["method"]
    assert rep["simulation"]["automaton_between_samples"]["differs_from_sampled_run"] == 0
    assert not crossing(tmp_path / "proven")
    g = tmp_path / "sampled.toml"
    g.write_text(WALL_U.replace('between_samples = "proven"', 'between_samples = "sampled"'))
    assert main(["verify", str(g), "--out", str(tmp_path / "sampled")]) == 3
    rep = json.loads((tmp_path / "sampled" / "report.json").read_text())
    assert rep["simulation"]["automaton_between_samples"]["violated"]
    assert "between samples" in rep["simulation"]["reason"]
    assert crossing(tmp_path / "sampled")


@pytest.mark.e2e
def test_a_game_that_ignores_the_letters_is_caught(tmp_path, monkeypatch):
    """Fault injection: the games' steadiness table switched off (every pair kept at every
    automaton state). The certificate check's own search finds the unsteady input, and the
    simulation's automaton on the flow's letters finds the wall: exit 3."""
    import dqverify.games.product as product
    monkeypatch.setattr(product, "steady_pairs",
                        lambda dpa, shown, landing: np.ones((len(shown), dpa.n_states), bool))
    f = tmp_path / "p.toml"
    f.write_text(WALL_U)
    assert main(["verify", str(f), "--out", str(tmp_path / "o")]) == 3
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert not rep["controller_check"]["holds"]
    assert "between samples" in rep["controller_check"]["why"]
    assert not rep["simulation"]["ok"]


@pytest.mark.e2e
def test_the_letters_route_on_a_dynamic_abstraction(tmp_path):
    """``G !hole & (!t2 U t1) & G F t2`` on the dynamic integrator patrol goes through its automaton,
    which follows the letters between samples on the explicit model too (U₂ keeps inputs of
    different letter classes apart): verified, the certificate re-decides steadiness at every
    node, the flow's automaton never disagrees with the sampled run; the same under the
    refinement loop's rebuild (its reused rows equal a scratch build's, below)."""
    text = (Path(__file__).resolve().parent.parent / "specs" /
            "integrator_patrol_dynamic.toml").read_text()
    text = text.replace('formula = "G !hole & G F t1 & G F t2"',
                        'formula = "G !hole & (!t2 U t1) & G F t2"')
    f = tmp_path / "d.toml"
    f.write_text(text)
    p = dq.load_spec(f)
    assert p.between_samples == "proven" and p.task.kind == "automaton"
    assert main(["verify", str(f), "--out", str(tmp_path / "o"), "-q"]) == 0
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["between_samples"]["guarantee"] == "proven"
    assert rep["between_samples"]["letter_classes"] > 0
    assert "letters between samples steady" in rep["controller_check"]["method"]
    assert rep["simulation"]["automaton_between_samples"]["differs_from_sampled_run"] == 0


def test_u2_keeps_letter_classes_apart():
    """Two inputs with the same successors but different letters between samples are not
    interchangeable: U₂ keeps both."""
    from dqverify.abstractions.explicit import ExplicitModel, reduce_inputs
    m = ExplicitModel(2, np.array([[0.0], [1.0]]), np.array([0, 1, 2, 3, 4]),
                      np.array([1, 1, 0, 0], np.int32), np.zeros(2, bool))
    assert np.diff(reduce_inputs(m).succ_off).tolist() == [1, 0, 1, 0]
    kept = reduce_inputs(m, np.array([0, 1, 2, 2], np.int32))
    assert np.diff(kept.succ_off).tolist() == [1, 1, 1, 0]


def _proven(spec):
    t = spec.read_text()
    t = t.replace("[specification]\n", '[specification]\nbetween_samples = "proven"\n')
    spec.write_text(t)
    return spec


def test_a_dynamic_abstraction_under_proven(tmp_path):
    """The integrator patrol around a hole on a dynamic abstraction: pairs whose pipe may
    touch the hole are disabled before U₂ in every region, the patrol is verified, and an
    independent fine integration of random pairs kept by the model never enters the hole
    at any sub-step."""
    from test_refinement import _patrol
    sol = dq.solve(dq.load_spec(_proven(_patrol(tmp_path))))
    assert sol.verdict == "holds" and sol.pipes is not None and sol.pipes.pairs > 0
    assert sol.report_dict()["between_samples"]["guarantee"] == "proven"
    dm, m = sol.dm, sol.dm.model
    hole = sol.problem.sets["hole"].boxes[0]
    rng = np.random.default_rng(5)
    pairs = np.flatnonzero(np.diff(m.succ_off) > 0)
    pick = rng.choice(pairs, 300, replace=False)
    s, j = pick // m.n_inputs, pick % m.n_inputs
    half = np.concatenate([g.half_widths() for g in dm.lattices])[s]
    x = dm.centres[s] + rng.uniform(-1, 1, (300, 2)) * half
    U = np.asarray(m.inputs, float)[j]
    for _ in range(40):
        x = sol.kernels.post(x, U, sol.problem.tau / 40, 1)
        inside = np.all((np.array(hole.lo) < x) & (x < np.array(hole.hi)), axis=1)
        assert not inside.any()


def test_a_rebuild_under_proven_equals_a_scratch_build(tmp_path):
    """The refinement loop's row reuse with pipes: the pipes disable pairs before U₂, per
    pair, so reused rows are those a scratch build filters again (array for array)."""
    from test_refinement import _models, _patrol, _same
    from dqverify.abstractions.refinement import enlarge
    scratch, reused = _models(_proven(_patrol(tmp_path)), lambda r: enlarge(r, [3]))
    assert scratch.pipes is not None and _same(scratch, reused)


DISTURBED = CONTRACTING.replace('x2 = "-2*x2 + 0.3*cos(x1) + u2"\n',
                                'x2 = "-2*x2 + 0.3*cos(x1) + u2"\n[system.disturbance]\n'
                                'lower = [-0.05, -0.1]\nupper = [0.15, 0.1]\n')


@pytest.fixture(scope="module")
def disturbed(tmp_path_factory):
    p, _ = _problem(tmp_path_factory.mktemp("pipes_d"), DISTURBED)
    return (p, *_pipe_setup(p, p.disturbance_radius))


_KD = {}


def _vertex_runs(p, kern, grid, U, n_pairs, seed):
    """Pairs spread over the grid, starts at random corners of their cells, and one-step
    dynamics with a disturbance held at a random vertex of the box per trajectory (the
    extreme drift: a fresh value per sub-step averages out and would test nothing),
    integrated as f + d by RK4 (d an extra input of a compiled kernel)."""
    if "kd" not in _KD:
        d = ca.SX.sym("d", p.system.n)
        _KD["kd"] = compile_kernels(p.system.with_inputs(d, ["d1", "d2"]))
    kd = _KD["kd"]
    rng = np.random.default_rng(seed)
    cells = rng.choice(grid.size, size=n_pairs, replace=False)
    js = rng.integers(0, len(U), n_pairs)
    sg = rng.choice([-1.0, 1.0], size=(n_pairs, grid.n))
    starts = grid.centres(cells) + 0.5 * rng.choice([-1.0, 1.0], size=sg.shape) * grid.eta
    w = p.disturbance_radius

    def step(x, u, h):  # one RK4 step of f + d, d held at the trajectory's vertex
        return kd.post(x, np.hstack([u, sg * w]), h, 1)
    return cells, js, starts, step


@given(st.integers(0, 2 ** 31))
@settings(max_examples=10, deadline=None)
def test_disturbed_trajectories_stay_in_their_pipes(disturbed, seed):
    """With a ``[system] disturbance`` box: 200 trajectories from cell corners, each under a
    deviation held at a vertex of the box, stay in their pipes at every sub-step."""
    p, kern, grid, U, k, growth = disturbed
    cells, js, starts, step = _vertex_runs(p, kern, grid, U, 200, seed)
    assert _escapes(p, kern, grid, U, cells, js, starts, k, growth, step=step) == 0


def test_pipes_without_the_disturbance_are_caught(disturbed, monkeypatch):
    """Fault injection: pipes whose pieces and growth bounds leave the disturbance out are
    escaped by those trajectories."""
    p, kern, grid, U, _, _ = disturbed
    _, _, _, k, growth = _pipe_setup(p)  # pieces and growth bounds without w
    real = pipes._enclose
    monkeypatch.setattr(pipes, "_enclose", lambda f, lo, hi, U, h, w=None: real(f, lo, hi, U, h))
    cells, js, starts, step = _vertex_runs(p, kern, grid, U, 200, 0)
    assert _escapes(p, kern, grid, U, cells, js, starts, k, growth, step=step) > 0


@pytest.mark.e2e
def test_a_disturbed_spec_is_proven(tmp_path, capsys):
    """A disturbed system under the default: the pipes are built ("proven", with the
    disturbance in every piece), and the run is verified (12 s: end-to-end)."""
    text = DISTURBED.replace('formula = "G !block"', 'formula = "G !block"\ninitial = [1.0, 1.0]')
    f = tmp_path / "d.toml"
    f.write_text(text)
    assert main(["verify", str(f), "--out", str(tmp_path / "o")]) == 0, capsys.readouterr().err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["between_samples"]["guarantee"] == "proven", rep["between_samples"]
    assert rep["simulation"]["ok"]


@pytest.mark.e2e
def test_the_bisimulation_semantics_under_proven(tmp_path, capsys):
    """The bisimulation semantics: pipes start from the ε-box around each centre (the states
    related to it), and a coarser copy of specs/contracting_reach_bisim.toml (Theorem 1 still
    holds) is verified with the guarantee "proven" (an explicit "proven": no budget; about
    20 s of pipes, so end-to-end)."""
    text = (ROOT / "specs" / "contracting_reach_bisim.toml").read_text()
    text = text.replace("eta = [0.05, 0.05]", "eta = [0.08, 0.08]").replace(
        "eta = [0.25, 0.25]", "eta = [0.625, 0.625]").replace(
        'initial = [-1.5, -1.5]', 'initial = [-1.5, -1.5]\nbetween_samples = "proven"')
    f = tmp_path / "b.toml"
    f.write_text(text)
    rc = main(["verify", str(f), "--out", str(tmp_path / "o")])
    out = capsys.readouterr()
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["semantics"] == "bisimulation", out.err[-2000:]
    assert rep["between_samples"]["guarantee"] == "proven"
    assert rep["between_samples"]["disabled"] > 0
    assert rc == 0, out.err[-2000:]
    assert rep["simulation"]["ok"]


def _filtered(p, grid, kern, inputs, ranges, tiles=None):
    """The boxes of ``p`` built with a :class:`PipeFilter` over ``ranges`` of cells."""
    from dqverify.abstractions.tiles import TilePlan
    from dqverify.symbolic import uniform_abstraction
    pre, _ = between_samples_obligation(p.task, p.formula)
    holds = always_holds(pre, p.sets, p.periodic, p.state_lower, p.state_upper)
    filt = pipes.PipeFilter(p, grid, kern, inputs, holds)
    plan = None if ranges is None else TilePlan(ranges, None, 0, "test")
    boxes, _, _ = uniform_abstraction(p, grid, inputs, kern, post_error=None, tiles=plan,
                                      pipes=filt)
    return boxes, filt.check()


def test_the_pipe_filter_does_not_depend_on_the_split(tmp_path, monkeypatch):
    """The flow pipes disable the same pairs whether the boxes are one piece (in memory), cut
    into uneven tiles, or visited a few pairs at a time in tiny batches (the canonical centre
    of a class makes every translate's pipe the same numbers): the rows are equal, and so are
    the counts of the check; every disabled pair's pipe meets the wall."""
    p, _ = _problem(tmp_path, WALL)
    grid, inputs = p.state_grid(), input_lattice(p)
    kern = problem_kernels(p, {})
    whole, a = _filtered(p, grid, kern, inputs, None)
    assert a.disabled > 0 and a.pairs == a.disabled + whole.enabled_count()
    monkeypatch.setattr(pipes, "CHUNK_PAIRS", 97)
    monkeypatch.setattr(pipes, "BATCH", 16)
    N = grid.size
    cuts = [(0, 5), (5, 400), (400, 401), (401, N)]
    tiled, b = _filtered(p, grid, kern, inputs, cuts)
    assert np.array_equal(whole.lo, tiled.lo) and np.array_equal(whole.hi, tiled.hi)
    assert whole.n_transitions == tiled.n_transitions
    assert (a.pieces, a.pairs, a.disabled, a.unsettled, a.looseness_cells) == \
        (b.pieces, b.pairs, b.disabled, b.unsettled, b.looseness_cells)
    # the fault: no filter at all keeps pairs that the filter found crossing the wall
    bare, _, _ = __import__("dqverify.symbolic", fromlist=["x"]).uniform_abstraction(
        p, grid, inputs, kern, post_error=None)
    off = np.flatnonzero((bare.lo[:, 0] >= 0) & (whole.lo[:, 0] < 0))
    assert len(off) == a.disabled
    M = len(inputs)
    cells, js = off // M, off % M
    growth = [None] + [auto_growth_affine(p.system, grid.first, grid.last, inputs,
                                          q * p.tau / a.pieces, grid.eta / 2)
                       for q in range(1, a.pieces)]
    lo, hi, ok, _ = pipes.flow_pipes(p, kern, grid.centres(cells), grid.eta / 2, inputs, js,
                                     a.pieces, growth)
    wall = (lo[..., 0] <= 0.05) & (hi[..., 0] >= -0.05) & (lo[..., 1] <= 1.0)
    assert np.all(wall.any(axis=1) | ~ok)


def test_tiles_run_the_pipes_and_give_the_bytes_of_memory(tmp_path):
    """Under the default "proven" a tiled run builds the flow pipes (it no longer falls back
    to "sampled"): the same controller bytes and the same between_samples record as in
    memory."""
    _, f = _problem(tmp_path, WALL.replace('between_samples = "proven"\n', ""))
    t = tmp_path / "t.toml"
    t.write_text(f.read_text() + "\n[execution]\ntile_cells = 300\n")
    assert main(["verify", str(f), "--out", str(tmp_path / "mem"), "-q"]) == 0
    assert main(["verify", str(t), "--out", str(tmp_path / "tiled"), "-q"]) == 0
    ra = json.loads((tmp_path / "mem" / "report.json").read_text())
    rb = json.loads((tmp_path / "tiled" / "report.json").read_text())
    assert rb["execution"]["mode"] == "tiled" and rb["execution"]["tiles"] > 1
    for r in (ra, rb):
        r["between_samples"].pop("seconds")
    assert ra["between_samples"] == rb["between_samples"]
    assert ra["between_samples"]["guarantee"] == "proven"
    assert (tmp_path / "mem" / "controller.npz").read_bytes() == \
        (tmp_path / "tiled" / "controller.npz").read_bytes()
