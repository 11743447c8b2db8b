"""The memory guard's estimate against the measured peak, spec by spec.

    python benchmarks/memory_guard.py [--budget F] [SPEC ...]

For each spec (default: every spec of specs/) the estimate ``dqverify check``
prints for the run it would make (``pipeline.run_estimate``: stored boxes or block tables) is compared with the peak resident memory of a
``dqverify verify`` run in a fresh subprocess (``report.json``'s ``peak_memory_mb``, the
process's VmHWM). Prints one line per spec: the estimate before the abstraction (``check``'s),
the run's own estimate after it (``execution.memory_estimate_mb`` of report.json: the
resident memory then plus the synthesis arrays counted from the boxes; in memory on stored
boxes only), the peak, and each estimate over the peak. The band is checked on the later
estimate where the run gives one. The issue's target: peak ≤ estimate ≤ 1.3 × peak, or + 150 MB where the
libraries' own baseline dominates. With ``--budget F`` each spec runs under ``--max-memory`` =
F × its in-memory estimate instead (tiles where the stored route does not fit): the line then
compares the peak with that budget, which a tiled run must stay under. Run it with warm kernel
caches (after any verify run on this
machine): a first run also holds numba/LLVM's compiler (dcdc_safety: 504 MB cold, 241 MB warm).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    import argparse

    import dqverify as dq
    from dqverify.pipeline import run_estimate
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=None)
    ap.add_argument("specs", nargs="*")
    args = ap.parse_args(argv)
    specs = [Path(a) for a in args.specs] or sorted((ROOT / "specs").glob("*.toml"))
    print(f"{'spec':28s} {'before MB':>10s} {'after MB':>9s} {'peak MB':>9s} {'before/pk':>9s} "
          f"{'after/pk':>9s} {'after-pk':>9s}")
    bad = 0
    for spec in specs:
        p = dq.load_spec(spec)
        if p.scheduler is not None or p.tile_cells is not None:
            continue
        if p.kind == "uniform":
            need, rep, _ = run_estimate(p, p.state_grid())
        elif args.budget is not None:
            continue
        else:  # dynamic: only the run's own estimate (the transitions are unknown before)
            need, rep = None, "dynamic"
        extra = []
        if args.budget is not None:
            need = int(args.budget * need)
            extra = ["--max-memory", str(need)]
        with tempfile.TemporaryDirectory() as out:
            r = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out",
                                out, "-q"] + extra, capture_output=True, text=True)
            rep = Path(out) / "report.json"
            if not rep.exists():
                print(f"{spec.stem:28s} (no report: exit {r.returncode})")
                continue
            report = json.loads(rep.read_text())
            peak = report["peak_memory_mb"] * 2 ** 20
        peak_mb = peak / 2 ** 20
        if need is None:
            after_mb = report["execution"]["memory_estimate_mb"]
            after = after_mb * 2 ** 20
            ok = peak <= after <= max(1.3 * peak, peak + 150 * 2 ** 20)
            bad += not ok
            print(f"{spec.stem + ' (dynamic)':28s} {'-':>10s} {after_mb:9.0f} {peak_mb:9.0f} "
                  f"{'-':>9s} {after / peak:9.2f} {after_mb - peak_mb:9.0f}  "
                  f"{'ok' if ok else 'OUT OF BAND'}")
            continue
        est_mb = need / 2 ** 20
        if args.budget is not None:  # under a budget: the peak must stay below it
            ok = peak <= need
            print(f"{spec.stem:28s} budget {est_mb:8.0f} MB  peak {peak_mb:8.0f} MB  "
                  f"{report['execution']['mode']:10s} {'ok' if ok else 'OVER BUDGET'}")
            bad += not ok
            continue
        after_mb = report["execution"].get("memory_estimate_mb") or est_mb
        after = after_mb * 2 ** 20
        ok = peak <= need and peak <= after <= max(1.3 * peak, peak + 150 * 2 ** 20)
        bad += not ok
        name = spec.stem + (" (factored)" if rep == "factored" else "")
        print(f"{name:28s} {est_mb:10.0f} {after_mb:9.0f} {peak_mb:9.0f} {need / peak:9.2f} "
              f"{after / peak:9.2f} {after_mb - peak_mb:9.0f}  {'ok' if ok else 'OUT OF BAND'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
