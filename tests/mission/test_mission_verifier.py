"""The geometric verifier (turn-back, off-trend, obstacle, unreachable, geofence), the bounded
ask-again loop of decide(), and the offline planner's choices."""

from __future__ import annotations

import math

import numpy as np

from mission.config import PlannerConfig, VerifierConfig
from mission.grid import GridSpec, clearance, reachable
from mission.maps import Pose2D
from mission.planner import DecisionContext, OfflinePlanner, Planner, Waypoint
from mission.targets import Track
from mission.verifier import Verifier, decide

SPEC = GridSpec.from_extent(-10, 10, -10, 10, 0.1)
FENCE = (-8.0, -8.0, 8.0, 8.0)


def box(m: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    a, b, _ = SPEC.index(x0, y0)
    c, d, _ = SPEC.index(x1, y1)
    m[int(a) : int(c) + 1, int(b) : int(d) + 1] = True


def ctx(
    chain: list[Track] | None = None,
    yaw: float = 0.0,
    walls: bool = False,
    explored: tuple[float, float, float, float] | None = None,
) -> DecisionContext:
    obst = np.zeros(SPEC.shape, bool)
    box(obst, 3.0, -1.0, 4.0, 1.0)  # a block ahead
    if walls:  # a closed room in the south-east corner
        box(obst, -7.0, 3.0, -7.0, 7.0)
        box(obst, -7.0, 3.0, -3.0, 3.0)
        box(obst, -3.0, 3.0, -3.0, 7.0)
        box(obst, -7.0, 7.0, -3.0, 7.0)
    free = clearance(obst, SPEC.cell) > 0.35
    start = SPEC.cell_of(0.0, 0.0)
    assert start is not None
    exp = np.zeros(SPEC.shape, bool)
    if explored:
        box(exp, *explored)
    return DecisionContext(
        Pose2D(0.0, 0.0, yaw), "arrival", chain or [], SPEC, free, reachable(free, start), exp, FENCE
    )


CHAIN = [Track(1, 2.0, 2.0), Track(2, 5.0, 3.0), Track(3, 7.0, 3.0)]  # trending north-east


def check(wp: tuple[float, float], c: DecisionContext) -> str:
    v = Verifier(VerifierConfig(geofence=FENCE)).check(Waypoint(*wp, "test"), c)
    assert v.ok or v.feedback
    return "ok" if v.ok else v.check


def test_a_good_waypoint_passes() -> None:
    assert check((2.0, 2.0), ctx(CHAIN, yaw=math.radians(45))) == "ok"
    assert check((6.0, 3.0), ctx(CHAIN, yaw=math.radians(45))) == "ok"


def test_turn_back_is_rejected() -> None:
    assert check((-3.0, -3.0), ctx(CHAIN, yaw=math.radians(45))) == "turn_back"


def test_behind_the_heading_but_along_the_trend_is_not_a_turn_back() -> None:
    assert check((2.0, 2.0), ctx(CHAIN, yaw=math.radians(-135))) == "ok"


def test_off_trend_is_rejected() -> None:
    assert check((-3.0, 4.0), ctx(CHAIN, yaw=math.radians(90))) == "off_trend"
    assert check((0.5, 1.2), ctx(CHAIN, yaw=math.radians(90))) == "ok"  # off the angle, but close by


def test_in_obstacle_is_rejected() -> None:
    assert check((3.5, 0.0), ctx(CHAIN, yaw=math.radians(45))) == "obstacle"
    assert check((4.3, 0.0), ctx()) == "obstacle"  # inside the hull inflation, not the block itself


def test_unreachable_is_rejected() -> None:
    assert check((-5.0, 5.0), ctx(walls=True)) == "unreachable"


def test_out_of_fence_is_rejected() -> None:
    assert check((9.0, 0.0), ctx(CHAIN)) == "geofence"


class Scripted(Planner):
    name = "scripted"

    def __init__(self, answers: list[tuple[float, float]]):
        super().__init__()
        self.answers = answers
        self.seen_feedback: list[list[str]] = []

    def _propose(self, c: DecisionContext) -> Waypoint | None:
        self.seen_feedback.append(list(c.feedback))
        return Waypoint(*self.answers[min(self.stats.calls - 1, len(self.answers) - 1)], "scripted")


def test_decide_feeds_back_rejections_and_counts_deviations() -> None:
    p = Scripted([(9.0, 0.0), (3.5, 0.0), (2.0, 2.0)])
    v = Verifier(VerifierConfig(geofence=FENCE, max_retries=3))
    d = decide(p, v, ctx(CHAIN, yaw=math.radians(45)))
    assert d.waypoint is not None and (d.waypoint.x, d.waypoint.y) == (2.0, 2.0)
    assert d.attempts == 3 and v.deviations == 2 and p.stats.calls == 3
    assert p.seen_feedback[0] == [] and len(p.seen_feedback[2]) == 2 and "geofence" in p.seen_feedback[1][0]


def test_decide_gives_up_after_the_retry_bound() -> None:
    p = Scripted([(9.0, 0.0)])
    v = Verifier(VerifierConfig(geofence=FENCE, max_retries=2))
    d = decide(p, v, ctx(CHAIN))
    assert d.waypoint is None and d.attempts == 3 and v.deviations == 3


def test_offline_planner_takes_the_next_uncovered_centroid() -> None:
    chain = [Track(1, 2.0, 2.0, covered=True), Track(2, 5.0, 3.0), Track(3, 7.0, 3.0)]
    wp = OfflinePlanner(PlannerConfig()).propose(ctx(chain))
    assert wp is not None and (wp.x, wp.y, wp.source) == (5.0, 3.0, "chain")


def test_offline_planner_falls_back_to_the_nearest_reachable_frontier() -> None:
    c = ctx(explored=(-2.0, -2.0, 2.0, 2.0))
    wp = OfflinePlanner(PlannerConfig(min_frontier_m=1.0)).propose(c)
    assert wp is not None and wp.source == "frontier"
    assert math.hypot(wp.x, wp.y) >= 1.0 and max(abs(wp.x), abs(wp.y)) > 1.85  # on the explored square's edge
    c.rejected.append((wp.x, wp.y))
    wp2 = OfflinePlanner(PlannerConfig(min_frontier_m=1.0)).propose(c)
    assert wp2 is not None and math.hypot(wp2.x - wp.x, wp2.y - wp.y) >= 1.0


def test_offline_planner_has_nothing_when_all_is_explored_and_covered() -> None:
    c = ctx([Track(1, 2.0, 2.0, covered=True)], explored=(-10.0, -10.0, 9.99, 9.99))
    assert OfflinePlanner(PlannerConfig()).propose(c) is None


def test_offline_planner_approaches_a_centroid_in_blocked_space_from_free_space() -> None:
    c = ctx([Track(1, 3.5, 0.0)])  # a target on top of the block
    c.approach_m = 1.0
    wp = OfflinePlanner(PlannerConfig()).propose(c)
    assert wp is not None and wp.source == "chain"
    cell = SPEC.cell_of(wp.x, wp.y)
    assert cell is not None and c.reach[cell] and math.hypot(wp.x - 3.5, wp.y) <= 1.0
    assert check((wp.x, wp.y), c) == "ok"


def test_a_reached_target_is_not_offered_again_and_no_longer_sets_the_trend() -> None:
    planner = OfflinePlanner(PlannerConfig())
    c = ctx(CHAIN, explored=(-5.0, -5.0, 5.0, 5.0))
    first = planner.propose(c)
    assert first is not None and first.source == "chain" and (first.x, first.y) == (2.0, 2.0)
    # the vehicle got there (its track drifted a little since): the next one along the chain, not the same
    c2 = ctx([Track(1, 2.3, 2.1), *CHAIN[1:]], explored=(-5.0, -5.0, 5.0, 5.0))
    c2.visited.append((first.x, first.y))
    nxt = planner.propose(c2)
    assert nxt is not None and math.hypot(nxt.x - 5.0, nxt.y - 3.0) < 1.0
    # a waypoint toward the south-east deviates from the trend to #1, but #1 is reached: the trend is #2's
    c3 = ctx([Track(1, 0.0, 3.0), Track(2, 3.0, -3.0)])
    assert check((2.0, -2.0), c3) == "off_trend"
    c3.visited.append((0.0, 3.0))
    assert check((2.0, -2.0), c3) == "ok"


def test_the_trend_ignores_a_target_nothing_reachable_leads_to() -> None:
    # #1 sits inside the closed room (unreachable): the trend is #2's, so a frontier toward #2 is fine
    c = ctx([Track(1, -5.0, 5.0), Track(2, 5.0, -4.0)], walls=True)
    assert check((3.0, -3.0), c) == "ok"
    c2 = ctx([Track(1, -5.0, 5.0), Track(2, 5.0, -4.0)], walls=False)  # #1 reachable: the same point is off trend
    assert check((3.0, -3.0), c2) == "off_trend"
