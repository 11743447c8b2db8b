"""Audit: does any verified run enter an avoided set between samples? (issue #26, done-when)

    python benchmarks/audit_between_samples.py [SPEC ...]

For each spec (default: every spec in specs/), ``dqverify verify`` runs in a fresh process
into a scratch folder with the spec's own settings. For a verified run (exit 0) its
``trajectory.csv`` is re-integrated independently: casadi's own RK4 expression (not the
compiled kernels the tool integrates with), 200 steps per period, from each recorded state
under its recorded input, and every step's point is tested against every set the report lists
as avoided at all times (``simulation.clearance``), by the sets' exact membership (periodic
coordinates wrapped into the state space's range). Prints per spec the exit code, the guarantee
the verdict carries (``between_samples`` and ``post``), the points checked and the points found
inside an avoided set (must be 0 under "proven"), and the smallest clearance the tool reported.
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
        if r.returncode != 0 or not traj.exists() or not clearance:
            return r.returncode, guarantee, post, 0, 0, None, secs
        p = load_spec(spec)
        if p.system.discrete:
            return r.returncode, guarantee, post, 0, 0, min(clearance.values()), secs
        rows = np.genfromtxt(traj, delimiter=",", names=True, dtype=float)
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
        inside = np.zeros(len(P), bool)
        for name in clearance:
            inside |= np.asarray(p.sets[name].contains(P), bool)
        return (r.returncode, guarantee, post, len(P), int(inside.sum()),
                min(clearance.values()), secs)


def main():
    specs = [Path(a) for a in sys.argv[1:]] or sorted((ROOT / "specs").glob("*.toml"))
    print(f"{'spec':30} {'exit':>4} {'between':>8} {'post':>9} {'points':>9} {'inside':>6} "
          f"{'clearance':>10} {'s':>6}")
    for spec in specs:
        rc, g, post, pts, bad, clear, secs = audit(spec)
        c = "-" if clear is None else f"{clear:.4g}"
        print(f"{spec.stem:30} {rc:>4} {g:>8} {post:>9} {pts:>9} {bad:>6} {c:>10} {secs:>6.1f}",
              flush=True)


if __name__ == "__main__":
    main()
