"""Benchmark: replay speed of the regression suite's streams (lockstep, no bus), as real-time factors.

Usage: PYTHONPATH=. python bench/regression_replay.py [--repeat N]
For each stream: wall time (best of N, the machine is shared), recorded span, real-time factor (span /
wall), messages per second. Stages: the sim recording's perception core alone, perception + mission
cores (the lockstep test), the sonar capture through SonarCore, the ArduSub tlog through the telemetry
decoder. Prints a Markdown table for docs/regression.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from typing import Any

from tests.regression import captures, lockstep

RECORDING = lockstep.REPO / "tests" / "data" / "regression" / "sim_l1.mcap"


def best(fn: Callable[[], Any], repeat: int) -> float:
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t)
    return min(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    msgs = lockstep.read(RECORDING)
    span = (msgs[-1].log_time_ns - msgs[0].log_time_ns) / 1e9
    cams = sum(m.topic == "camera/image" for m in msgs)
    perc = lockstep.Perception()
    cfg = lockstep.sim_mission_config()
    sonar_span = 5 / 6.0  # six shots about 1/6 s apart (capture README)
    tlog_span = 263.4
    rows = [
        ("sim_l1: perception core (camera/image → perception/bev)", best(lambda: perc.run(msgs), a.repeat), span, cams),
        ("sim_l1: perception + mission cores (lockstep test)",
         best(lambda: lockstep.run(RECORDING, cfg, perc), a.repeat), span, len(msgs)),
        ("ship_short.sonar: SonarCore (12 datagrams)", best(captures.sonar_stream, a.repeat), sonar_span, 12),
        ("small.tlog: TelemetryDecoder (35,916 frames)", best(captures.tlog_stream, a.repeat), tlog_span, 35916),
    ]
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared), "
          f"Python {platform.python_version()}, best of {a.repeat}\n")
    print("| stream | wall s | recorded s | real-time factor | messages/s |")
    print("|---|---:|---:|---:|---:|")
    for name, wall, rec, n in rows:
        print(f"| {name} | {wall:.2f} | {rec:.1f} | {rec / wall:.1f}× | {n / wall:.0f} |")


if __name__ == "__main__":
    main()
