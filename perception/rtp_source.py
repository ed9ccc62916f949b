"""BlueOS's camera stream: H.264 in RTP over UDP, received and decoded by PyAV (FFmpeg, shipped in a wheel).

BlueOS (mavlink-camera-manager) sends each video stream as RTP/H.264 to UDP endpoints, by default
`udp://192.168.2.1:5600` (the topside computer, where QGroundControl shows it). The opencv-python-headless
wheel has no GStreamer, and FFmpeg's RTP demuxer cannot guess a dynamic payload type, so this module writes
the session description itself (payload type, H264/90000, the port) and opens it with PyAV's `sdp` demuxer
(the description passed in memory, protocol_whitelist file,udp,rtp).

Source string, `[perception.camera].source` (or `python -m perception.camera --source`):

    rtp-h264://ADDRESS:PORT[?pt=PAYLOAD_TYPE]

ADDRESS is where the stream is sent: this computer's address (BlueOS's endpoint `udp://192.168.2.1:5600`
becomes `rtp-h264://192.168.2.1:5600`) or 0.0.0.0; either listens on UDP PORT on every interface. A
multicast group (224.0.0.0/4) is joined. RTCP takes PORT+1. PAYLOAD_TYPE is 96 (BlueOS's and GStreamer's
default) unless given; it must be dynamic (96..127).

`RtpH264Receiver` runs on its own thread: every packet is decoded as it arrives (H.264 frames depend on the
ones before), only the newest frame is kept, and the consumer converts just the frames it takes. A frame is
stamped with its capture time as the sender wrote it, the RTP timestamp (the frame's pts in the stream's
time_base, 1/90000 s), mapped to the consumer's clock by `MediaClock`: anchored at the first frame's arrival
(the clock read when its last packet was read, before decoding), so a frame that waited in the network, the
probe or the decoder keeps its own time, and never later than its arrival. Frames the decoder marks corrupt
(lost packets) are dropped and counted. No frames for `timeout_s` is reported (status `silent`, a logged
error, a counter) and the socket is reopened at once, with fresh RTP and decoder state for a sender that
restarted (a restarted sender's new sequence numbers confuse a running RTP demuxer); the port stays listened
to. A port another program holds is reported and retried every `RETRY_S`. Nothing here raises into the consumer.
"""

from __future__ import annotations

import io
import ipaddress
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qsl, urlsplit

SCHEME = "rtp-h264"
DEFAULT_PAYLOAD_TYPE = 96
RETRY_S = 2.0  # a socket that will not open is retried this often
PROBE_S = 1.0  # longest FFmpeg may probe the stream (find_stream_info) before frames are read
POLL_S = 0.5  # longest one blocking read lasts: how soon a stop is seen
REANCHOR_S = 1.0  # a frame whose RTP time maps this much before its arrival re-anchors the stamps (MediaClock)


class SourceError(ValueError):
    """A `rtp-h264://` source string that cannot be used; the message says what is wrong."""


@dataclass(frozen=True)
class RtpEndpoint:
    address: str  # IPv4: where the stream is sent (this computer, 0.0.0.0, or a multicast group)
    port: int
    payload_type: int = DEFAULT_PAYLOAD_TYPE

    def __str__(self) -> str:
        return f"udp {self.address}:{self.port}"

    def sdp(self) -> str:
        """The session description FFmpeg needs to receive this stream."""
        return "\r\n".join(
            [
                "v=0",
                f"o=- 0 0 IN IP4 {self.address}",
                "s=BlueOS camera (RTP H.264)",
                f"c=IN IP4 {self.address}",
                "t=0 0",
                f"m=video {self.port} RTP/AVP {self.payload_type}",
                f"a=rtpmap:{self.payload_type} H264/90000",
                f"a=fmtp:{self.payload_type} packetization-mode=1",
                "",
            ]
        )


def is_rtp(source: str) -> bool:
    return source.strip().lower().startswith(SCHEME + "://")


def parse(source: str) -> RtpEndpoint:
    """`rtp-h264://ADDRESS:PORT[?pt=N]` → the endpoint; SourceError says what is wrong."""
    example = f"e.g. {SCHEME}://0.0.0.0:5600"
    try:
        u = urlsplit(source.strip())
        port = u.port
    except ValueError as e:
        raise SourceError(f"{source!r}: {e} ({example})") from None
    if u.scheme.lower() != SCHEME:
        raise SourceError(f"{source!r}: not a {SCHEME}:// source ({example})")
    if u.path not in ("", "/") or u.fragment or u.username or u.password:
        raise SourceError(f"{source!r}: only ADDRESS:PORT and ?pt= are allowed ({example})")
    if port is None or port == 0:
        raise SourceError(f"{source!r}: needs the UDP port the stream is sent to ({example})")
    if port >= 65535:
        raise SourceError(f"{source!r}: port {port} leaves no room for RTCP on port+1")
    host = u.hostname or "0.0.0.0"
    try:
        address = str(ipaddress.IPv4Address(host))
    except ValueError:
        raise SourceError(f"{source!r}: address {host!r} is not an IPv4 address ({example})") from None
    pt = DEFAULT_PAYLOAD_TYPE
    for key, value in parse_qsl(u.query, keep_blank_values=True):
        if key != "pt":
            raise SourceError(f"{source!r}: unknown option {key!r} (only pt=96..127)")
        if not value.isdigit() or not 96 <= int(value) <= 127:
            raise SourceError(f"{source!r}: pt={value!r}: the payload type must be 96..127 (dynamic)")
        pt = int(value)
    return RtpEndpoint(address, port, pt)


class MediaClock:
    """A stream's media time (pts × time_base, in ns) → the consumer's clock, for stamping frames at capture.

    The first frame anchors it: its stamp is its arrival, and every later frame is stamped that plus its media
    time since. A frame that comes sooner after its capture than the anchor did (the anchor waited somewhere)
    moves the anchor to it, so no stamp is ever later than its frame's arrival; one more than `reanchor_s`
    older than its arrival (the sender's clock jumped back, or runs slow) re-anchors at that arrival. A frame
    without a media time (FFmpeg's RTP demuxer leaves the odd pts unset) is taken to follow the last one by its
    duration; with neither, the arrival is the stamp. Pure: time comes in as arguments.
    """

    def __init__(self, reanchor_s: float = 1.0):
        self.reanchor_ns = int(reanchor_s * 1e9)
        self.offset_ns: int | None = None  # consumer clock − media time
        self.last_media_ns: int | None = None
        self.reanchors = 0

    def stamp(self, media_ns: int | None, arrival_ns: int, duration_ns: int | None = None) -> int:
        if media_ns is None and self.last_media_ns is not None and duration_ns:
            media_ns = self.last_media_ns + duration_ns
        self.last_media_ns = media_ns
        if media_ns is None:
            return arrival_ns
        if self.offset_ns is None:
            self.offset_ns = arrival_ns - media_ns
        stamp = media_ns + self.offset_ns
        if stamp > arrival_ns:
            self.offset_ns, stamp = arrival_ns - media_ns, arrival_ns
        elif arrival_ns - stamp > self.reanchor_ns:
            self.offset_ns, stamp = arrival_ns - media_ns, arrival_ns
            self.reanchors += 1
        return stamp


def media_ns(pts: int | None, time_base: Any) -> int | None:
    """pts in time_base units (a Fraction) → ns, None if either is unknown."""
    if pts is None or time_base is None:
        return None
    return int(pts * time_base * 1_000_000_000)


def port_in_use(endpoint: RtpEndpoint) -> bool:
    """Whether another socket holds the UDP port (FFmpeg reports that only as 'invalid data')."""
    if ipaddress.IPv4Address(endpoint.address).is_multicast:
        return False  # multicast sockets share the port
    for port in (endpoint.port, endpoint.port + 1):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return True
    return False


class RtpH264Receiver:
    """Listens for one RTP H.264 stream on a thread; `take()` gives the newest decoded frame and its stamp
    (its RTP capture time on the `stamp_ns` clock, module docstring).

    status: `listening` (no frame yet), `receiving`, `silent` (no frame for timeout_s), `failed` (the socket
    does not open). Log lines for the owner to publish queue in `logs` as (level, message); `counters` are
    cumulative (frames_decoded, h264_errors, corrupt_frames, stream_timeouts, source_lost, open_failures,
    stamp_reanchors: the RTP timestamps jumped back or drifted more than REANCHOR_S).
    """

    def __init__(self, endpoint: RtpEndpoint, timeout_s: float, stamp_ns: Callable[[], int] = time.time_ns):
        self.endpoint = endpoint
        self.timeout_s = timeout_s
        self.stamp_ns = stamp_ns
        self.status = "listening"
        self.size: tuple[int, int] | None = None
        names = ("frames_decoded", "h264_errors", "corrupt_frames", "stream_timeouts", "source_lost", "open_failures",
                 "stamp_reanchors")
        self.counters: dict[str, int] = dict.fromkeys(names, 0)
        self.logs: queue.SimpleQueue[tuple[str, str]] = queue.SimpleQueue()
        self._newest: tuple[Any, int] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_open_error = ""

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="camera-rtp", daemon=True)
        self._thread.start()

    def take(self) -> tuple[Any, int] | None:
        """The newest frame not taken yet (an av.VideoFrame) and its capture stamp, else None."""
        with self._lock:
            got, self._newest = self._newest, None
        return got

    def stop(self, join_s: float = 2.0) -> None:
        """Ask the thread to end; it closes its socket itself (within POLL_S, PROBE_S while probing)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=join_s)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # --- the receiving thread: it alone touches the container -------------------------------------
    def _count(self, key: str) -> None:
        self.counters[key] += 1

    def _run(self) -> None:
        import av

        while not self._stop.is_set():
            try:
                container = av.open(
                    io.BytesIO(self.endpoint.sdp().encode()),
                    format="sdp",
                    options={"protocol_whitelist": "file,udp,rtp"},
                    timeout=(PROBE_S, min(POLL_S, self.timeout_s)),
                )
            except (av.FFmpegError, OSError) as e:
                self._open_failed(e)
                self._stop.wait(RETRY_S)
                continue
            self._last_open_error = ""
            try:
                self._receive(av, container)
            finally:
                container.close()

    def _open_failed(self, e: Exception) -> None:
        self._count("open_failures")
        why = f"UDP port {self.endpoint.port} or {self.endpoint.port + 1} is in use by another program " \
              "(QGroundControl's video on this computer? give BlueOS's stream a second UDP endpoint for the " \
              "stack)" if port_in_use(self.endpoint) else f"{type(e).__name__}: {e}"
        if why != self._last_open_error:
            self.logs.put(("error", f"RTP H.264 on {self.endpoint} does not open: {why}; "
                                    f"retrying every {RETRY_S:g} s"))
        self._last_open_error = why
        self.status = "failed"

    def _receive(self, av: Any, container: Any) -> None:
        """Decode until no frame for timeout_s (then return: the caller reopens) or a stop."""
        stream = container.streams.video[0]
        stream.codec_context.thread_type = "SLICE"  # frame threads hold frames back (latency, stale frames)
        last_frame = time.monotonic()
        got_any = False
        media = MediaClock(REANCHOR_S)  # fresh per opening: a restarted sender has new RTP timestamps
        while not self._stop.is_set():
            try:
                for packet in container.demux(stream):
                    if self._stop.is_set():
                        return
                    arrival_ns = self.stamp_ns()  # the packet is read, not decoded yet
                    for frame in self._decode(av, stream, packet, media, arrival_ns):
                        last_frame = time.monotonic()
                        if not got_any:
                            got_any = True
                            self._receiving(frame)
                    if time.monotonic() - last_frame >= self.timeout_s:  # packets, but nothing decodable
                        break
                else:
                    self.logs.put(("warning", f"RTP H.264 on {self.endpoint}: the demuxer ended; reopening"))
                    return
            except av.ExitError:  # one read waited POLL_S for a packet
                pass
            except av.FFmpegError as e:
                self.logs.put(("warning", f"RTP H.264 on {self.endpoint}: {type(e).__name__}: {e}; reopening"))
                return
            if time.monotonic() - last_frame >= self.timeout_s:
                self._silent()
                return

    def _decode(self, av: Any, stream: Any, packet: Any, media: MediaClock, arrival_ns: int) -> list[Any]:
        try:
            frames = stream.codec_context.decode(packet)
        except av.FFmpegError:
            self._count("h264_errors")
            return []
        good = []
        for frame in frames:
            if getattr(frame, "is_corrupt", False):
                self._count("corrupt_frames")
                continue
            self._count("frames_decoded")
            reanchors = media.reanchors
            tb = stream.time_base
            stamp = media.stamp(media_ns(frame.pts, tb), arrival_ns, media_ns(getattr(frame, "duration", None), tb))
            if media.reanchors != reanchors:
                self._count("stamp_reanchors")
            with self._lock:
                self._newest = (frame, stamp)
            good.append(frame)
        return good

    def _receiving(self, frame: Any) -> None:
        size = (frame.width, frame.height)
        if self.status != "receiving" or size != self.size:
            self.logs.put(("info", f"receiving RTP H.264 on {self.endpoint}: {size[0]}x{size[1]}"))
        self.size, self.status = size, "receiving"

    def _silent(self) -> None:
        self._count("stream_timeouts")
        if self.status == "receiving":
            self._count("source_lost")
            self.logs.put(("error", f"RTP H.264 on {self.endpoint} stopped: no frame for {self.timeout_s:g} s; "
                                    "still listening"))
        elif self.status != "silent":
            self.logs.put(("error", f"no RTP H.264 frames on {self.endpoint} for {self.timeout_s:g} s: is BlueOS's "
                                    f"video stream sending to this computer, UDP port {self.endpoint.port} "
                                    f"(payload type {self.endpoint.payload_type})? still listening"))
        self.status = "silent"
