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


def _disc(radius: float, spacing: float) -> np.ndarray:
    pts = [np.zeros((1, 2))]
    for ring in np.arange(spacing, radius + 1e-9, spacing):
        m = max(6, int(2 * math.pi * ring / spacing))
        a = np.arange(m) * 2 * math.pi / m
        pts.append(np.stack([ring * np.cos(a), ring * np.sin(a)], axis=1))
    return np.concatenate(pts)


def _tube(radius: float, z0: float, z1: float, spacing: float) -> np.ndarray:
    m = max(8, int(2 * math.pi * radius / spacing))
    a = np.arange(m) * 2 * math.pi / m
    hs = np.arange(z0, z1 + 1e-9, spacing)
    aa, hh = np.meshgrid(a, hs)
    return np.stack([radius * np.cos(aa).ravel(), radius * np.sin(aa).ravel(), hh.ravel()], axis=1)


def local_points(p: Part, spacing: float) -> np.ndarray:
    """Surface points in the part's local frame (x, y horizontal, z up), centre at the origin."""
    sz = p.size
    if p.shape in ("ellipsoid", "sphere"):
        axes = np.array(sz if p.shape == "ellipsoid" else (sz[0],) * 3, dtype=float)
        area = 4 * math.pi * float(np.mean(axes)) ** 2
        return _fibonacci(max(20, int(area / spacing**2))) * axes
    if p.shape in ("cylinder", "capsule"):
        r, hh = sz[0], sz[1]
        side = _tube(r, -hh, hh, spacing)
        if p.shape == "cylinder":
            d = _disc(r, spacing)
            top = np.column_stack([d, np.full(len(d), hh)])
            return np.concatenate([side, top])
        cap = _fibonacci(max(20, int(4 * math.pi * r * r / spacing**2)))
        cap = cap[cap[:, 2] >= 0] * r + [0.0, 0.0, hh]
        return np.concatenate([side, cap])
    if p.shape == "box":
        hx, hy, hz = sz
        faces = []
        gx, gy, gz = (np.arange(-h, h + 1e-9, spacing) for h in (hx, hy, hz))
        for sx in (-hx, hx):
            yy, zz = np.meshgrid(gy, gz)
            faces.append(np.stack([np.full(yy.size, sx), yy.ravel(), zz.ravel()], axis=1))
        for sy in (-hy, hy):
            xx, zz = np.meshgrid(gx, gz)
            faces.append(np.stack([xx.ravel(), np.full(xx.size, sy), zz.ravel()], axis=1))
        xx, yy = np.meshgrid(gx, gy)
        faces.append(np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, hz)], axis=1))
        return np.concatenate(faces)
    raise ValueError(f"unknown part shape {p.shape!r}")


def world_points(p: Part, spacing: float) -> np.ndarray:
    """Surface points in world NED."""
    loc = local_points(p, spacing)
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    n = p.center[0] + c * loc[:, 0] - s * loc[:, 1]
    e = p.center[1] + s * loc[:, 0] + c * loc[:, 1]
    d = p.center[2] - loc[:, 2]
    return np.stack([n, e, d], axis=1)
