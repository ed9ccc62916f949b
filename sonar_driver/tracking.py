"""Sequence-id bookkeeping (gaps, duplicates, reordering) and the sonar-clock → our-clock mapping.

Pure: times come in as arguments.
"""

from __future__ import annotations

from collections import deque

SEQ_MOD = 1 << 32  # sequence_id is uint32 and wraps to 0


class SequenceTracker:
    """Classifies each sequence id of one message type against the ones seen before."""

    def __init__(self, memory: int = 64):
        self.last: int | None = None
        self.recent: deque[int] = deque(maxlen=memory)

    def observe(self, seq: int) -> tuple[str, int]:
        """('first'|'next'|'gap'|'duplicate'|'reordered'|'reset', missing shots for a gap)."""
        if self.last is None:
            self.last = seq
            self.recent.append(seq)
            return "first", 0
        if seq in self.recent:
            return "duplicate", 0
        delta = (seq - self.last) % SEQ_MOD
        self.recent.append(seq)
        if delta == 1:
            self.last = seq
            return "next", 0
        if delta < SEQ_MOD // 2:
            if delta > 10_000:  # the sonar restarted: a new run, not ten thousand lost shots
                self.last = seq
                return "reset", 0
            self.last = seq
            return "gap", delta - 1
        if SEQ_MOD - delta <= len(self.recent) + 16:  # a little behind the newest: arrived late
            return "reordered", 0
        self.last = seq
        return "reset", 0


class ClockMapper:
    """Maps the sonar's timestamps onto our clock.

    The sonar's clock may be NTP-synced or count from an arbitrary epoch, so we estimate the offset
    (ours − sonar's) as the smallest one seen over a window: the least-delayed packet bounds it best.
    A jump of more than `reset_s` (the sonar's clock was set, or it rebooted) restarts the estimate.
    """

    def __init__(self, window: int = 200, reset_s: float = 5.0):
        self.offsets: deque[int] = deque(maxlen=window)
        self.reset_ns = int(reset_s * 1e9)
        self.resets = 0

    def map(self, device_ns: int, local_ns: int) -> int:
        off = local_ns - device_ns
        if self.offsets and abs(off - min(self.offsets)) > self.reset_ns:
            self.offsets.clear()
            self.resets += 1
        self.offsets.append(off)
        return device_ns + min(self.offsets)

    @property
    def offset_ns(self) -> int | None:
        """Current estimate of (our clock − the sonar's); near 0 when both are NTP-synced."""
        return min(self.offsets) if self.offsets else None
