"""Benchmark: how time and memory grow with the number of cells (the vehicle, uniform grid).

    python benchmarks/bench_scale.py [--factors 1,1.26,1.587,2] [--tiles 8] [--dask local:2]
                                     [--plot docs/scale.png]

``specs/vehicle_reach_avoid.toml`` with its cell widths η divided by each factor f (f = 2 is
η = 0.1: 724,271 cells, 328,577,808 transitions, the same counts and winning domain as SCOTS).
Each point is one run of the whole solve in a fresh process (``benchmarks/run_once.py``), on
all cores and, as the baseline measured in the same run, on one thread
(``NUMBA_NUM_THREADS=1``); the table gives cells, transitions, abstraction and synthesis time,
peak resident memory, the parallel speedup of synthesis, and the growth exponent of time
against cells between consecutive points (1 = linear). ``--plot`` draws time and peak memory
against cells on log axes. ``--tiles K`` adds a third run per point solved in K tiles
(``[execution] tile_cells`` = cells / K, spilled to disk), with its time and peak memory.
``--dask WHERE`` adds a run per point on a dask cluster (``[execution] scheduler``, e.g.
``local:2``: two worker processes on this machine), with its synthesis time and the largest
peak resident memory of the client and the workers.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def scaled_spec(f: float, tile_cells=None, scheduler=None) -> str:
    text = (ROOT / "specs" / "vehicle_reach_avoid.toml").read_text()
    eta = 0.2 / f
    assert "eta = [0.2, 0.2, 0.2]" in text
    text = text.replace("eta = [0.2, 0.2, 0.2]", f"eta = [{eta!r}, {eta!r}, {eta!r}]")
    if tile_cells or scheduler:
        text += "\n[execution]\n"
    if tile_cells:
        text += f"tile_cells = {tile_cells}\n"
    if scheduler:
        text += f"scheduler = {scheduler!r}\n".replace("'", '"')
    return text.replace('name = "vehicle_reach_avoid"', f'name = "vehicle_eta_{f:g}"')


def run(spec: Path, threads=None) -> dict:
    env = dict(os.environ)
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run_once.py"), str(spec)],
                         capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--factors", default="1,1.2599,1.5874,2")
    # usage: python benchmarks/bench_scale.py --tiles 8 --plot docs/scale.png
    ap.add_argument("--plot", default=None)
    ap.add_argument("--tiles", type=int, default=0)
    ap.add_argument("--dask", default=None, metavar="WHERE")
    args = ap.parse_args()
    rows = []
    tiled_cols = (f" synthesis, {args.tiles} tiles (s) | peak, tiles (MB) |" if args.tiles
                  else "")
    if args.dask:
        tiled_cols += f" synthesis, dask {args.dask} (s) | peak process, dask (MB) |"
    print("| η | cells | transitions | abstraction (s) | synthesis (s) | synthesis, 1 thread (s) "
          f"| speedup | peak (MB) | exponent (total vs cells) |{tiled_cols}")
    print("|---|---|---|---|---|---|---|---|---|" + ("---|---|" if args.tiles else "")
          + ("---|---|" if args.dask else ""))
    with tempfile.TemporaryDirectory() as tmp:
        for f in [float(v) for v in args.factors.split(",")]:
            spec = Path(tmp) / f"v{f:g}.toml"
            spec.write_text(scaled_spec(f))
            run(spec)  # kernels compiled / loaded into the cache once, not measured
            one = run(spec, threads=1)
            r = run(spec)
            exp = ""
            if rows:
                p = rows[-1][1]
                exp = f"{math.log(r['total_s'] / p['total_s']) / math.log(r['states'] / p['states']):.2f}"
            tl = None
            if args.tiles:
                ts = Path(tmp) / f"t{f:g}.toml"
                ts.write_text(scaled_spec(f, -(-r["states"] // args.tiles)))
                tl = run(ts)
            dk = None
            if args.dask:
                ds = Path(tmp) / f"d{f:g}.toml"
                ds.write_text(scaled_spec(f, scheduler=args.dask))
                dk = run(ds)
                dk["peak_mb"] = max([dk["peak_mb"]] + dk["execution"]["worker_peak_memory_mb"])
            rows.append((f, r, one, tl, dk))
            extra = (f" {tl['synthesis_s']:.3f} | {tl['peak_mb']:.0f} |" if tl else "")
            extra += (f" {dk['synthesis_s']:.3f} | {dk['peak_mb']:.0f} |" if dk else "")
            print(f"| {0.2 / f:.4f} | {r['states']:,} | {r['transitions']:,} | "
                  f"{r['abstraction_s']:.3f} | {r['synthesis_s']:.3f} | {one['synthesis_s']:.3f} | "
                  f"{one['synthesis_s'] / r['synthesis_s']:.2f}× | {r['peak_mb']:.0f} | {exp} |"
                  + extra, flush=True)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        cells = [r["states"] for _, r, *_ in rows]
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        ax[0].loglog(cells, [r["abstraction_s"] for _, r, *_ in rows], "o-", label="abstraction")
        ax[0].loglog(cells, [r["synthesis_s"] for _, r, *_ in rows], "s-", label="synthesis")
        ax[0].loglog(cells, [o["synthesis_s"] for _, _, o, *_ in rows], "s--",
                     label="synthesis, 1 thread")
        if args.tiles:
            ax[0].loglog(cells, [t["synthesis_s"] for *_, t, _ in rows], "^:",
                         label=f"synthesis, {args.tiles} tiles")
        if args.dask:
            ax[0].loglog(cells, [d["synthesis_s"] for *_, d in rows], "v-.",
                         label=f"synthesis, dask {args.dask}")
        ax[0].set_xlabel("cells")
        ax[0].set_ylabel("seconds")
        ax[0].legend()
        ax[0].set_title("vehicle reach-avoid: time")
        ax[1].loglog(cells, [r["peak_mb"] for _, r, *_ in rows], "o-", label="in memory")
        if args.tiles:
            ax[1].loglog(cells, [t["peak_mb"] for *_, t, _ in rows], "^:",
                         label=f"{args.tiles} tiles")
        if args.dask:
            ax[1].loglog(cells, [d["peak_mb"] for *_, d in rows], "v-.",
                         label=f"dask {args.dask} (largest process)")
        ax[1].legend()
        ax[1].set_xlabel("cells")
        ax[1].set_ylabel("peak resident memory (MB)")
        ax[1].set_title("peak memory")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
