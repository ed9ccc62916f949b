"""The CORAL-style depth front end (the paper's baseline): depth map → 3-D points with the intrinsics and
the camera's attitude → height filter → rasterised into the same BEV fields as the network predicts.

Targets come from the simulator's segmentation (class 3), as the paper's closed-loop protocol does.
Structure: points standing above the floor, where the floor is a high percentile of the heights of the
points at about the same horizontal range (our reading: the front end knows no seabed map and the seabed
undulates), and not targets. Observability:
on each ray, the cells from the nearest to the farthest depth return. Depth comes from the simulator
(the oracle) or from our monocular depth network (ONNX, exported by perception/training/depth_net.py),
run here with onnxruntime: no torch.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bus import frames
from bus.bev_grid import DEFAULT_GRID, BevGrid

SEG_TARGET = 3
SEG_WATER = 0
FLOOR_RING_M = 0.4  # the floor is estimated per ring of horizontal range this wide
FLOOR_MIN_POINTS = 30


@cache
def _manifest_camera(root: Path) -> dict[str, float]:
    return json.loads((root / "manifest.json").read_text())["camera"]


def level_rotation(orientation_xyzw: list[float] | tuple[float, ...]) -> np.ndarray:
    """Camera optical → the level bev frame (x forward, y right, z down): the attitude without the yaw."""
    roll, pitch, _ = frames.euler_from_quat(tuple(orientation_xyzw))  # type: ignore[arg-type]
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return ry @ rx @ frames.CAMERA_TO_BODY


class DepthFrontEnd:
    def __init__(
        self,
        depth_model: Path | None = None,
        threads: int = 2,
        grid: BevGrid = DEFAULT_GRID,
        max_depth_m: float = 10.0,
        floor_percentile: float = 95.0,
        floor_clearance_m: float = 0.2,
        max_above_m: float = 2.5,
        stride: int = 1,
    ):
        self.grid = grid
        self.max_depth_m, self.floor_percentile = max_depth_m, floor_percentile
        self.floor_clearance_m, self.max_above_m, self.stride = floor_clearance_m, max_above_m, stride
        self.net = DepthNetRunner(depth_model, threads) if depth_model is not None else None
        self._ri, self._ai = grid.polar_index_of_cells()

    def fields(
        self, depth: np.ndarray, seg: np.ndarray | None, cam: dict[str, float], orientation: Any
    ) -> dict[str, np.ndarray]:
        """depth (h, w) metres (camera z), intrinsics `cam` scaled to (h, w) → BEV fields (0/1 float32)."""
        h, w = depth.shape
        sx, sy = w / cam["width"], h / cam["height"]
        v, u = np.mgrid[0:h, 0:w]
        z = depth.astype(np.float64)
        ok = np.isfinite(z) & (z > 0.05) & (z <= self.max_depth_m)
        if seg is not None:
            ok &= seg != SEG_WATER
        xc = ((u + 0.5) / sx - cam["cx"]) / cam["fx"] * z
        yc = ((v + 0.5) / sy - cam["cy"]) / cam["fy"] * z
        pts = level_rotation(orientation) @ np.stack([xc[ok], yc[ok], z[ok]])  # (3, N) level frame
        is_target = (seg[ok] == SEG_TARGET) if seg is not None else np.zeros(pts.shape[1], bool)
        g = self.grid
        out = {k: np.zeros(g.shape, np.float32) for k in ("structure", "target", "observability")}
        if pts.shape[1] == 0:
            out["occupancy"] = out["structure"].copy()
            return out
        floor = self.floor_height(pts)
        standing = (pts[2] < floor - self.floor_clearance_m) & (pts[2] > -self.max_above_m) & ~is_target
        row, col, inside = g.cell_of(pts[0], pts[1])
        fan = g.in_fov()
        for name, sel in (("structure", standing), ("target", is_target)):
            m = inside & sel
            out[name][row[m], col[m]] = 1.0
        r = np.hypot(pts[0], pts[1])
        half = math.radians(g.hfov_deg) / 2
        a = np.floor((np.arctan2(pts[1], pts[0]) + half) / (2 * half) * g.n_azimuth).astype(int)
        good = (a >= 0) & (a < g.n_azimuth)
        reach, start = np.zeros(g.n_azimuth), np.full(g.n_azimuth, np.inf)
        np.maximum.at(reach, a[good], r[good])
        np.minimum.at(start, a[good], r[good])
        cell_r, ai = g.cell_polar[0], np.clip(self._ai, 0, g.n_azimuth - 1)
        obs = (self._ai >= 0) & (cell_r <= reach[ai] + g.cell_m) & (cell_r >= start[ai] - g.cell_m)
        out["observability"] = (obs & fan).astype(np.float32)
        for name in ("structure", "target"):
            out[name] *= fan
        out["occupancy"] = np.maximum(out["structure"], out["target"])
        return out

    def floor_height(self, pts: np.ndarray) -> np.ndarray:
        """The floor's height under each point: a high percentile of the heights of the points at about the
        same horizontal range (the seabed undulates); the frame's percentile where a ring has few points."""
        r = np.hypot(pts[0], pts[1])
        ring = np.floor(r / FLOOR_RING_M).astype(int)
        glob = np.percentile(pts[2], self.floor_percentile)
        floor = np.full(ring.max() + 1, glob)
        order = np.argsort(ring)
        rs, zs = ring[order], pts[2][order]
        starts = np.searchsorted(rs, np.arange(ring.max() + 2))
        for i in range(ring.max() + 1):
            a, b = starts[i], starts[i + 1]
            if b - a >= FLOOR_MIN_POINTS:
                floor[i] = np.percentile(zs[a:b], self.floor_percentile)
        return floor[ring]

    def predict_frame(self, frame: dict[str, Any], root: Path) -> dict[str, np.ndarray]:
        """The evaluation hook: one manifest frame → fields (the seg always from the simulator)."""
        cam = _manifest_camera(Path(root))
        seg = _imread(Path(root) / frame["seg"], cv2.IMREAD_UNCHANGED)
        if self.net is None:
            depth = np.load(Path(root) / frame["depth"])[:: self.stride, :: self.stride]
            seg = seg[:: self.stride, :: self.stride]
        else:
            rgb = cv2.cvtColor(_imread(Path(root) / frame["rgb"], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            depth = self.net(rgb)
            seg = cv2.resize(seg, (depth.shape[1], depth.shape[0]), interpolation=cv2.INTER_NEAREST)
        return self.fields(depth, seg, cam, frame["pose"]["orientation"])


def camera_of(calibration: Any) -> dict[str, float]:
    """foxglove.CameraCalibration → the intrinsics dict `DepthFrontEnd.fields` takes."""
    k = list(calibration.K)
    if len(k) != 9 or calibration.width <= 0 or calibration.height <= 0:
        raise ValueError("camera/calibration without K (3x3) or size")
    return {"width": calibration.width, "height": calibration.height, "fx": k[0], "fy": k[4], "cx": k[2], "cy": k[5]}


def _imread(path: Path, flags: int) -> np.ndarray:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise ValueError(f"{path}: not a readable image")
    return img


class DepthNetRunner:
    """onnxruntime on the exported depth network: uint8 RGB (H, W, 3) → depth (h, w) metres."""

    def __init__(self, path: Path, threads: int = 2):
        import onnxruntime as ort

        if not Path(path).is_file():
            raise FileNotFoundError(f"{path}: no such depth model file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        props = dict(self.session.get_modelmeta().custom_metadata_map)
        if props.get("aquabev.kind") != "depth":
            raise ValueError(f"{path}: not an exported depth network (metadata aquabev.kind)")
        self.input_hw = tuple(self.session.get_inputs()[0].shape[:2])

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        if rgb.shape[:2] != self.input_hw:
            rgb = cv2.resize(rgb, (self.input_hw[1], self.input_hw[0]), interpolation=cv2.INTER_AREA)
        return self.session.run(None, {"image": np.ascontiguousarray(rgb)})[0]
