"""Tests of the HOA reader and writer (dqverify.io.hoa).

* write -> read round trips give back the same transition table and priorities, hence the
  same language (checked on every lasso word with prefix <= 2 and loop <= 3 letters), for
  hand-made and hypothesis-generated DPAs;
* the priority conversions (parity max/min even/odd, state- and transition-based marks,
  several marks on one transition) keep the language: a DPA is written by an emitter of
  this file in each of those styles, read back, and compared on lassos;
* hand-written texts in the style Spot (``ltl2tgba -D -P``, ``autfilt``) and Owl
  (``ltl2dpa``) print -- GF a & GF b, F G a, a U b, a min-odd automaton, a
  transition-based Buchi automaton, aliases, safety (``Acceptance: 0 t``) -- have the
  language of the property they stand for, checked on lassos by a direct evaluator;
* hostile texts raise AutomatonError naming the line, and random byte mutations of valid
  texts either parse to a DPA or raise AutomatonError, never another exception.
"""
import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from dqverify.errors import AutomatonError, InvalidSpec
from dqverify.games.dpa import DPA, MAX_ATOMS, MAX_STATES
from dqverify.io.hoa import MAX_TEXT, read_hoa, write_hoa


# ----------------------------------------------------------------------------- helpers

def lassos(A, max_prefix=2, max_loop=3):
    letters = range(2 ** A)
    prefixes = [list(p) for n in range(max_prefix + 1)
                for p in itertools.product(letters, repeat=n)]
    loops = [list(l) for n in range(1, max_loop + 1)
             for l in itertools.product(letters, repeat=n)]
    for p in prefixes:
        for l in loops:
            yield p, l


def assert_same_language(d1, d2, **kw):
    assert d1.atoms == d2.atoms
    for p, l in lassos(len(d1.atoms), **kw):
        assert d1.accepts_lasso(p, l) == d2.accepts_lasso(p, l), (p, l)


def assert_language(dpa, prop, **kw):
    """dpa accepts exactly the lassos satisfying the direct evaluator ``prop``."""
    for p, l in lassos(len(dpa.atoms), **kw):
        assert dpa.accepts_lasso(p, l) == prop(p, l), (p, l)


A_BIT, B_BIT = 1, 2           # letter bits of atoms "a" (AP 0) and "b" (AP 1)


@st.composite
def dpas(draw, max_atoms=2, max_states=5, max_prio=6):
    A = draw(st.integers(0, max_atoms))
    Q = draw(st.integers(1, max_states))
    delta = draw(st.lists(st.lists(st.integers(0, Q - 1), min_size=2 ** A, max_size=2 ** A),
                          min_size=Q, max_size=Q))
    prio = draw(st.lists(st.integers(0, max_prio), min_size=Q, max_size=Q))
    init = draw(st.integers(0, Q - 1))
    return DPA(tuple("abcdefghijkl"[:A]), np.array(delta), np.array(prio), init)


def canonical(kind, k):
    """The parity formulas of the HOA specification, built from the outermost set in."""
    mm, eo = kind.split()
    order = list(range(k - 1, -1, -1)) if mm == "max" else list(range(k))
    if k == 0:
        return "t" if kind in ("min even", "max odd") else "f"

    def good(i):
        return (i % 2 == 0) == (eo == "even")

    def f(j):
        i = order[j]
        atom = f"Inf({i})" if good(i) else f"Fin({i})"
        if j == k - 1:
            return atom
        return f"{atom} {'|' if good(i) else '&'} ({f(j + 1)})"
    return f(0)


def emit(dpa, kind="max even", trans=False, extra=None):
    """HOA text of ``dpa`` written with the test's own conventions: priorities p of the
    max-even DPA become colours c of ``parity <kind>``; marks on states, or (``trans``) on
    the edges entering the state of priority p; ``extra`` (a random.Random) adds redundant
    marks that do not change max/min of a mark set."""
    P = int(dpa.priority.max())
    if kind == "max even":
        col, K = (lambda p: p), P + 1
    elif kind == "max odd":
        col, K = (lambda p: p + 1), P + 2
    else:
        M = P if (P % 2 == 0) == (kind == "min even") else P + 1
        col, K = (lambda p: M - p), M + 1

    def marks(p):
        c = col(int(p))
        ms = {c}
        if extra is not None:
            rng = range(c) if kind.startswith("max") else range(c + 1, K)
            ms |= {i for i in rng if extra.random() < 0.3}
        return "{" + " ".join(map(str, sorted(ms))) + "}"

    A = len(dpa.atoms)
    out = ["HOA: v1", f"States: {dpa.n_states}", f"Start: {dpa.initial}",
           " ".join([f"AP: {A}"] + [f'"{a}"' for a in dpa.atoms]),
           f"acc-name: parity {kind} {K}", f"Acceptance: {K} {canonical(kind, K)}",
           "--BODY--"]
    for q in range(dpa.n_states):
        out.append(f"State: {q}" + ("" if trans else f" {marks(dpa.priority[q])}"))
        for s in range(2 ** A):
            t = int(dpa.delta[q, s])
            lab = "&".join(("" if s >> k & 1 else "!") + str(k) for k in range(A)) or "t"
            out.append(f"[{lab}] {t}" + (f" {marks(dpa.priority[t])}" if trans else ""))
    out.append("--END--")
    return "\n".join(out) + "\n"


def read_err(text, **kw):
    with pytest.raises(AutomatonError) as ei:
        read_hoa(text, **kw)
    return str(ei.value)


# ----------------------------------------------------------------------------- writer

def test_canonical_parity_formulas_match_the_specification():
    from dqverify.io.hoa import _parity_formula
    spec = {  # the HOA v1 specification, section "Parity automata"
        ("max even", 1): "Inf(0)",
        ("max even", 2): "Fin(1) & Inf(0)",
        ("max even", 3): "Inf(2) | (Fin(1) & Inf(0))",
        ("max even", 4): "Fin(3) & (Inf(2) | (Fin(1) & Inf(0)))",
        ("max even", 5): "Inf(4) | (Fin(3) & (Inf(2) | (Fin(1) & Inf(0))))",
        ("max odd", 3): "Fin(2) & (Inf(1) | Fin(0))",
        ("min odd", 3): "Fin(0) & (Inf(1) | Fin(2))",
        ("min odd", 4): "Fin(0) & (Inf(1) | (Fin(2) & Inf(3)))",
        ("min even", 2): "Inf(0) | Fin(1)",
        ("min even", 3): "Inf(0) | (Fin(1) & Inf(2))",
        ("max even", 0): "f", ("min odd", 0): "f", ("max odd", 0): "t", ("min even", 0): "t",
    }
    for (kind, k), text in spec.items():
        assert _parity_formula(kind, k) == text


def test_write_layout():
    d = DPA(("a", "b"), np.array([[0, 1, 1, 0], [1, 1, 0, 0]]), np.array([0, 3]), 1,
            names=("start", 'say "hi"'))
    text = write_hoa(d, name="test")
    lines = text.splitlines()
    assert lines[0] == "HOA: v1"
    assert 'name: "test"' in lines
    assert "States: 2" in lines and "Start: 1" in lines
    assert 'AP: 2 "a" "b"' in lines
    assert "acc-name: parity max even 4" in lines
    assert "Acceptance: 4 Fin(3) & (Inf(2) | (Fin(1) & Inf(0)))" in lines
    assert any(l.startswith("properties:") and "deterministic" in l for l in lines)
    assert 'State: 1 "say \\"hi\\"" {3}' in lines
    assert "[!1] 1" in lines and "[1] 0" in lines
    assert lines[-1] == "--END--"
    e = read_hoa(text)
    assert e.names == d.names and e.initial == 1
    assert np.array_equal(e.delta, d.delta) and np.array_equal(e.priority, d.priority)


def test_write_single_priority_accepts_everything():
    d = DPA(("a",), np.array([[0, 0]]), np.array([0]))
    text = write_hoa(d)
    assert "Acceptance: 1 Inf(0)" in text and "State: 0 {0}" in text and "[t] 0" in text
    e = read_hoa(text)
    assert all(e.accepts_lasso(p, l) for p, l in lassos(1))
    d = DPA(("a",), np.array([[0, 0]]), np.array([1]))          # K = 2, rejects all
    e = read_hoa(write_hoa(d))
    assert not any(e.accepts_lasso(p, l) for p, l in lassos(1))


def test_write_no_atoms_and_odd_ap_names():
    d = DPA((), np.array([[1], [0]]), np.array([2, 1]))
    e = read_hoa(write_hoa(d))
    assert e.atoms == () and np.array_equal(e.delta, d.delta)
    d = DPA(('x "quoted"', "back\\slash", "a[x] >= 2"), np.zeros((1, 8), int), np.array([0]))
    e = read_hoa(write_hoa(d))
    assert e.atoms == d.atoms


@settings(max_examples=30, deadline=None)
@given(dpas())
def test_round_trip_random(d):
    text = write_hoa(d)
    e = read_hoa(text)
    assert np.array_equal(e.delta, d.delta)
    assert np.array_equal(e.priority, d.priority)
    assert e.initial == d.initial and e.atoms == d.atoms
    assert_same_language(d, e)


@settings(max_examples=20, deadline=None)
@given(dpas(max_atoms=5, max_states=9, max_prio=15))
def test_round_trip_random_larger(d):
    e = read_hoa(write_hoa(d))
    assert np.array_equal(e.delta, d.delta)
    assert np.array_equal(e.priority, d.priority)
    assert e.initial == d.initial


def test_round_trip_all_lassos_fixed():
    rng = np.random.default_rng(7)
    for _ in range(5):
        Q = 4
        d = DPA(("a", "b"), rng.integers(0, Q, (Q, 4)), rng.integers(0, 5, Q),
                int(rng.integers(0, Q)))
        assert_same_language(d, read_hoa(write_hoa(d)))


# ----------------------------------------------------------------------------- conversions

KINDS = ["max even", "max odd", "min even", "min odd"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(dpas(max_atoms=2, max_states=4, max_prio=5), st.sampled_from(KINDS), st.booleans(),
       st.one_of(st.none(), st.integers(0, 10 ** 6)))
def test_priority_conversions_keep_the_language(d, kind, trans, seed):
    import random
    text = emit(d, kind, trans=trans, extra=None if seed is None else random.Random(seed))
    e = read_hoa(text)
    assert_same_language(d, e, max_prefix=2, max_loop=2)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("trans", [False, True])
def test_priority_conversions_all_lassos(kind, trans):
    import random
    rng = np.random.default_rng(3)
    for i in range(3):
        d = DPA(("a", "b"), rng.integers(0, 3, (3, 4)), rng.integers(0, 6, 3))
        e = read_hoa(emit(d, kind, trans=trans, extra=random.Random(i)))
        assert_same_language(d, e)
        if not trans:
            assert e.n_states == d.n_states        # state-based: no splitting
        else:
            assert e.n_states <= 1 + d.n_states * len(set(d.priority.tolist()))


def test_state_based_max_even_reads_identically():
    d = DPA(("a",), np.array([[1, 0], [1, 1]]), np.array([4, 1]))
    e = read_hoa(emit(d, "max even"))
    assert np.array_equal(e.priority, d.priority) and np.array_equal(e.delta, d.delta)


# ----------------------------------------------------------------------------- Spot / Owl style

GFA_GFB = """HOA: v1
name: "G(F(a)) & G(F(b))"
States: 2
Start: 0
AP: 2 "a" "b"
acc-name: parity min odd 3
Acceptance: 3 Fin(0) & (Inf(1) | Fin(2))
properties: trans-labels explicit-labels trans-acc colored complete
properties: deterministic stutter-invariant
--BODY--
State: 0
[0&1] 0 {1}
[0&!1] 1 {2}
[!0] 0 {2}
State: 1
[1] 0 {1}
[!1] 1 {2}
--END--
"""

FGA = """HOA: v1
name: "FGa"
States: 2
Start: 0
AP: 1 "a"
acc-name: co-Buchi
Acceptance: 1 Fin(0)
properties: trans-labels explicit-labels state-acc complete
properties: deterministic stutter-invariant
--BODY--
State: 0 {0}
[0] 1
[!0] 0
State: 1
[0] 1
[!0] 0
--END--
"""

A_U_B = """HOA: v1
name: "a U b"
States: 2
Start: 1
AP: 2 "a" "b"
acc-name: Buchi
Acceptance: 1 Inf(0)
properties: trans-labels explicit-labels state-acc deterministic
properties: stutter-invariant terminal
--BODY--
State: 0 {0}
[t] 0
State: 1
[1] 0
[0&!1] 1
--END--
"""

MIN_ODD = """HOA: v1
tool: "owl ltl2dpa" "21.0"
name: "(G F a) -> (G F b)"
States: 1
Start: 0
AP: 2 "a" "b"
acc-name: parity min odd 4
Acceptance: 4 Fin(0) & (Inf(1) | (Fin(2) & Inf(3)))
properties: trans-acc trans-labels explicit-labels complete deterministic
--BODY--
State: 0
[1] 0 {1}
[0 & !1] 0 {2}
[!0 & !1] 0 {3}
--END--
"""

TGBA_GFA = """HOA: v1
name: "GFa"
States: 1
Start: 0
AP: 1 "a"
acc-name: Buchi
Acceptance: 1 Inf(0)
properties: trans-labels explicit-labels trans-acc complete
properties: deterministic stutter-invariant
--BODY--
State: 0
[0] 0 {0}
[!0] 0
--END--
"""

ALIASES = """HOA: v1
name: "G(a -> F(b))"
States: 2
Start: 0
AP: 2 "a" "b"
Alias: @a 0
Alias: @b 1
Alias: @req @a & !@b   /* a request that is not granted at once */
acc-name: Buchi
Acceptance: 1 Inf(0)
properties: trans-labels explicit-labels state-acc complete deterministic
--BODY--
State: 0 "G(a -> F b)" {0}
[!@req] 0
[@req] 1
State: 1 "F b & G(a -> F b)"
[@b] 0
[!@b] 1
--END--
"""

SAFETY = """HOA: v1
name: "G!b"
States: 1
Start: 0
AP: 2 "a" "b"
acc-name: all
Acceptance: 0 t
properties: trans-labels explicit-labels state-acc deterministic
--BODY--
State: 0
[!1] 0
--END--
"""

MIN_EVEN_EMPTY = """HOA: v1
name: "FG!b"
States: 1
Start: 0
AP: 2 "a" "b"
acc-name: parity min even 2
Acceptance: 2 Inf(0) | Fin(1)
properties: trans-labels explicit-labels trans-acc complete deterministic
--BODY--
State: 0
[1] 0 {1}
[!1] 0
--END--
"""

RABIN_SPEC = """HOA: v1
States: 2
Start: 0
acc-name: Rabin 1
Acceptance: 2 (Fin(0) & Inf(1))
AP: 2 "a" "b"
--BODY--
State: 0 "a U b"   /* An example of named state */
  [0 & !1] 0 {0}
  [1] 1 {0}
State: 1
  [t] 1 {1}
--END--
"""


def inf(loop, bit):
    return any(x & bit for x in loop)


def a_until_b(prefix, loop):
    for x in prefix + loop:
        if x & B_BIT:
            return True
        if not x & A_BIT:
            return False
    return False


def globally_a_implies_f_b(prefix, loop):
    if inf(loop, B_BIT):
        return True
    word = prefix + loop + loop
    return not any(word[i] & A_BIT and not any(x & B_BIT for x in word[i:])
                   for i in range(len(prefix) + len(loop)))


@pytest.mark.parametrize("text, prop", [
    (GFA_GFB, lambda p, l: inf(l, A_BIT) and inf(l, B_BIT)),
    (FGA, lambda p, l: all(x & A_BIT for x in l)),
    (A_U_B, a_until_b),
    (MIN_ODD, lambda p, l: not inf(l, A_BIT) or inf(l, B_BIT)),
    (TGBA_GFA, lambda p, l: inf(l, A_BIT)),
    (ALIASES, globally_a_implies_f_b),
    (SAFETY, lambda p, l: not any(x & B_BIT for x in p + l)),
    (MIN_EVEN_EMPTY, lambda p, l: not inf(l, B_BIT)),
    (RABIN_SPEC, a_until_b),
], ids=["GFa&GFb", "FGa", "aUb", "min-odd", "tgba-GFa", "aliases", "safety",
        "min-even-unmarked", "spec-rabin1"])
def test_tool_style_texts(text, prop):
    d = read_hoa(text, source="aut.hoa")
    assert_language(d, prop)
    # and the reading survives a round trip through the writer
    assert_same_language(d, read_hoa(write_hoa(d)))


def test_tool_style_details():
    d = read_hoa(A_U_B)
    assert d.atoms == ("a", "b") and d.n_states == 3          # completed with a sink
    assert d.priority[2] == 1 and (d.delta[2] == 2).all()
    d = read_hoa(TGBA_GFA)
    assert d.n_states == 3                                      # initial copy + 2 colours
    d = read_hoa(ALIASES)
    assert d.names == ("G(a -> F b)", "F b & G(a -> F b)") and d.n_states == 2
    d = read_hoa(FGA)
    assert d.n_states == 2 and list(d.priority) == [1, 0]      # co-Buchi = max odd 1


def test_none_acceptance_rejects_everything():
    text = SAFETY.replace("acc-name: all\nAcceptance: 0 t", "acc-name: none\nAcceptance: 0 f")
    d = read_hoa(text)
    assert not any(d.accepts_lasso(p, l) for p, l in lassos(2, 1, 2))


def test_names_and_ap_order():
    d = read_hoa(GFA_GFB.replace('AP: 2 "a" "b"', 'AP: 2 "b" "a"'), names={"a", "b", "c"})
    assert d.atoms == ("b", "a")
    msg = read_err(GFA_GFB, names=["x", "b"])
    assert "'a'" in msg and "b, x" in msg and "line 5" in msg


def test_comments_escapes_unknown_lowercase_headers():
    text = A_U_B.replace("properties: stutter-invariant terminal",
                         'spot.highlight.edges: 1 2\nspot-state-player: 0 1 /* a /* nested */'
                         ' comment */\nmy-header: t f "x" ident 3')
    text = text.replace('AP: 2 "a" "b"', 'AP: 2 "a\\"q" "b\\\\"')
    d = read_hoa(text)
    assert d.atoms == ('a"q', "b\\")
    assert_language(read_hoa(text.replace('"a\\"q" "b\\\\"', '"a" "b"')), a_until_b)


def test_acc_name_consistency():
    ok = FGA.replace("acc-name: co-Buchi", "acc-name: parity max odd 1")
    read_hoa(ok)
    read_hoa(FGA.replace("acc-name: co-Buchi", "acc-name: generalized-co-Buchi 1"))
    read_hoa(FGA.replace("acc-name: co-Buchi", "acc-name: my-own-name 7 x"))
    msg = read_err(FGA.replace("acc-name: co-Buchi", "acc-name: Buchi"))
    assert "line 6" in msg and "contradicts" in msg
    msg = read_err(GFA_GFB.replace("parity min odd 3", "parity max odd 3"))
    assert "line 6" in msg
    msg = read_err(GFA_GFB.replace("parity min odd 3", "parity min odd"))
    assert "line 6" in msg and "parity" in msg


literal = st.tuples(st.booleans(), st.integers(0, 2))
dnf = st.lists(st.lists(literal, min_size=1, max_size=3), min_size=1, max_size=4)


@settings(max_examples=40, deadline=None)
@given(dnf, st.sampled_from(["&", " & "]), st.sampled_from(["|", " | "]))
def test_cube_labels_fast_path_agrees_with_the_general_parser(cubes, amp, bar):
    """Labels made of literals, & and | are read by a fast path; parentheses force the
    general parser: both give the same letters (checked against a direct evaluation)."""
    text = bar.join(amp.join(("!" if neg else "") + str(k) for neg, k in c) for c in cubes)
    letters = [s for s in range(8)
               if any(all(bool(s >> k & 1) != neg for neg, k in c) for c in cubes)]
    for lab in (text, f"({text})", f"{text} | f", f"t & ({text})"):
        hoa = ('HOA: v1\nStates: 2\nStart: 0\nAP: 3 "a" "b" "c"\nAcceptance: 0 t\n'
               f"--BODY--\nState: 0\n[{lab}] 1\nState: 1\n[t] 1\n--END--\n")
        d = read_hoa(hoa)
        assert [s for s in range(8) if d.delta[0, s] == 1] == letters, lab


def test_redundant_overlapping_edges_are_allowed():
    text = A_U_B.replace("[0&!1] 1", "[0&!1] 1\n[0&!1&t] 1")
    assert_language(read_hoa(text), a_until_b)


def test_large_parity_conditions_are_recognised_structurally():
    """Above 12 sets no truth table is built: the canonical formulas are matched."""
    k = 15
    for kind in KINDS:
        for c in (0, 7, k - 1):
            text = (f"HOA: v1\nStates: 1\nStart: 0\nAP: 0\nAcceptance: {k} "
                    f"{canonical(kind, k)}\n--BODY--\nState: 0 {{{c}}}\n[t] 0\n--END--\n")
            d = read_hoa(text)
            good = c % 2 == (0 if kind.endswith("even") else 1)
            assert d.accepts_lasso([], [0]) == good, (kind, c)
    text = (f"HOA: v1\nStates: 1\nStart: 0\nAP: 0\nAcceptance: {k} "
            + " & ".join(f"Inf({i})" for i in range(k)) + "\n--BODY--\nState: 0\n[t] 0\n"
            "--END--\n")
    assert "not supported" in read_err(text)


# ----------------------------------------------------------------------------- refusals

def sub(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


HOSTILE = [
    # (text, line that must be named, word in the message)
    (A_U_B[:A_U_B.index("--END--")], 15, "--END--"),                          # truncated body
    (A_U_B[:A_U_B.index("--BODY--")], 9, "--BODY--"),                         # truncated header
    (sub(A_U_B, "States: 2", "States: 99999999999"), 3, "2^31"),
    (sub(A_U_B, "States: 2", f"States: {MAX_STATES + 1}"), 3, "MAX_STATES"),
    (sub(A_U_B, "[1] 0", "[7] 0"), 14, "atomic proposition 7"),
    (sub(A_U_B, "[1] 0", "[t] 0"), 15, "not deterministic"),                  # targets differ
    (sub(TGBA_GFA, "[!0] 0", "[t] 0"), 13, "acceptance marks"),               # marks differ
    (sub(A_U_B, "[1] 0", "[1] 0&1"), 14, "universal"),
    (sub(A_U_B, "Start: 1", "Start: 1&0"), 4, "conjunction"),
    (sub(A_U_B, "Start: 1", "Start: 1\nStart: 0"), 5, "initial states"),
    (b"HOA: v1\n\xff\xfe\x00junk\x9c", 2, "UTF-8"),
    ("HOA: v1\nStates: 1\x00", 2, "unexpected character"),
    (sub(A_U_B, "[1] 0", "[" + "(" * 150 + "1" + ")" * 150 + "] 0"), 14, "deeper than 100"),
    (sub(A_U_B, "[1] 0", "[" + "!" * 101 + "1] 0"), 14, "deeper than 100"),
    (sub(A_U_B, "[t] 0", "0"), 12, "implicit labels"),
    (sub(A_U_B, "State: 0 {0}", "State: [0] 0 {0}"), 11, "state label"),
    ("HOA: v1\nStates: 1\nStart: 0\nAP: 13" + ' "x"' * 13 + "\nAcceptance: 0 t\n--BODY--\n"
     "State: 0\n[t] 0\n--END--\n", 4, "MAX_ATOMS"),
    (sub(A_U_B, "HOA: v1", "HOA: v2"), 1, "v1"),
    (sub(A_U_B, "HOA: v1", "HOA: v1.1"), 1, "v1"),
    (sub(A_U_B, "acc-name: Buchi\nAcceptance: 1 Inf(0)",
         "Acceptance: 2 Inf(0) & Inf(1)"), 6, "generalized Buchi with 2 sets"),
    (sub(A_U_B, "acc-name: Buchi\nAcceptance: 1 Inf(0)",
         "acc-name: Rabin 2\nAcceptance: 4 (Fin(0) & Inf(1)) | (Fin(2) & Inf(3))"), 7,
     "Rabin with 2 pairs) (acc-name: Rabin 2)"),
    (sub(A_U_B, "acc-name: Buchi\nAcceptance: 1 Inf(0)",
         "acc-name: generalized-Rabin 2 3 2\nAcceptance: 7 (Fin(0)&Inf(1)&Inf(2)&Inf(3))|"
         "(Fin(4)&Inf(5)&Inf(6))"), 7, "generalized-Rabin 2 3 2"),
    (sub(A_U_B, "acc-name: Buchi\nAcceptance: 1 Inf(0)",
         "Acceptance: 4 (Fin(0) | Inf(1)) & (Fin(2) | Inf(3))"), 6, "Streett with 2 pairs"),
    (sub(A_U_B, "Acceptance: 1 Inf(0)", "Acceptance: 1 Inf(!0)"), 7, "complemented"),
    (sub(A_U_B, "State: 0 {0}", "State: 0 {5}"), 11, "set 5"),
    (sub(A_U_B, "acc-name: Buchi", "acc-name: co-Buchi"), 6, "contradicts"),
    (sub(A_U_B, 'name: "a U b"', 'name: "a U b'), 2, "unterminated string"),
    (sub(A_U_B, "[t] 0", "[t] 0 /* open comment"), 12, "unterminated comment"),
    (sub(A_U_B, "[t] 0", "[@x] 0"), 12, "@x"),
    (sub(A_U_B, "AP: 2", "Alias: @x 0\nAlias: @x 1\nAP: 2"), 6, "second time"),
    (sub(A_U_B, "acc-name: Buchi\nAcceptance: 1 Inf(0)\n", ""), 7, "Acceptance"),
    (sub(A_U_B, "AP: 2", "Alphabet: 2 \"p\" \"q\"\nAP: 2"), 5, "Alphabet"),
    (sub(A_U_B, "State: 1\n", "State: 0\n"), 13, "second time"),
    (sub(A_U_B, "States: 2", "States: 3"), 3, "no `State: 2`"),
    (sub(A_U_B, "[1] 0", "[1] 2"), 14, "state 2"),
    (sub(A_U_B, "States: 2", "States: 007"), 3, "leading zero"),
    (sub(A_U_B, "[t] 0", "[t] 0\n--ABORT--"), 13, "ABORT"),
    (A_U_B + A_U_B, 17, "after `--END--`"),
    (sub(A_U_B, "Start: 1\n", ""), 8, "Start"),
    (sub(A_U_B, 'AP: 2 "a" "b"', 'AP: 3 "a" "b"'), 5, "3 atomic propositions"),
    (sub(A_U_B, 'AP: 2 "a" "b"', 'AP: 2 "a" "a"'), 5, "twice"),
    (sub(A_U_B, "[0&!1] 1", "[0&!1 | ] 1"), 15, "expected t, f"),
    (sub(A_U_B, "[0&!1] 1", "[(0&!1] 1"), 15, "closing"),
    (sub(A_U_B, "[0&!1] 1", "[0&!1)] 1"), 15, "matching"),
    (sub(A_U_B, "States: 2", "States: 2\nStates: 2"), 4, "second"),
    (sub(A_U_B, "--BODY--\n", "--BODY--\n[t] 0\n"), 11, "before the first"),
    (sub(A_U_B, "Acceptance: 1 Inf(0)", "Acceptance: 1 Inf(0) Inf(0)"), 7, "Acceptance"),
    ("", 1, "HOA: v1"),
    ("garbage", 1, "HOA: v1"),
]


@pytest.mark.parametrize("text, line, word", HOSTILE, ids=[f"h{i}" for i in range(len(HOSTILE))])
def test_hostile_texts_raise_automaton_error(text, line, word):
    msg = read_err(text, source="evil.hoa")
    assert f"[line {line}]" in msg, msg
    assert word in msg, msg
    assert msg.startswith("evil.hoa: ")


def test_error_types():
    with pytest.raises(AutomatonError) as ei:
        read_hoa("HOA: v2", source="x.hoa")
    assert isinstance(ei.value, InvalidSpec) and isinstance(ei.value, ValueError)
    assert ei.value.file == "x.hoa" and ei.value.key == "line 1"


def test_nondeterministic_spec_example_is_refused():
    text = """HOA: v1
name: "GFa | G(b <-> Xa)"
Start: 0
acc-name: Buchi
Acceptance: 1 Inf(0)
AP: 2 "a" "b"
properties: explicit-labels trans-labels
--BODY--
State: 0
 [t] 1
 [1] 2
 [!1] 3
State: 1 "GFa"
 [0] 1 {0}
 [!0] 1
State: 2 "a & G(b <-> Xa)" {0}
 [0&1] 2
 [0&!1] 3
State: 3 "!a & G(b <-> Xa)" {0}
 [!0&1] 2
 [!0&!1] 3
--END--
"""
    msg = read_err(text)
    assert "line 11" in msg and "line 10" in msg and "not deterministic" in msg


def test_too_long_text():
    msg = read_err("HOA: v1\n" + " " * MAX_TEXT)
    assert str(MAX_TEXT) in msg
    msg = read_err(b"HOA: v1\n" + b" " * MAX_TEXT)
    assert str(MAX_TEXT) in msg


def test_too_many_states_after_splitting():
    n = MAX_STATES // 2 + 10
    body = "".join(f"State: {q}\n[0] {(q + 1) % n} {{0}}\n[!0] {(q + 1) % n}\n"
                   for q in range(n))
    text = (f"HOA: v1\nStates: {n}\nStart: 0\nAP: 1 \"a\"\nAcceptance: 1 Inf(0)\n--BODY--\n"
            f"{body}--END--\n")
    msg = read_err(text)
    assert "MAX_STATES" in msg and "line 5" in msg


def test_max_atoms_is_accepted():
    A = MAX_ATOMS
    text = ("HOA: v1\nStates: 1\nStart: 0\nAP: %d %s\nAcceptance: 0 t\n--BODY--\n"
            "State: 0\n[0 & 11] 0\n--END--\n" % (A, " ".join(f'"p{k}"' for k in range(A))))
    d = read_hoa(text)
    assert d.n_states == 2 and d.n_letters == 2 ** A


def test_label_depth_limit_is_inclusive():
    read_hoa(sub(A_U_B, "[1] 0", "[" + "(" * 100 + "1" + ")" * 100 + "] 0"))
    read_hoa(sub(A_U_B, "[1] 0", "[" + "!" * 100 + "1] 0"))


# ----------------------------------------------------------------------------- fuzzing

SEEDS = [A_U_B.encode(), ALIASES.encode(), GFA_GFB.encode(), MIN_ODD.encode(),
         write_hoa(DPA(("a", "b"), np.array([[0, 1, 2, 0], [1, 1, 0, 2], [2, 0, 1, 1]]),
                       np.array([0, 3, 2]), 1)).encode()]

mutation = st.tuples(st.sampled_from(["flip", "delete", "insert", "truncate", "dup"]),
                     st.integers(0, 10 ** 6), st.integers(0, 255), st.integers(1, 12))


def mutate(data, ops):
    b = bytearray(data)
    for kind, pos, byte, n in ops:
        if not b:
            break
        pos %= len(b)
        if kind == "flip":
            b[pos] = byte
        elif kind == "delete":
            del b[pos:pos + n]
        elif kind == "insert":
            b[pos:pos] = bytes([byte]) * n
        elif kind == "dup":
            b[pos:pos] = b[pos:pos + n]
        else:
            del b[pos:]
    return bytes(b)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(SEEDS), st.lists(mutation, min_size=1, max_size=4),
       st.booleans())
def test_mutations_parse_or_raise_automaton_error(seed, ops, as_str):
    data = mutate(seed, ops)
    text = data.decode("utf-8", "replace") if as_str else data
    try:
        d = read_hoa(text)
    except AutomatonError:
        return
    assert isinstance(d, DPA)
    assert d.n_states <= MAX_STATES
    assert d.delta.min() >= 0 and d.delta.max() < d.n_states


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(SEEDS), st.data())
def test_token_level_mutations(seed, data):
    """Replace one token by another HOA token: exercises the grammar more than bytes."""
    toks = seed.decode().split()
    i = data.draw(st.integers(0, len(toks) - 1))
    toks[i] = data.draw(st.sampled_from(
        ["[", "]", "{", "}", "(", ")", "&", "|", "!", "t", "f", "0", "1", "2", "7",
         "State:", "--BODY--", "--END--", "@a", '"s"', "Inf(0)", "Fin(1)", "Start:",
         "AP:", "x:", "X:", "2147483648", "[t]", "{0}"]))
    try:
        read_hoa(" ".join(toks))
    except AutomatonError:
        pass
