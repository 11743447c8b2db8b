"""LTL → deterministic parity automata (dqverify.games.automata), checked against the
independent lasso-word evaluator tests/oracles/ltl_lasso.py (written without this code)."""

import importlib.util
import itertools
import random
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.errors import ResourceLimit
from dqverify.games.automata import TranslationStats, minimize, normalize_priorities, translate
from dqverify.games.dpa import DPA
from dqverify.games.formula import parse_formula

_PATH = Path(__file__).resolve().parent / "oracles" / "ltl_lasso.py"
_spec = importlib.util.spec_from_file_location("ltl_lasso", _PATH)
O = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("ltl_lasso", O)
_spec.loader.exec_module(O)

WORDS2 = list(O.lassos(["a", "b"], 4))
WORDS3 = list(O.lassos(["a", "b", "c"], 3))


def _agrees(text, atoms, words):
    f = O.parse(text)
    dpa = translate(parse_formula(text), tuple(atoms))
    for pre, loop in words:
        enc = [[dpa.letter({x: True for x in l}) for l in w] for w in (pre, loop)]
        got = dpa.accepts_lasso(*enc)
        want = O.holds(f, pre, loop)
        if got != want:
            return f"{text}: prefix {pre} loop {loop}: automaton {got}, oracle {want}"
    return None


@settings(max_examples=150, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, 11))
def test_random_formulas_two_atoms(rnd, size):
    text = O.to_string(O.random_formula(rnd, ["a", "b"], size))
    assert _agrees(text, ["a", "b"], WORDS2) is None


@settings(max_examples=60, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(3, 10))
def test_random_formulas_three_atoms(rnd, size):
    text = O.to_string(O.random_formula(rnd, ["a", "b", "c"], size))
    assert _agrees(text, ["a", "b", "c"], WORDS3) is None


PATTERNS = [
    "G F a & G F b & G !c",
    "F (a & F (b & F c))",
    "!b U a & F b",
    "F a & G (a -> F b) & G !c",
    "G (a -> (!b U c))",
    "F G a | G F b",
    "(G F a -> G F b) & (G F c -> G !a)",
    "a U (b R c)",
    "X X a <-> F b",
    "G (a -> X (b | X c))",
    "!(a U b) & F G c",
    "G (a <-> X !a)",
]


@pytest.mark.parametrize("text", PATTERNS)
def test_patterns(text):
    assert _agrees(text, ["a", "b", "c"], WORDS3) is None


def _min_states(text):
    return translate(text).n_states


def test_sizes_of_usual_patterns():
    """Sizes documented in docs/ltl.md: exact where the minimal automaton is known."""
    assert _min_states("F a") == 2  # waiting, done: minimal
    assert _min_states("G !o & G F a & G F b") <= 4
    assert _min_states("F (a & F (b & F c))") <= 5
    assert translate("G F a & G F b").priority.max() <= 2
    st = TranslationStats()
    translate("G F a & G F b & G F c & G F d", stats=st)
    assert st.deterministic_buchi and st.safra_states == 0


def test_ten_operator_formulas_translate_or_are_refused():
    """Random formulas of 10 operators: translated (and right on short lassos), or refused with
    ResourceLimit when determinization would exceed its budget — never a wrong automaton.
    Translation times are printed by benchmarks/bench_ltl.py, not asserted."""
    rnd = random.Random(3)
    words = [w for w in WORDS3 if len(w[0]) + len(w[1]) <= 2]
    for _ in range(25):
        text = O.to_string(O.random_formula(rnd, ["a", "b", "c"], 21))
        try:
            assert _agrees(text, ["a", "b", "c"], words) is None
        except ResourceLimit:
            pass


def test_constants_and_atoms_outside():
    t = translate("true")
    assert t.accepts_lasso([], [0])
    f = translate("false")
    assert not f.accepts_lasso([], [0])
    d = translate("F a", ("a", "b"))  # an extra atom that the formula does not use
    assert d.accepts_lasso([2], [1]) and not d.accepts_lasso([], [2])
    with pytest.raises(Exception):
        translate("F z", ("a",))


def test_too_many_atoms():
    text = " & ".join(f"F a{k}" for k in range(13))
    with pytest.raises(ResourceLimit):
        translate(text)


def test_minimize_and_normalize_keep_the_language():
    rng = np.random.default_rng(0)
    for _ in range(50):
        Q = int(rng.integers(1, 7))
        delta = rng.integers(0, Q, size=(Q, 4))
        pri = rng.integers(0, 5, size=Q)
        a = DPA(("a", "b"), delta, pri, 0)
        d2, p2, q0 = minimize(delta, normalize_priorities(delta, pri), 0)
        b = DPA(("a", "b"), d2, p2, q0)
        assert b.n_states <= Q
        for n in range(1, 4):
            for word in itertools.product(range(4), repeat=n):
                for k in range(n):
                    pre, loop = list(word[:k]), list(word[k:])
                    assert a.accepts_lasso(pre, loop) == b.accepts_lasso(pre, loop)


def test_verdicts():
    d = translate("F a")
    v = d.verdicts()
    q = d.run([1])[-1]
    assert v[q] == 1  # after an a: decided true
    g = translate("G a")
    assert g.verdicts()[g.run([0])[-1]] == -1  # after a !a: decided false
    r = translate("G F a")
    assert set(r.verdicts().tolist()) == {0}
