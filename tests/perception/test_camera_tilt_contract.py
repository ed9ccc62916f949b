"""The camera's tilt is part of the model's contract (docs/mission.md "Camera tilt: the contract"): a model
records the tilt it was trained at (`aquabev.camera_tilt_deg`; none: 0, today's models); a camera at another
`[camera].tilt_deg` is rotated onto the model's camera (perception/camera_fit.py), and refused with one line when
its rotated view does not cover the model's (the shipped v1 model's upper rows look above where a camera 30°
down sees) by `aquabev config check` (exit 2, naming the key), the pool preflight's camera check, and the
perception service (model not loaded). Level-contract models: tests/perception/test_camera_fit_tilt.py."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from aquabev import model_camera
from aquabev import stack as profile_mod
from perception import camera_fit
from perception.camera_fit import CameraFitError
from tests.conftest import REPO, child_env, run_cli, stop_process
from tests.perception.test_service import SHIPPED, Listener

SIM = tomllib.loads(profile_mod.resolve("sim").read_text())


# Models of known geometry, whatever ships (the v1 models, or level-contract ones after the aquabev-v2 switch):
# the shipped weights with the simulator's camera (320x180, centred, as aquabev-v1 and aquabev-v2 were rendered)
# and a trained-at tilt. Level-contract models: tests/perception/test_camera_fit_tilt.py.
LEVEL, TILTED = 0.0, 30.0


def with_camera(out: Path, cam: dict[str, Any], tilt: float) -> Path:
    """The shipped model's weights with `aquabev.camera` = cam and `aquabev.camera_tilt_deg` = tilt, at out:
    a model of known geometry, whatever ships."""
    import json

    import onnx

    m = onnx.load(str(SHIPPED))
    keep = [p for p in m.metadata_props if p.key not in (camera_fit.TILT_KEY, "aquabev.camera")]
    del m.metadata_props[:]
    m.metadata_props.extend(keep)
    m.metadata_props.append(onnx.StringStringEntryProto(key="aquabev.camera", value=json.dumps(cam)))
    m.metadata_props.append(onnx.StringStringEntryProto(key=camera_fit.TILT_KEY, value=f"{tilt:g}"))
    onnx.save(m, str(out))
    return out


def tilted_model(tmp_path: Path, tilt: float) -> Path:
    """A model trained on the simulator's camera's raw frames at `tilt`."""
    from sim_shim.config import SimConfig

    fx, fy, cx, cy = SimConfig(world="pool").intrinsics()
    cam = {"width": 320, "height": 180, "fx": fx, "fy": fy, "cx": cx, "cy": cy, "tilt_deg": tilt}
    return with_camera(tmp_path / f"tilt{tilt:g}.onnx", cam, tilt)


def profile(tmp_path: Path, tilt: float, model: Path | None = None) -> Path:
    over: dict[str, Any] = {"camera": {"tilt_deg": tilt}}
    if model is not None:
        over["perception"] = {"model": str(model)}
    p = tmp_path / f"p{tilt:g}_{model.stem if model else 'shipped'}.toml"
    p.write_text(tomli_w.dumps(profile_mod.merge(SIM, over)))
    return p


def test_a_model_without_the_key_was_trained_level_and_the_check_has_a_tolerance() -> None:
    assert camera_fit.model_tilt_deg({}) == 0.0
    assert camera_fit.model_tilt_deg({"aquabev.camera": '{"width": 320, "tilt_deg": 30}'}) == 30.0
    assert camera_fit.model_tilt_deg({camera_fit.TILT_KEY: "29.5"}) == 29.5
    with pytest.raises(CameraFitError, match="not an angle"):
        camera_fit.model_tilt_deg({camera_fit.TILT_KEY: "steep"})
    camera_fit.check_tilt(0.0, 0.0)
    camera_fit.check_tilt(30.0, 29.0)  # within the tolerance
    with pytest.raises(CameraFitError) as e:
        camera_fit.check_tilt(30.0, 0.0, "model m.onnx")
    assert "camera tilt 30°" in str(e.value) and "0° model m.onnx" in str(e.value) and "\n" not in str(e.value)


def test_config_check_refuses_a_model_trained_at_another_tilt(tmp_path: Path) -> None:
    level, tilted = tilted_model(tmp_path, LEVEL), tilted_model(tmp_path, TILTED)
    ok = run_cli("config", "check", str(profile(tmp_path, LEVEL, level)))
    assert ok.returncode == 0, ok.stderr  # a level model on a level camera
    r = run_cli("config", "check", str(profile(tmp_path, TILTED, level)))
    assert r.returncode == 2, r.stderr  # its upper rows look above where a camera 30° down sees
    assert "key camera.tilt_deg:" in r.stderr and "trained at 0°" in r.stderr
    assert "at tilt 30°" in r.stderr and "does not see" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert run_cli("config", "check", str(profile(tmp_path, TILTED, tilted))).returncode == 0  # the switch
    r = run_cli("config", "check", str(profile(tmp_path, LEVEL, tilted)))
    assert r.returncode == 2 and "key camera.tilt_deg:" in r.stderr and "trained at 30°" in r.stderr


def test_the_preflight_camera_check_names_the_tilt(tmp_path: Path) -> None:
    level = tilted_model(tmp_path, LEVEL)
    found, _ = model_camera.problems(profile_mod.load(profile(tmp_path, TILTED, level)))
    assert found and {p.key for p in found} == {"camera.tilt_deg"} and "trained at" in found[0].message
    assert model_camera.problems(profile_mod.load(profile(tmp_path, LEVEL, level)))[0] == []


def test_the_service_does_not_serve_a_model_of_another_tilt(router: str, bus_client: Any, tmp_path: Path) -> None:
    """`python -m perception` with [camera].tilt_deg 30 and a model trained level on the simulator's camera:
    state error, one log line naming both tilts, no grid."""
    bus = bus_client()
    lis = Listener(bus)
    path = profile(tmp_path, TILTED, tilted_model(tmp_path, LEVEL))
    proc = subprocess.Popen(
        [sys.executable, "-m", "perception", "--profile", str(path)],
        cwd=REPO,
        env=child_env(router),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        end = time.monotonic() + 60
        refused = None
        while time.monotonic() < end and refused is None:
            with lis.lock:
                refused = next((h for h in lis.health if h.state == "error"), None)
            time.sleep(0.2)
        assert refused is not None, "no health in state error"
        assert "at tilt 30°" in refused.last_error and "trained at 0°" in refused.last_error
        assert not lis.grids
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "Traceback" not in out, out
    errors = [line for line in out.splitlines() if "ERROR" in line and "at tilt 30°" in line]
    assert len(errors) == 1, out  # logged once (not at every retry), one line
