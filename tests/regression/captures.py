"""The real captures as streams of bus messages, through our decoders (no bus, no clock).

- `../shared/data/sonar3d15/ship_short.sonar`: a real Water Linked Sonar 3D-15 capture from
  waterlinked/wlsonar (tests/data/ship_short.sonar at 250a186835277bc17ab80171080402359946e334), MIT
  licence, Copyright (c) 2026 Water Linked. Through `sonar_driver.range_messages.SonarCore` → `sonar/range_image`
  and `sonar/points`.
- `../shared/data/ardusub/small.tlog`: a real ArduSub 4.1.1 telemetry log from
  clydemcqueen/ardusub_log_tools (testing/small.tlog at 2b7c8b137e265b2fc3d75659390628ede9b5b6aa), MIT
  licence, Copyright (c) 2023-2025 Clyde McQueen. Through `vehicle.telemetry.TelemetryDecoder` →
  one `vehicle/state` per autopilot heartbeat, stamped with the tlog's time.

Receive times are derived from the data (the sonar's device time plus a fixed 30 ms, the tlog's own
timestamps), so every run gives the same stream. Stamps become strings so the comparison is exact.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from mission import bus_messages
from sonar_driver.decode import iter_stream
from sonar_driver.range_messages import SonarCore
from vehicle.telemetry import TelemetryDecoder

SHARED = Path(__file__).resolve().parents[3] / "shared"
SONAR = SHARED / "data" / "sonar3d15" / "ship_short.sonar"
TLOG = SHARED / "data" / "ardusub" / "small.tlog"
RECV_DELAY_NS = 30_000_000


def _stamped(d: dict[str, Any]) -> dict[str, Any]:
    d["stamp"] = str(d.pop("stamp_ns"))
    return d


def _range_image(msg: Any) -> dict[str, Any]:
    d = _stamped(msgspec.to_builtins(msg))
    px = np.frombuffer(msg.pixels, "<u2")
    d["pixels"] = {"sha256": hashlib.sha256(msg.pixels).hexdigest(), "valid": int((px > 0).sum()),
                   "mean": round(float(px.mean()), 6)}
    return d


def _cloud(msg: Any) -> dict[str, Any]:
    pts = bus_messages.cloud_xyz(msg)
    names = [f.name for f in msg.fields]
    return {"stamp": str(msg.timestamp.ToNanoseconds()), "frame_id": msg.frame_id, "fields": names,
            "point_stride": msg.point_stride, "n": int(pts.shape[0]),
            "mean": [round(float(v), 6) for v in pts.mean(axis=0)],
            "min": [round(float(v), 6) for v in pts.min(axis=0)],
            "max": [round(float(v), 6) for v in pts.max(axis=0)]}


def sonar_stream(path: Path = SONAR) -> dict[str, list[Any]]:
    core = SonarCore()
    out: dict[str, list[Any]] = {"sonar/range_image": [], "sonar/points": []}
    recv = 0
    for rec in iter_stream(path.read_bytes()):
        img = rec.packet.image
        if img is not None:
            recv = max(recv, img.device_time_ns + RECV_DELAY_NS)
        for topic, msg in core.feed_packet(rec.packet, recv):
            out[topic].append(_range_image(msg) if topic == "sonar/range_image" else _cloud(msg))
    for _topic, msg in core.flush(recv, force=True):
        out["sonar/points"].append(_cloud(msg))
    out["sonar/counters"] = [dict(sorted(core.counters.items()))]
    return out


def tlog_stream(path: Path = TLOG) -> dict[str, list[Any]]:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    dec = TelemetryDecoder(1, 1)
    states: list[Any] = []
    events: list[Any] = []
    try:
        while (msg := log.recv_match()) is not None:
            t_ns = int(round(float(getattr(msg, "_timestamp", 0.0)) * 1e6)) * 1000
            for ev in dec.feed(msg, t_ns):
                events.append({"stamp": str(t_ns), "event": ev})
            if msg.get_type() == "HEARTBEAT" and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1):
                states.append(_stamped(msgspec.to_builtins(dec.state(t_ns, True))))
    finally:
        log.close()
    return {"vehicle/state": states, "vehicle/events": events}
