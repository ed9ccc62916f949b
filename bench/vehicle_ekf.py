"""Benchmark: pose EKF predict+update rate (one attitude, depth, DVL or position update per call).

Run: PYTHONPATH=. python bench/vehicle_ekf.py   (results go in docs/vehicle.md)
"""

from __future__ import annotations

import math
import time

from vehicle.config import EkfConfig
from vehicle.ekf import PoseEkf


def main(n: int = 20000) -> None:
    ekf = PoseEkf(EkfConfig())
    t0 = 10**18
    ekf.update_position(t0, 0.0, 0.0)
    ekf.update_depth(t0, 1.0)
    ekf.update_attitude(t0, 0, 0, 0.0)
    start = time.perf_counter()
    for k in range(1, n + 1):
        t = t0 + k * 10_000_000  # 100 Hz of measurement time
        kind = k % 4
        if kind == 0:
            ekf.update_attitude(t, 0.0, 0.0, 0.01 * math.sin(k * 1e-3))
        elif kind == 1:
            ekf.update_depth(t, 1.0 + 0.01 * math.sin(k * 1e-2))
        elif kind == 2:
            ekf.update_dvl(t, (0.1, 0.0, 0.0))
        else:
            ekf.update_position(t, 0.1 * k * 1e-2, 0.0)
    dt = time.perf_counter() - start
    state_start = time.perf_counter()
    for k in range(2000):
        ekf.state(t0 + n * 10_000_000 + k)
    sdt = time.perf_counter() - state_start
    print(
        f"EKF predict+update: {n / dt:,.0f} updates/s ({dt / n * 1e6:.1f} us each;"
        " a mix of attitude, depth, DVL and position updates)"
    )
    print(f"EKF state() -> NavState: {2000 / sdt:,.0f} /s")


if __name__ == "__main__":
    main()
