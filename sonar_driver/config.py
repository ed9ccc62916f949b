"""The `[sonar]` table of a profile: where the Sonar 3D-15 is, how to configure it, how it is mounted.

Every field is read by the driver (`sonar_driver/service.py`); checks name the field so the profile
loader can report `key sonar.FIELD: ...`.
"""

from __future__ import annotations

import ipaddress
import math
from typing import Literal

import msgspec

FALLBACK_IP = "192.168.194.96"  # always active on the sonar (fact sheet §7)
MULTICAST_GROUP = "224.0.0.96"
UDP_PORT = 4747


def _ipv4(value: str, field: str, allow_empty: bool = False) -> None:
    if allow_empty and value == "":
        return
    try:
        ipaddress.IPv4Address(value)
    except ValueError:
        raise ValueError(f"{field}: expected an IPv4 address, found {value!r}") from None


class SonarConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    # HTTP integration API (port 80 on the real device)
    host: str = FALLBACK_IP
    http_port: int = 80
    http_timeout_s: float = 2.0
    http_retries: int = 4  # attempts per call after the first, for retryable failures
    http_backoff_s: float = 0.5  # first retry delay; doubles each time, capped at http_backoff_max_s
    http_backoff_max_s: float = 10.0  # also the delay between whole bring-up attempts
    configure: bool = True  # false: only read about/status, leave the sonar's settings alone
    # UDP output: multicast to group:udp_port, or unicast to unicast_ip:udp_port (our address)
    udp_mode: Literal["multicast", "unicast"] = "multicast"
    multicast_group: str = MULTICAST_GROUP
    udp_port: int = UDP_PORT
    iface_ip: str = "0.0.0.0"  # multicast: interface to join on; unicast: address to bind
    unicast_ip: str = ""  # unicast: the address the sonar sends to (ours); empty: iface_ip
    # Acoustic settings written at start (fact sheet §6)
    acoustics: bool = True  # enable acoustics at start (they are off at every boot)
    disable_acoustics_on_stop: bool = True
    range_min_m: float = 0.2
    range_max_m: float = 15.0
    speed_of_sound: float = 1491.0  # m/s; 0 = automatic from salinity and temperature
    salinity: Literal["fresh", "salt"] = "fresh"
    mode: Literal["low-frequency", "high-frequency"] = "low-frequency"
    # Health
    degraded_after_s: float = 2.0  # no valid packet for this long: state degraded
    # Outputs
    publish_points: bool = True
    strength_wait_s: float = 0.5  # how long a range image waits for its strength bitmap
    # Mount: the sonar frame in base_link (FRD), published on `tf`
    mount_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tf_period_s: float = 1.0
    # the simulator's frame barrier ("sonar_driver" in [sim].sync_nodes; `aquabev dry-run` turns both on with the
    # sonar, docs/architecture.md): stamps are the simulator's (the emulator's clock is the sim clock) and each
    # pre-frame request is answered once its datagrams are decoded and their sonar/points out; the mission then
    # fuses sonar/points in order, at the frame they belong to
    sync: bool = False
    inject_delay_s: float = 0.0  # tests only: sleep this long per datagram before decoding it (a slow or loaded driver)

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("host: expected a host name or address, found ''")
        for name in ("http_port", "udp_port"):
            v = getattr(self, name)
            if not 0 < v < 65536:
                raise ValueError(f"{name}: expected a port 1..65535, found {v}")
        _ipv4(self.iface_ip, "iface_ip")
        _ipv4(self.unicast_ip, "unicast_ip", allow_empty=True)
        _ipv4(self.multicast_group, "multicast_group")
        if not ipaddress.IPv4Address(self.multicast_group).is_multicast:
            raise ValueError(f"multicast_group: expected a multicast address, found {self.multicast_group!r}")
        if self.udp_mode == "unicast" and (self.unicast_ip or self.iface_ip) == "0.0.0.0":
            raise ValueError("unicast_ip: unicast needs the address the sonar sends to (or a bound iface_ip)")
        for name in (
            "http_timeout_s",
            "http_backoff_s",
            "http_backoff_max_s",
            "degraded_after_s",
            "strength_wait_s",
            "tf_period_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, found {v}")
        if not (math.isfinite(self.inject_delay_s) and 0 <= self.inject_delay_s <= 10):
            raise ValueError(f"inject_delay_s: expected 0-10 s, found {self.inject_delay_s}")
        if self.http_retries < 0:
            raise ValueError(f"http_retries: expected 0 or more, found {self.http_retries}")
        if not 0 <= self.range_min_m < self.range_max_m:
            raise ValueError(
                f"range_max_m: expected more than range_min_m ({self.range_min_m}), found {self.range_max_m}"
            )
        if self.speed_of_sound != 0 and not 1000 <= self.speed_of_sound <= 2000:
            raise ValueError(
                f"speed_of_sound: expected 0 (automatic) or 1000..2000 m/s, found {self.speed_of_sound}"
            )

    @property
    def destination_ip(self) -> str:
        """The unicast address the sonar is told to send to."""
        return self.unicast_ip or self.iface_ip
