"""The service base: session, liveliness, logs, health, timers, clean stop. Components subclass it.

Zenoh callbacks only decode and enqueue; all component code runs on the service's own loop thread
(`run()`), so a core never races with itself.

Every service starts through bus/node.py's `run(S, argv, bus, clock, config)` (tests inject a bus, a clock
and a profile there; its hooks have their defaults here, on `Node`) and declares
the topics it subscribes and publishes and the queryables it serves (`subscribes`, `subscribes_optional`,
`publishes`, `queryables`): `subscribe`, `publish` and `queryable` refuse anything else (UndeclaredTopic).
"""

from __future__ import annotations

import logging
import queue
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar

from bus import messages, topics
from bus import profile as profile_mod
from bus.clock import Clock, FollowedClock, WallClock
from bus.node import Node, UndeclaredTopic, stop_on_signals
from bus.session import Bus

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


class RateMeter:
    """Messages per second over a sliding window of receive times (wall clock)."""

    def __init__(self, window_s: float = 5.0):
        self.window_ns = int(window_s * 1e9)
        self.times: deque[int] = deque()

    def tick(self, t_ns: int) -> None:
        self.times.append(t_ns)
        self._trim(t_ns)

    def _trim(self, now_ns: int) -> None:
        while self.times and now_ns - self.times[0] > self.window_ns:
            self.times.popleft()

    def rate(self, now_ns: int) -> float:
        self._trim(now_ns)
        if len(self.times) < 2:
            return 0.0 if not self.times else 1e9 / self.window_ns
        span = max(now_ns - self.times[0], 1)
        return len(self.times) / (span / 1e9) if span < self.window_ns else len(self.times) * 1e9 / self.window_ns


class _Timer:
    def __init__(self, period_s: float, fn: Callable[[], None], wall: bool):
        self.period_ns = int(period_s * 1e9)
        self.fn = fn
        self.wall = wall
        self.next_ns: int | None = None


class Service(Node):
    """Base of every component service."""

    # The profile tables this service reads besides the common ones ({key: struct}): with no `config`
    # injected, the service loads $AQUABEV_PROFILE (else `sim`) through bus/profile.py with these.
    profile_tables: ClassVar[dict[str, type]] = {}

    def __init__(self, name: str, bus: Bus | None = None, clock: Clock | None = None, config: Any = None):
        self.name = name
        self.profile = config if config is not None else profile_mod.load(None, self.profile_tables)
        self._owns_bus = bus is None
        self.bus = bus if bus is not None else Bus.open(self.profile.bus, retry_s=10.0)
        self.clock: Clock = clock if clock is not None else self._default_clock()
        self._inbox: queue.Queue[tuple[Callable[..., None], tuple[Any, ...]]] = queue.Queue(maxsize=10000)
        self._latest: dict[str, tuple[Callable[..., None], tuple[Any, ...]]] = {}
        self._latest_lock = threading.Lock()
        self._timers: list[_Timer] = []
        self._stop = threading.Event()
        self.rates: dict[str, RateMeter] = {}
        self.counters: dict[str, int] = {}
        self.decode_errors = 0
        self.last_error = ""
        self.state = "ok"
        self.logger = logging.getLogger(name)
        self._inputs = frozenset(self.inputs()) | {"sim/clock"}
        self._outputs = frozenset(self.publishes) | {topics.log_topic(name), topics.health_topic(name)}
        self.bus.declare_alive(name)
        self._log_pub = self.bus.publisher(topics.log_topic(name))
        self.every(1.0 / topics.HEALTH_RATE_HZ, self.publish_health, wall=True)
        # Timers on a followed clock: the loop sleeps until the clock message that makes one due wakes it
        # (`_on_clock`), instead of polling the clock every 2 ms (500 idle wake-ups a second).
        self._clock_wakes = False
        self._sim_due_ns = 0  # the earliest due time of the timers on the service clock (0: unknown yet)
        if isinstance(self.clock, FollowedClock) and self.clock.source in ("sim", "replay"):
            self._clock_wakes = True
            self.bus.subscribe("sim/clock", self._on_clock)

    def _on_clock(self, _topic: str, msg: Any, _recv_ns: int) -> None:
        """Zenoh's thread: follow sim/clock; wake the loop only when a timer on the service clock is due."""
        self.clock.set_ns(msg.stamp_ns)  # type: ignore[attr-defined]
        if msg.stamp_ns >= self._sim_due_ns:
            self._wake()

    def _default_clock(self) -> Clock:
        return FollowedClock("sim") if getattr(self.profile, "clock", "wall") == "sim" else WallClock()

    # --- inputs -------------------------------------------------------------------------------
    def subscribe(self, topic: str, handler: Callable[[Any], None], latest_only: bool = False,
                  accept: Callable[[Any], bool] | None = None) -> None:
        """Call handler(msg) on the service loop for each message; latest_only keeps just the newest.

        `accept(msg)`, on Zenoh's thread: a message it refuses is counted in the input rate but never queued nor
        handed to the loop (a topic shared by many, such as sim/sync, where the handler wants few of them)."""
        if topic not in self._inputs:
            self._undeclared("subscribes to", topic, "subscribes")
        meter = self.rates.setdefault(topic, RateMeter())

        def on_msg(name: str, msg: Any, recv_ns: int) -> None:
            meter.tick(recv_ns)
            if accept is not None and not accept(msg):
                return
            if latest_only:
                with self._latest_lock:
                    self._latest[topic] = (handler, (msg,))
                self._wake()
            else:
                try:
                    self._inbox.put_nowait((handler, (msg,)))
                except queue.Full:
                    self.count("inbox_overflow")

        self.bus.subscribe(topic, on_msg, on_error=self._on_decode_error)

    def _wake(self) -> None:
        try:
            self._inbox.put_nowait((lambda: None, ()))
        except queue.Full:
            pass

    def _on_decode_error(self, topic: str, err: Exception) -> None:
        self.decode_errors += 1
        self.last_error = f"decode error on {topic}: {err}"
        self.log("warning", self.last_error)

    def queryable(self, name: str, handler: Callable[[dict[str, Any]], dict[str, Any]]) -> None:
        """Serve a request on the service loop (so it never races the core); replies JSON."""
        if name not in self.queryables:
            self._undeclared("serves", name, "queryables")

        def on_query(body: dict[str, Any]) -> dict[str, Any]:
            done = threading.Event()
            box: dict[str, Any] = {}

            def run() -> None:
                try:
                    box["reply"] = handler(body)
                except Exception as e:
                    box["reply"] = {"error": str(e), "error_type": type(e).__name__}
                done.set()

            if threading.current_thread() is self._loop_thread or self._loop_thread is None:
                run()
            else:
                self._inbox.put((run, ()))
                if not done.wait(5.0):
                    return {"error": f"{self.name} is busy", "error_type": "Timeout"}
            return box["reply"]

        self.bus.queryable(name, on_query)

    # --- outputs ------------------------------------------------------------------------------
    def publish(self, topic: str, msg: Any) -> None:
        if topic not in self._outputs:
            self._undeclared("publishes", topic, "publishes")
        self.bus.publish(topic, msg)

    def _undeclared(self, verb: str, name: str, attr: str) -> None:
        cls = type(self).__name__
        raise UndeclaredTopic(
            f"service {self.name!r} ({cls}) {verb} {name!r}, which {cls}.{attr} does not declare"
        )

    def count(self, counter: str, n: int = 1) -> None:
        self.counters[counter] = self.counters.get(counter, 0) + n

    def log(self, level: str, message: str) -> None:
        from foxglove_schemas_protobuf.Log_pb2 import Log

        pylevel = {"debug": 10, "info": 20, "warning": 30, "error": 40, "fatal": 50}[level]
        self.logger.log(pylevel, message)
        print(f"[{self.name}] {level.upper()}: {message}", file=sys.stderr, flush=True)
        msg = Log(level=LOG_LEVELS[level], message=message, name=self.name)  # type: ignore[arg-type]
        t = self.clock.now_ns() or time.time_ns()
        msg.timestamp.FromNanoseconds(t)
        try:
            self._log_pub.put(msg)
        except Exception:
            pass
        if level in ("error", "fatal"):
            self.last_error = message

    def health(self) -> messages.ServiceHealth:
        now = time.time_ns()
        rates = {t: round(m.rate(now), 2) for t, m in self.rates.items()}
        expected = {
            t: topics.CATALOG[t].rate_hz for t in self.rates if t in topics.CATALOG and topics.CATALOG[t].rate_hz
        }
        return messages.ServiceHealth(
            stamp_ns=now,
            service=self.name,
            state=self.state,
            input_rates_hz=rates,
            expected_rates_hz=expected,  # type: ignore[arg-type]
            decode_errors=self.decode_errors,
            last_error=self.last_error,
            counters=dict(self.counters),
        )

    def publish_health(self) -> None:
        self.publish(topics.health_topic(self.name), self.health())

    # --- time ---------------------------------------------------------------------------------
    def every(self, period_s: float, fn: Callable[[], None], wall: bool = False) -> None:
        """Run fn every period on the service loop; on the service clock unless wall=True."""
        self._timers.append(_Timer(period_s, fn, wall))

    def _run_timers(self) -> float:
        """Fire due timers; returns how long (wall s) the loop may sleep."""
        sleep = 0.05
        due: int | None = None  # the earliest next due time on the service clock
        for t in self._timers:
            now = time.time_ns() if t.wall else self.clock.now_ns()
            if not t.wall and now == 0:
                due = 0  # a followed clock before its first tick: its first message wakes the loop
                continue
            if t.next_ns is None:
                t.next_ns = now + t.period_ns
            if now >= t.next_ns:
                t.next_ns += t.period_ns
                if t.next_ns < now:  # fell behind: skip rather than burst
                    t.next_ns = now + t.period_ns
                self._call(t.fn)
            if t.wall or self.clock.source == "wall":
                sleep = min(sleep, max((t.next_ns - now) / 1e9, 0.0))
            elif self._clock_wakes:  # sim/clock wakes the loop when the earliest is due (_on_clock)
                due = t.next_ns if due is None else min(due, t.next_ns)
            else:  # a clock set by hand (tests, the barrier's): poll it
                sleep = min(sleep, 0.002)
        self._sim_due_ns = due if due is not None else 1 << 62
        if self._clock_wakes and self.clock.now_ns() >= self._sim_due_ns and self._sim_due_ns:
            sleep = 0.0  # the clock passed a due time while the timers ran: go round at once
        return sleep

    # --- lifecycle ----------------------------------------------------------------------------
    _loop_thread: threading.Thread | None = None

    def _call(self, fn: Callable[..., None], *args: Any) -> None:
        try:
            fn(*args)
        except Exception as e:
            self.last_error = f"{type(e).__name__}: {e}"
            self.count("errors")
            self.log("error", f"{self.last_error}\n{traceback.format_exc(limit=4)}")

    def spin_once(self, timeout_s: float = 0.05) -> None:
        """Handle what is queued and due; tests call this to step a service without threads."""
        sleep = min(self._run_timers(), timeout_s)
        try:
            fn, args = self._inbox.get(timeout=sleep)
            self._call(fn, *args)
            while True:
                fn, args = self._inbox.get_nowait()
                self._call(fn, *args)
        except queue.Empty:
            pass
        with self._latest_lock:
            latest, self._latest = self._latest, {}
        for fn, args in latest.values():
            self._call(fn, *args)

    def on_start(self) -> None:
        """Hook: called on the loop thread before the first spin."""

    def on_stop(self) -> None:
        """Hook: called on the loop thread after the last spin (release hardware here)."""

    def stop(self) -> None:
        self._stop.set()
        self._wake()

    def install_signal_handlers(self) -> None:
        stop_on_signals(self.stop)

    def run(self) -> int:
        self._loop_thread = threading.current_thread()
        self.install_signal_handlers()  # main thread only (bus/node.py)
        self.log("info", f"{self.name} started")
        self._call(self.on_start)
        try:
            while not self._stop.is_set():
                self.spin_once()
        finally:
            self._call(self.on_stop)
            self.log("info", f"{self.name} stopped")
            self.close()
        return 0

    def close(self) -> None:
        if self._owns_bus:
            self.bus.close()
