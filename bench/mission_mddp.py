"""Benchmark: one MDDP cycle (dynamic window, rollouts, costs, MPPI weights) with the obstacle-clearance
transform of a 40 m × 40 m map. `python bench/mission_mddp.py [--profile sim] [--cycles 200]`."""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from aquabev import stack as profile_mod
from mission.config import MissionConfig
from mission.grid import GridSpec, clearance
from mission.mddp import Mddp, UnicycleState, step_unicycle


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="sim")
    ap.add_argument("--cycles", type=int, default=200)
    a = ap.parse_args()
    mc = profile_mod.load(a.profile).mission or MissionConfig()
    spec = GridSpec.from_extent(-20, 20, -20, 20, mc.maps.cell_m)
    rng = np.random.default_rng(1)
    obst = rng.random(spec.shape) > 0.999  # scattered posts
    obst[spec.index(3, 0)[0] : spec.index(4, 0)[0], spec.index(0, -1)[1] : spec.index(0, 1)[1]] = True
    m = Mddp(mc.mddp)
    s = UnicycleState(0.0, 0.0, 0.0)
    path = np.stack([np.linspace(0, 8, 17), np.zeros(17)], axis=1)
    plan_ms, clr_ms = [], []
    for _ in range(a.cycles):
        t0 = time.perf_counter()
        clr = clearance(obst, spec.cell)
        t1 = time.perf_counter()
        r = m.plan(s, (8.0, 0.0), clr, spec, path)
        t2 = time.perf_counter()
        clr_ms.append((t1 - t0) * 1e3)
        plan_ms.append((t2 - t1) * 1e3)
        if r.ok:
            s = step_unicycle(s, r.v, r.w, 0.1, mc.mddp)
    n = len(m.window(UnicycleState(0, 0, 0, 0.25, 0))[0])
    print(
        f"MDDP {n} rollouts x {mc.mddp.steps} steps: plan median {statistics.median(plan_ms):.2f} ms,"
        f" p95 {sorted(plan_ms)[int(0.95 * len(plan_ms))]:.2f} ms; clearance transform {spec.nx}x{spec.ny}"
        f" median {statistics.median(clr_ms):.2f} ms ({a.cycles} cycles)"
    )


if __name__ == "__main__":
    main()
