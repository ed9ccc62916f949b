"""The whole-stack profile: every table at once, the process table, the launcher's settings and the checks
across tables (a hardware profile's site), for the launcher and `aquabev config check`.

The generic machinery (resolve, TOML, the one-line errors, merge, derive, the environment overrides) is
bus/profile.py's; each component reads its own tables there. This module only puts them together.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Literal

import msgspec

from aquabev.preflight import PreflightConfig
from bus.config import RecorderConfig
from bus.profile import (
    ENV_PROFILE,
    ENV_ROUTER,
    REPO_CONFIG,
    NodeProfile,
    ProfileError,
    apply_env,
    convert,
    decode_text,
    merge,
    read,
    resolve,
    to_dict,
    write_derived,
)
from mission.config import MissionConfig
from perception.config import PerceptionConfig
from sim_shim.config import SimConfig
from sonar_driver.config import SonarConfig
from vehicle import config as vehicle_config
from vehicle.config import VehicleConfig

__all__ = [
    "ENV_PROFILE", "ENV_ROUTER", "REPO_CONFIG", "LauncherConfig", "ProcessEntry", "Profile", "ProfileError",
    "RecorderConfig", "check_site", "decode_text", "derive", "is_hardware", "load", "merge", "parse", "resolve",
    "to_dict",
]


class ProcessEntry(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    name: str
    module: str  # run as `python -m MODULE ARGS...`
    args: list[str] = []
    restart: Literal["never", "on-failure", "always"] = "on-failure"
    restart_budget: int = 3  # restarts allowed before giving up (and requesting a mission abort)
    backoff_s: float = 0.5  # first restart delay; doubles each time, capped at backoff_max_s
    backoff_max_s: float = 10.0
    enabled: bool = True
    env: dict[str, str] = {}
    user: str = ""  # bus identity under [bus.auth]; default: the process name


class LauncherConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    sigint_timeout_s: float = 5.0
    sigterm_timeout_s: float = 3.0
    state_period_s: float = 1.0
    abort_on_budget: bool = True
    # topics the profile's processes need that come from outside its process table (a camera, a peer's
    # stack): `aquabev up` checks every other required input has a producer in the table (aquabev/graph.py)
    external_inputs: list[str] = []


class Profile(NodeProfile, forbid_unknown_fields=True, kw_only=True):
    """Every table: those every process reads (NodeProfile: name, clock, [bus], [recorder], [camera]) and the rest."""

    launcher: LauncherConfig = msgspec.field(default_factory=LauncherConfig)
    processes: list[ProcessEntry] = []
    sim: SimConfig | None = None
    # Component tables are added here as components land; each owns its struct in <component>/config.py.
    vehicle: VehicleConfig | None = None
    mission: MissionConfig | None = None
    sonar: SonarConfig | None = None
    perception: PerceptionConfig | None = None
    preflight: PreflightConfig | None = None  # `aquabev mission pool`'s checklist (aquabev/preflight.py)

    def process(self, name: str) -> ProcessEntry | None:
        return next((p for p in self.processes if p.name == name), None)


def parse(data: dict[str, Any], source: str) -> Profile:
    prof = convert(data, Profile, source)
    apply_env(prof.bus)
    names = [p.name for p in prof.processes]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ProfileError(f"{source}: key processes: duplicate process names {sorted(dup)}")
    check_site(prof, data, source)
    return prof


def is_hardware(prof: Profile) -> bool:
    """A profile that flies a real vehicle: it has a site ([preflight]) or its MAVLink link leaves this
    machine (a serial device, or a network address that is not loopback)."""
    return prof.vehicle is not None and vehicle_config.is_hardware(prof.vehicle, prof.preflight is not None)


def check_site(prof: Profile, data: dict[str, Any], source: str) -> None:
    """Hardware profiles write their own safety table (fence and depth band); the site bounds them.

    The defaults of `[vehicle.safety]` (a ±20 m box, 0-5 m) are for the simulator; on a vehicle they
    would be silently wrong (vehicle/config.py check_hardware_safety, which the vehicle also runs on its
    own). With a site (`[preflight]`: a round pool centred on the origin), every fence vertex lies within
    the pool's radius less `wall_margin_m` and the depth band above the floor less `floor_margin_m`: the
    same rule the pool preflight checks, here at load.
    """
    if prof.vehicle is None or not is_hardware(prof):
        return
    written = data.get("vehicle", {}).get("safety")
    vehicle_config.check_hardware_safety(prof.vehicle, written, prof.preflight is not None, source)
    site = prof.preflight
    if site is None:
        return
    safety = prof.vehicle.safety
    key = "geofence_polygon" if safety.geofence_polygon else "geofence_box"
    radius = site.pool_diameter_m / 2 - site.wall_margin_m
    far = max(math.hypot(n, e) for n, e in safety.polygon())
    if not far <= radius + 1e-9:
        raise ProfileError(
            f"{source}: key vehicle.safety.{key}: a vertex is {far:.2f} m from the pool centre; the site"
            f" ([preflight] pool_diameter_m {site.pool_diameter_m:g} less wall_margin_m {site.wall_margin_m:g})"
            f" allows {radius:.2f} m"
        )
    floor = site.pool_depth_m - site.floor_margin_m
    if not safety.depth_max_m <= floor + 1e-9:
        raise ProfileError(
            f"{source}: key vehicle.safety.depth_max_m: {safety.depth_max_m:g} m is below what the site"
            f" allows: pool_depth_m {site.pool_depth_m:g} less floor_margin_m {site.floor_margin_m:g}"
            f" = {floor:.2f} m"
        )


def load(name_or_path: str | os.PathLike[str] | None = None) -> Profile:
    """Load the whole profile by name or path; None means $AQUABEV_PROFILE, else the embedded `sim`."""
    path, data = read(name_or_path)
    return parse(data, str(path))


def derive(name_or_path: str, overrides: dict[str, Any], out_path: Path) -> Profile:
    """Write a profile derived from another with overrides (validated) to out_path and load it."""
    return load(write_derived(name_or_path, overrides, out_path))
