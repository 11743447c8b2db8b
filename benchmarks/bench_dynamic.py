"""Benchmark: dynamic (region-based) against uniform abstraction on patrol problems.

    python benchmarks/bench_dynamic.py [--runs 3]

For each dynamic spec, in the same run: the dynamic abstraction, and the uniform
abstraction of the same problem at the finest precision the regions use (η = Λ μ_min;
for the vehicle this is the 91,035-cell grid of vehicle_patrol_uniform). Prints abstract
states, transitions, abstraction and synthesis seconds (medians of fresh processes), peak
memory, whether the patrol is realizable, and the ratio of each.
"""
import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SPECS = ["integrator_patrol_dynamic", "integrator_patrol_zoom", "vehicle_patrol",
         "vehicle_patrol_zoom", "contracting_reach_log"]


def run(spec, *flags):
    cmd = [sys.executable, str(ROOT / "benchmarks" / "run_once.py"), str(spec), *flags]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def med(runs, key):
    return statistics.median(r[key] for r in runs)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    for name in SPECS:
        spec = ROOT / "specs" / f"{name}.toml"
        run(spec)  # warm the kernel cache
        dyn = [run(spec) for _ in range(args.runs)]
        uni = [run(spec, "--uniform") for _ in range(args.runs)]
        d, u = dyn[0], uni[0]
        print(f"{name}: dynamic {d['regions']} regions")
        for label, key, fmt in (("abstract states", "states", "{:.0f}"),
                                ("transitions", "transitions", "{:.0f}"),
                                ("abstraction s", "abstraction_s", "{:.3f}"),
                                ("synthesis s", "synthesis_s", "{:.3f}"),
                                ("peak MB", "peak_mb", "{:.0f}")):
            a, b = med(dyn, key), med(uni, key)
            print(f"  {label:16s} dynamic {fmt.format(a):>10s}  uniform {fmt.format(b):>10s}"
                  f"  ratio uniform/dynamic {b / a if a else float('inf'):.2f}")
        print(f"  realizable       dynamic {d['realizable']}  uniform {u['realizable']}")


if __name__ == "__main__":
    main()
