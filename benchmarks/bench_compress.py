"""Benchmark: certified compression against the lookup table, and against dtControl.

    python benchmarks/bench_compress.py [--dtcontrol PATH] [--timeout S] [SPEC ...]

For each spec (default: SCOTS's DC-DC safety, vehicle reach-avoid and aircraft landing
controllers, the uniform vehicle patrol (one memory per target) and `vehicle_sequence` (an
automaton controller)): the compressed controller's trees (decisions in all and the deepest,
for the domain and the inputs; and the inputs alone on the first memory's domain, which is
what dtControl builds), whether it passed the independent checks again, the time, the
`.text` + `.rodata` bytes at `cc -std=c99 -Os` of the compressed C and of the lookup table's
C, and of the runtime monitor (`--monitor`, counted apart).

With ``--dtcontrol PATH`` (the `dtcontrol` executable: `pip install .[dtcontrol]` in a
separate environment), the same permissive controller is written as SCOTS's `.scs`
(`dqverify export --scs`) and dtControl's `maxfreq` preset is run on it, bounded by
``--timeout`` seconds (default 3600; a run that does not finish is reported as such): its
inner nodes and time. dtControl does not check its output again.
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import dqverify as dq  # noqa: E402
from dqverify.io.ccode import write_c, write_tree_c  # noqa: E402
from dqverify.io.scs import write_scs  # noqa: E402

SPECS = ["dcdc_safety", "vehicle_reach_avoid", "aircraft_landing", "vehicle_patrol_uniform",
         "vehicle_sequence"]


def c_bytes(folder: Path, name="dqv") -> int:
    obj = folder / f"{name}.o"
    subprocess.run(["cc", "-std=c99", "-Os", "-c", "-o", str(obj), str(folder / f"{name}.c")],
                   check=True)
    out = subprocess.run(["size", "-A", str(obj)], check=True, capture_output=True,
                         text=True).stdout
    return sum(int(line.split()[1]) for line in out.splitlines()
               if line.startswith((".text", ".rodata")))


def dtcontrol(exe: str, scs: Path, timeout: float) -> str:
    work = scs.parent
    bench = work / "bench.json"
    t = time.perf_counter()
    try:
        subprocess.run([exe, "--input", str(scs), "--use-preset", "maxfreq",
                        "--benchmark-file", str(bench), "--output", str(work / "out")],
                       cwd=work, capture_output=True, timeout=timeout, check=True)
    except subprocess.TimeoutExpired:
        return f"did not finish in {timeout:.0f} s"
    wall = time.perf_counter() - t
    stats = json.loads(bench.read_text())[scs.stem]["classifiers"]["maxfreq"]["stats"]
    return f"{stats['inner nodes']} inner nodes, {wall:.0f} s"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dtcontrol", help="the dtcontrol executable (optional)")
    ap.add_argument("--timeout", type=float, default=3600.0)
    ap.add_argument("specs", nargs="*")
    a = ap.parse_args()
    specs = [Path(s) for s in a.specs] or [ROOT / "specs" / f"{s}.toml" for s in SPECS]
    for spec in specs:
        sol = dq.solve(dq.load_spec(spec), simulate=False)
        c = dq.compress(sol)
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            write_tree_c(c.controller, c.trees, tmp / "tree", stride=c.label_stride)
            write_c(sol.controller, tmp / "table")
            write_c(sol.controller, tmp / "mon", monitor=sol.successor_model())
            small, big = c_bytes(tmp / "tree"), c_bytes(tmp / "table")
            mon = c_bytes(tmp / "mon", "dqv_monitor")
            dtc = "not run"
            if a.dtcontrol and sol.controller.n_memory == 1:
                scs = tmp / "dtc" / f"{spec.stem}.scs"
                scs.parent.mkdir()
                write_scs(sol.controller, scs)
                dtc = dtcontrol(a.dtcontrol, scs, a.timeout)
        print(f"{spec.stem}: {len(c.trees)} tree(s), {c.n_decisions} decisions (depth "
              f"{max(t.depth for t in c.trees)}), inputs alone {c.inputs_only.n_decisions}; "
              f"checked again: {'yes' if c.verified else 'NO'}; {c.seconds:.1f} s; C {small:,} B "
              f"against the table's {big:,} B ({big / small:.1f}x); monitor {mon:,} B; "
              f"dtControl maxfreq: {dtc}", flush=True)


if __name__ == "__main__":
    main()
