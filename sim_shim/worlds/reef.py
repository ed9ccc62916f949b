"""Procedural reefs: a textured seabed height field, rocks and corals along a CORAL topology, oyster beds
beside it. Everything comes from one `numpy` generator seeded by (topology, seed): same id, same world."""

from __future__ import annotations

import math
import zlib

import numpy as np

from sim_shim.worlds import topology as topo
from sim_shim.worlds.model import Part, Seabed, Structure, Target, World

BASE_DEPTH_M = 4.0
START_ALTITUDE_M = 1.5
SEABED_CELL_M = 0.5
SEABED_APRON_M = 9.0  # height-field spacing: ray casts over the field cost grow with its cell count
ROCK_COLOURS = [(0.42, 0.38, 0.33), (0.35, 0.33, 0.30), (0.50, 0.45, 0.38), (0.30, 0.32, 0.30)]
CORAL_COLOURS = [(0.85, 0.45, 0.40), (0.90, 0.60, 0.30), (0.65, 0.35, 0.60), (0.80, 0.75, 0.45), (0.45, 0.65, 0.55)]


def _rng(topology: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(f"reef/{topology}".encode()), seed])


def _seabed(rng: np.random.Generator, n0: float, n1: float, e0: float, e1: float, cell: float) -> Seabed:
    n = np.arange(n0, n1 + 1e-9, cell)
    e = np.arange(e0, e1 + 1e-9, cell)
    ee, nn = np.meshgrid(e, n, indexing="ij")
    h = np.zeros_like(nn)
    for _ in range(5):  # smooth dunes and mounds: a few random plane waves
        k = rng.uniform(0.15, 0.6)
        a = rng.uniform(0, 2 * math.pi)
        h += rng.uniform(0.04, 0.12) * np.sin(k * (nn * math.cos(a) + ee * math.sin(a)) + rng.uniform(0, 2 * math.pi))
    h += rng.normal(0, 0.01, size=h.shape)  # roughness
    slope = rng.uniform(-0.02, 0.02, size=2)
    depth = BASE_DEPTH_M - h + slope[0] * (nn - n0) + slope[1] * ee
    sand = [(0.76, 0.70, 0.55), (0.70, 0.66, 0.58), (0.66, 0.62, 0.50)][int(rng.integers(3))]
    return Seabed(n0=n0, e0=e0, cell_m=cell, depth=depth, rgb1=sand, rgb2=tuple(0.82 * c for c in sand))  # type: ignore[arg-type]


def _structure(rng: np.random.Generator, sid: int, n: float, e: float, seabed: Seabed) -> Structure:
    base = float(seabed.depth_at(n, e))
    if rng.random() < 0.5:
        a, b, c = rng.uniform(0.25, 0.7), rng.uniform(0.25, 0.6), rng.uniform(0.2, 0.55)
        col = ROCK_COLOURS[int(rng.integers(len(ROCK_COLOURS)))]
        part = Part("ellipsoid", (n, e, base - 0.6 * c), (a, b, c), float(rng.uniform(0, math.pi)), (*col, 1.0), "rock")
        return Structure(sid, "rock", [part])
    parts = []
    col = CORAL_COLOURS[int(rng.integers(len(CORAL_COLOURS)))]
    for _ in range(int(rng.integers(1, 4))):  # a coral head: one to three branches
        dn, de = rng.normal(0, 0.15, size=2)
        r, hh = rng.uniform(0.08, 0.22), rng.uniform(0.3, 0.85)
        b = float(seabed.depth_at(n + dn, e + de))
        shape = "capsule" if rng.random() < 0.5 else "cylinder"
        parts.append(Part(shape, (n + dn, e + de, b - hh + 0.05), (r, hh), 0.0, (*col, 1.0), "coral"))
    return Structure(sid, "coral", parts)


def _bed(rng: np.random.Generator, tid: int, n: float, e: float, r: float, seabed: Seabed) -> Target:
    base = float(seabed.depth_at(n, e))
    parts = [Part("cylinder", (n, e, base - 0.01), (r, 0.035), 0.0, (0.28, 0.27, 0.24, 1.0), "bed")]
    for _ in range(int(rng.integers(4, 9))):  # oyster shells lying on the bed
        rr, aa = r * math.sqrt(rng.random()) * 0.8, rng.uniform(0, 2 * math.pi)
        pn, pe = n + rr * math.cos(aa), e + rr * math.sin(aa)
        parts.append(Part("ellipsoid", (pn, pe, base - 0.035), (0.06, 0.04, 0.018), float(rng.uniform(0, math.pi)),
                          (0.62, 0.60, 0.55, 1.0), "shell"))
    return Target(tid, "oyster_bed", (n, e), r, parts)


def make_reef(topology: str, seed: int) -> World:
    rng = _rng(topology, seed)
    size = float(rng.uniform(12.0, 15.0))
    origin_n = 2.5
    rot = float(rng.uniform(-0.25, 0.25))
    paths = topo.place(topo.unit_polylines(topology), size, origin_n, rot)
    pts = np.array([p for line in paths for p in line])
    margin = 3.0  # the vehicle's area around the reef
    n0, n1 = min(-2.0, pts[:, 0].min() - margin), pts[:, 0].max() + margin
    e0, e1 = pts[:, 1].min() - margin, pts[:, 1].max() + margin
    bounds = (n0, n1, e0, e1)
    # the seabed reaches well past the bounds, so a camera at the edge never looks over the world's rim
    seabed = _seabed(rng, math.floor(n0 - SEABED_APRON_M), math.ceil(n1 + SEABED_APRON_M),
                     math.floor(e0 - SEABED_APRON_M), math.ceil(e1 + SEABED_APRON_M), SEABED_CELL_M)

    structures: list[Structure] = []
    for line in paths:
        for n, e, heading in topo.resample(line, rng.uniform(1.0, 2.0, size=200)):
            off = rng.normal(0, 0.3)
            sn, se = n - off * math.sin(heading), e + off * math.cos(heading)
            structures.append(_structure(rng, len(structures), sn, se, seabed))

    targets: list[Target] = []
    n_targets = int(rng.integers(6, 13))
    cand = [p for line in paths for p in topo.resample(line, rng.uniform(0.8, 1.6, size=300))]
    order = rng.permutation(len(cand))
    for k in order:
        if len(targets) >= n_targets:
            break
        n, e, heading = cand[k]
        side = 1 if rng.random() < 0.5 else -1
        off = side * rng.uniform(1.1, 1.8)
        tn, te = n - off * math.sin(heading), e + off * math.cos(heading)
        r = float(rng.uniform(0.25, 0.55))
        clear_s = all(math.hypot(tn - p.center[0], te - p.center[1]) > r + p.footprint_radius() + 0.3
                      for s in structures for p in s.parts)
        clear_t = all(math.hypot(tn - t.position[0], te - t.position[1]) > r + t.radius_m + 0.5 for t in targets)
        if clear_s and clear_t and abs(tn) + abs(te) > 2.0:
            targets.append(_bed(rng, len(targets), tn, te, r, seabed))

    start_depth = float(seabed.depth_at(0.0, 0.0)) - START_ALTITUDE_M
    return World(id=f"{topology}-{seed}", kind="reef", topology=topology, seed=seed, bounds=bounds, seabed=seabed,
                 structures=structures, targets=targets, paths=paths, start=(0.0, 0.0, start_depth, 0.0))
