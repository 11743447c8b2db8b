"""Same outputs before and after a change: every spec of specs/ verified with a base commit and
with the working tree, then ``controller.npz`` compared byte for byte and ``report.json``
compared with what legitimately varies left out (timings, peak memory, the seconds inside the
checks, the paths of the files written).

    python benchmarks/compare_commits.py [--base REV] [SPEC ...]

``--base`` defaults to ``HEAD``. The base is checked out with ``git worktree`` into a
temporary folder and the working tree copied beside it when the script starts (so the tree may
be edited meanwhile); each side runs from its folder (``PYTHONPATH``), with the same
interpreter, packages and plugins. Prints one line per spec and exits 1 when any spec differs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: report keys that measure the run rather than its result (and "file", the spec's path)
VOLATILE = {"timings", "peak_memory_mb", "files", "file", "seconds", "wall_s", "worker_peaks_mb"}


def _clean(v):
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()
                if k not in VOLATILE and not k.endswith("_s") and not k.endswith("_seconds")}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def _run(tree: Path, spec: Path, out: Path) -> tuple[int, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    t = time.perf_counter()
    rc = subprocess.run([sys.executable, "-m", "dqverify", "verify", str(spec), "--out", str(out),
                         "-q"], cwd=tree, env=env, stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL).returncode
    return rc, time.perf_counter() - t


def _diff(a, b, path=""):
    """The first differing key path of two cleaned reports (or None)."""
    if type(a) is not type(b):
        return path or "/"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}/{k}"
            d = _diff(a[k], b[k], f"{path}/{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}[len]"
        for i, (x, y) in enumerate(zip(a, b)):
            d = _diff(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="HEAD")
    ap.add_argument("specs", nargs="*")
    args = ap.parse_args(argv)
    specs = [Path(s).resolve() for s in args.specs] or sorted((ROOT / "specs").glob("*.toml"))
    bad = 0
    with tempfile.TemporaryDirectory(prefix="dqv-compare-") as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", str(base), args.base], cwd=ROOT,
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        work = Path(tmp) / "work"
        shutil.copytree(ROOT, work, ignore=shutil.ignore_patterns(
            ".git", ".venv*", "out", "__pycache__", "*.egg-info", "build", ".hypothesis"))
        try:
            for spec in specs:
                rel = spec.relative_to(ROOT) if spec.is_relative_to(ROOT) else spec
                outs, codes, secs = [], [], []
                for side, tree in (("base", base), ("work", work)):
                    out = Path(tmp) / side / "out" / spec.stem
                    target = tree / rel if not rel.is_absolute() else rel
                    rc, s = _run(tree, target, out)
                    outs.append(out)
                    codes.append(rc)
                    secs.append(s)
                same_npz = all((o / "controller.npz").exists() for o in outs) and \
                    (outs[0] / "controller.npz").read_bytes() == \
                    (outs[1] / "controller.npz").read_bytes()
                reps = [_clean(json.loads((o / "report.json").read_text()))
                        if (o / "report.json").exists() else None for o in outs]
                where = _diff(reps[0], reps[1])
                ok = codes[0] == codes[1] and same_npz and where is None
                bad += not ok
                print(f"{spec.stem:28s} exit {codes[0]}/{codes[1]}  controller.npz "
                      f"{'identical' if same_npz else 'DIFFERS'}  report.json "
                      f"{'same' if where is None else 'DIFFERS at ' + where}  "
                      f"({secs[0]:.1f} s / {secs[1]:.1f} s)", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    print(f"{len(specs) - bad} of {len(specs)} specs give the same outputs as {args.base}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
