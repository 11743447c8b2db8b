"""Parity games on stored boxes: the stored product's Zielonka against Zielonka by sweeps.

    python benchmarks/bench_parity.py [--runs N] [SPEC ...]

For each spec whose formula is solved through its automaton (default: those of specs/ that
are not safety automata), the abstraction is built once; then the two solvers run
alternately, ``--runs`` times each (A/B interleaved in one process, so the machine's drift
hits both alike), on that abstraction. Prints per spec the medians, their ratio
(sweeps/product) and whether the winning start cells agree.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    import argparse

    import numpy as np

    import dqverify as dq
    from dqverify.games.onthefly import is_safety_automaton, solve_parity_product
    from dqverify.games.product import ProductGame
    from dqverify.symbolic import input_lattice, problem_kernels, uniform_abstraction

    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("specs", nargs="*")
    args = ap.parse_args(argv)
    specs = [Path(a) for a in args.specs] or sorted((ROOT / "specs").glob("*.toml"))
    print(f"{'spec':22s} {'pairs':>11s} {'Q':>3s} {'product s':>10s} {'sweeps s':>9s} "
          f"{'ratio':>6s}  same")
    for spec in specs:
        p = dq.load_spec(spec)
        if p.kind != "uniform" or p.task.kind != "automaton":
            continue
        dpa = p.task.automaton
        if is_safety_automaton(dpa):
            continue
        g, inputs = p.state_grid(), input_lattice(p)
        boxes, inner, outer = uniform_abstraction(p, g, inputs, problem_kernels(p, {}))
        times = {"product": [], "sweeps": []}
        starts = {}
        for _ in range(args.runs):
            t = time.perf_counter()
            r = ProductGame(boxes, dpa, inner, outer).solve()
            times["product"].append(time.perf_counter() - t)
            starts["product"] = r.win_pre[dpa.initial]
            t = time.perf_counter()
            r, *_ = solve_parity_product(boxes, dpa, inner, outer)
            times["sweeps"].append(time.perf_counter() - t)
            starts["sweeps"] = r.win_pre[dpa.initial]
        a, b = (statistics.median(times[k]) for k in ("product", "sweeps"))
        same = np.array_equal(starts["product"], starts["sweeps"])
        print(f"{spec.stem:22s} {boxes.n_cells * boxes.n_inputs:11,d} {dpa.n_states:3d} "
              f"{a:10.3f} {b:9.3f} {b / a:6.2f}  {'yes' if same else 'NO'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
