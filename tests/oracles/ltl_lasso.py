"""Independent oracle: LTL evaluated directly on ultimately periodic (lasso) words.

Written from the textbook semantics and from the "Formulas" section of
``docs/spec-format.md`` only, without looking at the ``dqverify`` implementation, so that
LTL-to-automaton translations (issue #13) can later be checked against it: an automaton for
``phi`` must accept a lasso word ``prefix . loop^omega`` exactly when
``holds(phi, prefix, loop)``.

Semantics
---------
Standard LTL over infinite words ``w = w_0 w_1 ...`` of letters ``w_i`` (sets of atomic
propositions), as in Baier & Katoen, *Principles of Model Checking*, MIT Press 2008, Ch. 5
(Definition 5.6 and the expansion laws of Section 5.1.5)::

    w, i |= a         iff a in w_i                  w, i |= X p     iff w, i+1 |= p
    w, i |= p U q     iff exists j >= i: w, j |= q and w, k |= p for all i <= k < j
    w, i |= p R q     iff for all j >= i: w, j |= q or w, k |= p for some i <= k < j
    F p = true U p,   G p = false R p,   p -> q = !p | q,   p <-> q = (p -> q) & (q -> p)

``R`` is *release* (dual of until: ``p R q == !(!p U !q)``): ``q`` must hold up to and
including the first position where ``p`` holds, or forever.

Lasso evaluation
----------------
The word ``prefix . loop^omega`` (``loop`` non-empty) is represented by the ``n =
len(prefix) + len(loop)`` *lasso positions* ``0 .. n-1`` with ``succ(i) = i + 1`` for
``i < n - 1`` and ``succ(n - 1) = len(prefix)``.  Word position ``k`` corresponds to lasso
position ``k`` if ``k < n``, else ``len(prefix) + (k - len(prefix)) % len(loop)``; the suffix
of the word at a word position depends only on its lasso position, so every formula denotes a
*set of lasso positions*.  It is computed bottom-up over the subformulas:

* atoms, constants and Boolean connectives pointwise; ``X p`` at ``i`` is ``p`` at ``succ(i)``;
* ``p U q`` is the **least** fixed point of ``T = q | (p & succ^-1(T))``.  The set S of
  positions satisfying ``p U q`` is a fixed point (expansion law), and it is contained in every
  fixed point T: for ``i`` in S take the witness distance ``d`` (steps to the first ``q``);
  by induction on ``d``, the position with ``q`` is in T, and each earlier position has ``p``
  and its successor in T, so it is in T.  Hence S = lfp;
* ``p R q`` is the **greatest** fixed point of ``T = q & (p | succ^-1(T))``.  S is a fixed
  point (expansion law) and every fixed point T is contained in S: from ``i`` in T follow
  successors; each visited position is in T, so has ``q``, and either some position has ``p``
  (release reached, ``q`` held up to and including it) or all have ``q`` forever.  Hence
  S = gfp;
* ``F p = true U p``, ``G p = false R p``.

Fixed points are computed by chaotic (Gauss-Seidel) iteration, sweeping the positions
backwards from the bottom (resp. top) element; monotonicity makes this converge to the least
(resp. greatest) fixed point, and on a lasso it is stable after at most three sweeps (the
code checks stability and caps at ``2 n + 2`` sweeps).  Everything is iterative: formulas of
any depth are evaluated without Python recursion.

Syntax (``parse``)
------------------
From ``docs/spec-format.md`` ("Formulas"): atoms are set names (identifiers
``[A-Za-z_][A-Za-z0-9_]*`` other than the keywords ``X F G U R true false``) and the constants
``true``, ``false``.  Operators, **loosest first** (this order and the two right
associativities are the ones the doc states; the doc is silent on ``<->``, ``|`` and ``&``,
which are taken as left associative -- all three are associative, so this does not change the
meaning):

====  ===================  =============
 1    ``<->``              left
 2    ``->``               right
 3    ``|`` (``||``)       left
 4    ``&`` (``&&``)       left
 5    ``U``, ``R``         right (same level: ``a U b R c`` = ``a U (b R c)``)
 6    ``!``, ``X``, ``F``, ``G`` (prefix, tightest: ``!a U b`` = ``(!a) U b``)
====  ===================  =============

plus parentheses.  Limits (the doc's, all configurable, ``None`` disables): at most 10,000
tokens, 100 levels of parenthesis nesting, operator tree 200 deep (depth counted in nodes: an
atom has depth 1, ``!a`` depth 2; the project's exact counting convention at the boundary may
differ by one).  The parser is a shunting-yard (operator-precedence) parser with explicit
stacks, so no input can raise ``RecursionError``; every syntax error is a
:class:`LTLSyntaxError` (a ``ValueError``) naming a 1-based column.

AST
---
Nested tuples whose first element is the operator::

    ("ap", name)   ("true",)   ("false",)
    ("!", p)   ("X", p)   ("F", p)   ("G", p)
    ("&", p, q)   ("|", p, q)   ("->", p, q)   ("<->", p, q)   ("U", p, q)   ("R", p, q)

API
---
``parse(text, names=None, ...)``, ``holds(formula, prefix, loop, pos=0)``,
``positions(formula, prefix, loop)``, ``atoms_of``, ``size``, ``depth``, ``to_string``,
``random_formula(rng, atoms, size)``, ``lassos(atoms, max_len)``.

The module is importable by path (no package ``__init__`` needed)::

    spec = importlib.util.spec_from_file_location("ltl_lasso", path)
"""

from __future__ import annotations

import itertools
import re

__all__ = ["LTLSyntaxError", "parse", "holds", "positions", "atoms_of", "size", "depth",
           "to_string", "random_formula", "lassos", "KEYWORDS", "UNARY", "BINARY"]

KEYWORDS = frozenset({"X", "F", "G", "U", "R", "true", "false"})
UNARY = ("!", "X", "F", "G")
BINARY = ("&", "|", "->", "<->", "U", "R")

# operator -> (precedence, right associative); larger binds tighter
_BINARY_PREC = {"<->": (1, False), "->": (2, True), "|": (3, False), "&": (4, False),
                "U": (5, True), "R": (5, True)}
_UNARY_PREC = 6

_TOKEN = re.compile(r"(<->|->|&&|\|\||[&|!()])|([A-Za-z_][A-Za-z0-9_]*)", re.ASCII)
_ALIASES = {"&&": "&", "||": "|"}


class LTLSyntaxError(ValueError):
    """A formula that does not parse; ``column`` is 1-based."""

    def __init__(self, message: str, column: int):
        super().__init__(f"column {column}: {message}")
        self.column = column


# --------------------------------------------------------------------------- parsing

def _tokenize(text: str, max_tokens):
    """Yield (kind, value, column): kind is 'op', 'ident', '(' , ')' or 'end'."""
    if not isinstance(text, str):
        raise TypeError(f"formula must be a str, not {type(text).__name__}")
    out = []
    i, n = 0, len(text)
    while True:
        while i < n and text[i] in " \t\r\n\f\v":
            i += 1
        if i >= n:
            break
        m = _TOKEN.match(text, i)
        if m is None:
            ch = text[i]
            if not ch.isascii():
                raise LTLSyntaxError(f"unexpected character {ch!r} (U+{ord(ch):04X}); "
                                     "formulas are ASCII", i + 1)
            raise LTLSyntaxError(f"unexpected character {ch!r}", i + 1)
        col = i + 1
        if m.group(1):
            sym = _ALIASES.get(m.group(1), m.group(1))
            kind = sym if sym in "()" else "op"
            out.append((kind, sym, col))
        else:
            word = m.group(2)
            if word in ("X", "F", "G", "U", "R"):
                out.append(("op", word, col))
            else:
                out.append(("ident", word, col))
        if max_tokens is not None and len(out) > max_tokens:
            raise LTLSyntaxError(f"formula too long: more than {max_tokens} tokens", col)
        i = m.end()
    out.append(("end", None, n + 1))
    return out


def parse(text: str, names=None, *, max_tokens: int | None = 10_000,
          max_nesting: int | None = 100, max_depth: int | None = 200):
    """Parse ``text`` into a tuple AST (see the module docstring for syntax and precedence).

    ``names``: optional collection of allowed atom names; any other atom is an error.
    Raises :class:`LTLSyntaxError` (a ``ValueError``) on any bad input.
    """
    tokens = _tokenize(text, max_tokens)
    allowed = None if names is None else frozenset(names)
    out = []      # operand stack: (node, depth)
    ops = []      # operator stack: (symbol, arity or 0 for '(', column)
    nesting = 0

    def apply(sym, arity, col):
        if arity == 1:
            p, d = out.pop()
            node, d = (sym, p), d + 1
        else:
            q, dq = out.pop()
            p, dp = out.pop()
            node, d = (sym, p, q), max(dp, dq) + 1
        if max_depth is not None and d > max_depth:
            raise LTLSyntaxError(f"formula nested too deeply: operator tree deeper than "
                                 f"{max_depth}", col)
        out.append((node, d))

    expect_operand = True
    for kind, val, col in tokens:
        if expect_operand:
            if kind == "ident":
                if val in ("true", "false"):
                    out.append(((val,), 1))
                else:
                    if allowed is not None and val not in allowed:
                        known = ", ".join(sorted(allowed)) or "none"
                        raise LTLSyntaxError(f"unknown atom {val!r} (allowed: {known})", col)
                    out.append((("ap", val), 1))
                expect_operand = False
            elif kind == "op" and val in UNARY:
                ops.append((val, 1, col))
            elif kind == "(":
                nesting += 1
                if max_nesting is not None and nesting > max_nesting:
                    raise LTLSyntaxError(f"parentheses nested deeper than {max_nesting}", col)
                ops.append(("(", 0, col))
            elif kind == "op":
                raise LTLSyntaxError(f"operator {val!r} needs a left operand", col)
            elif kind == ")":
                raise LTLSyntaxError("unexpected ')': expected an operand", col)
            else:
                raise LTLSyntaxError("unexpected end of formula: expected an operand", col)
        else:
            if kind == "op" and val in _BINARY_PREC:
                prec, right = _BINARY_PREC[val]
                while ops and ops[-1][1] != 0:
                    top_sym, top_arity, top_col = ops[-1]
                    top_prec = _UNARY_PREC if top_arity == 1 else _BINARY_PREC[top_sym][0]
                    if top_prec > prec or (top_prec == prec and not right):
                        ops.pop()
                        apply(top_sym, top_arity, top_col)
                    else:
                        break
                ops.append((val, 2, col))
                expect_operand = True
            elif kind == ")":
                while ops and ops[-1][1] != 0:
                    apply(*ops.pop())
                if not ops:
                    raise LTLSyntaxError("unmatched ')'", col)
                ops.pop()
                nesting -= 1
            elif kind == "end":
                while ops:
                    sym, arity, ocol = ops.pop()
                    if arity == 0:
                        raise LTLSyntaxError(f"expected ')' to close '(' at column {ocol}",
                                             col)
                    apply(sym, arity, ocol)
            else:
                shown = val if kind != "(" else "("
                raise LTLSyntaxError(f"expected an operator before {shown!r}", col)
    assert len(out) == 1 and not ops
    return out[0][0]


# --------------------------------------------------------------------------- AST utilities

def _postorder(formula):
    """Distinct subformula nodes (by identity), children before parents; iterative."""
    order, seen = [], set()
    stack = [(formula, False)]
    while stack:
        node, done = stack.pop()
        if done:
            order.append(node)
            continue
        if id(node) in seen:
            continue
        seen.add(id(node))
        _check_node(node)
        stack.append((node, True))
        for child in reversed(node[1:] if node[0] != "ap" else ()):
            if id(child) not in seen:
                stack.append((child, False))
    return order


def _check_node(node):
    if not isinstance(node, tuple) or not node:
        raise ValueError(f"not a formula node: {node!r}")
    op = node[0]
    if op == "ap":
        ok = len(node) == 2 and isinstance(node[1], str)
    elif op in ("true", "false"):
        ok = len(node) == 1
    elif op in UNARY:
        ok = len(node) == 2
    elif op in BINARY:
        ok = len(node) == 3
    else:
        ok = False
    if not ok:
        raise ValueError(f"malformed formula node with operator {op!r}")


def _as_formula(formula):
    return parse(formula) if isinstance(formula, str) else formula


def atoms_of(formula) -> frozenset:
    """The atom names occurring in ``formula`` (AST or text)."""
    return frozenset(n[1] for n in _postorder(_as_formula(formula)) if n[0] == "ap")


def size(formula) -> int:
    """Number of nodes of the formula tree (shared subtrees counted each time)."""
    f = _as_formula(formula)
    memo = {}
    for n in _postorder(f):
        memo[id(n)] = 1 + sum(memo[id(c)] for c in (n[1:] if n[0] != "ap" else ()))
    return memo[id(f)]


def depth(formula) -> int:
    """Depth of the formula tree in nodes (an atom has depth 1)."""
    f = _as_formula(formula)
    memo = {}
    for n in _postorder(f):
        memo[id(n)] = 1 + max((memo[id(c)] for c in (n[1:] if n[0] != "ap" else ())),
                              default=0)
    return memo[id(f)]


def to_string(formula) -> str:
    """Fully parenthesised text that :func:`parse` maps back to the same AST."""
    f = _as_formula(formula)
    memo = {}
    for n in _postorder(f):
        op = n[0]
        if op == "ap":
            s = n[1]
        elif op in ("true", "false"):
            s = op
        elif op in UNARY:
            s = f"{op}{' ' if op != '!' else ''}{memo[id(n[1])]}"
            s = f"({s})"
        else:
            s = f"({memo[id(n[1])]} {op} {memo[id(n[2])]})"
        memo[id(n)] = s
    return memo[id(f)]


def random_formula(rng, atoms, size: int, *, constants: bool = True):
    """A random formula with exactly ``size`` nodes over ``atoms``.

    ``rng``: a ``random.Random`` (or anything with ``random()``, ``choice()`` and
    ``randint()``, e.g. hypothesis' ``st.randoms()``).
    """
    atoms = list(atoms)
    if size < 1 or not atoms:
        raise ValueError("need size >= 1 and at least one atom")

    def leaf():
        if constants and rng.random() < 0.1:
            return (rng.choice(["true", "false"]),)
        return ("ap", rng.choice(atoms))

    # iterative construction: a stack of pending (size) requests, built bottom-up
    plan = []                      # (op, arity) in pre-order
    todo = [size]
    while todo:
        s = todo.pop()
        if s == 1:
            plan.append(("leaf", 0))
        elif s == 2 or rng.random() < 0.35:
            plan.append((rng.choice(UNARY), 1))
            todo.append(s - 1)
        else:
            left = rng.randint(1, s - 2)
            plan.append((rng.choice(BINARY), 2))
            todo.append(s - 1 - left)   # popped second -> right child
            todo.append(left)           # popped first  -> left child
    stack = []
    for op, arity in reversed(plan):   # reversed pre-order: children are on the stack
        if arity == 0:
            stack.append(leaf())
        elif arity == 1:
            stack.append((op, stack.pop()))
        else:
            left = stack.pop()
            right = stack.pop()
            stack.append((op, left, right))
    assert len(stack) == 1
    return stack[0]


def lassos(atoms, max_len: int):
    """All (prefix, loop) pairs with 1 <= len(prefix) + len(loop) <= max_len, loop non-empty,
    letters ranging over all subsets of ``atoms`` (as frozensets)."""
    atoms = sorted(set(atoms))
    letters = [frozenset(c) for r in range(len(atoms) + 1)
               for c in itertools.combinations(atoms, r)]
    for n in range(1, max_len + 1):
        for word in itertools.product(letters, repeat=n):
            for k in range(n):
                yield list(word[:k]), list(word[k:])


# --------------------------------------------------------------------------- evaluation

def _lfp_until(a, b, succ):
    n = len(succ)
    val = [False] * n
    for _ in range(2 * n + 2):
        changed = False
        for i in range(n - 1, -1, -1):
            new = b[i] or (a[i] and val[succ[i]])
            if new != val[i]:
                val[i] = new
                changed = True
        if not changed:
            return val
    raise AssertionError("until fixed point did not stabilise")


def _gfp_release(a, b, succ):
    n = len(succ)
    val = [True] * n
    for _ in range(2 * n + 2):
        changed = False
        for i in range(n - 1, -1, -1):
            new = b[i] and (a[i] or val[succ[i]])
            if new != val[i]:
                val[i] = new
                changed = True
        if not changed:
            return val
    raise AssertionError("release fixed point did not stabilise")


def _lasso(prefix, loop):
    prefix = [frozenset(x) for x in prefix]
    loop = [frozenset(x) for x in loop]
    if not loop:
        raise ValueError("loop must be non-empty")
    word = prefix + loop
    n = len(word)
    succ = list(range(1, n)) + [len(prefix)]
    return word, succ


def positions(formula, prefix, loop) -> list:
    """Truth value of ``formula`` at every lasso position ``0 .. len(prefix)+len(loop)-1``
    of the word ``prefix . loop^omega``."""
    f = _as_formula(formula)
    word, succ = _lasso(prefix, loop)
    n = len(word)
    val = {}
    all_true, all_false = [True] * n, [False] * n
    for node in _postorder(f):
        op = node[0]
        if op == "ap":
            r = [node[1] in letter for letter in word]
        elif op == "true":
            r = all_true
        elif op == "false":
            r = all_false
        else:
            p = val[id(node[1])]
            if op == "!":
                r = [not x for x in p]
            elif op == "X":
                r = [p[succ[i]] for i in range(n)]
            elif op == "F":
                r = _lfp_until(all_true, p, succ)
            elif op == "G":
                r = _gfp_release(all_false, p, succ)
            else:
                q = val[id(node[2])]
                if op == "&":
                    r = [x and y for x, y in zip(p, q)]
                elif op == "|":
                    r = [x or y for x, y in zip(p, q)]
                elif op == "->":
                    r = [(not x) or y for x, y in zip(p, q)]
                elif op == "<->":
                    r = [x == y for x, y in zip(p, q)]
                elif op == "U":
                    r = _lfp_until(p, q, succ)
                elif op == "R":
                    r = _gfp_release(p, q, succ)
                else:  # pragma: no cover - _check_node rejects it
                    raise ValueError(f"unknown operator {op!r}")
        val[id(node)] = list(r)
    return val[id(f)]


def holds(formula, prefix, loop, pos: int = 0) -> bool:
    """Whether ``prefix . loop^omega, pos |= formula``.

    ``formula``: AST tuple or text (parsed with :func:`parse`); ``prefix``, ``loop``: lists
    of letters (sets of atom names; ``loop`` non-empty); ``pos``: any word position >= 0
    (positions past the lasso wrap around the loop).
    """
    if pos < 0:
        raise ValueError("pos must be >= 0")
    vals = positions(formula, prefix, loop)
    k = len(prefix)
    if pos >= len(vals):
        pos = k + (pos - k) % (len(vals) - k)
    return vals[pos]


if __name__ == "__main__":  # pragma: no cover
    import sys
    # usage: ltl_lasso.py "FORMULA" "a,b;b" "a;;b"   (prefix letters ; loop letters)
    def word(s):
        return [frozenset(x for x in part.split(",") if x) for part in s.split(";")] if s \
            else []
    print(holds(sys.argv[1], word(sys.argv[2]), word(sys.argv[3])))
