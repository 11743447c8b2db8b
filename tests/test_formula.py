import numpy as np
import pytest
from hypothesis import given, strategies as st

from dqverify.errors import FormulaError, UnsupportedFormula
from dqverify.games.formula import (And, Always, Atom, Const, Eventually, Iff, Implies, Next, Not, Or,
                              Release, Until, classify, label, parse_formula)

NAMES = ["a", "b", "obstacle", "target"]


def test_precedence():
    f = parse_formula("G !obstacle & F target", NAMES)
    assert f == And(Always(Not(Atom("obstacle"))), Eventually(Atom("target")))
    assert parse_formula("a U b U a", NAMES) == Until(Atom("a"), Until(Atom("b"), Atom("a")))
    assert parse_formula("a -> b -> a", NAMES) == Implies(Atom("a"), Implies(Atom("b"), Atom("a")))
    assert parse_formula("a | b & a", NAMES) == Or(Atom("a"), And(Atom("b"), Atom("a")))
    assert parse_formula("!a U b", NAMES) == Until(Not(Atom("a")), Atom("b"))
    assert parse_formula("a && b || true", NAMES) == Or(And(Atom("a"), Atom("b")), Const(True))


@pytest.mark.parametrize("text,col,fragment", [
    ("G !obstacle & F", 16, "unexpected end"),
    ("G (a & b", 9, "expected ')'"),
    ("a b", 3, "expected an operator"),
    ("U a", 1, "needs a left operand"),
    ("a $ b", 3, "unexpected character"),
    ("obstcle", 1, "did you mean 'obstacle'"),
])
def test_errors_name_column(text, col, fragment):
    with pytest.raises(FormulaError) as ei:
        parse_formula(text, NAMES)
    assert ei.value.column == col
    assert fragment in str(ei.value)


def test_unknown_lists_defined_sets():
    with pytest.raises(FormulaError, match="defined sets: a, b, obstacle, target"):
        parse_formula("zzz", NAMES)


def test_classify():
    assert classify(parse_formula("G a")).kind == "safety"
    assert classify(parse_formula("F a")).kind == "reach"
    assert classify(parse_formula("!a U b")).kind == "until"
    assert classify(parse_formula("G !a & F b")).kind == "reach_safe"
    assert classify(parse_formula("G a & G b")).stay == And(Atom("a"), Atom("b"))
    t = classify(parse_formula("G !a & G F b & G F target"))
    assert t.kind == "recurrence" and t.targets == (Atom("b"), Atom("target"))
    assert t.stay == Not(Atom("a"))
    assert classify(parse_formula("G F a")).kind == "recurrence"
    t = classify(parse_formula("F G a & G b & F G target"))
    assert t.kind == "persistence" and t.persist == And(Atom("a"), Atom("target"))
    for bad in ["X a", "F a & F b", "a R b", "G F a & F b", "F G a & G F b", "G (a | F b)"]:
        with pytest.raises(UnsupportedFormula, match="Supported forms"):
            classify(parse_formula(bad))


def test_label_polarity():
    inner = {"a": np.array([True, False, False])}
    outer = {"a": np.array([True, True, False])}
    assert label(Atom("a"), inner, outer, 3).tolist() == [True, False, False]
    assert label(Not(Atom("a")), inner, outer, 3).tolist() == [False, False, True]
    assert label(Not(Not(Atom("a"))), inner, outer, 3).tolist() == [True, False, False]
    # !(a & !a) must be all cells that are surely in a or surely outside: sound, not everything
    assert label(Not(And(Atom("a"), Not(Atom("a")))), inner, outer, 3).tolist() == [True, False, True]


def formulas():
    leaves = st.one_of(st.sampled_from([Atom(n) for n in NAMES]), st.builds(Const, st.booleans()))
    un = [Not, Next, Eventually, Always]
    bi = [And, Or, Implies, Iff, Until, Release]
    return st.recursive(leaves, lambda c: st.one_of(
        st.builds(lambda k, a: k(a), st.sampled_from(un), c),
        st.builds(lambda k, a, b: k(a, b), st.sampled_from(bi), c, c)), max_leaves=12)


@given(formulas())
def test_print_parse_roundtrip(f):
    assert parse_formula(str(f), NAMES) == f
