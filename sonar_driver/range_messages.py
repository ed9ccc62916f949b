"""The driver's pure core: datagrams in (with their receive time), bus messages and counters out.

Each range image is published at once on `sonar/range_image`; its point cloud waits (up to
`strength_wait_s`) for the signal-strength bitmap of the same shot, which the sonar sends right after
it, so the `strength` field can be filled. No sockets, no clocks: time comes in as arguments.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from bus import messages
from sonar_driver import points
from sonar_driver.decode import ERROR_KINDS, Packet, SonarImage, decode_datagram
from sonar_driver.tracking import ClockMapper, SequenceTracker


def frequency_mode(fov_h_deg: float) -> str:
    # The `frequency` field's meaning is unknown (fact sheet §11.3); the FOV tells the mode: LF 90°, HF 40°.
    return "low-frequency" if fov_h_deg > 65 else "high-frequency"


def to_message(img: SonarImage, stamp_ns: int) -> messages.RangeImage:
    import math

    return messages.RangeImage(
        stamp_ns=stamp_ns,
        sequence_id=img.sequence_id,
        width=img.width,
        height=img.height,
        fov_h_rad=math.radians(img.fov_h_deg),
        fov_v_rad=math.radians(img.fov_v_deg),
        scale_m=img.scale_m,
        pixels=img.pixels.astype("<u2").tobytes(),
        frequency_mode=frequency_mode(img.fov_h_deg),
        device_time_ns=img.device_time_ns,
    )


@dataclass
class _Pending:
    image: SonarImage
    stamp_ns: int
    recv_ns: int
    strength: SonarImage | None = None


@dataclass
class SonarCore:
    publish_points: bool = True
    strength_wait_s: float = 0.5
    counters: Counter[str] = field(default_factory=Counter)
    last_error: str = ""
    last_packet_ns: int | None = None  # receive time of the last valid packet
    last_latency_ms: float | None = None

    def __post_init__(self) -> None:
        self.clock = ClockMapper()
        self.seq = {"range_image": SequenceTracker(), "bitmap": SequenceTracker()}
        self._pending: dict[int, _Pending] = {}
        self._bitmaps: dict[int, SonarImage] = {}  # strength bitmaps that came before their range image

    def feed(self, data: bytes, recv_ns: int) -> list[tuple[str, Any]]:
        """Handle one datagram; returns (topic, message) pairs to publish."""
        self.counters["datagrams"] += 1
        pk = decode_datagram(data)
        return self.feed_packet(pk, recv_ns)

    def feed_packet(self, pk: Packet, recv_ns: int) -> list[tuple[str, Any]]:
        if pk.kind in ERROR_KINDS:
            self.counters[pk.kind] += 1
            self.counters["bad_packets"] += 1
            self.last_error = f"{pk.kind}: {pk.error}"
            return []
        self.counters[pk.kind] += 1
        self.last_packet_ns = recv_ns
        if pk.image is None:  # imu and unknown types: counted, nothing to publish
            return []
        img = pk.image
        verdict, missing = self.seq[img.kind].observe(img.sequence_id)
        self.counters[f"seq_{verdict}"] += 1
        if missing:
            self.counters["seq_missing"] += missing
        if verdict == "duplicate":
            return []
        stamp = self.clock.map(img.device_time_ns, recv_ns)
        self.last_latency_ms = max(recv_ns - stamp, 0) / 1e6
        out: list[tuple[str, Any]] = []
        if img.kind == "range_image":
            out.append(("sonar/range_image", to_message(img, stamp)))
            if self.publish_points:
                pend = _Pending(img, stamp, recv_ns, self._bitmaps.pop(img.sequence_id, None))
                if pend.strength is not None:
                    out.append(self._cloud(pend))
                else:
                    self._pending[img.sequence_id] = pend
        elif img.bitmap_type == 0 and self.publish_points:
            pend_r = self._pending.pop(img.sequence_id, None)
            if pend_r is not None:
                pend_r.strength = img
                out.append(self._cloud(pend_r))
            else:
                self._bitmaps[img.sequence_id] = img
                while len(self._bitmaps) > 8:
                    self._bitmaps.pop(next(iter(self._bitmaps)))
        out.extend(self.flush(recv_ns))
        return out

    def flush(self, now_ns: int, force: bool = False) -> list[tuple[str, Any]]:
        """Point clouds of range images whose bitmap did not come in time (strength 0)."""
        out = []
        for seq in list(self._pending):
            pend = self._pending[seq]
            if force or now_ns - pend.recv_ns >= self.strength_wait_s * 1e9 or len(self._pending) > 4:
                del self._pending[seq]
                self.counters["points_without_strength"] += 1
                out.append(self._cloud(pend))
        return out

    def _cloud(self, pend: _Pending) -> tuple[str, Any]:
        return "sonar/points", points.point_cloud(pend.image, pend.stamp_ns, pend.strength)
