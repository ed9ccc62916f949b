"""The pool of the real trials: round, 12 ft across and 5 ft deep; cups on the floor as targets, floating
balloons as obstacles, the wall as structure. `pool` is seed 0; `pool-N` moves cups and balloons."""

from __future__ import annotations

import math

import numpy as np

from sim_shim.worlds.model import Part, Seabed, Structure, Target, World

FT = 0.3048
RADIUS_M = 6 * FT
DEPTH_M = 5 * FT
WALL_SEGMENTS = 32


def make_pool(seed: int = 0) -> World:
    rng = np.random.default_rng([0x9001, seed])
    cell = 0.25
    n = int(math.ceil(2 * (RADIUS_M + 0.5) / cell)) + 1
    lo = -(n - 1) * cell / 2
    seabed = Seabed(n0=lo, e0=lo, cell_m=cell, depth=np.full((n, n), DEPTH_M), flat=True,
                    rgb1=(0.62, 0.78, 0.85), rgb2=(0.52, 0.68, 0.78))
    structures: list[Structure] = []
    seg_half = RADIUS_M * math.tan(math.pi / WALL_SEGMENTS) + 0.02
    for k in range(WALL_SEGMENTS):
        a = 2 * math.pi * k / WALL_SEGMENTS
        r = RADIUS_M + 0.05
        part = Part("box", (r * math.cos(a), r * math.sin(a), DEPTH_M / 2), (0.05, seg_half, DEPTH_M / 2 + 0.02), a,
                    (0.80, 0.86, 0.88, 1.0), "wall")
        structures.append(Structure(len(structures), "wall", [part]))
    for _ in range(3):
        for _try in range(50):
            r, a = RADIUS_M * 0.6 * math.sqrt(rng.random()), rng.uniform(0, 2 * math.pi)
            bn, be = r * math.cos(a), r * math.sin(a)
            if math.hypot(bn + 1.3, be) > 0.8 and all(
                math.hypot(bn - s.parts[0].center[0], be - s.parts[0].center[1]) > 0.6
                for s in structures[WALL_SEGMENTS:]
            ):
                break
        radius = float(rng.uniform(0.12, 0.18))
        part = Part("sphere", (bn, be, float(rng.uniform(0.35, 0.8))), (radius,), 0.0,
                    (*[(0.9, 0.2, 0.2), (0.95, 0.85, 0.2), (0.3, 0.5, 0.9)][len(structures) % 3], 1.0), "balloon")
        structures.append(Structure(len(structures), "balloon", [part]))
    targets: list[Target] = []
    while len(targets) < 6:
        r, a = RADIUS_M * 0.8 * math.sqrt(rng.random()), rng.uniform(0, 2 * math.pi)
        tn, te = r * math.cos(a), r * math.sin(a)
        apart = all(math.hypot(tn - t.position[0], te - t.position[1]) > 0.5 for t in targets)
        if apart and math.hypot(tn + 1.3, te) > 0.5:
            cup = Part("cylinder", (tn, te, DEPTH_M - 0.05), (0.04, 0.05), 0.0, (0.95, 0.95, 0.95, 1.0), "cup")
            targets.append(Target(len(targets), "cup", (tn, te), 0.04, [cup]))
    b = RADIUS_M - 0.4
    return World(id="pool" if seed == 0 else f"pool-{seed}", kind="pool", topology="pool", seed=seed,
                 bounds=(-b, b, -b, b), seabed=seabed, structures=structures, targets=targets, paths=[],
                 start=(-1.3, 0.0, 0.6, 0.0), water_rgb=(0.20, 0.45, 0.55))
