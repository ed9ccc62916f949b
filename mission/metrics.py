"""CORAL's mission metrics. Coverage: from `sim/truth` when the simulator publishes it (a true target is
covered once the simulator flags it, by its one rule: half of the cluster's bed top area has been seen in
unoccluded camera pixels within the BEV's footprint, accumulated over frames (sim_shim/coverage.py); coverage
never goes back), else from the tracked chain.
Collisions: from `sim/truth` (counted since the mission
started), else sonar proximity events (rising edges of "a return closer than sonar_collision_m").
Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from bus.messages import SimTruth
from mission.targets import Track


@dataclass
class Metrics:
    proximity_m: float
    truth_seen: bool = False
    truth_covered: set[int] = field(default_factory=set)
    truth_total: int = 0
    truth_collisions_at_start: int | None = None
    truth_collisions: int = 0
    proximity_events: int = 0
    _near: bool = False
    coverage_time_s: float = 0.0  # mission time at which the current coverage count was first reached
    path_m: float = 0.0
    dw_sum: float = 0.0  # sum of |Δω| between consecutive commands
    command_s: float = 0.0  # time spanned by those commands
    _last_xy: tuple[float, float] | None = None
    _last_cmd: tuple[int, float] | None = None
    _covered_count: int = 0

    def reset(self) -> None:
        self.truth_covered.clear()
        self.truth_collisions_at_start = None if not self.truth_seen else self.truth_collisions
        self.proximity_events = 0
        self._near = False
        self.coverage_time_s = self.path_m = self.dw_sum = self.command_s = 0.0
        self._last_xy, self._last_cmd, self._covered_count = None, None, 0

    def on_pose(self, x: float, y: float, active: bool) -> None:
        """Path length: the distance between consecutive poses while the mission is active."""
        if active and self._last_xy is not None:
            self.path_m += math.hypot(x - self._last_xy[0], y - self._last_xy[1])
        self._last_xy = (x, y) if active else None

    def on_command(self, stamp_ns: int, w: float, active: bool) -> None:
        """Motion quality: how much the commanded yaw rate changes per second (zig-zag shows up here)."""
        if active and self._last_cmd is not None and stamp_ns > self._last_cmd[0]:
            self.dw_sum += abs(w - self._last_cmd[1])
            self.command_s += (stamp_ns - self._last_cmd[0]) / 1e9
        self._last_cmd = (stamp_ns, w) if active else None

    def on_coverage(self, covered: int, elapsed_s: float) -> None:
        """CORAL's coverage time: when the final coverage was first reached, i.e. the last increase."""
        if covered > self._covered_count:
            self._covered_count, self.coverage_time_s = covered, elapsed_s

    def turn_jerk(self) -> float:
        return self.dw_sum / self.command_s if self.command_s > 0 else 0.0

    def on_truth(self, msg: SimTruth, active: bool) -> None:
        self.truth_seen = True
        self.truth_total = len(msg.targets)
        if self.truth_collisions_at_start is None:
            self.truth_collisions_at_start = msg.collisions
        self.truth_collisions = msg.collisions
        if not active:
            return
        for t in msg.targets:
            if t.covered:
                self.truth_covered.add(t.id)

    def on_sonar_min_range(self, min_range_m: float | None, active: bool) -> None:
        near = min_range_m is not None and min_range_m < self.proximity_m
        if near and not self._near and active:
            self.proximity_events += 1
        self._near = near

    def coverage(self, chain: list[Track]) -> tuple[float, int, int]:
        """(percent, covered, total)."""
        if self.truth_seen:
            total, covered = self.truth_total, len(self.truth_covered)
        else:
            total, covered = len(chain), sum(t.covered for t in chain)
        return (100.0 * covered / total if total else 0.0), covered, total

    def collisions(self) -> int:
        if self.truth_seen:
            return max(0, self.truth_collisions - (self.truth_collisions_at_start or 0))
        return self.proximity_events
