"""Experiment: how much of the state space does the vehicle patrol need around a guide?

    python benchmarks/tube_vehicle.py

Region-based abstractions only keep states near a guide path. This script asks the question
on the uniform abstraction itself (specs/vehicle_patrol_uniform.toml, 91,035 cells, exact
SCOTS semantics), for two guides — the kinodynamic guide of specs/vehicle_patrol_zoom.toml and
the uniform controller's own closed-loop trajectory: keep only the cells within ``d``
(∞-norm, position) of a point of the
guide (walked in steps of 0.05, as the chooser walks it) whose heading is within ``h`` of the cell's, and solve
G !obstacle & G F r1 & G F r2 on that tube. Section VI's regions (0.6 wide, heading window
±4π/35, the walked path in their ω-contraction) lie in the (0.6, 0.72) tube, and a region
chain has the tube's transitions less the handovers; the region lattices' headings are offset
by half a cell from SCOTS's grid, so this is evidence, not a proof. Prints, per (d, h): the
cells kept, the winning cells and whether the initial state wins.
"""
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dqverify.pipeline import guide_path, solve  # noqa: E402
from dqverify.abstractions.regions import _walk_states  # noqa: E402
from dqverify.io.spec import load_spec  # noqa: E402
from dqverify.games.fixpoints import recurrence  # noqa: E402

TUBES = [(0.3, 0.36), (0.6, 0.72), (0.6, 1.5), (0.6, 2.0), (0.6, 2.5), (0.4, np.pi + 0.1),
         (0.6, np.pi + 0.1)]


def tube_mask(C, path, d, h):
    keep = np.zeros(len(C), bool)
    for x in path:  # one vectorised test over all cells per guide point
        near = np.max(np.abs(C[:, :2] - x[:2]), axis=1) <= d
        keep |= near & (np.abs((C[:, 2] - x[2] + np.pi) % (2 * np.pi) - np.pi) <= h)
    return keep


def closed_loop_states(sol) -> np.ndarray:
    """The states of the uniform controller's own closed loop (2,500 steps, 5 patrols)."""
    from dqverify.checks.simulate import simulate
    res = simulate(sol)
    return np.asarray(res.states, float)


def main():
    uni = load_spec(ROOT / "specs" / "vehicle_patrol_uniform.toml")
    sol = solve(uni)
    tb, g = sol.boxes, sol.boxes.grid
    t = time.perf_counter()
    guides = {"kinodynamic guide": guide_path(load_spec(ROOT / "specs" /
                                                        "vehicle_patrol_zoom.toml"))}
    print(f"kinodynamic guide: {len(guides['kinodynamic guide'])} states "
          f"({time.perf_counter() - t:.1f} s)")
    guides["uniform controller's closed loop"] = closed_loop_states(sol)
    C = g.centres()
    safe = ~sol.outer["obstacle"]
    x0 = g.locate(np.asarray(uni.initial, float)[None])[0]
    for name, path in guides.items():
        walked = _walk_states(path, 0.05, 0.05, 2)
        print(f"\ntube around the {name}")
        print(f"{'d':>5} {'h (rad)':>8} {'cells kept':>11} {'winning':>8}  initial state")
        for d, h in TUBES:
            keep = tube_mask(C, walked, d, h)
            Z = recurrence(tb, [sol.inner["r1"], sol.inner["r2"]], safe & keep).Z
            print(f"{d:5.2f} {h:8.2f} {int(keep.sum()):11,d} {int(Z.sum()):8,d}  "
                  f"{'wins' if Z[x0] else 'loses'}", flush=True)
    print(f"\nwhole grid: {g.size:,d} cells, {int(sol.controller.domain_size):,d} winning")


if __name__ == "__main__":
    main()
