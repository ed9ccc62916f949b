"""ArduSub's telemetry stream groups, their default rates, and per-message interval control.

REQUEST_DATA_STREAM sets a group's rate; SET_MESSAGE_INTERVAL overrides one message (-1 off, 0 default).
`due(now)` yields the message names to send now; the autopilot builds them.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# group name, REQUEST_DATA_STREAM id (MAV_DATA_STREAM), parameter holding its default rate, messages
GROUPS: dict[str, tuple[int, str, tuple[str, ...]]] = {
    "RAW_SENS": (
        mavlink.MAV_DATA_STREAM_RAW_SENSORS, "SR0_RAW_SENS", ("RAW_IMU", "SCALED_PRESSURE", "SCALED_PRESSURE2")
    ),
    "EXT_STAT": (
        mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
        "SR0_EXT_STAT",
        (
            "SYS_STATUS",
            "POWER_STATUS",
            "MEMINFO",
            "MISSION_CURRENT",
            "GPS_RAW_INT",
            "NAV_CONTROLLER_OUTPUT",
            "NAMED_VALUE_FLOAT",
        ),
    ),
    "RC_CHAN": (mavlink.MAV_DATA_STREAM_RC_CHANNELS, "SR0_RC_CHAN", ("SERVO_OUTPUT_RAW", "RC_CHANNELS")),
    "POSITION": (mavlink.MAV_DATA_STREAM_POSITION, "SR0_POSITION", ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")),
    "EXTRA1": (mavlink.MAV_DATA_STREAM_EXTRA1, "SR0_EXTRA1", ("ATTITUDE", "AHRS2")),
    "EXTRA2": (mavlink.MAV_DATA_STREAM_EXTRA2, "SR0_EXTRA2", ("VFR_HUD",)),
    "EXTRA3": (
        mavlink.MAV_DATA_STREAM_EXTRA3,
        "SR0_EXTRA3",
        ("AHRS", "SYSTEM_TIME", "DISTANCE_SENSOR", "BATTERY_STATUS", "EKF_STATUS_REPORT", "VIBRATION"),
    ),
}
STREAM_IDS = {sid: name for name, (sid, _, _) in GROUPS.items()}
GROUP_OF = {msg: g for g, (_, _, msgs) in GROUPS.items() for msg in msgs}
MAV_DATA_STREAM_ALL = mavlink.MAV_DATA_STREAM_ALL


class Streams:
    def __init__(self, params: dict[str, float], msg_ids: dict[str, int]):
        self.group_hz = {g: float(params.get(p, 0.0)) for g, (_, p, _) in GROUPS.items()}
        self.msg_ids = msg_ids  # message name -> id
        self.names = {v: k for k, v in msg_ids.items()}
        self.override_us: dict[str, int] = {}  # message name -> interval µs (-1 off)
        self.next_due: dict[str, float] = {}

    def request_stream(self, stream_id: int, rate_hz: float, start: bool) -> None:
        groups = list(GROUPS) if stream_id == MAV_DATA_STREAM_ALL else [STREAM_IDS.get(stream_id, "")]
        for g in groups:
            if g in self.group_hz:
                self.group_hz[g] = float(rate_hz) if start else 0.0
                for m in GROUPS[g][2]:
                    self.next_due.pop(m, None)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        name = self.names.get(int(msg_id))
        if name is None:
            return False
        if interval_us == 0:
            self.override_us.pop(name, None)
        else:
            self.override_us[name] = int(interval_us)
        self.next_due.pop(name, None)
        return True

    def interval_s(self, name: str) -> float | None:
        if name in self.override_us:
            us = self.override_us[name]
            return None if us < 0 else max(us, 1000) / 1e6
        g = GROUP_OF.get(name)
        hz = self.group_hz.get(g, 0.0) if g else 0.0
        return 1.0 / hz if hz > 0 else None

    def due(self, now_s: float) -> list[str]:
        out = []
        for name in list(GROUP_OF) + [n for n in self.override_us if n not in GROUP_OF]:
            iv = self.interval_s(name)
            if iv is None:
                continue
            nxt = self.next_due.get(name)
            if nxt is None or now_s >= nxt:
                out.append(name)
                base = now_s if nxt is None or now_s - nxt > iv else nxt
                self.next_due[name] = base + iv
        return out
