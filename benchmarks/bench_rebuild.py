"""Benchmark: a refinement round that rebuilds only the changed regions' rows, against a
rebuild from scratch (the same model, array for array: tests/test_refinement.py).

    python benchmarks/bench_rebuild.py [--runs 3] [--side 20]

The open track at side 20 (benchmarks/bench_open_track.py's scaling of
specs/vehicle_open_track.toml): the chooser's chain, then the round the loop makes (regions
18-20 and 41-43 enlarged). Times the second round's abstraction both ways, interleaved in one
process (A/B), and prints the medians and their ratio.
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402

import dqverify as dq  # noqa: E402
from bench_open_track import scaled_spec  # noqa: E402
from dqverify.abstractions.refinement import enlarge  # noqa: E402
from dqverify.pipeline import _dynamic_model, input_lattice, problem_kernels, regions_of  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--side", type=float, default=20.0)
    ap.add_argument("--changed", default="18,19,20,41,42,43")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        spec = Path(d) / "track.toml"
        spec.write_text(scaled_spec(args.side))
        p = dq.load_spec(spec)
    kern = problem_kernels(p, {})
    U = input_lattice(p)
    _, regions = regions_of(p, kern)
    first = _dynamic_model(p, regions, kern, U, "refinement")[0]
    changed = [int(c) for c in args.changed.split(",")]
    new = enlarge(regions, changed, heading_dim=first.heading_dim, period=first.period)
    _dynamic_model(p, new, kern, U, "refinement", reuse=first)  # warm both paths
    times = {"scratch": [], "reuse": []}
    for _ in range(args.runs):
        for how in ("scratch", "reuse"):
            t = time.perf_counter()
            dm = _dynamic_model(p, new, kern, U, "refinement",
                                reuse=first if how == "reuse" else None)[0]
            times[how].append(time.perf_counter() - t)
            del dm
    a, b = statistics.median(times["scratch"]), statistics.median(times["reuse"])
    print(f"side {args.side:g}: {len(regions)} regions, {first.n_states:,d} states in round 0; "
          f"{len(changed)} regions changed")
    print(f"round 1 abstraction: from scratch {a:.3f} s, reusing the unchanged rows {b:.3f} s "
          f"(medians of {args.runs}); reuse/scratch = {b / a:.3f}")
    print("runs:", {k: [round(x, 3) for x in v] for k, v in times.items()},
          "states", int(np.sum(first.states_per_region())))


if __name__ == "__main__":
    main()
