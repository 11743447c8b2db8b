"""One measured run of a spec in a fresh process (used by the benchmark scripts).

Prints one JSON line: states, transitions, domain, timings, peak memory.
``--generic`` turns off the translation-invariance shortcut (the baseline of
bench_reference.py); ``--uniform`` solves a dynamic spec with the uniform
abstraction at the finest precision its regions use (η = Λ μ_min, or the
finest cell of a non-uniform quantizer), the baseline of bench_dynamic.py.
"""
import dataclasses
import json
import sys
import time

t0 = time.perf_counter()
from dqverify.abstractions.uniform import build_uniform  # noqa: E402
import dqverify.pipeline as pl  # noqa: E402
import dqverify.symbolic as sy  # noqa: E402
from dqverify.io.report import peak_memory_mb  # noqa: E402
from dqverify.io.spec import load_spec  # noqa: E402


def main():
    spec = sys.argv[1]
    if "--generic" in sys.argv:
        def no_inv(*a, **k):
            k["use_invariance"] = False
            return build_uniform(*a, **k)
        sy.build_uniform = no_inv
    p = load_spec(spec)
    extra = {}
    if p.kind == "dynamic" and "--uniform" in sys.argv:
        d = p.dynamic
        from dqverify.abstractions.dynamic import finest_spacing, region_lattice
        regions = pl.regions_of(p)[1]  # only to know the finest cell of its regions (no build)
        fine = finest_spacing(regions, [region_lattice(r, d.Lambda, d.quantizer)
                                        for r in regions], d.Lambda)
        p = dataclasses.replace(p, kind="uniform", dynamic=None, state_eta=fine)
    if p.kind == "dynamic":
        sol = pl.solve_dynamic(p)
        extra = {"regions": len(sol.dm.regions)}
    else:
        sol = pl.solve(p)
    t = sol.timings
    print(json.dumps({
        "states": int(sol.boxes.n_cells), "transitions": int(sol.boxes.n_transitions),
        "domain": sol.controller.domain_size, "realizable": sol.realizable,
        "compile_s": t["compile_s"], "abstraction_s": t["abstraction_s"],
        "synthesis_s": t["synthesis_s"], "total_s": t["abstraction_s"] + t["synthesis_s"],
        "process_s": time.perf_counter() - t0, "peak_mb": peak_memory_mb(),
        "execution": sol.execution.to_dict(), **extra}))


if __name__ == "__main__":  # (dask's local workers are spawned: they import this file)
    main()
