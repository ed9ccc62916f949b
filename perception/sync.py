"""Matching frames of several topics by stamp (the depth front ends: `camera/image`, `sim/depth`,
`sim/segmentation` carry exactly the same stamp for one camera frame).

Pure: no clock, no Zenoh. Time is the messages' stamps: a stamp whose set is still incomplete when a message
more than `window_ns` newer arrives on any stream is given up and counted (`dropped`), so a partner that
never comes costs a bounded buffer and a counter, never a wait. Once a set completes, older incomplete sets
are given up too (the newest complete frame wins; frames are never served out of order).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any


class StampMatcher:
    def __init__(self, streams: tuple[str, ...], window_ns: int, max_pending: int = 16):
        if not streams:
            raise ValueError("StampMatcher needs at least one stream")
        if window_ns < 0 or max_pending < 1:
            raise ValueError("StampMatcher: window_ns must be >= 0 and max_pending >= 1")
        self.streams = tuple(streams)
        self.window_ns = window_ns
        self.max_pending = max_pending
        self.pending: OrderedDict[int, dict[str, Any]] = OrderedDict()  # stamp → {stream: msg}, oldest first
        self.newest_ns: int | None = None
        self.dropped = 0  # stamps given up incomplete
        self.late = 0  # messages older than the window (or than a served frame) on arrival
        self._served_ns: int | None = None

    def add(self, stream: str, stamp_ns: int, msg: Any) -> dict[str, Any] | None:
        """Add one message; returns {stream: msg} for `stamp_ns` when this completes its set, else None."""
        if stream not in self.streams:
            raise KeyError(f"unknown stream {stream!r} (expected one of {self.streams})")
        if self.newest_ns is None or stamp_ns > self.newest_ns:
            self.newest_ns = stamp_ns
        if (self._served_ns is not None and stamp_ns <= self._served_ns and stamp_ns not in self.pending) or (
            stamp_ns < self.newest_ns - self.window_ns and stamp_ns not in self.pending
        ):
            self.late += 1
            return None
        self.pending.setdefault(stamp_ns, {})[stream] = msg
        if len(self.pending) > 1 and stamp_ns < next(reversed(self.pending)):
            self.pending = OrderedDict(sorted(self.pending.items()))
        self._expire()
        got = self.pending.get(stamp_ns)
        if got is None or len(got) < len(self.streams):
            return None
        for s in list(self.pending):  # older incomplete sets can no longer be served in order
            if s >= stamp_ns:
                break
            del self.pending[s]
            self.dropped += 1
        del self.pending[stamp_ns]
        self._served_ns = stamp_ns
        return got

    def _expire(self) -> None:
        assert self.newest_ns is not None
        while self.pending:
            oldest = next(iter(self.pending))
            if oldest >= self.newest_ns - self.window_ns and len(self.pending) <= self.max_pending:
                break
            del self.pending[oldest]
            self.dropped += 1
