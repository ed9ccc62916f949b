"""Where a synchronous frame's wall time goes: the critical path of the barrier, from a dry run's recording.

    PYTHONPATH=. .venv/bin/python bench/frame_timeline.py RUN/recording.mcap

In synchronous mode every camera frame is one fixed sequence of `sim/sync` messages (docs/architecture.md): the
simulator's pre-frame request, the vehicle's pose answer, then (after the frame has gone out) perception's,
the mission's, the dry run's and the vehicle's answers, and the next frame's request once the simulator has
stepped to it. The recorder stamps each on arrival (its log time), so the gaps between them are the stages of
the frame's critical path, one process working while the others wait:

- request → vehicle pose: the vehicle takes the frame's MAVLink packets and publishes nav/pose (the simulator
  renders meanwhile);
- vehicle pose → perception: the rest of the render, the JPEG, camera/image through the router, perception's
  decode, rectification and network;
- perception → mission: perception/bev through the router, the mission's fusion and control step;
- mission → dry run → vehicle: the answers, and the vehicle's setpoint flush;
- vehicle → next request: the simulator takes the vehicle's packets and steps 10 ticks (physics, ArduSub, the
  sonar's cast and datagrams every other frame).

Prints the median and mean of each, and of the whole frame (real-time factor = frame period / frame time)."""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bus import codec  # noqa: E402
from bus.mcap_read import McapReadError, iter_messages  # noqa: E402

SEQUENCE = ("sim_shim:request", "vehicle:pose", "perception:ack", "mission:ack", "dry-run:ack", "vehicle:ack")


def stages(recording: Path) -> dict[str, list[float]]:
    """Stage name → its wall time (ms) in every complete frame of the recording."""
    frames: dict[int, dict[str, int]] = collections.defaultdict(dict)
    for m in iter_messages(recording):
        if m.topic == "sim/sync":
            a = codec.decode(m.topic, m.data)
            frames[a.stamp_ns].setdefault(f"{a.node}:{a.phase or 'ack'}", m.log_time_ns)
    stamps = sorted(frames)
    out: dict[str, list[float]] = collections.defaultdict(list)
    for a, b in zip(stamps, stamps[1:], strict=False):
        f, g = frames[a], frames[b]
        if not all(k in f for k in SEQUENCE) or SEQUENCE[0] not in g:
            continue
        for x, y in zip(SEQUENCE, SEQUENCE[1:], strict=False):
            out[f"{x} → {y}"].append((f[y] - f[x]) / 1e6)
        out[f"{SEQUENCE[-1]} → next request"].append((g[SEQUENCE[0]] - f[SEQUENCE[-1]]) / 1e6)
        out["frame"].append((g[SEQUENCE[0]] - f[SEQUENCE[0]]) / 1e6)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", type=Path, help="a synchronous dry run's recording.mcap")
    ap.add_argument("--period-ms", type=float, default=100.0, help="the camera's frame period (default 100: 10 Hz)")
    a = ap.parse_args()
    if not a.recording.is_file():
        print(f"frame_timeline: {a.recording}: no such file", file=sys.stderr)
        return 2
    try:
        st = stages(a.recording)
    except McapReadError as e:
        print(f"frame_timeline: {e}", file=sys.stderr)
        return 2
    if not st:
        print(f"frame_timeline: {a.recording}: no complete synchronous frame (a run with --no-sync, or with the"
              " vehicle outside the barrier?)", file=sys.stderr)
        return 1
    print(f"{len(st['frame'])} frames; wall ms per frame, median (mean):")
    for name, v in st.items():
        print(f"  {name:38s} {statistics.median(v):6.1f} ({statistics.mean(v):5.1f})")
    print(f"real-time factor of the median frame: {a.period_ms / statistics.median(st['frame']):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
