"""Real processes over Zenoh: the emulator (`python -m sim_shim.ardusub`) and the vehicle service
(`python -m vehicle`), driven from this test as the operator and the mission would be."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from bus.messages import NavState, Setpoint, VehicleState
from tests.ardusub_helpers import free_udp_port, wait_until
from tests.conftest import REPO, child_env


def test_emulator_and_vehicle_processes_over_zenoh(router: str, bus_client, tmp_path: Path):  # type: ignore[no-untyped-def]
    port = free_udp_port()
    prof = tmp_path / "sim.toml"
    prof.write_text(
        (REPO / "config" / "sim.toml").read_text().replace("127.0.0.1:14550", f"127.0.0.1:{port}")
    )
    env = child_env(router, AQUABEV_PROFILE=str(prof))
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "sim_shim.ardusub", "--mavlink", f"udpout:127.0.0.1:{port}"],
            cwd=REPO,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        ),
        subprocess.Popen(
            [sys.executable, "-m", "vehicle"],
            cwd=REPO,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        ),
    ]
    try:
        bus = bus_client()
        states: list[VehicleState] = []
        poses: list[NavState] = []
        bus.subscribe("vehicle/state", lambda _t, m, _r: states.append(m))
        bus.subscribe("nav/pose", lambda _t, m, _r: poses.append(m))
        assert wait_until(lambda: states and states[-1].link.up and poses and poses[-1].valid, 40), (
            states[-1:],
            poses[-1:],
        )
        assert "vehicle" in bus.alive_services()
        r = bus.query("vehicle/cmd/arm", {}, timeout_s=10)
        assert r.get("ok") and r["mode"] == "GUIDED", r
        end = time.monotonic() + 8
        while time.monotonic() < end:
            now = time.time_ns()
            bus.publish(
                "cmd/setpoint",
                Setpoint(stamp_ns=now, valid_until_ns=now + 500_000_000, velocity=(0.0, 0.3, 0.1), yaw=0.0),
            )
            time.sleep(0.1)
        p = poses[-1]
        assert p.valid and p.position[1] > 0.8 and p.position[2] > 0.2, p
        assert (
            states[-1].armed and states[-1].mode == "GUIDED" and states[-1].depth_source == "SCALED_PRESSURE2"
        )
        r = bus.query("vehicle/cmd/hold", {}, timeout_s=10)
        assert r["state"] == "HOLD"
        e_hold = poses[-1].position[1]
        time.sleep(2.0)
        assert abs(poses[-1].position[1] - e_hold) < 0.3
        assert states[-1].safety_state == "HOLD"
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                assert p.wait(15) == 0
            except subprocess.TimeoutExpired:
                p.kill()
                raise
