import casadi as ca
import numpy as np
import pytest
from hypothesis import given, strategies as st

from dqverify.errors import ExpressionError
from dqverify.systems.expr import free_names, parse_expression

x = ca.SX.sym("x")
y = ca.SX.sym("y")
ENV = {"x": x, "y": y, "k": 2.5}


def ev(text, xv=0.7, yv=-1.3):
    e = parse_expression(text, ENV)
    return float(ca.Function("f", [x, y], [e])(xv, yv))


@pytest.mark.parametrize("text,expected", [
    ("1 + 2*3", 7.0),
    ("2^3^2", 512.0),
    ("-2^2", -4.0),
    ("2**3", 8.0),
    ("k*x", 2.5 * 0.7),
    ("sin(x)^2 + cos(x)^2", 1.0),
    ("atan2(y, x)", np.arctan2(-1.3, 0.7)),
    ("if_else(x > 0, 1, 2)", 1.0),
    ("if_else(x == 0.7, 5, 6)", 5.0),
    ("min(x, y) + max(x, y)", 0.7 - 1.3),
    ("abs(y)", 1.3),
    ("pi", np.pi),
    ("1e-3*2", 2e-3),
    (".5 + 5.", 5.5),
    ("(x + y) * (x - y)", 0.7 ** 2 - 1.3 ** 2),
])
def test_values(text, expected):
    assert ev(text) == pytest.approx(expected, rel=1e-14, abs=1e-14)


@pytest.mark.parametrize("text,col", [
    ("__import__('os')", 12),
    ("x +", 4),
    ("x y", 3),
    ("foo(x)", 1),
    ("sin(x, y)", 1),
    ("z + 1", 1),
    ("x; y", 2),
    ("(x", 3),
    ("x.real", 2),
    ("", 1),
    ("lambda: 0", 7),
    ("[x]", 1),
    ("x @ y", 3),
])
def test_rejects_with_column(text, col):
    with pytest.raises(ExpressionError) as ei:
        parse_expression(text, ENV)
    assert ei.value.column == col


def test_unknown_name_suggests():
    with pytest.raises(ExpressionError, match="did you mean 'x'"):
        parse_expression("xx + 1", {"x": x, "xy1": y})


def test_free_names():
    assert free_names("a*sin(b) + pi + c(") == {"a", "b"}


@given(st.text(alphabet="xy+-*/^()<>=!,.0123456789 abcdefghijklmnopqrstuvwz_;[]{}'\"@#$%&|~`",
               max_size=30))
def test_arbitrary_text_parses_or_raises_cleanly(text):
    try:
        e = parse_expression(text, ENV)
    except ExpressionError:
        return
    assert isinstance(e, ca.SX)
