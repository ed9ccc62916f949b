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


def test_boxed_in_is_a_failure() -> None:
    obst = block(-0.4, -0.4, 0.4, 0.4) & ~block(-0.05, -0.05, 0.05, 0.05)  # walls within the hull radius
    clr = clearance(obst, SPEC.cell)
    r = Mddp(CFG).plan(UnicycleState(0.0, 0.0, 0.0), (5.0, 0.0), clr, SPEC)
    assert not r.ok and r.admissible == 0 and "collides" in r.reason


def test_too_fast_to_stop_before_a_wall_is_a_failure() -> None:
    cfg = MddpConfig(a_max=0.1, w_max=0.1, alpha_max=0.1)
    obst = block(0.9, -5.0, 1.2, 5.0)  # a wall across the whole map, 0.9 m ahead
    r = Mddp(cfg).plan(UnicycleState(0.0, 0.0, 0.0, v=0.5), (5.0, 0.0), clearance(obst, SPEC.cell), SPEC)
    assert not r.ok


def test_free_space_drives_straight_at_the_goal() -> None:
    clr = clearance(np.zeros(SPEC.shape, bool), SPEC.cell)
    r = Mddp(CFG).plan(UnicycleState(0.0, 0.0, 0.0, v=0.3), (6.0, 0.0), clr, SPEC)
    assert r.ok and r.v > 0.3 and abs(r.w) < 0.1
