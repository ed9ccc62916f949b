"""The MCAP recorder core: one channel per topic with its schema, `log_time` in ns since the epoch.

Messages go into LZ4-compressed chunks; every `flush_period_s` the open chunk is closed and written with
its message indexes, so a recorder killed with SIGKILL loses at most that much (its last, open chunk), and
`aquabev recover` rebuilds the summary from the complete chunks. A clean stop writes the summary: chunk
and message indexes and statistics, so Foxglove opens a file of any size through its index (see
docs/architecture.md). The resolved profile is attached at the start, so even a truncated file says how
it was made.

LZ4, not zstd: a dry run's bytes are mostly sonar points, BEV fields and the 1 Hz maps; zstd (level 3, all
the mcap writer offers) took 2.7 s of CPU to write a 139 s run's 470 MB into 143 MB, LZ4 1.0 s into 176 MB
(with no compression at all 0.8 s, 470 MB: the rest is the writer itself). Every MCAP reader (Foxglove,
`mcap`, bus.mcap_read) reads both, and `aquabev recover` rewrites a file zstd-compressed where size matters.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from bus import codec

CHUNK_BYTES = 4 * 1024 * 1024  # a chunk closes at this size, or at the flush period, whichever comes first
COMPRESSION = CompressionType.LZ4  # cheap while recording (see above)


class McapRecorder:
    def __init__(self, path: str | Path, profile: dict[str, Any] | None = None, flush_period_s: float = 0.25):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._w = Writer(self._f, chunk_size=CHUNK_BYTES, compression=COMPRESSION)
        self._w.start(profile="aquabev", library="aquabev-recorder")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.flush_period_ns = int(flush_period_s * 1e9)
        self._last_flush = time.monotonic_ns()
        self._seq = 0
        now = time.time_ns()
        if profile is not None:
            self._w.add_attachment(now, now, "profile.json", "application/json", json.dumps(profile).encode())
            self._w.add_metadata("aquabev", {"profile": str(profile.get("name", "")), "started_ns": str(now)})
        self._f.flush()

    def _channel(self, topic: str, schema: str) -> int:
        if topic not in self._channels:
            if schema not in self._schemas:
                name, enc, data = codec.mcap_schema(schema)
                self._schemas[schema] = self._w.register_schema(name=name, encoding=enc, data=data)
            self._channels[topic] = self._w.register_channel(
                topic=topic, message_encoding=codec.message_encoding(schema), schema_id=self._schemas[schema]
            )
        return self._channels[topic]

    def write(
        self, topic: str, schema: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        ch = self._channel(topic, schema)
        self._w.add_message(
            channel_id=ch,
            log_time=log_time_ns,
            data=payload,
            publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
            sequence=self._seq,
        )
        self._seq += 1
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.maybe_flush()

    def maybe_flush(self) -> None:
        now = time.monotonic_ns()
        if now - self._last_flush >= self.flush_period_ns:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk (with its message index) and hand everything to the operating system."""
        if self._f.closed:
            return
        self._w.flush()
        self._last_flush = time.monotonic_ns()

    def close(self) -> None:
        if self._f.closed:
            return
        self._w.finish()
        self._f.close()

    @property
    def total(self) -> int:
        return sum(self.counts.values())
