"""Live beside QGroundControl (issue #14 item 3). BlueOS's router sends every autopilot message to each of its
UDP client endpoints; the ArduSub emulator, given the same two outputs, stands in for it: the GCS Client Link
to QGC's 14550 and the stack's own endpoint on the port `config/pool.toml` listens on. Both a stand-in QGC and
the stack's real vehicle link receive the heartbeats; QGC keeps ArduSub's GCS sysid, so the pilot's joystick
is accepted with the stack running, and the stack's commands are accepted from its companion ids."""

from __future__ import annotations

import errno
import socket
import subprocess
import sys
import time
from typing import Any

import msgspec
import pytest

from aquabev import stack as profile_mod
from bus.clock import WallClock
from tests.ardusub_helpers import free_udp_port, wait_until
from tests.conftest import REPO, child_env, stop_process
from vehicle import connection
from vehicle.link import Link

QGC_PORT = 14550  # QGroundControl's default UDP port: BlueOS's GCS Client Link sends there
STACK_PORT = 14551  # docs/pool.md: the stack's own BlueOS UDP client endpoint
GCS_SYSID = 255  # ArduSub's MAV_GCS_SYSID (SYSID_MYGCS): QGC's default
HOST = "127.0.0.2"  # a loopback address of its own: a dry run elsewhere on this machine binds 127.0.0.1:14550


def _ports() -> tuple[int, int, str]:
    """The documented ports when this machine has them free, else a free pair (the property is the same)."""
    for port in (QGC_PORT, STACK_PORT):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((HOST, port))
            except OSError as e:
                if e.errno != errno.EADDRINUSE:
                    raise
                return free_udp_port(), free_udp_port(), "127.0.0.1"
    return QGC_PORT, STACK_PORT, HOST


def test_pool_profile_leaves_qgc_its_port_and_its_sysid() -> None:
    v = profile_mod.load("pool").vehicle
    assert v is not None
    conn = connection.parse(v.connection)
    assert conn.kind == "udpin" and int(conn.device.rsplit(":", 1)[1]) == STACK_PORT != QGC_PORT, v.connection
    assert v.source_system != GCS_SYSID  # QGC's joystick stays the one ArduSub accepts
    assert not v.pilot_input_failsafe  # a non-GCS sysid's MANUAL_CONTROL is dropped: sending it would be noise


def _qgc(port: int, host: str, sysid: int) -> Any:
    from pymavlink import mavutil

    return mavutil.mavlink_connection(f"udpin:{host}:{port}", source_system=sysid, source_component=190)


def _autopilot_heartbeats(conn: Any, seconds: float, manual: bool) -> list[Any]:
    """HEARTBEATs of the autopilot (1/1) seen by the stand-in QGC; it flies its joystick (neutral) if asked."""
    out: list[Any] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if manual:
            conn.mav.manual_control_send(1, 0, 0, 500, 0, 0)
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        if m is not None and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
            out.append(m)
    return out


@pytest.mark.parametrize("qgc_sysid", [GCS_SYSID, 254])
def test_stack_and_qgc_both_receive_the_autopilot(qgc_sysid: int) -> None:
    qgc_port, stack_port, host = _ports()
    pool = profile_mod.load("pool").vehicle
    assert pool is not None
    cfg = msgspec.structs.replace(pool, connection=f"udpin:{host}:{stack_port}")
    link = Link(cfg, WallClock())
    qgc = _qgc(qgc_port, host, qgc_sysid)
    link.open()
    emu = subprocess.Popen(
        [sys.executable, "-m", "sim_shim.ardusub",
         "--mavlink", f"udpout:{host}:{stack_port}", "--mavlink", f"udpout:{host}:{qgc_port}"],
        cwd=REPO, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        assert wait_until(lambda: link.up, 20), "the stack's link never saw the autopilot"
        seen = _autopilot_heartbeats(qgc, 2.5, manual=True)
        assert len(seen) >= 2, "QGC's port got no autopilot heartbeat"
        stack_hb = []
        while not link.inbox.empty():
            m, _t = link.inbox.get_nowait()
            if m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
                stack_hb.append(m)
        assert len(stack_hb) >= 2, "the stack's port got no autopilot heartbeat"
        # the stack commands the vehicle from its companion ids while QGC is connected
        assert link.set_mode("ALT_HOLD").result(timeout=10) == "ACCEPTED"
        # the pilot's joystick: accepted from the GCS sysid (the pilot-input failsafe clears, status 5 → 3),
        # dropped from any other (why QGC keeps 255 and the stack moved off it)
        status = _autopilot_heartbeats(qgc, 2.0, manual=True)[-1].system_status
        if qgc_sysid == GCS_SYSID:
            assert status == 3, status
        else:
            assert status == 5, status
    finally:
        out = stop_process(emu, timeout_s=10)[1]
        link.close()
        qgc.close()
    assert "Traceback" not in out, out
