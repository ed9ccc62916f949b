"""The five CORAL reef topologies as polylines in the unit square (u east, v north), and placing them."""

from __future__ import annotations

import math

import numpy as np

from sim_shim.worlds import TOPOLOGIES


def unit_polylines(topology: str) -> list[list[tuple[float, float]]]:
    """Polylines of (u, v) in [0, 1]²: u runs east, v north."""
    if topology == "L":
        return [[(0.15, 1.0), (0.15, 0.0), (0.85, 0.0)]]
    if topology == "S":
        t = np.linspace(0.0, 1.0, 25)
        return [[(0.5 + 0.33 * math.sin(2 * math.pi * x), x) for x in t]]
    if topology == "O":
        a = np.linspace(0.0, 2 * math.pi, 33)
        return [[(0.5 + 0.42 * math.cos(x), 0.5 + 0.42 * math.sin(x)) for x in a]]
    if topology == "K":
        return [[(0.2, 0.0), (0.2, 1.0)], [(0.85, 1.0), (0.22, 0.5), (0.85, 0.0)]]
    if topology == "E":
        return [[(0.85, 1.0), (0.2, 1.0), (0.2, 0.0), (0.85, 0.0)], [(0.22, 0.5), (0.72, 0.5)]]
    raise ValueError(f"unknown topology {topology!r}: expected one of {', '.join(TOPOLOGIES)}")


def place(lines: list[list[tuple[float, float]]], size_m: float, origin_n: float,
          rot: float) -> list[list[tuple[float, float]]]:
    """Unit polylines → world (north, east): scaled to size_m, rotated by rot about the square's centre,
    the square's south edge centred on (origin_n, 0)."""
    c, s = math.cos(rot), math.sin(rot)
    out = []
    for line in lines:
        pts = []
        for u, v in line:
            e, n = (u - 0.5) * size_m, (v - 0.5) * size_m
            pts.append((origin_n + size_m / 2 + c * n - s * e, s * n + c * e))
        out.append(pts)
    return out


def resample(line: list[tuple[float, float]], spacing: np.ndarray) -> list[tuple[float, float, float]]:
    """Points along a polyline at the cumulative spacings given: (north, east, heading of the line)."""
    pts = np.asarray(line, dtype=float)
    seg = np.diff(pts, axis=0)
    seglen = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    out = []
    s = 0.0
    for ds in spacing:
        s += float(ds)
        if s > cum[-1]:
            break
        k = int(np.searchsorted(cum, s, side="right") - 1)
        k = min(k, len(seg) - 1)
        t = (s - cum[k]) / max(seglen[k], 1e-9)
        p = pts[k] + t * seg[k]
        out.append((float(p[0]), float(p[1]), float(math.atan2(seg[k, 1], seg[k, 0]))))
    return out
