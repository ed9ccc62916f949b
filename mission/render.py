"""The map image the high-level planner looks at: obstacles, explored space, numbered centroids, vehicle.

North (world x) is up and east (world y) right, so image row 0 is the map's x_max edge. PNG bytes via
OpenCV. Pure.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mission.grid import GridSpec
from mission.maps import Pose2D
from mission.targets import Track

UNKNOWN, EXPLORED, OBSTACLE, TARGET = (150, 150, 150), (235, 235, 235), (40, 40, 40), (120, 170, 255)


def render(
    spec: GridSpec,
    obstacles: np.ndarray,
    explored: np.ndarray,
    target: np.ndarray | None,
    chain: list[Track],
    pose: Pose2D | None,
    waypoint: tuple[float, float] | None = None,
    max_px: int = 512,
) -> np.ndarray:
    """A BGR image of the maps, scaled so its longest side is about max_px."""
    base = np.empty((spec.nx, spec.ny, 3), np.uint8)
    base[:] = UNKNOWN
    base[explored] = EXPLORED
    if target is not None:
        base[target] = TARGET
    base[obstacles] = OBSTACLE
    img: np.ndarray = np.ascontiguousarray(base[::-1])  # row 0 = north edge
    out: np.ndarray
    scale = max(1, int(max_px // max(spec.nx, spec.ny)) or 1)
    if max(spec.nx, spec.ny) > max_px:
        f = max_px / max(spec.nx, spec.ny)
        out = cv2.resize(img, (max(1, int(spec.ny * f)), max(1, int(spec.nx * f))), interpolation=cv2.INTER_NEAREST)
        px_per_m = f / spec.cell
    else:
        out = cv2.resize(img, (spec.ny * scale, spec.nx * scale), interpolation=cv2.INTER_NEAREST)
        px_per_m = scale / spec.cell
    img = out
    h = int(img.shape[0])

    def px(x: float, y: float) -> tuple[int, int]:
        return int((y - spec.y_min) * px_per_m), int(h - (x - spec.x_min) * px_per_m)

    for i, t in enumerate(chain):
        if i:
            cv2.line(img, px(chain[i - 1].x, chain[i - 1].y), px(t.x, t.y), (0, 140, 255), 1, cv2.LINE_AA)
    for i, t in enumerate(chain):
        c = px(t.x, t.y)
        cv2.circle(img, c, 5, (0, 170, 0) if t.covered else (0, 0, 220), -1, cv2.LINE_AA)
        cv2.putText(img, str(i + 1), (c[0] + 6, c[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if waypoint is not None:
        cv2.drawMarker(img, px(*waypoint), (255, 0, 200), cv2.MARKER_CROSS, 12, 2)
    if pose is not None:
        a = px(pose.x, pose.y)
        b = px(pose.x + 0.8 * math.cos(pose.yaw), pose.y + 0.8 * math.sin(pose.yaw))
        cv2.arrowedLine(img, a, b, (255, 80, 0), 2, cv2.LINE_AA, tipLength=0.4)
    return img


def png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise ValueError("PNG encoding failed")
    return bytes(buf)
