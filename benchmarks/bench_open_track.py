"""Benchmark: the bicycle vehicle on an open track, dynamic against uniform quantization.

    python benchmarks/bench_open_track.py [--sides 10,20,40,80] [--plot docs/open_track.png]

``specs/vehicle_open_track.toml`` (the patrol of Section VI without the maze: S_0 1.2 x 1.2 x
±41°, μ₀ = 0.5, ω = 0.1, sound refinement semantics) in square workspaces of side L (the second
target stays in the bottom-right corner, the run gets 60·L sampling periods). For each L: the
regions, abstract states and transitions of the dynamic model, the uniform grid at the same
finest precision (what a uniform abstraction of the same accuracy needs), the reduction, the
verdict, the rounds of refinement of the region chain and the wall time of the whole verify
(one run each, a fresh process). ``--plot FILE`` draws the dynamic and uniform states and the
reduction against the side (log-log).
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def scaled_spec(L: float) -> str:
    text = (ROOT / "specs" / "vehicle_open_track.toml").read_text()
    for old, new in (("upper = [10.0, 10.0, 3.141592653589793]",
                      f"upper = [{L!r}, {L!r}, 3.141592653589793]"),
                     ('boxes = [[[9.0, 9.5], [0.0, 0.5], "any"]]',
                      f'boxes = [[[{L - 1!r}, {L - 0.5!r}], [0.0, 0.5], "any"]]'),
                     ("max_steps = 600", f"max_steps = {int(60 * L)}")):
        assert old in text, old
        text = text.replace(old, new)
    return text.replace('name = "vehicle_open_track"', f'name = "vehicle_open_track_{L:g}"')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sides", default="10,20,40,80")
    ap.add_argument("--plot", default=None)
    args = ap.parse_args()
    print("| side | area | regions | dynamic states | transitions | uniform states (finest) | "
          "reduction | refinement rounds | exit | visits | verify (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for L in [float(v) for v in args.sides.split(",")]:
            spec = Path(tmp) / f"o{L:g}.toml"
            spec.write_text(scaled_spec(L))
            out = Path(tmp) / f"o{L:g}"
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out",
                                str(out), "-q"], capture_output=True, text=True)
            wall = time.perf_counter() - t
            rep = json.loads((out / "report.json").read_text())
            rounds = max(0, len(rep.get("refinement") or []) - 1)
            print(f"| {L:g} | {(L / 10) ** 2:g}× | {rep['regions']} | {rep['states']:,} | "
                  f"{rep['transitions']:,} | {rep['uniform_states']:,} | {rep['reduction']:.1f}× | "
                  f"{rounds} | {r.returncode} | {rep.get('visits')} | {wall:.1f} |", flush=True)
            rows.append((L, rep["states"], rep["uniform_states"], r.returncode))
    if args.plot:
        _plot(rows, args.plot)


def _plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    L = [r[0] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(L, [r[1] for r in rows], "o-", label="dynamic states")
    ax.loglog(L, [r[2] for r in rows], "s-", label="uniform states (finest cell)")
    ax.set_xlabel("side of the workspace")
    ax.set_ylabel("abstract states")
    from matplotlib.ticker import NullFormatter
    ax.set_xticks(L, [f"{v:g}" for v in L])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax2 = ax.twinx()
    ax2.plot(L, [r[2] / r[1] for r in rows], "^--", color="tab:green", label="reduction")
    ax2.set_ylabel("reduction (uniform / dynamic)")
    for (x, d, u, rc) in rows:
        ax2.annotate("verified" if rc == 0 else f"exit {rc}", (x, u / d), fontsize=7,
                     textcoords="offset points", xytext=(4, -10))
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left", fontsize=8)
    ax.set_title("vehicle patrol on an open track: states against the side")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
