"""Link command semantics against a scripted autopilot on a real UDP socket: IN_PROGRESS waits longer,
ACKs from other components are ignored, an ACK not confirmed by the heartbeat is an error, and the
vehicle's state comes only from the 1/1 SUBMARINE heartbeat."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

import vehicle.connection  # noqa: F401
from bus.clock import WallClock
from tests.ardusub_helpers import free_udp_port, vehicle_config, wait_until
from vehicle.link import CommandError, Link


class ScriptedAutopilot:
    """Heartbeats as 1/1 (type 12) plus a BlueOS-like 1/194 heartbeat claiming armed; answers commands."""

    def __init__(self, port: int, on_command: Callable[[Any, Any], None]):
        from pymavlink import mavutil  # after vehicle.connection has set MAVLINK20

        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1
        )
        self.blueos = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=194
        )
        self.armed = False
        self.mode = 19
        self.commands: list[Any] = []
        self.on_command = on_command
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(
            12, 3, 81 | (128 if self.armed else 0), self.mode, 4 if self.armed else 3
        )
        self.blueos.mav.heartbeat_send(18, 8, 128, 0, 4)

    def run(self) -> None:
        next_hb = 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_hb:
                self.heartbeat()
                next_hb = time.monotonic() + 0.3
            m = self.conn.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.05)
            if m is not None and m.command != 511:
                self.commands.append(m)
                self.on_command(self, m)

    def ack(self, cmd: int, result: int, compid: int = 1) -> None:
        c = self.conn if compid == 1 else self.blueos
        c.mav.command_ack_send(cmd, result, 0, 0, 0, 0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.conn.close()
        self.blueos.close()


def _pair(on_command: Callable[[Any, Any], None]) -> tuple[ScriptedAutopilot, Link]:
    port = free_udp_port()
    link = Link(vehicle_config(port, confirm_timeout_s=1.5, pilot_input_failsafe=False), WallClock())
    link.open()
    ap = ScriptedAutopilot(port, on_command)
    assert wait_until(lambda: link.up, 10)
    return ap, link


def test_in_progress_waits_longer_without_resending():
    def answer(ap: ScriptedAutopilot, m: Any) -> None:
        ap.ack(m.command, 5)  # IN_PROGRESS

        def later() -> None:
            time.sleep(1.2)  # beyond command_timeout_s (0.7)
            ap.armed = True
            ap.ack(m.command, 0)
            ap.heartbeat()

        threading.Thread(target=later, daemon=True).start()

    ap, link = _pair(answer)
    try:
        assert link.arm().result(10) == "ACCEPTED"
        assert len(ap.commands) == 1  # IN_PROGRESS meant "wait", not "resend"
    finally:
        link.close()
        ap.close()


def test_ack_from_another_component_is_not_the_answer_and_retries_count_up():
    def answer(ap: ScriptedAutopilot, m: Any) -> None:
        ap.ack(m.command, 0, compid=194)  # the BlueOS component answers: not ours
        if m.confirmation >= 2:
            ap.armed = True
            ap.ack(m.command, 0)
            ap.heartbeat()

    ap, link = _pair(answer)
    try:
        assert link.arm().result(10) == "ACCEPTED"
        assert [c.confirmation for c in ap.commands] == [0, 1, 2]
    finally:
        link.close()
        ap.close()


def test_accepted_but_never_confirmed_by_heartbeat_is_an_error_and_blueos_heartbeat_is_ignored():
    ap, link = _pair(lambda ap, m: ap.ack(m.command, 0))  # ACKs, never arms; 1/194 keeps saying 128
    try:
        with pytest.raises(CommandError, match="not confirmed"):
            link.arm().result(10)
        assert link.hb.armed is False
    finally:
        link.close()
        ap.close()


def test_no_ack_at_all_gives_up_after_the_retries():
    ap, link = _pair(lambda ap, m: None)
    try:
        with pytest.raises(CommandError, match="no COMMAND_ACK .* after 4 tries"):
            link.disarm().result(10)
        assert len(ap.commands) == 4
    finally:
        link.close()
        ap.close()
