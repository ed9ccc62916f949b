"""Shared by tests/vehicle and tests/sim_ardusub: an emulator on a free loopback UDP port, a Link to it,
and profiles pointing at it. Real sockets, real pymavlink on both ends."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

import msgspec


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def vehicle_config(port: int, **kw: Any):  # type: ignore[no-untyped-def]
    from vehicle.config import VehicleConfig

    return VehicleConfig(connection=f"udpin:127.0.0.1:{port}", **kw)


def profile_with(vcfg: Any):  # type: ignore[no-untyped-def]
    from aquabev import stack as profile_mod

    return msgspec.structs.replace(profile_mod.load("sim"), vehicle=vcfg, processes=[])


def wait_until(pred: Callable[[], Any], timeout_s: float = 15.0, period_s: float = 0.05) -> Any:
    end = time.monotonic() + timeout_s
    val = pred()
    while not val and time.monotonic() < end:
        time.sleep(period_s)
        val = pred()
    return val


def raw_gcs(port: int, sysid: int = 255, compid: int = 190):  # type: ignore[no-untyped-def]
    """A plain pymavlink peer listening where the emulator sends (udpin), like QGC."""
    from pymavlink import mavutil

    import vehicle.connection  # noqa: F401  (MAVLINK20)

    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid, source_component=compid)


def recv(conn: Any, typ: str, timeout_s: float = 10.0, cond: Callable[[Any], bool] | None = None) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(type=typ, blocking=True, timeout=0.2)
        if m is not None and (cond is None or cond(m)):
            return m
    return None
