"""The inference core: JPEG camera frame → BEV fields as a foxglove.Grid, with onnxruntime (no torch).

`BevModel` opens an exported AquaBEV-Nav model (perception/training/export.py's contract) and checks it:
the grid in its metadata must be `bus/bev_grid.py`'s, the fields and the uint8 HWC input must be there.
`BevCore.process` decodes, fits the frame to the model's camera (perception/camera_fit.py: any frame whose
intrinsics cover the model's field of view; a camera at another tilt than the model's is rotated onto it),
infers, and returns the Grid stamped with the image's time.
Bad frames raise FrameError (with a `reason` the service counts); bad models raise ModelError.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bus import bev_grid
from bus.bev_grid import DEFAULT_GRID, BevGrid
from perception import camera_fit, jpeg_header
from perception.camera_fit import CameraFit, CameraFitError, Intrinsics

BUS_FIELDS = bev_grid.FIELDS  # structure, target, observability: what goes on perception/bev
CONTRACT_VERSION = "1"


class ModelError(Exception):
    """A model file that cannot be used; str() names the file and the problem."""


class FrameError(Exception):
    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason  # counter name: corrupt_jpeg, wrong_size, wrong_format, narrow_fov


@dataclass(frozen=True)
class ModelInfo:
    grid: BevGrid
    fields: list[str]
    input_hw: tuple[int, int]
    net_hw: tuple[int, int]
    arm: str
    data_digest: str
    config_digest: str
    camera: Intrinsics | None = None  # the training camera (aquabev.camera); None: only its size is known
    tilt_deg: float = 0.0  # the camera tilt it was trained at (aquabev.camera_tilt_deg; 0: a level camera)


def _meta(props: dict[str, str], key: str, path: Path) -> Any:
    if key not in props:
        raise ModelError(f"{path}: metadata {key!r} missing (not exported by `aquabev export`?)")
    try:
        return json.loads(props[key])
    except json.JSONDecodeError:
        raise ModelError(f"{path}: metadata {key!r} is not JSON") from None


def sigmoid(x: np.ndarray) -> np.ndarray:
    return (0.5 * (1.0 + np.tanh(0.5 * x))).astype(np.float32)


class BevModel:
    """An onnxruntime session on an exported model, checked against the bus's grid."""

    def __init__(
        self,
        path: str | Path,
        threads: int = 2,
        grid: BevGrid = DEFAULT_GRID,
        configure: Callable[[Any], None] | None = None,
    ):
        """`configure`, when given, is called with the onnxruntime SessionOptions before the session is
        made (graph optimisation level, execution mode, session config entries): the regression suite
        uses it to move the float results the way another CPU would."""
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise ModelError(f"{self.path}: no such model file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy-waiting between frames
        opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
        if configure is not None:
            configure(opts)
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ModelError(f"{self.path}: not a valid ONNX model: {first}") from None
        props = dict(self.session.get_modelmeta().custom_metadata_map)
        version = props.get("aquabev.version")
        if version != CONTRACT_VERSION:
            raise ModelError(f"{self.path}: contract version {version!r}, expected {CONTRACT_VERSION!r}")
        try:
            mgrid = BevGrid(**_meta(props, "aquabev.grid", self.path))
        except TypeError as e:
            raise ModelError(f"{self.path}: metadata aquabev.grid: {e}") from None
        if mgrid != grid:
            raise ModelError(f"{self.path}: model grid {mgrid} differs from the bus grid {grid} (bus/bev_grid.py)")
        fields = _meta(props, "aquabev.fields", self.path)
        missing = [f for f in BUS_FIELDS if f not in fields]
        if missing:
            raise ModelError(f"{self.path}: model lacks fields {missing}")
        inp, net = _meta(props, "aquabev.input", self.path), _meta(props, "aquabev.net_input", self.path)
        ins = self.session.get_inputs()
        if len(ins) != 1 or ins[0].type != "tensor(uint8)" or list(ins[0].shape) != [inp["height"], inp["width"], 3]:
            raise ModelError(f"{self.path}: input {[(i.name, i.type, i.shape) for i in ins]} is not uint8 (H, W, 3)")
        outs = [o.name for o in self.session.get_outputs()]
        if any(f not in outs for f in fields):
            raise ModelError(f"{self.path}: outputs {outs} do not match metadata fields {fields}")
        self.input_name = ins[0].name
        try:
            cam_meta = _meta(props, "aquabev.camera", self.path) if "aquabev.camera" in props else {}
            camera = camera_fit.from_mapping(cam_meta)
        except (CameraFitError, TypeError, ValueError) as e:
            raise ModelError(f"{self.path}: metadata aquabev.camera: {e}") from None
        if camera is not None and (camera.height, camera.width) != (inp["height"], inp["width"]):
            raise ModelError(f"{self.path}: metadata aquabev.camera {camera.describe()} is not the input size")
        try:
            tilt = camera_fit.model_tilt_deg(props)
        except CameraFitError as e:
            raise ModelError(f"{self.path}: {e}") from None
        self.info = ModelInfo(
            grid=mgrid,
            fields=list(fields),
            input_hw=(inp["height"], inp["width"]),
            net_hw=(net["height"], net["width"]),
            arm=props.get("aquabev.arm", ""),
            data_digest=props.get("aquabev.data_digest", ""),
            config_digest=props.get("aquabev.config_digest", ""),
            camera=camera,
            tilt_deg=tilt,
        )

    def logits(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        if rgb.shape != (*self.info.input_hw, 3) or rgb.dtype != np.uint8:
            raise FrameError(
                "wrong_size",
                f"frame {rgb.shape} {rgb.dtype}, the model takes uint8 "
                f"{self.info.input_hw[1]}x{self.info.input_hw[0]} RGB",
            )
        out = self.session.run(self.info.fields, {self.input_name: np.ascontiguousarray(rgb)})
        return dict(zip(self.info.fields, out, strict=True))

    def probs(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        return {k: sigmoid(v) for k, v in self.logits(rgb).items()}


def decode_jpeg(data: bytes) -> np.ndarray:
    """JPEG bytes → RGB uint8 (H, W, 3); FrameError('corrupt_jpeg') if it does not decode, 'too_large' if
    its header declares more than the largest camera frame (checked before decoding: perception/jpeg_header.py)."""
    size = jpeg_header.declared_size(data)
    if size is not None and jpeg_header.too_large(size):
        raise FrameError("too_large", f"JPEG declares {size[0]}x{size[1]}, more than the largest camera frame "
                                      f"{jpeg_header.MAX_WIDTH}x{jpeg_header.MAX_HEIGHT}")
    if data and size is None:
        raise FrameError("corrupt_jpeg", f"image of {len(data)} bytes has no JPEG frame header (SOI ... SOF)")
    buf = np.frombuffer(data, dtype=np.uint8)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    except cv2.error:  # OpenCV refuses some headers by raising, not by returning None
        img = None
    if img is None:
        raise FrameError("corrupt_jpeg", f"image of {len(data)} bytes does not decode as JPEG")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def stamp_of(msg: Any) -> int:
    return int(msg.timestamp.seconds) * 1_000_000_000 + int(msg.timestamp.nanos)


class BevCore:
    """foxglove.CompressedImage → foxglove.Grid (perception/bev), pure: time comes from the image."""

    def __init__(self, model: BevModel, camera_tilt_deg: float = 0.0):
        """`camera_tilt_deg`: the camera's downward tilt (the profile's `[camera].tilt_deg`); at another tilt
        than the model's, frames are rotated onto the model's camera (perception/camera_fit.py)."""
        self.model = model
        self.camera_tilt_deg = float(camera_tilt_deg)
        self._fits: dict[Intrinsics, CameraFit] = {}

    def rotated(self) -> bool:
        """Whether the camera's tilt differs from the model's (frames are rotated, not only scaled)."""
        return self.model.info.camera is not None and self.camera_tilt_deg != self.model.info.tilt_deg

    def make_fit(self, cam: Intrinsics) -> CameraFit:
        """The fit of `cam` at this core's tilt onto the model (CameraFitError when it cannot serve it)."""
        model = self.model.info.camera
        if model is None:
            raise CameraFitError(f"{self.model.path}: the model gives no intrinsics (aquabev.camera)")
        return CameraFit(cam, model, self.camera_tilt_deg, self.model.info.tilt_deg)

    def process(self, image: Any, cameras: tuple[Intrinsics, ...] = ()) -> Any:
        """`cameras`: the intrinsics that may describe the frame (camera/calibration, the profile's camera);
        the first of the frame's size is used. A frame of the model's own size that none describes is taken
        as the model's camera (the simulator's, and every recording made with it); at another tilt than the
        model's, as the simulator's camera (camera_fit.described_camera: centred principal point)."""
        fmt = (image.format or "").lower()
        if fmt not in ("jpeg", "jpg"):
            raise FrameError("wrong_format", f"image format {image.format!r}, expected jpeg")
        rgb = self.fit(decode_jpeg(bytes(image.data)), cameras)
        probs = self.model.probs(rgb)
        return bev_grid.to_foxglove({k: probs[k] for k in BUS_FIELDS}, stamp_of(image), self.model.info.grid)

    def fit(self, rgb: np.ndarray, cameras: tuple[Intrinsics, ...] = ()) -> np.ndarray:
        """A decoded frame → the model's input (FrameError wrong_size / narrow_fov when it cannot be)."""
        h, w = rgb.shape[:2]
        model = self.model.info.camera
        cam = next((c for c in cameras if (c.width, c.height) == (w, h)), None)
        if cam is None and model is not None and self.rotated() and (h, w) == self.model.info.input_hw:
            cam = camera_fit.described_camera(model, self.camera_tilt_deg, self.model.info.tilt_deg)
        if cam is None or model is None:
            mh, mw = self.model.info.input_hw
            if (h, w) != (mh, mw) and model is not None:
                raise FrameError("wrong_size", f"frame {w}x{h}: no intrinsics of that size (camera/calibration, "
                                               f"[perception.camera]) and the model takes {mw}x{mh}")
            return rgb  # the model's own size passes; any other is refused by BevModel (wrong_size)
        fit = self._fits.get(cam)
        if fit is None:
            try:
                fit = self.make_fit(cam)
            except CameraFitError as e:
                raise FrameError("narrow_fov", str(e)) from None
            if len(self._fits) >= 8:  # a calibration that keeps changing must not grow this without bound
                self._fits.clear()
            self._fits[cam] = fit
        return fit.apply(rgb)
