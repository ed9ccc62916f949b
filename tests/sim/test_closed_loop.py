"""Closed loop with no hardware: the vehicle service talks MAVLink to the ArduSub emulator embedded in the
simulator (`python -m sim_shim --autopilot ardusub`), whose controllers fly the MuJoCo vehicle."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from bus.messages import NavState, Setpoint, SimTruth, VehicleState
from tests.ardusub_helpers import free_udp_port, wait_until
from tests.conftest import REPO, child_env


def test_vehicle_service_flies_the_mujoco_vehicle(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    port = free_udp_port()
    prof = tmp_path / "sim.toml"
    prof.write_text((REPO / "config" / "sim.toml").read_text().replace("127.0.0.1:14550", f"127.0.0.1:{port}"))
    env = child_env(router, AQUABEV_PROFILE=str(prof))
    sim = subprocess.Popen([sys.executable, "-m", "sim_shim", "--world", "pool", "--speed", "1",
                            "--autopilot", "ardusub", "--mavlink", f"udpout:127.0.0.1:{port}"],
                           cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    veh = subprocess.Popen([sys.executable, "-m", "vehicle"], cwd=REPO, env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        bus = bus_client()
        states: list[VehicleState] = []
        poses: list[NavState] = []
        truths: list[SimTruth] = []
        bus.subscribe("vehicle/state", lambda _t, m, _r: states.append(m))
        bus.subscribe("nav/pose", lambda _t, m, _r: poses.append(m))
        bus.subscribe("sim/truth", lambda _t, m, _r: truths.append(m))
        assert wait_until(lambda: states and states[-1].link.up and poses and poses[-1].valid and truths, 60), (
            states[-1:], poses[-1:], truths[-1:])
        start = truths[-1].position
        r = bus.query("vehicle/cmd/arm", {}, timeout_s=10)
        assert r.get("ok") and r["mode"] == "GUIDED", r
        end = time.monotonic() + 8
        while time.monotonic() < end:
            now = time.time_ns()
            bus.publish("cmd/setpoint",
                        Setpoint(stamp_ns=now, valid_until_ns=now + 500_000_000, velocity=(0.3, 0.0, 0.0), yaw=0.0))
            time.sleep(0.1)
        moved = truths[-1].position
        assert moved[0] > start[0] + 0.8, (start, moved)  # the MuJoCo vehicle went north under its thrusters
        assert abs(poses[-1].position[0] - moved[0]) < 0.5  # the vehicle's pose follows the simulated one
    finally:
        for p in (veh, sim):
            p.terminate()
        for p in (veh, sim):
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
