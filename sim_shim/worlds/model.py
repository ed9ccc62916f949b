"""The world description: seabed, structures and targets in world NED, JSON-able. Geometry builders read it.

Positions are world NED (north, east, down) in metres; the mission starts at the origin. A structure is one
MuJoCo primitive (ellipsoid rock, cylinder or capsule coral, box wall, sphere balloon); a target is a
cluster (oyster bed or cup) with its shells or parts, all of class target.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass
class Part:
    """One primitive: shape in {ellipsoid, cylinder, capsule, box, sphere}; centre NED; MuJoCo size; yaw."""

    shape: str
    center: tuple[float, float, float]
    size: tuple[float, ...]
    yaw: float = 0.0
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)
    material: str = ""

    def footprint_radius(self) -> float:
        if self.shape in ("ellipsoid", "box"):
            return float(math.hypot(self.size[0], self.size[1]))
        return float(self.size[0])

    def top_at(self, n: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Depth of the part's upper surface above each (n, e); +inf where the part is not overhead."""
        dn, de = n - self.center[0], e - self.center[1]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx, ly = c * dn + s * de, -s * dn + c * de
        z, sz = self.center[2], self.size
        with np.errstate(invalid="ignore"):
            if self.shape == "ellipsoid":
                q = 1 - (lx / sz[0]) ** 2 - (ly / sz[1]) ** 2
                top = z - sz[2] * np.sqrt(q)
            elif self.shape == "box":
                q = np.where((np.abs(lx) <= sz[0]) & (np.abs(ly) <= sz[1]), 1.0, -1.0)
                top = np.full(q.shape, z - sz[2])
            else:
                r2 = dn**2 + de**2
                q = sz[0] ** 2 - r2
                if self.shape == "cylinder":
                    top = np.full(q.shape, z - sz[1])
                elif self.shape == "capsule":
                    top = z - sz[1] - np.sqrt(q)
                else:
                    top = z - np.sqrt(q)
        return np.where(q >= 0, top, np.inf)

    def top_depth(self) -> float:
        """Depth (NED z) of the highest point."""
        sz = self.size
        if self.shape in ("ellipsoid", "box"):
            half = sz[2]
        elif self.shape == "capsule":
            half = sz[1] + sz[0]
        else:
            half = sz[1] if self.shape == "cylinder" else sz[0]
        return self.center[2] - half


@dataclass
class Structure:
    id: int
    kind: str  # rock | coral | wall | balloon
    parts: list[Part]


@dataclass
class Target:
    id: int
    kind: str  # oyster_bed | cup
    position: tuple[float, float]  # north, east
    radius_m: float
    parts: list[Part]


@dataclass
class Seabed:
    """Heights on a regular grid: depth[i, j] at north = n0 + j·cell, east = e0 + i·cell (rows run east)."""

    n0: float
    e0: float
    cell_m: float
    depth: np.ndarray  # (rows = east samples, cols = north samples), NED z of the seabed
    flat: bool = False  # a pool floor: a box, not a height field
    rgb1: tuple[float, float, float] = (0.76, 0.70, 0.55)
    rgb2: tuple[float, float, float] = (0.62, 0.56, 0.42)

    @property
    def n1(self) -> float:
        return self.n0 + (self.depth.shape[1] - 1) * self.cell_m

    @property
    def e1(self) -> float:
        return self.e0 + (self.depth.shape[0] - 1) * self.cell_m

    def depth_at(self, n: np.ndarray | float, e: np.ndarray | float) -> np.ndarray:
        """Bilinear seabed depth at (n, e), clamped to the grid."""
        n = np.asarray(n, dtype=float)
        e = np.asarray(e, dtype=float)
        rows, cols = self.depth.shape
        fj = np.clip((n - self.n0) / self.cell_m, 0, cols - 1 - 1e-9)
        fi = np.clip((e - self.e0) / self.cell_m, 0, rows - 1 - 1e-9)
        j, i = np.floor(fj).astype(int), np.floor(fi).astype(int)
        tj, ti = fj - j, fi - i
        d = self.depth
        return (d[i, j] * (1 - ti) * (1 - tj) + d[i, j + 1] * (1 - ti) * tj
                + d[i + 1, j] * ti * (1 - tj) + d[i + 1, j + 1] * ti * tj)


@dataclass
class World:
    id: str
    kind: str  # reef | pool
    topology: str  # L S O K E, or pool
    seed: int
    bounds: tuple[float, float, float, float]  # n_min, n_max, e_min, e_max: where the vehicle may go
    seabed: Seabed
    structures: list[Structure]
    targets: list[Target]
    paths: list[list[tuple[float, float]]]  # the topology's polylines (north, east)
    start: tuple[float, float, float, float]  # north, east, down, yaw
    surface_depth: float = 0.0
    water_rgb: tuple[float, float, float] = (0.05, 0.30, 0.38)
    extra: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        """The JSON description (the seabed as its grid parameters and depth range, not every sample)."""
        d = asdict(self)
        sb = self.seabed
        d["seabed"] = {"n0": sb.n0, "e0": sb.e0, "cell_m": sb.cell_m, "shape": list(sb.depth.shape),
                       "depth_min": float(sb.depth.min()), "depth_max": float(sb.depth.max()), "flat": sb.flat}
        return d

    def fingerprint(self) -> str:
        import hashlib
        import json

        h = hashlib.sha256(json.dumps(self.describe(), sort_keys=True, default=float).encode())
        h.update(np.ascontiguousarray(self.seabed.depth).tobytes())
        return h.hexdigest()
