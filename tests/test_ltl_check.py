"""Tests of the independent LTL model checker ``dqverify/checks/ltl_check.py``.

Verdicts are compared with the lasso-word oracle ``tests/oracles/ltl_lasso.py`` (direct
fixed-point evaluation of LTL on ultimately periodic words, no automata):

1. graphs that are exactly one lasso word (must = may = the letter): the checker's verdict
   equals the oracle's, for random formulas and all small lassos;
2. random small graphs with uncertain letters (must ⊊ may): every counterexample the
   checker returns is a lasso of the graph with possible letters that the oracle says
   violates the formula; and every violating lasso found by brute force (all lasso paths
   up to a length bound, all letter choices) makes the checker fail;
3. the networkx and numba backends agree;
4. dead ends, resource limits, bad input.
"""

import importlib.util
import itertools
import random
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.checks import ltl_check
from dqverify.checks.ltl_check import Buchi, check_ltl, negation_buchi
from dqverify.errors import FormulaError, InvalidSpec, ResourceLimit
from dqverify.games.formula import And, Atom, Next, Not, Until, parse_formula

_PATH = Path(__file__).resolve().parent / "oracles" / "ltl_lasso.py"
_spec = importlib.util.spec_from_file_location("ltl_lasso", _PATH)
L = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("ltl_lasso", L)
_spec.loader.exec_module(L)

ATOMS3 = ["a", "b", "c"]


# --------------------------------------------------------------------------- helpers
def mask(letter, atoms):
    return sum(1 << k for k, a in enumerate(atoms) if a in letter)


def names(m, atoms):
    return frozenset(a for k, a in enumerate(atoms) if m >> k & 1)


def csr(succ_lists):
    off = np.zeros(len(succ_lists) + 1, np.int64)
    off[1:] = np.cumsum([len(s) for s in succ_lists])
    flat = np.array([w for s in succ_lists for w in s], np.int64)
    return off, flat


def lasso_graph(prefix, loop, atoms):
    """The graph that is exactly the word prefix . loop^omega (letters as name sets)."""
    word = [mask(x, atoms) for x in list(prefix) + list(loop)]
    n, k = len(word), len(prefix)
    off, succ = csr([[i + 1] if i + 1 < n else [k] for i in range(n)])
    lw = np.array(word, np.int64)
    return off, succ, lw, lw, np.array([0])


def letters_of(must, may):
    """All letters m with must ⊆ m ⊆ may."""
    free = may & ~must
    bits = [1 << k for k in range(free.bit_length()) if free >> k & 1]
    return [must | sum(c) for r in range(len(bits) + 1) for c in itertools.combinations(bits, r)]


def assert_valid_counterexample(res, oracle_f, atoms, off, succ, must, may, initial):
    """The returned lasso follows edges, uses possible letters and violates the formula."""
    assert not res.holds
    edges = {(v, int(w)) for v in range(len(off) - 1) for w in succ[off[v]:off[v + 1]]}
    path = res.prefix + res.cycle
    letters = res.prefix_letters + res.cycle_letters
    assert len(letters) == len(path)
    for v, m in zip(path, letters):
        assert must[v] & ~m == 0 and m & ~may[v] == 0, "impossible letter"
    if res.why == "dead end":
        assert res.cycle == [] and res.prefix and res.prefix[0] in set(initial.tolist())
        assert all(e in edges for e in zip(res.prefix, res.prefix[1:]))
        assert off[res.prefix[-1] + 1] == off[res.prefix[-1]]
        return
    assert res.cycle, "a lasso needs a cycle"
    assert path[0] in set(initial.tolist())
    assert all(e in edges for e in zip(path, path[1:]))
    assert (res.cycle[-1], res.cycle[0]) in edges
    word_p = [names(m, atoms) for m in res.prefix_letters]
    word_l = [names(m, atoms) for m in res.cycle_letters]
    assert not L.holds(oracle_f, word_p, word_l), "the counterexample satisfies the formula"


def formula_pair(rng, atoms, size):
    """The same random formula for the oracle (tuple AST) and for dqverify (parsed text)."""
    f = L.random_formula(rng, atoms, size)
    text = L.to_string(f)
    return f, parse_formula(text, atoms), text


def small_lassos(atoms, max_prefix, max_loop):
    letters = [frozenset(c) for r in range(len(atoms) + 1)
               for c in itertools.combinations(sorted(atoms), r)]
    for p in range(max_prefix + 1):
        for l in range(1, max_loop + 1):
            for word in itertools.product(letters, repeat=p + l):
                yield list(word[:p]), list(word[p:])


# --------------------------------------------------------------------------- hand-checked
def test_sizes_of_documented_examples():
    assert negation_buchi("!(G F a & G F b & G !o)", ["a", "b", "o"]).n_states <= 12
    assert negation_buchi("!(F (a & F (b & F c)))", ATOMS3).n_states <= 12
    assert negation_buchi("!(G (l -> (!w U c)))", ["l", "w", "c"]).n_states <= 4
    assert negation_buchi("G (a | !a)", ["a"]).n_states == 0  # valid: negation empty
    assert negation_buchi("false", ["a"]).n_states == 1


HAND = [
    # (formula, successors, must, may, initial, holds)
    ("G F a", [[1], [0]], [1, 0], [1, 0], [0], True),
    ("F G a", [[1], [0]], [1, 0], [1, 0], [0], False),
    ("G a", [[1], [0]], [1, 0], [1, 0], [0], False),
    ("G (a -> X !a)", [[1], [0]], [1, 0], [1, 0], [0], True),
    ("G (a -> X a)", [[1], [0]], [1, 0], [1, 0], [0], False),
    # uncertain letter: {} and {a} both possible
    ("G (a | !a)", [[0]], [0], [1], [0], True),
    ("F a", [[0]], [0], [1], [0], False),
    ("G !a", [[0]], [0], [1], [0], False),
    ("X true", [[0]], [0], [0], [0], True),
    ("X false", [[0]], [0], [0], [0], False),
    # letters chosen independently at each visit: a self-loop can alternate
    ("G a | G !a", [[0]], [0], [1], [0], False),
    ("F G a | F G !a", [[0]], [0], [1], [0], False),
    ("G F a", [[0, 1], [0]], [0, 1], [0, 1], [0], False),  # 0 -> 0 forever
    ("G F a", [[1], [0, 1]], [0, 1], [0, 1], [0], True),
    ("!a U a", [[1], [1]], [0, 1], [0, 1], [0], True),
    ("a R !a", [[0]], [0], [0], [0], True),
    ("(a <-> X a) -> X a", [[1], [1]], [1, 1], [1, 1], [0], True),
]


@pytest.mark.parametrize("backend", ["networkx", "numba"])
@pytest.mark.parametrize("text,succs,must,may,initial,expected", HAND)
def test_hand(text, succs, must, may, initial, expected, backend):
    atoms = ["a"]
    off, succ = csr(succs)
    must, may, initial = np.array(must), np.array(may), np.array(initial)
    res = check_ltl(parse_formula(text, atoms), atoms, off, succ, must, may, initial,
                    backend=backend)
    assert res.holds == expected
    assert res.backend == backend
    if not expected:
        assert_valid_counterexample(res, L.parse(text), atoms, off, succ, must, may, initial)
    else:
        assert res.why == "" and res.prefix == res.cycle == []


def test_patrol_example():
    # a 3-cycle l -> w -> c -> l: every l is followed by c without w in between? no: w first
    atoms = ["l", "w", "c"]
    off, succ = csr([[1], [2], [0]])
    lw = np.array([1, 2, 4])
    assert not check_ltl("G (l -> (!w U c))", atoms, off, succ, lw, lw, [0]).holds
    off, succ = csr([[2], [0], [1]])  # l -> c -> w -> l
    assert check_ltl("G (l -> (!w U c))", atoms, off, succ, lw, lw, [0]).holds
    res = check_ltl("G F l & G F w & G !c", atoms, off, succ, lw, lw, [0])
    assert not res.holds and 2 in res.prefix + res.cycle


def test_deep_formula_no_recursion():
    # 200 nested X (built directly: the parser limits prefix nesting) on a lasso
    f, o = Atom("a"), ("ap", "a")
    for _ in range(199):
        f, o = Next(f), ("X", o)
    atoms = ["a"]
    for k in (150, 199, 250):
        word = [frozenset()] * k + [frozenset("a")]
        off, succ, lw, _, init = lasso_graph(word, [frozenset()], atoms)
        assert check_ltl(f, atoms, off, succ, lw, lw, init).holds == L.holds(o, word,
                                                                             [frozenset()])
    # long left-associative chain a & a & ... (200 deep) and nested negations
    text = " & ".join(["a"] * 150)
    g = Not(Not(parse_formula(text, atoms)))
    for _ in range(50):
        g = Not(Not(g))
    off, succ = csr([[0]])
    assert check_ltl(g, atoms, off, succ, [1], [1], [0]).holds
    assert not check_ltl(g, atoms, off, succ, [0], [1], [0]).holds


# --------------------------------------------------------------------------- (1) lassos
def _check_all_lassos(rng, natoms, size, max_prefix, max_loop, sample=None):
    atoms = ATOMS3[:natoms]
    f, ast, text = formula_pair(rng, atoms, size)
    nba = negation_buchi(ast, atoms)
    ws = list(small_lassos(atoms, max_prefix, max_loop))
    if sample is not None:
        ws = rng.sample(ws, min(sample, len(ws)))
    for prefix, loop in ws:
        off, succ, lw, _, init = lasso_graph(prefix, loop, atoms)
        res = check_ltl(nba, atoms, off, succ, lw, lw, init, backend="numba")
        expected = L.holds(f, prefix, loop)
        assert res.holds == expected, (text, prefix, loop)
        if not expected:
            assert res.prefix_letters + res.cycle_letters  # letters forced: must = may
            assert_valid_counterexample(res, f, atoms, off, succ, lw, lw, init)


@settings(max_examples=10, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, 9))
def test_lasso_graphs_two_atoms_exhaustive(rng, size):
    # all lassos with prefix <= 2 and loop <= 3 over 2 atoms (1764 words)
    _check_all_lassos(rng, 2, size, 2, 3)


@settings(max_examples=6, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, 9))
def test_lasso_graphs_three_atoms(rng, size):
    # three atoms: all lassos with prefix <= 1 and loop <= 2 (648 words) ...
    _check_all_lassos(rng, 3, size, 1, 2)
    # ... and a sample of those with prefix <= 2 and loop <= 3 (42632 words)
    _check_all_lassos(rng, 3, size, 2, 3, sample=300)


@settings(max_examples=25, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, 12))
def test_automaton_accepts_exactly_the_violations(rng, size):
    atoms = ATOMS3
    f, ast, text = formula_pair(rng, atoms, size)
    nba = negation_buchi(ast, atoms)
    for prefix, loop in rng.sample(list(L.lassos(atoms, 3)), 150):
        assert nba.accepts(prefix, loop) == (not L.holds(f, prefix, loop)), (text, prefix, loop)


# --------------------------------------------------------------------------- (2) graphs
def _random_graph(rng, V, natoms, dead_ok=False):
    succs = []
    for v in range(V):
        k = rng.randint(0 if dead_ok else 1, min(V, 3))
        succs.append(sorted(rng.sample(range(V), k)))
    full = (1 << natoms) - 1
    must = [rng.randint(0, full) for _ in range(V)]
    may = [m | (rng.randint(0, full) if rng.random() < 0.6 else 0) for m in must]
    initial = sorted(rng.sample(range(V), rng.randint(1, min(V, 2))))
    off, succ = csr(succs)
    return off, succ, np.array(must), np.array(may), np.array(initial), succs


def _brute_force_violation(f, atoms, succs, must, may, initial, max_len):
    """A violating lasso (path, k, letters) with at most max_len positions, or None."""
    paths = [[v] for v in initial.tolist()]
    while paths:
        path = paths.pop()
        v = path[-1]
        for k in range(len(path)):
            if path[k] in succs[v]:
                choices = [letters_of(int(must[u]), int(may[u])) for u in path]
                for word in itertools.product(*choices):
                    ws = [names(m, atoms) for m in word]
                    if not L.holds(f, ws[:k], ws[k:]):
                        return path, k, word
        if len(path) < max_len:
            paths.extend(path + [w] for w in succs[v])
    return None


@settings(max_examples=60, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, 3), st.integers(1, 8),
       st.integers(1, 2))
def test_random_graphs_against_brute_force(rng, V, size, natoms):
    atoms = ATOMS3[:natoms]
    off, succ, must, may, initial, succs = _random_graph(rng, V, natoms)
    f, ast, text = formula_pair(rng, atoms, size)
    res = {b: check_ltl(ast, atoms, off, succ, must, may, initial, backend=b)
           for b in ("networkx", "numba")}
    assert res["networkx"].holds == res["numba"].holds
    for r in res.values():
        if not r.holds:
            assert_valid_counterexample(r, f, atoms, off, succ, must, may, initial)
    bad = _brute_force_violation(f, atoms, succs, must, may, initial, max_len=4)
    if bad is not None:
        assert not res["numba"].holds, (text, succs, must, may, initial, bad)
    if res["numba"].holds:
        assert bad is None


def test_brute_force_exact_on_tiny_products():
    # when 2 * (graph nodes) * (automaton states) <= the brute-force bound, the bounded
    # search is complete: a reachable accepting product cycle has a lasso with prefix <
    # V*Q and cycle <= V*Q, hence at most 2*V*Q positions.
    rng = random.Random(7)
    checked = 0
    for _ in range(400):
        V = rng.randint(1, 2)
        off, succ, must, may, initial, succs = _random_graph(rng, V, 1)
        f, ast, text = formula_pair(rng, ["a"], rng.randint(1, 6))
        nba = negation_buchi(ast, ["a"])
        bound = 2 * V * nba.n_states
        if bound > 6:
            continue
        checked += 1
        bad = _brute_force_violation(f, ["a"], succs, must, may, initial, max_len=max(bound, 1))
        assert check_ltl(nba, ["a"], off, succ, must, may, initial).holds == (bad is None), text
    assert checked > 50


# --------------------------------------------------------------------------- (3) backends
@settings(max_examples=30, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(2, 60), st.integers(1, 14))
def test_backends_agree(rng, V, size):
    atoms = ATOMS3
    off, succ, must, may, initial, _ = _random_graph(rng, V, 3)
    f, ast, text = formula_pair(rng, atoms, size)
    nba = negation_buchi(ast, atoms)
    a = check_ltl(nba, atoms, off, succ, must, may, initial, backend="networkx")
    b = check_ltl(nba, atoms, off, succ, must, may, initial, backend="numba")
    saved = ltl_check.DENSE_INDEX_LIMIT
    try:  # the product's hash-table node index (used for huge V x Q) builds the same graph
        ltl_check.DENSE_INDEX_LIMIT = -1
        c = check_ltl(nba, atoms, off, succ, must, may, initial, backend="numba")
    finally:
        ltl_check.DENSE_INDEX_LIMIT = saved
    assert (a.holds, a.why, a.product_nodes, a.product_edges) == \
        (b.holds, b.why, b.product_nodes, b.product_edges)
    assert (b.holds, b.prefix, b.cycle, b.prefix_letters, b.cycle_letters, b.product_edges) == \
        (c.holds, c.prefix, c.cycle, c.prefix_letters, c.cycle_letters, c.product_edges)
    for r in (a, b):
        if not r.holds:
            assert_valid_counterexample(r, f, atoms, off, succ, must, may, initial)
            # both pick the same accepting product node: same prefix
            assert a.prefix == b.prefix


def _ring(V, rng):
    """A ring with chords; letter a everywhere except at a few nodes (uncertain there)."""
    succs = [[(v + 1) % V, (v * 7 + 3) % V] for v in range(V)]
    off, succ = csr(succs)
    must = np.ones(V, np.int64)
    may = np.ones(V, np.int64) | 2
    holes = rng.sample(range(V), 3)
    must[holes] = 0
    return off, succ, must, may


def test_auto_backend_and_large_product(monkeypatch):
    rng = random.Random(1)
    atoms = ["a", "b"]
    V = 120_000
    off, succ, must, may = _ring(V, rng)
    res = check_ltl("F G a", atoms, off, succ, must, may, [0])
    assert res.product_edges >= ltl_check.NX_EDGE_LIMIT and res.backend == "numba"
    assert not res.holds
    assert_valid_counterexample(res, L.parse("F G a"), atoms, off, succ, must, may,
                                np.array([0]))
    assert check_ltl("G F (a | !a)", atoms, off, succ, must, may, [0]).holds
    # same verdicts on a medium graph with both backends; auto follows the edge limit
    off, succ, must, may = _ring(3000, rng)
    for text in ("F G a", "G F a", "G (!a -> X a)", "G (b -> X X !b)", "G F b -> F G a"):
        r = {be: check_ltl(text, atoms, off, succ, must, may, [0, 5], backend=be)
             for be in ("networkx", "numba")}
        assert r["networkx"].holds == r["numba"].holds, text
        for x in r.values():
            if not x.holds:
                assert_valid_counterexample(x, L.parse(text), atoms, off, succ, must, may,
                                            np.array([0, 5]))
    # the hash-table node index on the large product (rehashed many times on the way)
    monkeypatch.setattr(ltl_check, "DENSE_INDEX_LIMIT", -1)
    big = _ring(V, random.Random(1))
    h = check_ltl("F G a", atoms, *big, [0])
    assert (h.holds, h.product_nodes, h.product_edges, h.prefix, h.cycle) == \
        (res.holds, res.product_nodes, res.product_edges, res.prefix, res.cycle)
    monkeypatch.setattr(ltl_check, "NX_EDGE_LIMIT", 10)
    assert check_ltl("G F a", atoms, off, succ, must, may, [0]).backend == "numba"
    monkeypatch.setattr(ltl_check, "NX_EDGE_LIMIT", 10**9)
    assert check_ltl("G F a", atoms, off, succ, must, may, [0]).backend == "networkx"


# --------------------------------------------------------------------------- (4) edge cases
@pytest.mark.parametrize("backend", ["auto", "networkx", "numba"])
def test_dead_end(backend):
    atoms = ["a"]
    off, succ = csr([[1], [2, 3], [], [3]])
    must = np.array([0, 1, 0, 0])
    res = check_ltl("G (a | !a)", atoms, off, succ, must, must, [0], backend=backend)
    assert not res.holds and res.why == "dead end"
    assert res.prefix == [0, 1, 2] and res.cycle == [] and res.prefix_letters == [0, 1, 0]
    assert_valid_counterexample(res, L.parse("true"), atoms, off, succ, must, must,
                                np.array([0]))
    # unreachable dead ends do not matter
    assert check_ltl("G (a | !a)", atoms, off, succ, must, must, [3], backend=backend).holds
    # a dead end reported even when the formula is violated elsewhere
    assert check_ltl("false", atoms, off, succ, must, must, [0]).why == "dead end"


def test_empty_initial_and_valid_formula():
    atoms = ["a"]
    off, succ = csr([[0]])
    assert check_ltl("false", atoms, off, succ, [0], [0], []).holds
    r = check_ltl("G F a | F G !a", atoms, off, succ, [0], [1], [0])
    assert r.holds and r.nba_states == 0


def test_resource_limits():
    atoms = ["a", "b", "c"]
    with pytest.raises(ResourceLimit, match="more than 3 states"):
        negation_buchi("G F a & G F b & G F c", atoms, max_states=3)
    off, succ = csr([[1], [2], [0]])
    with pytest.raises(ResourceLimit, match="more than 2 states"):
        check_ltl("G F a & G F b", atoms, off, succ, [0, 0, 0], [7, 7, 7], [0],
                  max_nba_states=2)
    with pytest.raises(ResourceLimit, match=r"more than 5 edges.*limit 5"):
        check_ltl("G F a & G F b", atoms, off, succ, [0, 0, 0], [7, 7, 7], [0],
                  max_product_edges=5)
    assert ltl_check.MAX_NBA_STATES == 100_000
    assert ltl_check.MAX_PRODUCT_EDGES == 50_000_000


def test_unknown_atoms_and_bad_input():
    off, succ = csr([[0]])
    with pytest.raises(FormulaError, match="'z'"):
        check_ltl(And(Atom("a"), Atom("z")), ["a"], off, succ, [0], [0], [0])
    with pytest.raises(FormulaError, match="unknown set 'z'"):
        check_ltl("a U z", ["a"], off, succ, [0], [0], [0])
    with pytest.raises(FormulaError):
        negation_buchi(Until(Atom("q"), Atom("a")), ["a"])
    with pytest.raises(InvalidSpec, match="subset"):
        check_ltl("a", ["a"], off, succ, [1], [0], [0])
    with pytest.raises(InvalidSpec, match="beyond"):
        check_ltl("a", ["a"], off, succ, [0], [2], [0])
    with pytest.raises(InvalidSpec, match="successor"):
        check_ltl("a", ["a"], off, [3], [0], [0], [0])
    with pytest.raises(InvalidSpec, match="initial"):
        check_ltl("a", ["a"], off, succ, [0], [0], [1])
    with pytest.raises(InvalidSpec, match="backend"):
        check_ltl("a", ["a"], off, succ, [0], [0], [0], backend="spot")
    with pytest.raises(InvalidSpec, match="atoms"):
        check_ltl(negation_buchi("a", ["a"]), ["a", "b"], off, succ, [0], [0], [0])
    with pytest.raises(InvalidSpec, match="duplicate"):
        negation_buchi("a", ["a", "a"])


def test_buchi_describe():
    nba = negation_buchi("G (l -> (!w U c))", ["l", "w", "c"])
    assert isinstance(nba, Buchi)
    text = "\n".join(nba.describe(q) for q in range(nba.n_states))
    assert "accepting" in text and "next" in text
