"""Bus benchmark: round-trip latency and one-way throughput between two processes through the router,
for 64 B and 300 KB payloads, and the recorder's sustained write rate.

    PYTHONPATH=. .venv/bin/python bench/bus_roundtrip.py [--n 2000]

Results are written down in docs/benchmarks.md (not run by CI)."""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bus.config import BusConfig  # noqa: E402
from bus.session import open_session  # noqa: E402


def echo(endpoint: str) -> None:
    s = open_session(BusConfig(router=endpoint))
    pub = s.declare_publisher("bench/pong")
    s.declare_subscriber("bench/ping", lambda smp: pub.put(smp.payload))
    print("READY", flush=True)
    sys.stdin.readline()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--echo", metavar="ENDPOINT")
    args = ap.parse_args()
    if args.echo:
        return echo(args.echo)
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    router = open_session(BusConfig(router=ep), role="router")
    child = subprocess.Popen(
        [sys.executable, __file__, "--echo", ep],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert child.stdout and child.stdout.readline().strip() == "READY"
    s = open_session(BusConfig(router=ep))
    got = threading.Event()
    count = [0]

    def on_pong(_smp: object) -> None:
        count[0] += 1
        got.set()

    s.declare_subscriber("bench/pong", on_pong)
    pub = s.declare_publisher("bench/ping")
    time.sleep(0.5)
    print(f"machine: {os.cpu_count()} cores; n={args.n}")
    for size in (64, 300_000):
        payload = b"x" * size
        rtts = []
        n = args.n if size == 64 else max(args.n // 4, 50)
        for _ in range(n):
            got.clear()
            t = time.perf_counter_ns()
            pub.put(payload)
            got.wait(5)
            rtts.append((time.perf_counter_ns() - t) / 1e3)
        rtts.sort()
        # throughput: burst n messages, count echoes
        count[0] = 0
        t0 = time.perf_counter()
        for _ in range(n):
            pub.put(payload)
        end = time.perf_counter() + 10
        while count[0] < n and time.perf_counter() < end:
            time.sleep(0.001)
        dt = time.perf_counter() - t0
        print(
            f"{size:>7} B: round trip median {statistics.median(rtts):.0f} us,"
            f" p99 {rtts[int(0.99 * len(rtts))]:.0f} us;"
            f" echoed throughput {count[0] / dt:.0f} msg/s ({count[0] * size / dt / 1e6:.1f} MB/s)"
        )
    child.stdin.write("\n")  # type: ignore[union-attr]
    child.stdin.flush()  # type: ignore[union-attr]
    child.wait(5)
    s.close()
    router.close()

    from bus import messages
    from bus.codec import encode
    from bus.recorder import McapRecorder

    with tempfile.TemporaryDirectory() as d:
        for topic, msg in (("nav/pose", messages.NavState(stamp_ns=1)),):
            data, _ = encode(topic, msg)
            rec = McapRecorder(Path(d) / "r.mcap", {"name": "bench"})
            t0 = time.perf_counter()
            n = 50_000
            for i in range(n):
                rec.write(topic, "aquabev.NavState", data, i)
            rec.close()
            dt = time.perf_counter() - t0
            print(f"recorder: {n / dt:.0f} msg/s sustained ({len(data)} B NavState JSON)")
        big = b"y" * 300_000
        rec = McapRecorder(Path(d) / "b.mcap", {"name": "bench"})
        t0 = time.perf_counter()
        for i in range(500):
            rec.write("camera/image", "foxglove.CompressedImage", big, i)
        rec.close()
        dt = time.perf_counter() - t0
        print(f"recorder: {500 / dt:.0f} msg/s sustained (300 KB payloads, {500 * 0.3 / dt:.0f} MB/s)")


if __name__ == "__main__":
    main()
