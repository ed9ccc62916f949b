"""The camera messages: one builder (bus/camera_msgs.py) for the live camera and the simulator, and frames
stamped with their capture time, not the time they are published (docs/DESIGN.md, Time)."""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from bus.clock import ManualClock
from perception import camera, rtp_source
from perception.bev import decode_jpeg
from perception.config import CameraConfig, PerceptionConfig
from sim_shim import service as sim_service
from sim_shim.config import SimConfig
from tests.conftest import wait_for
from tests.perception.test_camera import video
from tests.perception.test_camera_rtp import RED_BGR, RtpSender, free_rtp_port

T0 = 1_700_000_000_000_000_000


def pattern(h: int, w: int) -> np.ndarray:
    """A BGR image no channel swap or resize leaves unchanged."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 255 // w, y * 255 // h, (x + y) % 256], axis=-1).astype(np.uint8)


def test_the_live_camera_and_the_simulator_build_identical_messages() -> None:
    sim = SimConfig(camera_width=320, camera_height=180, camera_fx=190.7, jpeg_quality=80)
    fx, fy, cx, cy = sim.intrinsics()
    live = CameraConfig(width=320, height=180, fx=fx, fy=fy, cx=cx, cy=cy, jpeg_quality=80)
    bgr = pattern(180, 320)
    stamp = T0 + 123_456_789

    from_sim = sim_service.camera_image(stamp, np.ascontiguousarray(bgr[..., ::-1]), sim)  # the renderer gives RGB
    from_live = camera.encode(bgr, live, stamp)
    assert from_sim.SerializeToString() == from_live.SerializeToString()
    assert (from_live.frame_id, from_live.format, from_live.timestamp.ToNanoseconds()) == ("camera", "jpeg", stamp)
    assert np.abs(decode_jpeg(from_sim.data).astype(int) - bgr[..., ::-1]).mean() < 4  # RGB decoded: no swap

    cal_sim, cal_live = sim_service.calibration(stamp, sim), camera.calibration(live, stamp)
    assert cal_sim.SerializeToString() == cal_live.SerializeToString()
    assert {f.name for f, _ in cal_live.ListFields()} == {
        "timestamp", "frame_id", "width", "height", "distortion_model", "D", "K", "R", "P"
    }
    assert list(cal_live.K) == [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0] and list(cal_live.D) == [0.0] * 5

    # A live frame at another size comes out at the calibration's size.
    big = camera.encode(pattern(360, 640), live, stamp)
    assert decode_jpeg(big.data).shape == (180, 320, 3)


def test_a_device_timestamp_moves_the_stamp_back_by_the_frames_age() -> None:
    now, mono = T0, 5_000_000_000  # the clock and CLOCK_MONOTONIC at grab
    assert camera.capture_stamp(now, mono, 4_960.0) == now - 40_000_000  # captured 40 ms before the grab
    assert camera.capture_stamp(now, mono, None) == now  # no device time: the grab time
    assert camera.capture_stamp(now, mono, 0.0) == now  # OpenCV's "not yet"
    assert camera.capture_stamp(now, mono, 5_100.0) == now  # in the future: not the monotonic clock
    assert camera.capture_stamp(now, mono, 900.0) == now  # older than DEVICE_STAMP_MAX_AGE_S: a media position


def test_rtp_media_time_maps_to_the_clock_from_the_first_arrival() -> None:
    mc = rtp_source.MediaClock(reanchor_s=1.0)
    ms = 1_000_000
    assert mc.stamp(0, T0) == T0  # the anchor
    assert mc.stamp(40 * ms, T0 + 300 * ms) == T0 + 40 * ms  # held up 260 ms on the way: still its own time
    assert mc.stamp(None, T0 + 301 * ms, 40 * ms) == T0 + 80 * ms  # no pts: the last one plus its duration
    assert mc.stamp(120 * ms, T0 + 100 * ms) == T0 + 100 * ms  # sooner than the anchor came: re-anchored here
    assert mc.stamp(160 * ms, T0 + 170 * ms) == T0 + 140 * ms
    assert mc.reanchors == 0
    assert mc.stamp(0, T0 + 3000 * ms) == T0 + 3000 * ms and mc.reanchors == 1  # the sender's time jumped back
    assert rtp_source.MediaClock().stamp(None, T0) == T0


def test_a_live_frame_is_stamped_when_captured_not_when_published(bus_client: Any, tmp_path: Path) -> None:
    """The live reader grabs the whole clip while the clock reads T0; the frame is published after the clock
    has moved on 5 s: it carries T0."""
    sub = bus_client()
    images: list[Any] = []
    sub.subscribe("camera/image", lambda _n, m, _t: images.append(m))
    cfg = CameraConfig(source=f"file://{video(tmp_path / 'clip.avi')}", width=64, height=48, fx=40.0, fy=40.0,
                       cx=32.0, cy=24.0)
    clock = ManualClock(T0)
    svc = camera.CameraService(bus_client(), clock, SimpleNamespace(perception=PerceptionConfig(camera=cfg)))
    assert camera.is_live(svc.source)
    try:
        svc.on_start()
        assert wait_for(lambda: svc.captured == 10, 30), svc.captured  # the clip, grabbed at T0
        clock.set_ns(T0 + 5_000_000_000)
        svc.tick()
        assert wait_for(lambda: images, 20)
    finally:
        svc.on_stop()
    assert len(images) == 1 and images[0].timestamp.ToNanoseconds() == T0
    assert decode_jpeg(images[0].data).shape == (48, 64, 3)


class CoarseClock:
    """A clock that reads the wall clock rounded up to Q: arrivals seen through it come in lumps, late by up to
    Q, the way frames come after a network or decoder hold-up."""

    source = "wall"
    Q = 500_000_000

    def now_ns(self) -> int:
        return -(-time.time_ns() // self.Q) * self.Q


def test_rtp_frames_carry_their_rtp_time_not_their_arrival() -> None:
    port = free_rtp_port()
    rx = rtp_source.RtpH264Receiver(rtp_source.RtpEndpoint("127.0.0.1", port), 5.0, CoarseClock().now_ns)
    rx.start()
    got: list[tuple[int, int, float]] = []  # (pts, stamp, wall s)
    sender = RtpSender(port, RED_BGR)
    try:
        assert wait_for(lambda: rx.status == "receiving", 30), rx.status
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            g = rx.take()
            if g is not None and g[0].pts is not None:
                got.append((g[0].pts, g[1], time.monotonic()))
            time.sleep(0.005)
    finally:
        sender.stop()
        rx.stop()
    settled = [(p, s) for p, s, w in got if w > got[0][2] + 1.5]  # after the anchor has tightened (Q, phases)
    assert len(settled) >= 20, len(got)
    p0, s0 = settled[0]
    errors_ms = [abs((s - s0) - (p - p0) * 1e9 / 90000) / 1e6 for p, s in settled]
    assert max(errors_ms) < 60, errors_ms  # spaced as the sender's RTP time, not in 500 ms lumps
    off_grid = [s for _, s in settled if s % CoarseClock.Q]
    assert len(off_grid) > len(settled) // 2  # arrival stamps would all lie on the clock's grid
    assert rx.counters["stamp_reanchors"] == 0
