"""Telemetry decoder: pymavlink messages from ArduSub → `VehicleState` (pure: time comes with each message).

Armed state, mode, system status, status texts and failsafes are the autopilot state's
(vehicle/autopilot_state.py): in the vehicle service the link's thread feeds that one record and this decoder
reads it; on its own (a .tlog, the regression captures) the decoder owns a record and feeds it. Depth is
ArduSub's own formula on SCALED_PRESSURE2 (the Bar30, baro instance 1),
`(press_abs·100 − P_surface) / (9800·SG)`, with VFR_HUD.alt (−depth) as the fallback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as _mav  # noqa: E402,I001

from bus.frames import euler_from_quat
from bus.messages import LinkStats, VehicleState
from vehicle import connection as _connection  # noqa: F401  (MAVLINK20 before pymavlink)
from vehicle.autopilot_state import TEXT_FAILSAFES, AutopilotState
from vehicle.config import BARO_SPEC_GRAV_RANGE, SURFACE_PRESSURE_RANGE_PA
from vehicle.mavlink_ids import MESSAGE_IDS

DEFAULT_SURFACE_PA = 101325.0
DEPTH_FRESH_NS = 2_000_000_000  # SCALED_PRESSURE2 older than this: fall back to VFR_HUD
ALTITUDE_FRESH_NS = 2_000_000_000  # a rangefinder reading older than this is no altitude
DOWNWARD = _mav.MAV_SENSOR_ROTATION_PITCH_270
EKF_POS_REL, EKF_POS_ABS, EKF_CONST_POS = _mav.EKF_POS_HORIZ_REL, _mav.EKF_POS_HORIZ_ABS, _mav.EKF_CONST_POS_MODE
# Autopilot parameters used in computations, with the range they must lie in (else they are not used).
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "BARO_SPEC_GRAV": BARO_SPEC_GRAV_RANGE,
    "BARO2_GND_PRESS": SURFACE_PRESSURE_RANGE_PA,
}
__all__ = ["TEXT_FAILSAFES", "TelemetryDecoder", "BootClock", "MESSAGE_IDS"]


@dataclass
class Attitude:
    stamp_ns: int
    roll: float
    pitch: float
    yaw: float
    yaw_rate: float


@dataclass
class LocalPosition:
    stamp_ns: int
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]


class BootClock:
    """The autopilot's boot time (`time_boot_ms`) on this process's clock, so that a measurement is stamped
    when it was taken, not when a burst of datagrams was read. The offset is the smallest receive-minus-boot
    time seen (the least-delayed message); a boot time that goes back (a reboot) starts it afresh."""

    def __init__(self) -> None:
        self.offset_ns: int | None = None
        self._last_ms: int | None = None

    def stamp(self, recv_ns: int, boot_ms: int) -> int:
        if recv_ns <= 0:
            return recv_ns  # a followed clock before its first tick: nothing to map onto yet
        if self._last_ms is not None and boot_ms < self._last_ms - 1000:
            self.offset_ns = None
        self._last_ms = boot_ms
        off = recv_ns - boot_ms * 1_000_000
        if self.offset_ns is None or off < self.offset_ns:
            self.offset_ns = off
        return boot_ms * 1_000_000 + self.offset_ns


class TelemetryDecoder:
    def __init__(
        self,
        target_system: int = 1,
        target_component: int = 1,
        surface_pressure_pa: float | None = None,
        baro_spec_grav: float | None = None,
        autopilot: AutopilotState | None = None,
    ):
        """`autopilot`: the record someone else feeds (the link); None: this decoder owns and feeds its own."""
        self.target = (target_system, target_component)
        self.feeds_autopilot = autopilot is None
        self.autopilot = autopilot if autopilot is not None else AutopilotState(target=self.target)
        self.cfg_surface_pa = surface_pressure_pa
        self.cfg_spec_grav = baro_spec_grav
        self.params: dict[str, float] = {}
        self.attitude: Attitude | None = None
        self.depth_m: float | None = None
        self.depth_source = ""
        self.depth_stamp_ns: int | None = None
        self._press_stamp_ns: int | None = None
        self.local: LocalPosition | None = None
        self.altitude_m: float | None = None
        self.altitude_stamp_ns: int | None = None
        self.position_ok = False
        self.battery_v: float | None = None
        self.battery_pct: float | None = None
        self.packets = 0
        self.lost = 0
        self.bad_crc = 0
        self.rejected = 0  # messages with a NaN or inf field, or a used parameter out of range: not used
        self._seq: int | None = None
        self.counts: dict[str, int] = {}

    # the autopilot state, as read from its one record (the rest of it: `self.autopilot`)
    @property
    def armed(self) -> bool:
        return self.autopilot.armed is True

    @property
    def mode(self) -> str:
        return self.autopilot.mode_name

    @property
    def last_heartbeat_ns(self) -> int | None:
        return self.autopilot.heartbeat_ns

    def surface_pressure_pa(self) -> float:
        if self.cfg_surface_pa is not None:
            return self.cfg_surface_pa
        return self.params.get("BARO2_GND_PRESS") or DEFAULT_SURFACE_PA

    def spec_grav(self) -> float:
        if self.cfg_spec_grav is not None:
            return self.cfg_spec_grav
        return self.params.get("BARO_SPEC_GRAV") or 1.0

    def depth_from_pressure(self, press_abs_hpa: float) -> float:
        return (press_abs_hpa * 100.0 - self.surface_pressure_pa()) / (9800.0 * self.spec_grav())

    def feed(self, msg: Any, t_ns: int) -> list[str]:
        """Take one message received at t_ns; returns events ('armed', 'disarmed', 'mode GUIDED', texts)."""
        typ = msg.get_type()
        if typ == "BAD_DATA":
            self.bad_crc += 1
            return []
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src != self.target:
            return []
        self.packets += 1
        self.counts[typ] = self.counts.get(typ, 0) + 1
        seq = msg.get_seq()
        if self._seq is not None:
            gap = (seq - self._seq - 1) % 256
            if gap < 128:  # bigger gaps are reorders or a reboot, not loss
                self.lost += gap
        self._seq = seq
        if typ in ("HEARTBEAT", "STATUSTEXT"):  # the autopilot state's: fed here only where nobody else does
            return (self.autopilot.feed(msg, t_ns) or []) if self.feeds_autopilot else []
        handler = getattr(self, f"_on_{typ.lower()}", None)
        if handler is None:
            return []
        if not _all_finite(msg):  # NaN/inf never reaches the state (msgspec would publish it as null)
            self.rejected += 1
            return []
        return handler(msg, t_ns) or []

    def _on_attitude(self, msg: Any, t_ns: int) -> None:
        self.attitude = Attitude(t_ns, float(msg.roll), float(msg.pitch), float(msg.yaw), float(msg.yawspeed))

    def _on_attitude_quaternion(self, msg: Any, t_ns: int) -> None:
        r, p, y = euler_from_quat((float(msg.q2), float(msg.q3), float(msg.q4), float(msg.q1)))
        self.attitude = Attitude(t_ns, r, p, y, float(msg.yawspeed))

    def _on_scaled_pressure2(self, msg: Any, t_ns: int) -> None:
        self.depth_m = self.depth_from_pressure(float(msg.press_abs))
        self.depth_source, self.depth_stamp_ns, self._press_stamp_ns = "SCALED_PRESSURE2", t_ns, t_ns

    def _on_vfr_hud(self, msg: Any, t_ns: int) -> None:
        if self._press_stamp_ns is None or t_ns - self._press_stamp_ns > DEPTH_FRESH_NS:
            self.depth_m, self.depth_source, self.depth_stamp_ns = -float(msg.alt), "VFR_HUD", t_ns

    def _on_distance_sensor(self, msg: Any, t_ns: int) -> None:
        """A downward rangefinder (orientation 25, PITCH_270: a Ping sonar, or a DVL through BlueOS), in cm;
        readings at or outside the sensor's own limits are no reading."""
        if int(msg.orientation) != DOWNWARD:
            return
        cm, lo, hi = int(msg.current_distance), int(msg.min_distance), int(msg.max_distance)
        self.altitude_m = cm / 100.0 if lo < cm < hi else None
        self.altitude_stamp_ns = t_ns

    def _on_local_position_ned(self, msg: Any, t_ns: int) -> None:
        self.local = LocalPosition(
            t_ns, (float(msg.x), float(msg.y), float(msg.z)), (float(msg.vx), float(msg.vy), float(msg.vz))
        )

    def _on_ekf_status_report(self, msg: Any, t_ns: int) -> None:
        f = int(msg.flags)
        self.position_ok = bool(f & (EKF_POS_REL | EKF_POS_ABS)) and not f & EKF_CONST_POS

    def _on_sys_status(self, msg: Any, t_ns: int) -> None:
        if msg.voltage_battery not in (0, 65535):
            self.battery_v = msg.voltage_battery / 1000.0
        self.battery_pct = None if msg.battery_remaining < 0 else float(msg.battery_remaining)

    def _on_param_value(self, msg: Any, t_ns: int) -> None:
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name, value = pid.rstrip("\x00"), float(msg.param_value)
        lo_hi = PARAM_RANGES.get(name)
        if lo_hi is not None and not lo_hi[0] <= value <= lo_hi[1]:
            self.rejected += 1  # e.g. BARO_SPEC_GRAV 1e-6 would make every depth 10 km
            return
        self.params[name] = value

    def state(self, now_ns: int, link_up: bool) -> VehicleState:
        att = self.attitude
        ap = self.autopilot
        return VehicleState(
            stamp_ns=now_ns,
            armed=ap.armed is True,
            mode=ap.mode_name,
            depth_m=self.depth_m,
            depth_source=self.depth_source,
            altitude_m=self.altitude_m
            if self.altitude_stamp_ns is not None and now_ns - self.altitude_stamp_ns <= ALTITUDE_FRESH_NS
            else None,
            roll=att.roll if att else 0.0,
            pitch=att.pitch if att else 0.0,
            yaw=att.yaw if att else 0.0,
            battery_v=self.battery_v,
            battery_pct=self.battery_pct,
            leak=ap.leak,
            failsafe=ap.failsafe_list(),
            status_text=ap.status_text,
            link=LinkStats(
                up=link_up,
                packets=self.packets,
                lost=self.lost,
                bad_crc=self.bad_crc,
                heartbeat_age_s=ap.heartbeat_age_s(now_ns),
            ),
        )


def _all_finite(msg: Any) -> bool:
    """Every float field (and float array element) of a pymavlink message is finite."""
    for name in msg.get_fieldnames():
        v = getattr(msg, name, None)
        if isinstance(v, float):
            if not math.isfinite(v):
                return False
        elif isinstance(v, list) and not all(math.isfinite(x) for x in v if isinstance(x, float)):
            return False
    return True
