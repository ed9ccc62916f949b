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
    assert abs(st.position_ned[2] - d0) < 0.2  # near-neutral buoyancy: drifts only slowly
    sim.command = np.array([0.6, 0, 0, 0, 0, 0])
    for _ in range(150):
        sim.step(0.02)
    st = sim.vehicle.state()
    assert st.position_ned[0] > -1.0 + 1.0 and abs(st.position_ned[1] - (e0 - 4.0)) < 0.3
    assert 0.3 < st.velocity_ned[0] < 3.0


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


def test_sonar_provider_serves_the_emulator_protocol() -> None:
    """next_image(stamp_ns, settings) → a SonarFrame-like image: 64×256 uint16 counts, mode and range honoured."""
    from dataclasses import dataclass

    from sim_shim.sonar_rays import SCALE_M

    @dataclass(frozen=True)
    class Settings:  # the fields of sim_shim/sonar3d15/provider.py's AcousticSettings that matter here
        mode: str = "low-frequency"
        range_min_m: float = 0.2
        range_max_m: float = 15.0

    sim = Simulator(SimConfig(world="pool"), render=False)
    assert sim.sonar.next_image(0, Settings()) is None  # nothing cast yet
    sim.cast_sonar()
    f = sim.sonar.next_image(sim.t_ns, Settings())
    assert f is not None and f.ranges.shape == (64, 256) and f.ranges.dtype == np.uint16
    assert f.scale_m == SCALE_M and f.fov_h_deg == 90.0 and f.fov_v_deg == 40.0
    r = f.ranges[f.ranges > 0] * f.scale_m
    assert 0.3 * f.ranges.size < r.size  # the pool's floor and wall answer most beams
    assert r.max() < 5.0  # a 3.7 m pool
    near = sim.sonar.next_image(sim.t_ns, Settings(range_max_m=1.5))
    assert near is not None and (near.ranges[near.ranges > 0] * near.scale_m).max() <= 1.5
    sim.sonar.next_image(sim.t_ns, Settings(mode="high-frequency"))
    hf = sim.cast_sonar()
    assert abs(hf.fov_h_rad - np.radians(40.0)) < 1e-9
