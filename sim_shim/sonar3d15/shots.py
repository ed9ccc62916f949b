"""Where the emulator's shots come from: a `.sonar` recording looped at its recorded rate, or a provider.

A source answers `due(now_ns)`: the packets (one RIP2 datagram each) of every shot whose time has come.
Packets are built with wlsonar's `packb`; recorded packets are re-stamped (our clock, sequence ids
continuing across loops) unless `restamp=False`, which sends the recorded bytes as they are.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from wlsonar import range_image_protocol as rip

from sim_shim.sonar3d15.provider import (
    SHOT_RATE_HZ,
    AcousticSettings,
    RangeImageProvider,
    SonarFrame,
    _check,
    default_strengths,
)
from sonar_driver.decode import iter_stream


def _stamp(header: rip.Header, stamp_ns: int, seq: int) -> None:
    header.timestamp.seconds, header.timestamp.nanos = divmod(stamp_ns, 1_000_000_000)
    header.sequence_id = seq % (1 << 32)


def frame_packets(frame: SonarFrame, stamp_ns: int, seq: int, settings: AcousticSettings) -> list[bytes]:
    """The RangeImage and signal-strength bitmap datagrams of one shot, as the sonar sends them."""
    _check(frame)
    h, w = frame.ranges.shape
    common = dict(
        speed_of_sound=settings.speed_of_sound or 1491.0,
        range=settings.range_max_m,
        frequency=5,
        width=w,
        height=h,
        fov_horizontal=frame.fov_h_deg,
        fov_vertical=frame.fov_v_deg,
    )
    ri = rip.RangeImage(image_pixel_scale=frame.scale_m, **common)  # type: ignore[arg-type]
    ri.image_pixel_data.extend(frame.ranges.reshape(-1).tolist())
    _stamp(ri.header, stamp_ns, seq)
    strengths = (
        frame.strengths if frame.strengths is not None else default_strengths(frame.ranges, frame.scale_m)
    )
    bm = rip.BitmapImageGreyscale8(
        type=rip.BitmapImageType.SIGNAL_STRENGTH_IMAGE,
        image_pixel_data=np.ascontiguousarray(strengths, np.uint8).tobytes(),
        **common,
    )  # type: ignore[arg-type]
    _stamp(bm.header, stamp_ns, seq)
    return [rip.packb(ri), rip.packb(bm)]


@dataclass
class _RecShot:
    offset_ns: int  # from the recording's first shot
    messages: list[object]
    raw: list[bytes]


class RecordingSource:
    """Loops a `.sonar` file at its recorded rate. Damaged records in the file are skipped."""

    def __init__(self, path: str | Path, restamp: bool = True):
        data = Path(path).read_bytes()
        shots: dict[int, _RecShot] = {}
        t0: int | None = None
        for rec in iter_stream(data):
            if rec.packet.image is None:
                continue
            raw = data[rec.offset : rec.offset + rec.length]
            msg = rip.unpackb(raw)
            img = rec.packet.image
            t0 = img.device_time_ns if t0 is None else t0
            shot = shots.setdefault(img.sequence_id, _RecShot(img.device_time_ns - t0, [], []))
            shot.messages.append(msg)
            shot.raw.append(raw)
        if not shots:
            raise ValueError(f"{path}: no range images or bitmaps in this recording")
        self.shots = sorted(shots.values(), key=lambda s: s.offset_ns)
        gaps = np.diff([s.offset_ns for s in self.shots])
        period = int(np.median(gaps)) if len(gaps) else int(1e9 / SHOT_RATE_HZ["low-frequency"])
        self.loop_ns = self.shots[-1].offset_ns + max(period, 1)
        self.restamp = restamp
        self.start_ns: int | None = None
        self.index = 0  # position in the schedule since start_ns, across loops
        self.sent = 0  # shots sent: sequence ids continue from the recording's first
        self.first_seq = int(self.shots[0].messages[0].header.sequence_id)  # type: ignore[attr-defined]

    def due(self, now_ns: int, settings: AcousticSettings) -> list[bytes]:
        if self.start_ns is None:
            self.start_ns = now_ns
        out: list[bytes] = []
        n = len(self.shots)
        while True:
            loop, k = divmod(self.index, n)
            t = self.start_ns + loop * self.loop_ns + self.shots[k].offset_ns
            if t > now_ns:
                return out
            shot = self.shots[k]
            if not self.restamp:
                out.extend(shot.raw)
            else:
                for msg in shot.messages:
                    m = type(msg)()
                    m.CopyFrom(msg)  # type: ignore[attr-defined]
                    _stamp(m.header, t, self.first_seq + self.sent)  # type: ignore[attr-defined]
                    out.append(rip.packb(m))  # type: ignore[arg-type]
            self.index += 1
            self.sent += 1
            if now_ns - t > 5 * self.loop_ns:  # far behind (a paused clock): skip ahead, no burst
                self.start_ns, self.index = now_ns, 0

    def reset(self) -> None:
        self.start_ns = None


class ProviderSource:
    """Asks a RangeImageProvider for one image per shot, at the configured mode's shot rate.

    Shots fall on a fixed grid: `origin_ns` + k·period (the simulator passes the time of its first step, when
    it casts its first image; None: the time of the first `due` call). Turning acoustics on (or on again after
    a `reset`) starts at the next grid point, not at the moment they came on, so which simulated times are shot
    does not depend on when a driver's HTTP call happened to land."""

    def __init__(
        self,
        provider: RangeImageProvider,
        rate_hz: Callable[[str], float] | None = None,
        first_seq: int = 1,
        origin_ns: int | None = None,
    ):
        self.provider = provider
        self.rate_hz = rate_hz or (lambda mode: SHOT_RATE_HZ.get(mode, 6.0))
        self.origin_ns = origin_ns
        self.next_ns: int | None = None
        self.seq = first_seq

    def _grid_at_or_after(self, now_ns: int, period: int) -> int:
        assert self.origin_ns is not None
        k = max(0, -(-(now_ns - self.origin_ns) // period))  # ceil
        return self.origin_ns + k * period

    def due(self, now_ns: int, settings: AcousticSettings) -> list[bytes]:
        period = int(1e9 / self.rate_hz(settings.mode))
        if self.origin_ns is None:
            self.origin_ns = now_ns
        if self.next_ns is None:
            self.next_ns = self._grid_at_or_after(now_ns, period)
        if now_ns < self.next_ns:
            return []
        t = self.next_ns
        # far behind (a paused clock): the next grid point after now, no burst
        self.next_ns = t + period if now_ns - t < 5 * period else self._grid_at_or_after(now_ns + 1, period)
        frame = self.provider.next_image(t, settings)
        if frame is None:
            return []
        out = frame_packets(frame, t if frame.stamp_ns is None else frame.stamp_ns, self.seq, settings)
        self.seq += 1
        return out

    def reset(self) -> None:
        self.next_ns = None  # the grid stays: the next shot is the next grid point once acoustics are on again
