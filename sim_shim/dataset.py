"""Training data for the perception model (`aquabev sim dataset`: aquabev/sim_dataset.py), in the format of
docs/interfaces.md.

For each world: three trajectories (lawn-mower, random waypoints, structure-following), each frame's RGB
(JPEG), depth (.npy, metres along the optical axis, 0 where open water), segmentation (.png class ids), pose,
and both label sets (.npz); then `manifest.json` with the grid, the camera, the splits by world and every file.
Deterministic: the same command line gives the same dataset.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.progress import Progress

from bus.bev_grid import DEFAULT_GRID
from sim_shim import appearance as look
from sim_shim import trajectories, truth
from sim_shim.config import SimConfig
from sim_shim.simulator import Simulator
from sim_shim.worlds import STANDARD_WORLDS

# Renders many worlds elsewhere (injected by the caller, e.g. aquabev/ray_executor.py's render_worlds):
# (worlds, render_world, its keyword arguments, out, on_world=callback per finished world) -> per world
# (frames, files) in `worlds` order, the files written under `out`.
WorldsExecutor = Callable[..., list[tuple[list[dict[str, Any]], list[str]]]]

DEFAULT_WORLDS = STANDARD_WORLDS
# The paper's scheme over its ten environments s1..s10: train s1 s3 s4 s6 s7 s9, val s2 s8, test s5 s10.
PAPER_SPLIT = {"train": [0, 2, 3, 5, 6, 8], "val": [1, 7], "test": [4, 9]}


def splits_for(worlds: list[str]) -> dict[str, list[str]]:
    if len(worlds) == 10:
        return {k: [worlds[i] for i in v] for k, v in PAPER_SPLIT.items()}
    k = len(worlds)
    n_train = max(1, math.ceil(0.6 * k)) if k >= 3 else k
    n_val = (k - n_train + 1) // 2
    return {"train": worlds[:n_train], "val": worlds[n_train:n_train + n_val], "test": worlds[n_train + n_val:]}


def generate(out: Path, worlds: list[str], frames_per_world: int, seed: int = 0,
             progress: bool = True, executor: WorldsExecutor | None = None,
             appearance: str = "fixed", turbidity: tuple[float, float] = (0.0, 1.0),
             water: list[str] | None = None, held_out_water: str | None = None,
             camera_tilt_deg: float = 0.0) -> dict[str, Any]:
    """Every world's frames under `out`, then the manifest. executor None: one world after another here; else
    the worlds go to it (e.g. each a Ray task whose files come back here: aquabev/ray_executor.py); worlds are
    independent and seeded by their id, so the dataset is the same either way. appearance "random": each frame's
    water is a Jerlov type of `water` (None: all) within `turbidity`, never `held_out_water` (ValueError when
    none is left)."""
    if appearance == "random":
        look.allowed_types(turbidity, water, _excluded(held_out_water))
    out.mkdir(parents=True, exist_ok=True)
    cfg = SimConfig(seed=seed)
    fx, fy, cx, cy = cfg.intrinsics()
    frames: list[dict[str, Any]] = []
    files: list[str] = []
    with Progress(disable=not progress, transient=False) as bar:
        task = bar.add_task("frames", total=len(worlds) * frames_per_world)
        if executor is not None:
            finished: list[str] = []

            def on_world(wid: str) -> None:
                finished.append(wid)
                bar.update(task, completed=len(finished) * frames_per_world)

            per_world = executor(worlds, render_world,
                                 {"frames_per_world": frames_per_world, "seed": seed,
                                  "appearance": appearance, "turbidity": turbidity, "water": water,
                                  "held_out_water": held_out_water, "camera_tilt_deg": camera_tilt_deg},
                                 out, on_world=on_world)
        else:
            per_world = []
            for i, wid in enumerate(worlds):
                per_world.append(render_world(out, wid, frames_per_world, seed, advance=lambda: bar.advance(task),
                                              appearance=appearance, turbidity=turbidity, water=water,
                                              held_out_water=held_out_water, camera_tilt_deg=camera_tilt_deg))
                # poses dropped for clearance leave a world short of frames_per_world: settle the bar per world
                bar.update(task, completed=(i + 1) * frames_per_world)
    for world_frames, world_files in per_world:
        frames += world_frames
        files += world_files
    grid = asdict(DEFAULT_GRID)
    manifest = {"version": 1, "grid": grid,
                "appearance": appearance_manifest(cfg, appearance, turbidity, water, held_out_water),
                "camera": {"width": cfg.camera_width, "height": cfg.camera_height,
                           "fx": fx, "fy": fy, "cx": cx, "cy": cy, "tilt_deg": float(camera_tilt_deg)},
                "splits": splits_for(worlds), "frames": frames, "files": sorted(files + ["manifest.json"])}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def _excluded(held_out_water: str | None) -> list[str]:
    return [] if held_out_water is None else [held_out_water]


def appearance_manifest(cfg: Any, appearance: str, turbidity: tuple[float, float],
                        water: list[str] | None = None, held_out_water: str | None = None) -> dict[str, Any]:
    """How the frames look, for the manifest: fixed (the simulator camera's one look) or random (each frame's
    parameters are in its own entry; here the Jerlov types drawn from, the held-out one, their β_D)."""
    if appearance == "fixed":
        return {"mode": "fixed", "water_type": cfg.water_type, "visibility_m": cfg.visibility_m,
                "lights": cfg.lights, "noise_std": 0.01, "jpeg_quality": cfg.jpeg_quality}
    types = look.allowed_types(turbidity, water, _excluded(held_out_water))
    return {"mode": "random", "turbidity_range": list(turbidity), "water_types": types,
            "held_out_water": held_out_water, "jerlov_beta_d": {k: list(look.BETA_D[k]) for k in types},
            "model": "sim_shim/appearance.py"}


def render_world(out: Path, wid: str, frames_per_world: int, seed: int = 0,
                 advance: Callable[[], None] | None = None, appearance: str = "fixed",
                 turbidity: tuple[float, float] = (0.0, 1.0), water: list[str] | None = None,
                 held_out_water: str | None = None,
                 camera_tilt_deg: float = 0.0) -> tuple[list[dict[str, Any]], list[str]]:
    """One world's frames, written under out/WORLD: (the manifest's frame entries, the files). Its own random
    streams come from (seed, world id), so worlds can be rendered in any order, on any machine. appearance
    "random": each frame's look drawn from its own stream (seed, world, index), recorded in its entry; the
    labels do not depend on it."""
    cfg = SimConfig(seed=seed)
    fx, fy, _cx, _cy = cfg.intrinsics()
    frames: list[dict[str, Any]] = []
    files: list[str] = []
    sim = Simulator(SimConfig(world=wid, seed=seed), camera_tilt_deg=camera_tilt_deg)
    labeler = truth.GeometryLabeler(sim.world, sim.model)
    rng = np.random.default_rng([seed, zlib.crc32(wid.encode())])
    per = [frames_per_world // 3 + (1 if k < frames_per_world % 3 else 0) for k in range(3)]
    (out / wid).mkdir(exist_ok=True)
    index = 0
    for traj, (kind, count) in enumerate(zip(trajectories.KINDS, per, strict=True)):
        for n, e, d, yaw in kind(sim.world, count, rng):
            sim.set_pose((n, e, d), yaw)
            stamp = int((index + 1) * 1e8)  # 10 Hz of simulated time
            sim.t_ns = stamp
            entry: dict[str, Any] = {}
            quality = cfg.jpeg_quality
            if appearance == "random":
                air, range_m, ray_cos = sim.render_in_air()
                seg = sim.render_segmentation(reuse_scene=True)
                frame_rng = np.random.default_rng([seed, zlib.crc32(wid.encode()), index, 1])
                app = look.sample(frame_rng, camera_depth_m=max(d, 0.0), turbidity_range=turbidity, only=water,
                                  exclude=_excluded(held_out_water))
                rgb = look.apply(air, range_m, seg, ray_cos, app, frame_rng, fx=fx)
                depth = range_m * ray_cos
                quality = app.jpeg_quality
                entry = {"appearance": app.to_dict()}
            else:
                rgb, depth = sim.render_rgb()
                seg = sim.render_segmentation()
            pos, r = sim.camera_pose()
            ldepth, lseg, (lfx, lfy, lcx, lcy) = sim.label_renders()
            lab_r = truth.labels_from_renders(ldepth, lseg, lfx, lfy, lcx, lcy, pos, r)
            lab_g = labeler.labels(sim.data, pos, r, fx, fy, cfg.camera_width, cfg.camera_height)
            stem = f"{wid}/{index:06d}"
            names = {"rgb": f"{stem}.jpg", "depth": f"{stem}_depth.npy", "seg": f"{stem}_seg.png",
                     "labels": f"{stem}_labels.npz"}
            cv2.imwrite(str(out / names["rgb"]), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
            np.save(out / names["depth"], np.where(np.isfinite(depth), depth, 0).astype(np.float32))
            cv2.imwrite(str(out / names["seg"]), seg)
            arrays = {**lab_r, **{f"geom_{k}": v for k, v in lab_g.items()}}
            np.savez_compressed(out / names["labels"], **arrays)  # type: ignore[arg-type]
            st = sim.vehicle.state()
            frames.append({"world": wid, "traj": traj, "index": index, "stamp_ns": stamp, **names,
                           "pose": {"position": [float(x) for x in st.position_ned], "yaw": float(yaw),
                                    "orientation": [float(x) for x in st.orientation]}, **entry})
            files += list(names.values())
            index += 1
            if advance:
                advance()
    sim.close()
    return frames, files
