"""Fault injection for the emulator's MAVLink endpoints: drop, delay or corrupt a fraction of packets,
cut the link for N seconds, drop the first COMMAND_ACK. Seeded, so a run is repeatable."""

from __future__ import annotations

import random
from dataclasses import dataclass


@dataclass
class FaultConfig:
    drop: float = 0.0  # fraction of packets dropped (each direction)
    delay_s: float = 0.0  # extra latency added to outgoing packets
    delay_fraction: float = 0.0  # fraction of outgoing packets delayed by delay_s
    corrupt: float = 0.0  # fraction of outgoing packets with a flipped byte (bad CRC at the receiver)
    cut_at_s: float | None = None  # emulator time (s since boot) when the link is cut
    cut_for_s: float = 0.0  # how long the cut lasts
    drop_first_ack: bool = False  # drop the first COMMAND_ACK only
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "delay_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}: expected a fraction in [0, 1], found {v}")
        if self.delay_s < 0 or self.cut_for_s < 0:
            raise ValueError("delay and cut durations must be >= 0")


class FaultInjector:
    def __init__(self, cfg: FaultConfig):
        self.cfg = cfg
        self.rng = random.Random(cfg.seed)
        self.acks_seen = 0
        self.dropped = 0
        self.corrupted = 0
        self.delayed = 0
        self.manual_cut_until_s: float | None = None

    def cut(self, now_s: float, for_s: float) -> None:
        """Cut the link from now for for_s seconds (also callable from a test or the simulator)."""
        self.manual_cut_until_s = now_s + for_s

    def link_cut(self, now_s: float) -> bool:
        c = self.cfg
        if self.manual_cut_until_s is not None and now_s < self.manual_cut_until_s:
            return True
        return c.cut_at_s is not None and c.cut_at_s <= now_s < c.cut_at_s + c.cut_for_s

    def incoming(self, now_s: float) -> bool:
        """True if an incoming packet passes."""
        if self.link_cut(now_s):
            return False
        if self.cfg.drop and self.rng.random() < self.cfg.drop:
            self.dropped += 1
            return False
        return True

    def outgoing(self, now_s: float, buf: bytes, is_ack: bool) -> tuple[bytes | None, float]:
        """The packet to send (None: dropped) and the delay in seconds before it goes."""
        if self.link_cut(now_s):
            return None, 0.0
        if is_ack:
            self.acks_seen += 1
            if self.cfg.drop_first_ack and self.acks_seen == 1:
                self.dropped += 1
                return None, 0.0
        if self.cfg.drop and self.rng.random() < self.cfg.drop:
            self.dropped += 1
            return None, 0.0
        if self.cfg.corrupt and self.rng.random() < self.cfg.corrupt and len(buf) > 12:
            b = bytearray(buf)
            i = self.rng.randrange(10, len(b) - 2)  # a payload byte: header stays parseable, CRC fails
            b[i] ^= 0x5A
            buf = bytes(b)
            self.corrupted += 1
        delay = 0.0
        if self.cfg.delay_s and self.rng.random() < (self.cfg.delay_fraction or 1.0):
            delay = self.cfg.delay_s
            self.delayed += 1
        return buf, delay
