"""The `[mission]` profile table: world maps, targets, planner, verifier, MDDP and executor settings.

Every field is read by something in `mission/`; `__post_init__` checks name their own field so the
profile loader can point at the exact key (`mission.maps.cell_m: ...`).
"""

from __future__ import annotations

from typing import ClassVar, Literal

import msgspec

from bus.limits import Range, check_ranges, finite_points

EXTENT_BOUND_M = 1000.0  # map extents and mission areas stay within this of the origin (world frame)


class _S(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    pass


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name}: expected a positive number, found {value}")


class MapConfig(_S):
    cell_m: float = 0.1  # world cell size
    x_min_m: float = -20.0  # world extent (NED, origin where the mission starts)
    x_max_m: float = 20.0
    y_min_m: float = -20.0
    y_max_m: float = 20.0
    fusion: Literal["max", "mean", "evidence"] = "max"
    # evidence fusion (structure; mission/maps.py WorldMaps._evidence): each observation adds its log-odds times
    # its observability and a range weight (1 up to evidence_near_m from the camera, falling linearly to
    # evidence_far_weight at the BEV's far edge); evidence against structure counts evidence_free_weight as much;
    # the sum is held within ±evidence_clamp. Within evidence_hold_m of the camera a cell held as structure
    # (log-odds above zero) takes no evidence against it, so only views from farther off open it. Off (0) by
    # default: at 2 m it walled the vehicle in on S-2 (docs/mission.md), and the collision it was for was the
    # hull radius's
    evidence_hold_m: float = 0.0
    evidence_near_m: float = 4.0
    evidence_far_weight: float = 0.3
    evidence_free_weight: float = 0.5
    evidence_clamp: float = 3.0
    observed_threshold: float = 0.5  # a BEV cell counts as observed above this observability
    obstacle_threshold: float = 0.5  # structure (or sonar) above this is an obstacle
    explored_threshold: float = 0.5  # explored map above this is explored space
    pose_max_gap_s: float = 0.25  # interpolate a pose only between samples at most this far apart
    pose_history_s: float = 10.0
    sonar_height_band_m: float = 0.6  # keep sonar points within ±band of the vehicle's depth
    sonar_decay_s: float = 5.0  # time constant of the sonar obstacle layer
    sonar_offset_m: tuple[float, float] = (0.2, 0.0)  # sonar origin in base_link (forward, right)
    # The BEV grid's origin in base_link (forward, right): the camera, where perception/bev is drawn from
    # (bus/bev_grid.py; the simulator's labels and the tf `bev` frame). The BlueROV2 Heavy's camera, as the
    # simulator mounts it, is 0.235 m ahead of the vehicle's centre; fusing at the centre put every structure
    # and target that much closer to the vehicle than it is.
    bev_offset_m: tuple[float, float] = (0.235, 0.0)
    publish_hz: float = 1.0
    save_period_s: float = 10.0
    state_dir: str = "runs/mission"  # maps and mission record for a restart; relative to the cwd

    # Physical ranges checked at load (a cell of 1 cm to 5 m; NaN, inf, 1e200 or 1e-200 are refused
    # before the cell count is computed from them).
    RANGES: ClassVar[dict[str, Range]] = {
        "x_min_m": (-EXTENT_BOUND_M, EXTENT_BOUND_M, False, "m"),
        "x_max_m": (-EXTENT_BOUND_M, EXTENT_BOUND_M, False, "m"),
        "y_min_m": (-EXTENT_BOUND_M, EXTENT_BOUND_M, False, "m"),
        "y_max_m": (-EXTENT_BOUND_M, EXTENT_BOUND_M, False, "m"),
        "observed_threshold": (0.0, 1.0, False, ""),
        "obstacle_threshold": (0.0, 1.0, False, ""),
        "explored_threshold": (0.0, 1.0, False, ""),
        "evidence_hold_m": (0.0, 50.0, False, "m"),
        "evidence_near_m": (0.0, 50.0, False, "m"),
        "evidence_far_weight": (0.0, 1.0, True, ""),
        "evidence_free_weight": (0.0, 1.0, True, ""),
        "evidence_clamp": (0.1, 20.0, False, ""),
        "pose_max_gap_s": (0.0, 10.0, True, "s"),
        "pose_history_s": (0.0, 3600.0, True, "s"),
        "sonar_height_band_m": (0.0, 50.0, False, "m"),
        "sonar_decay_s": (0.0, 3600.0, True, "s"),
        "save_period_s": (0.0, 3600.0, True, "s"),
    }

    def __post_init__(self) -> None:
        _positive("cell_m", self.cell_m)
        check_ranges(self, {"cell_m": (0.01, 5.0, False, "m")})
        finite_points("sonar_offset_m", [self.sonar_offset_m], 5.0)
        finite_points("bev_offset_m", [self.bev_offset_m], 5.0)
        check_ranges(self, self.RANGES)
        if self.x_max_m <= self.x_min_m or self.y_max_m <= self.y_min_m:
            raise ValueError("x_max_m: the map extent must have x_max_m > x_min_m and y_max_m > y_min_m")
        cells = (self.x_max_m - self.x_min_m) * (self.y_max_m - self.y_min_m) / self.cell_m**2
        if cells > 4e7:
            raise ValueError(f"cell_m: the map would have {cells:.0f} cells; at most 4e7")
        if not 0 < self.publish_hz <= 10:
            raise ValueError(f"publish_hz: expected 0 < publish_hz <= 10, found {self.publish_hz}")
        _positive("sonar_decay_s", self.sonar_decay_s)


class TargetConfig(_S):
    threshold: float = 0.5  # target map cells above this form clusters
    min_cells: int = 3  # smaller clusters are noise
    smoothing: float = 0.3  # exponential smoothing weight of a new centroid
    gate_m: float = 1.0  # a centroid within this of a track updates it
    max_missed: int = 5  # updates without a cluster before a track is dropped (uncovered ones only)
    capture_radius_m: float = 5.0  # a track seen this close counts as covered

    def __post_init__(self) -> None:
        if not 0 < self.smoothing <= 1:
            raise ValueError(f"smoothing: expected 0 < smoothing <= 1, found {self.smoothing}")
        _positive("gate_m", self.gate_m)
        _positive("capture_radius_m", self.capture_radius_m)


class OpenAIConfig(_S):
    base_url: str = ""  # empty: $OPENAI_BASE_URL, else https://api.openai.com/v1
    model: str = ""  # empty: $OPENAI_MODEL, else gpt-4o-mini
    api_key_env: str = "OPENAI_API_KEY"  # the key itself never lives in a profile
    timeout_s: float = 20.0
    retries: int = 2
    max_tokens: int = 400
    temperature: float = 0.0


class PlannerConfig(_S):
    backend: Literal["offline", "openai"] = "offline"
    openai: OpenAIConfig = msgspec.field(default_factory=OpenAIConfig)
    arrival_radius_m: float = 0.5
    stuck_window_s: float = 15.0  # no progress of stuck_progress_m within this window: a decision point
    stuck_progress_m: float = 0.3
    max_empty_decisions: int = 3  # decisions in a row with no acceptable waypoint (a scan between) end exploring
    scan_s: float = 12.0  # the look-around after an empty decision: turning on the spot this long
    scan_rate_rad_s: float = 0.5
    local_failure_ticks: int = 5  # consecutive local-planner failures before that is a decision point
    min_frontier_m: float = 1.0  # frontiers closer than this to the vehicle are not worth a decision
    gain_radius_m: float = 3.0  # a frontier's information gain: unexplored cells within this radius
    min_gain_fraction: float = 0.1  # less unexplored than this share of that disc: a pocket, not a frontier
    frontier_cost_offset_m: float = 3.0  # added to a frontier's path length in its score (gain per metre)
    path_margin_m: float = 0.15  # grid paths and waypoints keep this much more than the hull radius from obstacles
    approach_m: float = 0.8  # a centroid in blocked space is approached at the nearest reachable cell this close
    image_px: int = 512  # longest side of the rendered map image

    def __post_init__(self) -> None:
        for name in (
            "arrival_radius_m",
            "stuck_window_s",
            "scan_s",
            "max_empty_decisions",
            "local_failure_ticks",
            "gain_radius_m",
        ):
            _positive(name, getattr(self, name))


class VerifierConfig(_S):
    turn_back_deg: float = 120.0
    off_trend_deg: float = 75.0
    off_trend_m: float = 2.0
    max_retries: int = 3
    geofence: tuple[float, float, float, float] = (-15.0, -15.0, 15.0, 15.0)  # x_min, y_min, x_max, y_max

    def __post_init__(self) -> None:
        finite_points("geofence", [self.geofence], EXTENT_BOUND_M)
        x0, y0, x1, y1 = self.geofence
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"geofence: expected [x_min, y_min, x_max, y_max], found {list(self.geofence)}")


class MddpConfig(_S):
    rate_hz: float = 10.0
    v_max: float = 0.5
    v_min: float = 0.0
    w_max: float = 0.6
    a_max: float = 0.4  # m/s²
    alpha_max: float = 1.0  # rad/s²
    window_s: float = 0.5  # the dynamic window reaches a_max·window_s around the current speed
    n_v: int = 9
    n_w: int = 15
    steps: int = 20
    dt_first_s: float = 0.012
    dt_last_s: float = 0.17
    # The hull's circumscribed radius plus a margin: the simulator's and the real BlueROV2 Heavy's hull is 457 ×
    # 575 mm, 0.368 m from centre to corner, which a vehicle turning in place beside a structure sweeps (0.35,
    # the half-width plus margin, let the corners touch structures mapped 0.40-0.44 m off: L-1, aquabev-nav).
    # Clearances between 0.1 m cell centres come in steps (0.36, 0.40, 0.41, ...): 0.39 keeps 0.40 m and more
    hull_radius_m: float = 0.39
    # The hull's half-width (575 mm wide): what the vehicle's own flight proves free either side of its track;
    # the way home along the trail takes that much (rounded to cells) as free whatever the map holds
    hull_half_width_m: float = 0.29
    clearance_m: float = 1.0  # obstacle cost is zero beyond this clearance
    lambda_: float = msgspec.field(default=1.0, name="lambda")
    w_obstacle: float = 1.0
    w_goal: float = 2.0
    w_path: float = 1.0
    w_orientation: float = 0.5
    w_speed: float = 0.3

    # Physical ranges (a BlueROV2 Heavy: about 1.5 m/s, a turn of π rad/s at most), checked at load.
    RANGES: ClassVar[dict[str, Range]] = {
        "rate_hz": (0.0, 100.0, True, "Hz"),
        "v_max": (0.0, 1.5, True, "m/s"),
        "v_min": (-1.5, 1.5, False, "m/s"),
        "w_max": (0.0, 3.2, True, "rad/s"),
        "a_max": (0.0, 10.0, True, "m/s²"),
        "alpha_max": (0.0, 20.0, True, "rad/s²"),
        "window_s": (0.0, 10.0, True, "s"),
        "dt_first_s": (0.0, 10.0, True, "s"),
        "dt_last_s": (0.0, 10.0, True, "s"),
        "hull_radius_m": (0.0, 5.0, True, "m"),
        "hull_half_width_m": (0.0, 5.0, True, "m"),
        "clearance_m": (0.0, 50.0, False, "m"),
    }

    def __post_init__(self) -> None:
        _positive("v_max", self.v_max)
        _positive("w_max", self.w_max)
        _positive("lambda", self.lambda_)
        check_ranges(self, self.RANGES)
        if self.steps < 2 or self.n_v < 2 or self.n_w < 2:
            raise ValueError("steps: steps, n_v and n_w must be at least 2")


class ExecutorConfig(_S):
    depth_tolerance_m: float = 0.2
    surface_depth_m: float = 0.3
    arming_timeout_s: float = 60.0
    arm_retry_s: float = 5.0
    returning_timeout_s: float = 180.0
    surfacing_timeout_s: float = 60.0
    paused_timeout_s: float = 600.0
    link_timeout_s: float = 3.0  # vehicle/state older than this: no vehicle link
    pose_timeout_s: float = 1.0
    perception_timeout_s: float = 3.0
    depth_gain: float = 0.5  # vertical velocity per metre of depth error
    vz_max: float = 0.3
    setpoint_valid_s: float = 0.5
    sonar_collision_m: float = 0.3  # a sonar return closer than this is a proximity (collision) event

    # Physical ranges, checked at load: timeouts that still mean something, speeds a BlueROV2 Heavy makes.
    RANGES: ClassVar[dict[str, Range]] = {
        "depth_tolerance_m": (0.0, 5.0, True, "m"),
        "surface_depth_m": (0.0, 5.0, False, "m"),
        "arming_timeout_s": (0.0, 600.0, True, "s"),
        "arm_retry_s": (0.0, 600.0, True, "s"),
        "returning_timeout_s": (0.0, 3600.0, True, "s"),
        "surfacing_timeout_s": (0.0, 600.0, True, "s"),
        "paused_timeout_s": (0.0, 7200.0, True, "s"),
        "link_timeout_s": (0.0, 60.0, True, "s"),
        "pose_timeout_s": (0.0, 60.0, True, "s"),
        "perception_timeout_s": (0.0, 60.0, True, "s"),
        "depth_gain": (0.0, 10.0, True, "1/s"),
        "vz_max": (0.0, 1.5, True, "m/s"),
        "setpoint_valid_s": (0.0, 10.0, True, "s"),
        "sonar_collision_m": (0.0, 15.0, False, "m"),
    }

    def __post_init__(self) -> None:
        check_ranges(self, self.RANGES)


class MissionConfig(_S):
    # The defaults of mission/cmd/start's optional parameters (the dry run overrides time_limit_s).
    time_limit_s: float = 900.0  # mission time limit: exploring ends, the vehicle returns
    depth_m: float = 1.0  # mission depth (down positive)
    # > 0: hold this height above the seabed instead (the vehicle's downward rangefinder, vehicle/state
    # altitude_m), falling back to depth_m while no altitude is reported. 0: hold depth_m.
    altitude_m: float = 0.0
    # Synchronous mode ([sim].sync_nodes names "mission"): the control step runs once per perception/bev
    # (or skipped frame), right after it is fused, decisions run inline, and each frame is answered on sim/sync.
    sync: bool = False
    # A vehicle service that went away mid-mission (its liveliness token dropped, or a new process whose link to
    # the autopilot is not up yet) is waited for this long, sending no setpoints (the autopilot holds on its own
    # setpoint timeout), before the lost link counts as lost and the mission aborts. 0: abort at once.
    vehicle_restart_grace_s: float = 2.0
    # This service restarted mid-mission (its maps and record reloaded from maps.state_dir): "pause" waits PAUSED
    # for the operator; "resume" continues exploring once the vehicle's link and pose are fresh (within
    # vehicle_restart_grace_s, else it stays PAUSED).
    on_restart: Literal["resume", "pause"] = "pause"
    maps: MapConfig = msgspec.field(default_factory=MapConfig)
    targets: TargetConfig = msgspec.field(default_factory=TargetConfig)
    planner: PlannerConfig = msgspec.field(default_factory=PlannerConfig)
    verifier: VerifierConfig = msgspec.field(default_factory=VerifierConfig)
    mddp: MddpConfig = msgspec.field(default_factory=MddpConfig)
    executor: ExecutorConfig = msgspec.field(default_factory=ExecutorConfig)

    # Physical ranges, checked at load: a day's mission at most, the vehicle's rated 300 m depth.
    RANGES: ClassVar[dict[str, Range]] = {
        "time_limit_s": (0.0, 86400.0, True, "s"),
        "depth_m": (0.0, 300.0, False, "m"),
        "altitude_m": (0.0, 100.0, False, "m"),
        "vehicle_restart_grace_s": (0.0, 60.0, False, "s"),
    }

    def __post_init__(self) -> None:
        _positive("time_limit_s", self.time_limit_s)
        if self.depth_m < 0:
            raise ValueError(f"depth_m: expected a depth >= 0 (down positive), found {self.depth_m}")
        check_ranges(self, self.RANGES)
