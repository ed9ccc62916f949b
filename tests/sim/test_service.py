"""The simulator service over a real Zenoh router: sim/clock runs, camera frames and truth are published."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from tests.conftest import REPO, child_env
from tests.sim.simproc import Collector, run_sim_until, sim_profile


def test_service_publishes_clock_camera_and_truth(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    c = Collector(bus_client(), ("sim/clock", "camera/image", "sim/truth", "camera/calibration"))
    got = c.got
    prof = sim_profile(tmp_path, truth_images=False)  # no embedded sonar emulator on the profile's fixed port
    ok, rc, out = run_sim_until(router, prof, lambda: c.count("camera/image") >= 5 and c.count("sim/truth") >= 3, 90,
                                "--world", "pool", "--speed", "0", "--autopilot", "none")
    assert ok, {k: len(v) for k, v in got.items()}
    assert rc == 0, out
    with c.lock:
        clocks = [m.stamp_ns for m in got["sim/clock"]]
        img = got["camera/image"][-1]
        truth = got["sim/truth"][-1]
    assert clocks == sorted(clocks) and clocks[-1] > clocks[0]
    assert img.format == "jpeg"
    frame = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
    assert frame.shape == (180, 320, 3)
    assert truth.world_id == "pool" and len(truth.targets) == 6 and truth.collisions == 0
    assert got["camera/calibration"] and got["camera/calibration"][0].width == 320


def test_service_bad_world_exits_2() -> None:
    r = subprocess.run([sys.executable, "-m", "sim_shim", "--world", "nowhere-x"], cwd=REPO, env=child_env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "world id" in r.stderr and "Traceback" not in r.stderr


def test_command_source_drives_the_vehicle(profile, bus_client) -> None:  # type: ignore[no-untyped-def]
    """The embedding hook of the ArduSub emulator: a command source sets the 6-axis command every tick."""
    import msgspec

    from sim_shim.config import SimConfig
    from sim_shim.service import SimService

    prof = msgspec.structs.replace(profile, sim=SimConfig(world="pool", speed=0.0, camera_rate_hz=2.0))
    calls: list[int] = []

    def forward(t_ns: int, _sim) -> np.ndarray:  # type: ignore[no-untyped-def]
        calls.append(t_ns)
        return np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])

    svc = SimService(bus=bus_client(), config=prof, command_source=forward, start_ns=10**18)
    try:
        svc.on_start()
        n0 = svc.sim.vehicle.state().position_ned[0]
        for _ in range(150):
            svc.tick()
        st = svc.sim.vehicle.state()
        assert len(calls) == 150 and calls == sorted(calls)
        assert svc.sim.t_ns == 10**18 + 150 * 10_000_000  # sim time advanced by exactly 150 ticks of 10 ms
        assert st.position_ned[0] > n0 + 0.3 and svc.frames == 3
    finally:
        svc.on_stop()
        svc.close()
