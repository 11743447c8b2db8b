"""Reading and writing deterministic parity automata in the Hanoi Omega-Automata format.

The format is HOA v1 (https://adl.github.io/hoaf/), the exchange format of Spot
(``ltl2tgba -D -P``, ``autfilt``), Owl (``ltl2dpa``) and most omega-automata tools.

:func:`write_hoa` turns a :class:`~dqverify.games.dpa.DPA` into HOA text that Spot reads;
:func:`read_hoa` is a strict parser for untrusted files: every malformed, unsupported or
oversized input raises :class:`~dqverify.errors.AutomatonError` naming the line (the ``key``
of the error is ``"line N"``), what was found there and what was expected -- never another
exception type.

What is read
------------
* Header items ``HOA: v1`` (first), ``States:``, ``Start:`` (exactly one initial state),
  ``AP:``, ``Alias:`` (``@name`` usable in labels, defined before use, not redefined),
  ``Acceptance:`` (mandatory), ``acc-name:``, ``properties:``, ``tool:``, ``name:`` and any
  header whose name starts with a lower-case letter (ignored, as the format allows).  Comments
  ``/* ... */`` (nested) and the C-like escapes of strings are understood.
* Body ``State: n ["name"] [{sets}]`` followed by edges ``[label] target [{sets}]``.  Labels
  are Boolean formulas of ``t``, ``f``, AP numbers, ``@alias``, ``!``, ``&``, ``|`` and
  parentheses with the usual precedence (``!`` binds tighter than ``&``, which binds tighter
  than ``|``).  Acceptance marks may sit on states, on edges, or both (a state's marks are,
  as the format defines them, marks of all its outgoing edges).
* Acceptance conditions that are parity conditions: ``parity max/min even/odd k`` as Spot and
  Owl write them, Buchi ``Inf(0)``, co-Buchi ``Fin(0)``, ``t`` (every run accepts), ``f`` (no
  run accepts), in particular ``Acceptance: 0 t`` of safety automata.  The condition is
  recognised from the ``Acceptance:`` formula, which is what defines the semantics: over the
  acceptance sets the formula mentions (renumbered 0..k-1 in increasing order, so unused sets
  are ignored), its truth table on every set ``F`` of sets seen infinitely often is compared
  with the four parity functions (k <= 12; above that the formula must be one of the
  canonical parity encodings of the format, as Spot and Owl print them).  A present
  ``acc-name:`` of a known kind (``Buchi``, ``co-Buchi``, ``parity``, ``all``, ``none``,
  ``generalized-Buchi``, ``generalized-co-Buchi``, ``Rabin``, ``Streett``) must describe the
  same condition.
* Incomplete automata are completed with a rejecting sink (priority 1, self loop).

What is refused
---------------
Other HOA versions (``v1.1``), several initial states or ``Start: 0 & 1``, universal
branching (``[t] 0 & 1``), nondeterminism (two edges of one state whose labels share a letter
but differ in target or in acceptance), edges without labels (implicit labels), state labels
(``State: [0] 1``), labels nested deeper than 100 levels, references to undefined APs,
aliases, states or acceptance sets, complemented sets ``Fin(!0)``, acceptance conditions that
are not parity conditions (generalized Buchi with several sets, Rabin, Streett, ... -- the
message says which), more than :data:`~dqverify.games.dpa.MAX_ATOMS` atoms or
:data:`~dqverify.games.dpa.MAX_STATES` states (counted after completing and splitting), texts
longer than :data:`MAX_TEXT` characters, invalid UTF-8, strings not closed on their line,
unknown upper-case headers (they change the meaning of an automaton), duplicate or missing
header items and states, and text after ``--END--`` (streams of several automata).

Priority conversions
--------------------
A :class:`DPA` is state-based max-even: the run q0 q1 q2 ... accepts iff the largest
priority seen infinitely often among q1 q2 ... is even.  HOA acceptance is transition-based:
every transition carries a set M of acceptance sets, and for a run ``F`` is the union of the
M seen infinitely often.  Following the format, min(F) = k and max(F) = -1 when F is empty
(k = number of sets after renumbering).  For a parity condition acceptance depends only on
max(F) (or min(F)), and max(F) is the largest of the values c(M) = max(M) seen infinitely
often (min likewise), so each transition gets one colour c and then one DPA priority p(c):

* ``max even``: p = c, shifted by +2 when some transition has no mark (c = -1, then p = 1):
  the order and the parity of every value are kept, -1 stays odd and below everything.
* ``max odd``:  p = c + 1 -- order kept, parity flipped (c = -1 becomes 0: an empty set of
  infinitely repeated marks is accepting, as max(emptyset) = -1 is odd).
* ``min even``: p = N - c with N the least even number >= k -- the order is reversed, so the
  least colour seen infinitely often gives the largest priority, and N - c has the parity of
  c; c = k (no mark) gives N - k >= 0 with the parity of k, as the format prescribes.
* ``min odd``:  p = N - c with N the least odd number >= k -- reversed, parity flipped.
* ``t`` / ``f``: every priority is 0 / 1.

Buchi ``Inf(0)`` is ``max even 1`` and co-Buchi ``Fin(0)`` is ``max odd 1``.

State-based versus transition-based: when all transitions leaving each state get the same
priority (always so for state-based marks), the priority of state q is that value; a run
visits q infinitely often iff it takes q's outgoing transitions infinitely often, so the
priorities seen infinitely often are the same.  Otherwise every state is split by the
priority of its incoming transition: state (q, p) is entered by transitions of priority p
and carries priority p, so the priorities of q1 q2 ... are exactly those of the transitions
taken; the initial state gets its own copy (never re-entered, its priority does not matter);
only the copies reachable from it are kept.

Writing
-------
:func:`write_hoa` writes each state's priority p as the single acceptance set ``{p}``
(``properties: state-acc colored``) with ``acc-name: parity max even K``, K = largest
priority + 1, and the canonical formula of the format (``Inf(2) | (Fin(1) & Inf(0))`` for
K = 3).  With K = 1 the condition is ``Inf(0)`` and every state is in set 0, so every run
accepts, as every priority is 0.  Edges going to the same target are merged into one edge
whose label is a disjunction of disjoint cubes (Shannon expansion).  Reading the text back
gives the same transition table and priorities.  Two limits of other tools are not worked
around: Spot handles at most 32 acceptance sets by default (priorities up to 31), and the
text of a very large DPA with irregular transitions can exceed :data:`MAX_TEXT`.
"""

from __future__ import annotations

import re

import numpy as np

from dqverify.errors import AutomatonError
from dqverify.games.dpa import DPA, MAX_ATOMS, MAX_STATES

__all__ = ["read_hoa", "write_hoa", "MAX_TEXT", "MAX_LABEL_DEPTH"]

#: longest text read_hoa accepts (characters; bytes for a bytes input)
MAX_TEXT = 10_000_000
#: deepest nesting of parentheses and negations in a label expression
MAX_LABEL_DEPTH = 100
#: most Inf/Fin primitives of an Acceptance: formula
MAX_ACC_ATOMS = 10_000
#: most acceptance sets for which conditions are compared by truth table
_TABLE_SETS = 12
_INT_LIMIT = 2 ** 31


# ============================================================================= writing

def _quote(s: str) -> str:
    return '"' + (str(s).replace("\\", "\\\\").replace('"', '\\"')
                  .replace("\n", "\\n")) + '"'


def _parity_formula(kind: str, k: int) -> str:
    """The canonical HOA formula of ``parity <kind> k`` (kind = 'max even', 'min odd' ...),
    as given in the format's specification and printed by Spot and Owl."""
    mm, eo = kind.split()
    if k == 0:
        return "t" if (mm, eo) in (("min", "even"), ("max", "odd")) else "f"
    # set i is good (Inf) when its parity is the winning one
    good = (lambda i: i % 2 == 0) if eo == "even" else (lambda i: i % 2 == 1)
    order = list(range(k)) if mm == "max" else list(range(k - 1, -1, -1))
    # order: innermost set first
    s = ""
    for n, i in enumerate(order):
        atom = f"Inf({i})" if good(i) else f"Fin({i})"
        if n == 0:
            s = atom
        else:
            op = "|" if good(i) else "&"
            s = f"{atom} {op} ({s})" if n >= 2 else f"{atom} {op} {s}"
    return s


def _cubes(f: np.ndarray, nvars: int) -> list:
    """Disjoint cubes covering the letters of the bool array ``f`` (index bit i = AP i):
    Shannon expansion on the highest variable, sharing what both cofactors contain."""
    if not f.any():
        return []
    if f.all():
        return [[]]
    if f.sum() == 1:
        s = int(np.flatnonzero(f)[0])
        return [[(i, bool(s >> i & 1)) for i in range(nvars)]]
    v = nvars - 1
    half = 1 << v
    f0, f1 = f[:half], f[half:]
    both = f0 & f1
    out = _cubes(both, v)
    out += [c + [(v, False)] for c in _cubes(f0 & ~f1, v)]
    out += [c + [(v, True)] for c in _cubes(f1 & ~f0, v)]
    return out


def _label(f: np.ndarray, nvars: int) -> str:
    parts = []
    for cube in _cubes(f, nvars):
        if not cube:
            return "t"
        parts.append("&".join(("" if val else "!") + str(i) for i, val in sorted(cube)))
    return " | ".join(parts) if parts else "f"


def write_hoa(dpa: DPA, name=None) -> str:
    """HOA v1 text of ``dpa``: state-based ``parity max even K`` (K = largest priority + 1),
    state q in the single acceptance set ``{priority[q]}``, explicit labels (one edge per
    target, labelled with a disjunction of cubes over the AP numbers), complete and
    deterministic.  ``name`` (optional) becomes the ``name:`` header."""
    if not isinstance(dpa, DPA):
        raise TypeError(f"write_hoa needs a DPA, got {type(dpa).__name__}")
    A = len(dpa.atoms)
    Q = dpa.n_states
    K = int(dpa.priority.max()) + 1
    lines = ["HOA: v1"]
    if name is not None:
        lines.append(f"name: {_quote(name)}")
    lines.append(f"States: {Q}")
    lines.append(f"Start: {dpa.initial}")
    lines.append(" ".join([f"AP: {A}"] + [_quote(a) for a in dpa.atoms]))
    lines.append(f"acc-name: parity max even {K}")
    lines.append(f"Acceptance: {K} {_parity_formula('max even', K)}")
    lines.append("properties: trans-labels explicit-labels state-acc colored")
    lines.append("properties: deterministic complete")
    lines.append("--BODY--")
    names = dpa.names if len(dpa.names) == Q else ()
    for q in range(Q):
        nm = f" {_quote(names[q])}" if names and names[q] else ""
        lines.append(f"State: {q}{nm} {{{int(dpa.priority[q])}}}")
        row = dpa.delta[q]
        targets, first = np.unique(row, return_index=True)
        for t in targets[np.argsort(first)]:
            lines.append(f"[{_label(row == t, A)}] {int(t)}")
    lines.append("--END--")
    return "\n".join(lines) + "\n"


# ============================================================================= reading

_TOKEN_RE = re.compile(r"""
    (?P<ws>[ \t\r\n]+)
  | (?P<flabel>\[[ \t]*!?[0-9]+(?:[ \t]*[&|][ \t]*!?[0-9]+)*[ \t]*\])
  | (?P<comment>/\*)
  | (?P<str>"(?:[^"\\\n]|\\[^\n])*")
  | (?P<int>[0-9]+)
  | (?P<special>--(?:BODY|END|ABORT)--)
  | (?P<ident>[A-Za-z_][A-Za-z0-9_.\-]*)(?P<colon>:)?
  | (?P<aname>@[0-9A-Za-z_\-]+)
  | (?P<punct>[\[\]{}()!&|])
""", re.X | re.S)
_COMMENT_RE = re.compile(r"/\*|\*/")
_ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "\\": "\\", '"': '"'}


class _Tok:
    __slots__ = ("kind", "value", "line")

    def __init__(self, kind, value, line):
        self.kind = kind      # int str id bool hdr aname body end abort eof, or a punct char
        self.value = value
        self.line = line

    def describe(self) -> str:
        k, v = self.kind, self.value
        if k == "eof":
            return "the end of the text"
        if k == "int":
            return f"the integer {v}"
        if k == "str":
            return f"the string {_short(repr(v))}"
        if k == "hdr":
            return f"the header item `{_short(v)}:`"
        if k in ("body", "end", "abort"):
            return f"`--{k.upper()}--`"
        if k == "flabel":
            return f"the label `[{_short(v)}]`"
        return f"`{_short(str(v))}`"


def _short(s: str, n: int = 40) -> str:
    return s if len(s) <= n else s[:n] + "..."


def _unescape(body: str) -> str:
    if "\\" not in body:
        return body
    return re.sub(r"\\(.)", lambda m: _ESCAPES.get(m.group(1), m.group(1)), body, flags=re.S)


class _Parser:
    def __init__(self, source, names):
        self.source = source
        self.allowed = names

    # ------------------------------------------------------------------ errors, tokens
    def err(self, msg, line=None):
        return AutomatonError(msg, file=self.source,
                              key=None if line is None else f"line {line}")

    def tokenize(self, text: str) -> list:
        toks = []
        pos, line, n = 0, 1, len(text)
        match = _TOKEN_RE.match
        while pos < n:
            m = match(text, pos)
            if m is None:
                c = text[pos]
                if c == '"':
                    raise self.err("unterminated string: found an opening '\"' without its "
                                   "closing '\"' on the same line", line)
                raise self.err(f"unexpected character {c!r}; expected a HOA token (header "
                               "name, integer, string, identifier, @alias, --BODY--, "
                               "--END--, or one of []{}()!&|)", line)
            kind = m.lastgroup
            if kind == "colon":
                kind = "ident"
            end = m.end()
            if kind == "ws":
                line += text.count("\n", pos, end)
            elif kind == "comment":
                depth, j = 0, pos
                while True:
                    c = _COMMENT_RE.search(text, j)
                    if c is None:
                        raise self.err("unterminated comment: found '/*' without its "
                                       "closing '*/'", line)
                    depth += 1 if c.group() == "/*" else -1
                    j = c.end()
                    if depth == 0:
                        break
                line += text.count("\n", pos, j)
                end = j
            elif kind == "str":
                toks.append(_Tok("str", _unescape(m.group("str")[1:-1]), line))
                line += text.count("\n", pos, end)
            elif kind == "int":
                s = m.group("int")
                if len(s) > 1 and s[0] == "0":
                    raise self.err(f"found the integer {_short(s)} with a leading zero; "
                                   "expected a HOA integer (0 or digits without leading "
                                   "zeros)", line)
                if len(s) > 10 or int(s) >= _INT_LIMIT:
                    raise self.err(f"found the integer {_short(s)}; expected an integer "
                                   "below 2^31", line)
                toks.append(_Tok("int", int(s), line))
            elif kind == "special":
                toks.append(_Tok(m.group("special")[2:-2].lower(), None, line))
            elif kind == "ident":
                word = m.group("ident")
                if m.group("colon"):
                    toks.append(_Tok("hdr", word, line))
                elif word in ("t", "f"):
                    toks.append(_Tok("bool", word == "t", line))
                else:
                    toks.append(_Tok("id", word, line))
            elif kind == "flabel":
                # a label that is a disjunction of cubes of AP numbers, as Spot, Owl and
                # write_hoa print them: one token, evaluated by _Parser.fast_label
                toks.append(_Tok("flabel", m.group("flabel")[1:-1], line))
            elif kind == "aname":
                toks.append(_Tok("aname", m.group("aname"), line))
            else:
                toks.append(_Tok(m.group("punct"), None, line))
            pos = end
        # the end of the text is reported on the line of the last token
        toks.append(_Tok("eof", None, toks[-1].line if toks else line))
        return toks

    # ------------------------------------------------------------------ cursor
    def peek(self) -> _Tok:
        if self.pos < self.stop:
            return self.toks[self.pos]
        return self.endtok

    def next(self) -> _Tok:
        t = self.peek()
        if self.pos < self.stop:
            self.pos += 1
        return t

    def expect(self, kind, what) -> _Tok:
        t = self.peek()
        if t.kind != kind:
            raise self.err(f"found {t.describe()}; expected {what}", t.line)
        self.pos += 1
        return t

    def set_range(self, lo, hi):
        self.pos, self.stop = lo, hi
        last = self.toks[hi - 1] if hi > lo else self.toks[lo - 1]
        self.endtok = _Tok("eof", None, last.line)

    # ------------------------------------------------------------------ expressions
    def expr(self, atom, allow_not, max_depth, context):
        """Shunting-yard parse of a Boolean expression at the cursor; returns postfix
        entries (what ``atom`` returns, or '!', '&', '|').  No recursion, nesting of
        parentheses and negations limited to ``max_depth``."""
        prec = {"!": 3, "&": 2, "|": 1}
        out, ops = [], []        # ops: (op, line)
        depth = 0
        expect_operand = True
        while True:
            t = self.peek()
            if expect_operand:
                if t.kind in ("!", "("):
                    if t.kind == "!" and not allow_not:
                        raise self.err(f"found `!` in {context}; expected Inf(n), Fin(n), t, "
                                       "f or '('", t.line)
                    depth += 1
                    if max_depth is not None and depth > max_depth:
                        raise self.err(f"{context} is nested deeper than {max_depth} levels "
                                       "(parentheses and negations); expected at most "
                                       f"{max_depth}", t.line)
                    ops.append((t.kind, t.line))
                    self.pos += 1
                    continue
                out.append(atom(t))
                expect_operand = False
                continue
            if t.kind in ("&", "|"):
                p = prec[t.kind]
                while ops and ops[-1][0] != "(" and prec[ops[-1][0]] >= p:
                    op = ops.pop()[0]
                    depth -= op == "!"
                    out.append(op)
                ops.append((t.kind, t.line))
                self.pos += 1
                expect_operand = True
                continue
            if t.kind == ")":
                while ops and ops[-1][0] != "(":
                    op = ops.pop()[0]
                    depth -= op == "!"
                    out.append(op)
                if not ops:
                    raise self.err(f"found `)` without a matching `(` in {context}", t.line)
                ops.pop()
                depth -= 1
                self.pos += 1
                continue
            break
        while ops:
            op, line = ops.pop()
            if op == "(":
                raise self.err(f"found `(` without its closing `)` in {context}", line)
            out.append(op)
        return out

    def label_atom(self, t):
        if t.kind == "bool":
            self.pos += 1
            return self.full if t.value else 0
        if t.kind == "int":
            if t.value >= self.A:
                span = f"0..{self.A - 1}" if self.A else "none"
                raise self.err(f"the label refers to atomic proposition {t.value}, but AP: "
                               f"declares {self.A} (numbers {span})", t.line)
            self.pos += 1
            return self.apmask[t.value]
        if t.kind == "aname":
            if t.value not in self.aliases:
                raise self.err(f"the label uses the alias {t.value}, which is not defined "
                               "by an earlier Alias: header", t.line)
            self.pos += 1
            return self.aliases[t.value]
        raise self.err(f"found {t.describe()} in a label; expected t, f, an AP number, an "
                       "@alias, `!` or `(`", t.line)

    def label(self, context):
        post = self.expr(self.label_atom, True, MAX_LABEL_DEPTH, context)
        st = []
        for e in post:
            if e == "!":
                st.append(self.full ^ st.pop())
            elif e == "&":
                b = st.pop()
                st.append(st.pop() & b)
            elif e == "|":
                b = st.pop()
                st.append(st.pop() | b)
            else:
                st.append(e)
        return st[0]

    def fast_label(self, t):
        """The letters of a label token ``flabel`` (literals ``!?INT`` joined by & and |,
        no parentheses; & binds tighter than |)."""
        masks = self.litmask
        full = self.full
        acc = 0
        for conj in t.value.split("|"):
            m = full
            for lit in conj.split("&"):
                lit = lit.strip()
                key = masks.get(lit)
                if key is None:
                    digits = lit.lstrip("!")
                    if len(digits) > 1 and digits[0] == "0":
                        raise self.err(f"found the integer {_short(digits)} with a leading "
                                       "zero; expected a HOA integer (0 or digits without "
                                       "leading zeros)", t.line)
                    if len(digits) > 10 or int(digits) >= _INT_LIMIT:
                        raise self.err(f"found the integer {_short(digits)}; expected an "
                                       "integer below 2^31", t.line)
                    span = f"0..{self.A - 1}" if self.A else "none"
                    raise self.err(f"the label refers to atomic proposition {int(digits)}, "
                                   f"but AP: declares {self.A} (numbers {span})", t.line)
                m &= key
            acc |= m
        return acc

    def acc_atom(self, t):
        if t.kind == "bool":
            self.pos += 1
            return ("t",) if t.value else ("f",)
        if t.kind == "id" and t.value in ("Inf", "Fin"):
            self.pos += 1
            self.expect("(", f"`(` after {t.value}")
            if self.peek().kind == "!":
                raise self.err(f"found {t.value}(!n): complemented acceptance sets are not "
                               f"supported; expected {t.value}(n)", self.peek().line)
            n = self.expect("int", f"an acceptance set number in {t.value}(...)")
            if n.value >= self.nsets:
                raise self.err(f"the acceptance condition uses set {n.value}, but "
                               f"Acceptance: declares {self.nsets} sets", n.line)
            self.expect(")", f"`)` closing {t.value}({n.value}")
            self.acc_atoms += 1
            if self.acc_atoms > MAX_ACC_ATOMS:
                raise self.err(f"the acceptance condition has more than {MAX_ACC_ATOMS} "
                               "Inf/Fin primitives; expected a parity condition", t.line)
            return (t.value, n.value)
        if t.kind == "id":
            raise self.err(f"found the acceptance primitive `{_short(t.value)}`; expected "
                           "Inf or Fin", t.line)
        raise self.err(f"found {t.describe()} in the acceptance condition; expected Inf(n), "
                       "Fin(n), t, f or `(`", t.line)

    # ------------------------------------------------------------------ header
    def parse(self, text):
        """The automaton of HOA ``text`` (str or UTF-8 bytes): the header item by item, in the
        order the checks need (acc-name before Acceptance names an unsupported condition),
        then the body."""
        text = self._decode(text)
        self.toks = toks = self.tokenize(text)
        items, by, body_start = self._header_items(toks)
        self._item_hoa(items)
        self._item_states(by)
        self._item_ap(by)
        self._item_aliases(by)
        self._item_start(by, items)
        self._item_acceptance(by, items)
        self._other_items(items)
        self.parse_body(body_start)
        return self.build()

    def _decode(self, text):
        """UTF-8 text within the size limit."""
        if isinstance(text, (bytes, bytearray, memoryview)):
            raw = bytes(text)
            if len(raw) > MAX_TEXT:
                raise self.err(f"the HOA text has {len(raw)} bytes; expected at most "
                               f"{MAX_TEXT}")
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                line = raw.count(b"\n", 0, e.start) + 1
                raise self.err(f"found the byte 0x{raw[e.start]:02x}, which is not valid "
                               "UTF-8; expected UTF-8 text", line) from None
        elif not isinstance(text, str):
            raise self.err(f"expected HOA text (str or bytes), got {type(text).__name__}")
        if len(text) > MAX_TEXT:
            raise self.err(f"the HOA text has {len(text)} characters; expected at most "
                           f"{MAX_TEXT}")
        return text

    def _header_items(self, toks):
        """The header split into items [token, first, end) (each name at most once, but
        Start, Alias and properties), grouped by name, and where the body starts."""
        first = toks[0]
        if first.kind != "hdr" or first.value != "HOA":
            raise self.err(f"found {first.describe()}; expected `HOA: v1` at the start",
                           first.line)
        # split the header into items
        items = []
        i = 0
        while True:
            t = toks[i]
            if t.kind == "hdr":
                if items:
                    items[-1][2] = i
                items.append([t, i + 1, None])
            elif t.kind == "body":
                items[-1][2] = i
                break
            elif t.kind == "eof":
                raise self.err("the header ended without `--BODY--` (truncated text?); "
                               "expected header items then `--BODY--`", t.line)
            elif t.kind == "abort":
                raise self.err("found `--ABORT--`: the producing tool discarded this "
                               "automaton; expected a complete automaton", t.line)
            elif t.kind == "end":
                raise self.err("found `--END--` in the header; expected `--BODY--` first",
                               t.line)
            i += 1
        body_start = i + 1
        seen = {}
        for hdr, lo, hi in items:
            nm = hdr.value
            if nm in seen and nm not in ("Start", "Alias", "properties"):
                raise self.err(f"found a second `{_short(nm)}:` header item (the first is "
                               f"on line {seen[nm].line}); expected it at most once",
                               hdr.line)
            seen.setdefault(nm, hdr)
        by = {}
        for it in items:
            by.setdefault(it[0].value, []).append(it)
        if items[0][0].value != "HOA" or len(by["HOA"]) != 1:
            raise self.err("expected `HOA: v1` first and once", items[0][0].line)
        return items, by, body_start

    def _item_hoa(self, items):
        """`HOA: v1`."""
        hdr, lo, hi = items[0]
        self.set_range(lo, hi)
        v = self.expect("id", "the format version v1 after `HOA:`")
        if v.value != "v1":
            raise self.err(f"found the format version {_short(v.value)}; expected v1",
                           v.line)
        self.end_item("HOA")

    def _item_states(self, by):
        """`States:` (optional): the declared number of states."""
        self.n_decl = None
        self.states_line = None
        if "States" in by:
            hdr, lo, hi = by["States"][0]
            self.set_range(lo, hi)
            n = self.expect("int", "the number of states after `States:`")
            self.states_line = hdr.line
            self.end_item("States")
            if n.value > MAX_STATES:
                raise self.err(f"States: {n.value} declares more states than the limit "
                               f"MAX_STATES = {MAX_STATES}; expected at most {MAX_STATES}",
                               n.line)
            self.n_decl = n.value

    def _item_ap(self, by):
        """`AP:` (optional): the atomic propositions (set names) and the letter masks."""
        self.atoms = ()
        self.ap_line = 1
        if "AP" in by:
            hdr, lo, hi = by["AP"][0]
            self.set_range(lo, hi)
            n = self.expect("int", "the number of atomic propositions after `AP:`")
            self.ap_line = hdr.line
            if n.value > MAX_ATOMS:
                raise self.err(f"AP: declares {n.value} atomic propositions; expected at "
                               f"most MAX_ATOMS = {MAX_ATOMS}", n.line)
            names = []
            while self.peek().kind == "str":
                names.append(self.next().value)
            if self.peek().kind != "eof" or len(names) != n.value:
                t = self.peek()
                raise self.err(f"AP: declares {n.value} atomic propositions but lists "
                               f"{len(names)} names before {t.describe()}; expected exactly "
                               f"{n.value} double-quoted names", t.line)
            if len(set(names)) != len(names):
                dup = next(a for a in names if names.count(a) > 1)
                raise self.err(f"AP: lists {dup!r} twice; expected distinct names",
                               hdr.line)
            if self.allowed is not None:
                for a in names:
                    if a not in self.allowed:
                        allowed = ", ".join(sorted(map(str, self.allowed))) or "(none)"
                        raise self.err(f"the atomic proposition {a!r} is not a set name of "
                                       f"the specification; expected one of: {allowed}",
                                       hdr.line)
            self.atoms = tuple(names)
        self.A = A = len(self.atoms)
        self.L = 1 << A
        self.full = (1 << self.L) - 1
        letters = np.arange(self.L)
        self.apmask = []
        self.litmask = {}        # "k" and "!k" -> letters (for fast_label)
        for k in range(A):
            bits = ((letters >> k) & 1).astype(np.uint8)
            m = int.from_bytes(np.packbits(bits, bitorder="little").tobytes(), "little")
            self.apmask.append(m)
            self.litmask[str(k)] = m
            self.litmask["!" + str(k)] = self.full ^ m

    def _item_aliases(self, by):
        """`Alias:` items: @name -> letter mask."""
        self.aliases = {}
        for hdr, lo, hi in by.get("Alias", []):
            self.set_range(lo, hi)
            a = self.expect("aname", "an alias name @name after `Alias:`")
            if a.value in self.aliases:
                raise self.err(f"the alias {a.value} is defined a second time; expected "
                               "each alias once", a.line)
            mask = self.label(f"the definition of {a.value}")
            self.end_item("Alias")
            self.aliases[a.value] = mask

    def _item_start(self, by, items):
        """`Start:`: exactly one initial state."""
        starts = by.get("Start", [])
        if not starts:
            raise self.err("the header has no `Start:` item; expected exactly one initial "
                           "state", items[-1][0].line)
        if len(starts) > 1:
            raise self.err(f"found {len(starts)} `Start:` items (lines "
                           f"{', '.join(str(s[0].line) for s in starts)}); several initial "
                           "states are not supported, expected exactly one",
                           starts[1][0].line)
        hdr, lo, hi = starts[0]
        self.set_range(lo, hi)
        s = self.expect("int", "an initial state number after `Start:`")
        if self.peek().kind == "&":
            raise self.err("found `Start:` with a conjunction of states (universal "
                           "branching of alternating automata); expected one state",
                           self.peek().line)
        self.end_item("Start")
        self.check_state(s.value, s.line)
        self.start = s.value
        self.mentioned = {s.value: s.line}

    def _item_acceptance(self, by, items):
        """`acc-name:` (read first: named in the message of an unsupported condition) and
        `Acceptance:`, recognised as a parity condition."""
        accname = None
        if "acc-name" in by:
            hdr, lo, hi = by["acc-name"][0]
            self.set_range(lo, hi)
            nm = self.expect("id", "an acceptance name after `acc-name:`")
            args = []
            while self.peek().kind in ("id", "int", "bool"):
                t = self.next()
                args.append(("t" if t.value else "f") if t.kind == "bool" else t.value)
            self.end_item("acc-name")
            accname = (nm.value, args, hdr.line)
        self.accname_text = ("" if accname is None else
                             " ".join([accname[0]] + [str(a) for a in accname[1]]))

        # Acceptance:
        if "Acceptance" not in by:
            raise self.err("the header has no `Acceptance:` item; expected one, e.g. "
                           "`Acceptance: 3 Inf(2) | (Fin(1) & Inf(0))`", items[-1][0].line)
        hdr, lo, hi = by["Acceptance"][0]
        self.set_range(lo, hi)
        n = self.expect("int", "the number of acceptance sets after `Acceptance:`")
        self.nsets = n.value
        self.acc_atoms = 0
        self.acc_line = hdr.line
        rpn = self.expr(self.acc_atom, False, None, "the acceptance condition")
        self.end_item("Acceptance", "`&`, `|` or `)`")
        self.acc_rpn = rpn
        self.recognise(rpn, hdr.line)

        if accname is not None:
            self.check_acc_name(*accname)

    def _other_items(self, items):
        """The other header items: name, tool, properties and lower-case items are skipped;
        upper-case ones are refused."""
        for hdr, lo, hi in items[1:]:
            nm = hdr.value
            self.set_range(lo, hi)
            if nm == "name":
                self.expect("str", "a double-quoted name after `name:`")
                self.end_item("name")
            elif nm == "tool":
                self.expect("str", "a double-quoted tool name after `tool:`")
                if self.peek().kind == "str":
                    self.next()
                self.end_item("tool")
            elif nm == "properties":
                while self.peek().kind == "id":
                    self.next()
                self.end_item("properties", "property names")
            elif nm in ("HOA", "States", "AP", "Alias", "Start", "Acceptance", "acc-name"):
                pass
            elif nm[0].islower():
                while self.peek().kind in ("id", "int", "str", "bool"):
                    self.next()
                self.end_item(nm, "booleans, integers, strings or identifiers")
            else:
                raise self.err(f"found the header item `{_short(nm)}:`, which is not "
                               "supported (header items with an upper-case initial change "
                               "the meaning of the automaton); expected States, Start, AP, "
                               "Alias, Acceptance, acc-name, properties, tool, name or "
                               "lower-case items", hdr.line)

    def end_item(self, name, more=None):
        t = self.peek()
        if t.kind != "eof":
            exp = f"{more} or the next header item" if more else "the next header item"
            raise self.err(f"found {t.describe()} in the `{name}:` item; expected {exp}",
                           t.line)

    def check_state(self, q, line):
        if self.n_decl is not None and q >= self.n_decl:
            span = f"numbers 0..{self.n_decl - 1}" if self.n_decl else "none"
            raise self.err(f"found state {q}, but States: declares {self.n_decl} states "
                           f"({span})", line)
        if q >= MAX_STATES:
            raise self.err(f"found state {q}; expected state numbers below MAX_STATES = "
                           f"{MAX_STATES}", line)

    # ------------------------------------------------------------------ acceptance
    def recognise(self, rpn, line):
        used = sorted({e[1] for e in rpn if e[0] in ("Inf", "Fin")})
        self.rank = {s: r for r, s in enumerate(used)}
        k = self.k = len(used)
        rel = [(e[0], self.rank[e[1]]) if e[0] in ("Inf", "Fin") else e for e in rpn]
        kinds = ("max even", "max odd", "min even", "min odd")
        found = None
        if k <= _TABLE_SETS:
            table = _truth_table(rel, k)
            if k == 0:
                found = "t" if table[0] else "f"
            else:
                for kind in kinds:
                    if np.array_equal(table, _parity_table(kind, k)):
                        found = kind
                        break
        else:
            for kind in kinds:
                if rel == self.sub_acc(_parity_formula(kind, k), k):
                    found = kind
                    break
        if found is None:
            named = f" (acc-name: {_short(self.accname_text)})" if self.accname_text else ""
            raise self.err(f"the acceptance condition {_describe_acc(rel, k)}{named} is not "
                           "supported; expected a parity condition (parity min/max "
                           "even/odd, Buchi Inf(0), co-Buchi Fin(0), t or f)", line)
        self.acc_kind = found
        if found in ("max even", "max odd"):
            self.N = None
        elif found == "min even":
            self.N = k if k % 2 == 0 else k + 1
        elif found == "min odd":
            self.N = k if k % 2 == 1 else k + 1

    def sub_acc(self, formula, nsets):
        """RPN of an acceptance formula text (tokenized and parsed on its own)."""
        sub = _Parser(self.source, None)
        sub.toks = sub.tokenize(formula)
        sub.set_range(0, len(sub.toks) - 1)
        sub.nsets = nsets
        sub.acc_atoms = 0
        return sub.expr(sub.acc_atom, False, None, "the acceptance condition")

    def check_acc_name(self, name, args, line):
        """Refuse an acc-name of a known kind that describes another condition."""
        def ints(nargs):
            if len(args) != nargs or not all(isinstance(a, int) for a in args):
                raise self.err(f"found `acc-name: {name} {' '.join(map(str, args))}`; "
                               f"expected {name} with {nargs} integer parameter(s)", line)
            return args

        shown = " ".join([name] + [str(a) for a in args])
        fixed = {"Buchi": ("Inf(0)", 1), "co-Buchi": ("Fin(0)", 1), "all": ("t", 0),
                 "none": ("f", 0)}
        if name in fixed:
            ints(0)
            formula, need = fixed[name]
        elif name in ("generalized-Buchi", "generalized-co-Buchi", "Rabin", "Streett"):
            n = ints(1)[0]
            need = n if name.startswith("generalized") else 2 * n
            if need > self.k:
                raise self.err(f"`acc-name: {shown}` needs {need} acceptance sets but the "
                               f"Acceptance: formula uses {self.k}; expected matching "
                               "headers", line)
            if name == "generalized-Buchi":
                formula = " & ".join(f"Inf({i})" for i in range(n)) or "t"
            elif name == "generalized-co-Buchi":
                formula = " | ".join(f"Fin({i})" for i in range(n)) or "f"
            elif name == "Rabin":
                formula = " | ".join(f"(Fin({2 * i}) & Inf({2 * i + 1}))"
                                     for i in range(n)) or "f"
            else:
                formula = " & ".join(f"(Fin({2 * i}) | Inf({2 * i + 1}))"
                                     for i in range(n)) or "t"
        elif name == "parity":
            if (len(args) != 3 or args[0] not in ("min", "max")
                    or args[1] not in ("even", "odd") or not isinstance(args[2], int)):
                raise self.err(f"found `acc-name: {shown}`; expected `acc-name: parity "
                               "min|max even|odd <number of sets>`", line)
            need = args[2]
            if need > self.k:
                raise self.err(f"`acc-name: {shown}` needs {need} acceptance sets but the "
                               f"Acceptance: formula uses {self.k}; expected matching "
                               "headers", line)
            formula = _parity_formula(f"{args[0]} {args[1]}", need)
        else:
            return              # a name without fixed meaning (generalized-Rabin, custom)
        if need > self.nsets:
            raise self.err(f"`acc-name: {shown}` needs {need} acceptance sets but "
                           f"Acceptance: declares {self.nsets}", line)
        theirs = self.sub_acc(formula, self.nsets)
        ours = self.acc_rpn
        sets = sorted({e[1] for e in ours + theirs if e[0] in ("Inf", "Fin")})
        if len(sets) <= _TABLE_SETS:
            r = {s: i for i, s in enumerate(sets)}
            rl = lambda rpn: [(e[0], r[e[1]]) if e[0] in ("Inf", "Fin") else e for e in rpn]
            same = np.array_equal(_truth_table(rl(ours), len(sets)),
                                  _truth_table(rl(theirs), len(sets)))
        else:
            same = ours == theirs
        if not same:
            raise self.err(f"`acc-name: {shown}` (that is, {formula}) contradicts the "
                           f"Acceptance: condition on line {self.acc_line}; expected an "
                           "acc-name describing the same condition", line)

    def colour(self, marks):
        """DPA priority (before the max-even shift) of a transition with marks ``marks``
        (set numbers as written; sets unused by the condition are ignored)."""
        kind = self.acc_kind
        if kind == "t":
            return 0
        if kind == "f":
            return 1
        M = [self.rank[m] for m in marks if m in self.rank]
        if kind == "max even":
            return max(M) if M else -1
        if kind == "max odd":
            return (max(M) if M else -1) + 1
        return self.N - (min(M) if M else self.k)

    # ------------------------------------------------------------------ body
    def acc_sig(self):
        marks = set()
        self.expect("{", "`{`")
        while self.peek().kind == "int":
            t = self.next()
            if t.value >= self.nsets:
                raise self.err(f"found acceptance set {t.value}, but Acceptance: declares "
                               f"{self.nsets} sets", t.line)
            marks.add(t.value)
        self.expect("}", "acceptance set numbers or `}`")
        return frozenset(marks)

    def parse_body(self, start):
        toks = self.toks
        self.set_range(start, len(toks) - 1)
        self.endtok = toks[-1]
        L = self.L
        self.rows = {}           # q -> (targets, priorities, line of the edge) per letter
        self.state_line = {}
        self.state_names = {}
        self.has_empty = False
        cache = {}
        q = None
        while True:
            t = self.peek()
            if t.kind == "end":
                self.pos += 1
                break
            if t.kind == "eof":
                raise self.err("the body ended without `--END--` (truncated text?); "
                               "expected edges, `State:` or `--END--`", t.line)
            if t.kind == "abort":
                raise self.err("found `--ABORT--`: the producing tool discarded this "
                               "automaton; expected a complete automaton", t.line)
            if t.kind == "hdr" and t.value == "State":
                self.pos += 1
                if self.peek().kind in ("[", "flabel"):
                    raise self.err("found a state label (`State: [...] n`); state-labelled "
                                   "automata are not supported, expected `State: n` with "
                                   "labelled edges", self.peek().line)
                n = self.expect("int", "a state number after `State:`")
                q = n.value
                self.check_state(q, n.line)
                if q in self.rows:
                    raise self.err(f"state {q} is defined a second time (first on line "
                                   f"{self.state_line[q]}); expected each state once",
                                   n.line)
                self.state_line[q] = n.line
                if self.peek().kind == "str":
                    self.state_names[q] = self.next().value
                smarks = self.acc_sig() if self.peek().kind == "{" else frozenset()
                self.rows[q] = (np.full(L, -1, np.int32), np.zeros(L, np.int32),
                                np.zeros(L, np.int32))
                cur_marks = smarks
                continue
            if t.kind in ("[", "flabel"):
                if q is None:
                    raise self.err("found an edge before the first `State:`; expected "
                                   "`State: n`", t.line)
                self.pos += 1
                if t.kind == "flabel":
                    mask = self.fast_label(t)
                else:
                    mask = self.label("an edge label")
                    self.expect("]", "`&`, `|`, `)` or `]` closing the edge label")
                tgt = self.expect("int", "the target state of the edge")
                if self.peek().kind == "&":
                    raise self.err("found an edge to a conjunction of states (universal "
                                   "branching of alternating automata); expected one "
                                   "target state", self.peek().line)
                self.check_state(tgt.value, tgt.line)
                self.mentioned.setdefault(tgt.value, tgt.line)
                marks = cur_marks
                if self.peek().kind == "{":
                    marks = marks | self.acc_sig()
                if marks not in cache:
                    cache[marks] = self.colour(marks)
                p = cache[marks]
                if p == -1:
                    self.has_empty = True
                self.add_edge(q, mask, tgt.value, p, t.line)
                continue
            if t.kind == "int":
                raise self.err(f"found an edge without a label ({t.describe()}); implicit "
                               "labels are not supported, expected `[label] target`", t.line)
            raise self.err(f"found {t.describe()} in the body; expected an edge `[label] "
                           "target {sets}`, `State: n` or `--END--`", t.line)
        extra = self.toks[self.pos]
        if extra.kind != "eof":
            raise self.err(f"found {extra.describe()} after `--END--`; expected the end of "
                           "the text (streams of several automata are not supported)",
                           extra.line)

    def add_edge(self, q, mask, tgt, p, line):
        if mask == 0:
            return
        row_t, row_p, row_line = self.rows[q]
        L = self.L
        sel = np.unpackbits(np.frombuffer(mask.to_bytes((L + 7) // 8, "little"), np.uint8),
                            bitorder="little")[:L].astype(bool)
        cur_t, cur_p = row_t[sel], row_p[sel]
        bad = (cur_t >= 0) & ((cur_t != tgt) | (cur_p != p))
        if bad.any():
            s = int(np.flatnonzero(sel)[int(np.argmax(bad))])
            other = int(row_line[s])
            why = ("different target states" if int(row_t[s]) != tgt
                   else "different acceptance marks")
            raise self.err(f"state {q} is not deterministic: this edge and the edge on line "
                           f"{other} both read the letter {self.letter_text(s)} with {why}; "
                           "expected edges with disjoint labels", line)
        row_t[sel] = tgt
        row_p[sel] = p
        row_line[sel] = line

    def letter_text(self, s):
        if not self.atoms:
            return "t (no atomic propositions)"
        return " & ".join(("" if s >> k & 1 else "!") + a for k, a in enumerate(self.atoms))

    # ------------------------------------------------------------------ result
    def build(self) -> DPA:
        n = self.n_decl
        if n is None:
            n = max(list(self.mentioned) + list(self.rows)) + 1
        missing = [q for q in range(n) if q not in self.rows]
        if missing:
            q = missing[0]
            where = self.mentioned.get(q)
            more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
            line = where or self.states_line or self.toks[-1].line
            raise self.err(f"state {q}{more} has no `State: {q}` definition in the body; "
                           f"expected all {n} states 0..{n - 1} to be listed", line)
        L = self.L
        shift = 2 if self.has_empty else 0
        tgt = np.stack([self.rows[q][0] for q in range(n)])
        pri = np.stack([self.rows[q][1] for q in range(n)]) + shift
        defined = tgt >= 0
        incomplete = not defined.all()
        uniform = True
        for q in range(n):
            d = defined[q]
            if d.any():
                pq = pri[q][d]
                if (pq != pq[0]).any():
                    uniform = False
                    break
        has_names = bool(self.state_names)
        if uniform:
            Q = n + (1 if incomplete else 0)
            if Q > MAX_STATES:
                raise self.err(f"the automaton needs {Q} states with the rejecting sink "
                               f"that completes it; expected at most MAX_STATES = "
                               f"{MAX_STATES}", self.toks[-1].line)
            prio = np.ones(Q, np.int32)
            for q in range(n):      # a state without edges only leads to the sink
                d = defined[q]
                if d.any():
                    prio[q] = pri[q][d][0]
            delta = np.where(defined, tgt, n).astype(np.int32)
            if incomplete:
                delta = np.vstack([delta, np.full((1, L), n, np.int32)])
            names = ()
            if has_names:
                names = tuple(self.state_names.get(q, "") for q in range(n))
                if incomplete:
                    names += ("rejecting sink",)
            return DPA(self.atoms, delta, prio, self.start, names)
        # transition-based: split each state by the priority of its incoming transition
        pmax = int(pri.max()) + 1
        SINK = n * pmax          # the code of the sink (its priority is 1)
        codes = np.where(defined, tgt.astype(np.int64) * pmax + pri, SINK)
        index = {}               # code -> node; the initial copy is node 0
        nodes = [(self.start, None)]
        rows = []
        k = 0
        while k < len(nodes):
            q, _ = nodes[k]
            if q is None:
                row = np.full(L, k, np.int32)
            else:
                uniq, inv = np.unique(codes[q], return_inverse=True)
                ids = np.empty(len(uniq), np.int32)
                for j, c in enumerate(uniq.tolist()):
                    if c not in index:
                        if len(nodes) >= MAX_STATES:
                            raise self.err(
                                "splitting the states by the acceptance marks of their "
                                f"incoming transitions gives more than MAX_STATES = "
                                f"{MAX_STATES} states; expected at most {MAX_STATES}",
                                self.acc_line)
                        index[c] = len(nodes)
                        nodes.append((None, 1) if c == SINK else (c // pmax, c % pmax))
                    ids[j] = index[c]
                row = ids[inv.reshape(-1)]
            rows.append(row)
            k += 1
        delta = np.stack(rows).astype(np.int32)
        prio = np.array([0 if p is None else p for _, p in nodes], np.int32)
        names = ()
        if has_names:
            names = tuple("rejecting sink" if q is None else self.state_names.get(q, "")
                          for q, _ in nodes)
        return DPA(self.atoms, delta, prio, 0, names)


def _truth_table(rpn, k) -> np.ndarray:
    """Acceptance of every set F of sets seen infinitely often (index bit i = set i)."""
    n = 1 << k
    idx = np.arange(n)
    bits = [((idx >> i) & 1).astype(bool) for i in range(k)]
    st = []
    for e in rpn:
        if e == "&":
            b = st.pop()
            st.append(st.pop() & b)
        elif e == "|":
            b = st.pop()
            st.append(st.pop() | b)
        elif e[0] == "Inf":
            st.append(bits[e[1]])
        elif e[0] == "Fin":
            st.append(~bits[e[1]])
        else:
            st.append(np.full(n, e[0] == "t"))
    return st[0]


def _parity_table(kind, k) -> np.ndarray:
    n = 1 << k
    idx = np.arange(n)
    mm, eo = kind.split()
    if mm == "max":
        v = np.full(n, -1)
        for i in range(k):
            v[(idx >> i) & 1 == 1] = i
    else:
        v = np.full(n, k)
        for i in range(k - 1, -1, -1):
            v[(idx >> i) & 1 == 1] = i
    return (v % 2 == 0) if eo == "even" else (v % 2 == 1)


def _describe_acc(rel, k) -> str:
    ops = {e for e in rel if e in ("&", "|")}
    prims = {e[0] for e in rel if e not in ("&", "|")}
    if prims == {"Inf"} and ops <= {"&"}:
        return f"`{_rpn_text(rel)}` (generalized Buchi with {k} sets)"
    if prims == {"Fin"} and ops <= {"|"}:
        return f"`{_rpn_text(rel)}` (generalized co-Buchi with {k} sets)"
    if k % 2 == 0 and k <= _TABLE_SETS:
        table = _truth_table(rel, k)
        for name, pat, j in (("Rabin", "(Fin({}) & Inf({}))", " | "),
                             ("Streett", "(Fin({}) | Inf({}))", " & ")):
            text = j.join(pat.format(2 * i, 2 * i + 1) for i in range(k // 2))
            sub = _Parser(None, None)
            sub.toks = sub.tokenize(text)
            sub.set_range(0, len(sub.toks) - 1)
            sub.nsets, sub.acc_atoms = k, 0
            if np.array_equal(table, _truth_table(
                    sub.expr(sub.acc_atom, False, None, "x"), k)):
                return f"`{_rpn_text(rel)}` ({name} with {k // 2} pairs)"
    return f"`{_rpn_text(rel)}` (over {k} sets, not a parity condition)"


def _rpn_text(rpn) -> str:
    """Infix text of an acceptance RPN (sets renumbered), shortened for messages."""
    st = []                  # (text, top operator or None)
    for e in rpn:
        if e in ("&", "|"):
            (b, bo), (a, ao) = st.pop(), st.pop()
            a = a if ao in (None, e) else f"({a})"
            b = b if bo in (None, e) else f"({b})"
            st.append((_short(f"{a} {e} {b}", 200), e))
        elif e[0] in ("Inf", "Fin"):
            st.append((f"{e[0]}({e[1]})", None))
        else:
            st.append((e[0], None))
    return st[0][0] if st else ""


def read_hoa(text, *, source="<hoa>", names=None) -> DPA:
    """Parse HOA v1 text (str, or UTF-8 bytes) into a :class:`DPA` (state-based max-even
    parity, complete, deterministic; atoms in the order of the ``AP:`` header).

    ``source`` names the text in error messages; ``names`` (optional collection of str), the
    set names of a specification: every atomic proposition must be one of them.  Raises
    :class:`AutomatonError` for every malformed, unsupported or too large input (see the
    module documentation)."""
    allowed = None if names is None else frozenset(names)
    p = _Parser(source, allowed)
    try:
        return p.parse(text)
    except AutomatonError:
        raise
    except (RecursionError, MemoryError) as e:     # defensive: never expected
        raise AutomatonError(f"the HOA text could not be read ({type(e).__name__}); "
                             "expected a smaller automaton", file=source) from None
