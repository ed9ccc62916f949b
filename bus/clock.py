"""Clocks: one interface for wall time (live), simulation time (follows `sim/clock`) and replay time.

Cores never read a clock; services do, through one of these, so watchdogs work in simulation and
replays give the same answer at any speed.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    source: str

    def now_ns(self) -> int: ...


class WallClock:
    source = "wall"

    def now_ns(self) -> int:
        return time.time_ns()


class FollowedClock:
    """Time set from outside: by `sim/clock` messages (simulation, replay) or by a test.

    Before the first tick it reads 0, so nothing driven by it fires before the simulator runs.
    """

    def __init__(self, source: str = "sim", start_ns: int = 0):
        self.source = source
        self._now = start_ns
        self._lock = threading.Lock()
        self._ticked = threading.Event()

    def now_ns(self) -> int:
        return self._now

    def set_ns(self, t_ns: int) -> None:
        with self._lock:
            if t_ns >= self._now or self.source == "replay":  # a looping replay may jump back
                self._now = t_ns
        self._ticked.set()

    def advance(self, dt_s: float) -> None:
        self.set_ns(self._now + int(dt_s * 1e9))

    def wait_first_tick(self, timeout_s: float) -> bool:
        return self._ticked.wait(timeout_s)


def SimClock() -> FollowedClock:  # noqa: N802 - a named constructor
    return FollowedClock("sim")


def ReplayClock() -> FollowedClock:  # noqa: N802
    return FollowedClock("replay")


def ManualClock(start_ns: int = 0) -> FollowedClock:  # noqa: N802 - tests drive time by hand
    return FollowedClock("manual", start_ns)
