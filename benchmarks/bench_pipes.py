"""Benchmark: what ``between_samples = "proven"`` (flow pipes) costs and changes, per spec.

    python benchmarks/bench_pipes.py [SPEC ...]

For each spec (default: the uniform specs whose formula the fixed points solve and that
"proven" accepts), in one process and the same run: the spec as it is ("sampled") and with
``between_samples = "proven"``, one after the other (A/B). Prints the verdict, the winning
domain, the pairs the pipes disabled, the pieces, the looseness and the seconds of each.
"""
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import dqverify as dq  # noqa: E402
from dqverify.errors import DQVerifyError  # noqa: E402
from dqverify.io.spec import parse_spec  # noqa: E402

SPECS = ["vehicle_reach_avoid", "unicycle_reach", "dcdc_safety", "dcdc_recurrence",
         "vehicle_patrol_uniform", "vehicle3d_slow"]


def run(spec: Path, between: str):
    import tomllib
    data = tomllib.loads(spec.read_text())
    data["specification"]["between_samples"] = between
    p = parse_spec(data, file=str(spec))
    t = time.perf_counter()
    sol = dq.solve(p)
    return sol, time.perf_counter() - t


def main():
    specs = [Path(a) for a in sys.argv[1:]] or [ROOT / "specs" / f"{s}.toml" for s in SPECS]
    print(f"{'spec':28} {'guarantee':9} {'verdict':13} {'domain':>9} {'disabled':>10} "
          f"{'pieces':>6} {'loose':>6} {'pipes s':>8} {'run s':>7}")
    for spec in specs:
        for between in ("sampled", "proven"):
            try:
                sol, secs = run(spec, between)
            except DQVerifyError as e:
                print(f"{spec.stem:28} {between:9} refused: {str(e).splitlines()[0][:90]}")
                continue
            pc = getattr(sol, "pipes", None)
            print(f"{spec.stem:28} {between:9} {sol.verdict:13} {sol.controller.domain_size:9,d} "
                  + (f"{pc.disabled:10,d} {pc.pieces:6d} {pc.looseness_cells:6.3f} "
                     f"{pc.seconds:8.2f}" if pc else f"{'-':>10} {'-':>6} {'-':>6} {'-':>8}")
                  + f" {secs:7.2f}", flush=True)


if __name__ == "__main__":
    main()
