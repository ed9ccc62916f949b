"""Evidence fusion of the structure map (`[mission.maps].fusion = "evidence"`): a gap that far views closed
(a front end's structure extent is widest at the BEV's far edge) is opened by later, nearer views that see it
open, where max fusion keeps every false-structure cell for ever; a wall seen from near is not cleared by a
few far views that miss it."""

from __future__ import annotations

import numpy as np
import pytest

from bus.bev_grid import DEFAULT_GRID
from mission.config import MapConfig
from mission.grid import clearance, reachable
from mission.maps import Pose2D, WorldMaps

G = DEFAULT_GRID
WALL_X = 10.0  # a wall across the vehicle's way (world x north), 0.4 m thick
GAP = 0.8  # with a gap |y| < GAP in it: 1.6 m, wide enough for the hull (0.35 m) and the path margin
HULL_M, MARGIN_M = 0.35, 0.15


def wall_frame(pose: Pose2D, gap_open: bool, s_wall: float = 0.9, s_gap: float = 0.05) -> dict[str, np.ndarray]:
    """A BEV frame from `pose` (facing north, yaw 0) of the wall: structure s_wall on it, and in the gap s_wall
    (seen closed) or s_gap (seen open); observability 1 everywhere."""
    x = (np.arange(G.rows) + 0.5) * G.cell_m + pose.x  # world x of each BEV row (facing north)
    y = (np.arange(G.cols) + 0.5) * G.cell_m - G.y_half_m + pose.y
    xx, yy = np.meshgrid(x, y, indexing="ij")
    wall = np.abs(xx - WALL_X) <= 0.2
    gap = wall & (np.abs(yy) < GAP)
    s = np.zeros(G.shape, np.float32)
    s[wall] = s_wall
    if gap_open:
        s[gap] = s_gap
    return {"structure": s, "target": np.zeros(G.shape, np.float32), "observability": np.ones(G.shape, np.float32)}


def through_the_gap(m: WorldMaps) -> bool:
    """Whether the grid planner's free space (the hull radius plus the path margin) joins the near side of the
    wall to the far side, within the 6 m wide corridor the frames saw (the wall's ends are out of view)."""
    clr = clearance(m.obstacles(), m.spec.cell)
    ix, iy = np.meshgrid(np.arange(m.spec.nx), np.arange(m.spec.ny), indexing="ij")
    _x, y = m.spec.center(ix, iy)
    free = (clr > HULL_M + MARGIN_M) & (np.abs(y) < 3.0)
    a, b = m.spec.cell_of(7.0, 0.0), m.spec.cell_of(13.0, 0.0)
    assert a is not None and b is not None
    return bool(reachable(free, a)[b])


def gap_cell(m: WorldMaps) -> tuple[int, int]:
    c = m.spec.cell_of(WALL_X, 0.05)
    assert c is not None
    return c


FAR = Pose2D(WALL_X - 6.0, 0.0, 0.0)  # the wall 6 m ahead: the BEV's far edge
NEAR = Pose2D(WALL_X - 3.5, 0.0, 0.0)  # 3.5 m ahead: where the camera first sees the seabed at 1.4 m


@pytest.mark.parametrize("fusion", ["evidence", "max"])
def test_a_gap_closed_from_afar_is_opened_by_near_views(fusion: str) -> None:
    m = WorldMaps(MapConfig(fusion=fusion))  # type: ignore[arg-type]
    for _ in range(20):  # approaching: the far views see the gap closed
        m.add_frame(wall_frame(FAR, gap_open=False), FAR)
    assert m.structure[gap_cell(m)] >= m.cfg.obstacle_threshold
    assert not through_the_gap(m)
    for _ in range(10):  # nearer, the same gap is seen open, the wall beside it still a wall
        m.add_frame(wall_frame(NEAR, gap_open=True), NEAR)
    wall = m.spec.cell_of(WALL_X, 1.5)
    assert wall is not None and m.structure[wall] >= m.cfg.obstacle_threshold
    if fusion == "evidence":
        assert m.structure[gap_cell(m)] < m.cfg.obstacle_threshold
        assert through_the_gap(m)
    else:  # max fusion keeps the far views' false structure for ever: the case evidence fusion is for
        assert m.structure[gap_cell(m)] >= m.cfg.obstacle_threshold
        assert not through_the_gap(m)


def test_a_wall_seen_near_is_not_cleared_by_a_few_far_views_that_miss_it() -> None:
    m = WorldMaps(MapConfig(fusion="evidence"))
    for _ in range(10):
        m.add_frame(wall_frame(NEAR, gap_open=False), NEAR)
    for _ in range(5):  # far frames that see no wall at all
        m.add_frame(wall_frame(FAR, gap_open=False, s_wall=0.1), FAR)
    assert m.structure[gap_cell(m)] >= m.cfg.obstacle_threshold
    assert not through_the_gap(m)


def test_one_view_decides_an_unknown_cell_as_max_fusion_would() -> None:
    """The first observation of a cell, from any range, makes it an obstacle exactly when max fusion would (its
    structure above one half); unknown space is not made harder to mark than before."""
    for s, obstacle in ((0.6, True), (0.4, False)):
        m = WorldMaps(MapConfig(fusion="evidence"))
        m.add_frame(wall_frame(FAR, gap_open=False, s_wall=s), FAR)
        assert bool(m.obstacles()[gap_cell(m)]) is obstacle
        assert m.count[gap_cell(m)] == 1


def test_evidence_is_bounded_so_no_belief_is_beyond_revision() -> None:
    m = WorldMaps(MapConfig(fusion="evidence", evidence_clamp=3.0))
    for _ in range(200):
        m.add_frame(wall_frame(NEAR, gap_open=False, s_wall=0.999), NEAR)
    p = float(m.structure[gap_cell(m)])
    assert p == pytest.approx(1 / (1 + np.exp(-3.0)), abs=1e-4)
    n = 0
    while m.structure[gap_cell(m)] >= m.cfg.obstacle_threshold:  # near views of the gap open clear it
        m.add_frame(wall_frame(NEAR, gap_open=True), NEAR)
        n += 1
        assert n < 20
    assert n >= 2  # but never a single one


def test_range_weight_falls_from_near_to_the_far_edge() -> None:
    m = WorldMaps(MapConfig(fusion="evidence", evidence_near_m=4.0, evidence_far_weight=0.3))
    rows = np.array([30, 39, 52, 63])  # 3.05, 3.95, 5.25, 6.35 m ahead, on the centre line
    cols = np.full(4, G.cols // 2)
    w = m.range_weight(m.camera_range(rows, cols))
    assert w[0] == pytest.approx(1.0) and w[1] == pytest.approx(1.0)
    assert 0.3 < w[2] < 1.0 and w[3] == pytest.approx(0.3, abs=0.03)


def test_evidence_maps_survive_save_and_load(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The layers are stored as probabilities, so a reloaded map goes on fusing where it left off."""
    a = WorldMaps(MapConfig(fusion="evidence"))
    b = WorldMaps(MapConfig(fusion="evidence"))
    for _ in range(8):
        a.add_frame(wall_frame(FAR, gap_open=False), FAR)
    a.save(tmp_path / "maps.npz")
    b.load(tmp_path / "maps.npz")
    for m in (a, b):
        for _ in range(6):
            m.add_frame(wall_frame(NEAR, gap_open=True), NEAR)
    np.testing.assert_allclose(a.structure, b.structure, atol=1e-6)


@pytest.mark.parametrize("field", ["structure", "observability"])
def test_a_nan_frame_erases_no_obstacle(field: str) -> None:
    m = WorldMaps(MapConfig(fusion="evidence"))
    m.add_frame(wall_frame(NEAR, gap_open=False), NEAR)
    before = m.structure.copy()
    bad = wall_frame(NEAR, gap_open=True)
    bad[field][0, 0] = np.nan
    assert not m.add_frame(bad, NEAR)
    np.testing.assert_array_equal(m.structure, before)
    assert m.frames_rejected == 1


HOLD = Pose2D(WALL_X - 1.5, 0.0, 0.0)  # the wall 1.5 m ahead: inside evidence_hold_m, where a collision is made


def test_a_wall_is_not_cleared_by_views_from_close_in() -> None:
    """The process-loop collision (L-1, 30 s, aquabev-nav): closing in on a structure, the tilted camera loses
    its top and the front end calls the cells open; the vehicle must not erase what it is about to hit."""
    m = WorldMaps(MapConfig(fusion="evidence", evidence_hold_m=2.0))
    for _ in range(10):
        m.add_frame(wall_frame(NEAR, gap_open=False), NEAR)
    for _ in range(50):  # close in, every view calls the wall open
        m.add_frame(wall_frame(HOLD, gap_open=False, s_wall=0.02), HOLD)
    assert m.structure[gap_cell(m)] >= m.cfg.obstacle_threshold
    for _ in range(20):  # the same from 3.5 m: evidence as before
        m.add_frame(wall_frame(NEAR, gap_open=False, s_wall=0.02), NEAR)
    assert m.structure[gap_cell(m)] < m.cfg.obstacle_threshold


def test_close_views_still_mark_structure_and_open_unknown_cells() -> None:
    """The hold zone only keeps structure: a close view marks a wall as any view does, and a cell first seen
    open from close in is open (not left at even odds, which would wall the vehicle in wherever it goes)."""
    m = WorldMaps(MapConfig(fusion="evidence", evidence_hold_m=2.0))
    m.add_frame(wall_frame(HOLD, gap_open=True), HOLD)
    wall = m.spec.cell_of(WALL_X, 1.5)
    assert wall is not None and m.structure[wall] >= m.cfg.obstacle_threshold
    assert m.structure[gap_cell(m)] < m.cfg.obstacle_threshold
    free = m.spec.cell_of(WALL_X - 0.5, 0.0)
    assert free is not None and m.structure[free] < 0.1


def test_no_hold_zone_lets_close_views_clear_a_wall() -> None:
    """evidence_hold_m = 0 is the fusion without the zone (the test above can fail)."""
    m = WorldMaps(MapConfig(fusion="evidence", evidence_hold_m=0.0))
    for _ in range(10):
        m.add_frame(wall_frame(NEAR, gap_open=False), NEAR)
    for _ in range(50):
        m.add_frame(wall_frame(HOLD, gap_open=False, s_wall=0.02), HOLD)
    assert m.structure[gap_cell(m)] < m.cfg.obstacle_threshold
