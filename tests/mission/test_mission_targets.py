"""Target tracking: stable ids across jittered frames, merges and splits, chain order, coverage."""

from __future__ import annotations

import numpy as np

from mission.config import TargetConfig
from mission.grid import GridSpec
from mission.targets import TargetTracker

SPEC = GridSpec.from_extent(-10, 10, -10, 10, 0.1)


def blob(m: np.ndarray, x: float, y: float, r: float = 0.25, p: float = 0.9) -> None:
    ix, iy = np.meshgrid(np.arange(SPEC.nx), np.arange(SPEC.ny), indexing="ij")
    cx, cy = SPEC.center(ix, iy)
    m[(cx - x) ** 2 + (cy - y) ** 2 <= r * r] = p


def tmap(*centres: tuple[float, float]) -> np.ndarray:
    m = np.zeros(SPEC.shape, np.float32)
    for x, y in centres:
        blob(m, x, y)
    return m


def ids_near(tr: TargetTracker, x: float, y: float, r: float = 0.5) -> list[int]:
    return [t.id for t in tr.tracks.values() if np.hypot(t.x - x, t.y - y) < r]


def test_ids_survive_jittered_frames() -> None:
    tr = TargetTracker(TargetConfig(smoothing=0.3, gate_m=1.0), SPEC)
    truth = [(2.0, 1.0), (5.0, -3.0), (-4.0, 4.0)]
    rng = np.random.default_rng(3)
    tr.update(tmap(*truth))
    first = {p: ids_near(tr, *p) for p in truth}
    assert all(len(v) == 1 for v in first.values()) and len({v[0] for v in first.values()}) == 3
    for _ in range(15):
        jit = [(x + rng.normal(0, 0.15), y + rng.normal(0, 0.15)) for x, y in truth]
        tr.update(tmap(*jit))
        assert {p: ids_near(tr, *p) for p in truth} == first
    assert len(tr.tracks) == 3 and tr.next_id == 4


def test_two_clusters_growing_together_merge_into_the_older_id() -> None:
    tr = TargetTracker(TargetConfig(), SPEC)
    tr.update(tmap((0.0, 0.0), (0.0, 1.2)))
    a, b = ids_near(tr, 0.0, 0.0)[0], ids_near(tr, 0.0, 1.2)[0]
    tr.tracks[b].covered = True
    bridged = tmap((0.0, 0.0), (0.0, 1.2))
    bridged[SPEC.cell_of(0.0, 0.0)[0], SPEC.cell_of(0, 0)[1] : SPEC.cell_of(0, 1.2)[1]] = 0.9
    tr.update(bridged)
    assert list(tr.tracks) == [a]
    assert tr.merged == [(b, a)]
    assert tr.tracks[a].covered  # coverage of the absorbed track carries over


def test_a_cluster_that_splits_keeps_its_id_on_the_near_piece_and_adds_one() -> None:
    tr = TargetTracker(TargetConfig(smoothing=1.0, gate_m=1.0), SPEC)
    tr.update(tmap((0.0, 0.0)))
    (a,) = tr.tracks
    tr.update(tmap((0.0, -0.1), (0.0, 2.0)))
    assert ids_near(tr, 0.0, -0.1) == [a]
    new = ids_near(tr, 0.0, 2.0)
    assert len(new) == 1 and new[0] != a


def test_small_clusters_are_noise_and_unseen_tracks_are_dropped() -> None:
    tr = TargetTracker(TargetConfig(min_cells=3, max_missed=2), SPEC)
    m = np.zeros(SPEC.shape, np.float32)
    m[SPEC.cell_of(1.0, 1.0)] = 0.9
    tr.update(m)
    assert tr.tracks == {}
    tr.update(tmap((3.0, 3.0)))
    for _ in range(3):
        tr.update(np.zeros(SPEC.shape, np.float32))
    assert tr.tracks == {}


def test_chain_is_nearest_neighbour_from_the_origin() -> None:
    tr = TargetTracker(TargetConfig(), SPEC, origin=(0.0, 0.0))
    tr.update(tmap((6.0, 0.0), (2.0, 0.0), (4.0, 0.5)))
    assert [round(t.x) for t in tr.chain()] == [2, 4, 6]
    assert tr.next_uncovered() is tr.chain()[0]


def test_covered_needs_the_capture_radius_and_the_target_observed() -> None:
    tr = TargetTracker(TargetConfig(capture_radius_m=1.0), SPEC)
    tr.update(tmap((2.0, 0.0)))
    (t,) = tr.tracks.values()
    assert tr.update_coverage(0.0, 0.0, lambda x, y: True) == []  # too far
    assert tr.update_coverage(1.5, 0.0, lambda x, y: False) == []  # close, not observed
    assert tr.update_coverage(1.5, 0.0, lambda x, y: True) == [t.id]
    assert t.covered
