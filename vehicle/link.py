"""The MAVLink link to ArduSub: one pymavlink connection, our HEARTBEAT, link up/lost, message rates,
commands that wait for their COMMAND_ACK, and the GUIDED setpoint and neutral MANUAL_CONTROL streams.

Everything on the wire happens on the link's own thread, so a slow command never delays a heartbeat.
Periodic sends and the link watchdog run on the service clock (simulated time works); ACK and confirm
timeouts are wall time, as they are wire round trips. Every wait has a timeout.

Over UDP each datagram is parsed on its own, as MAVLink's UDP transport means it (one or more whole
packets per datagram): pymavlink's parser keeps unparsed bytes for the next read, so one junk byte (an
0xFD read as a packet start) swallowed the heartbeats that followed it and caused link loss. What is left
of a datagram after its whole packets is dropped with it and counted as BAD_DATA.

With `[vehicle.signing]` everything we send is MAVLink 2 signed (pymavlink's signing, vehicle/signing.py).
With `require` on, pymavlink's parser refuses unsigned and badly signed messages (they come out as BAD_DATA
"Invalid signature"); the link drops them before anything sees them and counts them in
`signature_rejected`, so a spoofed heartbeat never keeps the link up and a spoofed ACK never completes a
command.

Synchronous simulation (`[vehicle].sync`, docs/architecture.md): the link thread only receives; everything it
would send (heartbeat, rates, MANUAL_CONTROL, the setpoint, commands and their retries) goes out when the
service calls `flush()` once per camera frame, after the mission's setpoint for that frame, and the answer is
how many packets the link has sent in all, so the simulator can take exactly those before it steps on.

The autopilot's state (armed, mode, system status, heartbeat time, status texts) is one record,
`Link.state` (vehicle/autopilot_state.py), fed on this thread as each message comes off the wire and before the
message is queued in `inbox` for the service; the service's telemetry decoder and safety read the same record.
A message that finds `inbox` full is dropped and counted in `state.dropped` (the service's health shows it as
`mavlink_inbox_dropped`). Protocol numbers are pymavlink's enums; ArduSub's modes are vehicle/modes.py.
"""

from __future__ import annotations

import os
import queue
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bus.clock import Clock
from vehicle import connection, modes, signing
from vehicle.autopilot_state import AutopilotState
from vehicle.config import VehicleConfig
from vehicle.telemetry import MESSAGE_IDS

CMD_ARM, CMD_SET_MODE = mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE
CMD_INTERVAL, CMD_REQUEST_MSG = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE
SET_MODE_MSG_ID = mavlink.MAVLINK_MSG_ID_SET_MODE  # ArduSub acks the SET_MODE message with command = 11
FORCE_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm/disarm whatever the checks say (no enum)
# MAV_RESULT names; pymavlink 2.4's dialect lacks CANCELLED (6) and UNSUPPORTED_MAV_FRAME (9)
RESULTS: dict[int, str] = {
    **{6: "CANCELLED", 9: "UNSUPPORTED_MAV_FRAME"},
    **{k: e.name.removeprefix("MAV_RESULT_") for k, e in mavlink.enums["MAV_RESULT"].items()
       if not e.name.endswith("_ENUM_END")},
}
ACCEPTED, TEMP_REJECTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED, IN_PROGRESS = mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_IN_PROGRESS
MAV_FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
# SET_POSITION_TARGET type masks: the fields ArduSub is to ignore (the emulator decodes with the same groups)
IGNORE_POS = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
               | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
IGNORE_VEL = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
               | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
IGNORE_ACC = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
               | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
IGNORE_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
IGNORE_YAW_RATE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
MASK_POS_YAW = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE  # 0x9F8: position + yaw
MASK_POS = MASK_POS_YAW | IGNORE_YAW  # 0xDF8
MASK_VEL_YAW = IGNORE_POS | IGNORE_ACC | IGNORE_YAW_RATE  # 0x9C7
MASK_VEL_YAW_RATE = IGNORE_POS | IGNORE_ACC | IGNORE_YAW  # 0x5C7
MASK_VEL = MASK_VEL_YAW | IGNORE_YAW  # 0xDC7
MASK_POS_VEL_YAW = IGNORE_ACC | IGNORE_YAW_RATE  # 0x9C0
MASK_POS_VEL = MASK_POS_VEL_YAW | IGNORE_YAW  # 0xDC0
INBOX_SIZE = 5000  # messages waiting for the service; more are dropped and counted
DATAGRAM_KINDS = frozenset({"udpin", "udpout", "udp", "udpbcast"})  # pymavlink's mavudp: one read, one datagram


class CommandError(RuntimeError):
    """The autopilot refused a command, never answered, or did not confirm it."""


@dataclass
class WireSetpoint:
    """What goes into SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED), already clamped by safety."""

    position: tuple[float, float, float] | None = None
    velocity: tuple[float, float, float] | None = None
    yaw: float | None = None
    yaw_rate: float | None = None
    stamp_ns: int = 0  # when safety produced it (for latency measurement)

    def type_mask(self) -> int:
        if self.position is not None and self.velocity is not None:
            return MASK_POS_VEL_YAW if self.yaw is not None else MASK_POS_VEL
        if self.position is not None:
            return MASK_POS_YAW if self.yaw is not None else MASK_POS
        if self.yaw_rate is not None:
            return MASK_VEL_YAW_RATE
        return MASK_VEL_YAW if self.yaw is not None else MASK_VEL


@dataclass
class _Command:
    command: int
    params: list[float]
    future: Future[str]
    label: str
    confirm: Callable[[Link], bool] | None = None
    as_set_mode_msg: bool = False
    tries: int = 0
    deadline: float = 0.0
    confirm_deadline: float | None = None
    fallback_done: bool = False
    retries: int = 0


@dataclass
class LinkEvent:
    kind: str  # "up" | "lost" | "command"
    stamp_ns: int
    text: str = ""


class Link:
    def __init__(self, cfg: VehicleConfig, clock: Clock, inbox_size: int = INBOX_SIZE):
        self.cfg = cfg
        self.clock = clock
        self.conn_spec = connection.parse(cfg.connection, cfg.baud)
        self.conn: Any = None
        self.inbox: queue.Queue[tuple[Any, int]] = queue.Queue(maxsize=inbox_size)
        self.events: queue.Queue[LinkEvent] = queue.Queue()
        self.up = False
        self.state = AutopilotState(target=(cfg.target_system, cfg.target_component))
        self.sent: dict[str, int] = {}
        self._commands: deque[_Command] = deque()
        self._active: _Command | None = None
        self._cmd_lock = threading.Lock()
        self._setpoint: WireSetpoint | None = None
        self._setpoint_dirty = False
        self._next: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wake_r, self._wake_w = os.pipe()
        self.on_setpoint_sent: Callable[[WireSetpoint, int], None] | None = None
        self._calls: list[Callable[[], None]] = []
        self.signature_rejected = 0  # unsigned or badly signed messages dropped (signing with require)
        self.sync = bool(getattr(cfg, "sync", False))
        self.packets_out = 0  # packets written to the autopilot (synchronous mode counts them for the simulator)
        self._flushes: list[Future[int]] = []

    # --- lifecycle -------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the connection (raises connection.LinkOpenError, also for a signing key file that went bad
        since the profile was loaded) and start the link thread."""
        key = None
        if self.cfg.signing is not None:
            try:
                key = self.cfg.signing.key()
            except signing.KeyFileError as e:
                raise connection.LinkOpenError(f"vehicle.signing.key_file: {e}") from None
        self.conn = connection.open_connection(self.conn_spec, self.cfg.source_system, self.cfg.source_component)
        self._count_writes(self.conn)
        if key is not None and self.cfg.signing is not None:
            signing.setup_connection(
                self.conn, key, self.cfg.signing.link_id, self.cfg.signing.require, self._on_signature_reject
            )
        self._thread = threading.Thread(target=self._run, name="mavlink-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(3.0)
        if self.conn is not None:
            try:
                self.conn.close()
            except Exception:
                pass
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        with self._cmd_lock:
            pending = list(self._commands) + ([self._active] if self._active else [])
            self._commands.clear()
            self._active = None
        for c in pending:
            if not c.future.done():
                c.future.set_exception(CommandError(f"{c.label}: link closed"))

    def _count_writes(self, conn: Any) -> None:
        """Count each packet pymavlink writes (one `write` per packet; a udpin link that has not heard a peer
        yet sends nothing, and that is not counted)."""
        write = conn.write

        def counted(buf: Any) -> Any:
            sent = not getattr(conn, "udp_server", False) or bool(getattr(conn, "clients", None))
            r = write(buf)
            if sent:
                self.packets_out += 1
            return r

        conn.write = counted

    def flush(self) -> Future[int]:
        """Synchronous mode: send what is due now (on the service clock), the setpoint if it changed and the next
        command, on the link thread; the future gives the packets sent in all once they are on the wire."""
        fut: Future[int] = Future()
        with self._cmd_lock:
            self._flushes.append(fut)
        self._wake()
        return fut

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass

    # --- the service's API -------------------------------------------------------------------------
    def set_setpoint(self, sp: WireSetpoint | None) -> None:
        """The target to stream in GUIDED (None: stop). Sent at once when it changes, then periodically."""
        old, self._setpoint = self._setpoint, sp
        if sp is not None and (
            old is None
            or (old.position, old.velocity, old.yaw, old.yaw_rate) != (sp.position, sp.velocity, sp.yaw, sp.yaw_rate)
        ):
            self._setpoint_dirty = True
            self._wake()

    def command(
        self,
        command: int,
        params: list[float],
        label: str = "",
        confirm: Callable[[Link], bool] | None = None,
        urgent: bool = False,
        as_set_mode_msg: bool = False,
    ) -> Future[str]:
        fut: Future[str] = Future()
        c = _Command(
            command,
            (list(params) + [0.0] * 7)[:7],
            fut,
            label or f"command {command}",
            confirm,
            as_set_mode_msg,
        )
        with self._cmd_lock:
            if urgent:
                self._commands.appendleft(c)
            else:
                self._commands.append(c)
        self._wake()
        return fut

    def arm(self, force: bool = False) -> Future[str]:
        return self.command(
            CMD_ARM,
            [1.0, FORCE_MAGIC if force else 0.0],
            "arm",
            confirm=lambda lk: lk.state.armed is True,
            urgent=True,
        )

    def disarm(self, force: bool = False) -> Future[str]:
        return self.command(
            CMD_ARM,
            [0.0, FORCE_MAGIC if force else 0.0],
            "disarm",
            confirm=lambda lk: lk.state.armed is False,
            urgent=True,
        )

    def set_mode(self, mode: str | int) -> Future[str]:
        number = mode if isinstance(mode, int) else modes.number_of(mode)
        return self.command(
            CMD_SET_MODE,
            [float(modes.CUSTOM_MODE_ENABLED), float(number)],
            f"mode {modes.name_of(number)}",
            confirm=lambda lk: lk.state.mode == number,
            urgent=True,
        )

    def set_message_interval(self, message_id: int, rate_hz: float) -> Future[str]:
        interval = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        return self.command(
            CMD_INTERVAL, [float(message_id), interval, 0, 0, 0, 0, 0], f"message interval {message_id}"
        )

    def request_message(self, message_id: int) -> Future[str]:
        return self.command(CMD_REQUEST_MSG, [float(message_id)], f"request message {message_id}")

    def request_param(self, name: str) -> None:
        self._call(
            lambda: self.conn.mav.param_request_read_send(
                self.cfg.target_system, self.cfg.target_component, name.encode(), -1
            )
        )

    def _call(self, fn: Callable[[], None]) -> None:
        with self._cmd_lock:
            self._calls.append(fn)
        self._wake()

    # --- the link thread -------------------------------------------------------------------------
    def _run(self) -> None:
        fd = getattr(self.conn, "fd", None)
        while not self._stop.is_set():
            rlist = [self._wake_r] + ([fd] if fd is not None else [])
            try:
                ready, _, _ = select.select(rlist, [], [], 0.02)
            except (OSError, ValueError):
                ready = []
            if self._wake_r in ready:
                try:
                    os.read(self._wake_r, 4096)
                except OSError:
                    pass
            try:
                self._receive()
                if not self.sync:
                    self._periodic()
                    self._drive_commands()
                else:
                    self._flush_now()
            except Exception as e:  # keep the link alive; the service sees the event
                self.events.put(LinkEvent("error", self.clock.now_ns(), f"{type(e).__name__}: {e}"))
                time.sleep(0.05)
        self._flush_now(run=False)

    def _flush_now(self, run: bool = True) -> None:
        """Synchronous mode: one round of sends for each flush asked for (failed sends still answer)."""
        with self._cmd_lock:
            flushes, self._flushes = self._flushes, []
        if not flushes:
            return
        try:
            if run:
                self._periodic()
                self._drive_commands()
        finally:
            for f in flushes:
                if not f.done():
                    f.set_result(self.packets_out)

    def _receive(self) -> None:
        datagrams = self.conn_spec.kind in DATAGRAM_KINDS
        for _ in range(500):
            if datagrams:
                msgs = self._recv_datagram()
                if msgs is None:
                    return
                for msg in msgs:
                    self._on_message(msg)
                continue
            msg = self.conn.recv_msg()
            if msg is None:
                return
            self._on_message(msg)

    def _recv_datagram(self) -> list[Any] | None:
        """The packets of one UDP datagram, parsed with nothing carried over from the one before and nothing
        kept for the next (a cut packet comes back as BAD_DATA); None when no datagram is waiting."""
        conn = self.conn
        conn.pre_message()
        data = conn.recv()  # mavudp.recv: one recvfrom, and the sender's address for our replies
        if not data:
            return None
        if conn.first_byte:
            conn.auto_mavlink_version(data)
        msgs = parse_datagram(conn.mav, data)
        for m in msgs:
            conn.post_message(m)
        return msgs

    def _on_signature_reject(self, _msg_id: int) -> None:
        self.signature_rejected += 1

    @property
    def hb(self) -> AutopilotState:
        """The autopilot state record (the name the tests and tools knew it by)."""
        return self.state

    def _on_message(self, msg: Any) -> None:
        if signing.is_signature_reject(msg):
            return  # refused for its signature: counted by the parser's callback, never acted on
        now = self.clock.now_ns()
        typ = msg.get_type()
        heartbeats = self.state.heartbeats
        events = self.state.feed(msg, now)
        if events is not None:
            if self.state.heartbeats != heartbeats and not self.up:
                self.up = True
                self.events.put(LinkEvent("up", now))
                self._next.pop("rates", None)  # request rates at once on (re)connect
            for ev in events:
                self.events.put(LinkEvent("autopilot", now, ev))
        elif typ == "COMMAND_ACK" and self.state.ours(msg):
            self._on_ack(msg)
        try:
            self.inbox.put_nowait((msg, now))
        except queue.Full:
            self.state.dropped += 1

    def _due(self, name: str, period_s: float, now: int) -> bool:
        nxt = self._next.get(name)
        if nxt is None or now >= nxt:
            self._next[name] = now + int(period_s * 1e9)
            return True
        return False

    def _periodic(self) -> None:
        now = self.clock.now_ns()
        with self._cmd_lock:
            calls, self._calls = self._calls, []
        for fn in calls:
            fn()
        if now == 0:
            return  # a simulated clock before its first tick
        mav = self.conn.mav
        signing.advance(mav)
        if self._due("heartbeat", self.cfg.heartbeat_period_s, now):
            gcs = self.cfg.source_system == 255
            mav.heartbeat_send(
                mavlink.MAV_TYPE_GCS if gcs else mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE,
            )
            self.sent["HEARTBEAT"] = self.sent.get("HEARTBEAT", 0) + 1
        hb_ns = self.state.heartbeat_ns
        if self.up and hb_ns is not None and now - hb_ns > self.cfg.link_timeout_s * 1e9:
            self.up = False
            self.events.put(LinkEvent("lost", now, f"no autopilot heartbeat for {self.cfg.link_timeout_s:g} s"))
        if self.up and self._due("rates", self.cfg.rate_request_period_s, now):
            for name, hz in self.cfg.message_rates_hz.items():
                self.set_message_interval(MESSAGE_IDS[name], hz)
            for p in ("BARO2_GND_PRESS", "BARO_SPEC_GRAV"):
                mav.param_request_read_send(self.cfg.target_system, self.cfg.target_component, p.encode(), -1)
        if self.cfg.pilot_input_failsafe and self._due("manual", self.cfg.manual_control_period_s, now):
            mav.manual_control_send(self.cfg.target_system, 0, 0, 500, 0, 0)  # neutral; z 500 is ArduSub's zero
            self.sent["MANUAL_CONTROL"] = self.sent.get("MANUAL_CONTROL", 0) + 1
        sp = self._setpoint
        if (
            sp is not None
            and self.state.mode == modes.GUIDED
            and (self._setpoint_dirty or self._due("setpoint", self.cfg.setpoint_period_s, now))
        ):
            self._setpoint_dirty = False
            self._next["setpoint"] = now + int(self.cfg.setpoint_period_s * 1e9)
            self._send_setpoint(sp)

    def _send_setpoint(self, sp: WireSetpoint) -> None:
        mav = self.conn.mav
        mav.send(setpoint_message(mav, sp, self.clock.now_ns(), self.cfg.target_system, self.cfg.target_component))
        self.sent["SET_POSITION_TARGET_LOCAL_NED"] = self.sent.get("SET_POSITION_TARGET_LOCAL_NED", 0) + 1
        if self.on_setpoint_sent is not None:
            self.on_setpoint_sent(sp, time.perf_counter_ns())

    # --- commands ----------------------------------------------------------------------------------
    def _send_command(self, c: _Command) -> None:
        mav = self.conn.mav
        if c.as_set_mode_msg:
            mav.set_mode_send(self.cfg.target_system, int(c.params[0]), int(c.params[1]))
        else:
            mav.command_long_send(
                self.cfg.target_system, self.cfg.target_component, c.command, min(c.tries, 255), *c.params
            )  # confirmation counts the retransmissions
        c.tries += 1
        c.deadline = self._cmd_now() + self.cfg.command_timeout_s

    def _finish(self, c: _Command, result: str | None, error: str | None = None) -> None:
        if error is not None:
            c.future.set_exception(CommandError(error))
        else:
            c.future.set_result(result or "ACCEPTED")
        self.events.put(LinkEvent("command", self.clock.now_ns(), f"{c.label}: {error or result}"))
        self._active = None

    def _cmd_now(self) -> float:
        """The time command timeouts run on: wall time (wire round trips), or, synchronous, the service clock, as
        the round trips then take frames, however long a frame takes on this machine."""
        return self.clock.now_ns() / 1e9 if self.sync else time.monotonic()

    def _drive_commands(self) -> None:
        with self._cmd_lock:
            if self._active is None and self._commands:
                self._active = self._commands.popleft()
                self._send_command(self._active)
                return
        c = self._active
        if c is None:
            return
        now = self._cmd_now()
        if c.confirm_deadline is not None:
            if c.confirm is not None and c.confirm(self):
                self._finish(c, "ACCEPTED")
            elif now > c.confirm_deadline:
                self._finish(
                    c,
                    None,
                    f"{c.label}: acknowledged but not confirmed by the autopilot's heartbeat"
                    f" within {self.cfg.confirm_timeout_s:g} s",
                )
            return
        if now > c.deadline:
            if c.tries >= self.cfg.command_retries:
                self._finish(
                    c,
                    None,
                    f"{c.label}: no COMMAND_ACK from {self.cfg.target_system}/"
                    f"{self.cfg.target_component} after {c.tries} tries",
                )
            else:
                self._send_command(c)

    def _on_ack(self, ack: Any) -> None:
        c = self._active
        if c is None:
            return
        expected = SET_MODE_MSG_ID if c.as_set_mode_msg else c.command
        if ack.command != expected and not (c.command == CMD_SET_MODE and ack.command == SET_MODE_MSG_ID):
            return
        res = int(ack.result)
        if res == IN_PROGRESS:
            c.deadline = self._cmd_now() + 3 * self.cfg.command_timeout_s  # more ACKs follow: wait longer
            return
        if res == TEMP_REJECTED:
            c.deadline = self._cmd_now() + self.cfg.command_timeout_s  # retried on the timeout
            return
        if res == UNSUPPORTED and c.command == CMD_SET_MODE and not c.as_set_mode_msg and not c.fallback_done:
            c.as_set_mode_msg, c.fallback_done, c.tries = True, True, 0  # older firmware: try SET_MODE
            self._send_command(c)
            return
        if res != ACCEPTED:
            t, text = self.state.last_text
            why = f": {text}" if text and time.monotonic() - t < 2.0 else ""
            self._finish(c, None, f"{c.label} refused by the autopilot ({RESULTS.get(res, res)}){why}")
            return
        if c.confirm is None or c.confirm(self):
            self._finish(c, "ACCEPTED")
        else:
            c.confirm_deadline = self._cmd_now() + self.cfg.confirm_timeout_s


def parse_datagram(mav: Any, data: bytes) -> list[Any]:
    """Every packet of one datagram, parsed by pymavlink's parser `mav` from a clean state: junk comes back
    as BAD_DATA messages, and so do the bytes of a packet cut short at the datagram's end; nothing is kept
    for the next datagram. Never raises for any bytes."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    _reset_parser(mav)
    try:
        msgs = mav.parse_buffer(data) or []
    except mavlink.MAVError as e:  # only without robust parsing; the datagram is dropped
        msgs = [mavlink.MAVLink_bad_data(bytearray(data), str(e))]
    if mav.buf_len() > 0:
        msgs.append(mavlink.MAVLink_bad_data(mav.buf[mav.buf_index :], "cut short at the end of its datagram"))
    _reset_parser(mav)
    return msgs


def _reset_parser(mav: Any) -> None:
    """pymavlink's parser state back to "no bytes seen" (the attributes its MAVLink.__init__ sets)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav.buf, mav.buf_index = bytearray(), 0
    mav.expected_length, mav.have_prefix_error = mavlink.HEADER_LEN_V1 + 2, False


def setpoint_message(mav: Any, sp: WireSetpoint, now_ns: int, target_system: int, target_component: int) -> Any:
    """The SET_POSITION_TARGET_LOCAL_NED that carries a (clamped) setpoint to ArduSub."""
    p = sp.position or (0.0, 0.0, 0.0)
    v = sp.velocity or (0.0, 0.0, 0.0)
    return mav.set_position_target_local_ned_encode(
        now_ns // 1_000_000 % 2**32,
        target_system,
        target_component,
        MAV_FRAME_LOCAL_NED,
        sp.type_mask(),
        p[0],
        p[1],
        p[2],
        v[0],
        v[1],
        v[2],
        0.0,
        0.0,
        0.0,
        sp.yaw or 0.0,
        sp.yaw_rate or 0.0,
    )
