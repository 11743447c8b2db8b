"""Benchmark: how the abstraction grows with the workspace, dynamic against uniform.

    python benchmarks/bench_workspace.py [--scales 1,2,4] [--plot docs/workspace.png]

The corridor problem of ``specs/integrator_patrol_zoom.toml`` (a square track around a block,
patrolling two corners) in a workspace s times as wide (s² times the area; the track keeps its
width, the block grows, the targets stay in the corners, cell sizes and dynamics unchanged): for
each s the dynamic abstraction (zoom quantizer along the guide path) is built, solved and
checked, and its abstract states and transitions are printed beside the uniform grid at the
dynamic model's finest precision (what a uniform abstraction of the same accuracy needs),
with the reduction and the wall time of the whole verify (one run each). ``--plot`` draws
states against the workspace area, both abstractions, on log axes.
"""
import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def scaled_spec(s: float) -> str:
    """The spec with the workspace side L = 20 s: the block leaves the same 1.5-wide track
    around it, the targets stay 1×1 in their corners."""
    L = 20 * s
    text = (ROOT / "specs" / "integrator_patrol_zoom.toml").read_text()
    text = text.replace('name = "integrator_patrol_zoom"', f'name = "integrator_patrol_x{s:g}"')
    text = text.replace("upper = [20, 20]\neta", f"upper = [{L:g}, {L:g}]\neta")
    text = text.replace("boxes = [[[1.5, 18.5], [1.5, 18.5]]]",
                        f"boxes = [[[1.5, {L - 1.5:g}], [1.5, {L - 1.5:g}]]]")
    text = text.replace("boxes = [[[19.0, 20.0], [0.0, 1.0]]]",
                        f"boxes = [[[{L - 1:g}, {L:g}], [0.0, 1.0]]]")
    text = text.replace("boxes = [[[0.0, 1.0], [19.0, 20.0]]]",
                        f"boxes = [[[0.0, 1.0], [{L - 1:g}, {L:g}]]]")
    text = text.replace("max_steps = 1200", f"max_steps = {int(1200 * s)}")
    return text


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scales", default="1,2,4")
    ap.add_argument("--plot", default=None)
    args = ap.parse_args()
    import dqverify as dq
    rows = []
    print("| scale | area | dynamic states | transitions | regions | uniform states (finest) | "
          "reduction | verify (s) | verdict |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s in [float(v) for v in args.scales.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            spec = Path(tmp) / "s.toml"
            spec.write_text(scaled_spec(s))
            t = time.perf_counter()
            sol = dq.solve(dq.load_spec(spec))
            wall = time.perf_counter() - t
            rep = sol.report
        rows.append((s, rep["states"], rep["transitions"], rep["regions"], rep["uniform_states"],
                     rep["reduction"], wall, sol.verdict))
        print(f"| {s:g} | {s * s:g}× | {rep['states']:,} | {rep['transitions']:,} | "
              f"{rep['regions']} | {rep['uniform_states']:,} | {rep['reduction']:.1f}× | "
              f"{wall:.2f} | {sol.verdict} |", flush=True)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        area = [r[0] ** 2 for r in rows]
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.loglog(area, [r[1] for r in rows], "o-", label="dynamic (zoom quantizer)")
        ax.loglog(area, [r[4] for r in rows], "s--", label="uniform at the finest precision")
        ax.set_xlabel("workspace area (× the spec's)")
        ax.set_ylabel("abstract states")
        ax.set_title("integrator corridor patrol")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
