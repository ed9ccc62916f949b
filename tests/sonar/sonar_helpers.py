"""Shared bits of the sonar tests: the real capture and its packets."""

from __future__ import annotations

import struct
from pathlib import Path

CAPTURE = Path(__file__).resolve().parents[3] / "shared" / "data" / "sonar3d15" / "ship_short.sonar"


def capture_bytes() -> bytes:
    return CAPTURE.read_bytes()


def capture_packets() -> list[bytes]:
    """The 12 datagrams of the capture, split by their length fields (independently of our reader)."""
    data, out, p = capture_bytes(), [], 0
    while p < len(data):
        (n,) = struct.unpack_from("<I", data, p + 4)
        out.append(data[p : p + n])
        p += n
    return out
