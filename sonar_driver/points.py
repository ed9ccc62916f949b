"""Range image → 3D points in the `sonar` frame (x forward, y right, z down), and → foxglove.PointCloud.

The pixel-to-point formula is Water Linked's (fact sheet §5, wlsonar `range_image_to_xyz`):
yaw = px/(W−1)·fovH − fovH/2, pitch = py/(H−1)·fovV − fovV/2, r = v·scale,
x = r·cos(pitch)·cos(yaw), y = r·cos(pitch)·sin(yaw), z = −r·sin(pitch); v = 0 is no point.
Vectorised with numpy; the direction table is cached per (W, H, fovH, fovV).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

from sonar_driver.decode import SonarImage

FIELDS = ("x", "y", "z", "range", "strength")  # all float32, in this order
POINT_STRIDE = 4 * len(FIELDS)


@lru_cache(maxsize=8)
def directions(width: int, height: int, fov_h_deg: float, fov_v_deg: float) -> np.ndarray:
    """Unit direction (x, y, z) of every pixel, shape (H·W, 3), row-major like the image."""
    fh, fv = math.radians(fov_h_deg), math.radians(fov_v_deg)
    px = np.arange(width, dtype=np.float64)
    py = np.arange(height, dtype=np.float64)
    yaw = px / max(width - 1, 1) * fh - fh / 2
    pitch = py / max(height - 1, 1) * fv - fv / 2
    yaw_g, pitch_g = np.meshgrid(yaw, pitch)  # (H, W)
    d = np.stack(
        [np.cos(pitch_g) * np.cos(yaw_g), np.cos(pitch_g) * np.sin(yaw_g), -np.sin(pitch_g)], axis=-1
    ).reshape(-1, 3)
    d.setflags(write=False)
    return d


def strength_linear(log_pixels: np.ndarray) -> np.ndarray:
    """Signal-strength bitmap (8-bit, 100·log10(linear/30)) → linear strength; 0 stays 0 (wlsonar)."""
    lin = np.round(30.0 * np.power(10.0, log_pixels.astype(np.float64) / 100.0))
    return np.where(log_pixels == 0, 0.0, lin)


def to_points(
    ranges: np.ndarray, scale_m: float, fov_h_deg: float, fov_v_deg: float, strength: np.ndarray | None = None
) -> np.ndarray:
    """Valid pixels of an h×w range image → (N, 5) float32 rows of x, y, z, range, strength."""
    h, w = ranges.shape
    flat = ranges.reshape(-1)
    idx = np.flatnonzero(flat)
    r = flat[idx].astype(np.float64)
    r *= scale_m
    out = np.empty((idx.size, len(FIELDS)), dtype=np.float32)
    xyz = np.take(directions(w, h, float(fov_h_deg), float(fov_v_deg)), idx, axis=0)
    xyz *= r[:, None]  # in place: the same float64 products as d[idx] * r, one array fewer per image
    out[:, :3] = xyz
    out[:, 3] = r
    if strength is not None and strength.shape == ranges.shape:
        out[:, 4] = strength_linear(strength.reshape(-1)[idx])
    else:
        out[:, 4] = 0.0
    return out


def point_cloud(
    img: SonarImage, stamp_ns: int, strength: SonarImage | None = None, frame_id: str = "sonar"
) -> PointCloud:
    """A foxglove.PointCloud of one range image (identity pose, in `frame_id`)."""
    pts = to_points(
        img.pixels,
        img.scale_m,
        img.fov_h_deg,
        img.fov_v_deg,
        strength.pixels if strength is not None else None,
    )
    pc = PointCloud(frame_id=frame_id, point_stride=POINT_STRIDE, data=pts.tobytes())
    pc.timestamp.FromNanoseconds(stamp_ns)
    pc.pose.orientation.w = 1.0
    for i, name in enumerate(FIELDS):
        pc.fields.append(PackedElementField(name=name, offset=4 * i, type=PackedElementField.FLOAT32))
    return pc
