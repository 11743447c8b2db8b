"""Audit: does any verified run enter an avoided set between samples? (issue #26, done-when)

    python benchmarks/audit_between_samples.py [SPEC ...]
    python benchmarks/audit_between_samples.py --fuzz N

For each spec (default: every spec in specs/), ``dqverify verify`` runs in a fresh process
into a scratch folder with the spec's own settings. For a verified run (exit 0) its
``trajectory.csv`` is re-integrated independently: casadi's own RK4 expression (not the
compiled kernels the tool integrates with), 200 steps per period, from each recorded state
under its recorded input, and every step's point is tested against what must hold at all times
(the formula's obligation, :func:`dqverify.games.formula.between_samples_obligation`: the
``stay`` of G p, p or q for p U q, the G p conjuncts of an automaton formula) and against every
set the report lists as avoided (``simulation.clearance``), by the sets' exact membership
(periodic coordinates wrapped into the state space's range). Formulas with no obligation and
no avoided set are not re-integrated. Prints per spec the exit code, the guarantee
the verdict carries (``between_samples`` and ``post``), the points checked and the points found
inside an avoided set (must be 0 under "proven"), and the smallest clearance the tool reported.
``--fuzz N``: N specs drawn from the spec fuzzer (:func:`dqverify.fuzz.spec_documents`,
hypothesis derandomised: the same N every time) instead. A summary line ends the table.
"""
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dqverify.games.formula import between_samples_obligation, holds_at  # noqa: E402
from dqverify.io.spec import load_spec  # noqa: E402

STEPS = 200


def audit(spec: Path) -> tuple:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "o"
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out",
                            str(out), "-q"], capture_output=True, text=True, timeout=1800)
        secs = time.perf_counter() - t
        rep_f = out / "report.json"
        if not rep_f.exists():
            return r.returncode, "-", "-", 0, 0, None, secs
        rep = json.loads(rep_f.read_text())
        guarantee = (rep.get("between_samples") or {}).get("guarantee", "-")
        post = (rep.get("post") or {}).get("method", "-")
        sim = rep.get("simulation") or {}
        clearance = sim.get("clearance") or {}
        traj = out / "trajectory.csv"
        p = load_spec(spec)
        preds, _ = between_samples_obligation(p.task, p.formula)
        if r.returncode != 0 or not traj.exists() or not (clearance or preds):
            return r.returncode, guarantee, post, 0, 0, None, secs
        if p.system.discrete:
            return r.returncode, guarantee, post, 0, 0, min(clearance.values(), default=None), \
                secs
        rows = np.atleast_1d(np.genfromtxt(traj, delimiter=",", names=True, dtype=float))
        if len(rows) < 2:  # no period simulated (the start already decides the run)
            return r.returncode, guarantee, post, 0, 0, min(clearance.values(), default=None), \
                secs
        names = rows.dtype.names
        n, m = p.system.n, len(p.system.input_names)
        X = np.column_stack([rows[c] for c in names[1:1 + n]])
        U = np.column_stack([rows[c] for c in names[1 + n:1 + n + m]])
        step = p.system.post_function(p.tau / STEPS, 1)  # one RK4 step of τ/200
        F = step.map(len(X) - 1)
        Y = X[:-1].T.copy()
        pts = []
        for _ in range(STEPS):
            Y = np.asarray(F(Y, U[:-1].T))
            pts.append(Y.T.copy())
        P = np.concatenate(pts)
        per = np.asarray(p.periodic, bool)
        lo, hi = np.asarray(p.state_lower, float), np.asarray(p.state_upper, float)
        P[:, per] = lo[per] + np.mod(P[:, per] - lo[per], (hi - lo)[per])
        member = {name: np.asarray(s.contains(P), bool) for name, s in p.sets.items()}
        inside = np.zeros(len(P), bool)
        for name in clearance:
            inside |= member[name]
        if preds:  # what must hold at all times: one of the obligation's predicates
            ok = np.zeros(len(P), bool)
            for f in preds:
                ok |= np.broadcast_to(np.asarray(holds_at(f, member), bool), ok.shape)
            inside |= ~ok
        return (r.returncode, guarantee, post, len(P), int(inside.sum()),
                min(clearance.values(), default=None), secs)


def _fuzzed(n: int, folder: Path) -> list:
    """N spec files drawn from the fuzzer's generator (hypothesis, derandomised)."""
    from hypothesis import HealthCheck, given, settings

    from dqverify.fuzz import spec_documents, to_toml
    docs = []

    @settings(max_examples=n, database=None, derandomize=True, deadline=None,
              suppress_health_check=list(HealthCheck))
    @given(spec_documents())
    def draw(doc):
        docs.append(doc)
    draw()
    out = []
    for k, doc in enumerate(docs[:n]):
        f = folder / f"fuzz{k:03d}.toml"
        f.write_text(to_toml(doc))
        out.append(f)
    return out


def main():
    args = sys.argv[1:]
    tmp = None
    if args[:1] == ["--fuzz"]:
        tmp = tempfile.TemporaryDirectory()
        specs = _fuzzed(int(args[1]), Path(tmp.name))
    else:
        specs = [Path(a) for a in args] or sorted((ROOT / "specs").glob("*.toml"))
    totals = {"verified": 0, "proven": 0, "points": 0, "inside": 0, "inside_proven": 0}
    print(f"{'spec':30} {'exit':>4} {'between':>8} {'post':>9} {'points':>9} {'inside':>6} "
          f"{'clearance':>10} {'s':>6}")
    for spec in specs:
        rc, g, post, pts, bad, clear, secs = audit(spec)
        c = "-" if clear is None else f"{clear:.4g}"
        print(f"{spec.stem:30} {rc:>4} {g:>8} {post:>9} {pts:>9} {bad:>6} {c:>10} {secs:>6.1f}",
              flush=True)
        totals["verified"] += rc == 0
        totals["proven"] += rc == 0 and g == "proven"
        totals["points"] += pts
        totals["inside"] += bad
        totals["inside_proven"] += bad if g == "proven" else 0
    print(f"{len(specs)} specs: {totals['verified']} verified ({totals['proven']} proven between "
          f"samples); {totals['points']:,} re-integrated points, {totals['inside']} inside an "
          f"avoided set ({totals['inside_proven']} under \"proven\")")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
