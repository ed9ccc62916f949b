"""The `[bus]` table of a profile: where the router is, who we are, security blocks for Zenoh."""

from __future__ import annotations

import re
from typing import Any, Literal

import msgspec

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})$")


def check_endpoint(ep: str, field: str = "router") -> str:
    m = _ENDPOINT.match(ep)
    if not m or not (0 < int(m.group(3)) < 65536):
        raise ValueError(f"{field}: expected a Zenoh endpoint like 'tcp/127.0.0.1:7447', found {ep!r}")
    return ep


class AuthConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Zenoh user/password authentication. Credentials never live in the repository.

    `credentials_file` holds `user:password` lines (Zenoh's usrpwd dictionary format): the router
    uses it as its dictionary, every process looks up its own user's password in it. A process's
    identity is `$AQUABEV_BUS_USER` (the launcher sets it per child), else `user`.
    """

    user: str = "operator"
    credentials_file: str = "~/.config/aquabev/bus-credentials"
    password_env: str = "AQUABEV_BUS_PASSWORD"  # overrides the file for this process


class RolesConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Who may command the vehicle: turned into Zenoh access-control rules by bus/access.py."""

    operators: list[str] = msgspec.field(
        default_factory=lambda: ["operator"]
    )  # may query mission/cmd/*, vehicle/cmd/*, launcher/cmd/*
    vehicle_commanders: list[str] = msgspec.field(
        default_factory=lambda: ["mission"]
    )  # may also query vehicle/cmd/* (the mission arms)
    setpoint_publishers: list[str] = msgspec.field(
        default_factory=lambda: ["mission"]
    )  # the only users that may publish cmd/setpoint


class BusConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    vehicle: str = "rov"
    router: str = "tcp/127.0.0.1:7447"  # the launcher's router listens here; services connect here
    run_router: bool = True  # false: services connect to a router someone else runs (topside split)
    mode: Literal["client", "peer"] = "client"
    lease_ms: int = 1000  # how fast a hung peer is declared dead
    query_timeout_s: float = 2.0
    auth: AuthConfig | None = None
    roles: RolesConfig | None = None  # generates the router's access control (needs auth)
    access_control: dict[str, Any] | None = None  # passed to Zenoh's `access_control` as is
    tls: dict[str, Any] | None = None  # passed to Zenoh's `transport/link/tls` as is

    def __post_init__(self) -> None:
        check_endpoint(self.router)
        if not re.fullmatch(r"[A-Za-z0-9_\-]+", self.vehicle):
            raise ValueError(f"vehicle: expected letters, digits, '_' or '-', found {self.vehicle!r}")
        if self.roles is not None and self.auth is None:
            raise ValueError("roles: access-control roles need [bus.auth] (user/password identities)")
        if self.roles is not None and self.access_control is not None:
            raise ValueError("access_control: give either [bus.roles] or a raw access_control block, not both")
        if self.lease_ms < 100:
            raise ValueError(f"lease_ms: expected at least 100, found {self.lease_ms}")


class RecorderConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The `[recorder]` table: what bus/record_service.py writes to MCAP."""

    topics: list[str] = []  # empty: every recorded catalog topic
    flush_period_s: float = 0.25  # what a SIGKILL can lose at most
    include_service_topics: bool = True  # `<service>/log` and `<service>/health`


class CameraMountConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The common `[camera]` table: how the vehicle's camera is mounted, the one place every component reads it
    (the simulator's camera follows it, perception unprojects with it and refuses a model trained at another
    tilt, `aquabev sim dataset` renders at it). The intrinsics stay with whoever makes the frames."""

    tilt_deg: float = 0.0  # downward pitch of the optical axis below the body's forward axis (BlueROV2 tilt servo)

    def __post_init__(self) -> None:
        if not -10.0 <= self.tilt_deg <= 80.0:
            raise ValueError(f"tilt_deg: expected -10..80 degrees (downward positive), found {self.tilt_deg:g}")
