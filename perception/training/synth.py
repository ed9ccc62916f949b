"""A tiny generated dataset in the docs/interfaces.md format, for tests and smoke runs (numpy + OpenCV).

Worlds of vertical cylinders (structure) standing on a flat seabed, with flat discs (targets) lying on it.
A pinhole camera, pitched down a little, is ray cast against them: RGB, depth (camera z), segmentation,
and BEV labels whose observability comes from where the rays land, so images and labels agree.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from bus import frames
from bus.bev_grid import DEFAULT_GRID, BevGrid

SEA_DEPTH_M = 3.0
COLORS = {
    "water": (25, 70, 120),
    "seabed": (160, 140, 95),
    "structure": (95, 95, 105),
    "target": (235, 120, 40),
}


def camera(width: int, height: int, hfov_deg: float) -> dict[str, float]:
    fx = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return {"width": width, "height": height, "fx": fx, "fy": fx, "cx": width / 2, "cy": height / 2}


def _rays(cam: dict[str, float], w: int, h: int, pitch: float) -> np.ndarray:
    s = cam["width"] / w
    u, v = np.meshgrid((np.arange(w) + 0.5) * s, (np.arange(h) + 0.5) * s)
    xc, yc = (u - cam["cx"]) / cam["fx"], (v - cam["cy"]) / cam["fy"]
    cp, sp = math.cos(pitch), math.sin(pitch)
    # level frame (forward, right, down) of optical axes x→right, y→down (pitched), z→forward (pitched)
    return np.stack([cp - sp * yc, xc, sp + cp * yc], axis=-1)  # (h, w, 3), camera-z component is 1


def cast(
    rays: np.ndarray, h_cam: float, cyl: np.ndarray, discs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t = camera-z depth, class id, hit points (.., 3) in the level bev frame) for each ray."""
    t = np.full(rays.shape[:2], np.inf)
    cls = np.zeros(rays.shape[:2], dtype=np.uint8)
    down = rays[..., 2]
    ts = np.where(down > 1e-6, h_cam / np.maximum(down, 1e-6), np.inf)
    t, cls = np.where(np.isfinite(ts), ts, t), np.where(np.isfinite(ts), 1, cls).astype(np.uint8)
    df, dr = rays[..., 0], rays[..., 1]
    a = df**2 + dr**2
    for f0, r0, rad, top in cyl:
        b = -2 * (df * f0 + dr * r0)
        c = f0**2 + r0**2 - rad**2
        disc = b**2 - 4 * a * c
        tc = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
        z = tc * down
        ok = (tc > 0) & (z <= h_cam) & (z >= h_cam - top) & (tc < t)
        t, cls = np.where(ok, tc, t), np.where(ok, 2, cls).astype(np.uint8)
    pts = rays * np.where(np.isfinite(t), t, 0)[..., None]
    on_bed = cls == 1
    for f0, r0, rad in discs:
        inside = on_bed & ((pts[..., 0] - f0) ** 2 + (pts[..., 1] - r0) ** 2 <= rad**2)
        cls = np.where(inside, 3, cls).astype(np.uint8)
    return t, cls, pts


def render(
    cam: dict[str, float],
    h_cam: float,
    pitch: float,
    cyl: np.ndarray,
    discs: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w, h = int(cam["width"]), int(cam["height"])
    t, cls, _ = cast(_rays(cam, w, h, pitch), h_cam, cyl, discs)
    img = np.zeros((h, w, 3), np.float32)
    for i, name in enumerate(("water", "seabed", "structure", "target")):
        img[cls == i] = COLORS[name]
    fade = np.exp(-np.where(np.isfinite(t), t, 50.0) / 7.0)[..., None]
    img = img * fade + np.array(COLORS["water"], np.float32) * (1 - fade)
    img += rng.normal(0, 4, img.shape)
    depth = np.where(np.isfinite(t), t, np.inf).astype(np.float32)
    return img.clip(0, 255).astype(np.uint8), depth, cls


def labels(
    cam: dict[str, float], h_cam: float, pitch: float, cyl: np.ndarray, discs: np.ndarray, grid: BevGrid
) -> dict[str, np.ndarray]:
    x, y = grid.cell_xy
    structure = np.zeros(grid.shape, np.uint8)
    target = np.zeros(grid.shape, np.uint8)
    for f0, r0, rad, _ in cyl:
        structure |= ((x - f0) ** 2 + (y - r0) ** 2 <= rad**2).astype(np.uint8)
    for f0, r0, rad in discs:
        target |= ((x - f0) ** 2 + (y - r0) ** 2 <= rad**2).astype(np.uint8)
    t, _, pts = cast(_rays(cam, int(cam["width"]) * 3, int(cam["height"]) * 3, pitch), h_cam, cyl, discs)
    ok = np.isfinite(t)
    row, col, inside = grid.cell_of(pts[..., 0][ok], pts[..., 1][ok])
    obs = np.zeros(grid.shape, np.uint8)
    obs[row[inside], col[inside]] = 1
    obs &= grid.in_fov().astype(np.uint8)
    return {
        "structure": structure,
        "target": target,
        "observability": obs,
        "geom_structure": structure,
        "geom_target": target,
        "geom_observability": obs,
    }


def make_dataset(
    out: Path,
    worlds: int = 3,
    frames_per_traj: int = 4,
    width: int = 128,
    height: int = 72,
    grid: BevGrid = DEFAULT_GRID,
    seed: int = 0,
) -> Path:
    """Write a dataset folder; splits by world: all but the last world train, the last is val and test."""
    out = Path(out)
    rng = np.random.default_rng(seed)
    cam = camera(width, height, grid.hfov_deg)
    names = [f"T-{i}" for i in range(worlds)]
    entries, files = [], []
    for wname in names:
        (out / wname).mkdir(parents=True, exist_ok=True)
        cyl_w = np.column_stack(
            [rng.uniform(1, 11, 6), rng.uniform(-5, 5, 6), rng.uniform(0.2, 0.5, 6), rng.uniform(1.0, 2.5, 6)]
        )
        disc_w = np.column_stack([rng.uniform(1, 11, 8), rng.uniform(-5, 5, 8), rng.uniform(0.25, 0.5, 8)])
        for i in range(frames_per_traj):
            n, e, d = i * 1.2 - 1.0, rng.uniform(-0.5, 0.5), rng.uniform(1.6, 2.2)
            yaw, pitch = rng.uniform(-0.3, 0.3), math.radians(20)
            h_cam = SEA_DEPTH_M - d
            cf, cr = frames.world_to_bev(cyl_w[:, 0], cyl_w[:, 1], n, e, yaw)
            df_, dr_ = frames.world_to_bev(disc_w[:, 0], disc_w[:, 1], n, e, yaw)
            cyl = np.column_stack([cf, cr, cyl_w[:, 2], cyl_w[:, 3]])
            discs = np.column_stack([df_, dr_, disc_w[:, 2]])
            img, depth, seg = render(cam, h_cam, pitch, cyl, discs, rng)
            lbl = labels(cam, h_cam, pitch, cyl, discs, grid)
            stem = f"{wname}/{i:06d}"
            cv2.imwrite(str(out / f"{stem}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            np.save(out / f"{stem}_depth.npy", depth)
            cv2.imwrite(str(out / f"{stem}_seg.png"), seg)
            np.savez_compressed(out / f"{stem}_labels.npz", **lbl)
            q = frames.quat_from_euler(0.0, -pitch, yaw)
            entries.append(
                {
                    "world": wname,
                    "traj": 0,
                    "index": i,
                    "stamp_ns": 1_000_000_000 * (i + 1),
                    "rgb": f"{stem}.jpg",
                    "depth": f"{stem}_depth.npy",
                    "seg": f"{stem}_seg.png",
                    "labels": f"{stem}_labels.npz",
                    "pose": {"position": [n, e, d], "yaw": yaw, "orientation": list(q)},
                }
            )
            files += [f"{stem}.jpg", f"{stem}_depth.npy", f"{stem}_seg.png", f"{stem}_labels.npz"]
    man = {
        "version": 1,
        "grid": {k: getattr(grid, k) for k in grid.__dataclass_fields__},
        "camera": cam,
        "splits": {"train": names[:-1], "val": names[-1:], "test": names[-1:]},
        "frames": entries,
        "files": files,
    }
    (out / "manifest.json").write_text(json.dumps(man, indent=1))
    return out
