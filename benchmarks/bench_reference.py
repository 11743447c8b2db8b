"""Benchmark: SCOTS v0.2's vehicle and DC-DC examples, median of N fresh processes.

    python benchmarks/bench_reference.py [--runs 5]

Prints states, transitions, domain size, abstraction / synthesis / total
seconds (median), peak memory (median), and two ratios: against the generic
path measured in the same run (no translation-invariance shortcut), and
against SCOTS v0.2's figures on this machine class (REFERENCE.md: vehicle
1.89 s + 0.15 s, 266 MB; DC-DC 0.25 s + 0.008 s, 49 MB; the patrol problem with
SCOTS's BDD implementation, vehicle_recurrence: 220-253 s, middle 236.5 s, 157 MB). The first process
compiles the kernels into the cache; its compile time is reported apart.
"""
import argparse
import json
import os
import tempfile
import time
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCOTS = {"vehicle_patrol_uniform": {"abstraction_s": 62.0, "synthesis_s": 175.0,
                                    "total_s": 236.5, "peak_mb": 157},
         "vehicle_reach_avoid": {"abstraction_s": 1.89, "synthesis_s": 0.15, "total_s": 2.04,
                                 "peak_mb": 266},
         "dcdc_safety": {"abstraction_s": 0.25, "synthesis_s": 0.008, "total_s": 0.26,
                         "peak_mb": 49}}


def run(spec, generic=False, cache=None):
    cmd = [sys.executable, str(ROOT / "benchmarks" / "run_once.py"), str(spec)]
    if generic:
        cmd.append("--generic")
    env = dict(os.environ)
    if cache:
        env["DQVERIFY_CACHE_DIR"] = cache
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


def end_to_end(spec):
    """Wall time of the whole ``dqverify verify`` command (process start to exit)."""
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out", out, "-q"],
                       check=True, capture_output=True)
        return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    for name in ("vehicle_reach_avoid", "dcdc_safety", "vehicle_patrol_uniform"):
        spec = ROOT / "specs" / f"{name}.toml"
        with tempfile.TemporaryDirectory() as fresh:
            first = run(spec, cache=fresh)  # generated kernels compiled from scratch
        run(spec)  # fills the default kernel cache
        runs = [run(spec) for _ in range(args.runs)]
        base = [run(spec, generic=True) for _ in range(max(3, args.runs // 2))]
        med = {k: statistics.median(r[k] for r in runs)
               for k in ("abstraction_s", "synthesis_s", "total_s", "peak_mb", "compile_s")}
        bmed = statistics.median(r["total_s"] for r in base)
        r0 = runs[0]
        sc = SCOTS[name]
        print(f"{name}: {r0['states']} states, {r0['transitions']} transitions, "
              f"domain {r0['domain']}")
        print(f"  abstraction {med['abstraction_s']:.3f} s  synthesis {med['synthesis_s']:.3f} s  "
              f"total {med['total_s']:.3f} s  (median of {args.runs})  peak {med['peak_mb']:.0f} MB")
        print(f"  kernel load from cache {med['compile_s']:.3f} s; compile with an empty cache "
              f"{first['compile_s']:.3f} s")
        print(f"  generic path (no invariance shortcut): total {bmed:.3f} s  "
              f"-> speed-up x{bmed / med['total_s']:.2f}")
        e2e = statistics.median(end_to_end(spec) for _ in range(max(1, args.runs // 2)))
        print(f"  end to end (dqverify verify: solve, checks, simulation, files): {e2e:.2f} s")
        print(f"  SCOTS v0.2 (REFERENCE.md): total {sc['total_s']} s, {sc['peak_mb']} MB "
              f"-> dqverify x{sc['total_s'] / med['total_s']:.2f} faster, "
              f"memory ratio {med['peak_mb'] / sc['peak_mb']:.2f}")


if __name__ == "__main__":
    main()
