"""`aquabev dataset from-recording REC.mcap --out DIR`: BEV labels from the sonar, for training in the field.

The uScenes way: the sonar returns of the frames around each camera frame (within `window_s` of its stamp),
each placed in the world with the recorded pose at its own stamp, are accumulated in the `bev` frame of the
camera frame (bus/bev_grid.py; the camera at the `tf` mount, the vehicle's heading at the image's stamp). The
chain and the rules are perception/sonar_eval.py's, so a label means what `aquabev eval sonar` scores:

- structure: a cell holding a return at least the structure clearance above the local seabed (fit_floor, fitted
  per sonar frame to its own returns and anchored by `vehicle/state` depth + altitude);
- observability: a cell holding any return, or crossed by a return's ray less than CARVE_M above the floor
  (sonar_eval.observed_cells);
- target: none (the sonar cannot tell a target from structure); the manifest says which fields hold labels.

Both are kept inside the camera's horizontal field of view (BevGrid.in_fov). Written in the dataset format of
`aquabev sim dataset` (sim_shim/dataset.py; read by perception/training/dataset.py): per frame the recorded
JPEG, a depth .npy of zeros (no true depth in the field: the distillation teacher has nothing to learn from),
the labels .npz (structure, target, observability, uint8), the pose; then manifest.json. The frames of the
last `val_fraction` of the recording form the val split, the rest train. numpy only, no torch.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from bus import frames
from bus.bev_grid import DEFAULT_GRID, BevGrid
from perception import sonar_eval as se
from sim_shim.config import SimConfig

WINDOW_S = 2.0  # sonar frames within this of the camera frame's stamp are accumulated
LABEL_FIELDS = ("structure", "observability")  # the fields these labels hold; target is all zeros


class SonarLabelError(ValueError):
    """A recording or output folder that cannot be used; str() is the one-line reason."""


def _sonar_frames(
    rec: se.Recording, clearance_m: float
) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]]:
    """Per sonar frame with a pose: (stamp, world points (N, 3) finite, origin, floor coef, structure mask)."""
    out = []
    for stamp, pts in rec.sonar:
        pose = rec.poses.at(stamp)
        if pose is None:
            continue
        world, origin = se.sonar_world(rec, pts, pose, stamp)
        world = world[np.isfinite(world).all(axis=1)]
        under = float(np.interp(stamp, *rec.floor)) if rec.floor[0].size else None
        coef = se.fit_floor(world, origin, under, clearance_m)
        out.append((stamp, world, origin, coef, se.structure_mask(world, origin, coef, clearance_m)))
    return out


def labels_at(
    rec: se.Recording,
    sonar: list[Any],
    stamp: int,
    grid: BevGrid = DEFAULT_GRID,
    window_s: float = WINDOW_S,
    carve_m: float = se.CARVE_M,
) -> dict[str, np.ndarray] | None:
    """The labels of the camera frame at `stamp` (None: no pose there, or no sonar frame within the window)."""
    pose = rec.poses.at(stamp)
    if pose is None:
        return None
    cam = se.camera_origin(rec, pose, stamp)
    w_ns = int(window_s * 1e9)
    structure = np.zeros(grid.shape, bool)
    observed = np.zeros(grid.shape, bool)
    used = 0
    for s_ns, world, origin, coef, st in sonar:
        if abs(s_ns - stamp) > w_ns:
            continue
        used += 1
        observed |= se.observed_cells(grid, world, origin, coef, cam, pose.yaw, carve_m)
        bx, by = frames.world_to_bev(world[st, 0], world[st, 1], cam[0], cam[1], pose.yaw)
        row, col, ok = grid.cell_of(bx, by)
        structure[row[ok], col[ok]] = True
    if not used:
        return None
    fov = grid.in_fov()
    structure &= fov
    observed = (observed | structure) & fov
    return {
        "structure": structure.astype(np.uint8),
        "target": np.zeros(grid.shape, np.uint8),
        "observability": observed.astype(np.uint8),
    }


def build(
    paths: Path | list[Path],
    out: Path,
    window_s: float = WINDOW_S,
    stride: int = 1,
    val_fraction: float = 0.2,
    grid: BevGrid = DEFAULT_GRID,
    clearance_m: float = se.CLEARANCE_M,
    carve_m: float = se.CARVE_M,
) -> dict[str, Any]:
    """Write the dataset of one or more recordings under `out` (created; must be empty if it exists); the
    manifest. Each recording is a world of its own (`world_names`), its last `val_fraction` that world's val
    split; the recordings must share the camera (size, intrinsics, tilt)."""
    import cv2

    paths = [paths] if isinstance(paths, Path) else list(paths)
    if not paths:
        raise SonarLabelError("no recording given")
    for path in paths:
        if not path.is_file():
            raise SonarLabelError(f"{path}: no such recording")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SonarLabelError(f"--out: {out} exists and is not an empty folder")
    if not (window_s > 0 and math.isfinite(window_s)):
        raise SonarLabelError(f"--window {window_s}: expected a positive number of seconds")
    if stride < 1:
        raise SonarLabelError(f"--stride {stride}: must be >= 1")
    if not 0.0 <= val_fraction < 1.0:
        raise SonarLabelError(f"--val-fraction {val_fraction}: expected 0 <= F < 1")
    entries: list[dict[str, Any]] = []
    files: list[str] = []
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    cam: dict[str, Any] | None = None
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        for path, name in zip(paths, world_names(paths), strict=True):
            try:
                rec = se.read(path, grid=grid, need_bev=False)
            except se.SonarEvalError as e:
                raise SonarLabelError(str(e)) from None
            sonar = _sonar_frames(rec, clearance_m)
            stamps = sorted(rec.images)[::stride]
            val_from = stamps[0] + (1.0 - val_fraction) * (stamps[-1] - stamps[0]) if stamps else 0
            worlds = {"train": name, "val": f"{name}-val"}
            shape_hw: tuple[int, int] | None = None
            before = len(entries)
            for stamp in stamps:
                lab = labels_at(rec, sonar, stamp, grid, window_s, carve_m)
                if lab is None:
                    continue
                jpeg = rec.images[stamp]
                img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
                if img is None:
                    continue  # a damaged frame is skipped
                shape_hw = img.shape[:2]
                world = worlds["val"] if val_fraction > 0 and stamp >= val_from else worlds["train"]
                index = len(entries)
                (out / world).mkdir(exist_ok=True)
                stem = f"{world}/{index:06d}"
                names = {"rgb": f"{stem}.jpg", "depth": f"{stem}_depth.npy", "labels": f"{stem}_labels.npz"}
                (out / names["rgb"]).write_bytes(jpeg)
                np.save(out / names["depth"], np.zeros(img.shape[:2], np.float32))
                np.savez_compressed(out / names["labels"], **lab)  # type: ignore[arg-type]
                pose = rec.poses.at(stamp)
                assert pose is not None  # labels_at found one
                roll, pitch = se._attitude(rec, stamp)
                entries.append(
                    {
                        "world": world,
                        "traj": 0,
                        "index": index,
                        "stamp_ns": int(stamp),
                        **names,
                        "pose": {
                            "position": [float(pose.x), float(pose.y), float(pose.z)],
                            "yaw": float(pose.yaw),
                            "orientation": [float(x) for x in frames.quat_from_euler(roll, pitch, pose.yaw)],
                        },
                    }
                )
                files += list(names.values())
            if len(entries) == before:
                raise SonarLabelError(f"{path}: no camera frame has a pose and a sonar frame within {window_s:g} s")
            this = {**_camera(rec, shape_hw), "tilt_deg": recorded_tilt(rec)}
            if cam is not None and this != cam:
                raise SonarLabelError(f"{path}: another camera than {paths[0]}'s ({this} against {cam}): one dataset "
                                      "holds one camera")
            cam = this
            present = {e["world"] for e in entries[before:]}
            splits["train"] += [worlds["train"]] if worlds["train"] in present else []
            splits["val"] += [worlds["val"]] if worlds["val"] in present else []
        man = {
            "version": 1,
            "grid": asdict(grid),
            "appearance": {"mode": "recorded", "recording": str(paths[0]), "recordings": [str(p) for p in paths]},
            "labels": {
                "source": "sonar",
                "fields": list(LABEL_FIELDS),
                "window_s": window_s,
                "structure_clearance_m": clearance_m,
                "carve_m": carve_m,
                "floor": "fitted per sonar frame (perception/sonar_eval.py fit_floor)",
                "depth": "none (zeros)",
            },
            "camera": cam,
            "splits": splits,
            "frames": entries,
            "files": sorted(files + ["manifest.json"]),
        }
        (out / "manifest.json").write_text(json.dumps(man, indent=1))
    except OSError as e:
        raise SonarLabelError(f"{out}: cannot write: {e.strerror or e}") from None
    except SonarLabelError:
        if created:  # a recording that cannot be used leaves no half-written dataset behind (only what we made)
            shutil.rmtree(out, ignore_errors=True)
        raise
    return man


def world_names(paths: list[Path]) -> list[str]:
    """A world name per recording: its file's stem; for a dry run's `recording.mcap` (or a stem two recordings
    share), its folder's name and the stem; a number on what still repeats."""
    stems = [p.stem for p in paths]
    names = [f"{p.parent.name}-{p.stem}" if p.stem == "recording" or stems.count(p.stem) > 1 else p.stem
             for p in paths]
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if names.count(n) == 1 else f"{n}-{seen[n]}")
    return out


def recorded_tilt(rec: se.Recording) -> float:
    """The camera's downward tilt the recording was made at: `[camera].tilt_deg` of the profile the recorder
    attached (recordings without one, or a profile without the key: 0, level, as the profiles' default). The
    manifest records it so that `dataset rectify` and training see the geometry the frames were taken at."""
    tilt = ((rec.profile or {}).get("camera") or {}).get("tilt_deg", 0.0)
    return float(tilt) if isinstance(tilt, int | float) and math.isfinite(tilt) else 0.0


def _camera(rec: se.Recording, shape_hw: tuple[int, int] | None) -> dict[str, Any]:
    """The manifest's camera: the recorded camera/calibration, else the simulator camera's defaults scaled to
    the image size."""
    c = rec.calibration
    if c is not None and len(c.K) == 9:
        return {
            "width": int(c.width),
            "height": int(c.height),
            "fx": float(c.K[0]),
            "fy": float(c.K[4]),
            "cx": float(c.K[2]),
            "cy": float(c.K[5]),
        }

    cfg = SimConfig()
    fx, fy, cx, cy = cfg.intrinsics()
    h, w = shape_hw or (cfg.camera_height, cfg.camera_width)
    sx, sy = w / cfg.camera_width, h / cfg.camera_height
    return {"width": w, "height": h, "fx": fx * sx, "fy": fy * sy, "cx": cx * sx, "cy": cy * sy}
