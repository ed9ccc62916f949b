"""Frame and rotation conventions, in one place. World `world` is NED, body `base_link` is FRD,
camera `camera` is optical (x right, y down, z forward), sonar `sonar` is x forward, y right, z down.
Quaternions are (x, y, z, w)."""

from __future__ import annotations

import math

import numpy as np


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX (yaw, pitch, roll) Euler angles of body in world → quaternion (x, y, z, w)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def euler_from_quat(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    x, y, z, w = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def bev_to_world(x: np.ndarray, y: np.ndarray, px: float, py: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Points of a bev/body horizontal frame (x forward, y right) → world NED (north, east)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return px + c * x - s * y, py + s * x + c * y


def world_to_bev(n: np.ndarray, e: np.ndarray, px: float, py: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(yaw), math.sin(yaw)
    dn, de = n - px, e - py
    return c * dn + s * de, -s * dn + c * de


# Camera optical → body FRD (camera looking forward, mounted level): x_b = z_c, y_b = x_c, z_b = y_c.
CAMERA_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def camera_to_body(tilt_deg: float = 0.0) -> np.ndarray:
    """Camera optical → body FRD for a camera looking forward and tilted `tilt_deg` down (the profile's
    `[camera].tilt_deg`): the optical axis is (cos t, 0, sin t) in FRD. Tilt 0 is CAMERA_TO_BODY."""
    t = math.radians(tilt_deg)
    c, s = math.cos(t), math.sin(t)
    pitch_down = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])  # about body y, nose down by t
    return pitch_down @ CAMERA_TO_BODY
