"""`python -m sonar_driver`: configures the Sonar 3D-15 over HTTP, receives its UDP packets, publishes.

Threads: a bring-up thread (HTTP, which can block and back off) and a UDP receive thread; both only
hand work to the service loop, where the core decodes and everything is published. Outputs:
`sonar/range_image`, `sonar/points` and the static sonar → base_link transform on `tf`. Health adds the
core's counters, packets/s, latency, HTTP state; no valid packet for `degraded_after_s` → degraded.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

from bus import frames, messages
from bus import profile as profile_mod
from bus.clock import Clock
from bus.service import RateMeter, Service
from bus.session import Bus
from sonar_driver.config import SonarConfig
from sonar_driver.http_client import SonarHttp, SonarHttpError
from sonar_driver.range_messages import SonarCore
from sonar_driver.receiver import Receiver, describe

NAME = "sonar_driver"
SYNC_WAIT_S = 5.0  # synchronous: wall seconds a pre-frame request waits for its datagrams (then: lost, counted)


class SimTimeStamps:
    """Synchronous mode's clock mapping: the simulator's Sonar 3D-15 emulator stamps its images on the sim clock,
    which is the services' clock too, so a packet's stamp is its device time, whenever it was received (the
    ClockMapper's smallest receive-minus-device offset would depend on when the datagrams were read)."""

    offset_ns = 0
    resets = 0

    def map(self, device_ns: int, _local_ns: int) -> int:
        return device_ns


def mount_transform(cfg: SonarConfig, stamp_ns: int) -> FrameTransforms:
    import math

    tf = FrameTransform(parent_frame_id="base_link", child_frame_id="sonar")
    tf.timestamp.FromNanoseconds(stamp_ns)
    tf.translation.x, tf.translation.y, tf.translation.z = cfg.mount_xyz_m
    q = frames.quat_from_euler(*(math.radians(a) for a in cfg.mount_rpy_deg))
    tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = q
    return FrameTransforms(transforms=[tf])


class SonarDriver(Service):
    profile_tables = {"sonar": SonarConfig}
    description = (
        "Configure the Water Linked Sonar 3D-15 over HTTP, receive its UDP range images and publish"
        " sonar/range_image, sonar/points and the sonar mount on tf. Settings: the profile's [sonar] table."
    )
    input_errors = (ValueError,)  # a profile without a [sonar] table
    subscribes_optional = ("sim/sync",)  # synchronous ([sonar].sync): the simulator's pre-frame requests
    publishes = ("sonar/range_image", "sonar/points", "tf", "sim/sync")

    def __init__(self, bus: Bus | None = None, clock: Clock | None = None, config: Any = None):
        prof = config if config is not None else profile_mod.load(None, self.profile_tables)
        cfg = getattr(prof, "sonar", None)
        if cfg is None:
            raise ValueError(f"profile {prof.name!r} has no [sonar] table")
        super().__init__(NAME, bus, clock, prof)
        self.cfg: SonarConfig = cfg
        self.core = SonarCore(publish_points=cfg.publish_points, strength_wait_s=cfg.strength_wait_s)
        self.udp_rate = RateMeter()
        self.http_stop = threading.Event()
        self.http = SonarHttp(cfg, self.http_stop, on_retry=lambda m: self._post(self._http_retry, m))
        self.http_state = "starting"  # starting | configured | failing
        self.sonar_version = ""
        self.receiver: Receiver | None = None
        self._receiver_retry_ns = 0
        self.started_ns = time.time_ns()
        self._acoustics_requested = False
        self._bringup: threading.Thread | None = None
        self._configured_ns = 0  # wall time of the last successful bring-up
        self._last_packet_wall_ns = 0
        # synchronous mode: datagrams decoded and sonar/points published so far, the request being answered
        self._handled = self._points = 0
        self._lost = 0  # datagrams the simulator sent that never came (a request that waited out SYNC_WAIT_S)
        self._sync_req: tuple[int, int, float] | None = None  # (frame stamp, datagrams sent, wall deadline)
        self._answered: messages.SyncAck | None = None
        if cfg.sync:
            self.core.clock = SimTimeStamps()  # type: ignore[assignment]
            self.subscribe("sim/sync", self.on_sync)
        self.every(0.1, self._tick, wall=True)
        self.every(cfg.tf_period_s, self._publish_tf)

    # --- hand-off from the threads to the loop ------------------------------------------------
    def _post(self, fn: Any, *args: Any) -> None:
        try:
            self._inbox.put_nowait((fn, args))
        except queue.Full:
            self.count("inbox_overflow")

    def _on_datagram(self, data: bytes, recv_ns: int) -> None:  # receive thread
        self._last_packet_wall_ns = time.time_ns()
        self.udp_rate.tick(self._last_packet_wall_ns)
        self._post(self._handle, data, recv_ns)

    def _handle(self, data: bytes, recv_ns: int) -> None:
        if recv_ns == 0:  # a followed clock before its first tick: no time to stamp with
            if not self.cfg.sync:
                self.count("before_clock")
                return
            recv_ns = 1  # synchronous: stamped with the device's (the simulator's) time, not this one
        if self.cfg.inject_delay_s > 0:
            time.sleep(self.cfg.inject_delay_s)  # tests: a slow or loaded driver
        bad_before = self.core.counters["bad_packets"]
        for topic, msg in self.core.feed(data, recv_ns):
            self._publish_out(topic, msg)
        if self.core.counters["bad_packets"] > bad_before and self.core.counters["bad_packets"] <= 5:
            self.log("warning", f"bad sonar packet: {self.core.last_error}")  # the first few; then counted
        self._handled += 1
        if self._sync_req is not None:
            self._maybe_answer()

    def _publish_out(self, topic: str, msg: Any) -> None:
        self.publish(topic, msg)
        if topic == "sonar/points":
            self._points += 1

    # --- synchronous mode ---------------------------------------------------------------------
    def on_sync(self, msg: messages.SyncAck) -> None:
        """The simulator's pre-frame request: answer it once the datagrams it has sent are decoded and their
        sonar/points published (or after SYNC_WAIT_S: the rest were lost on the way, counted)."""
        if msg.phase != "request" or msg.sonar_datagrams < 0:
            return
        done = self._answered
        if done is not None and msg.stamp_ns <= done.stamp_ns:
            if msg.stamp_ns == done.stamp_ns:  # asked again (our answer crossed it): the same answer
                self.publish("sim/sync", done)
            return
        self._sync_req = (msg.stamp_ns, msg.sonar_datagrams, time.monotonic() + SYNC_WAIT_S)
        self._maybe_answer()

    def _maybe_answer(self) -> None:
        assert self._sync_req is not None
        stamp, sent, deadline = self._sync_req
        if self._handled + self._lost < sent:
            if time.monotonic() < deadline:
                return
            missing = sent - self._handled - self._lost
            self._lost += missing
            self.count("sync_datagrams_lost", missing)
            self.log("warning", f"the frame at {stamp}: {missing} sonar datagrams of the simulator's did not come in"
                                f" {SYNC_WAIT_S:g} s")
        self._sync_req = None
        # every shot sent so far is in: a range image whose bitmap is not among them will not get one
        for topic, msg in self.core.flush(self.clock.now_ns(), force=True):
            self._publish_out(topic, msg)
        self._answered = messages.SyncAck(node=self.name, stamp_ns=stamp, phase="sonar",
                                          sonar_datagrams=self._handled, sonar_points=self._points)
        self.publish("sim/sync", self._answered)

    # --- HTTP bring-up ------------------------------------------------------------------------
    def _start_bring_up(self) -> None:
        self._bringup = threading.Thread(target=self._bring_up_loop, name="sonar-http", daemon=True)
        self._bringup.start()

    def _maybe_bring_up_again(self) -> None:
        """Configured, yet silent: the sonar may have rebooted (acoustics are off at every boot)."""
        if self.http_state != "configured" or (self._bringup is not None and self._bringup.is_alive()):
            return
        wait_s = max(2 * self.cfg.degraded_after_s, self.cfg.http_backoff_max_s)
        now = time.time_ns()
        last = max(self._configured_ns, self._last_packet_wall_ns)
        if now - last > wait_s * 1e9:
            self.count("http_rebringups")
            self.log("warning", f"no sonar packets for {wait_s:g} s after configuring: configuring again")
            self._configured_ns = now
            self._start_bring_up()

    def _bring_up_loop(self) -> None:
        while not self.http_stop.is_set():
            self._acoustics_requested = self.cfg.configure and self.cfg.acoustics
            try:
                info = self.http.bring_up()
            except SonarHttpError as e:
                self._post(self._http_failed, str(e))
                if self.http_stop.wait(self.cfg.http_backoff_max_s):
                    return
                continue
            self._post(self._http_up, info)
            return

    def _http_retry(self, message: str) -> None:
        self.count("http_retries")
        self.log("warning", message)

    def _http_failed(self, message: str) -> None:
        self.count("http_bringup_failures")
        self.http_state = "failing"
        self.last_error = message
        self.log("error", f"{message}; trying the bring-up again in {self.cfg.http_backoff_max_s:g} s")

    def _http_up(self, info: Any) -> None:
        self.http_state = "configured"
        self._configured_ns = time.time_ns()
        self.sonar_version = info.version_short
        bad = {k: v for k, v in info.status.items() if v != "ok"}
        self.log(
            "info",
            f"{info.product_name} {info.version_short} at {self.http.where} configured"
            f" ({'status ' + str(bad) if bad else 'status ok'}); receiving {describe(self.cfg)}",
        )

    # --- loop ---------------------------------------------------------------------------------
    def on_start(self) -> None:
        self._open_receiver()
        self._start_bring_up()
        self._publish_tf()

    def _open_receiver(self) -> None:
        try:
            self.receiver = Receiver(
                self.cfg,
                self._on_datagram,
                on_error=lambda m: self._post(self.log, "warning", m),
                now_ns=self.clock.now_ns,
            )
        except OSError as e:
            self.count("udp_open_failures")
            self.last_error = f"cannot open UDP {describe(self.cfg)}: {e.strerror or e}"
            self.log("error", self.last_error + "; retrying in 5 s")
            self._receiver_retry_ns = time.time_ns() + 5_000_000_000
            return
        self.receiver.start()

    def _tick(self) -> None:
        if self.receiver is None and time.time_ns() >= self._receiver_retry_ns:
            self._open_receiver()
        if self._sync_req is not None:
            self._maybe_answer()  # its datagrams lost: answer after SYNC_WAIT_S
        elif not self.cfg.sync:  # synchronous, a frame's request flushes (a sim-time wait means nothing here)
            for topic, msg in self.core.flush(self.clock.now_ns()):
                self._publish_out(topic, msg)
        self.state = self._state()
        self._maybe_bring_up_again()

    def _state(self) -> str:
        last = self.core.last_packet_ns
        now = self.clock.now_ns()
        silent_s = (time.time_ns() - self.started_ns if last is None else now - last) / 1e9
        if self.receiver is None or silent_s > self.cfg.degraded_after_s or self.http_state == "failing":
            return "degraded"
        return "ok"

    def _publish_tf(self) -> None:
        self.publish("tf", mount_transform(self.cfg, self.clock.now_ns() or time.time_ns()))

    def health(self) -> messages.ServiceHealth:
        h = super().health()
        h.state = self._state()
        h.input_rates_hz["udp"] = round(self.udp_rate.rate(time.time_ns()), 2)
        c = dict(self.core.counters)
        if self.core.last_latency_ms is not None:
            c["latency_us"] = int(self.core.last_latency_ms * 1000)
        if self.core.clock.offset_ns is not None:
            c["clock_offset_ms"] = int(self.core.clock.offset_ns / 1e6)
        c["clock_resets"] = self.core.clock.resets
        c["http_failures"] = self.http.failures
        c["http_configured"] = int(self.http_state == "configured")
        h.counters.update(c)
        if not h.last_error and self.core.last_error:
            h.last_error = self.core.last_error
        return h

    def on_stop(self) -> None:
        self.http_stop.set()
        if self.receiver is not None:
            self.receiver.close()
        for topic, msg in self.core.flush(self.clock.now_ns(), force=True):
            self.publish(topic, msg)
        if self.cfg.disable_acoustics_on_stop and self._acoustics_requested:
            quick = SonarHttp(msgspec_replace(self.cfg, http_retries=1, http_backoff_s=0.2))
            quick.client = self.http.client  # already connected: no second `about`
            try:
                quick.disable_acoustics()
                self.log("info", "acoustics disabled")
            except SonarHttpError as e:
                self.log("warning", f"could not disable acoustics on stop: {e}")


def msgspec_replace(cfg: SonarConfig, **changes: Any) -> SonarConfig:
    import msgspec

    return msgspec.structs.replace(cfg, **changes)
