"""`python -m perception.camera`: OpenCV capture → `camera/image` (JPEG) and `camera/calibration` (latched).

The source is the profile's `[perception.camera].source`: a device index, a video file, or a network
stream (the RTSP/UDP H.264 stream BlueOS serves, through OpenCV's FFmpeg backend). Live sources are read
on their own thread that keeps only the newest frame (so a slow consumer never builds latency); files are
read one frame per tick. Frames are resized to the configured size, for which the intrinsics are given.
A source that will not open or stops delivering is reported (state `error`) and reopened every 2 s.
"""

from __future__ import annotations

import threading
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from bus.clock import Clock
from bus.service import Service
from bus.session import Bus
from perception.config import CameraConfig, PerceptionConfig

NAME = "camera"
REOPEN_S = 2.0


def calibration(cfg: CameraConfig, stamp_ns: int) -> CameraCalibration:
    c = CameraCalibration(
        frame_id=cfg.frame_id,
        width=cfg.width,
        height=cfg.height,
        distortion_model=cfg.distortion_model,
        D=list(cfg.distortion),
    )
    c.timestamp.FromNanoseconds(stamp_ns)
    c.K.extend([cfg.fx, 0.0, cfg.cx, 0.0, cfg.fy, cfg.cy, 0.0, 0.0, 1.0])
    c.R.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    c.P.extend([cfg.fx, 0.0, cfg.cx, 0.0, 0.0, cfg.fy, cfg.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    return c


def encode(frame_bgr: np.ndarray, cfg: CameraConfig, stamp_ns: int) -> CompressedImage:
    """A captured BGR frame → the camera/image message at the configured size."""
    if frame_bgr.shape[:2] != (cfg.height, cfg.width):
        frame_bgr = cv2.resize(frame_bgr, (cfg.width, cfg.height), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", frame_bgr, [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    m = CompressedImage(frame_id=cfg.frame_id, format="jpeg", data=buf.tobytes())
    m.timestamp.FromNanoseconds(stamp_ns)
    return m


def is_live(source: str) -> bool:
    return source.isdigit() or "://" in source or "!" in source  # device, URL or GStreamer pipeline


class CameraService(Service):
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
        self.cap: Any = None
        self._frame: np.ndarray | None = None
        self._fresh = False
        self._lock = threading.Lock()
        self._reader: threading.Thread | None = None
        self._reader_stop = threading.Event()
        self.every(1.0 / self.cfg.fps, self.tick, wall=True)
        self.every(REOPEN_S, self._reopen_if_needed, wall=True)

    def on_start(self) -> None:
        self.publish("camera/calibration", calibration(self.cfg, self.clock.now_ns()))
        self.open()

    def open(self) -> None:
        src: Any = int(self.source) if self.source.isdigit() else self.source
        cap = cv2.VideoCapture(src)
        if not cap.isOpened():
            cap.release()
            if self.state != "error":
                self.log("error", f"camera source {self.source!r} does not open; retrying every {REOPEN_S:g} s")
            self.state = "error"
            self.count("open_failures")
            return
        self.cap, self.state = cap, "ok"
        self.log("info", f"camera source {self.source!r} open")
        if is_live(self.source):
            self._reader_stop.clear()
            self._reader = threading.Thread(target=self._read_loop, name="camera-reader", daemon=True)
            self._reader.start()

    def _read_loop(self) -> None:
        while not self._reader_stop.is_set():
            ok, frame = self.cap.read()
            if not ok:
                self._reader_stop.set()
                break
            with self._lock:
                self._frame, self._fresh = frame, True

    def _next_frame(self) -> np.ndarray | None:
        if is_live(self.source):
            with self._lock:
                frame, fresh, self._fresh = self._frame, self._fresh, False
            if self._reader_stop.is_set() and not fresh:
                self._lost("stream ended")
            return frame if fresh else None
        ok, frame = self.cap.read()
        if not ok and self.cfg.loop:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = self.cap.read()
        if not ok:
            self._lost("end of file" if not self.cfg.loop else "file unreadable")
            return None
        return frame

    def _lost(self, why: str) -> None:
        self.log("warning", f"camera source {self.source!r}: {why}")
        self.count("source_lost")
        self.release()
        self.state = "error"

    def tick(self) -> None:
        if self.cap is None:
            return
        frame = self._next_frame()
        if frame is None:
            return
        self.publish("camera/image", encode(frame, self.cfg, self.clock.now_ns()))
        self.count("frames")

    def _reopen_if_needed(self) -> None:
        if self.cap is None:
            self.open()

    def release(self) -> None:
        self._reader_stop.set()
        if self._reader is not None:
            self._reader.join(timeout=2.0)
            self._reader = None
        if self.cap is not None:
            self.cap.release()
            self.cap = None

    def on_stop(self) -> None:
        self.release()


def main(bus: Bus | None = None, clock: Clock | None = None, config: Any = None, argv: list[str] | None = None) -> int:
    import argparse
    import sys

    from aquabev.profile import ProfileError
    from bus.session import BusError

    ap = argparse.ArgumentParser(prog="python -m perception.camera", description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", help="profile name or path (default: $AQUABEV_PROFILE, else sim)")
    ap.add_argument("--source", help="override [perception.camera].source: device index, file or stream URL")
    args = ap.parse_args(argv)
    try:
        if config is None and args.profile:
            from aquabev import profile as profile_mod

            config = profile_mod.load(args.profile)
        svc = CameraService(bus, clock, config, source=args.source)
    except ProfileError as e:
        print(f"perception.camera: profile error: {e}", file=sys.stderr)
        return 2
    except BusError as e:
        print(f"perception.camera: bus error: {e}", file=sys.stderr)
        return 3
    return svc.run()


if __name__ == "__main__":
    sys_exit = main()
    raise SystemExit(sys_exit)
