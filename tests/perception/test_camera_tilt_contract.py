"""The camera's tilt is part of the model's contract (docs/mission.md "Camera tilt: the contract"): a model
records the tilt it was trained at (`aquabev.camera_tilt_deg`; none: 0, today's models); a camera whose
`[camera].tilt_deg` differs by more than the tolerance is refused with one line by `aquabev config check`
(exit 2, naming the key), the pool preflight's camera check, and the perception service (model not loaded)."""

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


def _shipped_tilt() -> float:
    import onnx

    return camera_fit.model_tilt_deg({p.key: p.value for p in onnx.load(str(SHIPPED)).metadata_props})


SHIPPED_TILT = _shipped_tilt()  # 0 while the shipped models are level, 30 after the aquabev-v2 switch
OTHER_TILT = 0.0 if SHIPPED_TILT else 30.0  # a camera the shipped model must refuse


def tilted_model(tmp_path: Path, tilt: float) -> Path:
    """The shipped model with `aquabev.camera_tilt_deg` set to `tilt` (its weights unchanged)."""
    import onnx

    m = onnx.load(str(SHIPPED))
    keep = [p for p in m.metadata_props if p.key != camera_fit.TILT_KEY]  # level models have no key
    del m.metadata_props[:]
    m.metadata_props.extend(keep)
    m.metadata_props.append(onnx.StringStringEntryProto(key=camera_fit.TILT_KEY, value=f"{tilt:g}"))
    out = tmp_path / f"tilt{tilt:g}.onnx"
    onnx.save(m, str(out))
    return out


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
    ok = run_cli("config", "check", str(profile(tmp_path, SHIPPED_TILT)))
    assert ok.returncode == 0, ok.stderr  # the shipped model on a camera at its own tilt
    r = run_cli("config", "check", str(profile(tmp_path, OTHER_TILT)))
    assert r.returncode == 2, r.stderr
    assert "key camera.tilt_deg:" in r.stderr and f"differs from the {SHIPPED_TILT:g}°" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    m_other = tilted_model(tmp_path, OTHER_TILT)
    assert run_cli("config", "check", str(profile(tmp_path, OTHER_TILT, m_other))).returncode == 0  # the switch
    r = run_cli("config", "check", str(profile(tmp_path, SHIPPED_TILT, m_other)))
    assert r.returncode == 2 and "key camera.tilt_deg:" in r.stderr and f"differs from the {OTHER_TILT:g}°" in r.stderr


def test_the_preflight_camera_check_names_the_tilt(tmp_path: Path) -> None:
    found, _ = model_camera.problems(profile_mod.load(profile(tmp_path, OTHER_TILT)))
    assert [p.key for p in found] == ["camera.tilt_deg"] and "trained at" in found[0].message
    assert model_camera.problems(profile_mod.load(profile(tmp_path, SHIPPED_TILT)))[0] == []


def test_the_service_does_not_serve_a_model_of_another_tilt(router: str, bus_client: Any, tmp_path: Path) -> None:
    """`python -m perception` with [camera].tilt_deg at another tilt than the shipped model's (30 while it is
    level): state error, one log line naming both tilts, no grid."""
    bus = bus_client()
    lis = Listener(bus)
    proc = subprocess.Popen([sys.executable, "-m", "perception", "--profile", str(profile(tmp_path, OTHER_TILT))],
                            cwd=REPO, env=child_env(router), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        end = time.monotonic() + 60
        refused = None
        while time.monotonic() < end and refused is None:
            with lis.lock:
                refused = next((h for h in lis.health if h.state == "error"), None)
            time.sleep(0.2)
        assert refused is not None, "no health in state error"
        assert f"camera tilt {OTHER_TILT:g}°" in refused.last_error and "trained at" in refused.last_error
        assert not lis.grids
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "Traceback" not in out, out
    errors = [line for line in out.splitlines() if "ERROR" in line and f"camera tilt {OTHER_TILT:g}°" in line]
    assert len(errors) == 1, out  # logged once (not at every retry), one line
