"""Spec documents for fuzzing: a TOML writer, hypothesis strategies and mutations.

Used by the test suite (``tests/test_robustness.py``) to show that every spec document —
valid, or valid and mutated — ends with exit 0, 1 or 2 and never a traceback or a hang
(docs/security.md); usable by plugin authors for their own specs.

* :func:`to_toml` writes a document (the dict ``tomllib`` returns) back as TOML text;
* :func:`spec_documents` draws small valid specs (1–2 states, a few dozen cells, formulas of
  every supported shape), cheap enough to solve hundreds of times;
* :func:`mutated` applies one :data:`MUTATIONS` kind to a document at a drawn path: a key
  dropped, a wrong type, NaN/±inf, negative or zero, bounds swapped, huge or tiny values,
  random text, an unknown key;
* :func:`harmless_variants` gives the same document with its keys reordered and comments
  added: a valid spec must keep its verdict.
"""

from __future__ import annotations

import copy
import json
import math
import re

__all__ = ["to_toml", "spec_documents", "mutated", "harmless_variants", "MUTATIONS", "paths"]

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string for these characters
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def to_toml(doc: dict, comments: bool = False) -> str:
    """TOML text of ``doc``: scalars and arrays first, then one ``[table]`` per sub-table.

    ``comments`` adds a comment line before every table and after every key (the text
    changes, the document does not).
    """
    out = []

    def table(d, prefix):
        for k, v in d.items():
            if not isinstance(v, dict):
                out.append(f"{_key(k)} = {_value(v)}" + ("  # a comment" if comments else ""))
        for k, v in d.items():
            if isinstance(v, dict):
                name = f"{prefix}.{_key(k)}" if prefix else _key(k)
                if comments:
                    out.append(f"# the table {name}")
                out.append(f"[{name}]")
                table(v, name)
    table(doc, "")
    return "\n".join(out) + "\n"


def paths(doc, prefix=()):
    """Every path (tuple of keys and list indices) to a value of ``doc``."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        p = prefix + (k,)
        out.append(p)
        if isinstance(v, (dict, list)):
            out.extend(paths(v, p))
    return out


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


def _set(doc, path, value):
    _get(doc, path[:-1])[path[-1]] = value


MUTATIONS = ("drop", "wrong_type", "nan", "inf", "neg_inf", "negative", "zero", "swap",
             "huge", "tiny", "text", "unknown_key", "empty", "big_int")


def mutated(doc: dict, kind: str, path: tuple, text: str = "x") -> dict:
    """A copy of ``doc`` with mutation ``kind`` applied at ``path`` (see :data:`MUTATIONS`)."""
    d = copy.deepcopy(doc)
    old = _get(d, path)
    parent = _get(d, path[:-1])
    if kind == "drop":
        del parent[path[-1]]
    elif kind == "wrong_type":
        _set(d, path, {"a": 1} if not isinstance(old, dict) else [1, 2])
    elif kind in ("nan", "inf", "neg_inf"):
        _set(d, path, {"nan": math.nan, "inf": math.inf, "neg_inf": -math.inf}[kind])
    elif kind == "negative":
        _set(d, path, -abs(old) if isinstance(old, (int, float)) and not isinstance(old, bool)
             else -1.0)
    elif kind == "zero":
        _set(d, path, 0)
    elif kind == "swap":
        if isinstance(old, list) and len(old) >= 2:
            old[0], old[1] = old[1], old[0]
        elif isinstance(parent, dict) and "lower" in parent and "upper" in parent:
            parent["lower"], parent["upper"] = parent["upper"], parent["lower"]
        else:
            _set(d, path, [old, old])
    elif kind == "huge":
        _set(d, path, 1e300)
    elif kind == "tiny":
        _set(d, path, 1e-300)
    elif kind == "text":
        _set(d, path, text)
    elif kind == "unknown_key":
        tgt = old if isinstance(old, dict) else parent
        if isinstance(tgt, dict):
            tgt["zz_" + re.sub(r"\W", "_", text)[:20]] = 1
        else:
            _set(d, path, text)
    elif kind == "empty":
        _set(d, path, [] if not isinstance(old, str) else "")
    elif kind == "big_int":
        _set(d, path, 10 ** 18)
    else:
        raise ValueError(f"unknown mutation {kind!r}")
    return d


def harmless_variants(doc: dict):
    """(description, TOML text) of the same document: keys reversed, comments added."""
    def rev(x):
        if isinstance(x, dict):
            return {k: rev(x[k]) for k in reversed(list(x))}
        return x
    return [("keys reordered", to_toml(rev(doc))), ("comments", to_toml(doc, comments=True)),
            ("both", to_toml(rev(doc), comments=True))]


_DYNAMICS_1 = ["-{a}*x + {b}*u", "u", "-{a}*x + {b}*tanh(u)", "-{a}*x + {b}*u + 0.1*sin(x)"]
_DYNAMICS_2 = [("-{a}*x + {b}*y", "-{a}*y + {b}*u"), ("u", "-{a}*y + {b}*u"),
               ("y", "-{a}*x - y + {b}*u"), ("-{a}*x + 0.1*cos(y)", "-{a}*y + {b}*u")]
_FORMULAS = ["G safe", "F goal", "safe U goal", "G safe & F goal", "F G goal", "G F goal",
             "G safe & G F goal", "G (safe -> F goal)", "G !obst & F goal", "!obst U goal",
             "G F goal & G F safe", "G safe & F G goal",
             # outside the fixed shapes: solved through the formula's parity automaton
             "F (goal & F safe)", "!goal U safe & F goal", "G (safe -> X !obst)",
             "F goal & G (goal -> F safe)", "G F goal -> G F safe", "X X goal"]


def spec_documents():
    """A strategy of small valid spec documents (dicts), each solved in well under a second."""
    from hypothesis import strategies as st

    @st.composite
    def doc(draw):
        n = draw(st.integers(1, 2))
        a = draw(st.sampled_from([0.5, 1.0, 2.0]))
        b = draw(st.sampled_from([0.5, 1.0]))
        names = ["x", "y"][:n]
        if n == 1:
            dyn = {"x": draw(st.sampled_from(_DYNAMICS_1)).format(a=a, b=b)}
        else:
            p, q = draw(st.sampled_from(_DYNAMICS_2))
            dyn = {"x": p.format(a=a, b=b), "y": q.format(a=a, b=b)}
        cells = draw(st.integers(4, 24 if n == 2 else 60))
        eta = round(2.0 / cells, 6)
        doc = {
            "name": draw(st.sampled_from(["fuzz", "fuzz_case", "a-b.c"])),
            "system": {"states": names, "inputs": ["u"], "dynamics": dyn},
            "sampling": {"tau": draw(st.sampled_from([0.1, 0.25, 0.5])),
                         "substeps": draw(st.integers(1, 5))},
            "state_space": {"lower": [-1.0] * n, "upper": [1.0] * n, "eta": [eta] * n},
            "input_space": {"lower": [-1.0], "upper": [1.0],
                            "eta": [draw(st.sampled_from([0.5, 1.0, 2.0]))]},
            "sets": {"safe": {"boxes": [[[-0.9, 0.9]] * n]},
                     "goal": {"boxes": [[[-0.3, 0.3]] * n]},
                     "obst": {"boxes": [[[0.5, 0.6]] + ["any"] * (n - 1)]}},
            "specification": {"formula": draw(st.sampled_from(_FORMULAS)),
                              "route": draw(st.sampled_from(["auto", "automaton"])),
                              "initial": [draw(st.sampled_from([-0.8, -0.4, 0.0, 0.7]))] * n},
            "simulation": {"max_steps": draw(st.integers(50, 300))},
        }
        if draw(st.booleans()):  # no initial value lies in obst ([0.5, 0.6])
            doc["abstraction"] = {"exclude": ["obst"]}
        return doc
    return doc()
