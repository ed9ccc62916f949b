"""The topic catalog: every key on the bus, its message type, expected rate and QoS.

Nothing outside this module spells a key. `key(vehicle, name)` builds `aquabev/<vehicle>/<name>`;
per-service topics (`<service>/log`, `<service>/health`) and queryables come from helpers here.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

PREFIX = "aquabev"


class Congestion(Enum):
    BLOCK = "block"  # commands, state, anything the recorder must not lose
    DROP = "drop"  # camera frames and other bulk data where the newest wins


class Priority(Enum):
    REAL_TIME = 1
    INTERACTIVE_HIGH = 2
    INTERACTIVE_LOW = 3
    DATA_HIGH = 4
    DATA = 5
    DATA_LOW = 6
    BACKGROUND = 7


@dataclass(frozen=True)
class Topic:
    name: str
    schema: str  # "foxglove.Grid" (protobuf) or "aquabev.VehicleState" (JSON struct)
    rate_hz: float | None  # lowest expected rate; None: event-driven or latched
    priority: Priority = Priority.DATA
    congestion: Congestion = Congestion.BLOCK
    latched: bool = False
    recorded: bool = True
    description: str = ""

    @property
    def encoding_kind(self) -> str:
        return "protobuf" if self.schema.startswith("foxglove.") else "json"

    def alive_window_s(self) -> float | None:
        """A topic is alive if a message came within 10/rate seconds (openpilot's rule)."""
        return None if not self.rate_hz else 10.0 / self.rate_hz


_P, _C = Priority, Congestion

CATALOG: dict[str, Topic] = {
    t.name: t
    for t in [
        Topic("camera/image", "foxglove.CompressedImage", 10.0, _P.DATA, _C.DROP, description="JPEG frames"),
        Topic("camera/calibration", "foxglove.CameraCalibration", None, _P.DATA, _C.BLOCK, latched=True),
        Topic("sonar/range_image", "aquabev.RangeImage", 5.0, _P.DATA, _C.DROP),
        Topic("sonar/points", "foxglove.PointCloud", 5.0, _P.DATA, _C.DROP),
        Topic("vehicle/state", "aquabev.VehicleState", 10.0, _P.INTERACTIVE_HIGH, _C.BLOCK),
        Topic("nav/pose", "aquabev.NavState", 20.0, _P.INTERACTIVE_HIGH, _C.BLOCK),
        Topic("tf", "foxglove.FrameTransforms", 20.0, _P.DATA_HIGH, _C.BLOCK),
        Topic("perception/bev", "foxglove.Grid", None, _P.DATA_HIGH, _C.BLOCK, description="per frame"),
        Topic("perception/latency", "aquabev.Latency", None, _P.DATA_LOW, _C.DROP),
        Topic("map/structure", "foxglove.Grid", 1.0, _P.DATA, _C.BLOCK),
        Topic("map/target", "foxglove.Grid", 1.0, _P.DATA, _C.BLOCK),
        Topic("map/explored", "foxglove.Grid", 1.0, _P.DATA, _C.BLOCK),
        Topic("mission/status", "aquabev.MissionStatus", 1.0, _P.INTERACTIVE_HIGH, _C.BLOCK),
        Topic("mission/plan", "foxglove.SceneUpdate", None, _P.DATA, _C.BLOCK),
        Topic("cmd/setpoint", "aquabev.Setpoint", 10.0, _P.REAL_TIME, _C.BLOCK),
        Topic("sim/clock", "aquabev.SimClock", None, _P.REAL_TIME, _C.BLOCK),
        Topic("sim/sync", "aquabev.SyncAck", None, _P.REAL_TIME, _C.BLOCK,
              description="synchronous mode: each consumer's answer to each camera frame"),
        Topic("sim/truth", "aquabev.SimTruth", None, _P.DATA, _C.BLOCK),
        # Ground-truth images of each camera frame (same stamp as camera/image), for the depth-based
        # front ends of the paper's closed-loop protocol: true depth (oracle) and segmentation (targets).
        Topic("sim/depth", "foxglove.RawImage", None, _P.DATA, _C.DROP, recorded=False,
              description="32FC1 metres along the optical axis, 0 = open water"),
        Topic("sim/segmentation", "foxglove.RawImage", None, _P.DATA, _C.DROP, recorded=False,
              description="mono8 class ids: 0 water, 1 seabed, 2 structure, 3 target"),
        Topic("sim/world_maps", "foxglove.Grid", None, _P.DATA_LOW, _C.BLOCK, latched=True,
              description="true world maps (structure, target) in the world frame"),
        Topic("launcher/state", "aquabev.LauncherState", 1.0, _P.INTERACTIVE_LOW, _C.BLOCK),
    ]
}

# Per-service topics: `<service>/log` (foxglove.Log) and `<service>/health` (aquabev.ServiceHealth).
LOG_SCHEMA = "foxglove.Log"
HEALTH_SCHEMA = "aquabev.ServiceHealth"
HEALTH_RATE_HZ = 1.0

# Queryables (JSON request/reply). An error reply is {"error": ..., "error_type": ...}.
QUERYABLES: tuple[str, ...] = (
    "mission/cmd/start",
    "mission/cmd/abort",
    "mission/cmd/pause",
    "mission/cmd/resume",
    "mission/cmd/status",
    "vehicle/cmd/arm",
    "vehicle/cmd/disarm",
    "vehicle/cmd/hold",
    "vehicle/cmd/surface",
    "launcher/cmd/stop",
)


class UnknownTopic(KeyError):
    pass


def key(vehicle: str, name: str) -> str:
    """The Zenoh key of a catalog topic, per-service topic or queryable."""
    if not (name in CATALOG or name in QUERYABLES or is_service_topic(name)):
        raise UnknownTopic(f"{name!r} is not in the topic catalog (bus/topics.py)")
    return f"{PREFIX}/{vehicle}/{name}"


def is_service_topic(name: str) -> bool:
    parts = name.split("/")
    return len(parts) == 2 and parts[1] in ("log", "health") and parts[0] not in ("", "*")


def log_topic(service: str) -> str:
    return f"{service}/log"


def health_topic(service: str) -> str:
    return f"{service}/health"


def alive_key(vehicle: str, service: str = "*") -> str:
    return f"{PREFIX}/{vehicle}/alive/{service}"


def all_keys(vehicle: str) -> str:
    return f"{PREFIX}/{vehicle}/**"


def name_of(vehicle: str, zkey: str) -> str:
    """Inverse of key(): the topic name of a Zenoh key."""
    prefix = f"{PREFIX}/{vehicle}/"
    if not zkey.startswith(prefix):
        raise UnknownTopic(f"{zkey!r} is not under {prefix}")
    return zkey[len(prefix) :]


def schema_of(name: str) -> str:
    if name in CATALOG:
        return CATALOG[name].schema
    if is_service_topic(name):
        return LOG_SCHEMA if name.endswith("/log") else HEALTH_SCHEMA
    raise UnknownTopic(f"{name!r} is not in the topic catalog (bus/topics.py)")


def recorded_topics() -> list[str]:
    return [t.name for t in CATALOG.values() if t.recorded]
