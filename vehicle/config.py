"""The `[vehicle]` profile table: MAVLink link, telemetry rates, safety limits, EKF noise, DVL.

Ground-station system id trade-off (`source_system`): ArduSub treats any sender whose sysid equals
SYSID_MYGCS/MAV_GCS_SYSID (default 255) as its GCS. With 255 (our default) our HEARTBEAT feeds ArduSub's
GCS failsafe (if this service dies, the vehicle disarms after FS_GCS_TIMEOUT) and our neutral
MANUAL_CONTROL is accepted, which keeps the pilot-input failsafe quiet in GUIDED. The cost: a second
always-on sender with sysid 255 (QGC, mavlink2rest) masks link loss, so give QGC another sysid or
accept that QGC's heartbeat keeps the vehicle armed. The companion convention (sysid 1, compid 191) is
enough for commands and setpoints, but then MANUAL_CONTROL is dropped: set `pilot_input_failsafe =
false` and FS_PILOT_INPUT = 0 or 1 on the vehicle.
"""

from __future__ import annotations

import math

import msgspec

from vehicle import connection


class SafetyConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    # Geofence in the world frame (NED, m): a polygon [[n, e], ...] if given, else the box.
    geofence_box: list[float] = msgspec.field(
        default_factory=lambda: [-20.0, 20.0, -20.0, 20.0]
    )  # n_min, n_max, e_min, e_max
    geofence_polygon: list[list[float]] = []
    depth_min_m: float = 0.0
    depth_max_m: float = 5.0
    max_speed_h_m_s: float = 0.5
    max_speed_v_m_s: float = 0.3
    max_yaw_rate_rad_s: float = 0.6
    velocity_lookahead_s: float = 1.0  # velocity setpoints may not aim out of the fence within this time
    setpoint_timeout_s: float = 1.0  # a silent mission (no fresh setpoint) triggers hold after this
    surface_after_s: float = 15.0  # from the start of silence or link loss to SURFACE
    disarm_after_s: float = 60.0  # ... to DISARM

    def __post_init__(self) -> None:
        if len(self.geofence_box) != 4 or not (
            self.geofence_box[0] < self.geofence_box[1] and self.geofence_box[2] < self.geofence_box[3]
        ):
            raise ValueError("geofence_box: expected [n_min, n_max, e_min, e_max] with min < max")
        if self.geofence_polygon and (
            len(self.geofence_polygon) < 3 or any(len(p) != 2 for p in self.geofence_polygon)
        ):
            raise ValueError("geofence_polygon: expected at least 3 [n, e] points")
        if not 0.0 <= self.depth_min_m <= self.depth_max_m:
            raise ValueError("depth_min_m: expected 0 <= depth_min_m <= depth_max_m")
        for name in (
            "max_speed_h_m_s",
            "max_speed_v_m_s",
            "max_yaw_rate_rad_s",
            "velocity_lookahead_s",
            "setpoint_timeout_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, found {v}")
        if not 0 <= self.surface_after_s <= self.disarm_after_s:
            raise ValueError("surface_after_s: expected 0 <= surface_after_s <= disarm_after_s")

    def polygon(self) -> list[tuple[float, float]]:
        if self.geofence_polygon:
            return [(float(p[0]), float(p[1])) for p in self.geofence_polygon]
        n0, n1, e0, e1 = self.geofence_box
        return [(n0, e0), (n1, e0), (n1, e1), (n0, e1)]


class EkfConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    accel_noise_m_s2: float = 0.3  # process noise: white acceleration
    yaw_rate_noise_rad_s: float = 0.1
    depth_std_m: float = 0.05
    yaw_std_rad: float = 0.03
    dvl_std_m_s: float = 0.03
    position_std_m: float = 0.2  # LOCAL_POSITION_NED x/y when ArduSub has a position
    command_velocity_std_m_s: float = 0.5  # the commanded velocity as a weak prior
    gate_probability: float = 0.999  # Mahalanobis gate (chi-square quantile per measurement size)
    depth_timeout_s: float = 1.0
    yaw_timeout_s: float = 1.0
    max_position_std_m: float = 2.0  # beyond this the horizontal pose is invalid (dead reckoning too long)
    divergence_rejects: int = 20  # N of one input's last 2N rejected: re-initialise from its next one

    def __post_init__(self) -> None:
        for f in self.__struct_fields__:
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{f}: expected a positive number, found {v}")
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError("gate_probability: expected a probability in (0.5, 1)")


class DvlConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    host: str = "192.168.194.95"  # the A50's fallback address; mDNS waterlinked-dvl.local
    port: int = 16171
    connect_timeout_s: float = 2.0
    reconnect_s: float = 2.0


class VehicleConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    connection: str = "udpin:127.0.0.1:14550"
    baud: int = 115200
    source_system: int = 255  # see the module docstring for the GCS-sysid trade-off
    source_component: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int = 1
    target_component: int = 1
    heartbeat_period_s: float = 1.0
    link_timeout_s: float = 3.0  # no autopilot heartbeat for this long: link lost
    command_timeout_s: float = 0.7  # per try, waiting for the matching COMMAND_ACK
    command_retries: int = 4
    confirm_timeout_s: float = 2.5  # waiting for the heartbeat that confirms an arm or mode change
    rate_request_period_s: float = 10.0  # re-request message rates (another GCS may change them)
    message_rates_hz: dict[str, float] = msgspec.field(
        default_factory=lambda: {
            "ATTITUDE": 20.0,
            "LOCAL_POSITION_NED": 10.0,
            "SCALED_PRESSURE2": 5.0,
            "VFR_HUD": 5.0,
            "SYS_STATUS": 2.0,
            "EKF_STATUS_REPORT": 2.0,
        }
    )
    setpoint_period_s: float = 0.2  # re-send the GUIDED target; well under ArduSub's 3 s velocity timeout
    pilot_input_failsafe: bool = True  # the vehicle has FS_PILOT_INPUT on: stream neutral MANUAL_CONTROL
    manual_control_period_s: float = 0.1
    state_period_s: float = 0.1  # vehicle/state
    pose_period_s: float = 0.05  # nav/pose and tf
    surface_pressure_pa: float | None = None  # None: the vehicle's BARO2_GND_PRESS, else 101325
    baro_spec_grav: float | None = None  # None: the vehicle's BARO_SPEC_GRAV, else 1.0
    safety: SafetyConfig = msgspec.field(default_factory=SafetyConfig)
    ekf: EkfConfig = msgspec.field(default_factory=EkfConfig)
    dvl: DvlConfig | None = None

    def __post_init__(self) -> None:
        try:
            connection.parse(self.connection, self.baud)
        except connection.ConnectionStringError as e:
            raise ValueError(f"connection: {e}") from None
        for f in ("source_system", "target_system"):
            if not 1 <= getattr(self, f) <= 255:
                raise ValueError(f"{f}: expected 1-255, found {getattr(self, f)}")
        for f in ("source_component", "target_component"):
            if not 0 <= getattr(self, f) <= 255:
                raise ValueError(f"{f}: expected 0-255, found {getattr(self, f)}")
        for f in (
            "heartbeat_period_s",
            "link_timeout_s",
            "command_timeout_s",
            "confirm_timeout_s",
            "rate_request_period_s",
            "setpoint_period_s",
            "manual_control_period_s",
            "state_period_s",
            "pose_period_s",
        ):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{f}: expected a positive number, found {v}")
        if self.setpoint_period_s >= 3.0:
            raise ValueError("setpoint_period_s: must be under ArduSub's 3 s GUIDED velocity timeout")
        if self.command_retries < 1:
            raise ValueError("command_retries: expected at least 1")
        from vehicle.telemetry import MESSAGE_IDS

        for name, hz in self.message_rates_hz.items():
            if name not in MESSAGE_IDS:
                raise ValueError(f"message_rates_hz: unknown MAVLink message {name!r}")
            if not (math.isfinite(hz) and hz >= 0):
                raise ValueError(f"message_rates_hz: {name}: expected a rate >= 0, found {hz}")
