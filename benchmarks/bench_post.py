"""Benchmark: what ``[abstraction] post = "validated"`` (the proven RK4 error bound) costs and
changes against ``post = "rk4"``, per spec.

    python benchmarks/bench_post.py [--repeat K] [SPEC ...]

For each spec (default: SCOTS's vehicle, DC-DC and aircraft), in one process, A/B interleaved
K times (default 3), both under ``between_samples = "sampled"``: the abstraction's
transitions and seconds under each post, the seconds of the bound itself, the bound (largest
over the inputs, in state units and in cells) and the winning domain. Prints medians and the
ratio validated / rk4 of the abstraction time (the bound included).
"""
import statistics
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import dqverify as dq  # noqa: E402
from dqverify.io.spec import parse_spec  # noqa: E402

SPECS = ["vehicle_reach_avoid", "dcdc_safety", "aircraft_landing"]


def run(spec: Path, post: str):
    data = tomllib.loads(spec.read_text())
    data.setdefault("abstraction", {})["post"] = post
    data["specification"]["between_samples"] = "sampled"
    p = parse_spec(data, file=str(spec))
    sol = dq.solve(p, simulate=False)
    t = sol.timings
    return sol, t.get("abstraction_s", 0.0) + t.get("post_s", 0.0), t.get("post_s", 0.0)


def main():
    args = sys.argv[1:]
    k = 3
    if args[:1] == ["--repeat"]:
        k, args = int(args[1]), args[2:]
    specs = [Path(a) for a in args] or [ROOT / "specs" / f"{s}.toml" for s in SPECS]
    print(f"{'spec':22} {'post':9} {'transitions':>12} {'lost':>8} {'domain':>8} "
          f"{'abstr s':>8} {'bound s':>8} {'bound':>10} {'cells':>9} {'ratio':>6}")
    for spec in specs:
        run(spec, "rk4")  # compile and warm the kernels
        secs = {"rk4": [], "validated": []}
        last = {}
        for _ in range(k):
            for post in ("rk4", "validated"):
                sol, s, b = run(spec, post)
                secs[post].append(s)
                last[post] = (sol, b)
        base = last["rk4"][0].boxes.n_transitions
        for post in ("rk4", "validated"):
            sol, b = last[post]
            pe = sol.post
            bound = float(pe.bound.max()) if pe is not None else 0.0
            cells = float((pe.bound / sol.grid.eta).max()) if pe is not None else 0.0
            med = statistics.median(secs[post])
            ratio = med / statistics.median(secs["rk4"])
            print(f"{spec.stem:22} {post:9} {sol.boxes.n_transitions:>12} "
                  f"{base - sol.boxes.n_transitions:>8} {sol.controller.domain_size:>8} "
                  f"{med:>8.3f} {b:>8.3f} {bound:>10.3g} {cells:>9.2g} {ratio:>6.2f}")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"({time.perf_counter() - t0:.0f} s)")
