"""The proof bundle and its independent re-checker (issue #28, item 4).

Bundles of controllers of every fixed shape the re-checker covers (safety, reach, until,
reach-and-stay, patrol) and of an automaton controller are accepted, with the ``map``, ``ode``
and automatic growth bounds. Corrupted bundles are refused — a changed input, a dropped
successor cell, a wrong rank, a changed choice, a start cell outside the domain, a tampered
file — each with the hashes rewritten where the corruption would otherwise only be caught
by them (an adversary can rewrite them too). The re-checker imports nothing of dqverify.
"""

from __future__ import annotations

import ast
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import dqverify as dq
from dqverify.cli import main
from dqverify.io.proof import write_proof
from dqverify.recheck import recheck

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from corpus import BASE  # noqa: E402
from test_monitor import BASE_ODE, HEADING_MAP, ORDERING  # noqa: E402
from test_runtime import HEADING  # noqa: E402

DI = (ROOT / "examples" / "double_integrator.toml").read_text()
CASES = {
    "reach_safe": DI,
    "until": DI.replace('formula = "G !obstacle & F target"', 'formula = "!obstacle U target"'),
    "safety": BASE.replace('formula = "G !wall & F goal"', 'formula = "G !wall"'),
    "reach_ode": BASE_ODE,
    "patrol_map": HEADING_MAP,
    "patrol": HEADING,
    "automaton": ORDERING,
}


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    out = {}
    for name, text in CASES.items():
        sol = dq.solve(dq.problem_from_toml(text), simulate=False)
        assert sol.verdict == "holds", (name, sol.report)
        folder = tmp_path_factory.mktemp(name)
        write_proof(sol, folder)
        out[name] = (folder, sol)
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_bundles_are_accepted(bundles, name):
    folder, sol = bundles[name]
    res = recheck(folder)
    assert res.holds, res.why
    assert any("successor boxes recomputed" in c for c in res.checked)
    assert any("initial state" in c for c in res.checked)
    kind = json.loads((folder / "bundle.json").read_text())["growth"]["kind"]
    assert any("automatic growth bound" in d for d in res.declared) == (kind == "auto")


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def _rehash(folder: Path):
    doc = json.loads((folder / "bundle.json").read_text())
    doc["sha256"] = {k: hashlib.sha256((folder / k).read_bytes()).hexdigest()
                     for k in doc["sha256"]}
    (folder / "bundle.json").write_text(json.dumps(doc))


def _arrays(folder: Path, change):
    with np.load(folder / "arrays.npz") as z:
        a = {k: z[k].copy() for k in z.files}
    change(a)
    with open(folder / "arrays.npz", "wb") as fh:
        np.savez_compressed(fh, **a)
    _rehash(folder)


def _used(a):
    q, c = np.nonzero(a["winning"] & (a["choice"] >= 0))
    return q, c


def _drop_a_box_cell(a):
    q, c = _used(a)
    span = a["box_hi"][q, c] - a["box_lo"][q, c]
    k = int(np.flatnonzero((span > 0).any(axis=1))[0])
    d = int(np.flatnonzero(span[k] > 0)[0])
    a["box_hi"][q[k], c[k], d] -= 1


def _wrong_rank(a):
    q, c = _used(a)
    v = a["value"][q, c]
    k = int(np.argmax(v))
    a["value"][q[k], c[k]] = 1


def _changed_choice(a):
    q, c = _used(a)
    M = int(a["choice"].max()) + 1
    a["choice"][q[0], c[0]] = (a["choice"][q[0], c[0]] + M // 2 + 1) % max(M, 2)


def _start_outside(a):
    dom = a["winning"].any(axis=0)
    a["start_winning"][int(np.flatnonzero(~dom)[0])] = True


def _changed_input(folder):
    doc = json.loads((folder / "bundle.json").read_text())
    doc["inputs"] = [[-v for v in row] for row in doc["inputs"]]
    (folder / "bundle.json").write_text(json.dumps(doc))


def _tampered_file(folder):
    f = folder / "f.json"
    prog = json.loads(f.read_text())
    prog["code"] = [[("OP_SUB" if op == "OP_ADD" else "OP_ADD" if op == "OP_SUB" else op),
                     *rest] for op, *rest in prog["code"]]
    text = json.dumps(prog)
    assert text != f.read_text()
    f.write_text(text)


def _foreign_operation(folder):
    """A function that asks for an operation outside the allow-list (an external call),
    with the hashes rewritten: refused, never evaluated."""
    f = folder / "f.json"
    prog = json.loads(f.read_text())
    prog["code"].insert(1, ["OP_CALL", 999, [0], None])
    f.write_text(json.dumps(prog))
    _rehash(folder)


CORRUPTIONS = [
    ("reach_safe", "changed input", lambda d: _changed_input(d)),
    ("reach_safe", "dropped box cell", lambda d: _arrays(d, _drop_a_box_cell)),
    ("reach_safe", "wrong rank", lambda d: _arrays(d, _wrong_rank)),
    ("until", "changed choice", lambda d: _arrays(d, _changed_choice)),
    ("patrol_map", "dropped box cell", lambda d: _arrays(d, _drop_a_box_cell)),
    ("patrol", "wrong rank", lambda d: _arrays(d, _wrong_rank)),
    ("automaton", "start outside the domain", lambda d: _arrays(d, _start_outside)),
    ("automaton", "dropped box cell", lambda d: _arrays(d, _drop_a_box_cell)),
    ("safety", "tampered file, hashes kept", _tampered_file),
    ("reach_ode", "an operation outside the allow-list", _foreign_operation),
]


@pytest.mark.parametrize("name,what,corrupt", CORRUPTIONS, ids=[f"{n}-{w}" for n, w, _ in
                                                                 CORRUPTIONS])
def test_corrupted_bundles_are_refused(bundles, tmp_path, name, what, corrupt):
    folder = _copy(bundles[name][0], tmp_path / "b")
    corrupt(folder)
    res = recheck(folder)
    assert not res.holds and res.why, what


def test_the_rechecker_imports_nothing_of_dqverify():
    tree = ast.parse((ROOT / "dqverify" / "recheck.py").read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "a relative import in the re-checker"
            mods.add((node.module or "").split(".")[0])
    assert mods <= {"__future__", "hashlib", "itertools", "json", "dataclasses", "pathlib",
                    "numpy", "casadi"}, mods


def test_the_commands(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(CASES["until"])
    assert main(["export", str(spec), "--proof", str(tmp_path / "p"), "-q"]) == 0
    assert main(["recheck", str(tmp_path / "p")]) == 0
    assert "holds" in capsys.readouterr().out
    _arrays(tmp_path / "p", _wrong_rank)
    assert main(["recheck", str(tmp_path / "p"), "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["holds"] is False
    assert main(["recheck", str(tmp_path / "nothing")]) == 2
    assert "no bundle.json" in capsys.readouterr().err


def test_out_of_scope_bundles_say_so(tmp_path, capsys):
    bisim = ROOT / "specs" / "dcdc_safety_bisim.toml"
    assert main(["export", str(bisim), "--proof", str(tmp_path / "p"), "-q"]) == 0
    assert "not re-checkable: the bisimulation semantics" in capsys.readouterr().out
    assert main(["recheck", str(tmp_path / "p")]) == 3
    assert "not re-checkable" in capsys.readouterr().out


def test_invariants_over_inputs_are_rechecked(tmp_path):
    """G ψ over states and inputs (an input atom): every used pair must satisfy ψ. The
    bundle holds; the choice of one cell switched to an input outside the atom's set (its box
    and the hashes rewritten so that only this check can catch it) is refused."""
    from test_inputs import _toy
    sol = dq.solve(dq.problem_from_toml(_toy()), simulate=False)
    assert sol.verdict == "holds" and sol.problem.input_invariants
    write_proof(sol, tmp_path / "b")
    res = recheck(tmp_path / "b")
    assert res.holds, res.why
    assert any("invariant(s) over states and inputs" in c for c in res.checked)
    slow = sol.problem.input_sets["slow"]
    fast = np.flatnonzero(~slow.contains(sol.inputs))
    near = sol.inner["near"]

    def use_a_fast_input(a):
        q, c = _used(a)
        k = int(np.flatnonzero(near[c])[0])  # a cell where "near -> slow" binds
        a["choice"][q[k], c[k]] = int(fast[0])
        # the box of the new pair, recomputed the abstraction's way, so that the box check
        # passes and only the invariant can refuse it
        m = sol.successor_model()
        lo, hi = m.predict([c[k]], [int(fast[0])])
        a["box_lo"][q[k], c[k]] = lo[0]
        a["box_hi"][q[k], c[k]] = hi[0]
    _arrays(tmp_path / "b", use_a_fast_input)
    res = recheck(tmp_path / "b")
    assert not res.holds, res.checked
    assert "invariant over states and inputs" in res.why[0], res.why
