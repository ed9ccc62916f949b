"""Benchmark: setpoint-to-wire latency. A Setpoint published on Zenoh (`cmd/setpoint`) → the vehicle
service (safety clamp) → SET_POSITION_TARGET_LOCAL_NED received on a UDP socket playing ArduSub in GUIDED.

Starts its own Zenoh router on a free loopback port. Run: PYTHONPATH=. python bench/vehicle_latency.py
"""

from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main(n: int = 300) -> None:
    zport, uport = _port(socket.SOCK_STREAM), _port(socket.SOCK_DGRAM)
    os.environ["AQUABEV_ROUTER"] = f"tcp/127.0.0.1:{zport}"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    router = subprocess.Popen(
        [sys.executable, "-m", "bus.router"], cwd=REPO, env=env, stdout=subprocess.PIPE, text=True
    )
    assert router.stdout is not None and "listening" in router.stdout.readline()
    import msgspec
    from pymavlink import mavutil

    import vehicle.connection  # noqa: F401
    from aquabev import stack as profile_mod
    from bus.messages import Setpoint
    from bus.session import Bus
    from vehicle.config import VehicleConfig
    from vehicle.service import VehicleService

    prof = msgspec.structs.replace(
        profile_mod.load("sim"),
        vehicle=VehicleConfig(connection=f"udpin:127.0.0.1:{uport}", pilot_input_failsafe=False),
        processes=[],
    )
    ap = mavutil.mavlink_connection(f"udpout:127.0.0.1:{uport}", source_system=1, source_component=1)
    svc = VehicleService(config=prof)
    th = threading.Thread(target=svc.run, daemon=True)
    th.start()
    bus = Bus.open(prof.bus)
    sent: dict[int, int] = {}
    lat: list[float] = []
    stop = threading.Event()

    def autopilot() -> None:
        next_hb = 0.0
        while not stop.is_set():
            if time.monotonic() >= next_hb:
                ap.mav.heartbeat_send(12, 3, 89 | 128, 4, 4)  # GUIDED, armed
                next_hb = time.monotonic() + 0.5
            m = ap.recv_match(type="SET_POSITION_TARGET_LOCAL_NED", blocking=True, timeout=0.05)
            if m is not None:
                k = round((m.x + 19.0) * 100)
                if k in sent and k >= 0:
                    lat.append((time.time_ns() - sent.pop(k)) / 1e6)

    t = threading.Thread(target=autopilot, daemon=True)
    t.start()
    while not svc.link.up:
        time.sleep(0.05)
    time.sleep(0.5)
    for k in range(n):
        now = time.time_ns()
        sent[k] = now
        bus.publish(
            "cmd/setpoint",
            Setpoint(stamp_ns=now, valid_until_ns=now + 10**9, position=(-19.0 + k * 0.01, 0, 1)),
        )
        time.sleep(0.05)
    time.sleep(0.5)
    stop.set()
    t.join(2)
    svc.stop()
    th.join(5)
    bus.close()
    router.terminate()
    router.wait(10)
    lat.sort()
    print(
        f"setpoint-to-wire latency over {len(lat)}/{n} setpoints: median {statistics.median(lat):.2f} ms, "
        f"p90 {lat[int(0.9 * len(lat))]:.2f} ms, p99 {lat[int(0.99 * len(lat))]:.2f} ms, max {lat[-1]:.2f} ms"
    )


if __name__ == "__main__":
    main()
