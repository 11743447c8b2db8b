"""Counterexample-guided refinement of the region chain (dqverify.abstractions.refinement):
where the chain breaks, that enlarging keeps the choosing rules, a broken chain repaired on a
small integrator patrol, and a problem no chain can win, where the loop stops at its budget."""
import json
import logging
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import dqverify as dq
from dqverify.abstractions.refinement import broken_regions, enlarge, finer, win_fractions
from dqverify.abstractions.regions import EventChooser, check_chain
from dqverify.cli import main

from conftest import SPECS
from test_dynamic import _check_samples


def test_win_fractions_per_region():
    dom = np.array([1, 1, 0, 0, 0, 1, 0, 0], bool)
    assert np.allclose(win_fractions([0, 2, 5, 5, 8], dom), [1.0, 0.0, 0.0, 1 / 3])
    assert np.allclose(win_fractions([0, 3, 8, 8], dom), [2 / 3, 0.2, 0.0])  # empty last


def test_broken_regions_both_ends_of_a_winning_stretch():
    """A closed chain 0 -> 1 -> ... -> 5 -> 0 whose regions 2-3 win: the backward winning set
    stops before 2 (regions 1, 0, 5 within three steps back) and the stretch cannot go on
    after 3 (regions 4, 5, 0)."""
    f = [0.0, 0.1, 0.9, 0.8, 0.2, 0.0]
    nxt = [1, 2, 3, 4, 5, 0]
    assert broken_regions(f, nxt) == [0, 1, 4, 5]
    assert broken_regions(f, nxt, reach=1) == [1, 4]
    assert broken_regions([0.0] * 4, [1, 2, 3, 0]) == [0, 1, 2, 3]  # nothing wins: all
    assert broken_regions([1.0] * 3, [1, 2, 0]) == []
    # an open chain (the last region keeps its states): only the regions before the stretch
    assert broken_regions([0.0, 0.0, 0.7, 0.9], [1, 2, 3, 3]) == [0, 1]


@given(st.lists(st.tuples(st.floats(1, 9), st.floats(1, 9)), min_size=2, max_size=5),
       st.booleans(), st.data())
@settings(max_examples=40, deadline=None)
def test_enlarged_chains_keep_the_choosing_rules(points, heading, data):
    """Enlarging any regions about their centre keeps every rule check_chain verifies (exit
    points in the next region's ω-contraction, inside their own region, regions meeting)."""
    path = np.array(points)
    if np.any(np.linalg.norm(np.diff(path, axis=0), axis=1) < 1e-3):
        return
    lo = np.array([path[0][0] - 0.5, path[0][1] - 0.5] + ([-0.6] if heading else []))
    hi = lo + np.array([1.0, 1.0] + ([1.2] if heading else []))
    ch = EventChooser(lo, hi, 0.1, heading_dim=2 if heading else None, step=0.02)
    regs = ch.choose(path)
    pick = data.draw(st.lists(st.integers(0, len(regs) - 1), unique=True))
    grown = enlarge(regs, pick, data.draw(st.floats(1.0, 2.0)),
                    heading_dim=2 if heading else None)
    check_chain(grown, ch.exits, 0.1)
    for i in pick:
        assert np.all(grown[i].lo <= regs[i].lo + 1e-12)
        assert np.all(grown[i].hi >= regs[i].hi - 1e-12)
        if heading:
            assert grown[i].hi[2] - grown[i].lo[2] <= max(np.pi, regs[i].hi[2] - regs[i].lo[2])
        assert grown[i].mu == regs[i].mu and grown[i].index == regs[i].index


def _patrol(tmp_path, **keys):
    """integrator_patrol_dynamic.toml on a 6 x 6 square track, with ``keys`` of
    [abstraction.dynamic] replaced or added."""
    t = (SPECS / "integrator_patrol_dynamic.toml").read_text()
    for old, new in (("upper = [20, 20]", "upper = [6, 6]"),
                     ("[[[1.5, 18.5], [1.5, 18.5]]]", "[[[1.5, 4.5], [1.5, 4.5]]]"),
                     ("[[[19.0, 20.0], [0.0, 1.0]]]", "[[[5.0, 6.0], [0.0, 1.0]]]"),
                     ("[[[0.0, 1.0], [19.0, 20.0]]]", "[[[0.0, 1.0], [5.0, 6.0]]]"),
                     ("max_steps = 1200", "max_steps = 400")):
        assert old in t
        t = t.replace(old, new)
    for k, v in keys.items():
        if re.search(rf"^{k} = ", t, flags=re.M):
            t = re.sub(rf"^{k} = .*$", f"{k} = {v}", t, flags=re.M)
        else:
            t = t.replace("[abstraction.dynamic]\n", f"[abstraction.dynamic]\n{k} = {v}\n")
    f = tmp_path / "patrol.toml"
    f.write_text(t)
    return f


def test_a_broken_chain_is_repaired(tmp_path):
    """With ω = 0.25 in regions 0.6 wide the chooser's chain wins nothing; the loop enlarges
    the regions until the patrol is won, and the controller of the last model passes the
    independent checks, the simulation and the dynamic models' sampling check."""
    spec = _patrol(tmp_path, omega=0.25, s0_upper="[0.6, 0.6]", refine=0)
    first = dq.solve(dq.load_spec(spec))
    assert first.verdict == "unrealizable" and first.refinement == ()
    spec = _patrol(tmp_path, omega=0.25, s0_upper="[0.6, 0.6]", refine=3)
    sol = dq.solve(dq.load_spec(spec))
    rounds = sol.refinement
    assert len(rounds) >= 2 and not rounds[0].initial_won and rounds[-1].initial_won
    assert rounds[0].domain == first.controller.domain_size
    assert all(r.changed for r in rounds[:-1]) and rounds[-1].changed == ()
    assert rounds[-1].states > rounds[0].states
    assert sol.verdict == "holds" and sol.certified and sol.trajectory.ok
    assert _check_samples(sol.dm, sol.kernels, sol.inputs, sol.problem.tau) > 100
    rep = sol.report_dict()
    assert [r["domain"] for r in rep["refinement"]] == [r.domain for r in rounds]


def test_unrealizable_at_any_precision_stops_at_the_budget(tmp_path, capsys):
    """An input q' in [-0.05, 0.05] (the lattice keeps -0.05): q never grows, so t2 (the top
    corner) is out of reach whatever the regions. The loop spends its rounds, says so, and the
    run ends unrealizable (exit 1) with every round in report.json."""
    spec = _patrol(tmp_path, refine=2)
    t = spec.read_text()
    old = "lower = [-0.5, -0.5]\nupper = [0.5, 0.5]"
    assert old in t
    spec.write_text(t.replace(old, "lower = [-0.5, -0.05]\nupper = [0.5, 0.05]"))
    rc = main(["verify", str(spec), "--out", str(tmp_path / "o")])
    out = capsys.readouterr()
    assert rc == 1
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert len(rep["refinement"]) == 3 and not any(r["initial_won"] for r in rep["refinement"])
    assert rep["refinement"][-1]["changed"] == []
    assert "refinement of the region chain: 2 rounds" in out.out and "still not won" in out.out


@pytest.mark.parametrize("value, fragment", [("-1", "expected a number of rounds >= 0"),
                                             ("1.5", "expected an integer"),
                                             ('"many"', "expected a number")])
def test_refine_key_errors(tmp_path, capsys, value, fragment):
    spec = _patrol(tmp_path, refine=value)
    assert main(["check", str(spec)]) == 2
    err = capsys.readouterr().err
    assert "abstraction.dynamic.refine" in err and fragment in err


def _second_build_raises(monkeypatch, error) -> list:
    """From the second model of the loop on, building raises ``error``; returns the list
    of build calls."""
    import dqverify.pipeline as pl
    real, calls = pl._solve_chain, []

    def solve_chain(*args, **kw):
        calls.append(1)
        if len(calls) > 1:
            raise error
        return real(*args, **kw)

    monkeypatch.setattr(pl, "_solve_chain", solve_chain)
    return calls


def test_refused_enlargement_keeps_the_last_model(tmp_path, monkeypatch):
    """Enlarged regions that cannot be built (here: refused on the second build) end the loop
    with the last model that was built and solved, its round no longer claiming a change."""
    from dqverify.errors import InvalidRegion
    calls = _second_build_raises(monkeypatch, InvalidRegion("heading windows too wide "
                                                            "(injected)"))
    sol = dq.solve(dq.load_spec(_patrol(tmp_path, omega=0.25, s0_upper="[0.6, 0.6]",
                                        refine=3)))
    assert len(calls) == 2 and sol.verdict == "unrealizable"
    assert len(sol.refinement) == 1 and sol.refinement[0].changed == ()
    assert "refused" in sol.refinement[0].stopped
    assert "refused" in sol.report_dict()["refinement"][0]["stopped"]


def test_a_move_that_does_not_grow_the_domain_is_undone():
    """ChainRefinement (patience 2 here): enlarging goes on from each round; after two rounds
    that win no more than round 0, round 3 starts again from round 0's chain with the other
    move (finer μ); a move that helps is kept and goes on from its round; with both moves tried
    from a base, the last round becomes the base."""
    from dqverify.abstractions.refinement import ChainRefinement
    from dqverify.abstractions.regions import Region
    regs = [Region(np.array([float(i), 0.0]), np.array([i + 1.0, 1.0]), 1.0, 0.5, i)
            for i in range(4)]
    nxt = [1, 2, 3, 0]
    f0 = [0.0, 0.0, 0.9, 0.0]
    loop = ChainRefinement(patience=2)
    loop.record(regs, 10, f0, nxt)
    r1, start, move, changed = loop.next()
    assert (start, move) == (0, "enlarge") and changed == (0, 1, 3)
    assert r1[0].hi[0] - r1[0].lo[0] > 1.0 and r1[2] is regs[2]
    loop.record(r1, 10, f0, nxt)  # no growth, patience left: enlarge again, from round 1
    r2, start, move, _ = loop.next()
    assert (start, move) == (1, "enlarge") and r2[0].hi[0] - r2[0].lo[0] > r1[0].hi[0] - r1[0].lo[0]
    loop.record(r2, 10, f0, nxt)  # two rounds without growth: undo to round 0, finer
    r3, start, move, _ = loop.next()
    assert (start, move) == (0, "finer") and r3[0].mu == 0.5 and r3[0].hi[0] == regs[0].hi[0]
    loop.record(r3, 25, [0.0, 0.6, 0.9, 0.0], nxt)  # it helped: go on from round 3
    r4, start, move, changed = loop.next()
    assert (start, move) == (3, "finer") and changed == (0, 3) and r4[0].mu == 0.25
    loop.record(r4, 25, [0.0, 0.6, 0.9, 0.0], nxt)
    loop.next()
    loop.record(r4, 20, [0.0, 0.6, 0.9, 0.0], nxt)  # patience spent: enlarge from round 3
    _, start, move, _ = loop.next()
    assert (start, move) == (3, "enlarge")
    for _ in range(2):  # and when enlarging from round 3 does not help either: last is base
        loop.record(r4, 20, [0.0, 0.6, 0.9, 0.0], nxt)
        _, start, move, _ = loop.next()
    assert (start, move) == (7, "enlarge")


# ------------------------------------------------------------ S_0 sized automatically
def test_first_region_properties():
    """The automatic S_0: around x0, at least 2.5 ω and the growth's reach wide (whole cells),
    a heading window at most a quarter of the period on each side."""
    from dqverify.abstractions.regions import first_region
    lam, mu0, w = np.array([0.2, 0.2, 0.18]), 0.5, 0.1
    x0 = np.array([1.0, 2.0, 0.3])
    lo, hi = first_region(x0, lam, mu0, w, [0.3, 0.2, 3.0], [0.05, 0.05, 0.05],
                          heading_dim=2, period=2 * np.pi)
    half = (hi - lo) / 2
    assert np.allclose((lo + hi) / 2, x0)
    assert np.all(half[:2] >= 1.5 * (w + np.array([0.3, 0.2]) + 0.05 + lam[:2] * mu0 / 2) - 1e-12)
    assert np.allclose(half[:2] / (lam[:2] * mu0), np.round(half[:2] / (lam[:2] * mu0)))
    assert half[2] == pytest.approx(np.pi / 2)  # capped
    lo, hi = first_region(np.zeros(2), [1.0, 1.0], 1.0, 0.4, [0, 0], [0, 0])
    assert np.all((hi - lo) / 2 >= 2.5 * 0.4)


def _without_s0(tmp_path, drop=("s0_lower", "s0_upper")):
    spec = _patrol(tmp_path)
    spec.write_text("".join(line for line in spec.read_text().splitlines(keepends=True)
                            if not any(line.startswith(k + " =") for k in drop)))
    return spec


def test_a_spec_without_s0_is_sized_and_verified(tmp_path):
    """The integrator patrol with S_0 left out: S_0 is sized at the initial state from the
    posts, and the patrol is verified (checked, simulated)."""
    sol = dq.solve(dq.load_spec(_without_s0(tmp_path)))
    r0 = sol.dm.regions[0]
    assert r0.in_contraction(np.array(sol.problem.initial), sol.dm.omega)[0]
    assert np.all((r0.hi - r0.lo) / 2 >= 2.5 * sol.dm.omega - 1e-12)
    assert sol.verdict == "holds" and sol.certified and sol.trajectory.ok


def test_one_bound_of_s0_alone_is_refused(tmp_path, capsys):
    assert main(["check", str(_without_s0(tmp_path, drop=("s0_upper",)))]) == 2
    err = capsys.readouterr().err
    assert "abstraction.dynamic.s0_upper" in err and "or neither" in err


@pytest.mark.e2e
def test_the_open_track_at_side_20_is_repaired(tmp_path):
    """The bicycle vehicle's open track at side 20 (benchmarks/bench_open_track.py's scaling
    of specs/vehicle_open_track.toml): the chooser's chain leaves the start outside a domain
    of 50,594 states; one round enlarges the regions at both turns and the patrol is
    verified, the closed loop re-simulated on the real vehicle."""
    import sys
    sys.path.insert(0, str(SPECS.parent / "benchmarks"))
    from bench_open_track import scaled_spec
    spec = tmp_path / "side20.toml"
    spec.write_text(scaled_spec(20.0))
    sol = dq.solve(dq.load_spec(spec))
    rounds = sol.refinement
    assert len(rounds) == 2 and rounds[0].domain == 50594 and rounds[0].move == "enlarge"
    assert set(rounds[0].changed) == {18, 19, 20, 41, 42, 43}
    assert sol.verdict == "holds" and sol.certified and sol.trajectory.ok
    assert sol.dm.n_states < sol.report_dict()["uniform_states"] / 10


def test_no_broken_region_changes_the_initial_states_region():
    """Every region mostly won but the initial state's cell not: the move changes the initial
    state's region instead of rebuilding the same chain (found in review)."""
    from dqverify.abstractions.refinement import ChainRefinement
    from dqverify.abstractions.regions import Region
    regs = [Region(np.array([float(i), 0.0]), np.array([i + 1.0, 1.0]), 1.0, 0.5, i)
            for i in range(4)]
    loop = ChainRefinement()
    loop.record(regs, 30, [0.6, 0.9, 0.9, 0.9], [1, 2, 3, 0])
    new, _, move, changed = loop.next()
    assert changed == (0,) and move == "enlarge" and new[0] is not regs[0]
    assert all(new[i] is regs[i] for i in (1, 2, 3))


def test_python_and_spec_defaults_of_refine_agree():
    from dqverify.abstractions.refinement import DEFAULT_ROUNDS
    from dqverify.problem import DynamicOptions
    import dataclasses
    f = {x.name: x for x in dataclasses.fields(DynamicOptions)}
    assert f["refine"].default == DEFAULT_ROUNDS


def test_a_memory_refusal_in_a_later_round_is_exit_2(tmp_path, monkeypatch):
    """Over the memory limit in round 2 is a refusal (exit 2), not the end of the loop."""
    from dqverify.errors import ResourceLimit
    calls = _second_build_raises(monkeypatch, ResourceLimit("needs about 99 GB (injected)"))
    spec = _patrol(tmp_path, omega=0.25, s0_upper="[0.6, 0.6]", refine=3)
    assert main(["verify", str(spec), "--out", str(tmp_path / "o")]) == 2 and len(calls) == 2


def test_coarsest_mu_fits_the_contraction():
    """mu0 = "auto": the coarsest candidate whose boxes fit in S_0^ω; the heading of a region
    spanning its period always fits; None when nothing fits."""
    from dqverify.abstractions.regions import coarsest_mu
    lo, hi = np.array([0.0, 0.0, -1.0]), np.array([2.0, 2.0, 1.0])  # S^ω = [0.2, 1.8]^2 x ±0.8

    def boxes(mu):  # moves of ±0.5 in x, boxes reaching 0.05 + 0.2 μ (heading 0.3 + 0.2 μ)
        c = np.array([[1.5, 1.0, 0.0], [0.5, 1.0, 0.0]])
        r = np.array([0.05, 0.05, 0.3]) + 0.2 * mu
        return c - r, c + r
    mu, over = coarsest_mu(lo, hi, 0.2, boxes, candidates=(4.0, 2.0, 1.0, 0.5))
    assert mu == 1.0 and np.allclose(over, [0.15, 0.0, 0.0])  # at 2: 1.5 + 0.45 > 1.8
    assert coarsest_mu(lo, hi, 0.2, boxes, candidates=(4.0, 2.0)) is None
    wide = lambda mu: (boxes(mu)[0] - [0, 0, 5], boxes(mu)[1] + [0, 0, 5])  # noqa: E731
    assert coarsest_mu(lo, hi, 0.2, wide, candidates=(1.0,)) is None
    assert coarsest_mu(lo, hi, 0.2, wide, wrap=2, candidates=(1.0,))[0] == 1.0


@pytest.mark.parametrize("extra, fragment", [
    ('semantics = "bisimulation"', "refinement semantics only"),
    ('quantizer = "log"', "needs the uniform quantizer"),
])
def test_auto_mu0_errors(tmp_path, capsys, extra, fragment):
    spec = _patrol(tmp_path, mu0='"auto"')
    t = spec.read_text()
    if extra.startswith("semantics"):
        t = t.replace('semantics = "refinement"', extra)
    else:
        t = t.replace("[abstraction.dynamic]\n", f"[abstraction.dynamic]\n{extra}\n")
    spec.write_text(t)
    assert main(["check", str(spec)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "mu0" in err


@pytest.mark.e2e
def test_auto_mu0_finds_the_hand_tuned_open_track(tmp_path, caplog):
    """specs/vehicle_open_track.toml with mu0 = "auto" instead of its hand-picked 0.5: μ₀ = 1
    is the coarsest whose boxes fit in S_0^ω, that chain wins nothing, and the loop halves μ
    everywhere (after three enlargements that do not help): the model is the hand-tuned one,
    69,870 states, verified and re-simulated."""
    t = (SPECS / "vehicle_open_track.toml").read_text()
    assert re.search(r"^mu0 = 0.5$", t, flags=re.M)
    t = re.sub(r"^mu0 = 0.5$", 'mu0 = "auto"\nrefine = 4', t, flags=re.M)
    spec = tmp_path / "track.toml"
    spec.write_text(t)
    with caplog.at_level(logging.INFO, logger="dqverify"):
        sol = dq.solve(dq.load_spec(spec))
    assert "mu0 chosen: 1 " in caplog.text
    rounds = sol.refinement
    assert [r.move for r in rounds[:-1]] == ["enlarge"] * 3 + ["finer"]
    assert sol.dm.n_states == 69870 and all(r.mu == 0.5 for r in sol.dm.regions)
    assert sol.verdict == "holds" and sol.certified and sol.trajectory.ok


def _models(spec, change, monkey=None):
    """(from scratch, reusing the first chain's model) over the chain ``change(regions)``."""
    from dqverify.pipeline import _dynamic_model, input_lattice, problem_kernels, regions_of
    p = dq.load_spec(spec)
    kern = problem_kernels(p, {})
    U = input_lattice(p)
    _, regions = regions_of(p, kern)
    first = _dynamic_model(p, regions, kern, U, "refinement")[0]
    new = change(regions)
    scratch = _dynamic_model(p, new, kern, U, "refinement")[0]
    reused = _dynamic_model(p, new, kern, U, "refinement", reuse=first)[0]
    return scratch, reused


def _same(a, b) -> bool:
    return (np.array_equal(a.model.succ_off, b.model.succ_off)
            and np.array_equal(a.model.succ, b.model.succ)
            and np.array_equal(a.model.excluded, b.model.excluded)
            and a.pairs_before_u2 == b.pairs_before_u2
            and np.array_equal(a.region_pairs, b.region_pairs))


@pytest.mark.parametrize("change", [
    lambda r: enlarge(r, [3]),
    lambda r: enlarge(r, [0, 7, 8, len(r) - 1]),
    lambda r: finer(r, [5]),
    lambda r: finer(enlarge(r, [2]), [len(r) - 1]),
    lambda r: list(r),
], ids=["enlarge-one", "enlarge-ends", "finer-one", "both", "none"])
def test_a_rebuild_reuses_the_rows_of_unchanged_regions(tmp_path, change):
    """A round rebuilds only the regions whose own or neighbouring regions changed; the
    model is the one built from scratch, array for array (ids moved to the new offsets)."""
    scratch, reused = _models(_patrol(tmp_path), change)
    assert _same(scratch, reused)


def test_a_rebuild_of_turning_regions_on_an_open_chain_reuses_rows(tmp_path):
    from test_turning_regions import SPEC
    spec = tmp_path / "turn.toml"
    spec.write_text(SPEC)
    scratch, reused = _models(spec, lambda r: enlarge(r, [1]))
    assert _same(scratch, reused)


def test_reusing_a_row_whose_neighbour_changed_is_caught(tmp_path, monkeypatch):
    """Fault injection: reusing the rows of every unchanged region, also those next to a
    changed one (whose handovers changed), gives another model than the scratch build."""
    import dqverify.abstractions.dynamic as D
    real = D._reusable

    def careless(reuse, regions, nxt, prv):
        ok = real(reuse, regions, nxt, prv)
        if reuse is None:
            return ok
        return np.array([np.array_equal(a.lo, b.lo) and np.array_equal(a.hi, b.hi)
                         and a.mu == b.mu for a, b in zip(reuse.regions, regions)])
    monkeypatch.setattr(D, "_reusable", careless)
    scratch, reused = _models(_patrol(tmp_path), lambda r: enlarge(r, [3]))
    assert not _same(scratch, reused)
