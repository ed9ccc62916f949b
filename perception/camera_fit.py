"""The model–camera contract: a frame of any size and intrinsics → the model's input, by the intrinsics.

A model is trained on one pinhole camera (`aquabev.camera` in its metadata: size and fx, fy, cx, cy). Any
other camera serves it when its field of view covers the model's on all four sides: every pixel of the
model's input is then a ray this camera also sees, and `CameraFit.apply` resamples the frame onto the model's
pixel grid. That is an area-averaging downscale first when the camera has at least twice the model's
resolution (a 1920×1080 frame is not aliased), then one affine resample (crop, scale, principal point). A
camera identical to the model's is passed through untouched, so the simulator's frames stay bit-identical.

A camera narrower than the model on any side is refused: `CameraFitError` names the side and by how much.
A camera at another tilt than the model's (the profile's `[camera].tilt_deg`, the model's
`aquabev.camera_tilt_deg`) is served by rotating the model's rays into it (`rotation_maps`: a level-contract
model from a tilted camera, with exactly the input `aquabev dataset rectify` trained it on); it is refused
when more than MAX_OUTSIDE_SHARE of the model's view lies outside its frame.
Coordinates are continuous pixels, pixel i spanning [i, i+1] (a centred principal point is W/2, as the
simulator and the camera service write it). Lens distortion is not corrected (the model's camera has none).
"""

from __future__ import annotations

import json
import math
from typing import Any

import cv2
import numpy as np

from bus.camera_msgs import Intrinsics, IntrinsicsError

# Intrinsics are rounded calibration values (the pool profile's fx 381.4 is the model's 190.68 × 2 to four
# digits): a needed ray up to this many camera pixels outside the frame still counts as seen (edge pixels
# are repeated there).
TOLERANCE_PX = 1.0
IDENTITY_PX = 0.01  # an affine resample that moves no pixel by more than this is skipped


CameraFitError = IntrinsicsError  # a camera that cannot serve the model (or no camera); str() is the one-line reason


def from_mapping(d: dict[str, Any]) -> Intrinsics | None:
    """A model's `aquabev.camera` metadata; None when it gives no focal length (size-only contract)."""
    if not isinstance(d, dict) or not all(k in d for k in ("width", "height", "fx", "fy", "cx", "cy")):
        return None
    return Intrinsics(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]))


def from_calibration(msg: Any) -> Intrinsics:
    """A foxglove.CameraCalibration (K row-major 3×3)."""
    k = list(msg.K)
    if len(k) != 9:
        raise CameraFitError(f"camera/calibration: K has {len(k)} values, expected 9")
    return Intrinsics(int(msg.width), int(msg.height), float(k[0]), float(k[4]), float(k[2]), float(k[5]))


def from_camera_config(cfg: Any) -> Intrinsics:
    """The profile's `[perception.camera]` (perception/config.py CameraConfig)."""
    return Intrinsics(cfg.width, cfg.height, cfg.fx, cfg.fy, cfg.cx, cfg.cy)


def needed(camera: Intrinsics, model: Intrinsics) -> tuple[float, float, float, float]:
    """The camera-frame rectangle (u0, u1, v0, v1) that the model's edge rays land on."""
    sx, sy = camera.fx / model.fx, camera.fy / model.fy
    return (
        camera.cx - sx * model.cx,
        camera.cx + sx * (model.width - model.cx),
        camera.cy - sy * model.cy,
        camera.cy + sy * (model.height - model.cy),
    )


def shortfall(camera: Intrinsics, model: Intrinsics) -> dict[str, float]:
    """Per side, how many camera pixels of the model's view lie outside the frame (<= 0: covered)."""
    u0, u1, v0, v1 = needed(camera, model)
    return {"left": -u0, "right": u1 - camera.width, "top": -v0, "bottom": v1 - camera.height}


def check(camera: Intrinsics, model: Intrinsics) -> None:
    """CameraFitError when the camera's field of view does not cover the model's (within TOLERANCE_PX)."""
    short = {side: px for side, px in shortfall(camera, model).items() if px > TOLERANCE_PX}
    if short:
        (ch, cv), (mh, mv) = camera.fov_deg(), model.fov_deg()
        sides = ", ".join(f"{side} {px:.1f} px" for side, px in short.items())
        raise CameraFitError(
            f"camera {camera.describe()} sees {ch:.1f}°x{cv:.1f}°, narrower than the model's {mh:.1f}°x{mv:.1f}° "
            f"({model.describe()}): short by {sides}"
        )


class CameraFit:
    """The resampling of one camera's frames onto one model's input (checked at construction).

    `camera_tilt_deg` and `model_tilt_deg` are downward pitches (the profile's `[camera].tilt_deg`, the model's
    `aquabev.camera_tilt_deg`). Equal, the fit is the affine one above. Different, each model pixel's ray is
    turned about the camera's x axis by their difference into the camera and sampled there (`rotation_maps`,
    cv2.remap, bilinear, edges repeated), after the same area pre-downscale; a fit whose model rays fall
    outside the camera's frame for more than MAX_OUTSIDE_SHARE of the model's pixels is refused (`check_rotated`)."""

    def __init__(
        self, camera: Intrinsics, model: Intrinsics, camera_tilt_deg: float = 0.0, model_tilt_deg: float = 0.0
    ):
        self.camera, self.model = camera, model
        self.camera_tilt_deg, self.model_tilt_deg = float(camera_tilt_deg), float(model_tilt_deg)
        self.rotation_deg = self.camera_tilt_deg - self.model_tilt_deg
        self.maps: tuple[np.ndarray, np.ndarray] | None = None
        check_fit(camera, model, self.camera_tilt_deg, self.model_tilt_deg)
        self.identity = camera == model and not self.rotation_deg
        sx, sy = camera.fx / model.fx, camera.fy / model.fy
        k = int(min(sx, sy)) if min(sx, sy) >= 2 else 1
        self.pre_size = (max(1, round(camera.width / k)), max(1, round(camera.height / k)))
        rw, rh = self.pre_size[0] / camera.width, self.pre_size[1] / camera.height
        if self.rotation_deg:
            pre = (
                camera
                if k == 1
                else Intrinsics(
                    self.pre_size[0], self.pre_size[1], camera.fx * rw, camera.fy * rh, camera.cx * rw, camera.cy * rh
                )
            )
            self.maps = rotation_maps(pre, model, self.rotation_deg)
            self.warp = True
            return
        fx, fy, cx, cy = camera.fx * rw, camera.fy * rh, camera.cx * rw, camera.cy * rh
        ax, ay = fx / model.fx, fy / model.fy
        # model pixel index j (centre j + 0.5) → its ray → pre-scaled pixel index: cx + ax (j + 0.5 - mcx) - 0.5
        self.matrix = np.array(
            [[ax, 0.0, cx - 0.5 + ax * (0.5 - model.cx)], [0.0, ay, cy - 0.5 + ay * (0.5 - model.cy)]], np.float64
        )
        moved = max(
            abs(self.matrix[0, 2]) + abs(ax - 1) * model.width,
            abs(self.matrix[1, 2]) + abs(ay - 1) * model.height,
        )
        self.warp = not (self.pre_size == (model.width, model.height) and moved <= IDENTITY_PX)

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        """An (H, W, 3) frame of the camera → an (h, w, 3) frame of the model's camera."""
        if self.identity:
            return rgb
        img = rgb
        if self.pre_size != (self.camera.width, self.camera.height):
            img = cv2.resize(img, self.pre_size, interpolation=cv2.INTER_AREA)
        if self.maps is not None:
            return remap(img, self.maps)
        if not self.warp:
            return img
        return cv2.warpAffine(
            img,
            self.matrix,
            (self.model.width, self.model.height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )


# --- a camera of another tilt: the rotation ---------------------------------------------------------------
# The network ties image columns to azimuth bins, which holds only for a level camera (docs/perception.md,
# "aquabev-v2"); a model trained on a tilted camera's frames resampled onto a level virtual camera
# (`level_camera`, `aquabev dataset rectify`) is served from the tilted camera by the same resample, so its
# input is bit-identical to its training set's frames. The rays of the level camera's upper corners lie just
# outside a tilted camera's frame (0.7 % of the pixels at 30°; their edge pixels are repeated): a fit is
# refused only when more of the model's pixels than MAX_OUTSIDE_SHARE are not seen.
MAX_OUTSIDE_SHARE = 0.02


def _rays_in(camera: Intrinsics, model: Intrinsics, rotation_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, ahead): where each model pixel centre's ray lands in the camera, continuous pixels (pixel i spans
    [i, i+1]), and whether it is in front of the camera. `rotation_deg`: the camera's downward tilt minus
    the model's; the ray is turned about the x axis (x right, y down, z forward)."""
    th = math.radians(rotation_deg)
    u, v = np.meshgrid(np.arange(model.width) + 0.5, np.arange(model.height) + 0.5)
    x, y = (u - model.cx) / model.fx, (v - model.cy) / model.fy  # the model camera's ray (z = 1)
    yc, zc = y * math.cos(th) - math.sin(th), y * math.sin(th) + math.cos(th)  # in the camera
    ahead = zc > 1e-9
    zs = np.where(ahead, zc, 1.0)
    return camera.cx + camera.fx * x / zs, camera.cy + camera.fy * yc / zs, ahead


def rotation_maps(camera: Intrinsics, model: Intrinsics, rotation_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap's (map_u, map_v), float32 camera pixel indices, of each model pixel: the one resample of a
    camera tilted `rotation_deg` further down than the model, shared by the runtime (CameraFit) and the
    datasets (`aquabev dataset rectify`)."""
    uc, vc, ahead = _rays_in(camera, model, rotation_deg)
    mu = np.where(ahead, uc - 0.5, -1.0).astype(np.float32)
    mv = np.where(ahead, vc - 0.5, -1.0).astype(np.float32)
    return mu, mv


def remap(img: np.ndarray, maps: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The resample of `rotation_maps`: bilinear, rays outside the frame take its edge pixels."""
    return cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def outside_share(
    camera: Intrinsics, model: Intrinsics, rotation_deg: float, tolerance_px: float = TOLERANCE_PX
) -> float:
    """The share of the model's pixels whose rays land more than `tolerance_px` outside the camera's frame."""
    uc, vc, ahead = _rays_in(camera, model, rotation_deg)
    t = tolerance_px
    inside = ahead & (uc >= -t) & (uc <= camera.width + t) & (vc >= -t) & (vc <= camera.height + t)
    return float(1.0 - inside.mean())


def check_rotated(camera: Intrinsics, model: Intrinsics, camera_tilt_deg: float, model_tilt_deg: float) -> None:
    """CameraFitError (one line) when the camera, tilted `camera_tilt_deg`, does not see enough of the model's
    rays (trained at `model_tilt_deg`): more than MAX_OUTSIDE_SHARE of them outside its frame."""
    share = outside_share(camera, model, camera_tilt_deg - model_tilt_deg)
    if share > MAX_OUTSIDE_SHARE:
        raise CameraFitError(
            f"camera {camera.describe()} at tilt {camera_tilt_deg:g}° ([camera].tilt_deg) does not see "
            f"{share * 100:.1f} % of the view of the model trained at {model_tilt_deg:g}° ({model.describe()}; "
            f"at most {MAX_OUTSIDE_SHARE * 100:g} %): set [camera].tilt_deg to {model_tilt_deg:g}, give a wider "
            f"camera, or serve a model trained for this camera (a level-contract one: `aquabev dataset rectify`)"
        )


def check_fit(camera: Intrinsics, model: Intrinsics, camera_tilt_deg: float = 0.0, model_tilt_deg: float = 0.0) -> None:
    """CameraFit's verdict without its tables: `check` at equal tilts, `check_rotated` at different ones."""
    if camera_tilt_deg != model_tilt_deg:
        check_rotated(camera, model, camera_tilt_deg, model_tilt_deg)
    else:
        check(camera, model)


def level_camera(camera: Intrinsics, tilt_deg: float) -> Intrinsics:
    """The level virtual camera of a camera pitched `tilt_deg` down: its size and focal length, its principal
    point raised by fy·tan(tilt), so every image column is a vertical plane (the aquabev-v2-level sets)."""
    cy = camera.cy - camera.fy * math.tan(math.radians(tilt_deg))
    return Intrinsics(camera.width, camera.height, camera.fx, camera.fy, camera.cx, cy)


def described_camera(model: Intrinsics, camera_tilt_deg: float, model_tilt_deg: float) -> Intrinsics:
    """The camera a frame of the model's size is taken as when no intrinsics describe it: the model's own at
    its tilt; at another tilt the simulator's (the model's size and focal length, principal point centred)."""
    if camera_tilt_deg == model_tilt_deg:
        return model
    return Intrinsics(model.width, model.height, model.fx, model.fy, model.width / 2, model.height / 2)


# --- the camera's tilt: part of the model's contract --------------------------------------------------------
# A model is trained at one downward camera tilt (`aquabev.camera_tilt_deg` in its metadata, written by
# perception/training/export.py from the dataset's manifest; a model without it was trained level: 0). The
# BEV is about the seabed, so a model sees another image of the same cells at another tilt: a camera whose
# tilt (the profile's `[camera].tilt_deg`) differs from the model's is served through the rotation above
# (CameraFit), refused when it does not see the model's view. `check_tilt` stays for what cannot be rotated
# (the depth net, which reads raw tilted frames; a recording's tilt against its model's).
TILT_KEY = "aquabev.camera_tilt_deg"
TILT_TOLERANCE_DEG = 2.0


def model_tilt_deg(props: dict[str, str]) -> float:
    """The tilt a model was trained at, from its `aquabev.*` metadata: `aquabev.camera_tilt_deg`, else the
    `tilt_deg` of `aquabev.camera`, else 0 (today's models). CameraFitError on a value that is no angle."""
    raw: Any = props.get(TILT_KEY)
    if raw is None:
        try:
            raw = json.loads(props.get("aquabev.camera", "{}") or "{}").get("tilt_deg", 0.0)
        except (ValueError, AttributeError):
            raw = 0.0
    try:
        tilt = float(raw)
    except (TypeError, ValueError):
        raise CameraFitError(f"metadata {TILT_KEY}: {raw!r} is not an angle in degrees") from None
    if not math.isfinite(tilt) or not -90.0 < tilt < 90.0:
        raise CameraFitError(f"metadata {TILT_KEY}: {raw!r} is not an angle within ±90°")
    return tilt


def check_tilt(camera_tilt_deg: float, model_tilt: float, model_name: str = "the model") -> None:
    """CameraFitError (one line) when the camera's tilt differs from the model's by more than the tolerance."""
    if abs(camera_tilt_deg - model_tilt) > TILT_TOLERANCE_DEG:
        raise CameraFitError(
            f"camera tilt {camera_tilt_deg:g}° ([camera].tilt_deg) differs from the {model_tilt:g}° {model_name} was "
            f"trained at ({TILT_KEY}) by more than {TILT_TOLERANCE_DEG:g}°: set [camera].tilt_deg to "
            f"{model_tilt:g} or serve a model trained at {camera_tilt_deg:g}°"
        )
