"""World maps: fusion by max and mean, placement of a BEV frame with a known pose, pose interpolation,
skipped frames, the sonar layer and save/load."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bus.bev_grid import DEFAULT_GRID
from mission.config import MapConfig
from mission.maps import Pose2D, PoseHistory, WorldMaps

G = DEFAULT_GRID


def frame(structure: float = 0.0, target: float = 0.0, obs: float = 1.0) -> dict[str, np.ndarray]:
    return {
        "structure": np.full(G.shape, structure, np.float32),
        "target": np.full(G.shape, target, np.float32),
        "observability": np.full(G.shape, obs, np.float32),
    }


def bev_cell(x: float, y: float) -> tuple[int, int]:
    return int(x / G.cell_m), int((y + G.y_half_m) / G.cell_m)


def world_cell(maps: WorldMaps, x: float, y: float) -> tuple[int, int]:
    c = maps.spec.cell_of(x, y)
    assert c is not None
    return c


def test_max_fusion_keeps_the_largest_observation() -> None:
    m = WorldMaps(MapConfig(fusion="max"))
    pose = Pose2D(0.0, 0.0, 0.0)
    m.add_frame(frame(0.2, 0.9), pose)
    m.add_frame(frame(0.8, 0.1), pose)
    m.add_frame(frame(0.5, 0.3), pose)
    c = world_cell(m, 3.05, 0.05)
    assert m.structure[c] == pytest.approx(0.8)
    assert m.target[c] == pytest.approx(0.9)
    assert m.frames_fused == 3


def test_mean_fusion_averages_observations() -> None:
    m = WorldMaps(MapConfig(fusion="mean"))
    pose = Pose2D(0.0, 0.0, 0.0)
    for s in (0.2, 0.8, 0.5):
        m.add_frame(frame(s, 1.0 - s), pose)
    c = world_cell(m, 3.05, 0.05)
    assert m.structure[c] == pytest.approx(0.5, abs=1e-6)
    assert m.target[c] == pytest.approx(0.5, abs=1e-6)


def test_unobserved_cells_do_not_fuse_structure() -> None:
    m = WorldMaps(MapConfig(fusion="mean"))
    f = frame(1.0, 1.0, obs=0.0)
    m.add_frame(f, Pose2D(0.0, 0.0, 0.0))
    assert m.structure.max() == 0.0 and m.target.max() == 0.0 and m.count.max() == 0


def test_frame_lands_on_the_right_world_cells_rotated_and_translated() -> None:
    m = WorldMaps(MapConfig())
    f = frame(0.0, 0.0)
    f["structure"][bev_cell(2.05, 1.05)] = 1.0  # 2 m ahead, 1 m right
    f["target"][bev_cell(4.05, -0.95)] = 1.0  # 4 m ahead, 1 m left
    # Facing east (yaw +90 deg): forward is +y (east), right is -x (south).
    m.add_frame(f, Pose2D(3.0, -4.0, math.pi / 2))
    assert list(zip(*np.nonzero(m.structure), strict=True)) == [world_cell(m, 3.0 - 1.05, -4.0 + 2.05)]
    assert list(zip(*np.nonzero(m.target), strict=True)) == [world_cell(m, 3.0 + 0.95, -4.0 + 4.05)]
    # The explored footprint is the 6.4 m x 6.4 m grid, east of the vehicle.
    ix, iy = np.nonzero(m.explored_mask())
    x, y = m.spec.center(ix, iy)
    assert y.min() > -4.0 and y.max() < -4.0 + 6.45 and x.min() > 3.0 - 3.25 and x.max() < 3.0 + 3.25
    assert ix.size == pytest.approx(64 * 64, rel=0.02)


def test_frame_at_yaw_zero_is_only_translated() -> None:
    m = WorldMaps(MapConfig())
    f = frame(0.0, 0.0)
    f["structure"][bev_cell(1.05, -2.05)] = 1.0
    m.add_frame(f, Pose2D(-5.0, 7.0, 0.0))
    assert list(zip(*np.nonzero(m.structure), strict=True)) == [world_cell(m, -5.0 + 1.05, 7.0 - 2.05)]


def test_frame_with_missing_pose_is_skipped_and_counted() -> None:
    m = WorldMaps(MapConfig())
    hist = PoseHistory(max_gap_s=0.25)
    hist.add(1_000_000_000, Pose2D(0, 0, 0))
    hist.add(1_100_000_000, Pose2D(1, 0, 0))
    assert not m.add_frame(frame(1.0), hist.at(2_000_000_000))  # after the history
    assert not m.add_frame(frame(1.0), hist.at(500_000_000))  # before it
    assert m.frames_skipped == 2 and m.frames_fused == 0 and m.structure.max() == 0.0


def test_pose_history_interpolates_and_refuses_gaps_and_invalid_samples() -> None:
    h = PoseHistory(max_gap_s=0.25)
    h.add(0, Pose2D(0.0, 0.0, math.radians(170)))
    h.add(100_000_000, Pose2D(1.0, 2.0, math.radians(-170)))
    p = h.at(50_000_000)
    assert p is not None and (p.x, p.y) == pytest.approx((0.5, 1.0))
    assert abs(abs(p.yaw) - math.pi) < 1e-9  # interpolated across ±180 deg, not through 0
    h.add(500_000_000, Pose2D(5.0, 5.0, 0.0))  # 0.4 s gap
    assert h.at(300_000_000) is None
    h.add(600_000_000, None)  # an invalid nav/pose sample
    assert h.at(550_000_000) is None


def test_sonar_layer_keeps_the_height_band_and_decays() -> None:
    m = WorldMaps(MapConfig(sonar_height_band_m=0.5, sonar_decay_s=1.0))
    xs, ys, zs = np.array([2.0, 3.0]), np.array([0.0, 0.0]), np.array([1.2, 2.5])  # second one is seabed
    assert m.add_sonar(1_000_000_000, xs, ys, zs, depth=1.0) == 1
    assert m.sonar[world_cell(m, 2.0, 0.0)] == 1.0 and m.sonar[world_cell(m, 3.0, 0.0)] == 0.0
    assert m.obstacles()[world_cell(m, 2.0, 0.0)]
    m.add_sonar(2_000_000_000, np.zeros(0), np.zeros(0), np.zeros(0), depth=1.0)
    assert m.sonar[world_cell(m, 2.0, 0.0)] == pytest.approx(math.exp(-1.0), rel=1e-5)
    assert not m.obstacles()[world_cell(m, 2.0, 0.0)]


def test_save_and_load_round_trip(tmp_path) -> None:  # type: ignore[no-untyped-def]
    m = WorldMaps(MapConfig())
    m.add_frame(frame(0.7, 0.6), Pose2D(1.0, 1.0, 0.3))
    m.save(tmp_path / "maps.npz")
    n = WorldMaps(MapConfig())
    n.load(tmp_path / "maps.npz")
    assert np.array_equal(m.structure, n.structure) and np.array_equal(m.explored, n.explored)
    assert n.frames_fused == 1
    other = WorldMaps(MapConfig(cell_m=0.2))
    with pytest.raises(ValueError, match="different grid"):
        other.load(tmp_path / "maps.npz")
