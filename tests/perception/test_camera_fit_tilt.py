"""The level virtual camera as the model's contract (issue 17; docs/perception.md "aquabev-v2", "The level
camera as the contract"): a model trained on a tilted camera's frames resampled onto a level virtual camera
(`aquabev dataset rectify`) is served from the tilted camera, the frames rotated onto its camera
(perception/camera_fit.py) so that its input is bit-identical to its training set's frames; a camera whose
rotated view misses more than MAX_OUTSIDE_SHARE of the model's view is refused, by the core, `aquabev config
check` and the service alike."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from bus import bev_grid
from perception import camera_fit
from perception.bev import BevCore, BevModel, FrameError, decode_jpeg
from perception.camera_fit import CameraFit, CameraFitError, Intrinsics
from sim_shim.config import SimConfig
from tests.conftest import REPO, child_env, run_cli, stop_process
from tests.perception.test_camera_tilt_contract import profile, with_camera
from tests.perception.test_service import FRAME, Listener, send_until

TILT = 30.0
_FX, _FY, _CX, _CY = SimConfig(world="pool").intrinsics()
SIM_CAM = Intrinsics(320, 180, _FX, _FY, _CX, _CY)  # the simulator's camera (the aquabev-v2 sets')
V1_CAM = SIM_CAM  # the shipped v1 models' camera: the same, level
LEVEL_CAM = camera_fit.level_camera(SIM_CAM, TILT)  # the aquabev-v2-level models' virtual camera
STAMP = 1_800_000_000_000_000_000


def old_remap_tables(cam: dict) -> tuple[np.ndarray, np.ndarray, float]:
    """bench/rectify_level.py's tables as they wrote /work/data/aquabev-v2-level (verbatim maths)."""
    th = math.radians(float(cam.get("tilt_deg", 0.0)))
    f, cx, cy, w, h = float(cam["fx"]), float(cam["cx"]), float(cam["cy"]), int(cam["width"]), int(cam["height"])
    cyv = cy - f * math.tan(th)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x, y = (u - cx) / f, (v - cyv) / f
    yc, zc = y * math.cos(th) - math.sin(th), y * math.sin(th) + math.cos(th)
    mu = (cx + f * x / zc - 0.5).astype(np.float32)
    mv = (cy + f * yc / zc - 0.5).astype(np.float32)
    return mu, mv, cyv


def cam_dict(c: Intrinsics, **extra: float) -> dict[str, Any]:
    return {"width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, **extra}


@pytest.fixture(scope="module")
def level_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model's weights with a level-contract model's metadata: the virtual camera, tilt 0."""
    cam = cam_dict(LEVEL_CAM, tilt_deg=0.0, rectified_from_tilt_deg=TILT)
    return with_camera(tmp_path_factory.mktemp("level") / "level.onnx", cam, 0.0)


@pytest.fixture(scope="module")
def v1_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model's weights with the v1 models' geometry: the simulator's own camera, level (tilt 0)."""
    return with_camera(tmp_path_factory.mktemp("v1") / "v1.onnx", cam_dict(SIM_CAM, tilt_deg=0.0), 0.0)


@pytest.fixture(scope="module")
def tilted_frame() -> np.ndarray:
    """A frame of the simulator's camera pitched 30° down (RGB, 320x180)."""
    from sim_shim.simulator import Simulator

    sim = Simulator(SimConfig(world="pool"), camera_tilt_deg=TILT)
    try:
        rgb, _depth = sim.render_rgb()
    finally:
        sim.close()
    assert rgb.shape == (180, 320, 3)
    return rgb


def jpeg(rgb: np.ndarray) -> CompressedImage:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    m = CompressedImage(frame_id="camera", format="jpeg", data=buf.tobytes())
    m.timestamp.FromNanoseconds(STAMP)
    return m


def test_the_four_verdicts_of_the_rotated_fit() -> None:
    pool = Intrinsics(640, 360, 381.4, 381.4, 320.0, 180.0)
    for cam in (SIM_CAM, pool):
        # a v1 model (level, its upper rows at the horizon and above) from a camera 30° down: refused
        with pytest.raises(CameraFitError) as e:
            CameraFit(cam, V1_CAM, TILT, 0.0)
        msg = str(e.value)
        assert "at tilt 30°" in msg and "trained at 0°" in msg and "does not see 5" in msg and "\n" not in msg
        # the level-contract model from the same camera: its corners' 0.6 % are within the allowance
        share = camera_fit.outside_share(cam, LEVEL_CAM, TILT)
        assert 0.0 < share < camera_fit.MAX_OUTSIDE_SHARE, share
        CameraFit(cam, LEVEL_CAM, TILT, 0.0)
        # the same level-contract model from a level camera: its lower half is below that camera's frame
        with pytest.raises(CameraFitError, match="short by bottom"):
            CameraFit(cam, LEVEL_CAM, 0.0, 0.0)
        # a model trained at 30° from a camera at 30°: the plain fit
        CameraFit(cam, V1_CAM, TILT, TILT)
    # and the rotation is symmetric: a 30° model from a level camera misses the upper part of its view
    with pytest.raises(CameraFitError, match="at tilt 0°.*trained at 30°"):
        CameraFit(SIM_CAM, V1_CAM, 0.0, TILT)
    assert CameraFit(SIM_CAM, V1_CAM, TILT, TILT).identity  # equal tilts: as before, passed through


def test_the_runtime_input_is_the_training_sets_frame_bit_for_bit(
    tilted_frame: np.ndarray, level_model: Path, tmp_path: Path
) -> None:
    """`aquabev dataset rectify` on a tilted frame writes the JPEG of exactly the array the core feeds the model."""
    old_u, old_v, old_cy = old_remap_tables(cam_dict(SIM_CAM, tilt_deg=TILT))
    new_u, new_v = camera_fit.rotation_maps(SIM_CAM, LEVEL_CAM, TILT)
    assert old_cy == LEVEL_CAM.cy and np.array_equal(old_u, new_u) and np.array_equal(old_v, new_v)

    src = tmp_path / "src"
    (src / "W").mkdir(parents=True)
    assert cv2.imwrite(
        str(src / "W/000000.jpg"), cv2.cvtColor(tilted_frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95]
    )
    (src / "W/000000_labels.npz").write_bytes(b"labels, copied as they are")
    frames = [{"world": "W", "rgb": "W/000000.jpg", "labels": "W/000000_labels.npz"}]
    (src / "manifest.json").write_text(json.dumps({"camera": cam_dict(SIM_CAM, tilt_deg=TILT), "frames": frames}))
    r = run_cli("dataset", "rectify", str(src), str(tmp_path / "dst"), "--quiet")
    assert r.returncode == 0, r.stderr
    man = json.loads((tmp_path / "dst/manifest.json").read_text())
    assert camera_fit.from_mapping(man["camera"]) == LEVEL_CAM
    assert man["camera"]["tilt_deg"] == 0.0 and man["camera"]["rectified_from_tilt_deg"] == TILT
    assert (tmp_path / "dst/W/000000_labels.npz").read_bytes() == b"labels, copied as they are"

    core = BevCore(BevModel(level_model, threads=1), camera_tilt_deg=TILT)
    raw = decode_jpeg((src / "W/000000.jpg").read_bytes())  # what the service decodes from camera/image
    fed = core.fit(raw, (SIM_CAM,))
    assert fed.shape == raw.shape and not np.array_equal(fed, raw)  # rotated, not passed through
    assert np.array_equal(core.fit(raw), fed)  # no intrinsics: a frame of its size is the simulator's camera
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(fed, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok and buf.tobytes() == (tmp_path / "dst/W/000000.jpg").read_bytes()
    # the pool's camera (twice the size) goes through the area pre-downscale, then the same rotation
    pool = Intrinsics(640, 360, 2 * SIM_CAM.fx, 2 * SIM_CAM.fy, 320.0, 180.0)
    big = cv2.resize(raw, (640, 360), interpolation=cv2.INTER_CUBIC)
    assert float(np.abs(core.fit(big, (pool,)).astype(int) - fed).mean()) < 3.0


def test_dataset_rectify_refuses_with_one_line(tmp_path: Path) -> None:
    (tmp_path / "level").mkdir()
    (tmp_path / "level/manifest.json").write_text(json.dumps({"camera": cam_dict(SIM_CAM, tilt_deg=0.0), "frames": []}))
    for src, dst, want in (
        (tmp_path / "level", tmp_path / "d1", "level already"),
        (tmp_path / "none", tmp_path / "d2", "cannot read the camera"),
        (tmp_path / "level", tmp_path / "level", "level already"),
    ):
        r = run_cli("dataset", "rectify", str(src), str(dst))
        assert r.returncode == 2 and want in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    steep = tmp_path / "steep"
    steep.mkdir()
    (steep / "manifest.json").write_text(json.dumps({"camera": cam_dict(SIM_CAM, tilt_deg=30.0), "frames": []}))
    (tmp_path / "exists").mkdir()
    r = run_cli("dataset", "rectify", str(steep), str(tmp_path / "exists"))
    assert r.returncode == 2 and "exists" in r.stderr, r.stderr


def test_the_core_serves_a_level_model_from_a_tilted_sim_frame(
    tilted_frame: np.ndarray, level_model: Path, v1_model: Path
) -> None:
    model = BevModel(level_model, threads=1)
    grid = BevCore(model, camera_tilt_deg=TILT).process(jpeg(tilted_frame), (SIM_CAM,))
    assert grid.timestamp.ToNanoseconds() == STAMP
    fields = bev_grid.from_foxglove(grid)
    assert set(bev_grid.FIELDS) <= set(fields) and all(np.isfinite(fields[k]).all() for k in bev_grid.FIELDS)
    with pytest.raises(FrameError) as e:  # the same model from a level camera: refused, not served
        BevCore(model, camera_tilt_deg=0.0).process(jpeg(tilted_frame), (SIM_CAM,))
    assert e.value.reason == "narrow_fov"
    with pytest.raises(FrameError) as e:  # a v1-geometry model (the level sim camera) from the tilted camera: refused
        BevCore(BevModel(v1_model, threads=1), camera_tilt_deg=TILT).process(jpeg(tilted_frame), (SIM_CAM,))
    assert e.value.reason == "narrow_fov" and "at tilt 30°" in str(e.value)


def test_config_check_gives_the_same_verdicts(level_model: Path, tmp_path: Path) -> None:
    ok = run_cli("config", "check", str(profile(tmp_path, TILT, level_model)))
    assert ok.returncode == 0, ok.stderr
    r = run_cli("config", "check", str(profile(tmp_path, 0.0, level_model)))
    assert r.returncode == 2 and "short by bottom" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_the_service_serves_a_level_model_from_a_tilted_camera(
    router: str, bus_client: Any, level_model: Path, tmp_path: Path
) -> None:
    """`python -m perception` with [camera].tilt_deg 30 and a level-contract model: loaded, frames answered."""
    bus = bus_client()
    lis = Listener(bus)
    proc = subprocess.Popen(
        [sys.executable, "-m", "perception", "--profile", str(profile(tmp_path, TILT)), "--model", str(level_model)],
        cwd=REPO,
        env=child_env(router),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:

        def msg(i: int) -> CompressedImage:
            m = CompressedImage(frame_id="camera", format="jpeg", data=FRAME.read_bytes())
            m.timestamp.FromNanoseconds(STAMP + i)
            return m

        assert send_until(bus, msg, lambda: lis.grids), "no perception/bev came back"
        time.sleep(0.5)
        with lis.lock:
            assert not any(h.state == "error" for h in lis.health)
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "Traceback" not in out and "model not loaded" not in out, out
