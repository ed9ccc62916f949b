"""The ArduSub emulator (sim_shim/ardusub/) embedded in the simulator: its mode controllers fly the MuJoCo
BlueROV2 Heavy. The loop is mission → vehicle service → MAVLink → emulator → thrusters → physics.

The simulator owns the clock: each tick it calls `ArduSubEmulator.step(sim_ns)`, which handles MAVLink
input, runs failsafes and the mode controller against the MuJoCo vehicle's state, and sends telemetry; the
6-axis command it leaves is what the simulator's next physics step applies through the thruster mixer.

Synchronous simulation puts its first endpoint (the vehicle service's) inside the frame barrier:
`packets_sent` tells the vehicle how many packets to wait for before a frame, and `take` reads exactly the
packets the vehicle says it has sent after the frame, holding back any later ones (docs/architecture.md).
"""

from __future__ import annotations

import numpy as np

from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
from sim_shim.ardusub.faults import FaultConfig
from sim_shim.simulator import Simulator


class SimVehicle:
    """The emulator's VehicleModel view of the simulator: state from MuJoCo; `step` only records the command,
    because the simulator, not the emulator, advances the physics (and the contacts, and time)."""

    def __init__(self, sim: Simulator):
        self.sim = sim
        self.command = np.zeros(6)

    def reset(self, position_ned: tuple[float, float, float], yaw: float) -> None:
        self.sim.set_pose(position_ned, yaw)

    def step(self, dt_s: float, command6: tuple[float, ...]) -> None:
        self.command = np.asarray(command6, dtype=float)

    def state(self):  # type: ignore[no-untyped-def]
        return self.sim.vehicle.state()

    def altitude(self) -> float | None:
        """The downward rangefinder's reading: seabed below the vehicle (what a Ping sonar or DVL measures)."""
        return self.sim.altitude()


class EmbeddedArduSub:
    """A command source for SimService: steps the emulator on sim time and returns its command."""

    def __init__(self, sim: Simulator, connections: list[str], faults: FaultConfig | None = None):
        """`faults`: the standalone emulator's fault model (its CLI flags), on simulated time since the first step."""
        n, e, d, yaw = sim.world.start
        self.model = SimVehicle(sim)
        cfg = EmulatorConfig(start_position=(n, e, d), start_yaw=yaw, faults=faults or FaultConfig())
        self.emulator = ArduSubEmulator(connections, self.model, cfg)
        self._offset = 0  # the vehicle's packet count minus ours (lost packets, a restarted vehicle)

    @property
    def boot_ns(self) -> int:
        return self.emulator.boot_ns or 0

    def packets_sent(self) -> int:
        """Packets written to the vehicle's endpoint so far."""
        return self.emulator.endpoints[0].packets_out

    def gate(self) -> None:
        """Synchronous mode from now on: nothing from the vehicle is handled until `take` lets it through."""
        ep = self.emulator.endpoints[0]
        if ep.gate is None:
            ep.gate = 0

    def take(self, packets: int, timeout_s: float) -> bool:
        """Read until the vehicle's endpoint has `packets` in all and let exactly those through to the next
        step; False after `timeout_s` of wall time (then everything read so far goes through)."""
        ep = self.emulator.endpoints[0]
        if packets < 0:  # no answer from the vehicle: let through what has come
            ep.read_until(ep.packets_in + 1, 0.0)  # reads what is waiting, without waiting
            ep.gate = ep.packets_in
            return True
        target = packets + self._offset
        if target < (ep.gate or 0):  # the vehicle process restarted: its count began again
            self._offset = ep.packets_in - packets
            target = ep.packets_in
        ok = ep.read_until(target, timeout_s)
        if not ok:  # lost packets (or a vehicle that never sent them): count from what did come
            self._offset += ep.packets_in - target
            target = ep.packets_in
        ep.gate = max(ep.gate or 0, target)
        return ok

    def __call__(self, t_ns: int, sim: Simulator) -> np.ndarray:
        self.emulator.step(t_ns)  # disarmed, its command is all zeros
        return np.asarray(self.emulator.command6, dtype=float)

    def close(self) -> None:
        self.emulator.close()
