"""Faults and the water surface in the simulator: `[sim.faults]` reaches the embedded ArduSub and Sonar 3D-15
emulators as their standalone fault models (a link cut and a sonar dropout on simulated time, seeded packet
loss), and the MuJoCo vehicle floats at the surface instead of climbing out of the water."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

from aquabev import stack as profile_mod
from sim_shim.config import SimConfig, SimFaults
from sim_shim.simulator import Simulator
from sim_shim.vehicle_mujoco import BUOYANCY_EXCESS, HULL_HALF

# at rest the hull is submerged to 1/(1 + excess) of its height: its centre this deep, its top just out
FLOAT_DEPTH_M = HULL_HALF[2] * (2.0 / (1.0 + BUOYANCY_EXCESS) - 1.0)


def test_full_up_thrust_stops_at_the_surface_and_the_vehicle_floats() -> None:
    sim = Simulator(SimConfig(world="L-1"), render=False)
    sim.vehicle.reset((0.0, 0.0, 1.5), 0.0)
    sim.command = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])  # vertical is down-positive: full up
    depths = []
    for _ in range(750):  # 15 s: at full thrust the surface is reached in about 1.5 s
        sim.step(0.02)
        depths.append(sim.vehicle.state().position_ned[2])
    assert depths[50] < 0.3  # it did rise at full speed
    assert min(depths) >= -0.05, min(depths)  # and never left the water
    st = sim.vehicle.state()
    assert 0.0 <= st.position_ned[2] < HULL_HALF[2] and abs(st.velocity_ned[2]) < 0.02  # held up by thrust alone
    sim.command = np.zeros(6)
    for _ in range(750):
        sim.step(0.02)
    st = sim.vehicle.state()
    assert abs(st.position_ned[2] - FLOAT_DEPTH_M) < 0.01 and abs(st.velocity_ned[2]) < 0.01, st


def test_sim_faults_in_the_profile_build_the_emulators_fault_models(tmp_path: Path) -> None:
    prof = profile_mod.derive("sim", {"sim": {"faults": {
        "link_cut_at_s": 12.0, "link_cut_for_s": 3.0, "mavlink_drop": 0.1, "sonar_dropout_at_s": 5.0,
        "sonar_dropout_for_s": 2.0, "sonar_datagrams": "corrupt_crc=0.2", "seed": 7}}}, tmp_path / "p.toml")
    f = prof.sim.faults
    mav, son = f.mavlink(), f.sonar()
    assert (mav.cut_at_s, mav.cut_for_s, mav.drop, mav.seed) == (12.0, 3.0, 0.1, 7)
    assert (son.dropout_at_s, son.dropout_for_s, son.corrupt_crc, son.seed) == (5.0, 2.0, 0.2, 7)
    assert not SimConfig().faults.any() and f.any()  # the default injects nothing


@pytest.mark.parametrize("faults, key, words", [
    ({"link_cut_for_s": -1.0}, "sim.faults.link_cut_for_s", "time >= 0"),
    ({"mavlink_drop": 1.5}, "sim.faults.mavlink_drop", "fraction"),
    ({"sonar_datagrams": "bogus=1"}, "sim.faults.sonar_datagrams", "NAME=FRACTION"),
    ({"link_cut": 3.0}, "sim.faults.link_cut", "unknown key"),
])
def test_bad_sim_faults_are_one_line_profile_errors(tmp_path: Path, faults: dict, key: str, words: str) -> None:
    with pytest.raises(profile_mod.ProfileError) as e:
        profile_mod.derive("sim", {"sim": {"faults": faults}}, tmp_path / "bad.toml")
    msg = str(e.value)
    assert f"key {key}" in msg and words in msg and "\n" not in msg, msg


def _drain(sock: socket.socket) -> int:
    n = 0
    while True:
        try:
            sock.recv(65536)
        except BlockingIOError:
            return n
        n += 1


def _udp() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s, int(s.getsockname()[1])


def test_the_simulator_cuts_the_mavlink_link_and_the_sonar_on_sim_time(bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from sim_shim.service import SimService
    from tests.conftest import free_port

    mav, mav_port = _udp()
    son, son_port = _udp()
    prof = tmp_path / "faults.toml"
    profile_mod.derive("sim", {"sim": {
        "world": "L-1", "speed": 0.0, "camera_rate_hz": 1.0, "sonar_rate_hz": 5.0,
        "autopilot_mavlink": [f"udpout:127.0.0.1:{mav_port}"], "sonar_emulator": f"127.0.0.1:{free_port()}",
        "faults": {"link_cut_at_s": 1.0, "link_cut_for_s": 1.5, "sonar_dropout_at_s": 2.0, "sonar_dropout_for_s": 1.0},
    }}, prof)
    svc = SimService(bus=bus_client(), config=profile_mod.load(prof), start_ns=10**18)
    emu, sonar = svc.autopilot.emulator, svc.sonar_emulator
    with sonar.state.lock:  # what the driver's HTTP requests would set: acoustics on, unicast to us
        sonar.state.acoustics_enabled, sonar.state.udp_mode = True, "unicast"
        sonar.state.unicast_ip, sonar.state.unicast_port = "127.0.0.1", son_port
    mav_at: dict[float, int] = {}
    son_at: dict[float, int] = {}
    try:
        svc.on_start()
        for _ in range(400):  # 4 s of simulated time
            svc.tick()
            mav_at[round(emu.t_s, 2)] = _drain(mav)
            son_at[round(sonar.faults.now_s, 2)] = _drain(son)
    finally:
        svc.on_stop()
        mav.close()
        son.close()

    def count(at: dict[float, int], t0: float, t1: float) -> int:
        return sum(n for t, n in at.items() if t0 <= t < t1)

    assert count(mav_at, 0.0, 1.0) > 10 and count(mav_at, 2.6, 4.0) > 10  # telemetry before and after
    assert count(mav_at, 1.05, 2.5) == 0  # nothing while the link is cut
    assert count(son_at, 0.0, 2.0) > 0 and count(son_at, 3.05, 4.0) > 0
    assert count(son_at, 2.05, 3.0) == 0 and sonar.faults.injected["dropout"] > 0
    assert svc.counters.get("fault_link_cuts") == 1


def test_mavlink_packet_loss_is_seeded() -> None:
    """The same seed drops the same packets of the same traffic; another seed other ones."""
    from sim_shim.embedded_ardusub import EmbeddedArduSub

    def dropped(seed: int) -> tuple[int, int]:
        rx, port = _udp()
        sim = Simulator(SimConfig(world="L-1"), render=False)
        ap = EmbeddedArduSub(sim, [f"udpout:127.0.0.1:{port}"], SimFaults(mavlink_drop=0.3, seed=seed).mavlink())
        got = 0
        try:
            for k in range(300):
                ap(10**18 + k * 10_000_000, sim)
                got += _drain(rx)
        finally:
            ap.close()
            rx.close()
            sim.close()
        return ap.emulator.faults.dropped, got

    a, b, c = dropped(3), dropped(3), dropped(4)
    assert a == b and a[0] > 0 and a[1] > 0
    assert c != a
