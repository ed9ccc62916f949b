"""The live view: every topic on the bus relayed to Foxglove over foxglove-sdk's WebSocket server.

Payloads are relayed as they are (the bus already speaks Foxglove's protobuf schemas and JSON with a
JSON Schema), one Foxglove channel per topic, created when the topic first appears."""

from __future__ import annotations

import threading
from typing import Any

from bus import codec, topics
from bus.session import Bus


class BusRelay:
    def __init__(self, bus: Bus, context: Any = None):
        import foxglove

        self._fg = foxglove
        self.bus = bus
        self.context = context
        self.channels: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()

    def _channel(self, name: str, schema: str) -> Any:
        ch = self.channels.get(name)
        if ch is None:
            sname, senc, sdata = codec.mcap_schema(schema)
            ch = self._fg.Channel(
                name,
                schema=self._fg.Schema(name=sname, encoding=senc, data=sdata),
                message_encoding=codec.message_encoding(schema),
                context=self.context,
            )
            self.channels[name] = ch
        return ch

    def on_sample(self, name: str, raw: tuple[bytes, str], recv_ns: int) -> None:
        data, enc = raw
        schema = codec.schema_from_encoding(enc)
        if schema is None:
            try:
                schema = topics.schema_of(name)
            except topics.UnknownTopic:
                return
        with self._lock:
            try:
                ch = self._channel(name, schema)
            except KeyError:
                return
            self.counts[name] = self.counts.get(name, 0) + 1
        ch.log(data, log_time=recv_ns)

    def start(self) -> None:
        self.bus.subscribe("**", self.on_sample, raw=True)
