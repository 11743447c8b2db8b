"""The worklist games agree with brute-force fixed points on small random abstractions."""
import numpy as np
from hypothesis import given, settings, strategies as st

from dqverify.abstractions.uniform import TransitionBoxes
from dqverify.abstractions.grid import UniformGrid
from dqverify.games.fixpoints import reach, reach_allowed, safety


@st.composite
def random_boxes(draw):
    n = draw(st.integers(1, 3))
    npts = [draw(st.integers(1, 5)) for _ in range(n)]
    M = draw(st.integers(1, 3))
    per = tuple(draw(st.booleans()) for _ in range(n))
    g = UniformGrid(np.zeros(n), np.ones(n), np.array(npts), per)
    N = g.size
    seed = draw(st.integers(0, 2 ** 31))
    rng = np.random.default_rng(seed)
    lo = np.empty((N * M, n), np.int16)
    hi = np.empty((N * M, n), np.int16)
    for k in range(n):
        if per[k]:  # wrapped boxes: lo in range, hi = lo + width - 1 may pass the end
            lo[:, k] = rng.integers(0, npts[k], N * M)
            hi[:, k] = lo[:, k] + rng.integers(0, npts[k], N * M)
            continue
        a = rng.integers(0, npts[k], N * M)
        b = rng.integers(0, npts[k], N * M)
        lo[:, k] = np.minimum(a, b)
        hi[:, k] = np.maximum(a, b)
    dis = rng.random(N * M) < draw(st.floats(0, 0.5))
    lo[dis, 0] = -1
    tb = TransitionBoxes(g, np.zeros((M, 1)), lo, hi, np.zeros(N, bool))
    target = rng.random(N) < draw(st.floats(0, 0.4))
    safe = rng.random(N) < draw(st.floats(0.3, 1.0))
    domain = rng.random(N) < draw(st.floats(0.3, 1.0))
    return tb, target, safe, domain


def succ_sets(tb):
    N, M = tb.n_cells, tb.n_inputs
    return [[set(tb.successors(i, j).tolist()) if tb.lo[i * M + j, 0] >= 0 else None
             for j in range(M)] for i in range(N)]


def brute_reach(tb, target, domain):
    S = succ_sets(tb)
    N = tb.n_cells
    val = np.where(target, 0, -1)
    k = 0
    while True:
        k += 1
        won = {i for i in range(N) if val[i] >= 0}
        new = [i for i in range(N) if val[i] < 0 and domain[i]
               and any(s is not None and s <= won for s in S[i])]
        if not new:
            return val
        for i in new:
            val[i] = k


def brute_safety(tb, safe):
    S = succ_sets(tb)
    Z = set(np.flatnonzero(safe).tolist())
    while True:
        Z2 = {i for i in Z if any(s is not None and s <= Z for s in S[i])}
        if Z2 == Z:
            return Z
        Z = Z2


@given(random_boxes())
@settings(max_examples=150, deadline=None)
def test_reach_equals_brute_force(data):
    tb, target, safe, domain = data
    res = reach(tb, target, domain=domain)
    bf = brute_reach(tb, target, domain)
    assert np.array_equal(res.winning, bf >= 0)
    # BFS values are the optimal (worst-case) step counts
    assert np.array_equal(res.value, bf)
    # the recorded choice keeps progress: every successor has a smaller value
    S = succ_sets(tb)
    allowed = reach_allowed(tb, res)
    for i in np.flatnonzero(res.value > 0):
        j = res.choice[i]
        assert all(0 <= res.value[c] < res.value[i] for c in S[i][j])
        assert allowed[i, j]
    for i in range(tb.n_cells):
        for j in range(tb.n_inputs):
            if allowed[i, j]:
                assert all(0 <= res.value[c] < res.value[i] for c in S[i][j])


@given(random_boxes())
@settings(max_examples=150, deadline=None)
def test_safety_equals_brute_force(data):
    tb, target, safe, domain = data
    res = safety(tb, safe)
    bf = brute_safety(tb, safe)
    assert set(np.flatnonzero(res.winning).tolist()) == bf
    S = succ_sets(tb)
    good = res.good.reshape(tb.n_cells, tb.n_inputs)
    for i in range(tb.n_cells):
        for j in range(tb.n_inputs):
            expect = i in bf and S[i][j] is not None and S[i][j] <= bf
            assert good[i, j] == expect


from dqverify.checks.certify import certify  # noqa: E402
from dqverify.games.formula import classify, parse_formula  # noqa: E402
from dqverify.games.synthesize import synthesize  # noqa: E402


@given(random_boxes())
@settings(max_examples=100, deadline=None)
def test_certificate_rejects_corrupted_controllers(data):
    tb, target, safe, domain = data
    masks = {"t": target, "s": safe, "d": domain}
    ctrl = synthesize(classify(parse_formula("d U t")), tb, masks, masks)
    keep = domain | target
    assert certify(ctrl, tb, keep).holds
    cand = np.flatnonzero(ctrl.winning[0] & ~target)
    if len(cand):  # claim value 0 at a cell that is no goal
        bad = ctrl.value.copy()
        bad[0, cand[0]] = 0
        ctrl.value, good = bad, ctrl.value
        assert not certify(ctrl, tb, keep).holds
        ctrl.value = good
        ch = ctrl.choice.copy()  # or drop its input
        ctrl.choice[0, cand[0]] = -1
        assert not certify(ctrl, tb, keep).holds
        ctrl.choice = ch
    sc = synthesize(classify(parse_formula("G s")), tb, masks, masks)
    assert certify(sc, tb, safe).holds
    lost = np.flatnonzero(~sc.winning[0])
    if len(lost):  # a cell that cannot be kept safe, claimed winning
        sc.winning[0, lost[0]] = True
        assert not certify(sc, tb, safe).holds
