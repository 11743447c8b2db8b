"""A small, safe expression language for dynamics and growth bounds.

Spec files write right-hand sides such as ``"v*cos(alpha + theta)/cos(alpha)"``.
They are parsed here by a hand-written recursive-descent parser into casadi SX
expressions; file text is never evaluated as Python.

Grammar (lowest precedence first)::

    expr    := cmp
    cmp     := sum [("<" | "<=" | ">" | ">=" | "==" | "!=") sum]
    sum     := product (("+" | "-") product)*
    product := unary (("*" | "/") unary)*
    unary   := ("-" | "+") unary | power
    power   := atom [("^" | "**") unary]          (right associative)
    atom    := NUMBER | NAME | NAME "(" [expr ("," expr)*] ")" | "(" expr ")"

Limits (untrusted input, see ``docs/security.md``): at most :data:`MAX_TOKENS` tokens and
:data:`MAX_NESTING` levels of nesting (parentheses, function arguments, prefix signs and
exponents), so parsing never depends on Python's recursion limit; a numeric literal must
be a finite double.

Names are looked up in the environment given by the caller (states, inputs,
parameters, definitions) and in the constants ``pi`` and ``e``. Functions are
those of :data:`FUNCTIONS`; ``if_else(c, a, b)`` selects by a comparison.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass

import casadi as ca

from ..errors import ExpressionError

__all__ = ["FUNCTIONS", "CONSTANTS", "MAX_TOKENS", "MAX_NESTING", "parse_expression",
           "folded_away", "depends_on",
           "free_names"]

#: most tokens in one expression (a right-hand side of a few hundred terms is ~2,000)
MAX_TOKENS = 20_000
#: deepest nesting of parentheses, calls, prefix signs and exponents
MAX_NESTING = 100

CONSTANTS = {"pi": math.pi, "e": math.e}

# name -> (arity, builder)
FUNCTIONS = {
    "sin": (1, ca.sin),
    "cos": (1, ca.cos),
    "tan": (1, ca.tan),
    "asin": (1, ca.asin),
    "acos": (1, ca.acos),
    "atan": (1, ca.atan),
    "atan2": (2, ca.atan2),
    "sinh": (1, ca.sinh),
    "cosh": (1, ca.cosh),
    "tanh": (1, ca.tanh),
    "exp": (1, ca.exp),
    "log": (1, ca.log),
    "sqrt": (1, ca.sqrt),
    "abs": (1, ca.fabs),
    "sign": (1, ca.sign),
    "floor": (1, ca.floor),
    "ceil": (1, ca.ceil),
    "min": (2, ca.fmin),
    "max": (2, ca.fmax),
    "if_else": (3, lambda c, a, b: ca.if_else(c, a, b)),
}

_TOKEN = re.compile(
    r"[ \t\r\n]*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z_0-9]*)"
    r"|(?P<op>\*\*|<=|>=|==|!=|[-+*/^(),<>]))"
)


@dataclass(frozen=True)
class _Tok:
    kind: str  # "num", "name", "op", "end"
    text: str
    col: int  # 1-based


def _tokenize(text: str) -> list[_Tok]:
    toks = []
    pos = 0
    n = len(text)
    while pos < n:
        if text[pos] in " \t\r\n":
            pos += 1
            continue
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            ch = text[pos]
            what = (f"non-ASCII character U+{ord(ch):04X} (only ASCII is accepted: look-alikes "
                    "of operators and names are refused)" if not ch.isascii()
                    else f"unexpected character {ch!r}")
            raise ExpressionError(what, text=text, column=pos + 1)
        kind = m.lastgroup
        start = m.start(kind)
        if len(toks) >= MAX_TOKENS:
            raise ExpressionError(f"expression too long: more than {MAX_TOKENS} tokens",
                                  text=text[:start + 1][-60:], column=min(start + 1, 60))
        toks.append(_Tok(kind, m.group(kind), start + 1))
        pos = m.end()
    toks.append(_Tok("end", "", n + 1))
    return toks


class _Parser:
    def __init__(self, text, env, allowed_functions):
        self.text = text
        self.toks = _tokenize(text)
        self.i = 0
        self.env = env
        self.functions = allowed_functions
        self.names = set()
        self.depth = 0

    def enter(self):
        """One more level of nesting; refused past MAX_NESTING (no recursion-limit crash)."""
        self.depth += 1
        if self.depth > MAX_NESTING:
            self.error(f"expression nested too deeply (more than {MAX_NESTING} levels of "
                       "parentheses, calls, signs or exponents)")

    # -- helpers -----------------------------------------------------------
    def peek(self):
        return self.toks[self.i]

    def take(self):
        t = self.toks[self.i]
        self.i += 1
        return t

    def error(self, msg, tok=None):
        tok = tok or self.peek()
        raise ExpressionError(msg, text=self.text, column=tok.col)

    def expect(self, op):
        t = self.peek()
        if t.kind == "op" and t.text == op:
            return self.take()
        found = "end of expression" if t.kind == "end" else repr(t.text)
        self.error(f"expected {op!r}, found {found}")

    # -- grammar -----------------------------------------------------------
    def parse(self):
        if self.peek().kind == "end":
            self.error("empty expression")
        e = self.cmp()
        t = self.peek()
        if t.kind != "end":
            self.error(f"unexpected {t.text!r} after a complete expression")
        return e

    def cmp(self):
        self.enter()
        a = self.sum()
        t = self.peek()
        if t.kind == "op" and t.text in ("<", "<=", ">", ">=", "==", "!="):
            self.take()
            b = self.sum()
            a = {"<": lambda: a < b, "<=": lambda: a <= b, ">": lambda: a > b,
                 ">=": lambda: a >= b, "==": lambda: a == b, "!=": lambda: a != b}[t.text]()
        self.depth -= 1
        return a

    def sum(self):
        a = self.product()
        while self.peek().kind == "op" and self.peek().text in "+-":
            op = self.take().text
            b = self.product()
            a = a + b if op == "+" else a - b
        return a

    def product(self):
        a = self.unary()
        while self.peek().kind == "op" and self.peek().text in ("*", "/"):
            op = self.take().text
            b = self.unary()
            a = a * b if op == "*" else a / b
        return a

    def unary(self):
        t = self.peek()
        if t.kind == "op" and t.text in "+-":
            self.take()
            self.enter()
            v = self.unary()
            self.depth -= 1
            return -v if t.text == "-" else v
        return self.power()

    def power(self):
        base = self.atom()
        t = self.peek()
        if t.kind == "op" and t.text in ("^", "**"):
            self.take()
            self.enter()
            ex = self.unary()
            self.depth -= 1
            return base ** ex
        return base

    def atom(self):
        t = self.take()
        if t.kind == "num":
            v = float(t.text)
            if not math.isfinite(v):
                self.error(f"number {t.text} is out of the range of a double (about 1.8e308)", t)
            return ca.SX(v)
        if t.kind == "op" and t.text == "(":
            e = self.cmp()
            self.expect(")")
            return e
        if t.kind == "name":
            if self.peek().kind == "op" and self.peek().text == "(":
                return self.call(t)
            return self.lookup(t)
        if t.kind == "end":
            self.error("unexpected end of expression", t)
        self.error(f"unexpected {t.text!r}", t)

    def call(self, name_tok):
        name = name_tok.text
        if name not in self.functions:
            hint = difflib.get_close_matches(name, list(self.functions), n=1)
            extra = f"; did you mean {hint[0]!r}?" if hint else ""
            self.error(f"unknown function {name!r}{extra} (known: {', '.join(sorted(self.functions))})",
                       name_tok)
        arity, build = self.functions[name]
        self.expect("(")
        args = []
        if not (self.peek().kind == "op" and self.peek().text == ")"):
            args.append(self.cmp())
            while self.peek().kind == "op" and self.peek().text == ",":
                self.take()
                args.append(self.cmp())
        self.expect(")")
        if len(args) != arity:
            self.error(f"{name}() takes {arity} argument(s), got {len(args)}", name_tok)
        return build(*args)

    def lookup(self, tok):
        name = tok.text
        if name in self.env:
            self.names.add(name)
            v = self.env[name]
            return v if isinstance(v, ca.SX) else ca.SX(float(v))
        if name in CONSTANTS:
            return ca.SX(CONSTANTS[name])
        known = sorted(set(self.env) | set(CONSTANTS))
        hint = difflib.get_close_matches(name, known, n=1)
        extra = f"; did you mean {hint[0]!r}?" if hint else ""
        self.error(f"unknown name {name!r}{extra} (defined: {', '.join(known)})", tok)


def parse_expression(text: str, env: dict, *, functions=None) -> ca.SX:
    """Parse ``text`` into a scalar casadi SX expression.

    Parameters
    ----------
    text : str
        The expression source.
    env : dict[str, casadi.SX | float]
        Names the expression may use: symbols (states, inputs, ``r_*``) or
        numbers (parameters, definitions already evaluated).
    functions : dict, optional
        Replaces :data:`FUNCTIONS` (name -> (arity, builder)).

    Raises
    ------
    ExpressionError
        On any text outside the grammar, naming the column.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be a string, got {type(text).__name__}")
    p = _Parser(text, env, FUNCTIONS if functions is None else functions)
    return p.parse()


def top_comparison(text: str) -> str | None:
    """The comparison operator at the top level of ``text`` (outside every parenthesis), or
    None: ``"v*sin(g) >= -0.91"`` gives ``">="``, ``"if_else(p < 1, 0, 1)"`` gives None. Call
    it on text that :func:`parse_expression` accepted."""
    toks = [t for t in _tokenize(text) if t.kind != "end"]
    while len(toks) >= 2 and toks[0].text == "(" and toks[-1].text == ")":
        depth, whole = 0, True  # strip parentheses around the whole text: "(p >= 1)"
        for k, t in enumerate(toks):
            depth += (t.kind == "op" and t.text == "(") - (t.kind == "op" and t.text == ")")
            if depth == 0 and k < len(toks) - 1:
                whole = False
                break
        if not whole:
            break
        toks = toks[1:-1]
    depth = 0
    for t in toks:
        if t.kind != "op":
            continue
        if t.text == "(":
            depth += 1
        elif t.text == ")":
            depth -= 1
        elif depth == 0 and t.text in ("<", "<=", ">", ">=", "==", "!="):
            return t.text
    return None


def free_names(text: str) -> set[str]:
    """Names (not functions, not constants) that ``text`` refers to."""
    toks = _tokenize(text)
    out = set()
    for k, t in enumerate(toks):
        if t.kind == "name" and not (toks[k + 1].kind == "op" and toks[k + 1].text == "(") \
                and t.text not in CONSTANTS:
            out.add(t.text)
    return out


def depends_on(e, symbols) -> bool:
    """Whether the expression ``e`` (SX or a number) depends on any of ``symbols`` (SX)."""
    return bool(symbols.numel()) and bool(ca.depends_on(ca.SX(e), symbols))


def folded_away(text: str, e, env: dict, x, state_names) -> list:
    """State names the ``text`` of an expression depends on (directly or through definitions
    in ``env``) that casadi's simplification removed from its expression ``e``: such a
    constraint no longer says what was written (NaN where it is undefined compares false; the
    folded form may be true). ``x`` is the state column named by ``state_names``."""
    wanted = set()
    for name in free_names(text):
        val = env.get(name)
        if isinstance(val, ca.SX):
            wanted |= {sx.name() for sx in ca.symvar(val)}
    have = {sx.name() for sx in ca.symvar(ca.SX(e))}
    sym = {x[k].name(): state_names[k] for k in range(len(state_names))}
    return sorted(sym[nm] for nm in wanted - have if nm in sym)

