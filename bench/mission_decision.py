"""Benchmark: one high-level decision with the offline planner: context (clearance, free and reachable
space), planner plus verifier (decide), and the A* path the local planner follows, on a 40 m × 40 m map.
`python bench/mission_decision.py [--profile sim] [--decisions 30]`."""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from aquabev import stack as profile_mod
from bus.bev_grid import DEFAULT_GRID
from mission.config import MapConfig, MissionConfig
from mission.explorer import plan_path
from mission.grid import clearance, reachable
from mission.maps import Pose2D, WorldMaps
from mission.planner import DecisionContext, OfflinePlanner
from mission.targets import TargetTracker
from mission.verifier import Verifier, decide


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="sim")
    ap.add_argument("--decisions", type=int, default=30)
    a = ap.parse_args()
    mc = profile_mod.load(a.profile).mission or MissionConfig()
    maps = WorldMaps(MapConfig(cell_m=mc.maps.cell_m, x_min_m=-20, x_max_m=20, y_min_m=-20, y_max_m=20))
    rng = np.random.default_rng(2)
    g = DEFAULT_GRID
    for i in range(200):  # a lawn-mower of frames with posts and targets
        f = {
            "structure": np.zeros(g.shape, np.float32),
            "target": np.zeros(g.shape, np.float32),
            "observability": np.ones(g.shape, np.float32),
        }
        if i % 7 == 0:  # a post now and then
            r, c = rng.integers(10, 60), rng.integers(5, 58)
            f["structure"][r : r + 3, c : c + 3] = 1.0
        f["target"][30:34, 20:24] = 0.9 if i % 20 == 0 else 0.0
        maps.add_frame(f, Pose2D(-10 + (i % 20), -10 + 2 * (i // 20), 0.0 if (i // 20) % 2 == 0 else math.pi))
    tracker = TargetTracker(mc.targets, maps.spec)
    tracker.update(maps.target)
    planner, verifier = OfflinePlanner(mc.planner), Verifier(mc.verifier)
    ctx_ms, dec_ms, path_ms = [], [], []
    for k in range(a.decisions):
        pose = Pose2D(-8.0 + 0.3 * k, -9.0, 0.5)
        t0 = time.perf_counter()
        clr = clearance(maps.obstacles(), maps.spec.cell)
        free = clr > mc.mddp.hull_radius_m
        start = maps.spec.cell_of(pose.x, pose.y)
        assert start is not None
        free[start] = True
        ctx = DecisionContext(
            pose,
            "arrival",
            tracker.chain(),
            maps.spec,
            free,
            reachable(free, start),
            maps.explored_mask(),
            mc.verifier.geofence,
        )
        t1 = time.perf_counter()
        d = decide(planner, verifier, ctx)
        t2 = time.perf_counter()
        if d.waypoint is not None:
            plan_path(free, maps.spec, (pose.x, pose.y), (d.waypoint.x, d.waypoint.y))
        t3 = time.perf_counter()
        ctx_ms.append((t1 - t0) * 1e3)
        dec_ms.append((t2 - t1) * 1e3)
        path_ms.append((t3 - t2) * 1e3)
    med = statistics.median
    print(
        f"decision on {maps.spec.nx}x{maps.spec.ny} ({len(tracker.tracks)} targets):"
        f" context median {med(ctx_ms):.1f} ms, planner+verifier median {med(dec_ms):.1f} ms"
        f" (max {max(dec_ms):.1f}), A* path median {med(path_ms):.1f} ms"
        f" (max {max(path_ms):.1f}); {a.decisions} decisions, {verifier.deviations} rejections"
    )


if __name__ == "__main__":
    main()
