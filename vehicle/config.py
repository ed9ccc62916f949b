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
from typing import ClassVar

import msgspec

from bus.errors import ProfileError
from bus.limits import Range, check_ranges, finite_points, polygon_area
from vehicle import connection, signing
from vehicle.mavlink_ids import MESSAGE_IDS

MAX_DEPTH_M = 300.0  # the depth band may not reach past the BlueROV2 Heavy's rated depth
FENCE_BOUND_M = 1000.0  # geofence coordinates (world frame, NED) stay within this of the origin
MIN_FENCE_AREA_M2 = 0.01  # a fence must enclose at least this much (a zero-area fence holds nothing)
BARO_SPEC_GRAV_RANGE = (0.9, 1.1)  # water's specific gravity: fresh 1.00, sea about 1.025
SURFACE_PRESSURE_RANGE_PA = (80_000.0, 120_000.0)  # air pressure at the water surface
MAX_MESSAGE_RATE_HZ = 100.0  # ArduSub streams at most at its main loop rate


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
    # A mission velocity goes to the autopilot as a position target this far ahead of the vehicle (1 / the
    # autopilot's horizontal position gain), and a yaw rate as a heading this far ahead (docs/vehicle.md).
    carrot_lead_s: float = 1.0 / 3.0
    carrot_lead_v_s: float = 1.25  # the same for depth (1 / the vertical position gain)
    yaw_lead_s: float = 1.0 / 1.5
    setpoint_timeout_s: float = 1.0  # a silent mission (no fresh setpoint) triggers hold after this
    surface_after_s: float = 15.0  # from the start of silence or link loss to SURFACE
    disarm_after_s: float = 60.0  # ... to DISARM

    # Physical ranges, checked at load: a BlueROV2 Heavy is rated to 300 m (aluminium tubes) and makes
    # about 1.5 m/s flat out; timeouts stay within what a safety ladder means. Fence coordinates: finite,
    # within FENCE_BOUND_M of the origin, enclosing at least MIN_FENCE_AREA_M2.
    RANGES: ClassVar[dict[str, Range]] = {
        "depth_min_m": (0.0, MAX_DEPTH_M, False, "m"),
        "depth_max_m": (0.0, MAX_DEPTH_M, False, "m"),
        "max_speed_h_m_s": (0.0, 1.5, True, "m/s"),
        "max_speed_v_m_s": (0.0, 1.5, True, "m/s"),
        "max_yaw_rate_rad_s": (0.0, math.pi, True, "rad/s"),
        "velocity_lookahead_s": (0.0, 10.0, True, "s"),
        "carrot_lead_s": (0.0, 5.0, True, "s"),
        "carrot_lead_v_s": (0.0, 5.0, True, "s"),
        "yaw_lead_s": (0.0, 5.0, True, "s"),
        "setpoint_timeout_s": (0.0, 10.0, True, "s"),
        "surface_after_s": (0.0, 600.0, False, "s"),
        "disarm_after_s": (0.0, 3600.0, False, "s"),
    }

    def __post_init__(self) -> None:
        if len(self.geofence_box) != 4:
            raise ValueError("geofence_box: expected [n_min, n_max, e_min, e_max] with min < max")
        finite_points("geofence_box", [self.geofence_box], FENCE_BOUND_M)
        if not (self.geofence_box[0] < self.geofence_box[1] and self.geofence_box[2] < self.geofence_box[3]):
            raise ValueError("geofence_box: expected [n_min, n_max, e_min, e_max] with min < max")
        if self.geofence_polygon:
            if len(self.geofence_polygon) < 3 or any(len(p) != 2 for p in self.geofence_polygon):
                raise ValueError("geofence_polygon: expected at least 3 [n, e] points")
            finite_points("geofence_polygon", self.geofence_polygon, FENCE_BOUND_M)
            area = polygon_area(self.geofence_polygon)
            if not area >= MIN_FENCE_AREA_M2:
                raise ValueError(f"geofence_polygon: encloses {area:g} m²; at least {MIN_FENCE_AREA_M2:g} m²")
        if not 0.0 <= self.depth_min_m <= self.depth_max_m:
            raise ValueError("depth_min_m: expected 0 <= depth_min_m <= depth_max_m")
        if not 0 <= self.surface_after_s <= self.disarm_after_s:
            raise ValueError("surface_after_s: expected 0 <= surface_after_s <= disarm_after_s")
        check_ranges(self, self.RANGES)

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


class SigningConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """`[vehicle.signing]`: MAVLink 2 signing of the link to ArduSub (vehicle/signing.py, docs/vehicle.md).

    `key_file` holds one passphrase line; the 32-byte key is its SHA-256, as MAVProxy's `signing setup` and
    QGC 4.x derive it. The file is read and checked at load, so a missing or malformed key is a profile error
    naming the file, never a link that silently stays unsigned. `require`: drop (and count, health counter
    `mavlink_signature_rejected`) every unsigned or badly signed message from the autopilot side; false
    only signs what we send. `link_id` tells our signed stream apart from the ground station's.
    """

    key_file: str
    link_id: int = 1
    require: bool = True

    def __post_init__(self) -> None:
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link_id: expected 0-255, found {self.link_id}")
        try:
            signing.key_from_file(self.key_file)
        except signing.KeyFileError as e:
            raise ValueError(f"key_file: {e}") from None

    def key(self) -> bytes:
        """The secret key, read afresh (raises signing.KeyFileError if the file went bad since load)."""
        return signing.key_from_file(self.key_file)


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
    signing: SigningConfig | None = None  # None: the link is unsigned (anyone on the network can spoof it)
    # Synchronous simulation ([sim].sync_nodes names "vehicle"; the dry run sets it, never a real vehicle): the
    # vehicle's clock is the camera frame's, telemetry is taken up to the packet the simulator says it sent
    # before the frame, nav/pose is published once per frame, and the mission's setpoint goes out at once
    # (docs/architecture.md, synchronous mode).
    sync: bool = False
    sync_timeout_s: float = 5.0  # wall seconds to wait for the simulator's packets before going on (counted)
    inject_delay_s: float = 0.0  # tests only: sleep this long per frame (a slow or loaded vehicle process)

    # Ranges checked at load (all finite and positive first): a link timeout past a minute is no failsafe,
    # periods past their use make the stream useless; specific gravity and surface pressure are water's and
    # air's (None: read from the vehicle, range-checked there too, vehicle/telemetry.py).
    RANGES: ClassVar[dict[str, Range]] = {
        "heartbeat_period_s": (0.0, 5.0, True, "s"),
        "link_timeout_s": (0.0, 60.0, True, "s"),
        "command_timeout_s": (0.0, 10.0, True, "s"),
        "confirm_timeout_s": (0.0, 30.0, True, "s"),
        "rate_request_period_s": (0.0, 3600.0, True, "s"),
        "setpoint_period_s": (0.0, 3.0, True, "s"),
        "manual_control_period_s": (0.0, 1.0, True, "s"),
        "state_period_s": (0.0, 10.0, True, "s"),
        "pose_period_s": (0.0, 10.0, True, "s"),
        "command_retries": (1, 20, False, ""),
        "sync_timeout_s": (0.0, 600.0, True, "s"),
        "surface_pressure_pa": (*SURFACE_PRESSURE_RANGE_PA, False, "Pa"),
        "baro_spec_grav": (*BARO_SPEC_GRAV_RANGE, False, ""),
    }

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
        for f in (k for k in self.RANGES if k.endswith("_s")):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{f}: expected a positive number, found {v}")
        if self.setpoint_period_s >= 3.0:
            raise ValueError("setpoint_period_s: must be under ArduSub's 3 s GUIDED velocity timeout")
        if self.command_retries < 1:
            raise ValueError("command_retries: expected at least 1")
        if not (math.isfinite(self.inject_delay_s) and 0 <= self.inject_delay_s <= 10):
            raise ValueError(f"inject_delay_s: expected 0-10 s, found {self.inject_delay_s}")
        check_ranges(self, self.RANGES)
        for name, hz in self.message_rates_hz.items():
            if name not in MESSAGE_IDS:
                raise ValueError(f"message_rates_hz: unknown MAVLink message {name!r}")
            if not (math.isfinite(hz) and hz >= 0):
                raise ValueError(f"message_rates_hz: {name}: expected a rate >= 0, found {hz}")
            if hz > MAX_MESSAGE_RATE_HZ:
                raise ValueError(f"message_rates_hz: {name}: expected at most {MAX_MESSAGE_RATE_HZ:g} Hz, found {hz}")


def is_hardware(cfg: VehicleConfig, has_site: bool = False) -> bool:
    """A profile that flies a real vehicle: it has a site ([preflight]) or its MAVLink link leaves this
    machine (a serial device, or a network address that is not loopback)."""
    if has_site:
        return True
    conn = connection.parse(cfg.connection, cfg.baud)
    if conn.kind == "serial":
        return True
    host = conn.text.split(":")[1].strip("[]")
    return not (host == "localhost" or host.startswith("127.") or host == "::1")


def check_hardware_safety(cfg: VehicleConfig, written: object, has_site: bool, source: str) -> None:
    """A hardware profile writes its own `[vehicle.safety]` fence and depth band (`written`: the table as
    in the file): the defaults (a ±20 m box, 0-5 m) are the simulator's. ProfileError naming the key.
    The site's bounds on them (a pool's radius and depth) are checked with the whole profile
    (aquabev/stack.py check_site); this part the vehicle checks on its own table."""
    if not is_hardware(cfg, has_site):
        return
    if not isinstance(written, dict):
        raise ProfileError(
            f"{source}: key vehicle.safety: a hardware profile (connection {cfg.connection!r}) must set its own"
            " [vehicle.safety] (geofence and depth band); the defaults are the simulator's ±20 m, 0-5 m"
        )
    if not (written.get("geofence_polygon") or "geofence_box" in written):
        raise ProfileError(
            f"{source}: key vehicle.safety.geofence_box: a hardware profile must set its geofence"
            " (geofence_polygon or geofence_box), not the simulator's default ±20 m box"
        )
    if "depth_max_m" not in written:
        raise ProfileError(
            f"{source}: key vehicle.safety.depth_max_m: a hardware profile must set its depth band,"
            " not the simulator's default 0-5 m"
        )
