"""Benchmark: full LTL — translation sizes and times, and the automaton route against the
fixed-shape fast path on the same abstraction.

    python benchmarks/bench_ltl.py [--runs 3] [--skip-games]

Part 1 prints, for the usual patterns (patrolling, sequencing and response chains of k
targets, and the issue's examples), the deterministic parity automaton's states and
priorities, the intermediate sizes, and the median translation time of ``--runs`` runs.
Part 2 solves the patrol specs (``vehicle_patrol_uniform``: 91,035 cells, 37 M transitions;
``dcdc_recurrence``) twice on one abstraction built once — the fixed-shape solver
(generalized Büchi fixed points) and the general route (product with the automaton, Zielonka)
— and prints the medians, the ratio and whether the winning domains are equal.
"""
import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dqverify.games.automata import TranslationStats, translate  # noqa: E402


def patterns():
    out = []
    for k in range(1, 6):
        ts = [f"t{i}" for i in range(1, k + 1)]
        out.append((f"patrol {k}", " & ".join(f"G F {t}" for t in ts) + " & G !o"))
    for k in range(1, 6):
        ts = [f"t{i}" for i in range(1, k + 1)]
        f = ts[-1]
        for t in reversed(ts[:-1]):
            f = f"{t} & F ({f})"
        out.append((f"sequence {k}", f"F ({f})"))
    for k in range(1, 5):
        out.append((f"response chain {k}", " & ".join(f"G (a{i} -> F a{i + 1})"
                                                       for i in range(k))))
    out += [("ordering", "!b U a & F b"), ("response with start", "F t1 & G (t1 -> F t2) & G !o"),
            ("avoid until recharge", "G (low -> (!work U charge))"),
            ("recharge patrol", "G F work & G F low & G (low -> (!work U charge)) & G !o"),
            ("Streett pair", "G F a -> G F b"), ("two Streett pairs",
                                                 "(G F a -> G F b) & (G F c -> G F d)")]
    return out


def part1(runs):
    print("| pattern | formula | DPA states | priorities | Büchi states | Safra trees | "
          "translation (median) |")
    print("|---|---|---|---|---|---|---|")
    for name, text in patterns():
        times = []
        for _ in range(runs):
            st = TranslationStats()
            t = time.perf_counter()
            d = translate(text, stats=st)
            times.append(time.perf_counter() - t)
        pr = sorted(set(int(p) for p in d.priority))
        saf = "—" if st.deterministic_buchi else str(st.safra_states)
        print(f"| {name} | `{text}` | {d.n_states} | {len(pr)} | {st.buchi_states} | {saf} | "
              f"{statistics.median(times) * 1000:.1f} ms |")


def part2(runs, specs):
    import numpy as np
    from dqverify.games.synthesize import automaton_controller, synthesize
    from dqverify.io.spec import load_spec
    from dqverify.pipeline import solve
    print()
    print("| spec | fast path (median) | automaton route (median) | ratio | DPA states | "
          "product nodes | same domain |")
    print("|---|---|---|---|---|---|---|")
    for spec in specs:
        prob = load_spec(ROOT / "specs" / f"{spec}.toml")
        sol = solve(prob)  # the abstraction, built once (and the kernels warmed)
        dpa = translate(prob.formula)
        fast, gen = [], []
        for _ in range(runs):
            t = time.perf_counter()
            a = synthesize(prob.task, sol.boxes, sol.inner, sol.outer)
            fast.append(time.perf_counter() - t)
            t = time.perf_counter()
            b = automaton_controller(translate(prob.formula), sol.boxes, sol.inner, sol.outer)
            gen.append(time.perf_counter() - t)
        mf, mg = statistics.median(fast), statistics.median(gen)
        same = bool(np.array_equal(a.domain, b.domain))
        print(f"| {spec} | {mf:.3f} s | {mg:.3f} s | {mg / mf:.2f} | {dpa.n_states} | "
              f"{b.product_stats['product_post_nodes'] + b.product_stats['product_pre_nodes']:,} "
              f"| {same} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--skip-games", action="store_true")
    args = ap.parse_args()
    part1(args.runs)
    if not args.skip_games:
        part2(args.runs, ["dcdc_recurrence", "vehicle_patrol_uniform"])


if __name__ == "__main__":
    main()
