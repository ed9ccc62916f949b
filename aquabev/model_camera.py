"""The profile's cameras against the model's metadata, for `aquabev config check` and the pool preflight.

A profile whose perception runs a model front end (`aquabev-nav`, `aquabev`) must give that model frames
it can use: `[perception.camera]` (what `python -m perception.camera` publishes, and perception's intrinsics
for frames of its size) and, when the profile runs the simulator, the simulator's camera (`[sim]
camera_width`, `camera_height`, `camera_fx`, `camera_fy`). Each must cover the model's field of view
(perception/camera_fit.py), at the camera's `[camera].tilt_deg` rotated onto the tilt the model was
trained at (a level-contract model from a tilted camera). The depth front ends take any calibrated camera
and are not checked here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from perception import camera_fit
from perception.camera_fit import CameraFitError, Intrinsics

MODEL_FRONTENDS = ("aquabev-nav", "aquabev")


@dataclass
class CameraProblem:
    key: str  # the profile key to change: perception.camera, sim.camera_fx, perception.model ...
    message: str


def cameras_of(prof: Any) -> list[tuple[str, Intrinsics]]:
    """(profile key, intrinsics) of every camera in the profile that feeds perception."""
    out: list[tuple[str, Intrinsics]] = []
    if prof.perception is not None:
        out.append(("perception.camera", camera_fit.from_camera_config(prof.perception.camera)))
    runs_sim = any(p.enabled and p.module == "sim_shim" for p in prof.processes)
    if prof.sim is not None and runs_sim and not prof.sim.truth_bev:
        fx, fy, cx, cy = prof.sim.intrinsics()
        out.append(("sim", Intrinsics(prof.sim.camera_width, prof.sim.camera_height, fx, fy, cx, cy)))
    return out


def _sim_key(sim: Any, short: dict[str, float]) -> str:
    """The [sim] key that sets the short side: an explicit focal length, else the image size."""
    if {"left", "right"} & short.keys():
        return "sim.camera_fx" if sim.camera_fx is not None else "sim.camera_width"
    if sim.camera_fy is not None:
        return "sim.camera_fy"
    return "sim.camera_fx" if sim.camera_fx is not None else "sim.camera_height"


def _rotated_key(prof: Any, key: str, model: Intrinsics, tilt: float, model_tilt: float) -> str:
    """The profile key to change for a camera whose rotated view does not cover the model's."""
    try:
        camera_fit.check_rotated(camera_fit.described_camera(model, tilt, model_tilt), model, tilt, model_tilt)
    except CameraFitError:
        return "camera.tilt_deg"
    if key != "sim":
        return key
    return "sim.camera_fx" if prof.sim.camera_fx is not None else "sim.camera_width"


def model_key(prof: Any) -> str:
    return "perception.base_model" if prof.perception.frontend == "aquabev" else "perception.model"


def problems(prof: Any) -> tuple[list[CameraProblem], str]:
    """Every camera of the profile that cannot serve its model, and a one-line summary of what was checked
    ("" when the profile runs no model front end)."""
    from perception.bev import BevModel, ModelError

    if prof.perception is None or prof.perception.frontend not in MODEL_FRONTENDS:
        return [], ""
    key = model_key(prof)
    try:
        served = BevModel(prof.perception.model_path(), threads=1)
    except ModelError as e:
        return [CameraProblem(key, str(e))], ""
    model = served.info.camera
    # the camera's tilt ([camera].tilt_deg) against the model's: at another tilt the frames are rotated onto the
    # model's camera, and each camera's rotated view must cover the model's (the service's and core's verdict)
    tilt = float(getattr(getattr(prof, "camera", None), "tilt_deg", 0.0))
    name = prof.perception.model_path().name
    try:
        cams = cameras_of(prof)
    except CameraFitError as e:
        return [CameraProblem("perception.camera", str(e))], ""
    if model is None:  # a size-only contract: frames must be the model's size
        if tilt != served.info.tilt_deg:
            return [
                CameraProblem(
                    "camera.tilt_deg",
                    f"camera tilt {tilt:g}° differs from the "
                    f"{served.info.tilt_deg:g}° model {name} was trained at and the model gives no "
                    f"intrinsics (aquabev.camera) to rotate onto",
                )
            ], ""
        return [], "model gives no intrinsics: frames must be its input size"
    out = []
    for k, cam in cams:
        try:
            camera_fit.check_fit(cam, model, tilt, served.info.tilt_deg)
        except CameraFitError as e:
            if tilt != served.info.tilt_deg:
                # the tilt's fault when even the simulator's camera of the model's size and focal length fails
                # there; else this camera's intrinsics' (as at equal tilts)
                k = _rotated_key(prof, k, model, tilt, served.info.tilt_deg)
                out.append(CameraProblem(k, f"model {name}: {e}"))
                continue
            if k == "sim":
                short = {s: px for s, px in camera_fit.shortfall(cam, model).items() if px > camera_fit.TOLERANCE_PX}
                k = _sim_key(prof.sim, short)
            out.append(CameraProblem(k, str(e)))
    h, v = model.fov_deg()
    names = ", ".join(f"{'sim camera' if k == 'sim' else k} {c.width}x{c.height}" for k, c in cams)
    summary = f"{names} against the model's {model.width}x{model.height}, {h:.1f}°x{v:.1f}°"
    if tilt != served.info.tilt_deg:
        summary += f", rotated from tilt {tilt:g}° to the model's {served.info.tilt_deg:g}°"
    return out, summary
