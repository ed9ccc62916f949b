"""The exploration core on synthetic maps, with no bus and no clock: completion only when nothing reachable is
left to explore, frontier choice by information gain per metre, targets behind walls, the altitude hold."""

from __future__ import annotations

import math

import numpy as np

from bus.bev_grid import DEFAULT_GRID
from bus.messages import LinkStats, VehicleState
from mission.config import MapConfig, MissionConfig, PlannerConfig, VerifierConfig
from mission.executor import MissionParams, State
from mission.explorer import Explorer
from mission.grid import GridSpec, clearance, reachable
from mission.maps import Pose2D
from mission.planner import DecisionContext, OfflinePlanner, frontier_clusters
from mission.targets import Track

S = 1_000_000_000
FENCE = (-8.0, -8.0, 8.0, 8.0)


def config() -> MissionConfig:
    return MissionConfig(
        maps=MapConfig(x_min_m=-10, x_max_m=10, y_min_m=-10, y_max_m=10),
        verifier=VerifierConfig(geofence=FENCE),
    )


def blank_bev() -> dict[str, np.ndarray]:
    return {f: np.zeros(DEFAULT_GRID.shape, np.float32) for f in ("structure", "target", "observability")}


class Rig:
    """An explorer fed a still vehicle: pose at the origin, armed in GUIDED, and empty BEV frames."""

    def __init__(self, altitude: float | None = None, depth: float = 1.0):
        self.x = Explorer(config(), inline=True)
        self.t = S  # stamps start after 0 (0 means "never")
        self.altitude, self.depth = altitude, depth
        self.at = (0.0, 0.0, 0.0)  # the vehicle's (x, y, yaw)
        self.feed()

    def feed(self) -> None:
        x, t = self.x, self.t
        x.on_pose(t, Pose2D(*self.at, self.depth), (0.0, 0.0), t)
        x.on_vehicle(VehicleState(stamp_ns=t, armed=True, mode="GUIDED", depth_m=self.depth,
                                  altitude_m=self.altitude, link=LinkStats(up=True)), t)
        x.on_bev(t - 1, blank_bev(), t)

    def step(self, dt_s: float = 0.1):  # type: ignore[no-untyped-def]
        self.t += int(dt_s * S)
        self.feed()
        return self.x.step(self.t)

    def explore(self, x0: float, y0: float, x1: float, y1: float) -> None:
        sp = self.x.maps.spec
        a, b, _ = sp.index(x0, y0)
        c, d, _ = sp.index(x1, y1)
        self.x.maps.explored[int(a) : int(c) + 1, int(b) : int(d) + 1] = 1.0

    def start(self, **kw) -> None:  # type: ignore[no-untyped-def]
        ok, reason, _actions = self.x.start(MissionParams(600.0, 1.0, FENCE, **kw), self.t)
        assert ok, reason
        for _ in range(5):
            self.step()
        assert self.x.executor.state is State.EXPLORING


def test_no_completion_while_a_reachable_frontier_exists_and_completion_after_it_is_explored() -> None:
    r = Rig()
    r.start()
    r.explore(-2, -2, 2, 2)  # the first look around: everything else is frontier
    r.x.waypoint = None
    r.x.request_decision("test", r.t)
    wp = r.x.waypoint
    assert wp is not None and wp.source == "frontier" and not r.x.exploration_done
    r.explore(-10, -10, 10, 10)  # now the whole fenced area is explored
    for _ in range(int(3 * 14 / 0.1)):  # up to three decisions with a 12 s look-around between them
        r.x.waypoint = None if r.x.waypoint is wp else r.x.waypoint
        r.step()
        if r.x.exploration_done:
            break
    assert r.x.exploration_done and r.x.waypoint is None
    assert r.x.executor.state is State.EXPLORING or r.x.executor.state is State.RETURNING


def test_a_pocket_the_camera_has_not_looked_into_is_not_a_frontier() -> None:
    r = Rig()
    r.start()
    r.explore(-10, -10, 10, 10)
    sp = r.x.maps.spec
    a, b, _ = sp.index(3.0, 3.0)
    r.x.maps.explored[int(a) : int(a) + 3, int(b) : int(b) + 3] = 0.0  # a 0.3 m hole in explored space
    ctx = _ctx(r)
    assert frontier_clusters(ctx, r.x.cfg.planner) == []
    assert OfflinePlanner(r.x.cfg.planner).propose(ctx) is None


def _ctx(r: Rig) -> DecisionContext:
    _clr, free = r.x.free_space()
    start = r.x.maps.spec.cell_of(0.0, 0.0)
    assert start is not None
    return DecisionContext(Pose2D(0, 0, 0), "test", r.x.tracker.chain(), r.x.maps.spec, free,
                           reachable(free, start), r.x.maps.explored_mask(), FENCE)


def test_frontier_choice_prefers_open_space_a_few_metres_on_to_a_sliver_next_to_the_vehicle() -> None:
    spec = GridSpec.from_extent(-10, 10, -10, 10, 0.1)
    explored = np.zeros(spec.shape, bool)

    def fill(x0: float, y0: float, x1: float, y1: float, v: bool) -> None:
        a, b, _ = spec.index(x0, y0)
        c, d, _ = spec.index(x1, y1)
        explored[int(a) : int(c) + 1, int(b) : int(d) + 1] = v

    fill(-8, -8, 8, 8, True)  # everything explored but two unexplored regions:
    fill(0.6, -0.4, 1.0, 0.4, False)  # a sliver just ahead (1 m), inside explored space
    fill(5.0, -8, 8, 8, False)  # and open water 5 m ahead, to the fence
    free = clearance(np.zeros(spec.shape, bool), spec.cell) > 0.35
    start = spec.cell_of(0.0, 0.0)
    assert start is not None
    ctx = DecisionContext(Pose2D(0, 0, 0), "test", [], spec, free, reachable(free, start), explored, FENCE)
    wp = OfflinePlanner(PlannerConfig()).propose(ctx)
    assert wp is not None and wp.source == "frontier" and wp.x > 4.0, wp
    # with the open water explored, nothing is left but the sliver, which is a pocket: nothing to do
    fill(5.0, -8, 8, 8, True)
    assert OfflinePlanner(PlannerConfig()).propose(ctx) is None


def test_a_target_behind_a_wall_is_not_retried_and_does_not_block_completion() -> None:
    spec = GridSpec.from_extent(-10, 10, -10, 10, 0.1)
    obst = np.zeros(spec.shape, bool)

    def box(x0: float, y0: float, x1: float, y1: float) -> None:
        a, b, _ = spec.index(x0, y0)
        c, d, _ = spec.index(x1, y1)
        obst[int(a) : int(c) + 1, int(b) : int(d) + 1] = True

    for x0, y0, x1, y1 in ((3, 3, 3, 7), (3, 3, 7, 3), (7, 3, 7, 7), (3, 7, 7, 7)):  # a closed room
        box(x0, y0, x1, y1)
    free = clearance(obst, spec.cell) > 0.35
    start = spec.cell_of(0.0, 0.0)
    assert start is not None
    explored = np.ones(spec.shape, bool)
    inside = Track(1, 5.0, 5.0)  # seen over the wall, never reachable
    ctx = DecisionContext(Pose2D(0, 0, 0), "test", [inside], spec, free, reachable(free, start), explored, FENCE)
    assert OfflinePlanner(PlannerConfig()).propose(ctx) is None  # not a waypoint, and nothing else to do
    outside = Track(2, -4.0, 2.0)
    ctx.chain = [inside, outside]
    wp = OfflinePlanner(PlannerConfig()).propose(ctx)
    assert wp is not None and (wp.x, wp.y, wp.source) == (-4.0, 2.0, "chain")


def test_altitude_hold_drives_to_the_altitude_and_falls_back_to_depth_without_one() -> None:
    r = Rig(altitude=3.0, depth=1.0)
    ok, _reason, _ = r.x.start(MissionParams(600.0, 1.0, FENCE, altitude_m=1.4), r.t)
    assert ok
    out = r.step()
    assert r.x.executor.state is State.ARMING  # 3.0 m up: not yet at the mission altitude
    c = out.command
    assert c is not None and c.vz > 0 and math.isclose(c.vz, r.x.cfg.executor.vz_max)  # down, at the limit
    r.altitude = 1.5
    r.step()
    assert r.x.executor.state is State.EXPLORING  # within the tolerance
    out = r.step()
    assert out.command is not None and math.isclose(out.command.vz, 0.05)  # 0.1 m too high: down, gently
    r.altitude = 1.3
    out = r.step()
    assert out.command is not None and math.isclose(out.command.vz, -0.05)  # 0.1 m too low: up
    r.altitude = None  # the rangefinder lost the seabed: hold depth_m (at depth already: no vertical speed)
    out = r.step()
    assert out.command is not None and out.command.vz == 0.0


def test_a_track_outside_the_search_area_is_not_offered() -> None:
    spec = GridSpec.from_extent(-10, 10, -10, 10, 0.1)
    free = clearance(np.zeros(spec.shape, bool), spec.cell) > 0.35
    start = spec.cell_of(0.0, 0.0)
    assert start is not None
    explored = np.ones(spec.shape, bool)
    area = (-2.0, -8.0, 8.0, 8.0)  # the world's extent: nothing south of -2 m
    behind = Track(1, -5.8, -2.2)  # a false detection behind the start, outside the area
    ctx = DecisionContext(Pose2D(0, 0, 0), "test", [behind, Track(2, 4.0, 1.0)], spec, free,
                          reachable(free, start), explored, area)
    wp = OfflinePlanner(PlannerConfig()).propose(ctx)
    assert wp is not None and (wp.x, wp.y) == (4.0, 1.0)  # straight to the one inside, no wasted rejection


def test_a_vehicle_parked_beside_a_wall_recovers_to_open_water_and_plans_its_path_afresh() -> None:
    """S-2 with the truth front end sat 0.42 m from a structure (just outside MDDP's escape band) for two
    minutes: every arc towards the goal dipped under the hull radius. Parked for 3 s, the vehicle goes to the
    nearest cell a grid path would use, then plans its path from there."""
    from mission.planner import Waypoint

    r = Rig()
    r.start()
    x = r.x
    sp = x.maps.spec
    near = x.cfg.mddp.hull_radius_m + 0.1  # the wall's near face: clearance just outside the escape band
    a, b, _ = sp.index(near, -2.0)
    c, d, _ = sp.index(near + 0.2, 2.0)
    x.maps.structure[int(a) : int(c) + 1, int(b) : int(d) + 1] = 1.0  # a wall just ahead, across the way
    x.maps.explored[:] = 1.0
    x.waypoint, x.path = Waypoint(4.0, 0.0, "frontier"), None
    clr, _ = x.free_space()
    here = clr[sp.cell_of(0.0, 0.0)]
    hull = x.cfg.mddp.hull_radius_m
    assert hull < here < hull + 0.15  # outside the escape band, inside the path margin
    for _ in range(20):  # 2 s standing still is not yet parked
        r.step()
    assert x.recovery is None
    for _ in range(15):
        r.step()
    assert x.recovery is not None  # parked: a recovery cell
    cell = x.recovery[1]
    want = hull + x.cfg.planner.path_margin_m + sp.cell
    assert clr[sp.cell_of(*cell)] >= want and math.hypot(*cell) <= 1.5
    assert cell[0] < 0.2  # away from the wall, not through it
    out = r.step()  # facing the wall, the cell behind: a turn on the spot first, no motion into the wall
    assert out.command is not None and out.command.v == 0.0 and abs(out.command.w) > 0.1
    r.at = (0.0, 0.0, math.atan2(cell[1], cell[0]))  # facing it now: on along the line
    out = r.step()
    assert out.command is not None and out.command.v > 0.0
    r.at = (cell[0], cell[1], 0.0)  # the vehicle got there
    r.step()
    assert x.recovery is None and x.path is not None  # and planned the way to its waypoint from there
    assert math.hypot(x.path[0][0] - cell[0], x.path[0][1] - cell[1]) < 0.5
    assert x.waypoint is not None and (x.waypoint.x, x.waypoint.y) == (4.0, 0.0)


def test_a_bev_frame_is_fused_from_the_camera_not_the_vehicles_centre() -> None:
    # A structure 2 m ahead of the camera, the vehicle heading east: the obstacle is 2 m + the camera's mount
    # (bev_offset_m, 0.235 m) east of the vehicle's centre, not 2 m.
    for offset in ((0.235, 0.0), (0.0, 0.0)):
        x = Explorer(MissionConfig(maps=MapConfig(x_min_m=-10, x_max_m=10, y_min_m=-10, y_max_m=10,
                                                  bev_offset_m=offset)), inline=True)
        bev = blank_bev()
        rows, cols, ok = DEFAULT_GRID.cell_of(np.array([2.0]), np.array([0.0]))
        assert ok[0]
        bev["structure"][rows[0], cols[0]] = 1.0
        bev["observability"][:] = 1.0
        for t in (S, 2 * S):
            x.on_pose(t, Pose2D(1.0, 3.0, math.pi / 2, 1.0), (0.0, 0.0), t)
        x.on_bev(2 * S, bev, 2 * S)
        x.step(2 * S)
        assert x.maps.frames_fused == 1
        ix, iy = np.nonzero(x.maps.structure > 0.5)
        cx, cy = x.maps.spec.center(ix, iy)
        r = DEFAULT_GRID.cell_m  # the BEV cell's own size
        assert abs(float(cx.mean()) - 1.0) < r and abs(float(cy.mean()) - (3.0 + 2.0 + offset[0])) < r, (cx, cy)


def test_a_way_home_the_map_has_closed_is_flown_back_along_the_vehicles_own_trail() -> None:
    """L-1 with aquabev-nav: a row of low rocks 3 m from the start, below the flight depth but structure to the 2D
    map, was mapped after the vehicle had flown over it; the start was walled off and the vehicle spent the whole
    RETURNING timeout looking for a gap. With no way home on the map, the way the vehicle came is taken as free."""
    r = Rig()
    r.start()
    x = r.x
    sp = x.maps.spec
    for i in range(26):  # out along y = 0 to x = 5 m
        r.at = (0.2 * i, 0.0, 0.0)
        r.step()
    a, b, _ = sp.index(2.5, -10.0)
    c, d, _ = sp.index(3.5, 10.0)
    x.maps.structure[int(a) : int(c) + 1, int(b) : int(d) + 1] = 1.0  # a wall across the whole map, mapped now
    x.maps.explored[:] = 1.0
    x.flown[:] = 0
    x.head_home()  # without a trail: no way home at all
    assert x.path is None and x.home_by_trail
    x.home_by_trail = False
    for i in range(26):
        x.flown[sp.cell_of(0.2 * i, 0.0)] = 1
    x.head_home()
    assert x.home_by_trail and x.path is not None
    assert math.hypot(x.path[-1][0] - x.home[0], x.path[-1][1] - x.home[1]) < 0.2
    crossing = x.path[(x.path[:, 0] > 2.4) & (x.path[:, 0] < 3.6)]
    assert len(crossing) and np.abs(crossing[:, 1]).max() < 0.3  # through the wall only where the vehicle flew
    clr, _ = x.free_space()
    assert clr[sp.cell_of(3.0, 0.0)] > x.cfg.mddp.hull_half_width_m  # the hull fits where it flew
    assert clr[sp.cell_of(3.0, 2.0)] == 0.0  # the rest of the wall stands
    # beside the trail, beyond the hull's sweep, the wall stands too (a wider corridor, hull + margin + a cell,
    # cleared it, and on K-2 the oracle's vehicle hit such a structure on the way home)
    assert clr[sp.cell_of(3.0, 0.5)] == 0.0 and clr[sp.cell_of(3.0, -0.5)] == 0.0


def test_a_gap_the_vehicle_parked_at_is_planned_around_and_used_again_only_when_nothing_else_goes() -> None:
    """K-2 with aquabev-nav parked 24 times at one gap, and a way home on L-1 three times at another: the grid's
    inflation passed a gap no arc of MDDP could, and each plan afresh sent the vehicle back to it. Parked there,
    the stretch ahead becomes a choke: the next plan takes the other gap; with the other gap closed too, the
    choke is used again rather than no path at all."""
    from mission.planner import Waypoint

    r = Rig()
    r.start()
    x = r.x
    sp = x.maps.spec

    def wall(y0: float, y1: float) -> None:
        a, b, _ = sp.index(2.0, y0)
        c, d, _ = sp.index(2.4, y1)
        x.maps.structure[int(a) : int(c) + 1, int(b) : int(d) + 1] = 1.0

    wall(-10.0, -0.9)  # a wall across the way at x = 2 m, with a gap at |y| < 0.9 and another at 4 < y < 6
    wall(0.9, 4.0)
    wall(6.0, 10.0)
    x.maps.explored[:] = 1.0
    goal = (4.0, 0.0)
    x.waypoint = Waypoint(*goal, "frontier")
    r.at = (1.2, 0.0, 0.0)
    pose = Pose2D(1.2, 0.0, 0.0, 1.0)
    x._replan(pose, goal, False)
    assert x.path is not None and np.abs(x.path[:, 1]).max() < 1.0  # through the near gap
    for _ in range(40):  # the vehicle does not move: parked after 3 s
        r.step()
    assert x.chokes[sp.cell_of(2.2, 0.0)] and not x.chokes[sp.cell_of(2.2, 5.0)]
    assert not x.chokes[sp.cell_of(0.0, 0.0)]  # only the way ahead, not where the vehicle came from
    x._replan(pose, goal, False)
    crossing = x.path[(x.path[:, 0] > 1.9) & (x.path[:, 0] < 2.5)]
    assert len(crossing) and crossing[:, 1].min() > 3.9  # through the far gap now
    wall(4.0, 6.0)  # the far gap closes: through the choke again, not nowhere
    x._replan(pose, goal, False)
    crossing = x.path[(x.path[:, 0] > 1.9) & (x.path[:, 0] < 2.5)]
    assert len(crossing) and np.abs(crossing[:, 1]).max() < 1.0


def test_parked_on_the_way_home_the_vehicle_goes_home_the_way_it_came() -> None:
    """L-1 with aquabev-nav: on the way home the vehicle parked at the gap it had come out through (the map had
    narrowed it since) and then at the next one, and took 60–75 s for 5 m. Parked on the way home, it goes home
    along its own trail, which it flew at this depth."""
    r = Rig()
    ok, reason, _ = r.x.start(MissionParams(4.0, 1.0, FENCE), r.t)
    assert ok, reason
    x = r.x
    for i in range(26):  # out along y = 0 to x = 5 m
        r.at = (0.2 * i, 0.0, 0.0)
        r.step()
    while x.executor.state is not State.RETURNING:
        r.step()
    assert not x.home_by_trail
    for _ in range(20):  # standing still: not parked yet
        r.step()
    assert not x.home_by_trail
    for _ in range(20):
        r.step()
    assert x.home_by_trail and x.path is not None  # parked: home along the trail
    assert x.executor.state is State.RETURNING


def test_a_vehicle_inside_its_own_choke_still_finds_the_frontier() -> None:
    """L-1, process loop: parked, the vehicle drifted into the choke it had marked ahead of itself (0.2 to 1.2 m
    ahead, 0.45 m around), the decision's reachable space shrank to the few cells around it, and three empty
    decisions called the reef explored with two clusters unseen. The chokes give way before the reef is done."""
    r = Rig()
    r.start()
    x = r.x
    sp = x.maps.spec
    r.explore(-2, -2, 2, 2)
    c = sp.cell_of(0.0, 0.0)
    assert c is not None
    x.chokes[c[0] - 8 : c[0] + 9, c[1] - 8 : c[1] + 9] = True  # the vehicle stands in a choke 0.8 m across
    x.waypoint = None
    x.request_decision("test", r.t)
    assert x.waypoint is not None and x.waypoint.source == "frontier" and not x.exploration_done
    assert not x.chokes.any() and x.empty_decisions == 0


def test_the_clearance_is_reused_while_the_obstacles_stay_and_redone_when_they_change() -> None:
    from mission.grid import clearance

    rig = Rig()
    x = rig.x
    x.maps.structure[60:64, 120:124] = 1.0  # a structure on the map
    clr1, free1 = x.free_space()
    reused = x.clearance_reused
    clr2, free2 = x.free_space()  # nothing changed: the same array, not a new transform
    assert x.clearance_reused == reused + 1 and clr2 is clr1 and np.array_equal(free1, free2)
    assert not clr1.flags.writeable  # shared between the steps that reuse it
    x.maps.structure[100:104, 80:84] = 1.0  # another one: the clearance is redone, and right
    clr3, _ = x.free_space()
    assert x.clearance_reused == reused + 1 and clr3 is not clr1
    assert np.array_equal(clr3, clearance(x.maps.obstacles(), x.maps.spec.cell))
    assert clr3[101, 81] == 0.0 and clr1[101, 81] > 1.0
