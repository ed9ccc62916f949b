"""Typed structs for small state and command messages, sent as JSON (msgspec) with a JSON Schema.

Times are `int` nanoseconds since the Unix epoch (`stamp_ns`): the time of the measurement a
message derives from. Units are SI; frames follow DESIGN (world NED, base_link FRD).
"""

from __future__ import annotations

import msgspec


class Struct(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    pass


class LinkStats(Struct):
    up: bool = False
    packets: int = 0
    lost: int = 0
    bad_crc: int = 0
    heartbeat_age_s: float | None = None


class VehicleState(Struct):
    stamp_ns: int
    armed: bool = False
    mode: str = "UNKNOWN"
    depth_m: float | None = None
    depth_source: str = ""  # "SCALED_PRESSURE2" or "VFR_HUD"
    altitude_m: float | None = None  # above the seabed: a downward rangefinder (DISTANCE_SENSOR), None if none
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    battery_v: float | None = None
    battery_pct: float | None = None
    leak: bool = False
    failsafe: list[str] = []
    status_text: str = ""
    link: LinkStats = msgspec.field(default_factory=LinkStats)
    safety_state: str = ""  # IDLE | ACTIVE | HOLD | SURFACE | DISARM (vehicle/safety.py)
    safety_reason: str = ""


class NavState(Struct):
    stamp_ns: int
    frame_id: str = "world"
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # NED, m
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w (body FRD in NED)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # NED, m/s
    yaw: float = 0.0
    covariance: list[float] = []  # row-major, over (x, y, z, vx, vy, vz, yaw)
    valid: bool = True
    reason: str = ""


class Setpoint(Struct):
    stamp_ns: int
    valid_until_ns: int
    frame_id: str = "world"
    position: tuple[float, float, float] | None = None
    velocity: tuple[float, float, float] | None = None
    yaw: float | None = None
    yaw_rate: float | None = None
    source: str = ""


class MissionStatus(Struct):
    stamp_ns: int
    state: str
    mission_id: str = ""
    coverage_pct: float = 0.0
    targets_total: int = 0
    targets_covered: int = 0
    explored_area_m2: float = 0.0
    elapsed_s: float = 0.0
    collisions: int = 0
    vlm_calls: int = 0
    deviations: int = 0
    waypoint: tuple[float, float] | None = None
    message: str = ""
    # CORAL's coverage time: the mission time at which the final coverage was first reached (so far)
    coverage_time_s: float = 0.0
    path_m: float = 0.0  # travelled while exploring and returning
    turn_jerk_rad_s2: float = 0.0  # mean |Δω| per second of the commanded yaw rate: zig-zag
    explored_per_m: float = 0.0  # m² explored per m travelled


class RangeImage(Struct):
    """One Sonar 3D-15 range image: `pixels` are uint16 little-endian, row-major, height × width."""

    stamp_ns: int
    sequence_id: int
    width: int
    height: int
    fov_h_rad: float
    fov_v_rad: float
    scale_m: float  # metres per range unit
    pixels: bytes
    frequency_mode: str = ""
    device_time_ns: int | None = None


class ServiceHealth(Struct):
    stamp_ns: int
    service: str
    state: str = "ok"  # ok | degraded | error
    input_rates_hz: dict[str, float] = {}
    expected_rates_hz: dict[str, float] = {}
    decode_errors: int = 0
    last_error: str = ""
    counters: dict[str, int] = {}


class SyncAck(Struct):
    """A synchronous consumer's answer to one camera frame (sim/sync): `node` has done all it does with the
    frame stamped `stamp_ns`. `published`: perception published a perception/bev for it (False: skipped).

    The vehicle's MAVLink path (docs/architecture.md, synchronous mode) adds two exchanges on the same topic:
    the simulator's pre-frame request (`node` "sim_shim", `phase` "request": `mavlink_packets` its ArduSub
    emulator has sent the vehicle so far, `boot_ns` the emulator's boot on the sim clock), answered by the
    vehicle with `phase` "pose" once its nav/pose of the frame is out; and the vehicle's answer after the
    mission's (`phase` "", `mavlink_packets` its link has sent the emulator so far), given once the vehicle has
    handled as many of the mission's calls and setpoints as the mission's answer says it made (`vehicle_calls`,
    `setpoints`: they come on other channels, in no set order with this one). With the sonar in the barrier the
    request also carries `sonar_datagrams`, answered by the sonar driver with `phase` "sonar" (see below)."""

    node: str
    stamp_ns: int
    published: bool = True
    phase: str = ""  # "" the frame's answer | "request" the simulator's pre-frame request | "pose" its answer
    mavlink_packets: int = -1  # -1: not about MAVLink
    boot_ns: int = 0
    vehicle_calls: int = -1  # the mission's answer: vehicle calls (arm, mode...) it has made so far (-1: not told)
    setpoints: int = -1  # the mission's answer: cmd/setpoint messages it has published so far (-1: not told)
    # The sonar's UDP path (docs/architecture.md, synchronous mode): the request's datagrams the simulator's
    # Sonar 3D-15 emulator has sent the driver so far, and the driver's answer (`node` "sonar_driver", `phase`
    # "sonar") with the datagrams it has received and the sonar/points it has published so far (-1: not told).
    sonar_datagrams: int = -1
    sonar_points: int = -1


class SimClock(Struct):
    stamp_ns: int  # simulated (or replayed) time
    wall_ns: int  # publisher's wall clock when it was sent
    speed: float = 1.0
    source: str = "sim"  # sim | replay


class TargetTruth(Struct):
    id: int
    position: tuple[float, float]
    radius_m: float
    covered: bool = False
    seen_share: float = 0.0  # share of the cluster's top area the camera has seen (sim_shim/coverage.py)


class SimTruth(Struct):
    stamp_ns: int
    world_id: str = ""
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    collisions: int = 0
    in_contact: bool = False
    targets: list[TargetTruth] = []


class ProcessState(Struct):
    name: str
    module: str
    state: str  # starting | running | backoff | failed | stopped
    pid: int | None = None
    restarts: int = 0
    exit_code: int | None = None
    message: str = ""


class LauncherState(Struct):
    stamp_ns: int
    profile: str
    state: str  # running | stopping | stopped
    processes: list[ProcessState] = []


class Latency(Struct):
    stamp_ns: int
    service: str
    latency_ms: float


STRUCTS: dict[str, type[Struct]] = {
    f"aquabev.{cls.__name__}": cls
    for cls in (
        VehicleState,
        NavState,
        Setpoint,
        MissionStatus,
        RangeImage,
        ServiceHealth,
        SimClock,
        SyncAck,
        SimTruth,
        LauncherState,
        Latency,
    )
}


def json_schema(schema_name: str) -> dict:
    """msgspec's standard JSON Schema of the struct; what goes into MCAP and the live view is its Foxglove
    form (bus/codec.py `mcap_schema`, bus/foxglove_schema.py)."""
    return msgspec.json.schema(STRUCTS[schema_name])
