"""BlueOS's UDP camera stream (RTP H.264) through perception/rtp_source.py and `python -m perception.camera`.

The stream is made here the way BlueOS sends it: H.264 (PyAV's bundled encoder, libx264 or OpenH264) muxed by
FFmpeg's RTP muxer (payload type 96, packetization mode 1, SPS/PPS in band before each keyframe) to a UDP port
on loopback. The receiver must turn it into frames of the sent colour, report a port nobody sends to as an
error while still listening, report a stream that stops, and pick up a restarted sender (new SSRC and
sequence numbers) without being restarted itself.
"""

from __future__ import annotations

import fractions
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import av
import numpy as np
import pytest

from perception import rtp_source
from perception.bev import decode_jpeg
from tests.conftest import REPO, child_env, wait_for
from tests.perception.test_camera import profile as camera_profile

RED_BGR = (30, 40, 200)
GREEN_BGR = (40, 190, 30)
TOL = 25  # per channel, after H.264 (yuv420p) and JPEG


def h264_encoder() -> str:
    for name in ("libx264", "libopenh264"):
        try:
            av.codec.Codec(name, "w")
            return name
        except Exception:
            continue
    raise AssertionError(f"PyAV {av.__version__} has no H.264 encoder (libx264, libopenh264) to make the stream")


def free_rtp_port() -> int:
    """An even UDP port whose RTCP neighbour (port+1) is free too."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1]) & ~1
        try:
            for p in (port, port + 1):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as t:
                    t.bind(("0.0.0.0", p))
            return port
        except OSError:
            continue
    raise AssertionError("no free UDP port pair")


class RtpSender:
    """Sends solid-colour frames as RTP H.264 to 127.0.0.1:port at about 25 fps, on a thread."""

    def __init__(self, port: int, bgr: tuple[int, int, int], size: tuple[int, int] = (320, 240)):
        self.port, self.bgr, self.size = port, bgr, size
        self.frames = 0
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            out = av.open(f"rtp://127.0.0.1:{self.port}", "w", format="rtp")
            st = out.add_stream(h264_encoder(), rate=25)
            st.width, st.height, st.pix_fmt = self.size[0], self.size[1], "yuv420p"
            st.codec_context.options = {"preset": "ultrafast", "tune": "zerolatency", "g": "10", "bf": "0"}
            img = np.empty((self.size[1], self.size[0], 3), np.uint8)
            img[:] = self.bgr
            t0 = time.monotonic()
            while not self._stop.is_set():
                f = av.VideoFrame.from_ndarray(img, format="bgr24")
                f.pts, f.time_base = self.frames, fractions.Fraction(1, 25)
                for pkt in st.encode(f):
                    out.mux(pkt)
                self.frames += 1
                self._stop.wait(max(0.0, t0 + self.frames / 25 - time.monotonic()))
            out.close()
        except BaseException as e:  # surfaced by stop()
            self._error = e

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        assert self._error is None, self._error
        assert self.frames > 0


def mean_close(pixels: np.ndarray, want: tuple[int, int, int]) -> bool:
    got = pixels.reshape(-1, 3).mean(axis=0)
    return bool(np.all(np.abs(got - np.array(want)) <= TOL))


def drain(rx: rtp_source.RtpH264Receiver) -> list[tuple[str, str]]:
    out = []
    while not rx.logs.empty():
        out.append(rx.logs.get())
    return out


# --- the source string ---------------------------------------------------------------------------------
def test_source_strings_parse_or_say_what_is_wrong() -> None:
    assert rtp_source.parse("rtp-h264://0.0.0.0:5600") == rtp_source.RtpEndpoint("0.0.0.0", 5600, 96)
    assert rtp_source.parse("RTP-H264://192.168.2.1:5602?pt=97") == rtp_source.RtpEndpoint("192.168.2.1", 5602, 97)
    assert rtp_source.parse("rtp-h264://:5600").address == "0.0.0.0"
    sdp = rtp_source.parse("rtp-h264://239.1.2.3:5600").sdp()
    assert "c=IN IP4 239.1.2.3" in sdp and "m=video 5600 RTP/AVP 96" in sdp and "a=rtpmap:96 H264/90000" in sdp
    for bad, says in [
        ("rtp-h264://0.0.0.0", "needs the UDP port"),
        ("rtp-h264://0.0.0.0:99999", "0.0.0.0:99999"),
        ("rtp-h264://blueos.local:5600", "not an IPv4 address"),
        ("rtp-h264://0.0.0.0:5600?pt=33", "96..127"),
        ("rtp-h264://0.0.0.0:5600?fps=30", "unknown option 'fps'"),
        ("rtp-h264://0.0.0.0:5600/video", "only ADDRESS:PORT"),
    ]:
        with pytest.raises(rtp_source.SourceError, match=says):
            rtp_source.parse(bad)
    assert not rtp_source.is_rtp("udp://192.168.2.1:5600") and not rtp_source.is_rtp("0")


def test_bad_source_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from bus.node import run
    from perception.camera import CameraService

    prof = tmp_path / "bad.toml"
    prof.write_text('[bus]\nvehicle = "rov"\n[perception.camera]\nsource = "rtp-h264://0.0.0.0:5600?pt=7"\n')
    assert run(CameraService, argv=["--profile", str(prof)]) == 2
    err = capsys.readouterr().err
    assert "perception.camera.source" in err and "96..127" in err and len(err.strip().splitlines()) == 1, err
    assert run(CameraService, argv=["--profile", str(tmp_path / "absent.toml"), "--source", "rtp-h264://0.0.0.0"]) == 2
    err = capsys.readouterr().err
    assert "--source" in err and "needs the UDP port" in err and len(err.strip().splitlines()) == 1, err


# --- the receiver core ---------------------------------------------------------------------------------
def test_receiver_decodes_the_stream_reports_its_stop_and_takes_a_restarted_sender() -> None:
    port = free_rtp_port()
    rx = rtp_source.RtpH264Receiver(rtp_source.RtpEndpoint("0.0.0.0", port), timeout_s=1.0)
    rx.start()
    logs: list[tuple[str, str]] = []
    try:
        assert wait_for(lambda: rx.status == "silent", 20), rx.status  # nobody sends yet
        logs += drain(rx)
        assert any(lv == "error" and f"no RTP H.264 frames on udp 0.0.0.0:{port}" in m for lv, m in logs), logs
        assert rx.counters["stream_timeouts"] >= 1 and rx.counters["source_lost"] == 0

        before = time.time_ns()
        sender = RtpSender(port, RED_BGR)
        assert wait_for(lambda: rx.status == "receiving" and rx.counters["frames_decoded"] >= 10, 20), rx.counters
        frame, stamp = wait_for(rx.take, 10)
        assert before <= stamp <= time.time_ns()  # stamped on arrival
        assert (frame.width, frame.height) == (320, 240)
        assert mean_close(frame.to_ndarray(format="bgr24"), RED_BGR)
        sender.stop()
        assert wait_for(lambda: rx.status == "silent", 20), rx.status
        assert rx.counters["source_lost"] == 1
        logs += drain(rx)
        assert any("stopped: no frame for 1 s; still listening" in m for _, m in logs), logs

        sender = RtpSender(port, GREEN_BGR)  # a restarted sender: new SSRC, sequence numbers and timestamps
        try:
            assert wait_for(lambda: rx.status == "receiving", 20), rx.status
            assert wait_for(lambda: (got := rx.take()) and mean_close(got[0].to_ndarray(format="bgr24"), GREEN_BGR), 10)
        finally:
            sender.stop()
        assert rx.alive
    finally:
        rx.stop()
    assert wait_for(lambda: not rx.alive, 10)


def test_a_port_held_by_another_program_is_named() -> None:
    port = free_rtp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("0.0.0.0", port))
        rx = rtp_source.RtpH264Receiver(rtp_source.RtpEndpoint("0.0.0.0", port), timeout_s=1.0)
        rx.start()
        try:
            assert wait_for(lambda: rx.status == "failed", 20), rx.status
            logs = drain(rx)
        finally:
            rx.stop()
    assert any(f"UDP port {port} or {port + 1} is in use by another program" in m for _, m in logs), logs
    assert rx.counters["open_failures"] >= 1


# --- the camera service over Zenoh -----------------------------------------------------------------------
def profile(tmp: Path, source: str) -> Path:
    return camera_profile(tmp, source, "stream_timeout_s = 1.0")


def test_camera_service_publishes_the_stream_and_reports_silence(router: str, bus_client: Any, tmp_path: Path) -> None:
    port = free_rtp_port()
    bus = bus_client()
    got: dict[str, list[Any]] = {"img": [], "cal": [], "health": []}
    lock = threading.Lock()

    def add(k: str, m: Any) -> None:
        with lock:
            got[k].append((time.time_ns(), m))

    bus.subscribe("camera/image", lambda _n, m, _t: add("img", m))
    bus.subscribe("camera/calibration", lambda _n, m, _t: add("cal", m))
    bus.subscribe("camera/health", lambda _n, m, _t: add("health", m))

    def health() -> Any:
        with lock:
            return got["health"][-1][1] if got["health"] else None

    proc = subprocess.Popen(
        [sys.executable, "-m", "perception.camera", "--profile", str(profile(tmp_path, f"rtp-h264://127.0.0.1:{port}"))],
        cwd=REPO, env=child_env(router), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    sender = None
    try:
        # Nobody sends: a clear error, a counter, the service up.
        ok = wait_for(lambda: (h := health()) and h.state == "error" and h.counters.get("stream_timeouts", 0) >= 1, 40)
        assert ok, health()
        assert proc.poll() is None and not got["img"]

        before = time.time_ns()
        sender = RtpSender(port, RED_BGR)
        assert wait_for(lambda: len(got["img"]) >= 10, 40), health()
        assert wait_for(lambda: (h := health()) and h.state == "ok", 20), health()
        sender.stop()
        sender = None
        assert wait_for(lambda: (h := health()) and h.state == "error" and h.counters.get("source_lost", 0) == 1, 20)
        assert proc.poll() is None
    finally:
        if sender is not None:
            sender.stop()
        proc.terminate()
        try:
            out = proc.communicate(timeout=20)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
    assert "Traceback" not in out, out
    assert f"no RTP H.264 frames on udp 127.0.0.1:{port} for 1 s" in out and "still listening" in out, out
    assert f"receiving RTP H.264 on udp 127.0.0.1:{port}: 320x240" in out, out
    assert "stopped: no frame for 1 s" in out, out
    imgs = [(t, m) for t, m in got["img"]]
    for recv_ns, m in imgs:
        assert m.format == "jpeg" and m.frame_id == "camera"
        assert before <= m.timestamp.ToNanoseconds() <= recv_ns  # arrival stamps, not made up
        rgb = decode_jpeg(m.data)
        assert rgb.shape == (48, 64, 3)
        assert mean_close(rgb[..., ::-1], RED_BGR)
    stamps = [m.timestamp.ToNanoseconds() for _, m in imgs]
    assert stamps == sorted(stamps)
    cal = got["cal"][0][1]
    assert (cal.width, cal.height) == (64, 48) and list(cal.K)[:3] == [40.0, 0.0, 32.0]
