"""The MuJoCo BlueROV2 Heavy: the mixer, the VehicleModel interface, and collisions reported in sim/truth."""

from __future__ import annotations

import numpy as np

from sim_shim.config import SimConfig
from sim_shim.simulator import Simulator
from sim_shim.vehicle_mujoco import allocation_matrix, mix


def test_mixer_gives_pure_axes() -> None:
    a = allocation_matrix()
    for axis in range(6):
        cmd = np.zeros(6)
        cmd[axis] = 0.5
        w = a @ mix(cmd)
        others = np.delete(w, axis)
        assert w[axis] > 0 and np.abs(others).max() < 1e-9 * max(1.0, abs(w[axis])) + 1e-9


def test_forward_command_moves_forward_and_holds_near_neutral() -> None:
    sim = Simulator(SimConfig(world="L-2"), render=False)
    n0, e0, d0, _ = sim.world.start
    sim.vehicle.reset((-1.0, e0 - 4.0, d0), 0.0)
    for _ in range(100):
        sim.step(0.02)
    st = sim.vehicle.state()
    assert abs(st.position[2] - d0) < 0.2  # near-neutral buoyancy: drifts only slowly
    sim.command = np.array([0.6, 0, 0, 0, 0, 0])
    for _ in range(150):
        sim.step(0.02)
    st = sim.vehicle.state()
    assert st.position[0] > -1.0 + 1.0 and abs(st.position[1] - (e0 - 4.0)) < 0.3
    assert 0.3 < st.velocity[0] < 3.0


def _drive_at(sim: Simulator, target: tuple[float, float], seconds: float) -> None:
    for _ in range(int(seconds / 0.02)):
        st = sim.vehicle.state()
        yaw = np.arctan2(target[1] - st.position[1], target[0] - st.position[0])
        sim.vehicle.reset(st.position, float(yaw)) if _ == 0 else None
        sim.step(0.02)


def test_driving_into_a_structure_is_a_collision() -> None:
    sim = Simulator(SimConfig(world="O-1"), render=False)
    rock = max((p for s in sim.world.structures for p in s.parts), key=lambda p: p.footprint_radius())
    n, e = rock.center[0] - rock.footprint_radius() - 1.2, rock.center[1]
    depth = rock.center[2] - 0.05  # level with the rock's middle
    sim.vehicle.reset((n, e, depth), 0.0)
    sim.command = np.array([0.8, 0, 0, 0, 0, 0])
    for _ in range(200):
        sim.step(0.02)
    truth = sim.truth()
    assert truth.collisions >= 1
    assert truth.world_id == "O-1"


def test_open_water_has_no_collision() -> None:
    sim = Simulator(SimConfig(world="O-1"), render=False)
    b = sim.world.bounds
    sim.vehicle.reset((b[0] + 0.5, b[2] + 0.5, 2.0), 0.0)  # a corner of the world, far above the reef
    sim.command = np.array([0.8, 0.2, 0, 0, 0, 0.1])
    for _ in range(200):
        sim.step(0.02)
    truth = sim.truth()
    assert truth.collisions == 0 and not truth.in_contact
