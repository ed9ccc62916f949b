"""The emulator and our Link over real UDP loopback sockets, in one process (fast)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from bus.clock import WallClock
from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
from sim_shim.ardusub.faults import FaultConfig
from sim_shim.ardusub.runner import EmulatorThread
from tests.ardusub_helpers import free_udp_port, raw_gcs, recv, vehicle_config, wait_until
from vehicle.config import VehicleConfig
from vehicle.link import CommandError, Link, WireSetpoint


def _start(cfg: EmulatorConfig | None = None, **vkw: object) -> tuple[EmulatorThread, Link]:
    port = free_udp_port()
    emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"], config=cfg or EmulatorConfig())
    th = EmulatorThread(emu)
    link = Link(vehicle_config(port, **vkw), WallClock())  # type: ignore[arg-type]
    link.open()
    th.__enter__()
    assert wait_until(lambda: link.up), "no autopilot heartbeat"
    return th, link


@pytest.fixture
def pair() -> Iterator[tuple[ArduSubEmulator, Link]]:
    th, link = _start()
    yield th.emu, link
    link.close()
    th.stop()


def test_link_arm_guided_position_and_velocity_setpoints_move_the_vehicle(pair):
    emu, link = pair
    assert link.hb.mode == 19 and link.hb.armed is False  # boots MANUAL, disarmed
    assert link.arm().result(10) == "ACCEPTED"
    assert emu.armed and link.hb.armed
    assert link.set_mode("GUIDED").result(10) == "ACCEPTED"
    assert emu.mode_name == "GUIDED"
    link.set_setpoint(WireSetpoint(position=(1.5, -1.0, 0.8), yaw=0.5))
    assert wait_until(lambda: math.dist(emu.model.state().position_ned, (1.5, -1.0, 0.8)) < 0.15, 30), (
        emu.model.state()
    )
    link.set_setpoint(WireSetpoint(velocity=(0.0, 0.3, 0.0), yaw_rate=0.0))
    e0 = emu.model.state().position_ned[1]
    assert wait_until(lambda: emu.model.state().position_ned[1] > e0 + 0.5, 30)
    assert link.sent["SET_POSITION_TARGET_LOCAL_NED"] >= 2


def test_setpoints_are_not_sent_outside_guided(pair):
    emu, link = pair
    link.arm().result(10)
    link.set_setpoint(WireSetpoint(position=(3.0, 0.0, 1.0), yaw=0.0))
    wait_until(lambda: link.sent.get("HEARTBEAT", 0) >= 3, 10)
    assert emu.rx_counts.get("SET_POSITION_TARGET_LOCAL_NED", 0) == 0
    assert math.dist(emu.model.state().position_ned, (0, 0, 0)) < 0.05


def test_dropped_first_ack_is_retried():
    th, link = _start(EmulatorConfig(faults=FaultConfig(drop_first_ack=True)))
    try:
        # the first command may be a rate request: whatever it is, it succeeds after a retry
        assert link.arm().result(15) == "ACCEPTED"
        assert wait_until(lambda: th.emu.faults.acks_seen >= 2, 5)
        assert th.emu.faults.dropped == 1
        assert th.emu.rx_counts["COMMAND_LONG"] >= 2  # the unanswered command went out again
        assert th.emu.armed
    finally:
        link.close()
        th.stop()


def test_guided_refused_without_position_gives_a_clear_error():
    th, link = _start(EmulatorConfig(position_source=False))
    try:
        with pytest.raises(CommandError) as e:
            link.set_mode("GUIDED").result(15)
        msg = str(e.value)
        assert "GUIDED" in msg and "FAILED" in msg and "requires position" in msg
        assert th.emu.mode_name == "MANUAL"
        assert link.set_mode("ALT_HOLD").result(15) == "ACCEPTED"  # depth hold needs no position
        assert link.set_mode("SURFACE").result(15) == "ACCEPTED"  # SURFACE is allowed without one
    finally:
        link.close()
        th.stop()


def test_modes_20_and_21_from_our_own_table(pair):
    emu, link = pair
    assert link.set_mode("MOTOR_DETECT").result(10) == "ACCEPTED"
    assert link.hb.mode == 20
    with pytest.raises(CommandError, match="SURFTRAK"):  # needs a rangefinder the emulator lacks
        link.set_mode("SURFTRAK").result(10)


def test_heartbeat_fields_and_set_mode_message_acked_as_11():
    port = free_udp_port()
    gcs = raw_gcs(port)
    emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"])
    with EmulatorThread(emu):
        hb = recv(gcs, "HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
        assert hb is not None
        assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.mavlink_version) == (12, 3, 81, 19, 3)
        assert hb.get_srcSystem() == 1
        gcs.mav.heartbeat_send(6, 8, 192, 0, 4)
        gcs.mav.set_mode_send(1, 1, 16)  # SET_MODE POSHOLD
        ack = recv(gcs, "COMMAND_ACK")
        assert ack is not None and ack.command == 11 and ack.result == 0
        hb = recv(gcs, "HEARTBEAT", cond=lambda m: m.custom_mode == 16)
        assert hb is not None and hb.base_mode == 89  # +GUIDED_ENABLED in POSHOLD
        gcs.mav.command_long_send(1, 1, 176, 0, 0, 4, 0, 0, 0, 0, 0)  # DO_SET_MODE without the custom flag
        ack = recv(gcs, "COMMAND_ACK", cond=lambda m: m.command == 176)
        assert ack is not None and ack.result == 3  # UNSUPPORTED
        gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        hb = recv(gcs, "HEARTBEAT", cond=lambda m: m.base_mode & 128)
        assert hb is not None and hb.base_mode == 217 and hb.system_status in (4, 5)
        gcs.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        assert recv(gcs, "AUTOPILOT_VERSION") is not None
        gcs.mav.command_long_send(1, 1, 512, 0, 395, 0, 0, 0, 0, 0, 0)
        ack = recv(gcs, "COMMAND_ACK", cond=lambda m: m.command == 512)
        assert ack is not None and ack.result == 4  # COMPONENT_INFORMATION: FAILED, as in the log
    gcs.close()


def test_manual_control_gated_by_gcs_sysid():
    port = free_udp_port()
    emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"], config=EmulatorConfig(pilot_failsafe=False))
    other = raw_gcs(port, sysid=1, compid=191)  # a companion on the vehicle's sysid: not the GCS
    with EmulatorThread(emu):
        assert recv(other, "HEARTBEAT") is not None
        other.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # commands are not gated
        assert wait_until(lambda: emu.armed, 10)
        for _ in range(20):
            other.mav.manual_control_send(1, 1000, 0, 500, 0, 0)
        wait_until(lambda: emu.rx_counts.get("MANUAL_CONTROL", 0) >= 10, 10)
        assert emu.pilot == (0.0, 0.0, 0.0, 0.0)  # dropped silently
        assert math.dist(emu.model.state().position_ned, (0, 0, 0)) < 0.01
    other.close()


def test_reversed_direction_and_several_endpoints_like_blueos_router():
    """Emulator as a udpin server (answers every peer) plus a udpout endpoint; our link on each."""
    p_server, p_client = free_udp_port(), free_udp_port()
    emu = ArduSubEmulator([f"udpin:127.0.0.1:{p_server}", f"udpout:127.0.0.1:{p_client}"])
    with EmulatorThread(emu):
        a = Link(VehicleConfig(connection=f"udpout:127.0.0.1:{p_server}"), WallClock())
        b = Link(
            vehicle_config(p_client, source_system=1, source_component=191, pilot_input_failsafe=False),
            WallClock(),
        )
        a.open()
        b.open()
        try:
            assert wait_until(lambda: a.up and b.up), (a.up, b.up)
            assert b.arm().result(10) == "ACCEPTED"  # commands are not gated on the GCS sysid
            assert wait_until(lambda: a.hb.armed is True)  # the other endpoint sees the same vehicle
        finally:
            a.close()
            b.close()
