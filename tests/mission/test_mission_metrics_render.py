"""Mission metrics (coverage from truth or the chain, collisions from truth or sonar) and the map image."""

from __future__ import annotations

import math

import cv2
import numpy as np

from bus.messages import SimTruth, TargetTruth
from mission.grid import GridSpec
from mission.maps import Pose2D
from mission.metrics import Metrics
from mission.render import png, render
from mission.targets import Track


def truth(x: float, y: float, collisions: int = 0, covered: tuple[int, ...] = ()) -> SimTruth:
    targets = [
        TargetTruth(id=1, position=(2.0, 0.0), radius_m=0.2, covered=1 in covered),
        TargetTruth(id=2, position=(8.0, 0.0), radius_m=0.2, covered=2 in covered),
    ]
    return SimTruth(stamp_ns=1, position=(x, y, 1.0), collisions=collisions, targets=targets)


def test_coverage_from_the_chain_without_truth() -> None:
    m = Metrics(proximity_m=0.3)
    chain = [Track(1, 0, 0, covered=True), Track(2, 1, 1), Track(3, 2, 2), Track(4, 3, 3, covered=True)]
    assert m.coverage(chain) == (50.0, 2, 4)
    assert m.coverage([]) == (0.0, 0, 0)


def test_coverage_from_truth_is_monotonic_and_counts_only_while_active() -> None:
    m = Metrics(proximity_m=0.3)
    m.on_truth(truth(1.5, 0.0, covered=(1,)), active=False)
    assert m.coverage([]) == (0.0, 0, 2)
    m.on_truth(truth(8.0, 0.0), active=True)  # next to target 2 but the simulator has not seen it: not covered
    assert m.coverage([]) == (0.0, 0, 2)
    m.on_truth(truth(1.5, 0.0, covered=(1,)), active=True)
    m.on_truth(truth(5.0, 0.0), active=True)  # a later message without the flag does not take it back
    assert m.coverage([Track(9, 0, 0, covered=True)]) == (50.0, 1, 2)  # truth wins over the chain


def test_collisions_from_truth_count_since_the_start() -> None:
    m = Metrics(proximity_m=0.3)
    m.on_truth(truth(0, 0, collisions=3), active=False)
    m.reset()
    m.on_truth(truth(0, 0, collisions=5), active=True)
    assert m.collisions() == 2


def test_collisions_from_sonar_are_rising_edges_of_proximity() -> None:
    m = Metrics(proximity_m=0.3)
    for r in (1.0, 0.2, 0.1, 0.25, 0.8, 0.2, None, 0.1):
        m.on_sonar_min_range(r, active=True)
    assert m.collisions() == 3


def test_the_map_image_shows_obstacles_centroids_and_the_vehicle() -> None:
    spec = GridSpec.from_extent(-5, 5, -5, 5, 0.1)
    obst = np.zeros(spec.shape, bool)
    obst[80:90, 10:20] = True  # north-west corner (x 3..4, y -4..-3)
    explored = np.zeros(spec.shape, bool)
    explored[40:60, 40:60] = True
    img = render(
        spec,
        obst,
        explored,
        None,
        [Track(1, 2.0, 2.0), Track(2, -2.0, 2.0, covered=True)],
        Pose2D(0.0, 0.0, math.pi / 2),
        None,
        400,
    )
    assert img.shape == (400, 400, 3)
    # Row 0 is north: the obstacle (x 3..4 m) appears near the top-left.
    assert tuple(img[60, 60]) == (40, 40, 40)
    assert tuple(img[200 - 80, 200 + 80]) == (0, 0, 220)  # uncovered centroid at (2, 2): up and right
    assert tuple(img[200 + 80, 200 + 80]) == (0, 170, 0)  # covered one at (-2, 2): down and right
    decoded = cv2.imdecode(np.frombuffer(png(img), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(decoded, img)


def test_path_turn_jerk_and_coverage_time() -> None:
    from mission.metrics import Metrics

    m = Metrics(0.3)
    for x in (0.0, 1.0, 2.0, 2.0):
        m.on_pose(x, 0.0, active=True)
    m.on_pose(50.0, 0.0, active=False)  # not active: not travelled on the mission
    assert m.path_m == 2.0
    for k, w in enumerate((0.5, -0.5, 0.5, -0.5, 0.5)):  # a zig-zag at 10 Hz: |Δω| 1.0 every 0.1 s
        m.on_command(k * 100_000_000, w, active=True)
    assert abs(m.turn_jerk() - 10.0) < 1e-9
    smooth = Metrics(0.3)
    for k in range(5):
        smooth.on_command(k * 100_000_000, 0.3, active=True)
    assert smooth.turn_jerk() == 0.0
    m.on_coverage(1, 10.0)
    m.on_coverage(1, 20.0)  # no new cluster: the time stays when it was first reached
    m.on_coverage(3, 30.0)
    m.on_coverage(3, 90.0)
    assert m.coverage_time_s == 30.0
    m.reset()
    assert m.path_m == 0.0 and m.turn_jerk() == 0.0 and m.coverage_time_s == 0.0
