"""Rates on simulated time: which periodic jobs (sensors, outputs) are due at the current step."""

from __future__ import annotations


class Schedule:
    """`due(name, rate_hz, t_ns)` is true once per period of `rate_hz` on simulated time; the first call for
    a name is due at once. A rate <= 0 is never due."""

    def __init__(self) -> None:
        self._next: dict[str, int] = {}

    def due(self, name: str, rate_hz: float, t_ns: int) -> bool:
        if rate_hz <= 0:
            return False
        nxt = self._next.get(name, t_ns)
        if t_ns >= nxt:
            self._next[name] = nxt + int(1e9 / rate_hz)
            return True
        return False
