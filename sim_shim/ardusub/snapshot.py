"""What the emulator's telemetry builders and mode controllers read: one snapshot of the autopilot, taken when
they run (`ArduSubEmulator.snapshot()`), instead of the whole emulator object.

A snapshot is a value: the model's state at that moment, the mode and arming, the pilot's sticks and the last
motor command, what the sensors can give, and the parameters the builders and controllers use. The builders
(sim_shim/ardusub/telemetry.py) and controllers (controllers.py) are functions of it and of their own state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from sim_shim.vehicle_model import Command6, ModelState

ORIGIN_LAT, ORIGIN_LON = 473977420, 85455940  # an arbitrary EKF origin (1e-7 deg)


@dataclass(slots=True)
class Snapshot:  # not frozen (a frozen dataclass takes 3x as long to build, and one is built per step); never written
    now_ns: int
    t_s: float  # since boot
    time_boot_ms: int
    model: ModelState
    mode: int
    armed: bool
    pilot: tuple[float, float, float, float]  # forward, lateral, vertical (down+), yaw; normalised
    command6: Command6  # the motor mixer's last input
    position_ok: bool  # a position source (DVL/UGPS-like): GUIDED allowed
    depth_sensor_ok: bool
    params: Mapping[str, float]
    water_temp_c: float
    battery_v: float
    altitude_m: float | None = None  # the downward rangefinder's reading; None where the model knows no seabed

    def param(self, name: str) -> float:
        return float(self.params.get(name, 0.0))

    @property
    def depth_m(self) -> float:
        """The depth sensor's reading (0 with the sensor failed)."""
        return float(self.model.position_ned[2]) if self.depth_sensor_ok else 0.0

    @property
    def throttle_pct(self) -> float:
        return 50.0 + 50.0 * -self.command6[2]

    def latlon(self) -> tuple[int, int]:
        n, e, _ = self.model.position_ned
        lat = ORIGIN_LAT + int(n / 111320.0 * 1e7)
        lon = ORIGIN_LON + int(e / (111320.0 * math.cos(math.radians(ORIGIN_LAT / 1e7))) * 1e7)
        return lat, lon
