"""The camera messages, built in one place for every producer: `camera/image` (`foxglove.CompressedImage`,
JPEG) and `camera/calibration` (`foxglove.CameraCalibration`, latched).

The live camera (perception/camera.py) and the simulator (sim_shim/service.py) both publish through these two
functions, so a consumer cannot tell the two apart by their fields: frame id `camera` (the optical frame of
bus/frames.py: x right, y down, z forward), format `jpeg`, the image at the calibration's size, K/R/P row-major
for an undistorted-rectified pinhole (R identity, P = [K | 0]), distortion in `distortion_model`'s order. The
stamp is the caller's: the frame's capture time on the process's bus clock (docs/DESIGN.md, Time), never the
time it is published.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

FRAME_ID = "camera"
FORMAT = "jpeg"


class IntrinsicsError(ValueError):
    """Intrinsics that no camera has, or (perception/camera_fit.py `CameraFitError`, the same class) a camera
    that cannot serve a model; str() is the one-line reason."""


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera at the size its frames are published at (pixels): the one type for the camera
    messages and for perception/camera_fit.py. A non-positive size or focal length, or a value that is not
    finite, is an `IntrinsicsError`."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    frame_id: str = FRAME_ID

    def __post_init__(self) -> None:
        vals = (self.fx, self.fy, self.cx, self.cy)
        if self.width <= 0 or self.height <= 0 or not all(math.isfinite(v) for v in vals):
            raise IntrinsicsError(f"intrinsics {self.describe()}: size must be positive and values finite")
        if self.fx <= 0 or self.fy <= 0:
            raise IntrinsicsError(f"intrinsics {self.describe()}: fx and fy must be positive")

    def fov_deg(self) -> tuple[float, float]:
        """(horizontal, vertical) field of view in degrees, principal point anywhere."""
        h = math.atan(self.cx / self.fx) + math.atan((self.width - self.cx) / self.fx)
        v = math.atan(self.cy / self.fy) + math.atan((self.height - self.cy) / self.fy)
        return math.degrees(h), math.degrees(v)

    def describe(self) -> str:
        return f"{self.width}x{self.height} fx {self.fx:g} fy {self.fy:g} cx {self.cx:g} cy {self.cy:g}"


def calibration(intr: Intrinsics, stamp_ns: int) -> CameraCalibration:
    """The camera/calibration message of `intr`."""
    fx, fy, cx, cy = float(intr.fx), float(intr.fy), float(intr.cx), float(intr.cy)
    msg = CameraCalibration(
        frame_id=intr.frame_id,
        width=intr.width,
        height=intr.height,
        distortion_model=intr.distortion_model,
        D=[float(d) for d in intr.distortion],
        K=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )
    msg.timestamp.FromNanoseconds(stamp_ns)
    return msg


def jpeg(pixels: np.ndarray, quality: int, order: Literal["bgr", "rgb"] = "bgr") -> bytes:
    """An 8-bit 3-channel image (`order`: OpenCV's BGR or a renderer's RGB) → JPEG bytes."""
    bgr = pixels[..., ::-1] if order == "rgb" else pixels
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def image(
    pixels: np.ndarray, stamp_ns: int, intr: Intrinsics, quality: int, order: Literal["bgr", "rgb"] = "bgr"
) -> CompressedImage:
    """The camera/image message of a frame, resized (area) to the calibration's size when it is not at it."""
    if pixels.shape[:2] != (intr.height, intr.width):
        pixels = cv2.resize(pixels, (intr.width, intr.height), interpolation=cv2.INTER_AREA)
    msg = CompressedImage(frame_id=intr.frame_id, format=FORMAT, data=jpeg(pixels, quality, order))
    msg.timestamp.FromNanoseconds(stamp_ns)
    return msg
