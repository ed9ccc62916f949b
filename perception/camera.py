"""`python -m perception.camera`: camera frames → `camera/image` (JPEG) and `camera/calibration` (latched).

The source is the profile's `[perception.camera].source`: a device index, a video file or a network stream
OpenCV opens (BlueOS's RTSP H.264 through OpenCV's FFmpeg backend), or BlueOS's UDP stream, RTP H.264 on
port 5600 by default, as `rtp-h264://ADDRESS:PORT` (perception/rtp_source.py: PyAV, as the OpenCV wheel has
no GStreamer). Live sources are read on their own thread that keeps only the newest frame (so a slow consumer
never builds latency); files are read one frame per tick.

Every frame is stamped with its capture time on the service's clock (docs/DESIGN.md, Time), never the time it
is published: a V4L2 device gives the driver's buffer timestamp (CAP_PROP_POS_MSEC, CLOCK_MONOTONIC), mapped
to the clock by its age (`capture_stamp`); every other OpenCV source (files, RTSP, URLs, where POS_MSEC is a
position in the media, not a time) is stamped when `grab()` returns, before the frame is decoded; an RTP
stream's frames carry their RTP timestamps, mapped to the clock from the first frame's arrival
(perception/rtp_source.py `MediaClock`). The messages are built by bus/camera_msgs.py, the simulator's builder
too. Frames are resized to the configured size, for which the intrinsics are given. An OpenCV source that will
not open or stops delivering is reported (state `error`) and reopened every 2 s; an RTP stream that never
starts or stops is reported (state `error`, `stream_timeouts`/`source_lost`) while its port stays listened to.
"""

from __future__ import annotations

import argparse
import queue
import threading
import time
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from bus import camera_msgs
from bus.clock import Clock
from bus.errors import UsageError
from bus.node import Invocation, run
from bus.service import Service
from bus.session import Bus
from perception import rtp_source
from perception.config import CameraConfig, PerceptionConfig

NAME = "camera"
REOPEN_S = 2.0


DEVICE_STAMP_MAX_AGE_S = 1.0  # a device timestamp older than this at grab is not believed


def intrinsics(cfg: CameraConfig) -> camera_msgs.Intrinsics:
    return camera_msgs.Intrinsics(
        width=cfg.width, height=cfg.height, fx=cfg.fx, fy=cfg.fy, cx=cfg.cx, cy=cfg.cy,
        distortion_model=cfg.distortion_model, distortion=tuple(cfg.distortion), frame_id=cfg.frame_id,
    )


def calibration(cfg: CameraConfig, stamp_ns: int) -> CameraCalibration:
    return camera_msgs.calibration(intrinsics(cfg), stamp_ns)


def encode(frame_bgr: np.ndarray, cfg: CameraConfig, stamp_ns: int) -> CompressedImage:
    """A captured BGR frame → the camera/image message at the configured size."""
    return camera_msgs.image(frame_bgr, stamp_ns, intrinsics(cfg), cfg.jpeg_quality)


def capture_stamp(now_ns: int, mono_now_ns: int, device_ms: float | None) -> int:
    """The capture stamp on the clock of a frame grabbed at `now_ns` (that clock) = `mono_now_ns`
    (time.monotonic_ns): the device's CLOCK_MONOTONIC timestamp `device_ms` moved back by the frame's age when it
    is believable (after boot, not in the future, under DEVICE_STAMP_MAX_AGE_S old), else the grab time itself."""
    if device_ms is None or not device_ms > 0:
        return now_ns
    age_ns = mono_now_ns - int(device_ms * 1e6)
    if 0 <= age_ns <= DEVICE_STAMP_MAX_AGE_S * 1e9:
        return now_ns - age_ns
    return now_ns


def device_stamps(cap: Any) -> bool:
    """Whether the capture's CAP_PROP_POS_MSEC is the driver's capture time (V4L2's buffer timestamp)."""
    try:
        return bool(cap.getBackendName() == "V4L2")
    except cv2.error:
        return False


def grab(cap: Any, clock: Clock, device: bool) -> tuple[np.ndarray, int] | None:
    """The next frame of an OpenCV capture and its capture stamp (module docstring), else None."""
    if not cap.grab():
        return None
    now_ns, mono_ns = clock.now_ns(), time.monotonic_ns()  # before decoding
    stamp = capture_stamp(now_ns, mono_ns, cap.get(cv2.CAP_PROP_POS_MSEC) if device else None)
    ok, frame = cap.retrieve()
    return (frame, stamp) if ok else None


def is_live(source: str) -> bool:
    return source.isdigit() or "://" in source or "!" in source  # device, URL or GStreamer pipeline


RTP_STATE = {"listening": "degraded", "receiving": "ok", "silent": "error", "failed": "error"}


class CameraService(Service):
    profile_tables = {"perception": PerceptionConfig}
    command = "perception.camera"  # also when run as __main__
    input_errors = (rtp_source.SourceError,)
    publishes = ("camera/image", "camera/calibration")

    @classmethod
    def add_arguments(cls, ap: argparse.ArgumentParser) -> None:
        ap.add_argument(
            "--source",
            help="override [perception.camera].source: device index, file, stream URL or rtp-h264://ADDR:PORT",
        )

    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        if args.source is not None and rtp_source.is_rtp(args.source):
            try:
                rtp_source.parse(args.source)  # before the profile and the bus: a bad --source is refused at once
            except rtp_source.SourceError as e:
                raise UsageError(f"--source: {e}") from None

    @classmethod
    def create(cls, inv: Invocation, bus: Bus | None, clock: Clock, config: Any) -> CameraService:
        return cls(bus, clock, config, source=inv.args.source)

    def __init__(
        self,
        bus: Bus | None = None,
        clock: Clock | None = None,
        config: Any = None,
        source: str | None = None,
    ):
        super().__init__(NAME, bus, clock, config)
        pc: PerceptionConfig = getattr(self.profile, "perception", None) or PerceptionConfig()
        self.cfg = pc.camera
        self.source = source if source is not None else self.cfg.source
        self.rtp_endpoint = rtp_source.parse(self.source) if rtp_source.is_rtp(self.source) else None
        self.rtp: rtp_source.RtpH264Receiver | None = None
        self.cap: Any = None
        self._frame: tuple[np.ndarray, int] | None = None  # the live reader's newest frame, its capture stamp
        self._fresh = False
        self.captured = 0  # frames the live reader has grabbed (the newest is published)
        self._device_stamps = False
        self._lock = threading.Lock()
        self._reader: threading.Thread | None = None
        self._reader_stop = threading.Event()
        self.every(1.0 / self.cfg.fps, self.tick, wall=True)
        self.every(REOPEN_S, self._reopen_if_needed, wall=True)

    def on_start(self) -> None:
        self.publish("camera/calibration", calibration(self.cfg, self.clock.now_ns()))
        self.open()

    def open(self) -> None:
        if self.rtp_endpoint is not None:
            self._open_rtp(self.rtp_endpoint)
            return
        src: Any = int(self.source) if self.source.isdigit() else self.source
        cap = cv2.VideoCapture(src)
        if not cap.isOpened():
            cap.release()
            if self.state != "error":
                hint = ""
                if self.source.lower().startswith("udp://"):
                    hint = f" (BlueOS's UDP stream is RTP: use {rtp_source.SCHEME}://ADDRESS:PORT)"
                self.log("error", f"camera source {self.source!r} does not open{hint}; retrying every {REOPEN_S:g} s")
            self.state = "error"
            self.count("open_failures")
            return
        self.cap, self.state = cap, "ok"
        self._device_stamps = device_stamps(cap)
        stamps = "the device's capture timestamps" if self._device_stamps else "grab time"
        self.log("info", f"camera source {self.source!r} open; frames stamped with {stamps}")
        if is_live(self.source):
            self._reader_stop.clear()
            self._reader = threading.Thread(target=self._read_loop, args=(cap,), name="camera-reader", daemon=True)
            self._reader.start()

    def _open_rtp(self, endpoint: rtp_source.RtpEndpoint) -> None:
        self.rtp = rtp_source.RtpH264Receiver(endpoint, self.cfg.stream_timeout_s, self.clock.now_ns)
        self.rtp.start()
        self.state = RTP_STATE[self.rtp.status]
        self.log("info", f"camera source {self.source!r}: listening for RTP H.264 on {endpoint}")

    def _read_loop(self, cap: Any) -> None:
        while not self._reader_stop.is_set():
            got = grab(cap, self.clock, self._device_stamps)
            if got is None:
                self._reader_stop.set()
                break
            with self._lock:
                self._frame, self._fresh = got, True
                self.captured += 1

    def _next_frame(self) -> tuple[np.ndarray, int] | None:
        """The frame to publish now and its stamp, else None."""
        if self.rtp is not None:
            return self._next_rtp_frame(self.rtp)
        if is_live(self.source):
            with self._lock:
                frame, fresh, self._fresh = self._frame, self._fresh, False
            if self._reader_stop.is_set() and not fresh:
                self._lost("stream ended")
            return frame if fresh else None
        got = grab(self.cap, self.clock, self._device_stamps)
        if got is None and self.cfg.loop:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            got = grab(self.cap, self.clock, self._device_stamps)
        if got is None:
            self._lost("end of file" if not self.cfg.loop else "file unreadable")
        return got

    def _next_rtp_frame(self, rx: rtp_source.RtpH264Receiver) -> tuple[np.ndarray, int] | None:
        """Publish the receiver's news (logs, counters, state), then convert its newest frame if any."""
        while True:
            try:
                level, message = rx.logs.get_nowait()
            except queue.Empty:
                break
            self.log(level, f"camera source {self.source!r}: {message}")
        self.counters.update(rx.counters)
        self.state = RTP_STATE[rx.status]
        got = rx.take()
        if got is None:
            return None
        frame, stamp_ns = got
        return frame.to_ndarray(format="bgr24"), stamp_ns

    def _lost(self, why: str) -> None:
        self.log("warning", f"camera source {self.source!r}: {why}")
        self.count("source_lost")
        self.release()
        self.state = "error"

    def tick(self) -> None:
        if self.cap is None and self.rtp is None:
            return
        got = self._next_frame()
        if got is None:
            return
        frame, stamp_ns = got
        self.publish("camera/image", encode(frame, self.cfg, stamp_ns))
        self.count("frames")

    def _reopen_if_needed(self) -> None:
        if self.cap is None and self.rtp is None:  # an RTP receiver keeps listening by itself
            self.open()

    def release(self) -> None:
        if self.rtp is not None:
            self.rtp.stop()
            self.rtp = None
        self._reader_stop.set()
        if self._reader is not None:
            self._reader.join(timeout=2.0)
            self._reader = None
        if self.cap is not None:
            self.cap.release()
            self.cap = None

    def on_stop(self) -> None:
        self.release()


if __name__ == "__main__":
    raise SystemExit(run(CameraService))
