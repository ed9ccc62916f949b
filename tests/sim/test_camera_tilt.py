"""The camera's downward tilt (`[camera].tilt_deg`, docs/mission.md "Camera tilt: the contract") through the
whole geometry path, at 30° on a flat seabed 1.4 m below the camera: the simulator's camera is pitched down
(render depth), the geometry labels see the cells sim_shim/camera_geometry.py predicts, and the depth front end
unprojects true depth at that tilt into flat seabed (no structure) and the predicted observed cells."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bus import frames
from bus.bev_grid import DEFAULT_GRID
from perception.depth_frontend import DepthFrontEnd, level_rotation
from sim_shim import truth
from sim_shim.camera_geometry import CameraView, grid_centres
from sim_shim.config import SimConfig
from sim_shim.simulator import Simulator
from sim_shim.worlds.model import Seabed, World

SEABED_M = 6.0
ALTITUDE_M = 1.4
TILT = 30.0


def flat_world() -> World:
    """A 20 m × 20 m flat floor, nothing on it."""
    n, cell = 41, 0.5
    lo = -(n - 1) * cell / 2
    bed = Seabed(n0=lo, e0=lo, cell_m=cell, depth=np.full((n, n), SEABED_M), flat=True)
    return World(id="flat", kind="pool", topology="pool", seed=0, bounds=(-8.0, 8.0, -8.0, 8.0), seabed=bed,
                 structures=[], targets=[], paths=[], start=(0.0, 0.0, SEABED_M - ALTITUDE_M, 0.0),
                 water_rgb=(0.2, 0.45, 0.55))


@pytest.fixture(scope="module")
def views() -> dict[float, dict[str, Any]]:
    """Per tilt (0 and 30°): the camera pose, its depth and segmentation renders and its geometry labels."""
    cfg = SimConfig(world="pool")
    fx, fy, _cx, _cy = cfg.intrinsics()
    out: dict[float, dict[str, Any]] = {}
    for tilt in (0.0, TILT):
        sim = Simulator(cfg, world=flat_world(), camera_tilt_deg=tilt)
        try:
            sim.set_pose((0.0, 0.0, SEABED_M - ALTITUDE_M), 0.0)
            _rgb, depth = sim.render_rgb()
            seg = sim.render_segmentation()
            pos, r = sim.camera_pose()
            labels = truth.GeometryLabeler(sim.world, sim.model).labels(sim.data, pos, r, fx, fy, cfg.camera_width,
                                                                        cfg.camera_height)
            out[tilt] = {"depth": depth, "seg": seg, "pos": pos, "r": r, "labels": labels,
                         "orientation": sim.vehicle.state().orientation, "cfg": cfg}
        finally:
            sim.close()
    return out


def predicted(tilt: float) -> np.ndarray:
    c = SimConfig()
    return CameraView(c.hfov_deg(), c.vfov_deg(), tilt).visible(ALTITUDE_M)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def test_the_tilted_camera_looks_down_and_sees_the_seabed_nearer(views: dict[float, dict[str, Any]]) -> None:
    level, tilted = views[0.0], views[TILT]
    # the optical axis in NED (the body level, heading north) is the mount's: forward and 30° down
    assert np.allclose(tilted["r"][:, 2], frames.camera_to_body(TILT) @ [0.0, 0.0, 1.0], atol=1e-6)
    assert np.allclose(level["r"], frames.CAMERA_TO_BODY, atol=1e-6)
    h, w = tilted["depth"].shape
    # the image centre: open water when level; the seabed at 1.4 / sin 30° = 2.8 m along the axis when tilted
    assert not np.isfinite(level["depth"][h // 2, w // 2])
    assert tilted["depth"][h // 2, w // 2] == pytest.approx(ALTITUDE_M / math.sin(math.radians(TILT)), abs=0.05)
    # the bottom row: the seabed nearer (depth along the axis, 2.98 m level, 1.54 m tilted)
    assert tilted["depth"][-1, w // 2] < 0.6 * level["depth"][-1, w // 2]
    assert np.isfinite(tilted["depth"]).mean() > 0.85 > 0.5 > np.isfinite(level["depth"]).mean()


def test_geometry_labels_at_30_degrees_see_the_predicted_cells(views: dict[float, dict[str, Any]]) -> None:
    x, _y = grid_centres(DEFAULT_GRID)
    obs = views[TILT]["labels"]["observability"].astype(bool)
    assert not views[TILT]["labels"]["structure"].any() and not views[TILT]["labels"]["target"].any()
    assert iou(obs, predicted(TILT)) > 0.95
    assert iou(obs, predicted(0.0)) < 0.8  # a level camera's cells are another set: the test tells them apart
    near = (x > 1.2) & (x < 2.5)
    assert obs[near].any() and not views[0.0]["labels"]["observability"].astype(bool)[near].any()


def test_the_depth_front_end_unprojects_true_depth_at_the_tilt(views: dict[float, dict[str, Any]]) -> None:
    v = views[TILT]
    cfg = v["cfg"]
    fx, fy, cx, cy = cfg.intrinsics()
    cam = {"width": cfg.camera_width, "height": cfg.camera_height, "fx": fx, "fy": fy, "cx": cx, "cy": cy}
    depth, seg, q = v["depth"], v["seg"], v["orientation"]
    # the unprojected seabed is flat at the altitude with the tilt, a slope without it
    h, w = depth.shape
    vv, uu = np.mgrid[0:h, 0:w]
    ok = np.isfinite(depth) & (depth < 10)
    ray = np.stack([((uu + 0.5) - cx) / fx * depth, ((vv + 0.5) - cy) / fy * depth, depth])[:, ok]
    assert np.abs((level_rotation(q, TILT) @ ray)[2] - ALTITUDE_M).max() < 0.05
    assert np.ptp((level_rotation(q, 0.0) @ ray)[2]) > 1.0
    fan = DEFAULT_GRID.in_fov()
    want = predicted(TILT) & fan
    x, _y = grid_centres(DEFAULT_GRID)
    centre = DEFAULT_GRID.cols // 2
    right = DepthFrontEnd(None, tilt_deg=TILT).fields(depth, seg, cam, q)
    assert right["structure"].sum() <= 2  # ~no structure on a flat seabed
    obs = right["observability"].astype(bool)
    assert iou(obs, want) > 0.98
    near = ALTITUDE_M / math.tan(math.radians(TILT + cfg.vfov_deg() / 2))  # the steepest ray's seabed, 0.97 m
    assert x[obs[:, centre]].min() == pytest.approx(near, abs=0.15)
    wrong = DepthFrontEnd(None, tilt_deg=0.0).fields(depth, seg, cam, q)["observability"].astype(bool)
    assert x[wrong[:, centre]].min() > near + 0.3  # unprojected level, the near edge moves out
    assert iou(wrong, want) < iou(obs, want)


def test_sim_dataset_renders_at_the_given_tilt_and_records_it(tmp_path: Path) -> None:
    """`aquabev sim dataset --camera-tilt 30`: the manifest's camera block says 30, and each frame's depth is the
    tilted camera's at its pose (re-rendered here), not the level one's."""
    from tests.conftest import run_cli

    out = tmp_path / "ds"
    r = run_cli("sim", "dataset", "--out", str(out), "--worlds", "pool", "--frames-per-world", "3",
                "--camera-tilt", str(TILT), "--appearance", "fixed", "--quiet", timeout=300)
    assert r.returncode == 0, r.stderr
    man = json.loads((out / "manifest.json").read_text())
    assert man["camera"]["tilt_deg"] == TILT
    f = man["frames"][0]
    saved = np.load(out / f["depth"])
    for tilt, same in ((TILT, True), (0.0, False)):
        sim = Simulator(SimConfig(world="pool"), camera_tilt_deg=tilt)
        try:
            sim.set_pose(tuple(f["pose"]["position"]), f["pose"]["yaw"])
            _rgb, depth = sim.render_rgb()
        finally:
            sim.close()
        assert np.allclose(np.where(np.isfinite(depth), depth, 0), saved, atol=1e-3) == same, tilt
    bad = run_cli("sim", "dataset", "--out", str(tmp_path / "bad"), "--worlds", "pool", "--camera-tilt", "100")
    assert bad.returncode == 2 and "--camera-tilt" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
