"""The closed-loop simulation checks what must hold at all times between samples, on every
route (issue #26, item 3): the fixed points' ``stay`` predicate and, for formulas solved
through a parity automaton, the letters that decide the formula false wherever they are read.

Regression: Gol–Lazar–Belta's sequencing formula on the continuous-time double integrator
(tests/data/glb_double_integrator.toml) went through the automaton route with "no violation"
although the flow crosses O2 between samples; the fixed-point route of ``G !(O1 | O2) & F T``
on the same system reported it.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqverify.cli import main
from dqverify.games.automata import task_of, translate
from dqverify.games.dpa import steady_pairs
from dqverify.games.formula import (
    Always,
    And,
    Atom,
    Eventually,
    Implies,
    Not,
    Or,
    Release,
    Until,
    between_samples_obligation,
    letters_between,
    parse_formula,
)

DATA = Path(__file__).resolve().parent / "data"
GLB = DATA / "glb_double_integrator.toml"

O2 = np.array([[-5.0, 1.85], [-4.0, -3.0]])
O1 = np.array([[-10.0, -5.0], [-10.0, -5.0]])


def _inside(box, x):
    return bool(np.all((box[:, 0] <= x) & (x <= box[:, 1])))


def _exact_flow_hits(csv_path, points=101):
    """Points of the exact double-integrator flow (x1' = x2, x2' = u, inputs held per period)
    between the samples of the trajectory file that lie in O1 or O2: an oracle that shares no
    code with the simulation."""
    rows = np.genfromtxt(csv_path, delimiter=",", names=True, dtype=float)
    hits = []
    t = np.linspace(0.0, 1.0, points)
    for r in rows[:-1]:
        x1 = r["x1"] + r["x2"] * t + r["u"] * t * t / 2
        x2 = r["x2"] + r["u"] * t
        for a, b in zip(x1, x2):
            if _inside(O1, np.array([a, b])) or _inside(O2, np.array([a, b])):
                hits.append((a, b))
    return hits


def _run(spec, out, capsys):
    rc = main(["verify", str(spec), "--out", str(out)])
    cap = capsys.readouterr()
    return rc, cap.out + cap.err, json.loads((out / "report.json").read_text())


def test_automaton_route_checks_the_flow_between_samples(tmp_path, capsys):
    rc, out, rep = _run(GLB, tmp_path / "o", capsys)
    assert rep["task"] == "automaton"
    # the exact flow of the run really enters an obstacle between samples ...
    hits = _exact_flow_hits(tmp_path / "o" / "trajectory.csv")
    assert hits, "the regression needs a run whose flow crosses an obstacle"
    # ... and verify says so: exit 3, the summary's simulation line FAILED, the point listed
    assert rc == 3, out[-2000:]
    sim = rep["simulation"]
    assert not sim["ok"] and sim["violations"]
    assert "FAILED" in out.split("simulation of the real dynamics", 1)[1].splitlines()[0]
    first = sim["violations"][0]
    assert abs(first["t"] - round(first["t"])) > 1e-9  # between samples, not at one
    x = np.array(first["state"])
    assert _inside(O1, x) or _inside(O2, x)


def test_fixed_point_route_on_the_same_system_agrees(tmp_path, capsys):
    text = GLB.read_text().replace('formula = "F ((A | B) & F T) & G !(O1 | O2)"',
                                   'formula = "G !(O1 | O2) & F T"')
    spec = tmp_path / "glb_reach.toml"
    spec.write_text(text)
    rc, out, rep = _run(spec, tmp_path / "o", capsys)
    assert rep["task"] == "reach_safe"
    assert rc == 3, out[-2000:]
    x = np.array(rep["simulation"]["violations"][0]["state"])
    assert _inside(O1, x) or _inside(O2, x)


def _fatal(formula, names):
    dpa = translate(parse_formula(formula, names))
    fatal = dpa.fatal_letters()
    return {tuple(sorted(a for k, a in enumerate(dpa.atoms) if s >> k & 1))
            for s in range(dpa.n_letters) if fatal[s]}, dpa


def test_fatal_letters_are_the_invariant_part():
    fatal, dpa = _fatal("F ((A | B) & F T) & G !(O1 | O2)", {"A", "B", "T", "O1", "O2"})
    for s in range(dpa.n_letters):  # exactly the letters with O1 or O2
        names = {a for k, a in enumerate(dpa.atoms) if s >> k & 1}
        assert (tuple(sorted(names)) in fatal) == bool(names & {"O1", "O2"})


@pytest.mark.parametrize("formula", ["!b U a", "F a & F b", "G F a", "G (a -> F b)",
                                     "G !b | F a", "F G !b"])
def test_no_letter_is_fatal_where_the_formula_can_recover(formula):
    fatal, _ = _fatal(formula, {"a", "b"})
    assert fatal == set()


def test_letters_of_matches_letter():
    dpa = translate(parse_formula("F a & G !b & G F c", {"a", "b", "c"}))
    rng = np.random.default_rng(0)
    inside = {a: rng.random(50) < 0.5 for a in dpa.atoms}
    vec = dpa.letters_of(inside, 50)
    one = [dpa.letter({a: bool(inside[a][i]) for a in dpa.atoms}) for i in range(50)]
    assert vec.tolist() == one
    assert dpa.letters_of({}, 3).tolist() == [0, 0, 0]


def test_clearance_to_the_avoided_sets(tmp_path, capsys):
    """report.json's simulation.clearance: the run's smallest distance, over every sub-step,
    to each set the formula avoids at all times. The GLB run enters O2 (0); the response
    example keeps more than the 0.5 margin its exclusion proves."""
    _, _, rep = _run(GLB, tmp_path / "g", capsys)
    cl = rep["simulation"]["clearance"]
    assert set(cl) == {"O1", "O2"} and cl["O2"] == 0.0 and cl["O1"] > 0
    _, _, rep = _run(Path(__file__).resolve().parent.parent / "specs" /
                     "integrator_response.toml", tmp_path / "r", capsys)
    assert set(rep["simulation"]["clearance"]) == {"o"}
    assert rep["simulation"]["clearance"]["o"] > 0.5


def test_distance_to_a_union_of_boxes_against_sampling():
    from dqverify.abstractions.sets import Box, NamedSet
    s = NamedSet("s", (Box((0.0, 0.0), (1.0, 2.0)), Box((3.0, -1.0), (4.0, 0.0))))
    rng = np.random.default_rng(3)
    X = rng.uniform(-2, 6, (200, 2))
    # brute force: the nearest of a fine sample of each box's boundary and interior
    g = np.linspace(0, 1, 401)
    pts = np.vstack([np.column_stack([a + (b - a) * u, c + (d - c) * v])
                     for (a, c), (b, d) in (((0, 0), (1, 2)), ((3, -1), (4, 0)))
                     for u, v in ((g, np.zeros_like(g)), (g, np.ones_like(g)),
                                  (np.zeros_like(g), g), (np.ones_like(g), g))])
    brute = np.min(np.linalg.norm(X[:, None, :] - pts[None], axis=2), axis=1)
    brute[s.contains(X)] = 0.0
    assert np.allclose(s.distance(X), brute, atol=6e-3)


def _glb_proven(tmp_path, initial):
    text = GLB.read_text().replace('initial = [1.0, -6.0]', f'initial = {initial}').replace(
        'between_samples = "sampled"', 'between_samples = "proven"')
    spec = tmp_path / "glb_proven.toml"
    spec.write_text(text)
    return spec


def test_automaton_route_under_proven_refuses_the_crossing(tmp_path, capsys):
    """Under ``between_samples = "proven"`` the automaton route disables every pair whose flow
    pipe may touch O1 or O2 (the formula's G conjunct): from (1, −6) the car cannot brake
    across the band x2 ∈ [−4, −3] without the flow entering O2, so the initial state is not
    winning (exit 1, not a verdict with a crossing); from (−3, −1) it is, and the exact flow
    of the run stays out of both obstacles at every one of 101 points per period."""
    rc, out, rep = _run(_glb_proven(tmp_path, "[1.0, -6.0]"), tmp_path / "a", capsys)
    assert rep["task"] == "automaton"
    assert rep["between_samples"]["guarantee"] == "proven", rep["between_samples"]
    assert rep["between_samples"]["disabled"] > 0
    assert rc == 1, out[-2000:]
    rc, out, rep = _run(_glb_proven(tmp_path, "[-3.0, -1.0]"), tmp_path / "b", capsys)
    assert rc == 0, out[-2000:]
    assert "proven by flow pipes" in out
    assert not _exact_flow_hits(tmp_path / "b" / "trajectory.csv")


# ------------------------------------------------------ the letters between samples (theory)
NAMES = ("a", "b", "c")


def _holds(f, word, loop, i=0):
    """Truth of the F/G/&/|/! formula ``f`` at position i of the lasso word
    ``word[:loop] (word[loop:])^ω`` (a list of dicts name → bool): positions reachable from i
    are i.. and, from the loop on, the whole loop. Written from the LTL semantics alone."""
    n = len(word)
    ahead = list(range(i, n)) + (list(range(loop, i)) if i >= loop else [])
    if isinstance(f, Atom):
        return word[i][f.name]
    if isinstance(f, Not):
        return not _holds(f.arg, word, loop, i)
    if isinstance(f, And):
        return _holds(f.left, word, loop, i) and _holds(f.right, word, loop, i)
    if isinstance(f, Or):
        return _holds(f.left, word, loop, i) or _holds(f.right, word, loop, i)
    if isinstance(f, Implies):
        return not _holds(f.left, word, loop, i) or _holds(f.right, word, loop, i)
    if isinstance(f, Eventually):
        return any(_holds(f.arg, word, loop, j) for j in ahead)
    if isinstance(f, Always):
        return all(_holds(f.arg, word, loop, j) for j in ahead)
    raise AssertionError(f)


_lit = st.sampled_from(NAMES).flatmap(lambda a: st.sampled_from([Atom(a), Not(Atom(a))]))
_pred = st.recursive(_lit, lambda s: st.builds(And, s, s) | st.builds(Or, s, s), max_leaves=3)
_E = st.recursive(_pred, lambda s: (st.builds(And, s, s) | st.builds(Or, s, s)
                                    | st.builds(Eventually, s)
                                    | st.builds(lambda g: Always(Eventually(g)), s)),
                  max_leaves=5)
_fragment = st.builds(lambda p, e: And(Always(p), e), _pred, _E) | _E


@st.composite
def _dense(draw):
    """A dense lasso word (m points per sampling period) and its sampled word (every m-th
    letter): both lengths multiples of m, so sampling a lasso gives a lasso."""
    m = draw(st.integers(1, 4))
    pre, per = draw(st.integers(0, 3)), draw(st.integers(1, 3))
    letters = st.fixed_dictionaries({a: st.booleans() for a in NAMES})
    word = draw(st.lists(letters, min_size=(pre + per) * m, max_size=(pre + per) * m))
    return word, pre * m, word[::m], pre


@settings(max_examples=300, deadline=None)
@given(_fragment, _dense())
def test_truth_at_samples_carries_to_all_times(f, dense):
    """The theorem behind ``between_samples_obligation``: for a formula it accepts, a signal
    whose sampled word satisfies it and which satisfies the obligation at every dense point
    satisfies it at every dense point's time 0 — on random formulas of the fragment and random
    dense lasso words (a brute-force semantics written here)."""
    word, loop, sampled, sloop = dense
    task = task_of(f, "automaton")
    preds, why = between_samples_obligation(task, f)
    assert why is None, (str(f), why)
    if not _holds(f, sampled, sloop):
        return
    if preds and not all(any(_holds(p, word, loop, i) for p in preds)
                         for i in range(len(word))):
        return  # the pipes would have disabled such a run
    assert _holds(f, word, loop), (str(f), word, loop)


@pytest.mark.parametrize("text", ["F G a", "G (a -> F b)", "G (!c | F a)", "(F a -> G !c)"])
def test_the_formulas_outside_the_fragment_really_need_the_letters(text):
    """Each shape outside class E has a dense word that satisfies it at samples, keeps the
    obligation, and still fails it: these go the letters' route (the automaton reads what
    the flow shows between samples, :func:`letters_between`), not the fragment's argument
    (sampled every 2nd point, a dense letter that differs between samples)."""
    f = parse_formula(text, set(NAMES))
    task = task_of(f, "automaton")
    assert between_samples_obligation(task, f)[1] is None and letters_between(task, f)
    def w(a, b, c):
        return {"a": a, "b": b, "c": c}
    word = {"F G a": [w(1, 0, 0), w(0, 0, 0)],            # a only at samples
            "G (a -> F b)": [w(0, 0, 0), w(1, 0, 0)],     # a between samples, never b
            "G (!c | F a)": [w(0, 0, 0), w(0, 0, 1)],     # c between samples, never a
            "(F a -> G !c)": [w(1, 0, 0), w(1, 0, 1)]}[text]  # c between samples
    assert _holds(f, word[::2], 0) and not _holds(f, word, 0)


# ------------------------------------------- the letters between samples through the automaton
def _holds_full(f, word, loop, i=0):
    """:func:`_holds` with U and R: positions from i in lasso order, each once."""
    n = len(word)
    seq = list(range(i, n)) + (list(range(loop, i)) if i >= loop else [])
    if isinstance(f, Until):
        for j in seq:
            if _holds_full(f.right, word, loop, j):
                return True
            if not _holds_full(f.left, word, loop, j):
                return False
        return False
    if isinstance(f, Release):
        return not _holds_full(Until(Not(f.left), Not(f.right)), word, loop, i)
    if isinstance(f, Not):
        return not _holds_full(f.arg, word, loop, i)
    if isinstance(f, And):
        return _holds_full(f.left, word, loop, i) and _holds_full(f.right, word, loop, i)
    if isinstance(f, Or):
        return _holds_full(f.left, word, loop, i) or _holds_full(f.right, word, loop, i)
    if isinstance(f, Eventually):
        return any(_holds_full(f.arg, word, loop, j) for j in seq)
    if isinstance(f, Always):
        return all(_holds_full(f.arg, word, loop, j) for j in seq)
    return _holds(f, word, loop, i)


_ltl = st.recursive(_pred, lambda s: (st.builds(And, s, s) | st.builds(Or, s, s)
                                      | st.builds(Eventually, s) | st.builds(Always, s)
                                      | st.builds(Until, s, s) | st.builds(Release, s, s)),
                    max_leaves=4)


def _mask(letters):
    m = 0
    for s in letters:
        m |= 1 << int(s)
    return m


def _letter(dpa, point):
    return dpa.letter({a: bool(point[a]) for a in dpa.atoms})


@settings(max_examples=300, deadline=None)
@given(_ltl, _dense())
def test_steady_letters_keep_the_verdict(f, dense):
    """The theorem behind :func:`dqverify.games.dpa.steady_pairs`: where every period of a
    dense lasso word shows letters that are steady at the sampled run's automaton state
    (each period: the letters of its dense points, both samples included; landing: the
    next sample's), the dense word satisfies the formula if its sampled word does — on
    random X-free formulas (U, R, F, G, ∧, ∨, ¬) and random dense words, against the brute-force
    semantics written here."""
    word, loop, sampled, sloop = dense
    m = len(word) // len(sampled)
    dpa = translate(f)
    letters = [_letter(dpa, w) for w in word]
    K, L0 = len(sampled), sloop
    q = int(dpa.delta[dpa.initial, letters[0]])
    # follow the sampled run long enough for its states on the loop to repeat
    k = 0
    for _ in range(K + (K - L0) * (dpa.n_states + 1)):
        nxt = k + 1 if k + 1 < K else L0
        a, b = k * m, nxt * m
        period = letters[a:(k + 1) * m] + [letters[b]]
        if not steady_pairs(dpa, [_mask(period)], [_mask([letters[b]])])[0, q]:
            return  # the game would not keep such a pair here
        q = int(dpa.delta[q, letters[b]])
        k = nxt
    if _holds_full(f, sampled, sloop):
        assert _holds_full(f, word, loop), (str(f), word, loop)


@settings(max_examples=150, deadline=None)
@given(_ltl, st.integers(0, 2 ** 32 - 1))
def test_steady_pairs_agrees_with_the_independent_check(f, seed):
    """The game's table (:func:`steady_pairs`, boolean matrices) and the closed-loop check's
    search (``checks.automaton_loop._steady``, Python sets), written apart, agree on random
    automata and letter sets."""
    from dqverify.checks.automaton_loop import _steady
    dpa = translate(f)
    rng = np.random.default_rng(seed)
    A = dpa.n_letters
    shown = [int(rng.integers(1, 2 ** A)) for _ in range(6)]
    landing = [s & int(rng.integers(1, 2 ** A)) or s for s in shown]
    table = steady_pairs(dpa, shown, landing)
    for k in range(len(shown)):
        for q in range(dpa.n_states):
            assert table[k, q] == (_steady(dpa, q, shown[k], landing[k]) == ""), (str(f), k, q)


def test_the_letters_route_is_needed_and_enough():
    """``!b U a`` beside another goal: a flow that touches b between two samples before a
    is caught (its period is not steady at the waiting state); one that reaches a first is
    kept."""
    f = parse_formula("(!b U a) & G F a", {"a", "b"})
    dpa = translate(f)
    none, a, b = (dpa.letter({}), dpa.letter({"a": True}), dpa.letter({"b": True}))
    q = int(dpa.delta[dpa.initial, none])  # waiting for a
    table = steady_pairs(dpa, [_mask([none, b, a]), _mask([none, a])], [_mask([a])] * 2)
    assert not table[0, q] and table[1, q]
