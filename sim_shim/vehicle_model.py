"""The vehicle-model contract between the ArduSub emulator and whatever moves the vehicle.

The emulator's mode controllers produce a normalised 6-axis command (forward, lateral, vertical (down
positive), roll, pitch, yaw; each in [-1, 1], as ArduSub's motor-mixer input). A `VehicleModel` turns it
into motion. `KinematicModel` is the simple one used by the standalone emulator; the MuJoCo simulator
provides a dynamic one against the same protocol (see docs/interfaces.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

Vec3 = tuple[float, float, float]
Command6 = tuple[float, float, float, float, float, float]


@dataclass
class ModelState:
    position_ned: Vec3 = (0.0, 0.0, 0.0)  # m, world NED (z down = depth)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w: body FRD in NED
    velocity_ned: Vec3 = (0.0, 0.0, 0.0)  # m/s
    body_rates: Vec3 = (0.0, 0.0, 0.0)  # rad/s, FRD (roll, pitch, yaw rate)


class VehicleModel(Protocol):
    def reset(self, position_ned: Vec3, yaw: float) -> None: ...

    def step(self, dt_s: float, command6: Command6) -> None: ...

    def state(self) -> ModelState: ...


def _clip(v: float) -> float:
    if not math.isfinite(v):
        return 0.0
    return max(-1.0, min(1.0, v))


@dataclass
class KinematicModel:
    """Body velocities follow the command with a first-order lag; roll and pitch stay level.

    Full command (1.0) gives `max_speed` m/s along each translation axis and `max_yaw_rate` rad/s.
    The vehicle cannot rise above the surface (z >= 0).
    """

    max_speed: Vec3 = (1.0, 0.8, 0.8)  # forward, lateral, vertical (m/s)
    max_yaw_rate: float = 1.0  # rad/s
    tau_s: float = 0.4  # velocity time constant
    _pos: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _yaw: float = 0.0
    _vb: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # body FRD velocity
    _r: float = 0.0

    def reset(self, position_ned: Vec3, yaw: float) -> None:
        self._pos = [float(position_ned[0]), float(position_ned[1]), max(0.0, float(position_ned[2]))]
        self._yaw = float(yaw)
        self._vb = [0.0, 0.0, 0.0]
        self._r = 0.0

    def step(self, dt_s: float, command6: Command6) -> None:
        if dt_s <= 0:
            return
        c = [_clip(x) for x in command6]
        a = 1.0 - math.exp(-dt_s / self.tau_s)
        for i in range(3):
            self._vb[i] += a * (c[i] * self.max_speed[i] - self._vb[i])
        self._r += a * (c[5] * self.max_yaw_rate - self._r)
        cy, sy = math.cos(self._yaw), math.sin(self._yaw)
        vn = cy * self._vb[0] - sy * self._vb[1]
        ve = sy * self._vb[0] + cy * self._vb[1]
        self._pos[0] += vn * dt_s
        self._pos[1] += ve * dt_s
        self._pos[2] += self._vb[2] * dt_s
        if self._pos[2] < 0.0:
            self._pos[2] = 0.0
            self._vb[2] = max(self._vb[2], 0.0)
        self._yaw = (self._yaw + self._r * dt_s + math.pi) % (2 * math.pi) - math.pi

    def state(self) -> ModelState:
        cy, sy = math.cos(self._yaw), math.sin(self._yaw)
        v = (cy * self._vb[0] - sy * self._vb[1], sy * self._vb[0] + cy * self._vb[1], self._vb[2])
        q = (0.0, 0.0, math.sin(self._yaw / 2), math.cos(self._yaw / 2))
        return ModelState((self._pos[0], self._pos[1], self._pos[2]), q, v, (0.0, 0.0, self._r))
