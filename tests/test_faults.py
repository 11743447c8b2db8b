"""Fault injection: deliberate soundness faults, one at a time, each caught by an independent
check through the CLI (exit 3 and a message naming the check), on at least two specs each.

Every fault is a monkeypatch of one stage of the pipeline; the check that must catch it is
another stage that shares no code with the faulty one. The matrix (fault × check × caught) is
in docs/soundness.md; a fault no check catches is listed there as a limit, and its test here
asserts the outcome that is observed (so that a change in either direction is noticed).
"""

import json
from pathlib import Path

import numpy as np
import pytest

import dqverify.pipeline as pl
import dqverify.symbolic as sy
from dqverify.cli import main

#: every test here runs dqverify end to end on a spec (the e2e marker: docs/testing.md)
pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "specs"


# ----------------------------------------------------------------------- the faults
def growth_shrunk(mp, factor=0.8):
    """The growth bound (the user's and the automatic one) shrunk by a factor."""
    from dqverify.systems.kernels import Kernels
    radius = Kernels.radius
    mp.setattr(Kernels, "radius", lambda self, *a, **k: factor * radius(self, *a, **k))
    table = sy.auto_growth_table
    mp.setattr(sy, "auto_growth_table", lambda *a, **k: factor * table(*a, **k))


def successor_dropped(mp):
    """One layer of successor cells dropped from every box wider than one cell (dim 0)."""
    build = sy.build_uniform

    def faulty(*a, **k):
        tb = build(*a, **k)
        on = (tb.lo[:, 0] >= 0) & (tb.hi[:, 0] > tb.lo[:, 0])
        tb.hi[on, 0] -= 1
        return tb
    mp.setattr(sy, "build_uniform", faulty)


def rk4_coarser(mp):
    """The abstraction's posts integrated with one RK4 step instead of the spec's substeps."""
    build = sy.build_uniform

    def faulty(system, kernels, grid, inputs, tau, substeps, *a, **k):
        return build(system, kernels, grid, inputs, tau, 1, *a, **k)
    mp.setattr(sy, "build_uniform", faulty)


def losing_input(mp):
    """The controller's input replaced, in every fourth winning cell, by one the synthesis did
    not allow."""
    import dqverify.pipeline as p2
    synth = p2.synthesize

    def faulty(task, boxes, inner, outer, **kw):
        c = synth(task, boxes, inner, outer, **kw)
        M = boxes.n_inputs
        for m in range(c.choice.shape[0]):
            cells = np.flatnonzero((c.choice[m] >= 0) & c.winning[m])[::4]
            for i in cells:
                ok = c.permissive[i] if c.permissive is not None else None
                j = c.choice[m, i]
                alt = [x for x in range(M) if x != j and (ok is None or not ok[x])]
                if alt:
                    c.choice[m, i] = alt[0]
        return c
    mp.setattr(p2, "synthesize", faulty)


def optimistic_labels(mp):
    """The labelling made optimistic: the outer cell masks (may intersect) used as the inner
    ones (surely inside) and the other way round."""
    masks = sy.cell_masks

    def faulty(*a, **k):
        inner, outer = masks(*a, **k)
        return outer, inner
    mp.setattr(sy, "cell_masks", faulty)


def enclosure_narrowed(mp):
    """The interval enclosures of sin and cos narrowed to half their width."""
    import dqverify.systems.interval as iv
    trig = iv._trig

    def faulty(a, cos=False):
        r = trig(a, cos)
        mid, half = (r.lo + r.hi) / 2, (r.hi - r.lo) / 4
        return iv.Interval(mid - half, mid + half)
    mp.setattr(iv, "_trig", faulty)


def handover_skip(mp):
    """The dynamic model's handover drops one successor of every (state, input) pair that has
    several (the last one of its row): a neighbour a trajectory can reach is missing."""
    build = pl._dynamic_model

    def faulty(*a, **k):
        dm, inner, outer = build(*a, **k)
        m = dm.model
        off = np.asarray(m.succ_off)
        n = np.diff(off)
        keep = np.ones(len(m.succ), bool)
        keep[off[1:][n >= 2] - 1] = False
        m.succ = np.ascontiguousarray(m.succ[keep])
        m.succ_off = np.concatenate([[0], np.cumsum(n - (n >= 2))]).astype(off.dtype)
        return dm, inner, outer
    mp.setattr(pl, "_dynamic_model", faulty)


def kappa_inflated(mp, factor=50.0):
    """The proven δ-GAS rate κ inflated after its proof (Theorems 1–2 then pass too easily)."""
    import dataclasses
    import dqverify.stability.conditions as cd
    certify = cd.certify
    mp.setattr(cd, "certify", lambda *a, **k: dataclasses.replace(
        certify(*a, **k), kappa=factor * certify(*a, **k).kappa))


FAULTS = {f.__name__: f for f in (growth_shrunk, successor_dropped, rk4_coarser, losing_input,
                                  optimistic_labels, enclosure_narrowed, handover_skip,
                                  kappa_inflated)}


def _vehicle_auto(tmp_path):
    """The vehicle with the automatic growth bound (its dynamics read sin, cos, tan)."""
    text = (SPECS / "vehicle_reach_avoid.toml").read_text()
    a = text.index("[growth_bound]")
    b = text.index("[sets.obstacle]")
    p = tmp_path / "vehicle_auto.toml"
    p.write_text(text[:a] + '[growth_bound]\nkind = "auto"\n\n' + text[b:])
    return p


def _spec(name, tmp_path):
    return _vehicle_auto(tmp_path) if name == "vehicle_auto" else SPECS / f"{name}.toml"


#: fault -> [(spec, expected exit, text the output must contain)]
MATRIX = {
    "growth_shrunk": [("vehicle_reach_avoid", 3, "growth-bound sampling"),
                      ("dcdc_safety", 3, "growth-bound sampling"),
                      # the sampled points miss it; the corners' proven enclosures do not
                      ("integrator_ordering", 3, "proven enclosure of the sampled posts")],
    "successor_dropped": [("vehicle_reach_avoid", 3, "growth-bound sampling"),
                          ("dcdc_safety", 3, "growth-bound sampling")],
    "losing_input": [("vehicle_reach_avoid", 3, "independent check on the abstraction"),
                     ("dcdc_safety", 3, "independent check on the abstraction")],
    "enclosure_narrowed": [("vehicle_auto", 3, "automatic growth bound is refuted"),
                           ("unicycle_reach", 3, "automatic growth bound is refuted")],
    "optimistic_labels": [("vehicle_reach_avoid", 3, "simulation of the real dynamics"),
                          ("dcdc_safety", 3, "simulation of the real dynamics")],
    # caught by the sampling of the dynamic model, before any synthesis (it used to be the
    # simulation that caught it)
    "handover_skip": [("integrator_patrol_dynamic", 3, "land outside their successors"),
                      ("integrator_patrol_zoom", 3, "land outside their successors")],
    "kappa_inflated": [("dcdc_safety_bisim", 3, "certificate sampling"),
                       ("contracting_reach_bisim", 3, "certificate sampling")],
    # not caught (a documented limit in docs/soundness.md): the observed outcome
    "rk4_coarser": [("vehicle_reach_avoid", 0, ""), ("dcdc_safety", 0, "")],
}


@pytest.mark.parametrize("fault,spec,rc_expected,needle",
                         [(f, s, rc, t) for f, rows in MATRIX.items() for s, rc, t in rows])
def test_fault_is_caught(tmp_path, monkeypatch, capsys, fault, spec, rc_expected, needle):
    if spec == "unicycle_reach":
        pytest.importorskip("dqverify_unicycle")
    FAULTS[fault](monkeypatch)
    rc = main(["verify", str(_spec(spec, tmp_path)), "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    out = cap.out + cap.err
    assert rc == rc_expected, out[-3000:]
    assert needle in out, out[-3000:]
    if rc == 3 and needle.startswith("simulation"):
        assert "FAILED" in out.split(needle, 1)[1].splitlines()[0], out[-3000:]
    assert "internal error" not in out


@pytest.mark.parametrize("spec", ["vehicle_reach_avoid", "dcdc_safety", "integrator_ordering"])
def test_without_faults_the_same_specs_hold(tmp_path, capsys, spec):
    rc = main(["verify", str(_spec(spec, tmp_path)), "--out", str(tmp_path / "o")])
    assert rc == 0, capsys.readouterr().err[-3000:]
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["verdict"] == "holds"
