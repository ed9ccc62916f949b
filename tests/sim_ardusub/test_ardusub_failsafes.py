"""The emulator's failsafes, stepped on a simulated clock (the caller owns time, as the simulator will)."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: I001

from bus.clock import ManualClock
from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
from tests.ardusub_helpers import free_udp_port, vehicle_config
from vehicle import connection as _c  # noqa: F401
from vehicle.link import Link

T0 = 1_700_000_000 * 10**9


def _step_until(emu: ArduSubEmulator, clock, pred, max_s: float, dt: float = 0.05) -> bool:  # type: ignore[no-untyped-def]
    end = clock.now_ns() + int(max_s * 1e9)
    while clock.now_ns() < end:
        clock.advance(dt)
        emu.step(clock.now_ns())
        time.sleep(0.004)  # let loopback datagrams and the link thread run
        if pred():
            return True
    return False


def test_gcs_failsafe_disarms_5_s_after_our_heartbeat_stops():
    port = free_udp_port()
    clock = ManualClock(T0)
    emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"], config=EmulatorConfig(pilot_failsafe=False))
    link = Link(vehicle_config(port), clock)
    link.open()
    try:
        emu.step(clock.now_ns())
        assert _step_until(emu, clock, lambda: link.up and emu.gcs_seen, 10)
        fut = link.arm()
        assert _step_until(emu, clock, lambda: fut.done(), 10)
        assert fut.result() == "ACCEPTED" and emu.armed
        _step_until(emu, clock, lambda: not emu.armed, 8)  # longer than FS_GCS_TIMEOUT: our heartbeat flows
        assert emu.armed
    finally:
        link.close()  # our heartbeat (and MANUAL_CONTROL) stop here
    time.sleep(0.1)
    emu.step(clock.now_ns())
    last_gcs = emu.last_gcs_s
    assert _step_until(emu, clock, lambda: emu.t_s > last_gcs + 4.9, 10)
    assert emu.armed, "disarmed before FS_GCS_TIMEOUT"
    assert _step_until(emu, clock, lambda: not emu.armed, 1.0)
    assert 5.0 <= emu.t_s - last_gcs <= 5.2
    assert "MYGCS: 255, heartbeat lost" in emu.statustexts
    emu.close()


def _msg(m, sysid: int = 255, compid: int = 190):  # type: ignore[no-untyped-def]
    m._header = mavlink.MAVLink_header(m.id, srcSystem=sysid, srcComponent=compid)
    return m


def _armed_with_pilot(cfg: EmulatorConfig) -> tuple[ArduSubEmulator, ManualClock]:
    clock = ManualClock(T0)
    emu = ArduSubEmulator([], config=cfg)
    mav = emu.mav
    emu.step(clock.now_ns())
    emu.handle(_msg(mav.heartbeat_encode(6, 8, 192, 0, 4)))
    emu.handle(_msg(mav.manual_control_encode(1, 0, 0, 500, 0, 0)))
    emu.handle(_msg(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
    assert emu.armed
    return emu, clock


def _run(emu: ArduSubEmulator, clock: ManualClock, seconds: float, heartbeat: bool = True) -> None:
    for i in range(int(seconds / 0.1)):
        clock.advance(0.1)
        if heartbeat and i % 10 == 0:
            emu.handle(_msg(emu.mav.heartbeat_encode(6, 8, 192, 0, 4)))
        emu.step(clock.now_ns())


def test_pilot_input_failsafe_disarms_3_s_after_manual_control_stops():
    emu, clock = _armed_with_pilot(EmulatorConfig())
    _run(emu, clock, 2.8)
    assert emu.armed
    _run(emu, clock, 0.4)
    assert not emu.armed and "Lost manual control" in emu.statustexts
    assert emu.system_status() == 5  # the latched pilot flag shows as CRITICAL


def test_sitl_like_emulator_has_no_pilot_input_failsafe():
    emu, clock = _armed_with_pilot(EmulatorConfig(pilot_failsafe=False))
    _run(emu, clock, 10.0)
    assert emu.armed and "Lost manual control" not in emu.statustexts


def test_manual_control_from_gcs_moves_the_vehicle_and_z_500_is_neutral():
    emu, clock = _armed_with_pilot(EmulatorConfig(pilot_failsafe=False))
    for _ in range(30):
        emu.handle(_msg(emu.mav.manual_control_encode(1, 1000, 0, 500, 0, 0)))
        clock.advance(0.1)
        emu.step(clock.now_ns())
    n, e, d = emu.model.state().position_ned
    assert n > 0.5 and abs(e) < 0.01 and abs(d) < 0.01


def test_guided_velocity_target_times_out_after_3_s():
    emu, clock = _armed_with_pilot(EmulatorConfig(pilot_failsafe=False))
    assert emu.set_mode(4)[0]
    emu.handle(
        _msg(
            emu.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0xDC7, 0, 0, 0, 0.4, 0, 0, 0, 0, 0, 0, 0)
        )
    )
    _run(emu, clock, 2.5)
    assert emu.model.state().velocity_ned[0] > 0.3
    _run(emu, clock, 1.0)
    v_at_timeout = emu.model.state().velocity_ned[0]
    _run(emu, clock, 3.5)  # the velocity PI loop unwinds its integrator (about 2.7 s on the kinematic model)
    assert abs(emu.model.state().velocity_ned[0]) < min(0.05, v_at_timeout / 4)  # zeroed after GUIDED_VEL_TIMEOUT


def test_position_target_type_mask_groups_and_frames():
    emu, clock = _armed_with_pilot(EmulatorConfig(pilot_failsafe=False))
    assert emu.set_mode(4)[0]
    mav = emu.mav
    # z-only "position" (x, y bits set) ignores the whole group: nothing is accepted
    emu.handle(
        _msg(mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0xDFB, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0, 0))
    )
    # an unsupported frame (GLOBAL = 0) is dropped
    emu.handle(
        _msg(mav.set_position_target_local_ned_encode(0, 1, 1, 0, 0xDF8, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    )
    _run(emu, clock, 3.0)
    assert max(abs(v) for v in emu.model.state().position_ned) < 0.05
    # BODY_OFFSET_NED (9): an offset from here, rotated by yaw
    emu.handle(
        _msg(mav.set_position_target_local_ned_encode(0, 1, 1, 9, 0xDF8, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    )
    _run(emu, clock, 8.0)
    n, e, d = emu.model.state().position_ned
    assert abs(n - 1.0) < 0.1 and abs(e) < 0.1 and abs(d) < 0.1
