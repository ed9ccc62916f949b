"""Reading MCAP files, complete or truncated: every readable message in file order, and recovery.

A recorder killed mid-write leaves a file without a summary; the seeking reader then fails with a
misleading error, so we always stream records and stop cleanly at the damage (library-notes.md). A file
that does not start with MCAP's magic (or is shorter than it) is McapReadError, never a struct.error.

Declared sizes are bounded before anything is allocated for them (issue #18): the file is read through
`_Bounded`, which never asks for more bytes than the file has left (a record whose length field claims
2^60 bytes would otherwise make the buffered read allocate that much), a record longer than
`bus.limits.MCAP_MAX_RECORD_BYTES` is damage, and so is a chunk that declares more than that decompressed
or a size its zstd frame contradicts; those checks run before the chunk is decompressed. Whatever the
compression libraries raise on corrupt data (zstd, lz4) is damage too, never an escaped exception.

`recover` writes through a temporary file beside the output, reads it back, and only then renames it
over the output: an output that is its own input is refused, and a failure leaves the output untouched.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from bus import codec
from bus.limits import MCAP_MAX_RECORD_BYTES

MCAP0_MAGIC = b"\x89MCAP0\r\n"  # the MCAP spec's leading (and trailing) magic

# what a damaged file can raise from the mcap reader: a cut record, a bad CRC, a short unpack, a corrupt
# zstd or lz4 block (zstandard.ZstdError; lz4.frame raises RuntimeError), a size past an index's range
DAMAGE = (McapError, EOFError, ValueError, KeyError, OSError, struct.error, zstandard.ZstdError, RuntimeError,
          OverflowError)


class McapReadError(ValueError):
    pass


class McapDamage(McapError):
    """A declared size out of bounds (a record, a chunk's decompressed size): the file is damaged there."""


class _Bounded:
    """A read-only file whose read(n) never asks the OS file for more than what is left of it."""

    def __init__(self, f: Any):
        self.f = f
        self.left = os.fstat(f.fileno()).st_size - f.tell()

    def read(self, n: int = -1) -> bytes:
        n = self.left if n is None or n < 0 else min(n, self.left)
        data = self.f.read(n)
        self.left -= len(data)
        return data


def _chunk_records(chunk: Chunk) -> list[Any]:
    """The records of a chunk, its declared decompressed size checked before decompressing it."""
    size = chunk.uncompressed_size
    if size > MCAP_MAX_RECORD_BYTES:
        raise McapDamage(f"chunk declares {size} bytes decompressed, more than {MCAP_MAX_RECORD_BYTES}")
    if chunk.compression == "zstd":
        framed = zstandard.frame_content_size(chunk.data)  # -1: the frame does not say
        if framed >= 0 and framed != size:
            raise McapDamage(f"chunk declares {size} bytes decompressed, its zstd frame {framed}")
    elif chunk.compression not in ("", "lz4"):
        raise McapDamage(f"chunk compression {chunk.compression[:40]!r} is not zstd, lz4 or none")
    return breakup_chunk(chunk, validate_crc=True)


def _records(f: Any) -> Iterator[Any]:
    """Every record of an MCAP stream in file order, the records of each chunk in place of the chunk."""
    reader = StreamReader(_Bounded(f), emit_chunks=True, validate_crcs=True, record_size_limit=MCAP_MAX_RECORD_BYTES)
    for record in reader.records:
        if isinstance(record, Chunk):
            yield from _chunk_records(record)
        else:
            yield record


def _iter_raw(f: Any) -> Iterator[tuple[Schema | None, Channel, McapMessage]]:
    """(schema, channel, message) in file order, as mcap's NonSeekingReader yields them, on `_records`."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in _records(f):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.schema_id != 0 and record.schema_id not in schemas:
                raise McapDamage(f"no schema record with id {record.schema_id}")
            channels[record.id] = record
        elif isinstance(record, McapMessage):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise McapDamage(f"no channel record with id {record.channel_id}")
            yield schemas.get(channel.schema_id) if channel.schema_id else None, channel, record


@dataclass
class Message:
    topic: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    # the file's own schema and channel encoding, so `recover` copies what it read (foreign files too)
    schema_encoding: str = ""
    schema_data: bytes = b""
    message_encoding: str = ""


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
        _check_magic(f, path)
        try:
            for schema, channel, msg in _iter_raw(f):
                yield Message(
                    channel.topic,
                    schema.name if schema else "",
                    msg.log_time,
                    msg.publish_time,
                    msg.data,
                    schema.encoding if schema else "",
                    bytes(schema.data) if schema else b"",
                    channel.message_encoding,
                )
        except DAMAGE as e:
            res.truncated = True
            name = "cut short" if isinstance(e, (struct.error, EOFError)) else type(e).__name__
            res.error = f"{name}: {e}" if str(e) else name


def _check_magic(f: Any, path: str | Path) -> None:
    head = f.read(len(MCAP0_MAGIC))
    if head != MCAP0_MAGIC:
        what = f"{len(head)} bytes long" if len(head) < len(MCAP0_MAGIC) else "no MCAP magic at its start"
        raise McapReadError(f"{path}: not an MCAP file ({what})")
    f.seek(0)


def attachments(path: str | Path) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    with open(path, "rb") as f:
        try:
            for record in _records(f):
                if isinstance(record, Attachment):
                    out[record.name] = record.data
        except DAMAGE:
            pass
    return out


def recorded_profile(path: str | Path) -> dict[str, Any] | None:
    data = attachments(path).get("profile.json")
    return json.loads(data) if data else None


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name one file (through symlinks, `..` and hard links)."""
    pa, pb = Path(a), Path(b)
    if pa.resolve() == pb.resolve():
        return True
    try:
        return os.path.samefile(pa, pb)
    except OSError:
        return False


def recover(src: str | Path, dst: str | Path) -> tuple[int, ReadResult]:
    """Copy every readable message (and the profile attachment) of src into a valid, finished, indexed dst.

    McapReadError (nothing written) when dst is src, src is not an MCAP file, nothing in it is readable, or
    dst cannot be written. dst appears only complete: written to a temporary file, read back, renamed."""
    if same_file(src, dst):
        raise McapReadError(f"{dst}: is the input itself; give a new file (the input is left as it is)")
    try:
        prof = attachments(src).get("profile.json")
    except OSError as e:
        raise McapReadError(f"{src}: cannot open: {e.strerror}") from None
    dst = Path(dst)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
    except OSError as e:
        raise McapReadError(f"{dst}: cannot write: {e.strerror}") from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as out:
            n, res = _copy(src, out, prof)
            out.flush()
            os.fsync(out.fileno())
        if n == 0 and res.truncated:
            raise McapReadError(f"{src}: nothing to recover: no complete message before the damage ({res.error})")
        _verify(tmp, n)
        os.replace(tmp, dst)
    except OSError as e:
        raise McapReadError(f"{dst}: cannot write: {e.strerror or e}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return n, res


def _copy(src: str | Path, out: Any, prof: bytes | None) -> tuple[int, ReadResult]:
    res = ReadResult()
    n = 0
    w = Writer(out, compression=CompressionType.ZSTD)
    w.start(profile="aquabev", library="aquabev-recover")
    if prof:
        w.add_attachment(0, 0, "profile.json", "application/json", prof)
    schemas: dict[tuple[str, str, bytes], int] = {}
    channels: dict[str, int] = {}
    for m in iter_messages(src, res):
        if m.topic not in channels:
            if m.schema_encoding or m.schema_data:  # as the file has it
                key, enc = (m.schema, m.schema_encoding, m.schema_data), m.message_encoding
            elif m.schema:  # a Message built by hand: our codec's schema of that name
                key, enc = codec.mcap_schema(m.schema), codec.message_encoding(m.schema)
            else:  # a channel without a schema (schema id 0)
                key, enc = ("", "", b""), m.message_encoding
            if key[0] and key not in schemas:
                schemas[key] = w.register_schema(name=key[0], encoding=key[1], data=key[2])
            channels[m.topic] = w.register_channel(m.topic, enc, schemas.get(key, 0))
        w.add_message(channels[m.topic], m.log_time_ns, m.data, m.publish_time_ns, sequence=n)
        n += 1
    w.finish()
    return n, res


def _verify(path: Path, n: int) -> None:
    """The written file opens through its index (as Foxglove reads it) and holds the n messages."""
    with open(path, "rb") as f:
        summary = SeekingReader(f, validate_crcs=True).get_summary()
    if summary is None or summary.statistics is None or summary.statistics.message_count != n:
        got = None if summary is None or summary.statistics is None else summary.statistics.message_count
        raise McapReadError(f"{path}: the recovered file does not read back ({got} of {n} messages indexed)")
    if n and not summary.chunk_indexes:
        raise McapReadError(f"{path}: the recovered file has no chunk index")
