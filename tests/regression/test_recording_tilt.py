"""The regression recording was made at the camera tilt the shipped model was trained at: the lockstep replay
feeds its frames straight to the model (no service, no profile check), so a recording at another tilt would
be compared silently. The tilt is in the profile the recorder attached (`[camera].tilt_deg`; recordings made
before the key: 0). After a tilt switch, re-record (tests/regression/make_recordings.py)."""

from __future__ import annotations

from pathlib import Path

import onnx
import pytest

from bus.mcap_read import recorded_profile
from perception import camera_fit
from tests.regression import lockstep

RECORDING = lockstep.REPO / "tests" / "data" / "regression" / "sim_l1.mcap"


def recording_tilt(path: Path) -> float:
    prof = recorded_profile(path)
    assert prof is not None, f"{path}: no profile attached"
    return float((prof.get("camera") or {}).get("tilt_deg", 0.0))


def model_tilt(path: Path) -> float:
    return camera_fit.model_tilt_deg({p.key: p.value for p in onnx.load(str(path)).metadata_props})


def test_the_recording_is_at_the_shipped_models_tilt() -> None:
    """At the model's tilt, or one the replay rotates onto its camera (a level-contract model: CameraFit)."""
    rec = recording_tilt(RECORDING)
    core = lockstep.Perception(camera_tilt_deg=rec).core
    model = core.model.info
    if model.camera is None:
        camera_fit.check_tilt(rec, model.tilt_deg, f"model {lockstep.MODEL.name} (re-record {RECORDING.name})")
    else:
        core.make_fit(camera_fit.described_camera(model.camera, rec, model.tilt_deg))


def test_the_check_refuses_a_recording_at_another_tilt() -> None:
    model = model_tilt(lockstep.MODEL)
    with pytest.raises(camera_fit.CameraFitError, match="camera tilt"):
        camera_fit.check_tilt(model + 30.0 if model < 50 else model - 30.0, model)
