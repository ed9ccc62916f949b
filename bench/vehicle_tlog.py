"""Benchmark: telemetry decode rate over the reference tlog (pymavlink parse + our decoder).

Run: PYTHONPATH=. python bench/vehicle_tlog.py   (results go in docs/vehicle.md)
Data: ../shared/data/ardusub/small.tlog (clydemcqueen/ardusub_log_tools, MIT, (c) 2023-2025 Clyde McQueen).
"""

from __future__ import annotations

import time
from pathlib import Path

from vehicle.telemetry import TelemetryDecoder
from vehicle.tlog import summarise

TLOG = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ardusub" / "small.tlog"


def main() -> None:
    from pymavlink import mavutil

    start = time.perf_counter()
    s = summarise(TLOG)
    total = time.perf_counter() - start
    log = mavutil.mavlink_connection(str(TLOG), dialect="ardupilotmega")
    msgs = []
    while (m := log.recv_match()) is not None:
        msgs.append(m)
    dec = TelemetryDecoder()
    start = time.perf_counter()
    for i, m in enumerate(msgs):
        dec.feed(m, i)
    feed = time.perf_counter() - start
    print(
        f"tlog summary (parse + decode): {s.messages / total:,.0f} msgs/s"
        f" ({s.messages} msgs in {total:.2f} s)"
    )
    print(f"decoder alone: {len(msgs) / feed:,.0f} msgs/s")


if __name__ == "__main__":
    main()
