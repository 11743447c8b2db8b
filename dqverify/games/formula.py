"""LTL-like formulas over the named sets of a spec file.

Syntax (lowest precedence first; binary temporal operators and ``->`` are
right associative)::

    formula := iff
    iff     := implies ("<->" implies)*
    implies := or ["->" implies]
    or      := and (("|" | "||") and)*
    and     := until (("&" | "&&") until)*
    until   := unary [("U" | "R") until]
    unary   := ("!" | "X" | "F" | "G") unary | atom
    atom    := "true" | "false" | NAME | "(" formula ")"

Atoms are the names of the spec's ``[sets]``. Formulas are untrusted input: at most
:data:`MAX_TOKENS` tokens, :data:`MAX_NESTING` levels of nesting and an AST at most
:data:`MAX_DEPTH` deep (so that no recursive pass over it can hit Python's recursion
limit); past these the parser raises :class:`~dqverify.errors.FormulaError`. :func:`parse_formula` returns
an immutable AST; ``str(ast)`` prints it back in a form that parses to the
same AST.

:func:`classify` recognises the fragments the synthesizer solves (see
:data:`SUPPORTED`) and :func:`label` turns a state predicate into a sound
cell mask (positive atoms: cells inside the set; negated atoms: cells not
touching it).
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

import numpy as np

from ..errors import FormulaError, UnsupportedFormula

__all__ = ["Atom", "Const", "Not", "And", "Or", "Implies", "Iff", "Next", "Eventually",
           "Always", "Until", "Release", "parse_formula", "classify", "label", "Task",
           "SUPPORTED", "is_state_predicate", "atoms", "conjuncts", "input_invariants", "weaken",
           "MAX_TOKENS", "MAX_NESTING", "MAX_DEPTH", "always_holds",
           "between_samples_obligation", "letters_between", "box_letters", "MAX_BOX_ATOMS"]

#: most tokens in one formula
MAX_TOKENS = 10_000
#: deepest nesting of parentheses, prefix operators and right-associative chains
MAX_NESTING = 100
#: deepest AST (left-associative chains such as ``a & b & c`` count one level per operator)
MAX_DEPTH = 200


# ---------------------------------------------------------------------- AST
@dataclass(frozen=True)
class Const:
    value: bool

    def __str__(self):
        return "true" if self.value else "false"


@dataclass(frozen=True)
class Atom:
    name: str

    def __str__(self):
        return self.name


@dataclass(frozen=True)
class _Unary:
    arg: object
    SYMBOL = "?"

    def __str__(self):
        return f"{self.SYMBOL}{_wrap(self.arg, 6)}" if self.SYMBOL == "!" else \
            f"{self.SYMBOL} {_wrap(self.arg, 6)}"


@dataclass(frozen=True)
class Not(_Unary):
    SYMBOL = "!"


@dataclass(frozen=True)
class Next(_Unary):
    SYMBOL = "X"


@dataclass(frozen=True)
class Eventually(_Unary):
    SYMBOL = "F"


@dataclass(frozen=True)
class Always(_Unary):
    SYMBOL = "G"


@dataclass(frozen=True)
class _Binary:
    left: object
    right: object
    SYMBOL = "?"
    LEVEL = 0
    RIGHT_ASSOC = False

    def __str__(self):
        lv = self.LEVEL
        if self.RIGHT_ASSOC:
            l, r = _wrap(self.left, lv + 1), _wrap(self.right, lv)
        else:
            l, r = _wrap(self.left, lv), _wrap(self.right, lv + 1)
        return f"{l} {self.SYMBOL} {r}"


@dataclass(frozen=True)
class Iff(_Binary):
    SYMBOL, LEVEL = "<->", 1


@dataclass(frozen=True)
class Implies(_Binary):
    SYMBOL, LEVEL, RIGHT_ASSOC = "->", 2, True


@dataclass(frozen=True)
class Or(_Binary):
    SYMBOL, LEVEL = "|", 3


@dataclass(frozen=True)
class And(_Binary):
    SYMBOL, LEVEL = "&", 4


@dataclass(frozen=True)
class Until(_Binary):
    SYMBOL, LEVEL, RIGHT_ASSOC = "U", 5, True


@dataclass(frozen=True)
class Release(_Binary):
    SYMBOL, LEVEL, RIGHT_ASSOC = "R", 5, True


def _level(node):
    if isinstance(node, _Binary):
        return node.LEVEL
    return 7  # unary and atoms bind tightest


def _wrap(node, min_level):
    s = str(node)
    return f"({s})" if _level(node) < min_level else s


# ------------------------------------------------------------------- parser
_TOK = re.compile(r"[ \t\r\n]*(?:(?P<op><->|->|&&|\|\||[!&|()])|(?P<name>[A-Za-z_][A-Za-z_0-9]*))")
_TEMPORAL = {"X", "F", "G", "U", "R"}


class _P:
    def __init__(self, text, names):
        self.text = text
        self.names = names
        self.toks = []
        pos = 0
        while pos < len(text):
            if text[pos] in " \t\r\n":
                pos += 1
                continue
            m = _TOK.match(text, pos)
            if not m or m.end() == pos:
                ch = text[pos]
                what = (f"non-ASCII character U+{ord(ch):04X} (only ASCII is accepted)"
                        if not ch.isascii() else f"unexpected character {ch!r}")
                raise FormulaError(what, text=text, column=pos + 1)
            kind = m.lastgroup
            val = m.group(kind)
            if val == "&&":
                val = "&"
            if val == "||":
                val = "|"
            if len(self.toks) >= MAX_TOKENS:
                raise FormulaError(f"formula too long: more than {MAX_TOKENS} tokens")
            self.toks.append((kind, val, m.start(kind) + 1))
            pos = m.end()
        self.toks.append(("end", "", len(text) + 1))
        self.i = 0
        self.nesting = 0
        self.depths = {}  # id(node) -> depth of the subtree
        self.keep = []  # the nodes made, so that their ids stay unique while parsing

    def enter(self):
        self.nesting += 1
        if self.nesting > MAX_NESTING:
            self.err(f"formula nested too deeply (more than {MAX_NESTING} levels)")

    def leave(self, node):
        self.nesting -= 1
        return node

    def mk(self, cls, *args):
        """A node, refused when the AST would be deeper than MAX_DEPTH."""
        node = cls(*args)
        d = 1 + max((self.depths.get(id(a), 1) for a in args), default=0)
        if d > MAX_DEPTH:
            self.err(f"formula nested too deeply (an operator chain deeper than {MAX_DEPTH})")
        self.depths[id(node)] = d
        self.keep.append(node)
        return node

    def peek(self):
        return self.toks[self.i]

    def take(self):
        t = self.toks[self.i]
        self.i += 1
        return t

    def err(self, msg, tok=None):
        tok = tok or self.peek()
        raise FormulaError(msg, text=self.text, column=tok[2])

    def is_op(self, *vals):
        k, v, _ = self.peek()
        return (k == "op" and v in vals) or (k == "name" and v in vals and v in _TEMPORAL)

    def parse(self):
        if self.peek()[0] == "end":
            self.err("empty formula")
        f = self.iff()
        if self.peek()[0] != "end":
            self.err(f"expected an operator or the end of the formula, found {self.peek()[1]!r}")
        return f

    def iff(self):
        a = self.implies()
        while self.is_op("<->"):
            self.take()
            a = self.mk(Iff, a, self.implies())
        return a

    def implies(self):
        a = self.disj()
        if self.is_op("->"):
            self.take()
            self.enter()
            return self.leave(self.mk(Implies, a, self.implies()))
        return a

    def disj(self):
        a = self.conj()
        while self.is_op("|"):
            self.take()
            a = self.mk(Or, a, self.conj())
        return a

    def conj(self):
        a = self.until()
        while self.is_op("&"):
            self.take()
            a = self.mk(And, a, self.until())
        return a

    def until(self):
        a = self.unary()
        if self.is_op("U", "R"):
            op = self.take()[1]
            self.enter()
            b = self.until()
            return self.leave(self.mk(Until if op == "U" else Release, a, b))
        return a

    def unary(self):
        k, v, col = self.peek()
        if (k == "op" and v == "!") or (k == "name" and v in ("X", "F", "G")):
            self.take()
            self.enter()
            arg = self.unary()
            return self.leave(self.mk({"!": Not, "X": Next, "F": Eventually, "G": Always}[v],
                                      arg))
        return self.atom()

    def atom(self):
        tok = self.take()
        k, v, col = tok
        if k == "op" and v == "(":
            self.enter()
            f = self.iff()
            self.nesting -= 1
            if not self.is_op(")"):
                self.err(f"expected ')', found {self.peek()[1] or 'end of formula'!r}")
            self.take()
            return f
        if k == "name":
            if v in ("U", "R"):
                self.err(f"binary operator {v!r} needs a left operand", tok)
            if v == "true":
                return Const(True)
            if v == "false":
                return Const(False)
            if self.names is not None and v not in self.names:
                hint = difflib.get_close_matches(v, list(self.names), n=1)
                extra = f"; did you mean {hint[0]!r}?" if hint else ""
                self.err(f"unknown set {v!r}{extra} (defined sets: "
                         f"{', '.join(sorted(self.names)) or 'none'})", tok)
            return Atom(v)
        if k == "end":
            self.err("unexpected end of formula; expected a set name, 'true', 'false', '(' or "
                     "a unary operator (!, X, F, G)", tok)
        self.err(f"unexpected {v!r}; expected a set name, 'true', 'false', '(' or a unary "
                 "operator (!, X, F, G)", tok)


def parse_formula(text: str, names=None):
    """Parse ``text``; ``names`` (iterable) restricts the atoms allowed."""
    if not isinstance(text, str):
        raise FormulaError(f"a formula must be a string, got {type(text).__name__}")
    return _P(text, None if names is None else set(names)).parse()


# ---------------------------------------------------------------- fragments
def is_state_predicate(f) -> bool:
    """True when ``f`` has no temporal operator."""
    if isinstance(f, (Atom, Const)):
        return True
    if isinstance(f, Not):
        return is_state_predicate(f.arg)
    if isinstance(f, (And, Or, Implies, Iff)):
        return is_state_predicate(f.left) and is_state_predicate(f.right)
    return False


def atoms(f) -> set:
    if isinstance(f, Atom):
        return {f.name}
    if isinstance(f, Const):
        return set()
    if isinstance(f, _Unary):
        return atoms(f.arg)
    return atoms(f.left) | atoms(f.right)


def _conjuncts(f):
    if isinstance(f, And):
        return _conjuncts(f.left) + _conjuncts(f.right)
    return [f]


def conjuncts(f) -> list:
    """The top-level conjuncts of ``f``, left to right."""
    return _conjuncts(f)


SUPPORTED = (
    "G p (safety)",
    "F q (reachability)",
    "p U q (reach while staying in p)",
    "G p & F q (reach, then stay safe forever)",
    "F G p (reach and stay, persistence)",
    "G F q (Büchi, recurrence)",
    "G p & G F q1 & ... & G F qk (patrolling: generalized Büchi with safety)",
    "G p & F G r (persistence with safety)",
    "G (a -> F b) (response), alone or with G p and G F q conjuncts",
)


@dataclass(frozen=True)
class Task:
    """A recognised fragment.

    ``kind`` is one of "safety", "reach", "until", "reach_safe", "recurrence",
    "persistence" (the fixed shapes, solved by the fixed points) or "automaton" (any formula,
    solved as a parity game on the product with ``automaton``); ``stay`` the predicate kept at every step (or None),
    ``goal`` the predicate to reach (reach kinds), ``targets`` the predicates
    visited infinitely often (recurrence), ``persist`` the predicate that
    must eventually hold forever (persistence), ``responses`` pairs (a, b)
    of G (a -> F b) conjuncts (solved as recurrence on a product with a
    monitor).
    """

    kind: str
    stay: object = None
    goal: object = None
    targets: tuple = ()
    persist: object = None
    responses: tuple = ()
    #: kind "automaton": the deterministic parity automaton (a dqverify.games.dpa.DPA) the
    #: game is played against, and where it came from ("translated" or the HOA file)
    automaton: object = None
    source: str = ""


def _unsupported(f, why=""):
    return UnsupportedFormula(
        f"formula {str(f)!r} is not supported yet{': ' + why if why else ''}. Supported forms, "
        f"with p, q, r boolean combinations of set names: {'; '.join(SUPPORTED)}")


def _is_gf(c):
    return isinstance(c, Always) and isinstance(c.arg, Eventually) and is_state_predicate(c.arg.arg)


def _is_response(c):
    return (isinstance(c, Always) and isinstance(c.arg, Implies)
            and is_state_predicate(c.arg.left) and isinstance(c.arg.right, Eventually)
            and is_state_predicate(c.arg.right.arg))


def _is_fg(c):
    return isinstance(c, Eventually) and isinstance(c.arg, Always) and is_state_predicate(c.arg.arg)


def classify(f) -> Task:
    """Recognise the fragment of ``f`` or raise :class:`UnsupportedFormula`.

    Conjunctions are flattened and reordered, ``G (p & q)`` and ``G p & G q``
    are the same safety part, and ``!p U q`` is recognised as a whole.
    """
    if isinstance(f, Until) and is_state_predicate(f.left) and is_state_predicate(f.right):
        return Task("until", f.left, f.right)
    stays, goals, recur, persist, resp = [], [], [], [], []
    for c in _conjuncts(f):
        if _is_response(c):
            resp.append((c.arg.left, c.arg.right.arg))
        elif _is_gf(c):
            recur.append(c.arg.arg)
        elif _is_fg(c):
            persist.append(c.arg.arg)
        elif isinstance(c, Always) and is_state_predicate(c.arg):
            stays.append(c.arg)
        elif isinstance(c, Eventually) and is_state_predicate(c.arg):
            goals.append(c.arg)
        else:
            raise _unsupported(f, f"the conjunct {str(c)!r} is outside these forms")
    stay = None
    for s in stays:
        stay = s if stay is None else And(stay, s)
    kinds = sum(bool(x) for x in (goals, recur or resp, persist))
    if kinds > 1:
        raise _unsupported(f, "F, G F (or response) and F G goals cannot be mixed yet")
    if len(resp) > 4:
        raise _unsupported(f, "at most 4 response conjuncts (the monitor has 2^k states)")
    if len(goals) > 1:
        raise _unsupported(f, "more than one F goal (ordered goals are a later fragment)")
    if len(persist) > 1:
        p = persist[0]
        for q in persist[1:]:
            p = And(p, q)  # F G a & F G b == F G (a & b)
        persist = [p]
    if goals:
        return Task("reach_safe", stay, goals[0]) if stay is not None else Task("reach", None, goals[0])
    if recur or resp:
        return Task("recurrence", stay, None, tuple(recur), None, tuple(resp))
    if persist:
        return Task("persistence", stay, None, (), persist[0])
    if stay is not None:
        return Task("safety", stay, None)
    raise _unsupported(f)


# ---------------------------------------------------------------- input atoms
def weaken(pred, names, positive=True):
    """``pred`` with every literal of an atom in ``names`` replaced by true (negations pushed
    to the atoms first), constants folded: a state predicate implied by ``pred`` whatever the
    values of those atoms."""
    if isinstance(pred, Const):
        return Const(pred.value if positive else not pred.value)
    if isinstance(pred, Atom):
        if pred.name in names:
            return Const(True)
        return pred if positive else Not(pred)
    if isinstance(pred, Not):
        return weaken(pred.arg, names, not positive)
    if isinstance(pred, Implies):
        return weaken(Or(Not(pred.left), pred.right), names, positive)
    if isinstance(pred, Iff):
        e = Or(And(pred.left, pred.right), And(Not(pred.left), Not(pred.right)))
        return weaken(e, names, positive)
    if isinstance(pred, (And, Or)):
        a, b = weaken(pred.left, names, positive), weaken(pred.right, names, positive)
        conj = isinstance(pred, And) == positive  # De Morgan under a negation
        for x, y in ((a, b), (b, a)):
            if isinstance(x, Const):
                return y if x.value == conj else x
        return And(a, b) if conj else Or(a, b)
    raise UnsupportedFormula(f"{pred} is not a state predicate")


def input_invariants(f, input_names) -> tuple:
    """(state formula, invariants) of a formula over state and input atoms.

    An input atom may appear only in a top-level conjunct G ψ with ψ a boolean combination of
    atoms: ψ(x_k, u_k) must hold at every step, and the game enforces it by offering a cell
    only the inputs with which ψ holds at every point of the cell. The invariants are these
    ψ; the state formula replaces each G ψ by G ψ', ψ' = :func:`weaken` (ψ): the part of the
    invariant the real state must satisfy at all times (checked between samples by the
    simulation). ψ' is implied by ψ under the sound labelling too (labels are monotone in the
    literals), so a cell where ψ' fails has no allowed input anyway: the state formula removes
    nothing the restriction keeps. Raises UnsupportedFormula for any other use of an input
    atom."""
    names = set(input_names)
    if not names & atoms(f):
        return f, ()
    keep, inv = [], []
    for c in _conjuncts(f):
        if not names & atoms(c):
            keep.append(c)
            continue
        if not (isinstance(c, Always) and is_state_predicate(c.arg)):
            raise UnsupportedFormula(
                f"the input sets {sorted(names & atoms(c))} may appear only in a conjunct "
                f"G (...) of atoms (an invariant the controller keeps by its choice of input), "
                f"not in {c}")
        inv.append(c.arg)
        keep.append(Always(weaken(c.arg, names)))  # G true too: the run goes on forever
    out = keep[0]
    for c in keep[1:]:
        out = And(out, c)
    return out, tuple(inv)


# ---------------------------------------------------------------- labelling
def label(pred, inner: dict, outer: dict, n_cells: int, positive=True) -> np.ndarray:
    """Cells at every point of which ``pred`` holds (sound labelling).

    ``inner[name]``/``outer[name]`` are the cell masks of the named sets (see
    :mod:`dqverify.abstractions.sets`). Negations are pushed to the atoms; a positive atom
    uses ``inner``, a negated one ``~outer``.
    """
    if isinstance(pred, Const):
        v = pred.value if positive else not pred.value
        return np.full(n_cells, v, dtype=bool)
    if isinstance(pred, Atom):
        return inner[pred.name].copy() if positive else ~outer[pred.name]
    if isinstance(pred, Not):
        return label(pred.arg, inner, outer, n_cells, not positive)
    if isinstance(pred, And):
        a = label(pred.left, inner, outer, n_cells, positive)
        b = label(pred.right, inner, outer, n_cells, positive)
        return (a & b) if positive else (a | b)
    if isinstance(pred, Or):
        a = label(pred.left, inner, outer, n_cells, positive)
        b = label(pred.right, inner, outer, n_cells, positive)
        return (a | b) if positive else (a & b)
    if isinstance(pred, Implies):
        return label(Or(Not(pred.left), pred.right), inner, outer, n_cells, positive)
    if isinstance(pred, Iff):
        e = Or(And(pred.left, pred.right), And(Not(pred.left), Not(pred.right)))
        return label(e, inner, outer, n_cells, positive)
    raise UnsupportedFormula(f"{pred} is not a state predicate")


def holds_at(pred, point_in: dict):
    """Evaluate a state predicate at concrete points.

    ``point_in[name]`` is a bool (one point) or a bool array (many points);
    the result has the same shape.
    """
    if isinstance(pred, Const):
        return pred.value
    if isinstance(pred, Atom):
        return point_in[pred.name]
    if isinstance(pred, Not):
        return np.logical_not(holds_at(pred.arg, point_in))
    if isinstance(pred, And):
        return np.logical_and(holds_at(pred.left, point_in), holds_at(pred.right, point_in))
    if isinstance(pred, Or):
        return np.logical_or(holds_at(pred.left, point_in), holds_at(pred.right, point_in))
    if isinstance(pred, Implies):
        return np.logical_or(np.logical_not(holds_at(pred.left, point_in)),
                             holds_at(pred.right, point_in))
    if isinstance(pred, Iff):
        return np.equal(holds_at(pred.left, point_in), holds_at(pred.right, point_in))
    raise UnsupportedFormula(f"{pred} is not a state predicate")


class _Lazy(dict):
    """A mapping that computes a set's mask on first use."""

    def __init__(self, make):
        super().__init__()
        self.make = make

    def __missing__(self, name):
        self[name] = v = self.make(name)
        return v


def _nnf(f, neg=False):
    """``f`` (negated when ``neg``) in negation normal form: negations on atoms only, over
    ∧, ∨, X, F, G, U, R (→ and ↔ expanded)."""
    if isinstance(f, Const):
        return Const(f.value != neg)
    if isinstance(f, Atom):
        return Not(f) if neg else f
    if isinstance(f, Not):
        return _nnf(f.arg, not neg)
    if isinstance(f, (And, Or)):
        a, b = _nnf(f.left, neg), _nnf(f.right, neg)
        return (Or if isinstance(f, And) == neg else And)(a, b)
    if isinstance(f, Implies):
        return _nnf(Or(Not(f.left), f.right), neg)
    if isinstance(f, Iff):
        return _nnf(Or(And(f.left, f.right), And(Not(f.left), Not(f.right))), neg)
    if isinstance(f, Next):
        return Next(_nnf(f.arg, neg))
    if isinstance(f, (Eventually, Always)):
        flip = isinstance(f, Eventually) == neg
        return (Always if flip else Eventually)(_nnf(f.arg, neg))
    a, b = _nnf(f.left, neg), _nnf(f.right, neg)  # Until, Release
    return (Release if isinstance(f, Until) == neg else Until)(a, b)


def _carried_at(f):
    """The first subformula of the NNF ``f`` (None: none) that stops its truth on the sampled
    word at a sample k from carrying to the continuous-time signal at kτ (class E of
    :func:`between_samples_obligation`)."""
    if is_state_predicate(f):
        return None
    if isinstance(f, (And, Or)):
        return _carried_at(f.left) or _carried_at(f.right)
    if isinstance(f, Eventually):
        return _carried_at(f.arg)
    if isinstance(f, Always):
        return _carried_over(f.arg)
    return f


def _carried_over(f):
    """As :func:`_carried_at`, for class A: truth at sample k carries to every t in
    ((k−1)τ, kτ]."""
    if isinstance(f, Const):
        return None
    if isinstance(f, (And, Or)):
        return _carried_over(f.left) or _carried_over(f.right)
    if isinstance(f, Eventually):
        return _carried_at(f.arg)
    if isinstance(f, Always):
        return _carried_over(f.arg)
    return f


def _has_next(f) -> bool:
    if isinstance(f, Next):
        return True
    return any(_has_next(getattr(f, k)) for k in ("arg", "left", "right") if hasattr(f, k))


def _automaton_split(formula) -> tuple:
    """(stays, bad) of a translated formula: the state predicates of its top-level G p
    conjuncts (in negation normal form), and the first subformula outside class E
    (:func:`between_samples_obligation`; None: the formula is in it)."""
    stays, bad = [], None
    for c in _conjuncts(_nnf(formula)):
        if isinstance(c, Always):
            rest = []
            for d in _conjuncts(c.arg):
                (stays if is_state_predicate(d) else rest).append(d)
            b = next((b for b in map(_carried_over, rest) if b is not None), None)
        else:
            b = _carried_at(c)
        bad = bad or b
    return stays, bad


def letters_between(task, formula) -> bool:
    """Whether ``between_samples = "proven"`` must follow the automaton through the letters
    the flow shows between samples (issue #26, the second route of docs/soundness.md,
    "Letters between samples"): a translated formula without X outside class E (``!b U a``
    beside another goal, F G p, responses, R). The pipes then give every pair the letters its
    flow may show, and the game keeps a pair at an automaton state only where those letters
    cannot move the automaton anywhere the sampled run does not go
    (:func:`dqverify.games.dpa.steady_pairs`)."""
    if task.kind != "automaton" or formula is None or task.source != "translated":
        return False
    return not _has_next(formula) and _automaton_split(formula)[1] is not None


def between_samples_obligation(task, formula) -> tuple:
    """(preds, why) for ``between_samples = "proven"``: the state predicates of which one
    must hold at every instant (``preds``, read as a disjunction; () when nothing must), such
    that a run whose sampled word satisfies the formula and whose flow stays in ``preds``
    between samples satisfies the formula in continuous time; ``why`` (a sentence) when the
    formula is outside what the pipes prove (``preds`` is then None).

    Fixed points: the ``stay`` of G p, p ∨ q for p U q (the obligation ends in q). F G p and
    response conjuncts read a state predicate from some time on or whenever another one
    occurs: the spec parser sends them through the automaton under "proven"
    (:func:`dqverify.io.spec`), where the second route below decides them.

    Through an automaton, the formula in negation normal form is split into top-level
    conjuncts G p (p a state predicate, also the state-predicate conjuncts of a G (ψ₁ ∧ …)):
    their conjunction is ``preds``. When every other conjunct is in class E, built from

        E ::= p | E ∧ E | E ∨ E | F E | G A        A ::= true | false | A ∧ A | A ∨ A | F E | G A

    (docs/soundness.md, "Letters between samples"), that is all: truth of an E formula at
    sample k carries to time kτ, of an A formula to every time in ((k−1)τ, kτ], by induction
    (a witness at a sample j ≥ k is a witness at jτ ≥ t). Otherwise (U, R, a state predicate
    under G beside a temporal one) the automaton follows the letters between samples
    (:func:`letters_between`), which needs a stutter-invariant formula: X is refused, and so
    is an automaton read from a file (its formula, and so its stutter invariance, is not
    known).
    """
    if task.kind != "automaton":
        if task.kind == "persistence" or task.responses:
            return None, ("F G p and G (a -> F b) read the sets between samples (p from some "
                          "time on, a whenever it occurs): under \"proven\" they are solved "
                          "through an automaton")
        if task.stay is None:
            return (), None
        return ((task.stay, task.goal) if task.kind == "until" and task.goal is not None
                else (task.stay,)), None
    if formula is None or task.source != "translated":
        return None, ("the automaton comes from a file: the letters its formula reads between "
                      "samples are not known")
    if _has_next(formula):
        return None, ("X speaks of the next sample, not of a time: a formula with X has no "
                      "meaning between samples; proven are formulas without X")
    stays, _ = _automaton_split(formula)
    if not stays:
        return (), None
    stay = stays[0]
    for s in stays[1:]:
        stay = And(stay, s)
    return (stay,), None


def _into_range(lo, hi, per, lower, upper) -> tuple:
    """(lo, hi, owner): the boxes (rows of lo/hi) brought into the state space's range in the
    periodic coordinates ``per``, a box that straddles the end of the range split into its two
    parts (one row each, ``owner`` giving the box a row belongs to); a box as wide as the
    period becomes the whole period."""
    lo, hi = np.array(lo, float, copy=True), np.array(hi, float, copy=True)
    owner = np.arange(len(lo))
    for k in per:
        P = upper[k] - lower[k]
        shift = np.floor((lo[:, k] - lower[k]) / P) * P
        lo[:, k] -= shift
        hi[:, k] -= shift
        whole = hi[:, k] - lo[:, k] >= P
        lo[whole, k], hi[whole, k] = lower[k], upper[k]
        cut = np.flatnonzero(hi[:, k] > upper[k])  # straddles the end: [lo, upper] ∪ [lower, hi − P]
        if len(cut):
            lo2, hi2 = lo[cut].copy(), hi[cut].copy()
            lo2[:, k], hi2[:, k] = lower[k], hi[cut, k] - P
            hi[cut, k] = upper[k]
            lo, hi = np.concatenate([lo, lo2]), np.concatenate([hi, hi2])
            owner = np.concatenate([owner, owner[cut]])
    return lo, hi, owner


#: most atoms whose letters a box can show as one 64-bit mask (:func:`box_letters`)
MAX_BOX_ATOMS = 6


def box_letters(atoms, sets, periodic, lower, upper):
    """``letters(lo, hi)``: per box (rows of lo/hi) the letters over ``atoms`` its points
    may have, as a 64-bit mask (bit σ: the valuation σ, atom k in bit k of σ): every σ with
    must ⊆ σ ⊆ may, where an atom is in *must* when the box lies inside its set and in *may*
    when it touches it, decided on the sets' own boxes and ``where`` constraints (as
    :func:`always_holds`; periodic coordinates brought into range, a box straddling the end
    of the range showing the letters of both its parts). At most
    :data:`MAX_BOX_ATOMS` atoms (ValueError beyond)."""
    atoms = list(atoms)
    if len(atoms) > MAX_BOX_ATOMS:
        raise ValueError(f"{len(atoms)} atoms: the letters of a box are counted for at most "
                         f"{MAX_BOX_ATOMS}")
    per = np.flatnonzero(np.asarray(periodic, bool))
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    sig = np.arange(1 << len(atoms), dtype=np.int64)

    def letters(lo, hi):
        rows = len(lo)
        lo, hi, owner = _into_range(lo, hi, per, lower, upper)
        must = np.zeros(len(lo), np.int64)
        may = np.zeros(len(lo), np.int64)
        for k, a in enumerate(atoms):
            i = np.asarray(sets[a].inner_cells(lo, hi), bool)
            o = np.asarray(sets[a].outer_cells(lo, hi), bool) | i
            must |= i.astype(np.int64) << k
            may |= o.astype(np.int64) << k
        key = must << len(atoms) | may
        uk, inv = np.unique(key, return_inverse=True)
        mu, ma = uk >> len(atoms), uk & ((1 << len(atoms)) - 1)
        ok = ((sig[None, :] & mu[:, None]) == mu[:, None]) & ((sig[None, :] & ~ma[:, None]) == 0)
        masks = (ok.astype(np.uint64) << sig.astype(np.uint64)[None, :]).sum(
            axis=1, dtype=np.uint64)
        out = np.zeros(rows, np.uint64)
        np.bitwise_or.at(out, owner, masks[inv.ravel()])  # a split box: either part's letters
        return out
    return letters


def always_holds(preds, sets, periodic, lower, upper):
    """``holds(lo, hi)``: per box (rows of lo/hi), whether what must hold at all times surely
    holds at every point of it: one of ``preds`` (:func:`between_samples_obligation`),
    decided on the sets' own boxes and ``where`` constraints
    (:meth:`~dqverify.abstractions.sets.NamedSet.inner_cells`, ``outer_cells``), not on grid
    cells. A box is first brought into the state space's range in the periodic coordinates
    (one that straddles the end of the range is split into its two parts, and holds where
    both do). None when nothing must hold at all times."""
    if not preds:
        return None
    preds = list(preds)
    per = np.flatnonzero(np.asarray(periodic, bool))
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)

    def holds(lo, hi):
        rows = len(lo)
        lo, hi, owner = _into_range(lo, hi, per, lower, upper)
        inner = _Lazy(lambda nm: sets[nm].inner_cells(lo, hi))  # only the masks the
        outer = _Lazy(lambda nm: sets[nm].outer_cells(lo, hi))  # predicate reads
        ok = label(preds[0], inner, outer, len(lo))
        for f in preds[1:]:
            ok = ok | label(f, inner, outer, len(lo))
        out = np.ones(rows, bool)
        np.logical_and.at(out, owner, ok)  # a split box: both parts
        return out
    return holds
