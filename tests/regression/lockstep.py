"""Lockstep replay: a recording through the perception and mission cores, no bus, no clock.

Messages go through in log-time order. Perception turns each `camera/image` into a `perception/bev` grid
(BevCore with the shipped model). The mission side is the mission's own core, `mission.explorer.Explorer`,
driven with the recording's time: `nav/pose` fills the pose history, each BEV frame is fused as soon as
the history reaches past its stamp, `sonar/points` marks the sonar layer, and every `publish_hz` period
of recorded time the target tracker runs and the maps are summarised. Outputs are summaries (grid
statistics and block means), small enough to commit as
references; stamps are strings so the comparison checks them exactly.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from bus import bev_grid, codec
from bus.mcap_read import Message, iter_messages
from mission import bus_messages
from mission.config import MissionConfig
from mission.explorer import Explorer
from perception.bev import BevCore, BevModel, stamp_of

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "perception" / "models" / "aquabev_nav.onnx"


def block_means(a: np.ndarray, block: int) -> list[list[float]]:
    """Means over block×block tiles (edges padded by the tile's own cells), rounded for the reference."""
    h, w = a.shape
    out = []
    for i in range(0, h, block):
        out.append([round(float(a[i : i + block, j : j + block].mean()), 6) for j in range(0, w, block)])
    return out


def field_summary(a: np.ndarray, block: int) -> dict[str, Any]:
    a = a.astype(np.float64)
    return {"mean": round(float(a.mean()), 6), "max": round(float(a.max()), 6),
            "above_half": int((a >= 0.5).sum()), "blocks": block_means(a, block)}


def bev_summary(grid: Any) -> dict[str, Any]:
    """A perception/bev grid as its stamp and, per bus field, statistics and 8×8 block means."""
    fields = bev_grid.from_foxglove(grid)
    return {"stamp": str(stamp_of(grid)), **{k: field_summary(fields[k], 8) for k in bev_grid.FIELDS}}


def read(path: str | Path) -> list[Message]:
    return sorted(iter_messages(path), key=lambda m: m.log_time_ns)


def camera_tilt(path: str | Path) -> float:
    """The camera tilt a recording was made at: `[camera].tilt_deg` of the profile the recorder attached."""
    from bus.mcap_read import recorded_profile

    return float(((recorded_profile(path) or {}).get("camera") or {}).get("tilt_deg", 0.0))


class Perception:
    def __init__(self, model: str | Path = MODEL, threads: int = 1, camera_tilt_deg: float = 0.0):
        """`camera_tilt_deg`: the recording's; frames at another tilt than the model's are rotated onto its
        camera, as the service does (a level-contract model, perception/camera_fit.py)."""
        self.core = BevCore(BevModel(model, threads=threads), camera_tilt_deg=camera_tilt_deg)

    def run(self, msgs: Iterable[Message]) -> list[tuple[int, Any]]:
        """(log time, perception/bev grid) for every camera/image."""
        return [(m.log_time_ns, self.core.process(codec.decode(m.topic, m.data)))
                for m in msgs if m.topic == "camera/image"]


class Mission:
    """The mission's exploration core (`mission.explorer.Explorer`) fed in recorded order: the same object
    `python -m mission` runs, with decisions inline; no mission is started, so it fuses and tracks only."""

    def __init__(self, cfg: MissionConfig):
        self.cfg = cfg
        self.x = Explorer(cfg, inline=True)
        self.out: dict[str, list[Any]] = {"mission/maps": [], "mission/targets": []}

    def on_bev(self, t_ns: int, grid: Any) -> None:
        self.x.on_bev(grid.timestamp.ToNanoseconds(), bev_grid.from_foxglove(grid), t_ns)

    def on_pose(self, m: Message) -> None:
        msg = codec.decode(m.topic, m.data)
        self.x.on_pose(msg.stamp_ns, bus_messages.pose_of(msg), (float(msg.velocity[0]), float(msg.velocity[1])),
                       m.log_time_ns)

    def on_sonar(self, m: Message) -> None:
        msg = codec.decode(m.topic, m.data)
        self.x.on_sonar(msg.timestamp.ToNanoseconds(), bus_messages.cloud_xyz(msg))

    def publish(self, t_ns: int) -> None:
        chain = self.x.update_targets()
        mp = self.x.maps
        self.out["mission/maps"].append({
            "t": str(t_ns), "fused": mp.frames_fused, "skipped": mp.frames_skipped,
            "explored_m2": round(mp.explored_area_m2(), 3),
            "obstacle_cells": int(mp.obstacles().sum()),
            **{k: field_summary(getattr(mp, k), 40) for k in ("structure", "target", "explored", "sonar")},
        })
        self.out["mission/targets"].append({
            "t": str(t_ns),
            "chain": [{"id": t.id, "x": round(t.x, 4), "y": round(t.y, 4), "cells": t.cells,
                       "covered": t.covered} for t in chain],
            "merged": [list(p) for p in self.x.tracker.merged],
        })


def sim_mission_config() -> MissionConfig:
    """The `[mission]` table of the `sim` profile, which made the recording."""
    from aquabev import stack as profile_mod

    return profile_mod.load("sim").mission or MissionConfig()


def run(path: str | Path, cfg: MissionConfig, perception: Perception | None = None) -> dict[str, list[Any]]:
    """The whole lockstep replay of one recording: perception/bev summaries plus mission map and target
    summaries at every publish period of recorded time."""
    msgs = read(path)
    perception = perception or Perception(camera_tilt_deg=camera_tilt(path))
    bevs = perception.run(msgs)
    inputs = ("nav/pose", "sonar/points")
    events: list[tuple[int, int, Any]] = [(m.log_time_ns, 1, m) for m in msgs if m.topic in inputs]
    events += [(t, 0, g) for t, g in bevs]  # at the camera frame's log time: perception's output is next
    events.sort(key=lambda e: (e[0], e[1]))
    mission = Mission(cfg)
    period = int(1e9 / cfg.maps.publish_hz)
    next_pub = msgs[0].log_time_ns + period if msgs else 0
    for t, kind, item in events:
        while t >= next_pub:
            mission.publish(next_pub)
            next_pub += period
        if kind == 0:
            mission.on_bev(t, item)
        elif item.topic == "nav/pose":
            mission.on_pose(item)
        else:
            mission.on_sonar(item)
    mission.x.flush()
    mission.publish(next_pub)
    return {"perception/bev": [bev_summary(g) for _t, g in bevs], **mission.out}
