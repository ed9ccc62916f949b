"""`aquabev eval sonar RECORDING.mcap`: the pool evaluation of the paper, predicted BEV structure against the sonar.

In the pool nothing but the sonar is ground truth. Each BEV frame of a recording (`perception/bev`, or
`camera/image` run through the shipped ONNX model with perception/bev.py's BevCore) is paired with the sonar
frame (`sonar/points`) nearest in time, |dt| <= the sonar's frame period. The sonar points are placed in the
world with the pose at the sonar's stamp and then in that BEV frame's grid with the pose at the image's stamp
(`nav/pose` interpolated by mission/maps.py's PoseHistory), so the vehicle's motion between the two stamps is
compensated and only the viewpoint differs:

    sonar frame -> base_link (the recorded `tf` mount base_link->sonar) -> world (NED, the full attitude)
    -> bev (bus/frames.py world_to_bev at the camera: base_link->camera mount, the vehicle's heading).

The `bev` frame is the one bus/bev_grid.py defines (camera position, camera heading, horizontal), as the
simulator's truth labels place it.
A return is structure when it lies at least `clearance_m` above the local seabed, fitted per frame to the
sonar's own returns and anchored under the vehicle by `vehicle/state` depth + altitude (the downward
rangefinder) when recorded (height_above_floor). A cell holding a structure return is a sonar-observed
structure cell. (mission/maps.py's height band around the vehicle's depth
is the wrong rule here: at the mission's 1.4 m altitude the rocks and corals lie below it.)

Scores count cells the sonar observed: the BEV fan (the camera's horizontal field of view, BevGrid.in_fov)
intersected with the sonar's own horizontal fan (its field of view and range window, from its origin and
heading at the sonar stamp) and with the cells holding a return or crossed by a return's ray less than
CARVE_M above the floor (observed_cells: near the vehicle the sonar's vertical fan passes over what the camera
sees, and structure casts shadows; such cells say nothing about structure). The prediction is structure
>= 0.5. Precision, recall and IoU are summed over frames (intersections over unions, as sim_shim/truth.py's
agreement), overall and per range bin of the BEV grid. No torch: the model runs in onnxruntime.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_left
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bus import bev_grid, codec, frames
from bus.bev_grid import DEFAULT_GRID, BevGrid
from bus.mcap_read import McapReadError, ReadResult, iter_messages, recorded_profile
from mission import bus_messages
from mission.maps import Pose2D, PoseHistory
from perception import camera_fit
from perception.bev import BevCore, BevModel, FrameError, ModelError, decode_jpeg

BEV_TOPIC, IMAGE_TOPIC, SONAR_TOPIC, POSE_TOPIC = "perception/bev", "camera/image", "sonar/points", "nav/pose"
THRESHOLD = 0.5  # predicted structure at or above this is structure
CLEARANCE_M = 0.15  # a sonar return this far above the floor is structure (the seabed's relief lies below it)
# The Sonar 3D-15's horizontal field of view and range window per mode (sim_shim/sonar_rays.py MODES, the
# sonar's fact sheet), for recordings without `sonar/range_image`.
SONAR_MODES = {"low-frequency": (90.0, 15.0), "high-frequency": (40.0, 4.0)}
# Fallback mounts (base_link, FRD) when a recording has no `tf`: the camera as vehicle/service.py publishes it
# (CAMERA_MOUNT_XYZ_M), the sonar as config/sim.toml and config/pool.toml mount it.
CAMERA_MOUNT_M = (0.235, 0.0, 0.0)
SONAR_MOUNT_M = (0.25, 0.0, 0.10)


class SonarEvalError(ValueError):
    """A recording that cannot be evaluated; str() is the one-line reason."""


@dataclass
class Mounts:
    camera_xyz: np.ndarray  # camera origin in base_link
    sonar_xyz: np.ndarray  # sonar origin in base_link
    sonar_rot: np.ndarray  # sonar axes -> base_link axes (3x3)
    source: str  # "tf", "profile" or "default"


@dataclass
class Recording:
    bev: list[tuple[int, dict[str, np.ndarray]]]  # (stamp, fields), in stamp order
    sonar: list[tuple[int, np.ndarray]]  # (stamp, (N, 3) points in the sonar frame), in stamp order
    poses: PoseHistory
    attitude: tuple[np.ndarray, np.ndarray, np.ndarray]  # stamps, roll, pitch of the valid poses
    images: dict[int, bytes]  # camera/image JPEG by stamp (for the figures)
    mounts: Mounts
    fov_h_rad: float
    range_min_m: float
    range_max_m: float
    floor: tuple[np.ndarray, np.ndarray]  # stamps, seabed depth under the vehicle (from altitude); may be empty
    bev_source: str
    truncated: bool = False
    calibration: Any = None  # the last camera/calibration message, if any
    profile: dict[str, Any] | None = None  # the profile the recorder attached (profile.json), if any


@dataclass
class Counts:
    tp: int = 0
    fp: int = 0
    fn: int = 0

    def add(self, pred: np.ndarray, sonar: np.ndarray) -> None:
        self.tp += int((pred & sonar).sum())
        self.fp += int((pred & ~sonar).sum())
        self.fn += int((~pred & sonar).sum())

    def scores(self) -> dict[str, float | int | None]:
        def ratio(a: int, b: int) -> float | None:
            return a / b if b else None

        return {
            "precision": ratio(self.tp, self.tp + self.fp),
            "recall": ratio(self.tp, self.tp + self.fn),
            "iou": ratio(self.tp, self.tp + self.fp + self.fn),
            "sonar_cells": self.tp + self.fn,
            "predicted_cells": self.tp + self.fp,
        }


@dataclass
class FrameResult:
    stamp_ns: int
    sonar_stamp_ns: int
    pred: np.ndarray  # (rows, cols) predicted structure probability
    sonar: np.ndarray  # (rows, cols) bool, cells holding a return
    region: np.ndarray  # (rows, cols) bool, cells the sonar could observe
    points_bev: np.ndarray  # (N, 2) the kept returns in the bev frame
    counts: Counts = field(default_factory=Counts)


# --- reading -------------------------------------------------------------------------------------------------


def _stamp(msg: Any) -> int:
    return int(msg.timestamp.seconds) * 1_000_000_000 + int(msg.timestamp.nanos)


def _tf_mounts(tfs: dict[str, Any], prof: dict[str, Any] | None) -> Mounts:
    cam, son = tfs.get("camera"), tfs.get("sonar")
    if cam is not None and son is not None:
        q = son.rotation
        r, p, y = frames.euler_from_quat((q.x, q.y, q.z, q.w))
        return Mounts(
            np.array([cam.translation.x, cam.translation.y, cam.translation.z]),
            np.array([son.translation.x, son.translation.y, son.translation.z]),
            bus_messages._rot(r, p, y),
            "tf",
        )
    sonar_cfg = (prof or {}).get("sonar") or {}
    if "mount_xyz_m" in sonar_cfg:
        rpy = [math.radians(a) for a in sonar_cfg.get("mount_rpy_deg", (0.0, 0.0, 0.0))]
        xyz = np.array(sonar_cfg["mount_xyz_m"], float)
        return Mounts(np.array(CAMERA_MOUNT_M), xyz, bus_messages._rot(*rpy), "profile")
    return Mounts(np.array(CAMERA_MOUNT_M), np.array(SONAR_MOUNT_M), np.eye(3), "default")


def read(path: Path, onnx: Path | None = None, threads: int = 2, grid: BevGrid = DEFAULT_GRID,
         need_bev: bool = True) -> Recording:
    """Everything the evaluation needs from one recording. SonarEvalError names a missing topic or a bad file.

    need_bev=False (labels from the sonar, perception/sonar_labels.py): no BEV is read or computed, and
    `camera/image` is required instead.

    With `onnx` the model is run on `camera/image` even when the recording has `perception/bev`; without it,
    `perception/bev` is used, else `camera/image` through `perception/models/aquabev_nav.onnx`."""
    res = ReadResult()
    bev_raw: list[tuple[int, Any]] = []
    images: dict[int, bytes] = {}
    image_msgs: list[Any] = []
    sonar: list[tuple[int, np.ndarray]] = []
    pose_rows: list[tuple[int, Any]] = []
    tfs: dict[str, Any] = {}
    fov_h: float | None = None
    calibrations: list[Any] = []
    floor_rows: list[tuple[int, float]] = []
    seen: set[str] = set()
    try:
        for m in iter_messages(path, res):
            t = m.topic
            if t not in (BEV_TOPIC, IMAGE_TOPIC, SONAR_TOPIC, POSE_TOPIC, "tf", "sonar/range_image",
                         "camera/calibration", "vehicle/state"):
                continue
            try:
                msg = codec.decode(t, m.data)
            except codec.DecodeError:
                continue  # a damaged message is skipped, as the services skip it
            seen.add(t)
            if t == BEV_TOPIC:
                bev_raw.append((_stamp(msg), msg))
            elif t == IMAGE_TOPIC:
                images[_stamp(msg)] = bytes(msg.data)
                image_msgs.append(msg)
            elif t == SONAR_TOPIC:
                try:
                    sonar.append((_stamp(msg), bus_messages.cloud_xyz(msg)))
                except ValueError:
                    continue
            elif t == POSE_TOPIC:
                pose_rows.append((msg.stamp_ns, msg))
            elif t == "tf":
                for tr in msg.transforms:
                    if tr.parent_frame_id == "base_link" and tr.child_frame_id in ("camera", "sonar"):
                        tfs.setdefault(tr.child_frame_id, tr)
            elif t == "sonar/range_image" and fov_h is None:
                fov_h = float(msg.fov_h_rad)
            elif t == "camera/calibration":
                calibrations.append(msg)
            elif t == "vehicle/state" and msg.depth_m is not None and msg.altitude_m is not None:
                fl = float(msg.depth_m) + float(msg.altitude_m)
                if math.isfinite(fl) and msg.altitude_m > 0:
                    floor_rows.append((msg.stamp_ns, fl))
    except McapReadError as e:
        raise SonarEvalError(str(e)) from None
    for topic in (SONAR_TOPIC, POSE_TOPIC):
        if topic not in seen:
            raise SonarEvalError(f"{path}: the recording has no {topic} messages")
    if not need_bev and IMAGE_TOPIC not in seen:
        raise SonarEvalError(f"{path}: the recording has no {IMAGE_TOPIC} messages")
    use_model = need_bev and (onnx is not None or BEV_TOPIC not in seen)
    if use_model and IMAGE_TOPIC not in seen:
        what = IMAGE_TOPIC if onnx is not None else f"{BEV_TOPIC} (nor {IMAGE_TOPIC} to run the model on)"
        raise SonarEvalError(f"{path}: the recording has no {what} messages")
    try:
        prof = recorded_profile(path)
    except (OSError, ValueError):
        prof = None
    bev: list[tuple[int, dict[str, np.ndarray]]] = []
    if not need_bev:
        source = "none"
    elif use_model:
        source, bev = _run_model(onnx, image_msgs, calibrations, threads, grid)
    else:
        source = BEV_TOPIC
        for stamp, g in bev_raw:
            try:
                bev.append((stamp, bev_grid.from_foxglove(g, grid)))
            except ValueError:
                continue
    bev.sort(key=lambda x: x[0])
    sonar.sort(key=lambda x: x[0])
    pose_rows.sort(key=lambda x: x[0])
    poses = PoseHistory(max_gap_s=0.25, keep_s=1e9)
    att_t, att_r, att_p = [], [], []
    for stamp, msg in pose_rows:
        p = bus_messages.pose_of(msg)
        poses.add(stamp, p)
        if p is not None:
            r, pi, _ = frames.euler_from_quat(tuple(msg.orientation))
            att_t.append(stamp)
            att_r.append(r)
            att_p.append(pi)
    sonar_cfg = (prof or {}).get("sonar") or {}
    mode_fov, mode_max = SONAR_MODES.get(str(sonar_cfg.get("mode", "low-frequency")), SONAR_MODES["low-frequency"])
    floor_rows.sort()
    return Recording(
        bev=bev,
        sonar=sonar,
        poses=poses,
        attitude=(np.array(att_t, np.int64), np.array(att_r), np.array(att_p)),
        images=images,
        mounts=_tf_mounts(tfs, prof),
        profile=prof,
        fov_h_rad=fov_h if fov_h is not None else math.radians(mode_fov),
        range_min_m=float(sonar_cfg.get("range_min_m", 0.2)),
        range_max_m=min(float(sonar_cfg.get("range_max_m", mode_max)), mode_max),
        floor=(np.array([f[0] for f in floor_rows], np.int64), np.array([f[1] for f in floor_rows])),
        bev_source=source,
        truncated=res.truncated,
        calibration=calibrations[-1] if calibrations else None,
    )


def _run_model(onnx: Path | None, images: list[Any], calibrations: list[Any], threads: int,
               grid: BevGrid) -> tuple[str, list[tuple[int, dict[str, np.ndarray]]]]:
    """camera/image → BEV fields with perception/bev.py's BevCore (onnxruntime), as the perception service."""
    path = onnx if onnx is not None else Path(__file__).resolve().parent / "models" / "aquabev_nav.onnx"
    try:
        core = BevCore(BevModel(path, threads=threads, grid=grid))
    except ModelError as e:
        raise SonarEvalError(str(e)) from None
    cams = []
    for c in calibrations:
        try:
            cams.append(camera_fit.from_calibration(c))
        except camera_fit.CameraFitError:
            continue
    out = []
    for img in images:
        try:
            g = core.process(img, tuple(dict.fromkeys(reversed(cams))))
        except FrameError:
            continue
        out.append((_stamp(img), bev_grid.from_foxglove(g, grid)))
    return f"{IMAGE_TOPIC} through {path.name}", out


# --- geometry ------------------------------------------------------------------------------------------------


def _attitude(rec: Recording, t_ns: int) -> tuple[float, float]:
    ts, roll, pitch = rec.attitude
    if ts.size == 0:
        return 0.0, 0.0
    return float(np.interp(t_ns, ts, roll)), float(np.interp(t_ns, ts, pitch))


def body_to_world(rec: Recording, pose: Pose2D, t_ns: int, pts_body: np.ndarray) -> np.ndarray:
    """(N, 3) base_link points → world NED with the vehicle's full attitude at t (roll and pitch interpolated)."""
    roll, pitch = _attitude(rec, t_ns)
    return pts_body @ bus_messages._rot(roll, pitch, pose.yaw).T + np.array([pose.x, pose.y, pose.z])


def camera_origin(rec: Recording, pose: Pose2D, t_ns: int) -> tuple[float, float]:
    """The `bev` frame's origin (the camera, world north/east) at t; its heading is the vehicle's."""
    c = body_to_world(rec, pose, t_ns, rec.mounts.camera_xyz[None, :])[0]
    return float(c[0]), float(c[1])


def sonar_world(rec: Recording, pts: np.ndarray, sonar_pose: Pose2D, sonar_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Sonar points (sonar frame) → world NED (N, 3), and the sonar's origin in the world (3,)."""
    m = rec.mounts
    world = body_to_world(rec, sonar_pose, sonar_ns, pts @ m.sonar_rot.T + m.sonar_xyz)
    return world, body_to_world(rec, sonar_pose, sonar_ns, m.sonar_xyz[None, :])[0]


FLOOR_FIT_RANGE_M = 10.0  # the floor is fitted to the returns this close (horizontally) to the sonar
# Ground segmentation: the returns less than each of these above the current fit are kept and refitted, the
# last being the structure clearance; starting wide, so a floor that rises or falls ahead of the vehicle by more
# than the clearance is still found (starting at the clearance from the under-vehicle depth, the fit lost
# the seabed on every slope: half the frames of a L-1 run, docs/perception.md).
FLOOR_BANDS_M = (1.0, 0.6, 0.35)
FLOOR_ITERATIONS = 3  # refits at the clearance itself


def _design(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([np.ones_like(a), a, b, a * a, a * b, b * b], axis=-1)


def fit_floor(world: np.ndarray, origin: np.ndarray, under: float | None, clearance_m: float) -> np.ndarray | None:
    """The local seabed under this frame's returns: coefficients of a quadratic surface z(dn, de) around the
    sonar's origin (dn, de: north and east from it), or None when there is nothing to measure it from.

    The seabed is not flat (dunes, slopes: the under-vehicle depth is off by tens of cm a few metres ahead), so
    the floor is fitted by least squares to the returns that lie below it (ground segmentation: start from the
    under-vehicle floor, or the deepest returns; keep the returns less than a band above the fit and refit, the
    band narrowing from FLOOR_BANDS_M to clearance_m, so every return below the fit stays ground and structure,
    above it, drops out step by step). The under-vehicle floor (altitude) anchors the fit where the sonar sees
    no seabed (nearer than ~4 m at 1.4 m altitude)."""
    ok = np.isfinite(world).all(axis=1)
    dn, de, z = world[:, 0] - origin[0], world[:, 1] - origin[1], world[:, 2]
    near = ok & (np.hypot(dn, de) <= FLOOR_FIT_RANGE_M)
    if under is None and near.sum() < 20:
        return None
    base = under if under is not None else float(np.percentile(z[near], 95))
    coef = np.array([base, 0.0, 0.0, 0.0, 0.0, 0.0])
    floor = np.full(len(world), base)
    anchor_w = max(int(near.sum() // 10), 10)
    bands = [b for b in FLOOR_BANDS_M if b > clearance_m] + [clearance_m] * FLOOR_ITERATIONS
    for band in bands:
        ground = near & (floor - z < band)
        if ground.sum() < 20:
            continue  # too few returns in this band: keep the fit, try the next
        a, b, zz = dn[ground], de[ground], z[ground]
        if under is not None:  # the point under the vehicle, weighted as a tenth of the returns
            a = np.concatenate([a, np.zeros(anchor_w)])
            b = np.concatenate([b, np.zeros(anchor_w)])
            zz = np.concatenate([zz, np.full(anchor_w, under)])
        coef, *_ = np.linalg.lstsq(_design(a, b), zz, rcond=None)
        floor = _design(dn, de) @ coef
    return coef


def height_above_floor(world: np.ndarray, origin: np.ndarray, under: float | None, clearance_m: float) -> np.ndarray:
    """Height of each return above the local seabed (fit_floor); +inf for all when there is no floor to measure
    from (every return is structure), NaN for non-finite returns."""
    coef = fit_floor(world, origin, under, clearance_m)
    if coef is None:
        return np.full(len(world), np.inf)
    ok = np.isfinite(world).all(axis=1)
    floor = _design(world[:, 0] - origin[0], world[:, 1] - origin[1]) @ coef
    return np.where(ok, floor - world[:, 2], np.nan)


def structure_mask(world: np.ndarray, origin: np.ndarray, coef: np.ndarray | None, clearance_m: float) -> np.ndarray:
    """The returns at least clearance_m above the floor `coef` (fit_floor); every return without a floor."""
    if coef is None:
        return np.ones(len(world), bool)
    return (_design(world[:, 0] - origin[0], world[:, 1] - origin[1]) @ coef - world[:, 2]) >= clearance_m


CARVE_M = 0.3  # a cell a return's ray crossed this low above the floor counts as observed
CARVE_STEP_M = 0.1  # spacing of the samples along the rays for the observed cells (a cell)
CARVE_RAY_STRIDE = 3  # every third return's ray is carved (neighbouring rays lie ~2 cm apart at 4 m)


def observed_cells(grid: BevGrid, world: np.ndarray, origin: np.ndarray, coef: np.ndarray | None,
                   cam: tuple[float, float], bev_yaw: float, carve_m: float) -> np.ndarray:
    """Cells the sonar observed: those holding a return (seabed or structure), and those a return's ray crossed
    less than carve_m above the floor (no structure taller than that stands there, or the ray had hit it).
    Without a floor, the return cells only. Cells the sonar's beams passed high above (near the vehicle, the
    40° vertical fan reaches the seabed only ~4 m out) or never reached (shadows) are not observed."""
    ok = np.isfinite(world).all(axis=1)
    w = world[ok]
    out = np.zeros(grid.shape, bool)
    if not len(w):
        return out
    bx, by = frames.world_to_bev(w[:, 0], w[:, 1], cam[0], cam[1], bev_yaw)
    row, col, inside = grid.cell_of(bx, by)
    out[row[inside], col[inside]] = True
    if coef is None or carve_m <= 0:
        return out
    reach = math.hypot(grid.x_max_m, grid.y_half_m) + 1.0
    d = w[::CARVE_RAY_STRIDE] - origin
    h = np.hypot(d[:, 0], d[:, 1])
    t_max = np.minimum(1.0, reach / np.maximum(h, 1e-6))  # the part of each ray within the grid's reach
    n = int(math.ceil(min(float(h.max()), reach) / CARVE_STEP_M))
    if n < 1:
        return out
    ts = np.linspace(0.0, 1.0, n + 1)[1:]
    t = ts[None, :] * t_max[:, None]  # (rays, samples)
    sn, se_, sz = (origin[k] + t * d[:, k:k + 1] for k in range(3))
    floor = _design(sn - origin[0], se_ - origin[1]) @ coef
    low = (floor - sz) < carve_m
    sx, sy = frames.world_to_bev(sn[low], se_[low], cam[0], cam[1], bev_yaw)
    row, col, inside = grid.cell_of(sx, sy)
    out[row[inside], col[inside]] = True
    return out


def sonar_in_bev(rec: Recording, pts: np.ndarray, sonar_pose: Pose2D, sonar_ns: int, cam: tuple[float, float],
                 bev_yaw: float, clearance_m: float, carve_m: float | None = None,
                 grid: BevGrid = DEFAULT_GRID) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                        tuple[float, float, float], np.ndarray | None]:
    """Sonar points → (x, y) in the bev frame of the BEV image, the structure mask (at least clearance_m above
    the floor), the sonar's origin and heading in that frame (x, y, yaw), and (carve_m given) the cells it
    observed (observed_cells)."""
    world, origin = sonar_world(rec, pts, sonar_pose, sonar_ns)
    under = float(np.interp(sonar_ns, *rec.floor)) if rec.floor[0].size else None
    coef = fit_floor(world, origin, under, clearance_m)
    structure = structure_mask(world, origin, coef, clearance_m)
    bx, by = frames.world_to_bev(world[:, 0], world[:, 1], cam[0], cam[1], bev_yaw)
    ox, oy = frames.world_to_bev(np.array([origin[0]]), np.array([origin[1]]), cam[0], cam[1], bev_yaw)
    seen = None if carve_m is None else observed_cells(grid, world, origin, coef, cam, bev_yaw, carve_m)
    return bx, by, structure, (float(ox[0]), float(oy[0]), frames.wrap_angle(sonar_pose.yaw - bev_yaw)), seen


def sonar_fan(grid: BevGrid, origin: tuple[float, float, float], fov_h_rad: float, r_min: float,
              r_max: float) -> np.ndarray:
    """Cells whose centre lies in the sonar's horizontal fan: within fov/2 of its heading, r_min..r_max."""
    x, y = grid.cell_xy
    dx, dy = x - origin[0], y - origin[1]
    r = np.hypot(dx, dy)
    az = np.arctan2(dy, dx) - origin[2]
    az = (az + math.pi) % (2 * math.pi) - math.pi
    return (np.abs(az) <= fov_h_rad / 2) & (r >= r_min) & (r <= r_max)


def nearest(stamps: list[int], t: int) -> int:
    """Index of the stamp nearest t (stamps sorted, non-empty)."""
    i = bisect_left(stamps, t)
    if i == 0:
        return 0
    if i == len(stamps):
        return len(stamps) - 1
    return i if stamps[i] - t < t - stamps[i - 1] else i - 1


def sonar_period_ns(stamps: list[int]) -> int:
    """The sonar's frame period: the median spacing of its stamps."""
    if len(stamps) < 2:
        return 0
    return int(np.median(np.diff(np.asarray(stamps, np.int64))))


# --- evaluation ----------------------------------------------------------------------------------------------


@dataclass
class Evaluation:
    frames: list[FrameResult]
    overall: Counts
    by_range: list[tuple[float, float, Counts]]
    skipped: dict[str, int]
    period_ns: int
    recording: Recording
    clearance_m: float
    sonar_delay_ns: int = 0
    carve_m: float = 0.0


def evaluate(rec: Recording, grid: BevGrid = DEFAULT_GRID, bin_m: float = 1.0, keep: int = 0,
             clearance_m: float = CLEARANCE_M, sonar_delay_ns: int = 0, carve_m: float | None = None) -> Evaluation:
    """Score every BEV frame that has a sonar frame within a period and a pose at both stamps. `keep`: how many
    frames (evenly spaced) keep their arrays for figures; all are counted. `sonar_delay_ns`: the sonar's data is
    taken as of that much before its stamp (a stamp taken after the ping), for the pairing and the pose."""
    s_stamps = [s - sonar_delay_ns for s, _ in rec.sonar]
    period = sonar_period_ns(s_stamps)
    fov = grid.in_fov()
    rng = grid.cell_polar[0]
    n_bins = int(math.ceil(grid.r_max_m / bin_m))
    edges = [(i * bin_m, min((i + 1) * bin_m, grid.r_max_m)) for i in range(n_bins)]
    bin_idx = np.minimum((rng / bin_m).astype(int), n_bins - 1)
    overall, per_bin = Counts(), [Counts() for _ in edges]
    skipped = {"no_sonar_within_period": 0, "no_pose": 0}
    out: list[FrameResult] = []
    for stamp, fields in rec.bev:
        j = nearest(s_stamps, stamp) if s_stamps else -1
        if j < 0 or period <= 0 or abs(s_stamps[j] - stamp) > period:
            skipped["no_sonar_within_period"] += 1
            continue
        s_ns, pts = s_stamps[j], rec.sonar[j][1]
        pose_b, pose_s = rec.poses.at(stamp), rec.poses.at(s_ns)
        if pose_b is None or pose_s is None:
            skipped["no_pose"] += 1
            continue
        cam = camera_origin(rec, pose_b, stamp)
        carve = CARVE_M if carve_m is None else carve_m
        bx, by, band, origin, seen = sonar_in_bev(rec, pts, pose_s, s_ns, cam, pose_b.yaw, clearance_m, carve, grid)
        region = fov & sonar_fan(grid, origin, rec.fov_h_rad, rec.range_min_m, rec.range_max_m) & seen
        row, col, ok = grid.cell_of(bx, by)
        ok &= band
        ok[ok] = region[row[ok], col[ok]]  # only returns inside the BEV fan and the sonar's own
        hits = np.zeros(grid.shape, bool)
        hits[row[ok], col[ok]] = True
        pred_p = np.nan_to_num(np.asarray(fields["structure"], np.float32), nan=0.0)
        pred = (pred_p >= THRESHOLD) & region
        fr = FrameResult(stamp, s_ns, pred_p, hits, region, np.stack([bx[ok], by[ok]], axis=1))
        fr.counts.add(pred, hits)
        overall.tp, overall.fp, overall.fn = (overall.tp + fr.counts.tp, overall.fp + fr.counts.fp,
                                              overall.fn + fr.counts.fn)
        for b in range(n_bins):
            sel = region & (bin_idx == b)
            per_bin[b].add(pred & sel, hits & sel)
        out.append(fr)
    if keep and out:
        pick = set(np.unique(np.linspace(0, len(out) - 1, min(keep, len(out))).round().astype(int)).tolist())
        for i, fr in enumerate(out):
            if i not in pick:
                fr.pred = fr.sonar = fr.region = fr.points_bev = np.zeros(0)
    return Evaluation(out, overall, [(a, b, c) for (a, b), c in zip(edges, per_bin, strict=True)], skipped,
                      period, rec, clearance_m, sonar_delay_ns, CARVE_M if carve_m is None else carve_m)


def kept_frames(ev: Evaluation) -> list[FrameResult]:
    return [f for f in ev.frames if f.pred.size]


def summary(ev: Evaluation, path: Path) -> dict[str, Any]:
    rec = ev.recording
    return {
        "recording": str(path),
        "bev_source": rec.bev_source,
        "threshold": THRESHOLD,
        "frames_bev": len(rec.bev),
        "frames_sonar": len(rec.sonar),
        "frames_scored": len(ev.frames),
        "frames_skipped": ev.skipped,
        "sonar_period_s": ev.period_ns / 1e9,
        "sonar_delay_s": ev.sonar_delay_ns / 1e9,
        "sonar_fov_h_deg": math.degrees(rec.fov_h_rad),
        "sonar_range_m": [rec.range_min_m, rec.range_max_m],
        "structure_clearance_m": ev.clearance_m,
        "observed_carve_m": ev.carve_m,
        "floor": "fitted to the returns, anchored by vehicle/state altitude" if rec.floor[0].size else (
            "fitted to the returns (no altitude recorded)"),
        "mounts": {"source": rec.mounts.source, "camera_xyz_m": rec.mounts.camera_xyz.tolist(),
                   "sonar_xyz_m": rec.mounts.sonar_xyz.tolist()},
        "truncated": rec.truncated,
        "overall": ev.overall.scores(),
        "by_range": [{"range_m": [a, b], **c.scores()} for a, b, c in ev.by_range],
    }


def _fmt(v: float | int | None) -> str:
    return "–" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))


def table_rows(s: dict[str, Any]) -> list[list[str]]:
    cols = ("precision", "recall", "iou", "sonar_cells", "predicted_cells")
    rows = [["all", *(_fmt(s["overall"][c]) for c in cols)]]
    rows += [[f"{b['range_m'][0]:g}–{b['range_m'][1]:g} m", *(_fmt(b[c]) for c in cols)] for b in s["by_range"]]
    return rows


HEADER = ["range", "precision", "recall", "IoU", "sonar cells", "predicted cells"]


def markdown(s: dict[str, Any]) -> str:
    lines = [
        f"# Structure against the sonar: {Path(s['recording']).name}",
        "",
        f"BEV from {s['bev_source']}; {s['frames_scored']} of {s['frames_bev']} frames scored (sonar within "
        f"{s['sonar_period_s']:.3f} s; skipped {s['frames_skipped']}); structure >= {s['threshold']}; cells in "
        f"the BEV fan and the sonar's {s['sonar_fov_h_deg']:.0f}° fan that the sonar observed (a return in them, or "
        f"a ray less than {s['observed_carve_m']:g} m above the floor); structure returns at least "
        f"{s['structure_clearance_m']:g} m above the floor ({s['floor']}).",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
    ]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(s)]
    return "\n".join(lines) + "\n"


def print_table(s: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"structure vs sonar: {Path(s['recording']).name} ({s['frames_scored']} frames, "
                    f"BEV from {s['bev_source']})")
    for h in HEADER:
        t.add_column(h, justify="right")
    for r in table_rows(s):
        t.add_row(*r)
    Console().print(t)


def figures(ev: Evaluation, out: Path, grid: BevGrid = DEFAULT_GRID) -> list[Path]:
    """One PNG per kept frame: the camera frame (when recorded), the predicted structure, the sonar cells."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ext = [-grid.y_half_m, grid.y_half_m, 0.0, grid.x_max_m]  # x forward up, y right to the right
    img_stamps = sorted(ev.recording.images)
    paths = []
    for fr in kept_frames(ev):
        rgb = None
        if img_stamps:
            k = img_stamps[nearest(img_stamps, fr.stamp_ns)]
            if abs(k - fr.stamp_ns) <= max(ev.period_ns, 1):
                try:
                    rgb = decode_jpeg(ev.recording.images[k])
                except FrameError:
                    rgb = None
        fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
        if rgb is not None:
            axes[0].imshow(rgb)
            axes[0].set_title("camera")
        else:
            axes[0].text(0.5, 0.5, "no camera/image", ha="center", va="center")
            axes[0].set_title("camera")
        axes[0].axis("off")
        axes[1].imshow(fr.pred, origin="lower", extent=ext, vmin=0, vmax=1, cmap="viridis")
        axes[1].contour(fr.region.astype(float), levels=[0.5], colors="w", linewidths=0.8, extent=ext,
                        origin="lower")
        axes[1].set_title("predicted structure")
        pred = (fr.pred >= THRESHOLD) & fr.region
        comp = np.zeros((*grid.shape, 3))
        comp[fr.region] = 0.15
        comp[pred & fr.sonar] = (0.1, 0.8, 0.1)
        comp[pred & ~fr.sonar] = (1.0, 0.6, 0.0)
        comp[~pred & fr.sonar] = (0.9, 0.1, 0.1)
        axes[2].imshow(comp, origin="lower", extent=ext)
        if fr.points_bev.size:
            axes[2].scatter(fr.points_bev[:, 1], fr.points_bev[:, 0], s=0.3, c="w", alpha=0.5)
        c = fr.counts.scores()
        axes[2].set_title(f"sonar cells: green both, red sonar only, orange predicted only (IoU "
                          f"{_fmt(c['iou'])})", fontsize=8)
        for ax in axes[1:]:
            ax.set_xlabel("y right (m)")
            ax.set_ylabel("x forward (m)")
        fig.suptitle(f"frame {fr.stamp_ns} (sonar {(fr.sonar_stamp_ns - fr.stamp_ns) / 1e6:+.0f} ms)", fontsize=9)
        fig.tight_layout()
        p = out / f"frame_{fr.stamp_ns}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
    return paths


def run(path: Path, out: Path | None = None, onnx: Path | None = None, n_figures: int = 6, threads: int = 2,
        as_json: bool = False, sonar_delay_ms: float = 0.0) -> dict[str, Any]:
    """The command: read, score, print, and write sonar_eval.json, sonar_eval.md and the figures to `out`."""
    if not path.is_file():
        raise SonarEvalError(f"{path}: no such recording")
    rec = read(path, onnx, threads)
    if not math.isfinite(sonar_delay_ms) or abs(sonar_delay_ms) > 10_000:
        raise SonarEvalError(f"--sonar-delay-ms {sonar_delay_ms}: expected a finite delay within ±10000 ms")
    ev = evaluate(rec, keep=n_figures if out is not None else 0, sonar_delay_ns=int(sonar_delay_ms * 1e6))
    s = summary(ev, path)
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "sonar_eval.json").write_text(json.dumps(s, indent=1))
            (out / "sonar_eval.md").write_text(markdown(s))
            s["figures"] = [str(p) for p in figures(ev, out)]
        except OSError as e:
            raise SonarEvalError(f"{out}: cannot write: {e.strerror or e}") from None
    if as_json:
        print(json.dumps(s, indent=1))
    else:
        print_table(s)
    return s
