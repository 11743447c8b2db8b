"""Benchmark: proof bundles of the specs, re-checked by the independent checker.

    python benchmarks/bench_recheck.py [SPEC ...]

For each spec (default: every uniform spec in specs/): the time to solve it and write its
bundle (`dqverify export SPEC --proof DIR`), the time of `dqverify recheck DIR`, its answer
and the bundle's size. Dynamic specs are skipped (no bundle); bisimulation-semantics bundles
are written marked not re-checkable, and say so.
"""
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _kind(spec: Path) -> str:
    sys.path.insert(0, str(ROOT))
    from dqverify.io.spec import load_spec
    return load_spec(spec).kind


def main():
    specs = [Path(s) for s in sys.argv[1:]] or sorted((ROOT / "specs").glob("*.toml"))
    print(f"{'spec':28} {'export s':>9} {'recheck s':>10} {'bundle kB':>10}  answer")
    for spec in specs:
        if _kind(spec) == "dynamic":
            print(f"{spec.stem:28} {'':>9} {'':>10} {'':>10}  dynamic: no bundle")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "proof"
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "dqverify", "export", str(spec),
                                "--proof", str(out), "-q"], capture_output=True, text=True)
            t1 = time.perf_counter()
            if r.returncode != 0:
                print(f"{spec.stem:28} export failed (exit {r.returncode}): "
                      f"{r.stderr.strip()[-200:]}")
                continue
            r = subprocess.run([sys.executable, "-m", "dqverify", "recheck", str(out),
                                "--json"], capture_output=True, text=True)
            t2 = time.perf_counter()
            size = sum(f.stat().st_size for f in out.iterdir()) / 1024
            ans = json.loads(r.stdout) if r.stdout.strip().startswith("{") else {}
            if ans.get("holds"):
                answer = "holds"
            else:
                answer = "refused: " + "; ".join(ans.get("why", [])) or r.stdout.strip()[-200:]
        print(f"{spec.stem:28} {t1 - t0:9.1f} {t2 - t1:10.1f} {size:10.0f}  {answer}",
              flush=True)


if __name__ == "__main__":
    main()
