"""The CORAL-style depth front end (the paper's baseline): depth map → 3-D points with the intrinsics and
the camera's attitude → height filter → rasterised into the same BEV fields as the network predicts.

Targets come from the simulator's segmentation (class 3), as the paper's closed-loop protocol does.
Structure: points standing more than `floor_clearance_m` above the local floor, and not targets. The floor
(`ground="local"`, the default) comes from a local ground model on a `ground_cell_m` grid in the level frame
(z down), where each cell keeps its lowest point (the largest z: the seabed is the lower envelope):
- a slope-based filter: the floor under a cell is the highest of the nearby cells' lowest points after a
  slope allowance, max_k (z_k - ground_slope * d_k) over the cells k up to `ground_radius_m` away
  (horizontal chamfer distance d_k; a grey-scale dilation by a cone, in 3×3 steps). Undulating or sloping
  seabed (local slopes under `ground_slope`) stays floor; what rises more steeply than that from the seabed
  next to it (rocks, corals, walls, their faces and the tops near them) is structure;
- with `ground_fit`, where no seabed is in sight next to a structure (a near rock filling the bottom of
  the image): the floor is also at least a robust quadratic fit of the cells the slope filter calls seabed,
  less a tolerance taken from their spread about the fit (GROUND_FIT_SIGMAS robust sigmas), so the fit only
  matters where the seabed is smooth at the scale of the view and stays out of the way on strong undulation.
`ground="ring"` is the former rule, kept for comparison (bench/depth_false_structure.py): the floor is the
`floor_percentile` of the heights of the points at about the same horizontal range (0.4 m rings); on
undulating seabed it marks the crests as structure, a ring of false structure around the vehicle.
Observability: on each ray, the cells from the nearest to the farthest depth return. Depth comes from the
simulator (the oracle) or from our monocular depth network (ONNX, exported by
perception/training/depth_net.py), run here with onnxruntime: no torch.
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
from perception.bev import FrameError

SEG_TARGET = 3
SEG_WATER = 0
FLOOR_RING_M = 0.4  # ground="ring": the floor is estimated per ring of horizontal range this wide
FLOOR_MIN_POINTS = 30
GROUND_MODELS = ("local", "ring")
GROUND_FIT_SIGMAS = 3.0  # ground_fit: the seabed's tolerance above its quadratic fit, in robust sigmas
GROUND_FIT_MIN_CELLS = 20  # ground_fit: no fit on fewer seabed cells
_NO_POINT = np.float32(-1e6)  # a cell without points: below everything (z down), so it never is the floor
_CROSS = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], np.uint8)
_DIAG = np.array([[1, 0, 1], [0, 0, 0], [1, 0, 1]], np.uint8)


@cache
def _manifest_camera(root: Path) -> dict[str, float]:
    return json.loads((root / "manifest.json").read_text())["camera"]


def level_rotation(orientation_xyzw: list[float] | tuple[float, ...], tilt_deg: float = 0.0) -> np.ndarray:
    """Camera optical → the level bev frame (x forward, y right, z down): the attitude without the yaw, and the
    camera's mount on the body, tilted `tilt_deg` down (the profile's `[camera].tilt_deg`)."""
    roll, pitch, _ = frames.euler_from_quat(tuple(orientation_xyzw))  # type: ignore[arg-type]
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return ry @ rx @ frames.camera_to_body(tilt_deg)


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
        ground: str = "local",
        ground_cell_m: float = 0.1,
        ground_slope: float = 0.8,
        ground_radius_m: float = 1.5,
        ground_fit: bool = True,
        tilt_deg: float = 0.0,
    ):
        """`floor_percentile` is the `ground="ring"` rule's only; `ground_*` the local ground model's (module doc);
        `tilt_deg` the camera's downward tilt on the body (the profile's `[camera].tilt_deg`)."""
        if ground not in GROUND_MODELS:
            raise ValueError(f"ground: {ground!r}, expected one of {', '.join(GROUND_MODELS)}")
        if ground_cell_m <= 0 or ground_slope < 0 or ground_radius_m < 0:
            raise ValueError("ground_cell_m must be > 0, ground_slope and ground_radius_m >= 0")
        self.grid, self.ground = grid, ground
        self.ground_cell_m, self.ground_slope, self.ground_radius_m = ground_cell_m, ground_slope, ground_radius_m
        self.ground_fit = ground_fit
        if not math.isfinite(tilt_deg) or not -90.0 < tilt_deg < 90.0:
            raise ValueError(f"tilt_deg: expected a finite angle within ±90°, found {tilt_deg!r}")
        self.tilt_deg = float(tilt_deg)
        self.max_depth_m, self.floor_percentile = max_depth_m, floor_percentile
        self.floor_clearance_m, self.max_above_m, self.stride = floor_clearance_m, max_above_m, stride
        self.net = DepthNetRunner(depth_model, threads) if depth_model is not None else None
        self._ri, self._ai = grid.polar_index_of_cells()

    def fields(
        self, depth: np.ndarray, seg: np.ndarray | None, cam: dict[str, float], orientation: Any,
        tilt_deg: float | None = None,
    ) -> dict[str, np.ndarray]:
        """depth (h, w) metres (camera z), intrinsics `cam` scaled to (h, w), the vehicle's attitude and the
        camera's tilt on it (None: this front end's `tilt_deg`) → BEV fields (0/1 float32).
        Intrinsics or an attitude that no camera has (NaN, inf, fx <= 0, a zero quaternion) raise FrameError
        (`bad_calibration`, `bad_attitude`): the service counts the skip."""
        check_camera(cam, orientation)
        h, w = depth.shape
        sx, sy = w / cam["width"], h / cam["height"]
        v, u = np.mgrid[0:h, 0:w]
        z = depth.astype(np.float64)
        ok = np.isfinite(z) & (z > 0.05) & (z <= self.max_depth_m)
        if seg is not None:
            ok &= seg != SEG_WATER
        xc = ((u + 0.5) / sx - cam["cx"]) / cam["fx"] * z
        yc = ((v + 0.5) / sy - cam["cy"]) / cam["fy"] * z
        tilt = self.tilt_deg if tilt_deg is None else tilt_deg
        pts = level_rotation(orientation, tilt) @ np.stack([xc[ok], yc[ok], z[ok]])  # (3, N) level frame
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
        """The floor's height (z, down) under each point (3, N) of the level frame, by the `ground` model."""
        return self._ring_floor(pts) if self.ground == "ring" else self._local_floor(pts)

    def _local_floor(self, pts: np.ndarray) -> np.ndarray:
        """The local ground model (module doc): per `ground_cell_m` cell the lowest point (largest z); the cone
        dilation max_k (z_k - ground_slope * d_k) over the cells up to `ground_radius_m` away in x and y (d_k:
        8-neighbour chamfer distance, at most 8 % over the Euclidean); then, with `ground_fit`, at least the
        robust quadratic fit of the seabed cells less its tolerance (`_fit_floor`)."""
        c = self.ground_cell_m
        x0, y0 = float(pts[0].min()), float(pts[1].min())
        ix = ((pts[0] - x0) / c).astype(np.intp)
        iy = ((pts[1] - y0) / c).astype(np.intp)
        nx, ny = int(ix.max()) + 1, int(iy.max()) + 1
        flat = ix * ny + iy
        lowest = np.full(nx * ny, _NO_POINT, np.float32)
        np.maximum.at(lowest, flat, pts[2].astype(np.float32))
        low: np.ndarray = lowest.reshape(nx, ny)
        ref = low
        step, diag = np.float32(self.ground_slope * c), np.float32(self.ground_slope * c * math.sqrt(2))
        for _ in range(int(math.ceil(self.ground_radius_m / c - 1e-9))):
            ref = np.maximum(ref, np.maximum(cv2.dilate(ref, _CROSS) - step, cv2.dilate(ref, _DIAG) - diag))
        if self.ground_fit:
            ref = np.maximum(ref, self._fit_floor(low, ref))
        return ref.reshape(-1)[flat].astype(np.float64)

    def _fit_floor(self, low: np.ndarray, cone: np.ndarray) -> np.ndarray:
        """The floor where no seabed is in sight next to a structure (a rock filling the bottom of the image):
        z = a + b x + c y + d x² + e xy + f y² (cell indices as x, y) fitted by least squares to the lowest
        points of the cells the cone calls seabed; three rounds (a plane, then the quadratic twice), each
        trimming the cells more than GROUND_FIT_SIGMAS robust sigmas (1.4826 MAD) above the last fit; the floor
        is the fit less that tolerance, and never deeper than the deepest seabed cell. The tolerance follows
        the seabed: on strongly undulating seabed it exceeds the crests and the fit marks nothing. `_NO_POINT`
        (no floor) with too few cells."""
        has = low > _NO_POINT / 2
        gi, gj = np.nonzero(has & (low >= cone - self.floor_clearance_m))
        if len(gi) < GROUND_FIT_MIN_CELLS:
            return np.full(low.shape, _NO_POINT, np.float32)
        # cell indices centred and scaled to about [-1, 1]: a well-conditioned 6×6 normal matrix
        i0, j0 = gi.mean(), gj.mean()
        scale = max(float(gi.max() - gi.min()), float(gj.max() - gj.min()), 1.0) / 2
        u, v = (gi - i0) / scale, (gj - j0) / scale
        design = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)
        z = low[gi, gj].astype(np.float64)
        keep = np.ones(len(z), bool)
        for n_terms in (3, 6, 6):  # a plane first: stiff, it leaves a structure at the edge of the view out
            # normal equations by einsum, not lstsq: no BLAS/LAPACK threads contending with OpenCV's
            dk = design[keep, :n_terms]
            normal = np.einsum("ni,nj->ij", dk, dk)
            normal += (1e-9 * np.trace(normal) + 1e-12) * np.eye(n_terms)  # a degenerate layout: no blow-up
            coef = np.zeros(6)
            coef[:n_terms] = np.linalg.solve(normal, np.einsum("ni,n->i", dk, z[keep]))
            above = np.einsum("ni,i->n", design, coef) - z  # > 0: the cell's lowest point lies above the fit (z down)
            k = above[keep]
            tol = GROUND_FIT_SIGMAS * (1.4826 * float(np.median(np.abs(k - np.median(k)))) + 0.01)
            keep = above < tol
            if keep.sum() < GROUND_FIT_MIN_CELLS:
                return np.full(low.shape, _NO_POINT, np.float32)
        a, b, c, d, e, f = coef
        ui = ((np.arange(low.shape[0]) - i0) / scale)[:, None]
        vj = ((np.arange(low.shape[1]) - j0) / scale)[None, :]
        fit = a - tol + b * ui + c * vj + d * ui * ui + e * ui * vj + f * vj * vj
        return np.minimum(fit, z[keep].max()).astype(np.float32)  # never below the deepest seabed seen

    def _ring_floor(self, pts: np.ndarray) -> np.ndarray:
        """The former rule (ground="ring"): a high percentile of the heights of the points at about the
        same horizontal range; the frame's percentile where a ring has few points."""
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

    def predict_frame(self, frame: dict[str, Any], root: Path, tilt_deg: float | None = None) -> dict[str, np.ndarray]:
        """The evaluation hook: one manifest frame → fields (the seg always from the simulator), unprojected at
        the tilt the dataset was rendered at (the manifest's camera `tilt_deg`; none recorded: 0), or at
        `tilt_deg` when given (what a service running at another tilt would make of the same frame)."""
        cam = _manifest_camera(Path(root))
        seg = _imread(Path(root) / frame["seg"], cv2.IMREAD_UNCHANGED)
        if self.net is None:
            depth = np.load(Path(root) / frame["depth"])[:: self.stride, :: self.stride]
            seg = seg[:: self.stride, :: self.stride]
        else:
            rgb = cv2.cvtColor(_imread(Path(root) / frame["rgb"], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            depth = self.net(rgb)
            seg = cv2.resize(seg, (depth.shape[1], depth.shape[0]), interpolation=cv2.INTER_NEAREST)
        tilt = float(cam.get("tilt_deg", 0.0)) if tilt_deg is None else float(tilt_deg)
        return self.fields(depth, seg, cam, frame["pose"]["orientation"], tilt)


def check_camera(cam: dict[str, float], orientation: Any) -> None:
    """FrameError unless the intrinsics are finite with positive size and focal lengths and the attitude is a
    finite, non-zero quaternion (x, y, z, w)."""
    try:
        vals = [float(cam[k]) for k in ("width", "height", "fx", "fy", "cx", "cy")]
    except (KeyError, TypeError, ValueError):
        raise FrameError("bad_calibration", f"intrinsics {cam!r} lack width, height, fx, fy, cx or cy") from None
    if not (all(math.isfinite(v) for v in vals) and all(v > 0 for v in vals[:4])):
        raise FrameError("bad_calibration", "intrinsics must be finite with width, height, fx, fy > 0: " + str(cam))
    try:
        q = [float(v) for v in orientation]
    except (TypeError, ValueError):
        raise FrameError("bad_attitude", f"attitude {orientation!r} is not a quaternion") from None
    if len(q) != 4 or not all(math.isfinite(v) for v in q) or math.fsum(v * v for v in q) < 1e-12:
        raise FrameError("bad_attitude", f"attitude {q} is not a finite, non-zero quaternion (x, y, z, w)")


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
