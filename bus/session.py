"""Zenoh sessions from the profile's `[bus]` table, and `Bus`: typed publish, subscribe and query by topic.

Default topology (see docs/architecture.md): the launcher runs a router on `bus.router`; every service
connects to it as a client, multicast and gossip scouting off. A remote router is the same config with
`run_router = false`.
"""

from __future__ import annotations

import json
import os
import re
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from bus import access, codec, topics
from bus.config import BusConfig

Handler = Callable[[str, Any, int], None]  # (topic, message, receive wall ns)


class BusError(RuntimeError):
    pass


class CredentialsFileError(BusError):
    """The bus credentials file is missing, unreadable or lacks this identity: bad input (exit 2)."""

    exit_code = 2


class QueryTimeout(BusError):
    """Nobody answered a query within its timeout."""


def zenoh_config(cfg: BusConfig, role: str = "client", listen: list[str] | None = None) -> dict[str, Any]:
    """The Zenoh config (as a dict) for a client or the router."""
    conf: dict[str, Any] = {
        "mode": "router" if role == "router" else cfg.mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": cfg.lease_ms}}},
        "timestamping": {"enabled": True},
    }
    if role == "router":
        conf["listen"] = {"endpoints": listen or [cfg.router]}
    else:
        conf["connect"] = {"endpoints": [cfg.router]}
        conf["listen"] = {"endpoints": []}
    if cfg.auth is not None:
        try:
            if role == "router":
                users = access.read_credentials(cfg.auth.credentials_file)
                usrpwd = {"dictionary_file": os.path.expanduser(cfg.auth.credentials_file)}
                if cfg.roles is not None:
                    conf["access_control"] = access.role_acl(cfg.vehicle, cfg.roles, list(users))
            else:
                user, pw = access.identity(cfg.auth)
                usrpwd = {"user": user, "password": pw}
        except access.CredentialsError as e:
            raise CredentialsFileError(str(e)) from None
        conf["transport"]["auth"] = {"usrpwd": usrpwd}
    if cfg.access_control is not None and role == "router":
        conf["access_control"] = cfg.access_control
    if cfg.tls is not None:
        conf["transport"]["link"]["tls"] = cfg.tls
    return conf


def _clean(err: object) -> str:
    """Zenoh errors end in Rust source locations; users need the sentence, not the path."""
    return re.sub(r"\s+at /\S+", "", str(err)).strip()


def open_session(
    cfg: BusConfig, role: str = "client", listen: list[str] | None = None, retry_s: float = 0.0
) -> zenoh.Session:
    """Open a session; a client retries for retry_s seconds while the router is not up yet."""
    conf_json = json.dumps(zenoh_config(cfg, role, listen))
    deadline = time.monotonic() + retry_s
    while True:
        try:
            return zenoh.open(zenoh.Config.from_json5(conf_json))
        except zenoh.ZError as e:
            if role == "client" and time.monotonic() < deadline:
                time.sleep(0.2)
                continue
            raise BusError(f"cannot open a Zenoh {role} session ({cfg.router}): {_clean(e)}") from None


def _qos(topic: str) -> dict[str, Any]:
    t = topics.CATALOG.get(topic)
    if t is None:
        return {"congestion_control": zenoh.CongestionControl.BLOCK}
    cc = zenoh.CongestionControl.DROP if t.congestion is topics.Congestion.DROP else zenoh.CongestionControl.BLOCK
    prio = getattr(zenoh.Priority, t.priority.name)
    return {"congestion_control": cc, "priority": prio}


class Publisher:
    def __init__(self, bus: Bus, topic: str):
        self.topic = topic
        self.schema = topics.schema_of(topic)
        self._enc = zenoh.Encoding(codec.encoding_string(self.schema))
        zkey = topics.key(bus.vehicle, topic)
        t = topics.CATALOG.get(topic)
        if t is not None and t.latched:
            from zenoh import ext

            self._pub: Any = ext.declare_advanced_publisher(
                bus.session,
                zkey,
                encoding=self._enc,
                cache=ext.CacheConfig(1),
                publisher_detection=True,
                **_qos(topic),
            )
        else:
            self._pub = bus.session.declare_publisher(zkey, encoding=self._enc, **_qos(topic))

    def put(self, msg: Any) -> None:
        self._pub.put(codec.encode_schema(self.schema, msg))

    def put_raw(self, payload: bytes) -> None:
        self._pub.put(payload)

    def undeclare(self) -> None:
        self._pub.undeclare()


class Bus:
    """A Zenoh session addressed by catalog topic names instead of keys."""

    def __init__(self, session: zenoh.Session, vehicle: str, cfg: BusConfig | None = None):
        self.session = session
        self.vehicle = vehicle
        self.cfg = cfg or BusConfig(vehicle=vehicle)
        self._pubs: dict[str, Publisher] = {}
        self._entities: list[Any] = []
        self._lock = threading.Lock()
        self._closed = False  # after close(): a callback still running on Zenoh's thread publishes nothing
        self.decode_errors = 0

    @classmethod
    def open(cls, cfg: BusConfig, retry_s: float = 0.0) -> Bus:
        return cls(open_session(cfg, retry_s=retry_s), cfg.vehicle, cfg)

    def key(self, topic: str) -> str:
        return topics.key(self.vehicle, topic)

    def publisher(self, topic: str) -> Publisher:
        with self._lock:
            if topic not in self._pubs:
                self._pubs[topic] = Publisher(self, topic)
            return self._pubs[topic]

    def publish(self, topic: str, msg: Any) -> None:
        if self._closed:  # a subscriber's callback answering after close (sim/sync acks at shutdown): dropped,
            return  # as anything published on a bus that is gone
        try:
            self.publisher(topic).put(msg)
        except zenoh.ZError:
            if not self._closed:  # closed between the check and the put: the same
                raise

    def subscribe(
        self,
        topic: str,
        handler: Handler,
        on_error: Callable[[str, Exception], None] | None = None,
        raw: bool = False,
    ) -> Any:
        """Subscribe to a topic (wildcards allowed when raw). The handler runs on Zenoh's thread: keep it short.

        A payload that does not decode is counted and passed to on_error, never raised.
        """
        schema = None if raw else topics.schema_of(topic)

        def cb(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            name = topics.name_of(self.vehicle, str(sample.key_expr))
            data = sample.payload.to_bytes()
            if raw:
                handler(name, (data, str(sample.encoding)), time.time_ns())
                return
            try:
                msg = codec.decode_schema(schema, data)  # type: ignore[arg-type]
            except codec.DecodeError as e:
                self.decode_errors += 1
                if on_error:
                    on_error(name, e)
                return
            handler(name, msg, time.time_ns())

        zkey = topics.key(self.vehicle, topic) if not raw else f"{topics.PREFIX}/{self.vehicle}/{topic}"
        t = topics.CATALOG.get(topic)
        if t is not None and t.latched:
            from zenoh import ext

            sub: Any = ext.declare_advanced_subscriber(
                self.session, zkey, cb, history=ext.HistoryConfig(detect_late_publishers=True, max_samples=1)
            )
        else:
            sub = self.session.declare_subscriber(zkey, cb)
        self._entities.append(sub)
        return sub

    def queryable(self, name: str, handler: Callable[[dict[str, Any]], dict[str, Any]]) -> Any:
        """Serve a JSON request/reply endpoint. Exceptions become `{error, error_type}` replies."""

        def cb(query: zenoh.Query) -> None:
            try:
                body = codec.decode_json(query.payload.to_bytes() if query.payload is not None else b"")
                if not isinstance(body, dict):
                    raise codec.DecodeError("request body must be a JSON object")
                reply = handler(body)
            except codec.DecodeError as e:
                reply = codec.error_reply(str(e), "BadRequest")
            except Exception as e:  # the reply carries the failure; the service goes on
                reply = codec.error_reply(str(e), type(e).__name__)
            query.reply(query.key_expr, codec.encode_json(reply), encoding=zenoh.Encoding.APPLICATION_JSON)

        q = self.session.declare_queryable(self.key(name), cb)
        self._entities.append(q)
        return q

    def query(self, name: str, body: dict[str, Any] | None = None, timeout_s: float | None = None) -> dict[str, Any]:
        """Ask a queryable; returns its JSON reply (possibly an error reply). Raises QueryTimeout."""
        timeout = self.cfg.query_timeout_s if timeout_s is None else timeout_s
        replies = self.session.get(
            self.key(name),
            payload=codec.encode_json(body or {}),
            timeout=timeout,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        for reply in replies:
            if reply.ok is not None:
                out = codec.decode_json(reply.ok.payload.to_bytes())
                return out if isinstance(out, dict) else {"result": out}
            err = reply.err
            msg = err.payload.to_bytes().decode(errors="replace") if err is not None else "error"
            return codec.error_reply(msg, "ReplyError")
        raise QueryTimeout(f"no answer from {name} within {timeout:g} s")

    def declare_alive(self, service: str) -> Any:
        tok = self.session.liveliness().declare_token(topics.alive_key(self.vehicle, service))
        self._entities.append(tok)
        return tok

    def alive_services(self, timeout_s: float = 1.0) -> set[str]:
        names: set[str] = set()
        for reply in self.session.liveliness().get(topics.alive_key(self.vehicle), timeout=timeout_s):
            if reply.ok is not None:
                names.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return names

    def close(self) -> None:
        self._closed = True
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:
                pass
        self._entities.clear()
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._pubs.clear()
        try:
            self.session.close()
        except Exception:
            pass

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
