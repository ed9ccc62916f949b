"""Persistent world maps: structure, target and explored grids, plus the sonar obstacle layer.

Each `perception/bev` frame is placed with the pose at the image's time, interpolated from the
`nav/pose` history (`PoseHistory`); a frame without a valid pose is skipped and counted. Structure and
target are fused over the cells the frame observed, by max, by mean, or (structure) by evidence: log-odds
weighted by the cell's observability and range, so that later, nearer views can open a gap a far view
closed (the target layer then stays max); observability is fused by max
into the explored map. Sonar points (world frame) form a separate, decaying obstacle layer. Pure: time
comes in with the messages.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bus.bev_grid import DEFAULT_GRID, BevGrid
from bus.frames import bev_to_world, world_to_bev, wrap_angle
from mission.config import MapConfig
from mission.grid import GridSpec


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    yaw: float
    z: float = 0.0


class PoseHistory:
    """Recent `nav/pose` samples; `at(t)` interpolates between the two samples around t."""

    def __init__(self, max_gap_s: float = 0.25, keep_s: float = 10.0):
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.keep_ns = int(keep_s * 1e9)
        self._t: deque[int] = deque()
        self._p: deque[Pose2D | None] = deque()  # None marks an invalid sample

    def add(self, stamp_ns: int, pose: Pose2D | None) -> None:
        if self._t and stamp_ns <= self._t[-1]:
            if stamp_ns == self._t[-1]:
                self._p[-1] = pose
            return  # out-of-order samples are dropped; the history stays sorted
        self._t.append(stamp_ns)
        self._p.append(pose)
        while self._t and self._t[0] < stamp_ns - self.keep_ns:
            self._t.popleft()
            self._p.popleft()

    def latest(self) -> tuple[int, Pose2D] | None:
        if self._t and self._p[-1] is not None:
            return self._t[-1], self._p[-1]  # type: ignore[return-value]
        return None

    def at(self, t_ns: int) -> Pose2D | None:
        """The pose at t, or None when t is outside the history, in a gap or next to an invalid sample."""
        ts = self._t
        if not ts:
            return None
        i = bisect_left(ts, t_ns)
        if i < len(ts) and ts[i] == t_ns:
            return self._p[i]
        if i == 0 or i == len(ts):
            return None
        t0, t1 = ts[i - 1], ts[i]
        p0, p1 = self._p[i - 1], self._p[i]
        if p0 is None or p1 is None or t1 - t0 > self.max_gap_ns:
            return None
        a = (t_ns - t0) / (t1 - t0)
        yaw = p0.yaw + a * wrap_angle(p1.yaw - p0.yaw)
        return Pose2D(p0.x + a * (p1.x - p0.x), p0.y + a * (p1.y - p0.y), wrap_angle(yaw), p0.z + a * (p1.z - p0.z))


class WorldMaps:
    """Structure, target, explored and sonar layers on one world grid (float32 in [0, 1])."""

    def __init__(self, cfg: MapConfig, bev: BevGrid = DEFAULT_GRID):
        self.cfg = cfg
        self.bev = bev
        self.spec = GridSpec.from_extent(cfg.x_min_m, cfg.x_max_m, cfg.y_min_m, cfg.y_max_m, cfg.cell_m)
        shape = self.spec.shape
        self.structure = np.zeros(shape, np.float32)
        self.target = np.zeros(shape, np.float32)
        self.explored = np.zeros(shape, np.float32)
        self.sonar = np.zeros(shape, np.float32)
        self.count = np.zeros(shape, np.uint32)  # observations per cell, for mean fusion
        self.frames_fused = 0
        self.frames_skipped = 0
        self.frames_rejected = 0  # of those skipped: a field held NaN or inf (never fused: max/mean spread it)
        self.sonar_stamp_ns = 0
        self._version = 0  # see `version`
        self.last_view: tuple[Pose2D, np.ndarray] | None = None  # pose and observed mask of the last frame
        r = math.hypot(bev.x_max_m, bev.y_half_m)
        self._reach = r + cfg.cell_m

    # --- BEV frames -----------------------------------------------------------------------------
    def add_frame(self, fields: dict[str, np.ndarray], pose: Pose2D | None) -> bool:
        """Fuse one BEV frame placed at `pose`; a missing pose skips (and counts) the frame."""
        self._version += 1
        if pose is None or not all(math.isfinite(v) for v in (pose.x, pose.y, pose.yaw)):
            self.frames_skipped += 1
            return False
        if not (abs(pose.x) <= 1e6 and abs(pose.y) <= 1e6 and abs(pose.yaw) <= 1e3):
            # a finite pose 1e300 m away overflows the grid index cast (tests/fuzz/), and no map spans 1000 km
            # nor is a yaw past 1000 rad an angle: rejected and counted, never placed
            self.frames_skipped += 1
            self.frames_rejected += 1
            return False
        for name in ("structure", "target", "observability"):
            if name not in fields or fields[name].shape != self.bev.shape:
                raise ValueError(f"BEV frame field {name!r} missing or not of shape {self.bev.shape}")
        if not all(np.isfinite(fields[name]).all() for name in ("structure", "target", "observability")):
            self.frames_skipped += 1
            self.frames_rejected += 1
            return False
        ix, iy, rows, cols = self._footprint(pose)
        if ix.size == 0:
            self.frames_skipped += 1
            return False
        obs = np.clip(fields["observability"][rows, cols], 0, 1)
        s = np.clip(fields["structure"][rows, cols], 0, 1)
        g = np.clip(fields["target"][rows, cols], 0, 1)
        seen = obs >= self.cfg.observed_threshold
        self.explored[ix, iy] = np.maximum(self.explored[ix, iy], obs)
        jx, jy = ix[seen], iy[seen]
        if self.cfg.fusion == "max":
            self.structure[jx, jy] = np.maximum(self.structure[jx, jy], s[seen])
            self.target[jx, jy] = np.maximum(self.target[jx, jy], g[seen])
        elif self.cfg.fusion == "evidence":
            r = self.camera_range(rows[seen], cols[seen])
            w = obs[seen] * self.range_weight(r)
            first = self.count[jx, jy] == 0
            hold = r < self.cfg.evidence_hold_m
            self.structure[jx, jy] = self._evidence(self.structure[jx, jy], first, s[seen], w, hold)
            self.target[jx, jy] = np.maximum(self.target[jx, jy], g[seen])  # a target once seen stays in the chain
        else:
            n = self.count[jx, jy].astype(np.float32)
            self.structure[jx, jy] += (s[seen] - self.structure[jx, jy]) / (n + 1)
            self.target[jx, jy] += (g[seen] - self.target[jx, jy]) / (n + 1)
        self.count[jx, jy] += 1
        mask = np.zeros(self.spec.shape, bool)
        mask[jx, jy] = True
        self.last_view = (pose, mask)
        self.frames_fused += 1
        return True

    def camera_range(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Range in metres from the camera (the BEV grid's origin) of BEV cells (rows, cols)."""
        b = self.bev
        return np.hypot((rows + 0.5) * b.cell_m, (cols + 0.5) * b.cell_m - b.y_half_m)

    def range_weight(self, r: np.ndarray) -> np.ndarray:
        """How much one observation of a BEV cell weighs in evidence fusion, by its range r from the camera: 1
        up to `evidence_near_m`, falling linearly to `evidence_far_weight` at the grid's far edge (the far cells
        are a few image rows each, and the front ends' structure extent is widest there)."""
        b, c = self.bev, self.cfg
        span = max(b.x_max_m - c.evidence_near_m, 1e-6)
        w = 1.0 - (1.0 - c.evidence_far_weight) * (r - c.evidence_near_m) / span
        return np.clip(w, c.evidence_far_weight, 1.0).astype(np.float32)

    def _evidence(
        self, p: np.ndarray, first: np.ndarray, s: np.ndarray, w: np.ndarray, hold: np.ndarray
    ) -> np.ndarray:
        """Log-odds fusion: the cell's log-odds (0, even odds, before its first observation) plus the frame's,
        weighted by w; evidence against structure counts `evidence_free_weight` as much as evidence for it (a
        gap has to be seen open more often than a wall closed), and the sum is held within ±`evidence_clamp`
        so that no belief is beyond revision. Where `hold` (the cell within `evidence_hold_m` of the camera), a
        cell held as structure takes no evidence against it. Stored as the probability, so the map's layers,
        thresholds and files are the same as max fusion's."""
        c = self.cfg
        eps = 1e-3
        prior = np.where(first, 0.0, np.log(np.clip(p, eps, 1 - eps) / np.clip(1 - p, eps, 1 - eps)))
        s = np.clip(s, eps, 1 - eps)
        e = np.log(s / (1 - s)) * w
        e = np.where(e < 0, np.where(hold & (prior > 0), 0.0, e * c.evidence_free_weight), e)
        lo = np.clip(prior + e, -c.evidence_clamp, c.evidence_clamp)
        return (1.0 / (1.0 + np.exp(-lo))).astype(np.float32)

    def _footprint(self, pose: Pose2D) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World cells whose centre falls inside the BEV grid at pose, with the BEV cell of each.

        Sampled from the world side (each world cell looks up one BEV cell) so rotated frames leave
        no holes.
        """
        corners_x = np.array([0.0, self.bev.x_max_m, self.bev.x_max_m, 0.0])
        corners_y = np.array([-self.bev.y_half_m, -self.bev.y_half_m, self.bev.y_half_m, self.bev.y_half_m])
        wx, wy = bev_to_world(corners_x, corners_y, pose.x, pose.y, pose.yaw)
        sp = self.spec
        lo, hi = sp.index(wx.min(), wy.min()), sp.index(wx.max(), wy.max())
        i0, j0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        i1, j1 = min(int(hi[0]), sp.nx - 1), min(int(hi[1]), sp.ny - 1)
        if i1 < i0 or j1 < j0:
            e = np.zeros(0, int)
            return e, e, e, e
        gi, gj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        cx, cy = sp.center(gi, gj)
        bx, by = world_to_bev(cx, cy, pose.x, pose.y, pose.yaw)
        rows, cols, ok = self.bev.cell_of(bx, by)
        return gi[ok], gj[ok], rows[ok], cols[ok]

    def observed_now(self, x: float, y: float) -> bool:
        """Whether the last fused frame observed the world point (x, y)."""
        if self.last_view is None:
            return False
        c = self.spec.cell_of(x, y)
        return c is not None and bool(self.last_view[1][c])

    # --- sonar ----------------------------------------------------------------------------------
    def add_sonar(self, stamp_ns: int, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, depth: float) -> int:
        """Decay the sonar layer to stamp_ns, then mark world points within the height band. Returns
        the number of points kept."""
        self._version += 1
        if self.sonar_stamp_ns and stamp_ns > self.sonar_stamp_ns:
            self.sonar *= np.float32(math.exp(-(stamp_ns - self.sonar_stamp_ns) / 1e9 / self.cfg.sonar_decay_s))
        self.sonar_stamp_ns = max(stamp_ns, self.sonar_stamp_ns)
        keep = np.isfinite(xs) & np.isfinite(ys) & (np.abs(zs - depth) <= self.cfg.sonar_height_band_m)
        ix, iy, ok = self.spec.index(xs[keep], ys[keep])
        self.sonar[ix[ok], iy[ok]] = 1.0
        return int(keep.sum())

    # --- derived layers -------------------------------------------------------------------------
    def obstacles(self) -> np.ndarray:
        thr = self.cfg.obstacle_threshold
        return (self.structure >= thr) | (self.sonar >= thr)

    def explored_mask(self) -> np.ndarray:
        return self.explored >= self.cfg.explored_threshold

    def explored_area_m2(self) -> float:
        return float(self.explored_mask().sum()) * self.spec.cell**2

    # --- persistence ----------------------------------------------------------------------------
    @property
    def version(self) -> int:
        """Counts the changes to the layers (frames fused or skipped, sonar scans, a load): the same number,
        the same maps (an adapter saves them on change only)."""
        return self._version

    def save(self, path: Path) -> None:
        """Write every layer to `path` (.npz, uncompressed: zlib took 25 ms of CPU for a 400 x 400 grid's
        five layers, ~130 ms of wall on a loaded machine, on the mission's loop; writing their 3.2 MB 5 ms)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        meta = json.dumps(
            {
                "spec": [self.spec.x_min, self.spec.y_min, self.spec.cell, self.spec.nx, self.spec.ny],
                "fused": self.frames_fused,
                "skipped": self.frames_skipped,
                "sonar_ns": self.sonar_stamp_ns,
            }
        )
        np.savez(
            tmp,
            structure=self.structure,
            target=self.target,
            explored=self.explored,
            sonar=self.sonar,
            count=self.count,
            meta=np.array(meta),
        )
        tmp.replace(path)  # a crash mid-write never leaves a torn file

    def load(self, path: Path) -> None:
        """Restore layers saved by save(); raises ValueError when the grid differs from this one."""
        self._version += 1
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            spec = self.spec
            if meta["spec"] != [spec.x_min, spec.y_min, spec.cell, spec.nx, spec.ny]:
                raise ValueError(f"{path}: saved maps are on a different grid {meta['spec']}")
            for name in ("structure", "target", "explored", "sonar", "count"):
                getattr(self, name)[...] = z[name]
        self.frames_fused, self.frames_skipped = int(meta["fused"]), int(meta["skipped"])
        self.sonar_stamp_ns = int(meta["sonar_ns"])
