"""A/B timing of the working tree against a base commit, interleaved in one run.

    python benchmarks/bench_ab.py [--base REV] [--runs 5] [SPEC ...]

For each spec (default: the vehicle and DC-DC of SCOTS v0.2 and the aircraft), one warm-up
process per side (it compiles the kernels into that side's numba cache), then ``--runs``
fresh processes per side, alternating base and work, each running ``benchmarks/run_once.py``
from its own tree. Prints the medians of the abstraction and synthesis seconds and the ratio
work / base: the machine's speed drifts between hours, so only the ratios of one run compare.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ["specs/vehicle_reach_avoid.toml", "specs/dcdc_safety.toml",
           "specs/aircraft_landing.toml"]


def _once(tree: Path, spec: str) -> dict:
    """One run of ``spec`` with the package of ``tree``; the measuring script is the working
    tree's for both sides (a base's own script may predate fixes to it)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run_once.py"),
                          str(tree / spec)], cwd=tree, env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="HEAD")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("specs", nargs="*")
    args = ap.parse_args(argv)
    specs = args.specs or DEFAULT
    with tempfile.TemporaryDirectory(prefix="dqv-ab-") as tmp:
        base, work = Path(tmp) / "base", Path(tmp) / "work"
        subprocess.run(["git", "worktree", "add", "--detach", str(base), args.base], cwd=ROOT,
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        shutil.copytree(ROOT, work, ignore=shutil.ignore_patterns(
            ".git", ".venv*", "out", "__pycache__", "*.egg-info", "build", ".hypothesis"))
        try:
            print(f"{'spec':24s} {'side':5s} {'abstraction s':>14s} {'synthesis s':>12s}")
            for spec in specs:
                _once(base, spec), _once(work, spec)  # warm-up: compile both caches
                runs = {"base": [], "work": []}
                for _ in range(args.runs):
                    for side, tree in (("base", base), ("work", work)):
                        runs[side].append(_once(tree, spec))
                med = {side: {k: statistics.median(r[k] for r in rs)
                              for k in ("abstraction_s", "synthesis_s")}
                       for side, rs in runs.items()}
                for side in ("base", "work"):
                    print(f"{Path(spec).stem:24s} {side:5s} {med[side]['abstraction_s']:14.3f} "
                          f"{med[side]['synthesis_s']:12.3f}")
                ra = med["work"]["abstraction_s"] / med["base"]["abstraction_s"]
                rs = med["work"]["synthesis_s"] / med["base"]["synthesis_s"]
                print(f"{Path(spec).stem:24s} ratio work/base: abstraction {ra:.3f}, "
                      f"synthesis {rs:.3f} (medians of {args.runs})", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return 0


if __name__ == "__main__":
    sys.exit(main())
