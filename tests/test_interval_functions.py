"""Interval enclosures, function by function, against a high-precision reference.

Every function and operator of the expression language (dqverify.systems.expr) is parsed
from text, evaluated on random intervals by dqverify.systems.interval.interval_eval, and the
enclosure is checked at the interval's endpoints, at random points inside and at the special
points it contains (zero, branch points, the extrema of sin/cos/tan's poles, integers for
floor/ceil/sign) against mpmath at 60 digits: every defined value must lie inside. Points
outside a function's domain (sqrt of a negative number, log of zero, asin beyond ±1, a
fractional power of a negative base, a division by zero) are skipped: the enclosure covers
the function on its domain only (the ``track_undefined`` flag reports such boxes).

The growth bounds and δ-GAS proofs rest on these enclosures; tests/test_faults.py shows that a
narrowed enclosure is caught downstream, this module catches it at the source.
"""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

mp = pytest.importorskip("mpmath")

from dqverify.systems.expr import FUNCTIONS, parse_expression  # noqa: E402
from dqverify.systems.interval import interval_eval  # noqa: E402

mp.mp.dps = 60
PI = math.pi

SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 2.0, PI / 2, -PI / 2, PI, -PI, 3 * PI / 2, 2 * PI,
           1e-300, -1e-300, 1e-12, 700.0, -700.0, 1e6, -1e6, 0.9999999999999999, 3.0, -3.0]


def _mpf(x):
    return mp.mpf(float(x))


def _step(f):
    return lambda *a: f(*a)


def _cmp(op):
    return lambda a, b: mp.mpf(1) if op(a, b) else mp.mpf(0)


# name -> (expression text over x (and y), mpmath reference, domain predicate on the points)
UNARY = {
    "sin": ("sin(x)", mp.sin, None),
    "cos": ("cos(x)", mp.cos, None),
    "tan": ("tan(x)", mp.tan, lambda x: abs(mp.cos(x)) > mp.mpf(10) ** -40),
    "asin": ("asin(x)", mp.asin, lambda x: -1 <= x <= 1),
    "acos": ("acos(x)", mp.acos, lambda x: -1 <= x <= 1),
    "atan": ("atan(x)", mp.atan, None),
    "sinh": ("sinh(x)", mp.sinh, None),
    "cosh": ("cosh(x)", mp.cosh, None),
    "tanh": ("tanh(x)", mp.tanh, None),
    "exp": ("exp(x)", mp.exp, None),
    "log": ("log(x)", mp.log, lambda x: x > 0),
    "sqrt": ("sqrt(x)", mp.sqrt, lambda x: x >= 0),
    "abs": ("abs(x)", abs, None),
    "sign": ("sign(x)", lambda x: mp.mpf(mp.sign(x)), None),
    "floor": ("floor(x)", mp.floor, None),
    "ceil": ("ceil(x)", mp.ceil, None),
    "neg": ("-x", lambda x: -x, None),
    "square": ("x^2", lambda x: x ** 2, None),
    "cube": ("x^3", lambda x: x ** 3, None),
    "inverse square": ("x^-2", lambda x: x ** -2, lambda x: x != 0),
    "half power": ("x^0.5", lambda x: mp.sqrt(x), lambda x: x >= 0),
    # the exponent is the double nearest 1/3, not 1/3
    "third power": ("x^(1/3)", lambda x: mp.power(x, mp.mpf(1 / 3)), lambda x: x >= 0),
    "reciprocal": ("1/x", lambda x: 1 / x, lambda x: x != 0),
}

BINARY = {
    "add": ("x + y", lambda a, b: a + b, None),
    "sub": ("x - y", lambda a, b: a - b, None),
    "mul": ("x * y", lambda a, b: a * b, None),
    "div": ("x / y", lambda a, b: a / b, lambda a, b: b != 0),
    "pow": ("x ^ y", lambda a, b: a ** b, lambda a, b: a > 0 or (a == 0 and b > 0)),
    "atan2": ("atan2(x, y)", mp.atan2, lambda a, b: a != 0 or b != 0),
    "min": ("min(x, y)", min, None),
    "max": ("max(x, y)", max, None),
    "lt": ("x < y", _cmp(lambda a, b: a < b), None),
    "le": ("x <= y", _cmp(lambda a, b: a <= b), None),
    "gt": ("x > y", _cmp(lambda a, b: a > b), None),
    "ge": ("x >= y", _cmp(lambda a, b: a >= b), None),
    "eq": ("x == y", _cmp(lambda a, b: a == b), None),
    "ne": ("x != y", _cmp(lambda a, b: a != b), None),
    "if_else": ("if_else(x < y, sin(x), y * y)",
                lambda a, b: mp.sin(a) if a < b else b * b, None),
}


def test_every_function_of_the_language_is_covered():
    used = {t.split("(")[0] for t, _, _ in list(UNARY.values()) + list(BINARY.values())}
    assert set(FUNCTIONS) <= used | {"abs"}, set(FUNCTIONS) - used


def _intervals():
    """(lo, hi) floats: endpoints from special points and arbitrary floats, widths from zero
    to wide."""
    point = st.one_of(st.sampled_from(SPECIAL),
                      st.floats(-50, 50, allow_nan=False, allow_infinity=False),
                      st.floats(-1.5, 1.5, allow_nan=False, allow_infinity=False))
    width = st.one_of(st.just(0.0), st.sampled_from([1e-9, 1e-3, 0.5, 1.0, PI, 10.0, 100.0]),
                      st.floats(0, 20, allow_nan=False, allow_infinity=False))
    return st.tuples(point, width).map(lambda t: (t[0], t[0] + t[1]))


def _points(lo, hi, rnd):
    pts = [lo, hi, (lo + hi) / 2] + [lo + (hi - lo) * r for r in rnd]
    pts += [s for s in SPECIAL if lo <= s <= hi]
    pts += [float(k) for k in range(math.ceil(lo), math.floor(hi) + 1)][:50]
    k0, k1 = math.ceil(lo / (PI / 2)), math.floor(hi / (PI / 2))
    pts += [k * PI / 2 for k in range(k0, min(k1, k0 + 40) + 1)]
    return [p for p in pts if lo <= p <= hi]


def _enclosure(text, boxes):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    e = parse_expression(text, {"x": x, "y": y})
    f = ca.Function("f", [x, y], [e])
    with np.errstate(all="ignore"):
        out = interval_eval(f, [(np.array([[b[0]]]), np.array([[b[1]]])) for b in boxes])[0]
    return float(out.lo[0, 0]), float(out.hi[0, 0])


def _inside(v, lo, hi):
    if mp.isnan(v) or mp.isinf(v):
        return True  # not a value: the domain predicate decides, overflow is not a point
    lo_ok = lo == -math.inf or _mpf(lo) <= v
    hi_ok = hi == math.inf or v <= _mpf(hi)
    return lo_ok and hi_ok


_SETTINGS = settings(max_examples=120, deadline=None,
                     suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("name", sorted(UNARY))
@_SETTINGS
@given(iv=_intervals(), rnd=st.lists(st.floats(0, 1), min_size=3, max_size=3))
def test_unary_enclosure_contains_the_true_values(name, iv, rnd):
    text, ref, dom = UNARY[name]
    lo, hi = _enclosure(text, [iv, (0.0, 0.0)])
    assert not (math.isnan(lo) or math.isnan(hi)) and lo <= hi, (lo, hi)
    for p in _points(*iv, rnd):
        x = _mpf(p)
        if dom is not None and not dom(x):
            continue
        v = ref(x)
        assert _inside(v, lo, hi), f"{text} at x = {p!r}: {mp.nstr(v, 20)} outside [{lo!r}, {hi!r}]"


@pytest.mark.parametrize("name", sorted(BINARY))
@_SETTINGS
@given(a=_intervals(), b=_intervals(), rnd=st.lists(st.floats(0, 1), min_size=3, max_size=3))
def test_binary_enclosure_contains_the_true_values(name, a, b, rnd):
    text, ref, dom = BINARY[name]
    lo, hi = _enclosure(text, [a, b])
    assert not (math.isnan(lo) or math.isnan(hi)) and lo <= hi, (lo, hi)
    pa, pb = _points(*a, rnd)[:12], _points(*b, rnd[::-1])[:12]
    for p in pa:
        for q in pb:
            x, y = _mpf(p), _mpf(q)
            if dom is not None and not dom(x, y):
                continue
            if name == "pow" and x < 0:
                continue
            v = ref(x, y)
            if isinstance(v, mp.mpc):
                continue
            assert _inside(v, lo, hi), \
                f"{text} at ({p!r}, {q!r}): {mp.nstr(v, 20)} outside [{lo!r}, {hi!r}]"
