"""Reading MCAP files, complete or truncated: every readable message in file order, and recovery.

A recorder killed mid-write leaves a file without a summary; the seeking reader then fails with a
misleading error, so we always stream records and stop cleanly at the damage (library-notes.md).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer


class McapReadError(ValueError):
    pass


@dataclass
class Message:
    topic: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass
class ReadResult:
    truncated: bool = False
    error: str = ""


def iter_messages(path: str | Path, result: ReadResult | None = None) -> Iterator[Message]:
    """Every message in file order; a damaged tail ends the iteration and sets result.truncated."""
    res = result if result is not None else ReadResult()
    try:
        f = open(path, "rb")  # noqa: SIM115
    except OSError as e:
        raise McapReadError(f"{path}: cannot open: {e.strerror}") from None
    with f:
        try:
            reader = NonSeekingReader(f, validate_crcs=True)
            for schema, channel, msg in reader.iter_messages(log_time_order=False):
                yield Message(channel.topic, schema.name if schema else "", msg.log_time, msg.publish_time, msg.data)
        except (McapError, EOFError, ValueError, KeyError, OSError) as e:
            res.truncated = True
            res.error = f"{type(e).__name__}: {e}"
            if isinstance(e, McapError) and "magic" in str(e).lower() and f.tell() <= 8:
                raise McapReadError(f"{path}: not an MCAP file ({e})") from None


def attachments(path: str | Path) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    with open(path, "rb") as f:
        try:
            for att in NonSeekingReader(f).iter_attachments():
                out[att.name] = att.data
        except (McapError, EOFError, ValueError, KeyError):
            pass
    return out


def recorded_profile(path: str | Path) -> dict[str, Any] | None:
    data = attachments(path).get("profile.json")
    return json.loads(data) if data else None


def recover(src: str | Path, dst: str | Path) -> tuple[int, ReadResult]:
    """Copy every readable message (and the profile attachment) of src into a valid, finished dst."""
    from bus import codec

    res = ReadResult()
    prof = None
    try:
        prof = attachments(src).get("profile.json")
    except OSError as e:
        raise McapReadError(f"{src}: cannot open: {e.strerror}") from None
    n = 0
    with open(dst, "wb") as out:
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start(profile="aquabev", library="aquabev-recover")
        if prof:
            w.add_attachment(0, 0, "profile.json", "application/json", prof)
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for m in iter_messages(src, res):
            if m.topic not in channels:
                if m.schema not in schemas:
                    name, enc, data = codec.mcap_schema(m.schema)
                    schemas[m.schema] = w.register_schema(name=name, encoding=enc, data=data)
                channels[m.topic] = w.register_channel(m.topic, codec.message_encoding(m.schema), schemas[m.schema])
            w.add_message(channels[m.topic], m.log_time_ns, m.data, m.publish_time_ns, sequence=n)
            n += 1
        w.finish()
    return n, res
