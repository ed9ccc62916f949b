"""The autopilot's state as its own messages report it: one record, one decoder.

`AutopilotState.feed(msg, t_ns)` is the only code that reads ArduSub's HEARTBEAT (armed, mode, system status,
when it was last heard) and STATUSTEXT (the last text, the failsafes and the leak it announces). The link's
thread feeds it as each message comes off the wire, before the message is queued for the service; the link
(link up/lost, command confirmation, the setpoint stream in GUIDED), the telemetry decoder's `vehicle/state`
and the service's safety all read this one record. A standalone `TelemetryDecoder` (a .tlog, the regression
captures) owns and feeds its own.

Only the autopilot's own heartbeat (target sysid/compid, type SUBMARINE) counts: BlueOS's 1/194 heartbeat has
base_mode 128 and ground stations' have custom_mode 0, and neither decides anything.

The record is written on one thread and read on others: each field is one attribute store, so a reader sees
each value whole (a reader may see the mode of one heartbeat and the armed flag of the next, as any reader of
a stream may). `dropped` counts messages the link could not queue for the service (a full receive queue).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle import modes

TEXT_FAILSAFES = {
    "lost manual control": "pilot_input",
    "heartbeat lost": "gcs",
    "leak detected": "leak",
    "ekf bad": "ekf",
    "depth sensor error": "depth_sensor",
    "battery": "battery",
}
TEXTS_KEPT = 200  # the newest STATUSTEXTs kept, with their receive times


@dataclass
class AutopilotState:
    target: tuple[int, int] = (1, 1)
    armed: bool | None = None  # None until the first heartbeat
    mode: int | None = None  # custom_mode, None until the first heartbeat
    system_status: int = 0  # MAV_STATE
    heartbeat_ns: int | None = None  # when the last heartbeat came (None: never, or before a followed clock ran)
    heartbeats: int = 0
    failsafes: set[str] = field(default_factory=set)
    leak: bool = False
    status_text: str = ""
    last_text: tuple[float, str] = (0.0, "")  # (time.monotonic(), text): the reason a command was refused
    texts: deque[tuple[int, str]] = field(default_factory=lambda: deque(maxlen=TEXTS_KEPT))
    dropped: int = 0  # messages a full receive queue dropped

    def ours(self, msg: Any) -> bool:
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self.target

    def feed(self, msg: Any, t_ns: int) -> list[str] | None:
        """Take one message received at t_ns. None: not an autopilot-state message (not ours, or another type);
        else the events it caused ('armed', 'disarmed', 'mode GUIDED', 'text …'), maybe none."""
        typ = msg.get_type()
        if typ not in ("HEARTBEAT", "STATUSTEXT") or not self.ours(msg):
            return None
        if typ == "HEARTBEAT":
            return self._heartbeat(msg, t_ns)
        return self._statustext(msg, t_ns)

    def _heartbeat(self, msg: Any, t_ns: int) -> list[str]:
        if msg.type != modes.MAV_TYPE_SUBMARINE:
            return []
        events = []
        armed = bool(msg.base_mode & modes.SAFETY_ARMED)
        if armed != self.armed:
            events.append("armed" if armed else "disarmed")
        if msg.custom_mode != self.mode:
            events.append(f"mode {modes.name_of(msg.custom_mode)}")
        self.armed, self.mode = armed, int(msg.custom_mode)
        self.system_status = int(msg.system_status)
        if self.system_status != mavlink.MAV_STATE_CRITICAL:
            self.failsafes.discard("pilot_input")
            self.failsafes.discard("gcs")
        self.heartbeat_ns = t_ns or None  # a followed clock before its first tick: no time to judge it by
        self.heartbeats += 1
        return events

    def _statustext(self, msg: Any, t_ns: int) -> list[str]:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = text.rstrip("\x00")
        self.status_text = text
        self.last_text = (time.monotonic(), text)
        self.texts.append((t_ns, text))
        low = text.lower()
        for pat, name in TEXT_FAILSAFES.items():
            if pat in low:
                self.failsafes.add(name)
                if name == "leak":
                    self.leak = True
        return [f"text {text}"]

    @property
    def mode_name(self) -> str:
        return "UNKNOWN" if self.mode is None else modes.name_of(self.mode)

    def heartbeat_age_s(self, now_ns: int) -> float | None:
        return None if self.heartbeat_ns is None else (now_ns - self.heartbeat_ns) / 1e9

    def failsafe_list(self) -> list[str]:
        """The failsafes to report: those the texts announced, or "critical" when the heartbeat says CRITICAL
        with no text naming why."""
        critical = self.system_status == mavlink.MAV_STATE_CRITICAL and not self.failsafes
        return sorted(self.failsafes | ({"critical"} if critical else set()))
