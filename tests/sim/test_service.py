"""The simulator service over a real Zenoh router: sim/clock runs, camera frames and truth are published."""

from __future__ import annotations

import subprocess
import sys
import threading

import cv2
import numpy as np

from tests.conftest import REPO, child_env, wait_for


def test_service_publishes_clock_camera_and_truth(router: str, bus_client) -> None:  # type: ignore[no-untyped-def]
    bus = bus_client()
    got: dict[str, list] = {"sim/clock": [], "camera/image": [], "sim/truth": [], "camera/calibration": []}
    lock = threading.Lock()

    def on(topic: str, msg, _recv: int) -> None:  # type: ignore[no-untyped-def]
        with lock:
            got[topic].append(msg)

    for t in got:
        bus.subscribe(t, on)
    proc = subprocess.Popen([sys.executable, "-m", "sim_shim", "--world", "pool", "--speed", "0"], cwd=REPO,
                            env=child_env(router), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for(lambda: len(got["camera/image"]) >= 5 and len(got["sim/truth"]) >= 3, timeout_s=90), (
            {k: len(v) for k, v in got.items()})
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    with lock:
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
