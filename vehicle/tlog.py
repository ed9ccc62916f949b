"""Summarise a QGroundControl/BlueOS `.tlog` with the telemetry decoder: duration, the autopilot's mode
and armed transitions, message rates per type, bad-CRC count, depth range."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vehicle.telemetry import TelemetryDecoder

MIN_STREAM_MESSAGES = 5
MIN_STREAM_SPAN_S = 2.0


class TlogError(ValueError):
    pass


@dataclass
class TlogSummary:
    path: str
    duration_s: float = 0.0
    messages: int = 0
    modes: list[str] = field(default_factory=list)
    armed_transitions: list[dict[str, Any]] = field(default_factory=list)
    bad_packets: int = 0
    rates_hz: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    depth_range_m: tuple[float, float] | None = None
    lost_packets: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "duration_s": round(self.duration_s, 3),
            "messages": self.messages,
            "modes": self.modes,
            "armed_transitions": self.armed_transitions,
            "bad_packets": self.bad_packets,
            "lost_packets": self.lost_packets,
            "rates_hz": self.rates_hz,
            "depth_range_m": list(self.depth_range_m) if self.depth_range_m else None,
        }


def summarise(path: str | os.PathLike[str], target_system: int = 1, target_component: int = 1) -> TlogSummary:
    from pymavlink import mavutil

    p = Path(path)
    if not p.is_file():
        raise TlogError(f"{p}: no such file")
    if p.stat().st_size < 10:
        raise TlogError(f"{p}: too short to be a tlog")
    log = mavutil.mavlink_connection(str(p), dialect="ardupilotmega", robust_parsing=True)
    dec = TelemetryDecoder(target_system, target_component)
    out = TlogSummary(str(p))
    first_t: float | None = None
    last_t = 0.0
    times: dict[str, list[float]] = {}
    dmin, dmax = float("inf"), float("-inf")
    try:
        while (msg := log.recv_match()) is not None:
            t = float(getattr(msg, "_timestamp", 0.0))
            first_t = t if first_t is None else first_t
            last_t = max(last_t, t)
            out.messages += 1
            for ev in dec.feed(msg, int(t * 1e9)):
                if ev in ("armed", "disarmed"):
                    out.armed_transitions.append({"t_s": round(t - first_t, 3), "armed": ev == "armed"})
                elif ev.startswith("mode ") and (not out.modes or out.modes[-1] != ev[5:]):
                    out.modes.append(ev[5:])
            typ = msg.get_type()
            if typ != "BAD_DATA" and (msg.get_srcSystem(), msg.get_srcComponent()) == (
                target_system,
                target_component,
            ):
                times.setdefault(typ, []).append(t)
                if typ in ("SCALED_PRESSURE2", "VFR_HUD") and dec.depth_m is not None:
                    dmin, dmax = min(dmin, dec.depth_m), max(dmax, dec.depth_m)
    finally:
        log.close()
    if out.messages == 0 or first_t is None:
        raise TlogError(f"{p}: no MAVLink messages found (not a tlog?)")
    # the first heartbeat's "armed"/"disarmed" is the initial state, not a transition
    if out.armed_transitions:
        out.armed_transitions = out.armed_transitions[1:]
    out.duration_s = last_t - first_t
    out.bad_packets = dec.bad_crc
    out.lost_packets = dec.lost
    # a rate means something for a stream; one-offs (ACKs, AUTOPILOT_VERSION) only get a count
    out.rates_hz = {
        k: round((len(v) - 1) / (v[-1] - v[0]), 3)
        for k, v in sorted(times.items())
        if len(v) >= MIN_STREAM_MESSAGES and v[-1] - v[0] >= MIN_STREAM_SPAN_S
    }
    out.counts = {k: len(v) for k, v in sorted(times.items())}
    out.depth_range_m = (round(dmin, 3), round(dmax, 3)) if dmin <= dmax else None
    return out
