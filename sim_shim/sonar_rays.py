"""The Sonar 3D-15's range image by MuJoCo ray casting: 256 × 64 rays over 90° × 40° (low frequency) or
40° × 40° (high), ranges quantised to the sonar's scale, with range noise, weak-echo and random dropouts.

Pixel conventions follow the sonar (docs/protocols/sonar3d15.md §5): column 0 is the leftmost yaw, row 0 the
lowest pitch, angles edge to edge; 0 means no data. `SonarRayProvider.next_image(stamp_ns, settings)` is what the
Sonar 3D-15 emulator (sim_shim/sonar3d15/provider.py's RangeImageProvider protocol) reads: the newest image.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import numpy as np

from sim_shim.mujoco_gl import mujoco
from sim_shim.vehicle_mujoco import ned_to_mj

WIDTH, HEIGHT = 256, 64
SCALE_M = 50.0 / 65536.0  # metres per range count, as the real sonar sends


@dataclass(frozen=True)
class SonarMode:
    name: str
    fov_h_deg: float
    fov_v_deg: float
    max_range_m: float
    range_noise_m: float


MODES = {
    "low-frequency": SonarMode("low-frequency", 90.0, 40.0, 15.0, 0.004),
    "high-frequency": SonarMode("high-frequency", 40.0, 40.0, 4.0, 0.0015),
}
MIN_RANGE_M = 0.2


@dataclass
class SonarImage:
    stamp_ns: int
    ranges: np.ndarray  # uint16 (64, 256), counts of scale_m; 0 = no data
    strengths: np.ndarray  # uint8 (64, 256), 100·log10(linear/30) as the sonar's strength bitmap; 0 = no data
    scale_m: float
    fov_h_rad: float
    fov_v_rad: float
    mode: str


@functools.lru_cache(maxsize=4)
def ray_directions(mode: SonarMode) -> np.ndarray:
    """(64, 256, 3) unit vectors in the sonar frame (x forward, y right, z down); cached (read-only)."""
    yaw = np.radians(np.arange(WIDTH) / (WIDTH - 1) * mode.fov_h_deg - mode.fov_h_deg / 2)
    pitch = np.radians(np.arange(HEIGHT) / (HEIGHT - 1) * mode.fov_v_deg - mode.fov_v_deg / 2)
    p, y = np.meshgrid(pitch, yaw, indexing="ij")
    out = np.stack([np.cos(p) * np.cos(y), np.cos(p) * np.sin(y), -np.sin(p)], axis=-1)
    out.flags.writeable = False
    return out


_NED_TO_MJ = np.array([1.0, -1.0, -1.0])


@functools.lru_cache(maxsize=4)
def _flat_directions(mode: SonarMode) -> np.ndarray:
    """ray_directions(mode) as one contiguous (16384, 3) array (read-only)."""
    out = np.ascontiguousarray(ray_directions(mode).reshape(-1, 3))
    out.flags.writeable = False
    return out


def cast(model: mujoco.MjModel, data: mujoco.MjData, origin_ned: np.ndarray, r_sonar_to_ned: np.ndarray,
         mode: SonarMode, rng: np.random.Generator, stamp_ns: int, exclude_body: int = -1,
         dropout: float = 0.03) -> SonarImage:
    # the rays in MuJoCo's frame in one product: ned_to_mj (a sign flip of columns 1 and 2, exact) folded into the
    # rotation, so the same numbers as rotating to NED and flipping after
    vec = (_flat_directions(mode) @ (r_sonar_to_ned.T * _NED_TO_MJ)).ravel()
    n = WIDTH * HEIGHT
    geomid = np.full(n, -1, np.int32)
    dist = np.full(n, -1.0)
    normal = np.zeros(3 * n)
    group = np.array([1, 1, 1, 0, 1, 1], np.uint8)
    mujoco.mj_multiRay(model, data, ned_to_mj(origin_ned), vec, group, 1, exclude_body, geomid, dist, normal, n,
                       mode.max_range_m)
    hit = (geomid >= 0) & (dist >= MIN_RANGE_M) & (dist <= mode.max_range_m)
    cos_inc = np.abs(np.einsum("ij,ij->i", normal.reshape(-1, 3), vec.reshape(-1, 3)))
    linear = 3e4 * np.clip(cos_inc, 0.05, 1.0) / np.maximum(dist, MIN_RANGE_M) ** 2 * rng.lognormal(0, 0.3, n)
    strength = np.where(linear > 30, 100 * np.log10(np.maximum(linear, 30) / 30), 0)
    keep = hit & (strength >= 1) & (rng.random(n) >= dropout)
    r = dist + rng.normal(0, mode.range_noise_m, n)
    counts = np.where(keep, np.clip(np.round(r / SCALE_M), 1, 65535), 0).astype(np.uint16)
    strengths = np.where(keep, np.clip(np.round(strength), 1, 255), 0).astype(np.uint8)
    return SonarImage(stamp_ns, counts.reshape(HEIGHT, WIDTH), strengths.reshape(HEIGHT, WIDTH), SCALE_M,
                      math.radians(mode.fov_h_deg), math.radians(mode.fov_v_deg), mode.name)


try:  # the emulator's frame type (sim_shim/sonar3d15/provider.py), once that branch is merged
    from sim_shim.sonar3d15.provider import SonarFrame  # type: ignore[import-not-found]
except ImportError:

    @dataclass(frozen=True)
    class SonarFrame:  # type: ignore[no-redef]
        """Field-compatible with sim_shim/sonar3d15/provider.py's SonarFrame."""

        ranges: np.ndarray
        strengths: np.ndarray | None
        scale_m: float = SCALE_M
        fov_h_deg: float = 90.0
        fov_v_deg: float = 40.0


class SonarRayProvider:
    """Holds the newest cast image. The simulator casts at its sonar rate (`update`); the Sonar 3D-15
    emulator reads with `next_image(stamp_ns, settings)`, from any thread. A mode the driver configured over
    HTTP (settings.mode) is used from the next cast on; ranges beyond settings.range_max_m become no-data."""

    def __init__(self, mode: str = "low-frequency"):
        self.mode = MODES[mode]
        self._latest: SonarImage | None = None
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)

    def update(self, image: SonarImage) -> None:
        with self._ready:
            self._latest = image
            self._ready.notify_all()

    def next_image(self, stamp_ns: int | None = None, settings: object | None = None,
                   timeout_s: float = 0.0) -> SonarFrame | None:
        """The newest image (waiting up to timeout_s for one cast at or after stamp_ns), or None before the
        first cast."""
        mode = getattr(settings, "mode", None)
        if mode in MODES and MODES[mode] is not self.mode:
            self.mode = MODES[mode]
        with self._ready:
            if timeout_s > 0:
                self._ready.wait_for(lambda: self._latest is not None
                                     and (stamp_ns is None or self._latest.stamp_ns >= stamp_ns), timeout_s)
            img = self._latest
        if img is None:
            return None
        ranges = img.ranges
        rmin, rmax = getattr(settings, "range_min_m", None), getattr(settings, "range_max_m", None)
        if rmin is not None and rmax is not None:
            r = ranges.astype(np.float64) * img.scale_m
            keep = (r >= rmin) & (r <= rmax)
            ranges = np.where(keep, ranges, 0).astype(np.uint16)
            strengths = np.where(keep, img.strengths, 0).astype(np.uint8)
        else:
            strengths = img.strengths
        return SonarFrame(ranges, strengths, img.scale_m, math.degrees(img.fov_h_rad), math.degrees(img.fov_v_rad),
                          stamp_ns=img.stamp_ns)  # the cast's time: the scene the image shows

    def latest(self) -> SonarImage | None:
        with self._lock:
            return self._latest
