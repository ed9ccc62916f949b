"""The recorder process: every recorded catalog topic (or a chosen subset) into one MCAP file.

`python -m bus.record_service OUT.mcap [--topics ...]`, or `aquabev record`. Payloads are written as
received (no re-encoding); the schema comes from the sample's Zenoh encoding, else the catalog.

An OUT with strftime fields (`runs/pool/%Y%m%d-%H%M%S.mcap`, the pool's process table) names a new file
at each start, never an existing one, so a recorder the launcher restarts cannot overwrite the recording
it was killed in. A plain OUT is written as given (the sim's `runs/sim/latest.mcap`).
"""

from __future__ import annotations

import argparse
import queue
import sys
import time
from pathlib import Path
from typing import Any

from bus import codec, topics
from bus import profile as profile_mod
from bus.clock import Clock
from bus.node import Invocation, run
from bus.recorder import McapRecorder
from bus.service import Service
from bus.session import Bus


class RecorderService(Service):
    command = "bus.record_service"
    description = "Record the bus to MCAP."
    input_errors = (ValueError,)  # a topic not in the catalog
    # Subscribes to everything (`**`, raw, through the session: no declared topic list). It declares no input,
    # so a recorder alone needs nothing; its own log and health are the only things it publishes.

    @classmethod
    def add_arguments(cls, ap: argparse.ArgumentParser) -> None:
        ap.add_argument("out", help="output .mcap file")
        ap.add_argument("--topics", nargs="+", help="topic names (default: every recorded catalog topic)")

    @classmethod
    def create(cls, inv: Invocation, bus: Bus | None, clock: Clock, config: Any) -> RecorderService:
        return cls(inv.args.out, inv.args.topics, bus, clock, config, raw=inv.data)

    def __init__(
        self,
        out: str,
        topic_names: list[str] | None = None,
        bus: Bus | None = None,
        clock: Clock | None = None,
        config: Any = None,
        raw: dict[str, Any] | None = None,
    ):
        # The profile goes into the recording: the one injected as is, else the file as written with the tables
        # every process shares resolved (the recorder reads no component's tables: bus/ imports no component).
        # `raw`: the file as written, when the caller (bus/node.py) has read it already.
        if config is None:
            config, raw, _path = profile_mod.load_with_data(None, self.profile_tables)
        super().__init__("recorder", bus, clock, config)
        recorded = profile_mod.to_dict(self.profile)
        if raw is not None:
            recorded = profile_mod.merge(raw, recorded)
        cfg = self.profile.recorder
        wanted = topic_names or cfg.topics or topics.recorded_topics()
        unknown = [t for t in wanted if t not in topics.CATALOG and not topics.is_service_topic(t)]
        if unknown:
            raise ValueError(f"not in the topic catalog: {', '.join(unknown)}")
        self.wanted = set(wanted)
        self.service_topics = cfg.include_service_topics and not topic_names
        self.rec = McapRecorder(output_path(out), recorded, cfg.flush_period_s)
        self._q: queue.Queue[tuple[str, bytes, str, int]] = queue.Queue(maxsize=100000)
        self._schemas: dict[tuple[str, str], str] = {}  # (topic, Zenoh encoding) -> schema, resolved once
        self.bus.subscribe("**", self._on_sample, raw=True)
        self.every(cfg.flush_period_s, self.rec.maybe_flush, wall=True)

    def _on_sample(self, name: str, raw: tuple[bytes, str], recv_ns: int) -> None:
        if name in self.wanted or (self.service_topics and topics.is_service_topic(name)):
            data, enc = raw
            try:
                self._q.put_nowait((name, data, enc, recv_ns))
            except queue.Full:
                self.count("dropped")
            # no wake-up per sample: the loop comes round at least every 50 ms (Service.spin_once) and writes
            # what has queued up in one go (a thread switch per message cost more than writing it)

    def spin_once(self, timeout_s: float = 0.05) -> None:
        super().spin_once(timeout_s)
        n = 0
        while True:
            try:
                name, data, enc, t = self._q.get_nowait()
            except queue.Empty:
                break
            schema = self._schemas.get((name, enc))
            if schema is None:
                schema = self._schemas[(name, enc)] = codec.schema_from_encoding(enc) or topics.schema_of(name)
            self.rec.write(name, schema, data, t)
            n += 1
        if n:
            self.count("recorded", n)

    def on_stop(self) -> None:
        self.spin_once(0)
        self.rec.close()
        print(
            f"recorded {self.rec.total} messages on {len(self.rec.counts)} topics to {self.rec.path}", file=sys.stderr
        )


def output_path(out: str, now: float | None = None) -> Path:
    """OUT as given, or with its strftime fields filled in (local time) and a `-N` suffix if taken."""
    if "%" not in out:
        return Path(out)
    base = Path(time.strftime(out, time.localtime(now)))
    p, n = base, 1
    while p.exists():
        p, n = base.with_name(f"{base.stem}-{n}{base.suffix}"), n + 1
    return p


if __name__ == "__main__":
    raise SystemExit(run(RecorderService))
