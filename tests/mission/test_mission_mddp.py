"""MDDP: reaches a goal around an obstacle without entering inflated cells; fails when boxed in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.config import MddpConfig
from mission.grid import GridSpec, astar, clearance
from mission.mddp import Mddp, UnicycleState, step_unicycle

SPEC = GridSpec.from_extent(-2, 10, -5, 5, 0.1)
CFG = MddpConfig()


def block(x0: float, y0: float, x1: float, y1: float, obst: np.ndarray | None = None) -> np.ndarray:
    obst = np.zeros(SPEC.shape, bool) if obst is None else obst
    i0, j0, _ = SPEC.index(x0, y0)
    i1, j1, _ = SPEC.index(x1, y1)
    obst[int(i0) : int(i1) + 1, int(j0) : int(j1) + 1] = True
    return obst


def test_horizon_is_about_two_seconds_with_growing_steps() -> None:
    m = Mddp(CFG)
    assert m.dts[0] == pytest.approx(0.012) and m.dts[-1] == pytest.approx(0.17) and len(m.dts) == 20
    assert 1.5 < m.horizon_s < 2.2 and np.all(np.diff(m.dts) > 0)


def test_reaches_the_goal_around_an_obstacle_without_entering_inflated_cells() -> None:
    obst = block(3.5, -1.5, 4.5, 1.5)  # a 1 m x 3 m block straight between start and goal
    clr = clearance(obst, SPEC.cell)
    free = clr > CFG.hull_radius_m + 0.1
    cells = astar(free, SPEC.cell_of(0, 0), SPEC.cell_of(8, 0))  # type: ignore[arg-type]
    assert cells is not None
    path = np.array([SPEC.center(i, j) for i, j in cells])[::5]
    m = Mddp(CFG)
    s = UnicycleState(0.0, 0.0, 0.0)
    inflated = clr <= CFG.hull_radius_m
    visited = []
    for _ in range(800):
        r = m.plan(s, (8.0, 0.0), clr, SPEC, path)
        assert r.ok, r.reason
        assert abs(r.v) <= CFG.v_max + 1e-9 and abs(r.w) <= CFG.w_max + 1e-9
        s = step_unicycle(s, r.v, r.w, 0.1, CFG)
        c = SPEC.cell_of(s.x, s.y)
        assert c is not None and not inflated[c], f"entered an inflated obstacle cell at ({s.x:.2f}, {s.y:.2f})"
        visited.append((s.x, s.y))
        if math.hypot(s.x - 8.0, s.y) < 0.3:
            break
    assert math.hypot(s.x - 8.0, s.y) < 0.3, f"stopped at ({s.x:.2f}, {s.y:.2f})"
    assert max(abs(y) for _x, y in visited) > 1.5  # it went around, not through


def test_boxed_in_it_does_not_move() -> None:
    obst = block(-0.4, -0.4, 0.4, 0.4) & ~block(-0.05, -0.05, 0.05, 0.05)  # walls within the hull radius
    clr = clearance(obst, SPEC.cell)
    r = Mddp(CFG).plan(UnicycleState(0.0, 0.0, 0.0), (5.0, 0.0), clr, SPEC)
    # already inside the hull radius: only rollouts that get no closer are admissible, and inside the box that
    # is turning on the spot or creeping inside the hole (the mission's stuck window makes it a decision point)
    here = float(clr[SPEC.cell_of(0.0, 0.0)])
    ix, iy, _ = SPEC.index(r.trajectory[:, 0], r.trajectory[:, 1])
    assert r.ok and clr[ix, iy].min() >= here - 0.021 and np.abs(r.trajectory).max() < 0.1
    inside = clearance(block(-0.4, -0.4, 0.4, 0.4), SPEC.cell)  # sitting in a mapped obstacle (pose error)
    r2 = Mddp(CFG).plan(UnicycleState(0.0, 0.0, 0.0), (5.0, 0.0), inside, SPEC)
    assert r2.ok  # it may still leave it: nothing it could take brings it closer than it already is


def test_too_fast_to_stop_before_a_wall_is_a_failure() -> None:
    cfg = MddpConfig(a_max=0.1, w_max=0.1, alpha_max=0.1)
    obst = block(0.9, -5.0, 1.2, 5.0)  # a wall across the whole map, 0.9 m ahead
    r = Mddp(cfg).plan(UnicycleState(0.0, 0.0, 0.0, v=0.5), (5.0, 0.0), clearance(obst, SPEC.cell), SPEC)
    assert not r.ok


def test_free_space_drives_straight_at_the_goal() -> None:
    clr = clearance(np.zeros(SPEC.shape, bool), SPEC.cell)
    r = Mddp(CFG).plan(UnicycleState(0.0, 0.0, 0.0, v=0.3), (6.0, 0.0), clr, SPEC)
    assert r.ok and r.v > 0.3 and abs(r.w) < 0.1


def test_a_vehicle_inside_the_hull_radius_never_closes_in_and_leaves_for_a_goal_away() -> None:
    obst = block(2.0, -1.0, 2.5, 1.0)  # a wall 0.25 m ahead of the hull's centre: inside the 0.35 m radius
    clr = clearance(obst, SPEC.cell)
    m = Mddp(CFG)
    s0 = UnicycleState(1.75, 0.0, 0.0, 0.1, 0.0)  # facing the wall, creeping towards it
    start = float(clr[SPEC.cell_of(s0.x, s0.y)])
    assert start <= CFG.hull_radius_m

    def fly(goal: tuple[float, float], steps: int) -> UnicycleState:
        s = s0
        for _ in range(steps):
            r = m.plan(s, goal, clr, SPEC)
            assert r.ok, r.reason
            ix, iy, _ = SPEC.index(r.trajectory[:, 0], r.trajectory[:, 1])
            assert clr[ix, iy].min() >= start - 0.021  # no rollout it takes comes closer
            s = step_unicycle(s, r.v, r.w, 0.1, CFG)
            cell = SPEC.cell_of(s.x, s.y)
            assert cell is not None and clr[cell] >= start - 0.021
        return s

    s = fly((6.0, 0.0), 50)  # the goal is straight through the wall: it holds off, it does not push on
    assert s.x < 1.8
    s = fly((-3.0, 1.0), 200)  # a goal away from it: it turns and leaves, within 20 s
    assert clr[SPEC.cell_of(s.x, s.y)] > CFG.hull_radius_m and s.x < 1.5


def test_every_profiles_hull_radius_covers_the_hulls_corners() -> None:
    """A hull radius below the corner radius lets the planner bring a corner into what it has mapped as structure
    (stop 24's L-1 touches, and the pool profile's 0.30 m until stop 26). The hull is the simulator's, which is the
    real Heavy's footprint (457 × 575 mm)."""
    import math
    import tomllib
    from pathlib import Path

    from mission.config import MddpConfig
    from sim_shim.vehicle_mujoco import HULL_HALF

    corner = math.hypot(HULL_HALF[0], HULL_HALF[1])
    assert MddpConfig().hull_radius_m >= corner
    profiles = sorted((Path(__file__).resolve().parents[2] / "config").glob("*.toml"))
    assert profiles
    for p in profiles:
        mddp = tomllib.loads(p.read_text()).get("mission", {}).get("mddp", {})
        r = mddp.get("hull_radius_m", MddpConfig().hull_radius_m)
        assert r >= corner, f"{p.name}: hull_radius_m {r} < the hull's corner radius {corner:.3f}"
