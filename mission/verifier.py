"""The geometric verifier, and `decide()`: ask the planner, check its waypoint, ask again on rejection.

A waypoint is rejected when it leaves the geofence, lies in an obstacle or in space the vehicle cannot
reach, turns back (its bearing is more than `turn_back_deg` from both the heading and the chain's
trend), or deviates from the trend (more than `off_trend_deg` off it and more than `off_trend_m` from
the trend line). The trend is the direction from the vehicle to the next uncovered centroid of the
chain that the planner may still go for (approachable, not already reached or rejected); without one,
only the geometric checks apply. Each rejection is a deviation, sends corrective feedback to the
planner and asks again, at most `max_retries` times. Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mission.config import VerifierConfig
from mission.planner import DecisionContext, Planner, Waypoint, approach


@dataclass
class Verdict:
    ok: bool
    check: str = ""  # geofence | obstacle | unreachable | turn_back | off_trend
    feedback: str = ""


def _angle(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def chain_trend(ctx: DecisionContext) -> float | None:
    """Bearing to the next uncovered track the planner may still go for: approachable, and not one already
    reached or just rejected. None when there is none (then only the geometric checks apply)."""
    done = ctx.visited + ctx.rejected
    nxt = next(
        (
            t
            for t in ctx.chain
            if not t.covered
            and ctx.inside(t.x, t.y)
            and not any(math.hypot(t.x - a, t.y - b) < 1.0 for a, b in done)
            and approach(ctx, t.x, t.y, ctx.approach_m) is not None
        ),
        None,
    )
    if nxt is None or math.hypot(nxt.x - ctx.pose.x, nxt.y - ctx.pose.y) < 1e-6:
        return None
    return math.atan2(nxt.y - ctx.pose.y, nxt.x - ctx.pose.x)


class Verifier:
    def __init__(self, cfg: VerifierConfig):
        self.cfg = cfg
        self.deviations = 0

    def check(self, wp: Waypoint, ctx: DecisionContext) -> Verdict:
        c = self.cfg
        x0, y0, x1, y1 = ctx.geofence
        at = f"({wp.x:.2f}, {wp.y:.2f})"
        if not (x0 <= wp.x <= x1 and y0 <= wp.y <= y1):
            return Verdict(False, "geofence", f"{at} is outside the geofence x {x0}..{x1}, y {y0}..{y1}.")
        cell = ctx.spec.cell_of(wp.x, wp.y)
        if cell is None:
            return Verdict(False, "geofence", f"{at} is outside the map.")
        if not ctx.free[cell]:
            return Verdict(False, "obstacle", f"{at} lies in or too close to an obstacle; pick free space.")
        if not ctx.reach[cell]:
            return Verdict(False, "unreachable", f"{at} cannot be reached from the vehicle; pick connected space.")
        dist = math.hypot(wp.x - ctx.pose.x, wp.y - ctx.pose.y)
        trend = chain_trend(ctx)
        if dist < 1e-6 or trend is None:
            return Verdict(True)
        bearing = math.atan2(wp.y - ctx.pose.y, wp.x - ctx.pose.x)
        tb = math.radians(c.turn_back_deg)
        if _angle(bearing, ctx.pose.yaw) > tb and _angle(bearing, trend) > tb:
            return Verdict(
                False,
                "turn_back",
                f"{at} turns back against the heading and the chain's trend"
                f" (bearing {math.degrees(bearing):.0f} deg, trend {math.degrees(trend):.0f} deg).",
            )
        off = _angle(bearing, trend)
        lateral = dist * math.sin(min(off, math.pi / 2)) if off <= math.pi / 2 else dist
        if off > math.radians(c.off_trend_deg) and lateral > c.off_trend_m:
            return Verdict(
                False,
                "off_trend",
                f"{at} deviates {math.degrees(off):.0f} deg from the chain's trend"
                f" ({math.degrees(trend):.0f} deg); stay along the chain.",
            )
        return Verdict(True)


@dataclass
class Decision:
    waypoint: Waypoint | None
    attempts: int = 0
    rejections: list[Verdict] = field(default_factory=list)


def decide(planner: Planner, verifier: Verifier, ctx: DecisionContext) -> Decision:
    """Ask, check, and on rejection feed back and ask again (bounded). No waypoint: nothing acceptable."""
    out = Decision(None)
    for _ in range(verifier.cfg.max_retries + 1):
        wp = planner.propose(ctx)
        out.attempts += 1
        if wp is None:
            return out
        v = verifier.check(wp, ctx)
        if v.ok:
            out.waypoint = wp
            return out
        verifier.deviations += 1
        out.rejections.append(v)
        ctx.feedback.append(v.feedback)
        ctx.rejected.append((wp.x, wp.y))
        ctx.reason = "rejected"
    return out
