"""One measured run of a spec in a fresh process (used by bench_reference.py).

Prints one JSON line: states, transitions, domain, timings, peak memory.
``--generic`` turns off the translation-invariance shortcut (the baseline).
"""
import json
import sys
import time

t0 = time.perf_counter()
from dqverify.abstraction import build_uniform  # noqa: E402
import dqverify.pipeline as pl  # noqa: E402
from dqverify.report import peak_memory_mb  # noqa: E402
from dqverify.spec import load_spec  # noqa: E402

spec = sys.argv[1]
generic = "--generic" in sys.argv
if generic:
    def no_inv(*a, **k):
        k["use_invariance"] = False
        return build_uniform(*a, **k)
    pl.build_uniform = no_inv
p = load_spec(spec)
sol = pl.solve(p)
t = sol.timings
print(json.dumps({
    "states": sol.grid.size, "transitions": sol.boxes.n_transitions,
    "domain": sol.controller.domain_size,
    "compile_s": t["compile_s"], "abstraction_s": t["abstraction_s"],
    "synthesis_s": t["synthesis_s"], "total_s": t["abstraction_s"] + t["synthesis_s"],
    "process_s": time.perf_counter() - t0, "peak_mb": peak_memory_mb()}))
