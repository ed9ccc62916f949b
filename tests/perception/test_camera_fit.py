"""The model–camera contract (issue #14 item 1): any camera whose field of view covers the model's feeds it
(the pool's 640×360, BlueOS's 1920×1080, the simulator's 320×180, a wider camera cropped); a narrower one is
refused by the core, by `aquabev config check` (exit 2 naming the key) and by the pool preflight."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import tomli_w
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from aquabev import model_camera
from aquabev import stack as profile_mod
from aquabev.preflight import evaluate
from bus import bev_grid
from perception import camera_fit
from perception.bev import BevCore, BevModel, FrameError, decode_jpeg
from perception.camera_fit import CameraFit, CameraFitError, Intrinsics
from tests.conftest import REPO, child_env, run_cli, stop_process
from tests.perception.test_service import FRAME, REFERENCE, SHIPPED, Listener, send_until
from tests.pool.test_preflight import CFG, good

POOL = tomllib.loads(profile_mod.resolve("pool").read_text())
SIM_TILT = float(profile_mod.load("sim").camera.tilt_deg)  # the camera's tilt the shipped model is served at
_SIM = profile_mod.load("sim").sim
SIM_CAM = Intrinsics(_SIM.camera_width, _SIM.camera_height, *_SIM.intrinsics())  # the simulator's camera
NARROW = ("narrower than the model's", "does not see")  # the plain fit's refusal, the rotated fit's


@pytest.fixture(scope="module")
def core() -> BevCore:
    return BevCore(BevModel(SHIPPED, threads=2), camera_tilt_deg=SIM_TILT)


def model_cam(core: BevCore) -> Intrinsics:
    assert core.model.info.camera is not None
    return core.model.info.camera


def jpeg(rgb: np.ndarray, stamp_ns: int = 1_800_000_000_000_000_000, quality: int = 95) -> CompressedImage:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    m = CompressedImage(frame_id="camera", format="jpeg", data=buf.tobytes())
    m.timestamp.FromNanoseconds(stamp_ns)
    return m


def scene() -> np.ndarray:
    return decode_jpeg(FRAME.read_bytes())  # 320x180, the model's camera


def assert_like_reference(fields: dict[str, np.ndarray]) -> None:
    """The model's answer on the same scene seen by another camera: the reference within JPEG noise."""
    ref = np.load(REFERENCE)
    for k in bev_grid.FIELDS:
        assert float(np.abs(fields[k] - ref[k]).mean()) < 0.01, k
        assert float(((fields[k] > 0.5) == (ref[k] > 0.5)).mean()) > 0.98, k


def test_pool_camera_frames_give_the_reference_bev(core: BevCore) -> None:
    pool = camera_fit.from_camera_config(profile_mod.load("pool").perception.camera)
    assert (pool.width, pool.height) == (640, 360)
    big = cv2.resize(scene(), (640, 360), interpolation=cv2.INTER_CUBIC)
    with pytest.raises(FrameError) as e:  # without the pool's intrinsics the frame is the wrong size
        core.process(jpeg(big))
    assert e.value.reason == "wrong_size"
    grid = core.process(jpeg(big), (pool,))
    assert grid.timestamp.ToNanoseconds() == 1_800_000_000_000_000_000
    assert_like_reference(bev_grid.from_foxglove(grid))


def test_blueos_full_hd_frames_give_the_reference_bev(core: BevCore) -> None:
    m = model_cam(core)
    hd = Intrinsics(1920, 1080, m.fx * 6, m.fy * 6, 960.0, 540.0)
    big = cv2.resize(scene(), (1920, 1080), interpolation=cv2.INTER_CUBIC)
    assert_like_reference(bev_grid.from_foxglove(core.process(jpeg(big), (hd,))))


def test_a_wider_camera_is_cropped_by_its_intrinsics() -> None:
    m = SIM_CAM
    img = scene()
    # the model's view in the middle of a wider frame (same focal length, 80 px more each side, noise around)
    wide = np.random.default_rng(0).integers(0, 256, (220, 480, 3), dtype=np.uint8)
    wide[20:200, 80:400] = img
    fit = CameraFit(Intrinsics(480, 220, m.fx, m.fy, 240.0, 110.0), m)
    assert np.array_equal(fit.apply(wide), img)
    # off-centre principal point: the crop follows it
    off = CameraFit(Intrinsics(480, 220, m.fx, m.fy, 240.0 - 30.0, 110.0 + 10.0), m)
    wide2 = np.zeros_like(wide)
    wide2[30:210, 50:370] = img
    assert np.array_equal(off.apply(wide2), img)


def test_the_simulator_camera_is_passed_through_bit_identical(core: BevCore) -> None:
    sim = profile_mod.load("sim").sim
    fx, fy, cx, cy = sim.intrinsics()
    cam = Intrinsics(sim.camera_width, sim.camera_height, fx, fy, cx, cy)
    if not core.rotated():  # a level-contract model (aquabev-v2-level) is the simulator's camera rotated
        assert cam == model_cam(core)
    msg = jpeg(scene())
    assert core.process(msg, (cam,)).data == core.process(msg).data
    img = scene()
    assert CameraFit(cam, cam).apply(img) is img  # no resample at all


def test_a_narrow_camera_is_refused_naming_the_side(core: BevCore) -> None:
    m = SIM_CAM
    narrow = Intrinsics(640, 360, 600.0, 600.0, 320.0, 180.0)  # 56° across: the model needs 80°
    with pytest.raises(CameraFitError, match=r"narrower than the model's 80\.0°.*short by left"):
        CameraFit(narrow, m)
    with pytest.raises(FrameError) as e:
        core.process(jpeg(np.zeros((360, 640, 3), np.uint8)), (narrow,))
    assert e.value.reason == "narrow_fov" and any(n in str(e.value) for n in NARROW)
    # a principal point far off centre leaves the model's right edge unseen
    with pytest.raises(CameraFitError, match="right"):
        CameraFit(Intrinsics(640, 360, 381.4, 381.4, 400.0, 180.0), m)
    # intrinsics rounded like the pool's (within a pixel of the model's edges) are accepted
    CameraFit(Intrinsics(640, 360, 381.4, 381.4, 320.0, 180.0), m)


def _profile(tmp_path: Path, data: dict[str, Any]) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(tomli_w.dumps(data))
    return p


def test_config_check_refuses_a_narrow_camera_naming_the_key(tmp_path: Path) -> None:
    ok = run_cli("config", "check", "pool")
    assert ok.returncode == 0, ok.stderr
    narrow = profile_mod.merge(POOL, {"perception": {"camera": {"fx": 600.0, "fy": 600.0}}})
    r = run_cli("config", "check", str(_profile(tmp_path, narrow)))
    assert r.returncode == 2, r.stderr
    assert "key perception.camera:" in r.stderr and any(n in r.stderr for n in NARROW)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    sim = tomllib.loads(profile_mod.resolve("sim").read_text())
    r = run_cli("config", "check", str(_profile(tmp_path, profile_mod.merge(sim, {"sim": {"camera_fx": 300.0}}))))
    assert r.returncode == 2 and "key sim.camera_fx:" in r.stderr, r.stderr
    gone = profile_mod.merge(POOL, {"perception": {"model": str(tmp_path / "absent.onnx")}})
    r = run_cli("config", "check", str(_profile(tmp_path, gone)))
    assert r.returncode == 2 and "key perception.model:" in r.stderr and "no such model file" in r.stderr


def test_preflight_names_the_camera_mismatch(tmp_path: Path) -> None:
    found, summary = model_camera.problems(profile_mod.load("pool"))
    assert found == [] and "perception.camera 640x360" in summary
    obs = good()
    obs.camera_problems, obs.camera_summary = [], summary
    assert evaluate(obs, CFG).ok
    narrow = profile_mod.load(_profile(tmp_path, profile_mod.merge(POOL, {"perception": {"camera": {"fx": 600.0}}})))
    found, _ = model_camera.problems(narrow)
    assert [p.key for p in found] == ["perception.camera"]
    obs.camera_problems = [f"{p.key}: {p.message}" for p in found]
    cl = evaluate(obs, CFG)
    assert cl.failed == ["camera fits model"]
    assert "perception.camera" in next(c for c in cl.checks if c.name == "camera fits model").measured


def test_the_service_serves_the_pool_camera(router: str, bus_client: Any, tmp_path: Path) -> None:
    """`python -m perception` with the pool's [perception] table: pool-sized frames give BEV output; a narrow
    calibration on the bus makes it refuse (counted, logged as an error) instead of guessing."""
    sim = tomllib.loads(profile_mod.resolve("sim").read_text())
    path = _profile(tmp_path, profile_mod.merge(sim, {"perception": POOL["perception"]}))
    bus = bus_client()
    lis = Listener(bus)
    proc = subprocess.Popen(
        [sys.executable, "-m", "perception", "--profile", str(path)],
        cwd=REPO, env=child_env(router), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        big = cv2.resize(scene(), (640, 360), interpolation=cv2.INTER_CUBIC)
        base = 1_800_000_000_000_000_000
        assert send_until(bus, lambda i: jpeg(big, base + i), lambda: lis.grids), "no perception/bev came back"
        assert_like_reference(bev_grid.from_foxglove(lis.grids[0]))
        from perception.camera import calibration
        from perception.config import CameraConfig

        bus.publish("camera/calibration", calibration(CameraConfig(fx=600.0, fy=600.0), base))
        late = base + 10_000

        def refused() -> bool:
            with lis.lock:
                c = lis.health[-1].counters if lis.health else {}
            return c.get("skipped_narrow_fov", 0) >= 1

        assert send_until(bus, lambda i: jpeg(big, late + i), refused, 30)
        after = base + 20_000
        for i in range(3):
            bus.publish("camera/image", jpeg(big, after + i))
            time.sleep(0.3)
        time.sleep(1.0)
        assert not {s for s in lis.stamps() if s >= after}  # refused once the narrow calibration is known
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "Traceback" not in out, out
    assert any(n in out for n in NARROW), out
