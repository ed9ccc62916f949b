"""`python -m perception`: the inference service. Subscribes `camera/image` (newest frame only), runs the
BEV core and publishes `perception/bev` (stamped with the image's time) and `perception/latency`.

A bad frame (corrupt JPEG, wrong size or format) is a counted skip (`skipped_<reason>` in health); a
missing or invalid model puts the service in state `error`, skips frames (`skipped_no_model`) and retries
the model every `model_retry_s`, so dropping a good model in place recovers it without a restart.
`[perception].frontend` picks what runs: the AquaBEV-Nav model, the base AquaBEV arm, or a depth front end
(`depth`: the depth network on `camera/image`; `oracle`: `sim/depth`), both with targets from the simulator's
`sim/segmentation`, matched by stamp (perception/sync.py: bounded, a frame whose partner does not come within
`sync_window_s` is skipped and counted as `skipped_unmatched`), and following `camera/calibration` and the
attitude on `nav/pose`.

The model front ends take a frame of any size whose intrinsics cover the model's field of view
(perception/camera_fit.py): the intrinsics are the latest `camera/calibration` of the frame's size, else the
profile's `[perception.camera]`; a narrower camera is refused (`skipped_narrow_fov`, logged as an error).
The camera's tilt is the profile's `[camera].tilt_deg`: the depth front ends unproject with it, and the model
front ends rotate frames onto a model trained at another tilt (`aquabev.camera_tilt_deg`; a level-contract
model from a tilted camera, perception/camera_fit.py); a model whose view `[perception.camera]` at that tilt
does not cover is not loaded (state `error`).
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path
from typing import Any

import msgspec

from bus import messages
from bus.clock import Clock
from bus.node import Invocation
from bus.service import Service
from bus.session import Bus
from perception import camera_fit
from perception.bev import BevCore, BevModel, FrameError, ModelError, stamp_of
from perception.camera_fit import CameraFitError, Intrinsics
from perception.config import PerceptionConfig
from perception.depth_frontend import DepthFrontEnd
from perception.depth_live import DepthBevCore
from perception.sync import StampMatcher

NAME = "perception"
STREAM_TOPICS = {"image": "camera/image", "depth": "sim/depth", "segmentation": "sim/segmentation"}


class PerceptionService(Service):
    profile_tables = {"perception": PerceptionConfig}
    subscribes = ("camera/image", "camera/calibration")
    # the depth front ends: the simulator's truth images and the attitude; synchronous runs: sim/sync (published)
    subscribes_optional = ("sim/depth", "sim/segmentation", "nav/pose")
    publishes = ("perception/bev", "perception/latency", "sim/sync")

    @classmethod
    def add_arguments(cls, ap: argparse.ArgumentParser) -> None:
        ap.add_argument("--model", help="ONNX model to serve (default: the profile's model for the front end)")
        ap.add_argument(
            "--frontend",
            choices=["aquabev-nav", "aquabev", "depth", "oracle"],
            help="override [perception].frontend (depth and oracle need the simulator's sim/segmentation)",
        )

    @classmethod
    def create(cls, inv: Invocation, bus: Bus | None, clock: Clock, config: Any) -> PerceptionService:
        return cls(bus, clock, config, model_path=inv.args.model, frontend=inv.args.frontend)

    def __init__(
        self,
        bus: Bus | None = None,
        clock: Clock | None = None,
        config: Any = None,
        model_path: str | None = None,
        frontend: str | None = None,
    ):
        super().__init__(NAME, bus, clock, config)
        self.cfg: PerceptionConfig = getattr(self.profile, "perception", None) or PerceptionConfig()
        if frontend is not None:
            self.cfg = msgspec.structs.replace(self.cfg, frontend=frontend)
        self.model_path = model_path or str(self.cfg.model_path())
        mount = getattr(self.profile, "camera", None)  # [camera]: the camera's mount, shared with the simulator
        self.tilt_deg: float = float(mount.tilt_deg) if mount is not None else 0.0
        self.core: BevCore | DepthBevCore | None = None
        self._warned: set[str] = set()
        self.calibration: Any = None
        self.orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
        self.matcher: StampMatcher | None = None
        self.load_model()
        self.every(self.cfg.model_retry_s, self._retry_model, wall=True)
        if self.cfg.frontend in ("depth", "oracle"):
            streams = ("depth", "segmentation") if self.cfg.frontend == "oracle" else ("image", "segmentation")
            window = int(self.cfg.sync_window_s * 1e9)
            self.matcher = StampMatcher(streams, window, self.cfg.sync_max_pending)
            for s in streams:
                self.subscribe(STREAM_TOPICS[s], functools.partial(self.on_stream, s), latest_only=not self.cfg.sync)
            self.subscribe("camera/calibration", self._on_calibration)
            self.subscribe("nav/pose", self._on_pose, latest_only=True)
        else:
            # free-running, only the newest frame matters; synchronous, every frame is answered
            self.subscribe("camera/image", self.on_image, latest_only=not self.cfg.sync)
            self.subscribe("camera/calibration", self._on_calibration)
        self.calibrated: Intrinsics | None = None
        self.configured: Intrinsics | None = None
        try:
            self.configured = camera_fit.from_camera_config(self.cfg.camera)
        except CameraFitError as e:
            self.log("error", f"[perception.camera] ignored: {e}")

    def _on_calibration(self, msg: Any) -> None:
        self.calibration = msg
        if isinstance(self.core, BevCore):
            try:
                self.calibrated = camera_fit.from_calibration(msg)
            except CameraFitError as e:
                self.count("bad_calibration")
                self.log("warning", f"ignoring camera/calibration: {e}")

    def cameras(self) -> tuple[Intrinsics, ...]:
        """What may describe the next frame, best first: the camera's own calibration, then the profile."""
        return tuple(c for c in (self.calibrated, self.configured) if c is not None)

    def _on_pose(self, msg: Any) -> None:
        self.orientation = tuple(msg.orientation)

    def load_model(self) -> None:
        if self.cfg.frontend == "oracle":
            self.core = DepthBevCore(DepthFrontEnd(None, tilt_deg=self.tilt_deg), oracle=True)
            self.state = "ok"
            self.log("info", "oracle depth front end: sim/depth + sim/segmentation")
            return
        if self.cfg.frontend == "depth":
            try:
                self.core = DepthBevCore(DepthFrontEnd(Path(self.model_path), threads=self.cfg.threads,
                                                       tilt_deg=self.tilt_deg))
            except (OSError, ValueError) as e:
                self._model_error(str(e))
                return
            self.state = "ok"
            self.log("info", f"depth front end on {self.model_path} ({self.cfg.threads} threads)")
            return
        try:
            model = BevModel(self.model_path, threads=self.cfg.threads)
        except ModelError as e:
            self._model_error(str(e))
            return
        core = BevCore(model, camera_tilt_deg=self.tilt_deg)
        if self.tilt_deg != model.info.tilt_deg:  # the camera's view, rotated, must cover the model's
            try:
                self._check_rotated(core)
            except CameraFitError as e:
                self._model_error(f"model {self.model_path}: {e}")
                return
        self.core = core
        self.state = "ok"
        info = model.info
        self.log(
            "info",
            f"model {self.model_path} loaded: arm {info.arm!r}, input {info.input_hw[1]}x"
            f"{info.input_hw[0]}, {self.cfg.threads} threads",
        )

    def _check_rotated(self, core: BevCore) -> None:
        """CameraFitError unless `[perception.camera]` (an invalid one: the simulator's camera) at the camera's
        tilt covers the view of a model trained at another tilt, once rotated onto it (the config check's verdict)."""
        model = core.model.info
        if model.camera is None:
            raise CameraFitError(f"camera tilt {self.tilt_deg:g}° differs from the {model.tilt_deg:g}° the model was "
                                 f"trained at, and it gives no intrinsics (aquabev.camera) to rotate its frames onto")
        try:
            cam = camera_fit.from_camera_config(self.cfg.camera)
        except CameraFitError:  # logged as ignored in __init__
            cam = camera_fit.described_camera(model.camera, self.tilt_deg, model.tilt_deg)
        core.make_fit(cam)

    def _model_error(self, err: str) -> None:
        if self.state != "error" or err != self.last_error:
            self.log("error", f"model not loaded: {err}")
        self.last_error = err
        self.state = "error"

    def _retry_model(self) -> None:
        if self.core is None:
            self.load_model()

    def on_stream(self, stream: str, msg: Any) -> None:
        """One message of a depth front end's streams: process the frame once its set is complete."""
        assert self.matcher is not None
        before = self.matcher.dropped + self.matcher.late
        got = self.matcher.add(stream, stamp_of(msg), msg)
        lost = self.matcher.dropped + self.matcher.late - before
        if lost:
            self.count("skipped_unmatched", lost)
        if got is not None:
            self.on_frame(got)

    def on_image(self, msg: Any) -> None:
        self.on_frame({"image": msg})

    def on_frame(self, msgs: dict[str, Any]) -> None:
        msg = next(iter(msgs.values()))
        if self.cfg.inject_delay_s > 0:
            time.sleep(self.cfg.inject_delay_s)
        published = self.process(msgs)
        if self.cfg.sync:  # the simulator waits for this before it renders the next frame
            self.publish("sim/sync", messages.SyncAck(node=NAME, stamp_ns=stamp_of(msg), published=published))

    def process(self, msgs: dict[str, Any]) -> bool:
        """One frame → perception/bev; False when the frame was skipped (counted, logged once per kind)."""
        msg = next(iter(msgs.values()))
        if self.core is None:
            self.count("skipped_no_model")
            return False
        t0 = time.perf_counter()
        try:
            if isinstance(self.core, DepthBevCore):
                if self.calibration is None:
                    self.count("skipped_no_calibration")
                    return False
                grid = self.core.process(msgs, self.calibration, self.orientation)
            else:
                grid = self.core.process(msgs["image"], self.cameras())
        except FrameError as e:
            self.count(f"skipped_{e.reason}")
            if e.reason not in self._warned:  # one line per kind of fault; the counters carry the rest
                self._warned.add(e.reason)
                # a camera that cannot serve the model is a set-up error, not a bad frame
                level = "error" if e.reason == "narrow_fov" else "warning"
                self.log(level, f"skipping frame at {stamp_of(msg)}: {e}")
            return False
        self.publish("perception/bev", grid)
        ms = (time.perf_counter() - t0) * 1e3
        self.publish("perception/latency", messages.Latency(stamp_ns=stamp_of(msg), service=NAME, latency_ms=ms))
        self.count("frames")
        return True
