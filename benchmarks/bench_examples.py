"""Benchmark: SCOTS v0.2's examples as specs, median of N fresh processes.

    python benchmarks/bench_examples.py [--runs 3] [--only aircraft_landing,...]

For each example: states, inputs, transitions, winning domain, abstraction / synthesis seconds
(median of ``run_once.py`` processes: abstraction and synthesis only), the whole
``dqverify verify`` command (median wall time, with the independent checks, the simulation and
the files), peak memory (median), and SCOTS v0.2's figures on this machine class from
REFERENCE.md with the ratio SCOTS / dqverify of abstraction + synthesis (of the abstraction
alone where SCOTS's synthesis never finished, marked "abstraction"). The first process of each
example fills the kernel cache and is not counted.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_reference import run  # noqa: E402

#: SCOTS v0.2 on this machine class (REFERENCE.md §4 and §5): abstraction and synthesis
#: seconds (None: not measured or never finished) and peak memory
SCOTS = {
    "aircraft_landing": {"abstraction_s": 336.0, "synthesis_s": None, "peak_mb": 22_000,
                         "note": "abstraction 336 s, 22 GB; killed in synthesis"},
    "vehicle_reach_avoid": {"abstraction_s": 1.89, "synthesis_s": 0.15, "peak_mb": 266,
                            "note": "1.89 s + 0.15 s, 266 MB"},
    "dcdc_safety": {"abstraction_s": 0.25, "synthesis_s": 0.008, "peak_mb": 49,
                    "note": "0.25 s + 0.008 s, 49 MB"},
    "dcdc_recurrence": {"abstraction_s": None, "synthesis_s": None, "peak_mb": None,
                        "note": "not measured"},
}
EXAMPLES = ["aircraft_landing", "dcdc_recurrence", "vehicle_reach_avoid", "dcdc_safety"]


def verify_wall(spec):
    """Wall time and report of one whole ``dqverify verify`` process."""
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        rc = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out", out,
                             "-q"], capture_output=True).returncode
        wall = time.perf_counter() - t
        rep = json.loads((Path(out) / "report.json").read_text())
    return wall, rc, rep


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--only", default="", help="comma-separated example names")
    args = ap.parse_args()
    names = [n for n in EXAMPLES if not args.only or n in args.only.split(",")]
    print("| example | states | inputs | transitions | domain | abstraction | synthesis "
          "| verify (whole run) | exit | peak memory | SCOTS v0.2 | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        spec = ROOT / "specs" / f"{name}.toml"
        run(spec)  # fills the kernel cache
        rs = [run(spec) for _ in range(args.runs)]
        vs = [verify_wall(spec) for _ in range(args.runs)]
        med = {k: statistics.median(r[k] for r in rs)
               for k in ("abstraction_s", "synthesis_s", "peak_mb")}
        wall = statistics.median(v[0] for v in vs)
        peak = statistics.median(v[2]["peak_memory_mb"] for v in vs)
        rep = vs[0][2]
        s = SCOTS[name]
        if s["abstraction_s"] and s["synthesis_s"] is not None:
            ratio = (f"{(s['abstraction_s'] + s['synthesis_s']) / (med['abstraction_s'] + med['synthesis_s']):.1f}x")
        elif s["abstraction_s"]:
            ratio = f"{s['abstraction_s'] / med['abstraction_s']:.0f}x (abstraction)"
        else:
            ratio = "—"
        print(f"| {name} | {rep['states']:,} | {rep['inputs']} | {rep['transitions']:,} "
              f"| {rep['domain_size']:,} | {med['abstraction_s']:.2f} s "
              f"| {med['synthesis_s']:.2f} s | {wall:.2f} s | {vs[0][1]} | {peak:,.0f} MB "
              f"| {s['note']} | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
