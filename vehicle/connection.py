"""MAVLink connection strings as pymavlink and MAVProxy users write them: check and open them.

`udpin:HOST:PORT`, `udpout:HOST:PORT`, `udp:`/`udpbcast:`, `tcp:HOST:PORT`, `tcpin:HOST:PORT`, and serial
devices (`/dev/ttyACM0`, `/dev/serial/by-id/...`, `COM3`) with an optional MAVProxy-style `,BAUD` suffix.
Errors are `ConnectionStringError` / `LinkOpenError` with one line naming what was wrong.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # extension fields from the first packet (before mavutil import)
# ArduSub speaks ardupilotmega, the dialect every module here imports; mavutil would otherwise load its "all"
# dialect at import (2.6 MB of generated Python: ~0.1 s of CPU with its bytecode cached, ~0.8 s without)
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

_NET = re.compile(
    r"^(udpin|udpout|udp|udpbcast|tcp|tcpin):(?P<host>[A-Za-z0-9_.\-]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})$"
)
_SERIAL = re.compile(r"^(?P<dev>(/dev/[^,\s]+)|(COM\d+))(,(?P<baud>\d+))?$")


class ConnectionStringError(ValueError):
    """A connection string that is not one pymavlink can open."""


class LinkOpenError(OSError):
    """A well-formed connection string whose endpoint cannot be opened (no device, port in use)."""


@dataclass(frozen=True)
class Connection:
    text: str
    kind: str  # udpin | udpout | udp | udpbcast | tcp | tcpin | serial
    device: str  # what pymavlink is given
    baud: int = 115200


def parse(text: str, baud: int = 115200) -> Connection:
    s = text.strip()
    m = _NET.match(s)
    if m:
        port = int(m.group("port"))
        if not 0 < port < 65536:
            raise ConnectionStringError(f"connection {text!r}: port {port} is out of range 1-65535")
        return Connection(s, m.group(1), s, baud)
    m = _SERIAL.match(s)
    if m:
        b = int(m.group("baud")) if m.group("baud") else baud
        if b <= 0:
            raise ConnectionStringError(f"connection {text!r}: baud rate must be positive")
        return Connection(s, "serial", m.group("dev"), b)
    raise ConnectionStringError(
        f"connection {text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT"
        " or a serial device like /dev/ttyACM0[,BAUD]"
    )


def open_connection(conn: Connection, source_system: int, source_component: int) -> Any:
    """Open with pymavlink; raises LinkOpenError with the device and the OS reason."""
    from pymavlink import mavutil

    if conn.kind == "serial" and not os.path.exists(conn.device):
        raise LinkOpenError(f"connection {conn.text!r}: serial device {conn.device} does not exist")
    try:
        return mavutil.mavlink_connection(
            conn.device,
            baud=conn.baud,
            source_system=source_system,
            source_component=source_component,
            dialect="ardupilotmega",
            autoreconnect=False,
        )
    except Exception as e:  # pymavlink raises OSError, serial.SerialException, socket.error
        reason = getattr(e, "strerror", None) or str(e) or type(e).__name__
        raise LinkOpenError(f"connection {conn.text!r}: cannot open: {reason}") from None
