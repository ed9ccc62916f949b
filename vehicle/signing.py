"""MAVLink 2 signing for the link to ArduSub and for the ArduSub emulator: the key file, and pymavlink's
signing set up on a parser/encoder with one fix to its order of checks.

Key file: one line holding a passphrase; the secret key is its SHA-256 (32 bytes), exactly as MAVProxy's
`signing setup PASSPHRASE` and QGroundControl 4.x's signing key field derive it, so the same passphrase typed
there gives the same key (newer QGC key managers use PBKDF2: give them the raw SHA-256 instead). The
passphrase is 8-64 printable ASCII characters with no spaces (MAVProxy takes it as one argument, and ASCII
hashes the same whatever encoding a ground station uses). One trailing newline is allowed; anything else is a
`KeyFileError` naming the file.

Why the wrapper around `check_signature`: pymavlink records a stream's timestamp before it compares the
signature, so one forged packet with a huge timestamp would make every later genuine packet of that stream
"old" and cut the link (a denial of service by anyone on the network). The MAVLink C library, which ArduPilot
uses, compares the signature first; `harden` makes pymavlink do the same, then runs pymavlink's own check
(timestamps, replay protection) unchanged.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bus.profile import read_bytes

MIN_PASSPHRASE, MAX_PASSPHRASE = 8, 64
EPOCH_2015_S = 1420070400  # signing timestamps count 10 µs units since 2015-01-01 00:00 UTC
# What ArduPilot accepts unsigned once signing is set up (GCS_Signing.cpp accept_list): RADIO_STATUS and
# RADIO, from a telemetry radio that cannot sign. (It also accepts anything on channel 0, docs/vehicle.md.)
ARDUPILOT_UNSIGNED_OK = frozenset({109, 166})


class KeyFileError(ValueError):
    """A signing key file that is missing, unreadable or not a valid passphrase line."""


def passphrase_key(passphrase: str) -> bytes:
    """The 32-byte secret key of a passphrase, as MAVProxy and QGC derive it (SHA-256 of its bytes)."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def key_from_file(path: str | os.PathLike[str]) -> bytes:
    """The secret key of the passphrase in `path` (`~` expanded); KeyFileError names the file and the fault."""
    p = Path(os.path.expanduser(str(path)))
    raw = read_bytes(p, KeyFileError, "no such signing key file (write a passphrase into it, docs/vehicle.md)",
                     "cannot read the signing key file")
    text = raw[:-2] if raw.endswith(b"\r\n") else raw[:-1] if raw.endswith(b"\n") else raw
    if not text:
        raise KeyFileError(f"{p}: the signing key file is empty; expected one passphrase line")
    if not all(0x21 <= b <= 0x7E for b in text):
        where = "more than one line" if b"\n" in text else "a space, a control or a non-ASCII character"
        raise KeyFileError(
            f"{p}: the signing key file holds {where}; expected one passphrase of printable ASCII with no spaces"
        )
    if not MIN_PASSPHRASE <= len(text) <= MAX_PASSPHRASE:
        raise KeyFileError(
            f"{p}: the signing passphrase has {len(text)} characters; expected {MIN_PASSPHRASE}-{MAX_PASSPHRASE}"
        )
    return passphrase_key(text.decode("ascii"))


def now_timestamp() -> int:
    """The signing timestamp of this moment (10 µs units since 2015)."""
    return max(0, int((time.time() - EPOCH_2015_S) * 100_000))


def unsigned_policy(
    require: bool, on_reject: Callable[[int], None] | None = None, accept_unsigned: frozenset[int] = frozenset()
) -> Callable[[Any, int], bool]:
    """pymavlink's `allow_unsigned_callback`, called for every unsigned or badly signed message: with
    `require` only ids in `accept_unsigned` pass and `on_reject(msg_id)` counts the others (the parser then
    returns them as BAD_DATA "Invalid signature"); without `require` all pass, as for a link that only
    signs its output."""

    def allow_unsigned(_mav: Any, msg_id: int) -> bool:
        if not require or msg_id in accept_unsigned:
            return True
        if on_reject is not None:
            on_reject(msg_id)
        return False

    return allow_unsigned


def setup_connection(
    conn: Any,
    key: bytes,
    link_id: int,
    require: bool,
    on_reject: Callable[[int], None] | None = None,
    accept_unsigned: frozenset[int] = frozenset(),
) -> None:
    """Signing on a mavutil connection: pymavlink's own `setup_signing`, then the signature-first check."""
    _check(key, link_id)
    conn.setup_signing(
        bytes(key),
        sign_outgoing=True,
        allow_unsigned_callback=unsigned_policy(require, on_reject, accept_unsigned),
        link_id=link_id,
    )
    harden(conn.mav)


def setup_encoder(mav: Any, key: bytes, link_id: int) -> None:
    """Signing on a bare pymavlink MAVLink object that only sends (the emulator's encoder): the fields
    mavutil's `setup_signing` sets, which only mavutil connections have as a method."""
    _check(key, link_id)
    s = mav.signing
    s.secret_key, s.sign_outgoing, s.allow_unsigned_callback = bytes(key), True, unsigned_policy(True)
    s.link_id, s.timestamp = link_id, max(s.timestamp, now_timestamp())
    harden(mav)


def harden(mav: Any) -> None:
    """Compare the signature before pymavlink's timestamp bookkeeping (see the module docstring)."""
    s = mav.signing
    pymavlink_check = type(mav).check_signature

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        if s.secret_key is None or len(msgbuf) < 13:
            return False
        if hashlib.sha256(s.secret_key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            return False  # forged or another key: it must not move the stream's timestamp
        return bool(pymavlink_check(mav, msgbuf, src_system, src_component))

    mav.check_signature = check_signature


def _check(key: bytes, link_id: int) -> None:
    if len(key) != 32:
        raise ValueError(f"signing key: expected 32 bytes, found {len(key)}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"signing link_id: expected 0-255, found {link_id}")


def advance(mav: Any) -> None:
    """Keep the outgoing timestamp at least at wall time: pymavlink only adds 1 (10 µs) per packet sent, so
    a long-running sender falls behind the clock, and a peer that restarts (its own timestamp from the clock)
    would refuse this sender's stream as more than a minute old."""
    if mav.signing.secret_key is not None:
        mav.signing.timestamp = max(mav.signing.timestamp, now_timestamp())


def is_signature_reject(msg: Any) -> bool:
    """A BAD_DATA that pymavlink made of a message refused for its signature (unsigned or badly signed)."""
    return msg.get_type() == "BAD_DATA" and str(getattr(msg, "reason", "")) == "Invalid signature"
