"""Camera trajectories through a world for datasets: lawn-mower, random waypoints, structure-following.

Each returns poses (north, east, down, yaw) spaced evenly along its path, at a smoothly varying altitude over
the seabed, and never closer than a clearance to any structure. Deterministic for a given generator.
"""

from __future__ import annotations

import math

import numpy as np

from sim_shim.worlds.model import World
from sim_shim.worlds.topology import resample

CLEARANCE_M = 0.45


def _clear(world: World, n: float, e: float, d: float) -> bool:
    for s in world.structures:
        for p in s.parts:
            near = math.hypot(n - p.center[0], e - p.center[1]) < p.footprint_radius() + CLEARANCE_M
            if near and d > p.top_depth() - 0.5:
                return False
    return True


def _follow(world: World, path: list[tuple[float, float]], count: int, rng: np.random.Generator,
            yaw_jitter: float = 0.25) -> list[tuple[float, float, float, float]]:
    pts = np.asarray(path, dtype=float)
    length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    if length <= 0 or count <= 0:
        return []
    along = resample(path, np.full(count * 3, length / (count * 3)))
    out = []
    phase = rng.uniform(0, 2 * math.pi)
    lo_alt, hi_alt = (0.6, 1.0) if world.kind == "pool" else (0.9, 1.9)
    for k, (n, e, heading) in enumerate(along):
        alt = lo_alt + (hi_alt - lo_alt) * (0.5 + 0.5 * math.sin(phase + k * 0.07))
        d = float(world.seabed.depth_at(n, e)) - alt
        d = max(d, world.surface_depth + 0.3)
        yaw = heading + rng.normal(0, yaw_jitter)
        b = world.bounds
        if b[0] <= n <= b[1] and b[2] <= e <= b[3] and _clear(world, n, e, d):
            out.append((n, e, d, (yaw + math.pi) % (2 * math.pi) - math.pi))
    if len(out) <= count:
        return out
    idx = np.linspace(0, len(out) - 1, count).round().astype(int)
    return [out[i] for i in idx]


def lawnmower(world: World, count: int, rng: np.random.Generator) -> list[tuple[float, float, float, float]]:
    b = world.bounds
    spacing = 1.2 if world.kind == "pool" else 2.5
    path, east, up = [], b[2] + rng.uniform(0.2, 1.0), True
    while east <= b[3]:
        path += [(b[0], east), (b[1], east)] if up else [(b[1], east), (b[0], east)]
        east, up = east + spacing, not up
    return _follow(world, path, count, rng, 0.1)


def random_waypoints(world: World, count: int, rng: np.random.Generator) -> list[tuple[float, float, float, float]]:
    b = world.bounds
    path = [(float(rng.uniform(b[0], b[1])), float(rng.uniform(b[2], b[3]))) for _ in range(12)]
    return _follow(world, path, count, rng, 0.3)


def structure_following(world: World, count: int, rng: np.random.Generator) -> list[tuple[float, float, float, float]]:
    """Along the topology at a side offset, looking along it (the pool: around the wall)."""
    if not world.paths:
        r = max(abs(world.bounds[0]), 0.5)
        a = np.linspace(0, 2 * math.pi, 40)
        return _follow(world, [(r * math.cos(x), r * math.sin(x)) for x in a], count, rng, 0.3)
    side = 1 if rng.random() < 0.5 else -1
    out = []
    per = max(1, count // len(world.paths))
    for line in world.paths:
        pts = np.asarray(line, dtype=float)
        seg = np.diff(pts, axis=0)
        normal = np.stack([-seg[:, 1], seg[:, 0]], axis=1) / np.maximum(np.hypot(*seg.T), 1e-9)[:, None]
        normal = np.vstack([normal, normal[-1:]])
        off = side * rng.uniform(1.8, 2.6)
        shifted = [(float(p[0] + off * nn[0]), float(p[1] + off * nn[1])) for p, nn in zip(pts, normal, strict=True)]
        out += _follow(world, shifted, per, rng, 0.35)
    return out[:count]


KINDS = (lawnmower, random_waypoints, structure_following)
