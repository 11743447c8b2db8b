"""Synthesized controllers checked against the brute-force closed-loop oracle
``tests/oracles/closed_loop_brute.py`` (written from the docs only, sharing no code with
``dqverify.checks`` or the fixed points).

Soundness: from every cell of the controller's domain (each initial memory that wins there),
every run of the closed loop on the abstraction satisfies the formula. Completeness: the
domain equals the winning set of the oracle's own fixed points on the explicit game.
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from dqverify.games.formula import classify, parse_formula
from dqverify.games.synthesize import synthesize
from dqverify.testing import ATOMS, box_games

_PATH = Path(__file__).resolve().parent / "oracles" / "closed_loop_brute.py"
_spec = importlib.util.spec_from_file_location("closed_loop_brute", _PATH)
O = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("closed_loop_brute", O)
_spec.loader.exec_module(O)

FORMULAS = [
    "G a",
    "F t1",
    "a U t1",
    "!b U t1",
    "G a & F t1",
    "G F t1",
    "G a & G F t1 & G F t2",
    "F G a",
    "G b & F G a",
    "G !b & F G a",
    "G (a -> F t1)",
    "G !b & G F t2 & G (a -> F t1)",
]


# box_games as asked for, and the same with narrower boxes (more games with a non-empty,
# non-trivial winning domain: wide boxes and random masks mostly give empty domains)
GAMES = st.one_of(box_games(max_cells=60, max_inputs=3),
                  box_games(max_cells=60, max_inputs=3, max_width=2),
                  box_games(max_cells=60, max_inputs=3, max_width=1))


def _dense(masks):
    """Masks with a dense ``a`` (a | b | t2) and a sparse ``b`` (b & t1 & t2): invariants
    G a, G !b hold on most cells, so more games have something to win."""
    m = dict(masks)
    m["a"] = masks["a"] | masks["b"] | masks["t2"]
    m["b"] = masks["b"] & masks["t1"] & masks["t2"]
    return m


def _size(N):
    return "<10" if N < 10 else "<30" if N < 30 else "<=60"


def check_game(text, tb, masks, report=True):
    task = classify(parse_formula(text, ATOMS))
    ctrl = synthesize(task, tb, masks, masks)
    N = tb.n_cells
    table = O.successor_table(tb)
    dom = O.domain_of(ctrl)
    if report:
        event(f"formula {text}")
        event(f"cells {_size(N)}")
        event(f"domain {'empty' if not dom.any() else 'all' if dom.all() else 'part'}")
    # soundness: every run from every winning cell (every initial memory winning there)
    g = O.closed_loop(tb, ctrl, np.flatnonzero(dom), all_initial=True, table=table)
    O.check_runs(g, task, masks, N)
    # completeness: the domain is the whole winning set
    mine = O.winning_cells(tb, task, masks, table=table)
    diff = np.flatnonzero(mine != dom)
    assert not len(diff), (f"{text}: winning sets differ at cells {diff.tolist()}: "
                           f"oracle {mine[diff].tolist()}, synthesized {dom[diff].tolist()}")
    if task.kind in ("safety", "reach", "until"):
        assert np.array_equal(np.asarray(ctrl.winning, bool)[0], mine)
    return task, ctrl


@pytest.mark.parametrize("text", FORMULAS)
@given(data=GAMES, dense=st.booleans())
@settings(max_examples=40, deadline=None)
def test_synthesized_controllers_satisfy_formula_on_every_run(text, data, dense):
    tb, masks = data
    if dense:
        masks = _dense(masks)
    event(f"masks {'dense' if dense else 'raw'}")
    check_game(text, tb, masks)


@given(data=box_games(max_cells=60, max_inputs=3))
@settings(max_examples=40, deadline=None)
def test_oracle_successors_match_the_boxes_own_enumeration(data):
    """The oracle's itertools enumeration of a box agrees with TransitionBoxes.successors."""
    tb, _ = data
    M = tb.n_inputs
    for p in range(tb.n_cells * M):
        assert O.successors(tb, p) == sorted(int(c) for c in tb.successors(p // M, p % M))
