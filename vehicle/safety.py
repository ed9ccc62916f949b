"""The safety core (pure): setpoint clamping, stale-setpoint and silent-mission hold, the link-loss
policy (hold, then surface, then disarm) and the operator's commands. No clock: time comes in as `now_ns`.

Clamping: a position target is moved into the geofence polygon and depth band, and pulled to at most
`max_speed_h · lookahead` (and `max_speed_v · lookahead`) from the current position (a carrot), so
ArduSub's own position controller cannot exceed the speed limits by much. A velocity target is limited
in speed and may not aim out of the fence within `velocity_lookahead_s`. In a fence that is not convex
both are also pulled back to where the straight line from the vehicle first leaves the fence. Anything
non-finite is dropped.
Without a valid pose only position targets pass (the fence cannot be enforced on a velocity).
What goes on the wire is always a position target (`position_target`): a velocity becomes a short carrot
ahead of the vehicle, a yaw rate a heading just ahead, because ArduSub holds a position target when the
stream stops and keeps flying a velocity target for 3 s (docs/vehicle.md, docs/hardening.md).

States: IDLE (no mission in control), ACTIVE (streaming the mission's setpoints), HOLD, SURFACE, DISARM.
HOLD from a silent mission or a lost link clears when both recover; operator HOLD, SURFACE and DISARM
latch until `release` or `arm`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from bus.messages import NavState, Setpoint
from vehicle.config import SafetyConfig
from vehicle.link import WireSetpoint

Vec3 = tuple[float, float, float]
IDLE, ACTIVE, HOLD, SURFACE, DISARM = "IDLE", "ACTIVE", "HOLD", "SURFACE", "DISARM"


MAX_COORD_M = 1e6
MAX_UPDATE_S = 0.5  # a longer gap between two mission setpoints is a pause, not the stream's rate


def _finite(v: tuple[float, ...] | None) -> bool:
    return v is not None and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)


def point_in_polygon(n: float, e: float, poly: list[tuple[float, float]]) -> bool:
    inside = False
    j = len(poly) - 1
    for i in range(len(poly)):
        (ni, ei), (nj, ej) = poly[i], poly[j]
        if (ei > e) != (ej > e) and n < (nj - ni) * (e - ei) / (ej - ei) + ni:
            inside = not inside
        j = i
    return inside


def _nearest_on_segment(
    n: float, e: float, a: tuple[float, float], b: tuple[float, float]
) -> tuple[float, float]:
    dn, de = b[0] - a[0], b[1] - a[1]
    L = dn * dn + de * de
    t = 0.0 if L == 0 else max(0.0, min(1.0, ((n - a[0]) * dn + (e - a[1]) * de) / L))
    return a[0] + t * dn, a[1] + t * de


def distance_outside(n: float, e: float, poly: list[tuple[float, float]]) -> float:
    """0 inside the polygon, else the distance to it."""
    if point_in_polygon(n, e, poly):
        return 0.0
    return min(math.dist((n, e), _nearest_on_segment(n, e, poly[i - 1], poly[i])) for i in range(len(poly)))


def clamp_horizontal(n: float, e: float, poly: list[tuple[float, float]]) -> tuple[float, float]:
    if point_in_polygon(n, e, poly):
        return n, e
    best = min(
        (_nearest_on_segment(n, e, poly[i - 1], poly[i]) for i in range(len(poly))),
        key=lambda q: math.hypot(q[0] - n, q[1] - e),
    )
    return best


def _crossings(a: tuple[float, float], b: tuple[float, float], poly: list[tuple[float, float]]) -> list[float]:
    """Where along a→b (0..1) the segment crosses an edge of the polygon."""
    out = []
    dn, de = b[0] - a[0], b[1] - a[1]
    for i in range(len(poly)):
        p, q = poly[i - 1], poly[i]
        en, ee = q[0] - p[0], q[1] - p[1]
        den = dn * ee - de * en
        if den == 0:
            continue  # parallel: a touching run along an edge is caught by the next edge's crossing
        t = ((p[0] - a[0]) * ee - (p[1] - a[1]) * en) / den
        u = ((p[0] - a[0]) * de - (p[1] - a[1]) * dn) / den
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
            out.append(t)
    return sorted(out)


def inside_path(here: Vec3, aim: Vec3, poly: list[tuple[float, float]]) -> Vec3:
    """`aim` (already inside the fence), pulled back along the straight line from `here` to where that line
    first leaves the fence: in a fence that is not convex (a U, an L) a target inside the fence can still lie
    across a notch, and the vehicle flies the straight line. A vehicle outside the fence is not held back
    (its way in is the clamp's)."""
    a, b = (here[0], here[1]), (aim[0], aim[1])
    if not point_in_polygon(a[0], a[1], poly) or math.dist(a, b) < 1e-9:
        return aim
    length = math.dist(a, b)
    for t in _crossings(a, b, poly):
        if t * length < 1e-6:
            continue  # `here` on the boundary, going in
        back = max(0.0, t - SAFETY_MARGIN_M / length)
        return (a[0] + back * (b[0] - a[0]), a[1] + back * (b[1] - a[1]), aim[2])  # the depth band is the clamp's
    return aim


SAFETY_MARGIN_M = 0.02  # a target pulled back to the fence stops this short of it


def clamp_position(p: Vec3, cfg: SafetyConfig, poly: list[tuple[float, float]]) -> Vec3:
    n, e = clamp_horizontal(p[0], p[1], poly)
    return n, e, min(max(p[2], cfg.depth_min_m), cfg.depth_max_m)


def clamp_velocity(v: Vec3, here: Vec3, cfg: SafetyConfig, poly: list[tuple[float, float]]) -> Vec3:
    T = cfg.velocity_lookahead_s
    aim = clamp_position((here[0] + v[0] * T, here[1] + v[1] * T, here[2] + v[2] * T), cfg, poly)
    aim = inside_path(here, aim, poly)
    vn, ve, vd = ((aim[0] - here[0]) / T, (aim[1] - here[1]) / T, (aim[2] - here[2]) / T)
    h = math.hypot(vn, ve)
    if h > cfg.max_speed_h_m_s:
        vn, ve = vn * cfg.max_speed_h_m_s / h, ve * cfg.max_speed_h_m_s / h
    vd = max(-cfg.max_speed_v_m_s, min(cfg.max_speed_v_m_s, vd))
    return vn, ve, vd


def clamp_setpoint(
    sp: Setpoint, here: Vec3 | None, cfg: SafetyConfig, poly: list[tuple[float, float]], now_ns: int = 0
) -> WireSetpoint | None:
    """The setpoint as it may go on the wire, or None if nothing safe remains of it."""
    pos = sp.position if _finite(sp.position) else None
    vel = sp.velocity if _finite(sp.velocity) else None
    yaw = sp.yaw if sp.yaw is not None and math.isfinite(sp.yaw) else None
    rate = sp.yaw_rate if sp.yaw_rate is not None and math.isfinite(sp.yaw_rate) else None
    if here is not None and not (_finite(here) and max(abs(v) for v in here) < MAX_COORD_M):
        here = None  # a pose that is not finite or absurdly far is no pose
    if rate is not None:
        rate = max(-cfg.max_yaw_rate_rad_s, min(cfg.max_yaw_rate_rad_s, rate))
    if yaw is not None:
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    if pos is not None:
        target = clamp_position(pos, cfg, poly)  # type: ignore[arg-type]
        if here is not None:
            target = _carrot(here, target, cfg, poly)
        return WireSetpoint(position=target, yaw=yaw, stamp_ns=now_ns)
    if vel is not None and here is not None:
        v = clamp_velocity(vel, here, cfg, poly)  # type: ignore[arg-type]
        return WireSetpoint(velocity=v, yaw=None if rate is not None else yaw, yaw_rate=rate, stamp_ns=now_ns)
    return None


def position_target(
    wire: WireSetpoint,
    here: Vec3,
    yaw_now: float | None,
    cfg: SafetyConfig,
    poly: list[tuple[float, float]],
    update_s: float = 0.0,
) -> WireSetpoint:
    """A clamped velocity setpoint as the position (and heading) target that flies it: a carrot
    `v · (carrot_lead_s + update_s / 2)` ahead of the vehicle (depth: `carrot_lead_v_s`), and a yaw rate as
    a heading `yaw_lead_s` ahead. The autopilot's position loop turns the carrot back into the velocity
    (1 / carrot_lead_s is its gain; half the interval between two carrots makes up for the vehicle catching
    up with each one). Unlike a velocity target, which ArduSub keeps flying for 3 s when the stream stops
    (GUIDED_VEL_TIMEOUT), a position target is held where it is: when the link is cut the vehicle stops
    within a carrot's distance of where it was. Position targets pass unchanged."""
    if wire.velocity is None:
        return wire
    v = wire.velocity
    T = cfg.carrot_lead_s + max(0.0, update_s) / 2
    aim = (here[0] + v[0] * T, here[1] + v[1] * T, here[2] + v[2] * cfg.carrot_lead_v_s)
    aim = inside_path(here, clamp_position(aim, cfg, poly), poly)
    yaw = wire.yaw
    if wire.yaw_rate is not None and yaw_now is not None and math.isfinite(yaw_now):
        yaw = (yaw_now + wire.yaw_rate * cfg.yaw_lead_s + math.pi) % (2 * math.pi) - math.pi
    elif yaw is None and yaw_now is not None and math.isfinite(yaw_now):
        yaw = (yaw_now + math.pi) % (2 * math.pi) - math.pi  # hold the heading (no yaw rate without a timeout)
    return WireSetpoint(position=aim, yaw=yaw, stamp_ns=wire.stamp_ns)


def _carrot(here: Vec3, target: Vec3, cfg: SafetyConfig, poly: list[tuple[float, float]]) -> Vec3:
    T = cfg.velocity_lookahead_s
    dn, de, dd = target[0] - here[0], target[1] - here[1], target[2] - here[2]
    h = math.hypot(dn, de)
    lim_h, lim_v = cfg.max_speed_h_m_s * T, cfg.max_speed_v_m_s * T
    if h > lim_h:
        dn, de = dn * lim_h / h, de * lim_h / h
    dd = max(-lim_v, min(lim_v, dd))
    return inside_path(here, clamp_position((here[0] + dn, here[1] + de, here[2] + dd), cfg, poly), poly)


@dataclass
class Decision:
    state: str
    reason: str
    setpoint: WireSetpoint | None = None  # what the link streams in GUIDED
    command_velocity: Vec3 | None = None  # the clamped velocity the setpoint flies (the EKF's command prior)
    request_mode: str | None = None  # a mode the vehicle should be in (reconciled by the service)
    request_disarm: bool = False
    transitions: list[tuple[str, str, str]] = field(default_factory=list)  # (from, to, reason)


class SafetyCore:
    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self.poly = cfg.polygon()
        self.state = IDLE
        self.reason = ""
        self.latched = False
        self.latest: Setpoint | None = None
        self.latest_rx_ns = 0
        self.update_s = 0.0  # the mission's setpoint interval (a running mean, at most MAX_UPDATE_S)
        self.trouble_since_ns: int | None = None
        self.hold_point: tuple[Vec3, float] | None = None
        self.rejected = 0
        self.auto = False  # the current HOLD/SURFACE/DISARM came from the ladder, not the operator
        self._transitions: list[tuple[str, str, str]] = []

    # --- inputs --------------------------------------------------------------------------------------
    def on_setpoint(self, sp: Setpoint, now_ns: int) -> bool:
        """Take a mission setpoint; False if it was rejected (stale on arrival or nothing finite in it)."""
        if sp.valid_until_ns < now_ns or not (_finite(sp.position) or _finite(sp.velocity)):
            self.rejected += 1
            return False
        if self.latest is not None and now_ns > self.latest_rx_ns:
            dt = min((now_ns - self.latest_rx_ns) / 1e9, MAX_UPDATE_S)
            self.update_s = dt if self.update_s == 0.0 else 0.8 * self.update_s + 0.2 * dt
        self.latest, self.latest_rx_ns = sp, now_ns
        return True

    def command(self, name: str, now_ns: int, pose: NavState | None) -> str:
        """Operator commands: hold, surface, disarm latch; release and arm unlatch."""
        self.auto = False
        if name == "hold":
            self._go(HOLD, "operator hold", pose)
            self.latched = True
        elif name == "surface":
            self._go(SURFACE, "operator surface", pose)
            self.latched = True
        elif name == "disarm":
            self._go(DISARM, "operator disarm", pose)
            self.latched = True
        elif name in ("release", "arm"):
            self.latched = False
            self.trouble_since_ns = None
            self.latest = None  # only setpoints sent after the release count
            self._go(IDLE, f"operator {name}", pose)
        else:
            raise ValueError(f"unknown safety command {name!r}")
        return self.state

    # --- the decision ----------------------------------------------------------------------------------
    def _go(self, state: str, reason: str, pose: NavState | None) -> None:
        if state == self.state and reason == self.reason:
            return
        if state == HOLD and self.state != HOLD:
            here = _pose_position(pose)
            self.hold_point = (clamp_position(here, self.cfg, self.poly), pose.yaw) if here and pose else None
        self._transitions.append((self.state, state, reason))
        self.state, self.reason = state, reason

    def _fresh(self, now_ns: int) -> bool:
        sp = self.latest
        return (
            sp is not None
            and sp.valid_until_ns >= now_ns
            and now_ns - self.latest_rx_ns <= self.cfg.setpoint_timeout_s * 1e9
        )

    def tick(self, now_ns: int, link_up: bool, armed: bool, pose: NavState | None) -> Decision:
        fresh = self._fresh(now_ns)
        mission_silent = self.latest is not None and not fresh  # a mission was in control and went quiet
        trouble = ""
        if not link_up and armed:
            trouble = "link lost"
        elif mission_silent and (self.state == ACTIVE or (self.auto and self.state in (HOLD, SURFACE))):
            trouble = "setpoint stale or mission silent"
        if trouble:
            self.auto = self.auto or self.state in (IDLE, ACTIVE) or not self.latched
            if self.trouble_since_ns is None:
                self.trouble_since_ns = now_ns
            dt = (now_ns - self.trouble_since_ns) / 1e9
            if dt >= self.cfg.disarm_after_s:
                self._go(DISARM, trouble, pose)
                self.latched = True
            elif dt >= self.cfg.surface_after_s and self.state != DISARM:
                self._go(SURFACE, trouble, pose)
                self.latched = True
            elif not self.latched:
                self._go(HOLD, trouble, pose)
        else:
            self.trouble_since_ns = None
            if not self.latched:
                if fresh:
                    self._go(ACTIVE, "following setpoints", pose)
                elif self.state == HOLD:
                    self._go(IDLE, "recovered", pose)
        out = Decision(self.state, self.reason, transitions=self._transitions)
        self._transitions = []
        here = _pose_position(pose)
        if self.state == ACTIVE and self.latest is not None:
            out.setpoint = clamp_setpoint(self.latest, here, self.cfg, self.poly, now_ns)
            out.request_mode = "GUIDED"  # setpoints reach the thrusters only in GUIDED (back from a depth hold)
            if out.setpoint is None:
                self.rejected += 1
            elif out.setpoint.velocity is not None and here is not None:
                out.command_velocity = out.setpoint.velocity
                yaw_now = pose.yaw if pose is not None else None
                out.setpoint = position_target(out.setpoint, here, yaw_now, self.cfg, self.poly, self.update_s)
        elif self.state == HOLD:
            if self.hold_point is not None:
                p, yaw = self.hold_point
                out.setpoint = WireSetpoint(position=p, yaw=yaw, stamp_ns=now_ns)
                out.request_mode = "GUIDED"
            else:
                out.request_mode = "ALT_HOLD"  # no pose to hold a position on: hold depth
        elif self.state == SURFACE:
            out.request_mode = "SURFACE"
        elif self.state == DISARM:
            out.request_disarm = True
        return out


def _pose_position(pose: NavState | None) -> Vec3 | None:
    if pose is None or not pose.valid or not _finite(pose.position):
        return None
    return pose.position
