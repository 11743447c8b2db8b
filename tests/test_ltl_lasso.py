"""Tests of the lasso-word LTL oracle ``tests/oracles/ltl_lasso.py`` (no dqverify code used).

The oracle will check LTL-to-automaton translations (issue #13), so it is itself checked
three ways: hand-worked examples, algebraic laws of LTL (dualities, expansion laws), and
agreement with a second, deliberately naive evaluator written here straight from the
textbook definitions (bounded look-ahead instead of fixed points), plus invariance under
re-presenting the same infinite word as a different lasso.
"""

import importlib.util
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

_PATH = Path(__file__).resolve().parent / "oracles" / "ltl_lasso.py"
_spec = importlib.util.spec_from_file_location("ltl_lasso", _PATH)
L = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("ltl_lasso", L)
_spec.loader.exec_module(L)

E, A, B, C = frozenset(), frozenset("a"), frozenset("b"), frozenset("c")
AB = frozenset("ab")


def ap(x):
    return ("ap", x)


a, b, c = ap("a"), ap("b"), ap("c")
TRUE, FALSE = ("true",), ("false",)


# --------------------------------------------------------------------------- hand-checked

HAND = [
    # (formula, prefix, loop, expected)
    ("G F a", [], [A], True),
    ("G F a", [], [E], False),
    ("G F a", [A, A], [E], False),          # a only in the prefix
    ("G F a", [], [E, A], True),
    ("G F a", [E, E], [E, A, E], True),
    ("F G a", [E, E], [A], True),
    ("F G a", [], [A, E], False),           # infinitely often a, but not eventually always
    ("F G a", [A], [A, A], True),
    ("F G a", [A, A], [E], False),
    ("a U b", [A, A, B], [E], True),
    ("a U b", [A, E, B], [E], False),       # gap in a before b
    ("a U b", [], [A], False),              # b never comes (strong until)
    ("a U b", [B], [E], True),              # b now: a not needed
    ("a U b", [E], [B], False),
    ("a U b", [], [A, B], True),
    ("X a", [E], [A], True),
    ("X a", [A], [E], False),
    ("X X a", [], [A, E], True),            # position 2 is the loop start again
    ("X X X a", [], [A, E], False),
    ("X a", [E, E], [A], False),
    ("a R b", [], [B], True),               # b forever: never released
    ("a R b", [B, B, AB], [E], True),       # released at 2, b held up to and including it
    ("a R b", [B, B, A], [E], False),       # b missing at the release point
    ("a R b", [B, E], [AB], False),
    ("a R b", [AB], [E], True),             # released immediately
    ("a R b", [], [E], False),
    ("false R b", [], [B, B], True),
    ("false R b", [B], [B, E], False),
    ("G F a & G F b", [], [A, B], True),
    ("G F a & G F b", [], [AB], True),
    ("G F a & G F b", [], [A], False),
    ("G F a & G F b", [B], [A], False),
    ("G F a & G F b", [], [A, E, E, B, E], True),
    ("G F a & G F b", [A, B], [A, E], False),
    ("!b U a & F b", [E, A], [B], True),    # = ((!b) U a) & (F b)
    ("!b U a & F b", [B], [A], False),      # b before a
    ("!b U a & F b", [A], [E], False),      # no b at all
    ("!b U a & F b", [E, E, A, E, B], [E], True),
    ("!b U a & F b", [AB], [E], True),
    ("!b U a & F b", [E], [E, B, A], False),
    ("G (a -> F b)", [], [A], False),
    ("G (a -> F b)", [], [A, B], True),
    ("G (a -> F b)", [A, B], [A], False),   # the a's of the loop are never answered
    ("G (a -> F b)", [A], [E], False),
    ("G (a -> F b)", [], [E], True),        # vacuous
    ("G (a -> F b)", [A, A, B], [E], True),
    ("G (a -> F b)", [], [A, E, E], False),
    ("G (a -> F b)", [A], [B], True),
    ("G (a -> F b)", [], [AB], True),       # F includes the present
    ("true", [], [E], True),
    ("false", [], [AB], False),
    ("a <-> X a", [], [A], True),
    ("a <-> X a", [], [A, E], False),
]


@pytest.mark.parametrize("text,prefix,loop,expected", HAND)
def test_hand_checked(text, prefix, loop, expected):
    assert L.holds(text, prefix, loop) is expected
    assert L.holds(L.parse(text), prefix, loop) is expected


def test_positions_and_wraparound():
    # word: a . (b . a . e)^omega ; positions 0..3, succ(3) = 1
    prefix, loop = [A], [B, A, E]
    assert L.positions("a", prefix, loop) == [True, False, True, False]
    assert L.positions("X b", prefix, loop) == [True, False, False, True]
    assert L.positions("F b", prefix, loop) == [True] * 4
    assert L.positions("G !c", prefix, loop) == [True] * 4
    assert L.positions("a U b", prefix, loop) == [True, True, False, False]
    # word positions past the lasso wrap around the loop
    assert [L.holds("a", prefix, loop, k) for k in range(10)] == \
        [True, False, True, False, False, True, False, False, True, False]


def test_holds_argument_errors():
    with pytest.raises(ValueError, match="loop"):
        L.holds("a", [A], [])
    with pytest.raises(ValueError, match="pos"):
        L.holds("a", [], [A], -1)
    with pytest.raises(ValueError):
        L.holds(("nope", a), [], [A])
    with pytest.raises(ValueError):
        L.holds(("U", a), [], [A])


def test_atoms_size_depth():
    f = L.parse("G (a -> F b) & !c U true")
    assert L.atoms_of(f) == {"a", "b", "c"}
    assert L.atoms_of("true U X false") == frozenset()
    assert L.size("a U !b") == 4
    assert L.depth("a U !b") == 3
    assert L.depth("a") == 1


def test_lassos_enumeration():
    got = list(L.lassos("a", 2))
    # length 1: 2 words x 1 split; length 2: 4 words x 2 splits
    assert len(got) == 2 + 8
    assert all(loop for _, loop in got)
    assert ([], [A]) in got and ([E], [A]) in got


# --------------------------------------------------------------------------- parser

PRECEDENCE = [
    ("a U b U c", ("U", a, ("U", b, c))),
    ("a R b R c", ("R", a, ("R", b, c))),
    ("a R b U c", ("R", a, ("U", b, c))),
    ("a U b R c", ("U", a, ("R", b, c))),
    ("a -> b -> c", ("->", a, ("->", b, c))),
    ("(a -> b) -> c", ("->", ("->", a, b), c)),
    ("a | b & c", ("|", a, ("&", b, c))),
    ("a & b | c", ("|", ("&", a, b), c)),
    ("a & b & c", ("&", ("&", a, b), c)),
    ("a | b | c", ("|", ("|", a, b), c)),
    ("a <-> b <-> c", ("<->", ("<->", a, b), c)),
    ("a <-> b -> c", ("<->", a, ("->", b, c))),
    ("a -> b <-> c", ("<->", ("->", a, b), c)),
    ("a | b -> c & a", ("->", ("|", a, b), ("&", c, a))),
    ("a & b U c", ("&", a, ("U", b, c))),
    ("a U b & c", ("&", ("U", a, b), c)),
    ("a U b | c", ("|", ("U", a, b), c)),
    ("!a U b", ("U", ("!", a), b)),
    ("X a U b", ("U", ("X", a), b)),
    ("F a U G b", ("U", ("F", a), ("G", b))),
    ("!(a U b)", ("!", ("U", a, b))),
    ("F a & G b", ("&", ("F", a), ("G", b))),
    ("G F a", ("G", ("F", a))),
    ("!!a", ("!", ("!", a))),
    ("G (a -> F b)", ("G", ("->", a, ("F", b)))),
    ("G a -> F b", ("->", ("G", a), ("F", b))),
    ("!b U a & F b", ("&", ("U", ("!", b), a), ("F", b))),
    ("a && b || true", ("|", ("&", a, b), TRUE)),
    ("X(a)", ("X", a)),
    ("Xa | aF", ("|", ap("Xa"), ap("aF"))),      # identifiers, not operators
    ("true U false", ("U", TRUE, FALSE)),
    ("  ((a))\t", a),
    ("x_1 R _y", ("R", ap("x_1"), ap("_y"))),
]


@pytest.mark.parametrize("text,tree", PRECEDENCE)
def test_precedence(text, tree):
    assert L.parse(text) == tree


ERRORS = [
    ("", 1, "unexpected end"),
    ("G !obstacle & F", 16, "unexpected end"),
    ("G (a & b", 9, "expected ')'"),
    ("a b", 3, "expected an operator"),
    ("a (b)", 3, "expected an operator"),
    ("a !b", 3, "expected an operator"),
    ("U a", 1, "needs a left operand"),
    ("a & | b", 5, "needs a left operand"),
    ("a)", 2, "unmatched ')'"),
    ("()", 2, "unexpected ')'"),
    ("a $ b", 3, "unexpected character '$'"),
    ("a \u2227 b", 3, "U+2227"),
    ("a\u00a0b", 2, "U+00A0"),
    ("a - b", 3, "unexpected character '-'"),
    ("a <- b", 3, "unexpected character '<'"),
    ("X", 2, "unexpected end"),
    ("a U", 4, "unexpected end"),
]


@pytest.mark.parametrize("text,col,fragment", ERRORS)
def test_parse_errors(text, col, fragment):
    with pytest.raises(ValueError) as ei:
        L.parse(text)
    assert isinstance(ei.value, L.LTLSyntaxError)
    assert ei.value.column == col
    assert fragment in str(ei.value)
    assert f"column {col}" in str(ei.value)


def test_unknown_atom_with_names():
    assert L.parse("a U b", names={"a", "b"}) == ("U", a, b)
    with pytest.raises(ValueError, match=r"unknown atom 'zz' \(allowed: a, b\)"):
        L.parse("a U zz", names=["a", "b"])
    with pytest.raises(TypeError):
        L.parse(None)


def test_deep_inputs_never_recurse():
    deep = "(" * 10_000 + "a" + ")" * 10_000
    with pytest.raises(ValueError, match="more than 10000 tokens"):
        L.parse(deep)
    with pytest.raises(ValueError, match="nested deeper than 100"):
        L.parse(deep, max_tokens=None)
    assert L.parse("(" * 100 + "a" + ")" * 100) == a
    # with every limit off the parser is still iterative
    assert L.parse(deep, max_tokens=None, max_nesting=None, max_depth=None) == a
    with pytest.raises(ValueError, match="deeper than 200"):
        L.parse("!" * 5_000 + "a")
    with pytest.raises(ValueError, match="deeper than 200"):
        L.parse(" U ".join(["a"] * 3_000))
    assert L.depth(L.parse("!" * 199 + "a")) == 200
    with pytest.raises(ValueError, match="deeper than 200"):
        L.parse("!" * 200 + "a")
    # evaluation is iterative too: 10,000 negations / a 5,000-deep until chain
    f = L.parse("!" * 10_000 + "a", max_tokens=None, max_depth=None)
    assert L.depth(f) == 10_001
    assert L.holds(f, [], [A]) is True
    g = L.parse(" U ".join(["a"] * 4_999 + ["b"]), max_depth=None)
    assert L.holds(g, [A, A], [B]) is True
    assert L.holds(g, [A, E], [B]) is False
    assert L.to_string(g).count("U") == 4_999


# --------------------------------------------------------------------------- strategies

LEAVES = st.sampled_from([a, b, c, a, b, c, TRUE, FALSE])


@st.composite
def sized(draw, n):
    if n == 1:
        return draw(LEAVES)
    if n == 2 or draw(st.integers(0, 2)) == 0:
        return (draw(st.sampled_from(L.UNARY)), draw(sized(n - 1)))
    left = draw(st.integers(1, n - 2))
    return (draw(st.sampled_from(L.BINARY)), draw(sized(left)), draw(sized(n - 1 - left)))


formulas = st.integers(1, 12).flatmap(sized)
small = st.integers(1, 6).flatmap(sized)
LETTER = st.frozensets(st.sampled_from("abc"))


@st.composite
def lasso_words(draw, max_len=6):
    prefix = draw(st.lists(LETTER, max_size=max_len - 1))
    loop = draw(st.lists(LETTER, min_size=1, max_size=max_len - len(prefix)))
    return prefix, loop


# --------------------------------------------------------------------------- naive evaluator

def naive_holds(f, prefix, loop, k=0):
    """Definition-level semantics: quantifiers over word positions, with look-ahead bounded
    by n = len(prefix) + len(loop) (from any position, the next n word positions visit every
    reachable lasso position, so the first witness of U/F, or the first violation of G/R, is
    among them)."""
    word = list(prefix) + list(loop)
    n, lp = len(word), len(prefix)

    def canon(i):
        return i if i < n else lp + (i - lp) % len(loop)

    memo = {}

    def ev(g, i):
        i = canon(i)
        key = (id(g), i)
        if key in memo:
            return memo[key]
        op = g[0]
        if op == "ap":
            r = g[1] in word[i]
        elif op == "true":
            r = True
        elif op == "false":
            r = False
        elif op == "!":
            r = not ev(g[1], i)
        elif op == "X":
            r = ev(g[1], i + 1)
        elif op == "F":
            r = any(ev(g[1], j) for j in range(i, i + n))
        elif op == "G":
            r = all(ev(g[1], j) for j in range(i, i + n))
        elif op == "&":
            r = ev(g[1], i) and ev(g[2], i)
        elif op == "|":
            r = ev(g[1], i) or ev(g[2], i)
        elif op == "->":
            r = (not ev(g[1], i)) or ev(g[2], i)
        elif op == "<->":
            r = ev(g[1], i) == ev(g[2], i)
        elif op == "U":
            r = any(ev(g[2], j) and all(ev(g[1], m) for m in range(i, j))
                    for j in range(i, i + n))
        elif op == "R":
            r = all(ev(g[2], j) or any(ev(g[1], m) for m in range(i, j))
                    for j in range(i, i + n))
        else:
            raise AssertionError(op)
        memo[key] = r
        return r

    return ev(f, k)


# --------------------------------------------------------------------------- properties

def same_everywhere(f, g, prefix, loop):
    assert L.positions(f, prefix, loop) == L.positions(g, prefix, loop)


@settings(max_examples=300, deadline=None)
@given(formulas, lasso_words())
def test_agrees_with_naive_semantics(f, w):
    prefix, loop = w
    got = L.positions(f, prefix, loop)
    assert got == [naive_holds(f, prefix, loop, k) for k in range(len(got))]


@settings(max_examples=150, deadline=None)
@given(small, small, lasso_words())
def test_dualities_and_expansion_laws(p, q, w):
    prefix, loop = w
    same_everywhere(("!", ("F", p)), ("G", ("!", p)), prefix, loop)
    same_everywhere(("!", ("G", p)), ("F", ("!", p)), prefix, loop)
    same_everywhere(("!", ("X", p)), ("X", ("!", p)), prefix, loop)
    same_everywhere(("!", ("U", p, q)), ("R", ("!", p), ("!", q)), prefix, loop)
    same_everywhere(("!", ("R", p, q)), ("U", ("!", p), ("!", q)), prefix, loop)
    same_everywhere(("F", p), ("U", TRUE, p), prefix, loop)
    same_everywhere(("G", p), ("R", FALSE, p), prefix, loop)
    same_everywhere(("U", p, q), ("|", q, ("&", p, ("X", ("U", p, q)))), prefix, loop)
    same_everywhere(("R", p, q), ("&", q, ("|", p, ("X", ("R", p, q)))), prefix, loop)
    same_everywhere(("G", p), ("&", p, ("X", ("G", p))), prefix, loop)
    same_everywhere(("F", p), ("|", p, ("X", ("F", p))), prefix, loop)
    same_everywhere(("U", p, q), ("&", ("U", p, q), ("F", q)), prefix, loop)   # strong until
    same_everywhere(("G", ("F", ("G", p))), ("F", ("G", p)), prefix, loop)
    same_everywhere(("F", ("G", ("F", p))), ("G", ("F", p)), prefix, loop)
    same_everywhere(("->", p, q), ("|", ("!", p), q), prefix, loop)
    same_everywhere(("<->", p, q), ("&", ("->", p, q), ("->", q, p)), prefix, loop)
    # the expansion laws at position 0, as stated
    assert L.holds(("U", p, q), prefix, loop) == \
        L.holds(("|", q, ("&", p, ("X", ("U", p, q)))), prefix, loop)
    assert L.holds(("G", p), prefix, loop) == L.holds(("&", p, ("X", ("G", p))), prefix, loop)


def word_values(f, prefix, loop, horizon):
    return [L.holds(f, prefix, loop, k) for k in range(horizon)]


@settings(max_examples=200, deadline=None)
@given(formulas, lasso_words())
def test_invariant_under_representation(f, w):
    """The same infinite word written as a different lasso gives the same truth values at
    every word position."""
    prefix, loop = w
    horizon = 2 * (len(prefix) + 2 * len(loop)) + 1
    ref = word_values(f, prefix, loop, horizon)
    assert word_values(f, prefix + loop, loop, horizon) == ref          # unroll into prefix
    assert word_values(f, prefix, loop + loop, horizon) == ref          # double the loop
    rotated = (prefix + [loop[0]], loop[1:] + [loop[0]])                 # rotate the loop
    assert word_values(f, *rotated, horizon) == ref


@settings(max_examples=150, deadline=None)
@given(formulas, lasso_words())
def test_suffix_semantics(f, w):
    """Truth at position k is truth of the suffix word from k at position 0."""
    prefix, loop = w
    for k in range(len(prefix)):
        assert L.holds(f, prefix, loop, k) == L.holds(f, prefix[k:], loop)
    for j in range(len(loop)):
        assert L.holds(f, prefix, loop, len(prefix) + j) == L.holds(f, [], loop[j:] + loop[:j])
    assert L.holds(("X", f), prefix, loop) == L.holds(f, prefix, loop, 1)


# --------------------------------------------------------------------------- parser properties

_PREC = {"<->": 1, "->": 2, "|": 3, "&": 4, "U": 5, "R": 5}
_RIGHT = {"->", "U", "R"}


def minimal_text(f):
    """Print with as few parentheses as the stated precedence/associativity allows."""
    op = f[0]
    if op == "ap":
        return f[1], 9
    if op in ("true", "false"):
        return op, 9
    if op in L.UNARY:
        s, pr = minimal_text(f[1])
        s = s if pr >= 6 else f"({s})"
        return (f"!{s}" if op == "!" else f"{op} {s}"), 6
    prec = _PREC[op]
    ls, lp = minimal_text(f[1])
    rs, rp = minimal_text(f[2])
    if lp < prec or (lp == prec and op in _RIGHT):
        ls = f"({ls})"
    if rp < prec or (rp == prec and op not in _RIGHT):
        rs = f"({rs})"
    return f"{ls} {op} {rs}", prec


@settings(max_examples=200, deadline=None)
@given(formulas)
def test_print_parse_roundtrip(f):
    assert L.parse(L.to_string(f)) == f
    text, _ = minimal_text(f)
    assert L.parse(text) == f, text


@settings(max_examples=100, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, 40))
def test_random_formula(rng, n):
    f = L.random_formula(rng, ["a", "b"], n)
    assert L.size(f) == n
    assert L.atoms_of(f) <= {"a", "b"}
    assert L.parse(L.to_string(f)) == f
