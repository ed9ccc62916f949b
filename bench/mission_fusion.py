"""Benchmark: world-map fusion per BEV frame over 40 m × 40 m at the profile's resolution.

`python bench/mission_fusion.py [--profile sim] [--frames 300]`; results go to docs/mission.md.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from aquabev import stack as profile_mod
from bus.bev_grid import DEFAULT_GRID
from mission.config import MapConfig, MissionConfig
from mission.maps import Pose2D, WorldMaps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="sim")
    ap.add_argument("--frames", type=int, default=300)
    a = ap.parse_args()
    base = (profile_mod.load(a.profile).mission or MissionConfig()).maps
    rng = np.random.default_rng(0)
    fields = {
        k: rng.random(DEFAULT_GRID.shape).astype(np.float32) for k in ("structure", "target", "observability")
    }
    for fusion in ("max", "mean"):
        cfg = MapConfig(cell_m=base.cell_m, x_min_m=-20, x_max_m=20, y_min_m=-20, y_max_m=20, fusion=fusion)
        maps = WorldMaps(cfg)
        times = []
        for i in range(a.frames):
            pose = Pose2D(8 * math.cos(i / 30), 8 * math.sin(i / 30), i / 30 + math.pi / 2)
            t0 = time.perf_counter()
            maps.add_frame(fields, pose)
            times.append(time.perf_counter() - t0)
        ms = sorted(t * 1e3 for t in times)
        print(
            f"fusion={fusion} cell={cfg.cell_m} m grid={maps.spec.nx}x{maps.spec.ny}:"
            f" median {statistics.median(ms):.2f} ms,"
            f" p95 {ms[int(0.95 * len(ms))]:.2f} ms per frame ({a.frames} frames)"
        )


if __name__ == "__main__":
    main()
