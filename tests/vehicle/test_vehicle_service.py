"""The vehicle service in-process against the emulator (real UDP) and a real Zenoh router."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from bus.messages import Setpoint, VehicleState
from bus.session import Bus
from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
from sim_shim.ardusub.runner import EmulatorThread
from tests.ardusub_helpers import free_udp_port, profile_with, vehicle_config, wait_until
from vehicle.config import SafetyConfig
from vehicle.service import VehicleService


@dataclass
class Rig:
    emu: ArduSubEmulator
    svc: VehicleService
    bus: Bus
    states: list[VehicleState]

    def last(self) -> VehicleState | None:
        return self.states[-1] if self.states else None


@pytest.fixture
def rig_factory(router: str) -> Iterator[Any]:
    made: list[tuple[EmulatorThread, VehicleService, threading.Thread, Bus]] = []

    def make(emu_cfg: EmulatorConfig | None = None, **vkw: Any) -> Rig:
        port = free_udp_port()
        prof = profile_with(vehicle_config(port, **vkw))
        emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"], config=emu_cfg or EmulatorConfig())
        th = EmulatorThread(emu)
        th.__enter__()
        svc = VehicleService(config=prof)
        t = threading.Thread(target=svc.run, daemon=True)
        t.start()
        bus = Bus.open(prof.bus)
        states: list[VehicleState] = []
        bus.subscribe("vehicle/state", lambda _t, m, _r: states.append(m))
        made.append((th, svc, t, bus))
        rig = Rig(emu, svc, bus, states)
        assert wait_until(lambda: rig.last() is not None and rig.last().link.up, 20), "service never linked"
        return rig

    yield make
    for th, svc, t, bus in made:
        bus.close()
        svc.stop()
        t.join(10)
        th.stop()


def _stream(bus: Bus, seconds: float, **kw: Any) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.time_ns()
        bus.publish(
            "cmd/setpoint", Setpoint(stamp_ns=now, valid_until_ns=now + 500_000_000, source="test", **kw)
        )
        time.sleep(0.1)


def test_abort_hold_surface_disarm_with_no_mission_process(rig_factory):
    rig = rig_factory()
    r = rig.bus.query("vehicle/cmd/arm", {}, timeout_s=10)
    assert r == {"ok": True, "armed": True, "mode": "GUIDED"}, r
    assert rig.emu.armed and rig.emu.mode_name == "GUIDED"
    r = rig.bus.query("vehicle/cmd/hold", {}, timeout_s=10)
    assert r["ok"] and r["state"] == "HOLD"
    assert wait_until(lambda: rig.last().safety_state == "HOLD", 10)
    here = rig.emu.model.state().position_ned
    time.sleep(1.0)
    assert max(abs(a - b) for a, b in zip(rig.emu.model.state().position_ned, here, strict=True)) < 0.1
    r = rig.bus.query("vehicle/cmd/surface", {}, timeout_s=10)
    assert r["ok"] and r["mode"] == "SURFACE" and rig.emu.mode_name == "SURFACE"
    r = rig.bus.query("vehicle/cmd/disarm", {}, timeout_s=10)
    assert r["ok"] and not r["armed"] and not rig.emu.armed


def test_setpoints_over_zenoh_move_the_vehicle_and_stay_in_the_fence(rig_factory):
    rig = rig_factory(
        safety=SafetyConfig(geofence_box=[-1.0, 1.0, -1.0, 1.0], depth_max_m=1.5, max_speed_h_m_s=0.5)
    )
    assert rig.bus.query("vehicle/cmd/arm", {}, timeout_s=10)["ok"]
    _stream(rig.bus, 8.0, position=(5.0, 0.0, 3.0), yaw=0.0)  # far outside the fence and too deep
    n, e, d = rig.emu.model.state().position_ned
    assert 0.7 < n < 1.1 and abs(e) < 0.1 and 1.2 < d < 1.6, (n, e, d)
    assert rig.last().safety_state == "ACTIVE"
    time.sleep(2.0)  # the mission went silent: hold
    assert wait_until(lambda: rig.last().safety_state == "HOLD", 10)
    assert rig.svc.ekf.state(rig.svc.clock.now_ns()).valid


def test_guided_refused_without_position_is_a_clear_error_reply(rig_factory):
    rig = rig_factory(EmulatorConfig(position_source=False))
    r = rig.bus.query("vehicle/cmd/arm", {}, timeout_s=10)
    assert r["error_type"] == "CommandError" and "requires position" in r["error"], r
    assert rig.emu.armed and rig.emu.mode_name == "MANUAL"


def test_link_cut_reports_link_lost_and_applies_hold_then_surface(rig_factory):
    # pilot failsafe off in the emulator: a 4 s cut would otherwise disarm it at 3 s, before we act
    rig = rig_factory(
        EmulatorConfig(pilot_failsafe=False),
        link_timeout_s=1.0,
        safety=SafetyConfig(surface_after_s=1.5, disarm_after_s=60.0),
    )
    assert rig.bus.query("vehicle/cmd/arm", {}, timeout_s=10)["ok"]
    rig.emu.faults.cut(rig.emu.t_s, 4.0)
    t_cut = time.monotonic()
    assert wait_until(lambda: not rig.last().link.up, 10)
    assert time.monotonic() - t_cut < 1.0 + 2.0  # the timeout plus generous scheduling slack
    assert wait_until(lambda: rig.last().safety_state == "HOLD" or rig.last().safety_state == "SURFACE", 10)
    assert wait_until(lambda: rig.last().safety_state == "SURFACE", 10)
    assert rig.last().safety_reason == "link lost"
    assert wait_until(lambda: rig.last().link.up, 15)  # the cut ends
    assert wait_until(lambda: rig.emu.mode_name == "SURFACE", 10)  # the policy reaches the vehicle
    assert rig.emu.armed
