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
    """Zenoh user/password authentication. The password never lives in the repository."""

    user: str
    password_env: str = "AQUABEV_BUS_PASSWORD"
    password_file: str = ""  # read when the environment variable is unset
    dictionary_file: str = ""  # router side: the usrpwd dictionary (user:password lines)


class BusConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    vehicle: str = "rov"
    router: str = "tcp/127.0.0.1:7447"  # the launcher's router listens here; services connect here
    run_router: bool = True  # false: services connect to a router someone else runs (topside split)
    mode: Literal["client", "peer"] = "client"
    lease_ms: int = 1000  # how fast a hung peer is declared dead
    query_timeout_s: float = 2.0
    auth: AuthConfig | None = None
    access_control: dict[str, Any] | None = None  # passed to Zenoh's `access_control` as is
    tls: dict[str, Any] | None = None  # passed to Zenoh's `transport/link/tls` as is

    def __post_init__(self) -> None:
        check_endpoint(self.router)
        if not re.fullmatch(r"[A-Za-z0-9_\-]+", self.vehicle):
            raise ValueError(f"vehicle: expected letters, digits, '_' or '-', found {self.vehicle!r}")
        if self.lease_ms < 100:
            raise ValueError(f"lease_ms: expected at least 100, found {self.lease_ms}")
