"""Points on the surfaces of world parts (ellipsoid, sphere, cylinder, capsule, box), at a given spacing, in
world NED. The geometry-based labels test these for visibility by ray casting."""

from __future__ import annotations

import math

import numpy as np

from sim_shim.worlds.model import Part


def _fibonacci(count: int) -> np.ndarray:
    """count roughly uniform unit vectors on the sphere (x, y, z with z up)."""
    k = np.arange(count) + 0.5
    z = 1 - 2 * k / count
    r = np.sqrt(np.maximum(0.0, 1 - z * z))
    phi = k * math.pi * (3 - math.sqrt(5))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _disc(radius: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on a disc in rings, and the area each stands for (its share of its ring's annulus)."""
    pts, wts = [np.zeros((1, 2))], [np.array([math.pi * min(spacing / 2, radius) ** 2])]
    for ring in np.arange(spacing, radius + 1e-9, spacing):
        m = max(6, int(2 * math.pi * ring / spacing))
        a = np.arange(m) * 2 * math.pi / m
        pts.append(np.stack([ring * np.cos(a), ring * np.sin(a)], axis=1))
        outer = min(ring + spacing / 2, radius)
        wts.append(np.full(m, math.pi * (outer**2 - (ring - spacing / 2) ** 2) / m))
    return np.concatenate(pts), np.concatenate(wts)


def _tube(radius: float, z0: float, z1: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    m = max(8, int(2 * math.pi * radius / spacing))
    a = np.arange(m) * 2 * math.pi / m
    hs = np.arange(z0, z1 + 1e-9, spacing)
    aa, hh = np.meshgrid(a, hs)
    pts = np.stack([radius * np.cos(aa).ravel(), radius * np.sin(aa).ravel(), hh.ravel()], axis=1)
    return pts, np.full(len(pts), 2 * math.pi * radius * max(z1 - z0, spacing) / len(pts))


def _grid(h0: float, spacing: float) -> np.ndarray:
    """Cell centres of a 1-D grid over [-h0, h0] with about `spacing` pitch (equal cells, so equal areas)."""
    n = max(1, int(round(2 * h0 / spacing)))
    return -h0 + (np.arange(n) + 0.5) * (2 * h0 / n)


def local_samples(p: Part, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3), area in m² each point stands for) on the part's surface, local frame (z up). The
    areas sum to the surface's area (to the sampling's accuracy), so a set of visible points measures the
    visible area."""
    sz = p.size
    if p.shape in ("ellipsoid", "sphere"):
        axes = np.array(sz if p.shape == "ellipsoid" else (sz[0],) * 3, dtype=float)
        area = 4 * math.pi * float(np.mean(axes)) ** 2
        n = max(20, int(area / spacing**2))
        u = _fibonacci(n)
        # x = A u maps the unit sphere's area element by det(A)·|A⁻¹ u| (u is the sphere's normal there)
        scale = float(np.prod(axes)) * np.linalg.norm(u / axes, axis=1)
        return u * axes, 4 * math.pi / n * scale
    if p.shape in ("cylinder", "capsule"):
        r, hh = sz[0], sz[1]
        side, w_side = _tube(r, -hh, hh, spacing)
        if p.shape == "cylinder":
            d, w_d = _disc(r, spacing)
            top = np.column_stack([d, np.full(len(d), hh)])
            return np.concatenate([side, top]), np.concatenate([w_side, w_d])
        n = max(20, int(4 * math.pi * r * r / spacing**2))
        cap = _fibonacci(n)
        cap = cap[cap[:, 2] >= 0] * r + [0.0, 0.0, hh]
        return np.concatenate([side, cap]), np.concatenate([w_side, np.full(len(cap), 4 * math.pi * r * r / n)])
    if p.shape == "box":
        hx, hy, hz = sz
        faces, wts = [], []
        gx, gy, gz = (_grid(h, spacing) for h in (hx, hy, hz))
        for sx in (-hx, hx):
            yy, zz = np.meshgrid(gy, gz)
            faces.append(np.stack([np.full(yy.size, sx), yy.ravel(), zz.ravel()], axis=1))
            wts.append(np.full(yy.size, 4 * hy * hz / yy.size))
        for sy in (-hy, hy):
            xx, zz = np.meshgrid(gx, gz)
            faces.append(np.stack([xx.ravel(), np.full(xx.size, sy), zz.ravel()], axis=1))
            wts.append(np.full(xx.size, 4 * hx * hz / xx.size))
        xx, yy = np.meshgrid(gx, gy)
        faces.append(np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, hz)], axis=1))
        wts.append(np.full(xx.size, 4 * hx * hy / xx.size))
        return np.concatenate(faces), np.concatenate(wts)
    raise ValueError(f"unknown part shape {p.shape!r}")


def world_samples(p: Part, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Surface points in world NED and the area each stands for."""
    loc, w = local_samples(p, spacing)
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    n = p.center[0] + c * loc[:, 0] - s * loc[:, 1]
    e = p.center[1] + s * loc[:, 0] + c * loc[:, 1]
    d = p.center[2] - loc[:, 2]
    return np.stack([n, e, d], axis=1), w
