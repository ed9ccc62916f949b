"""Benchmark: our packet decode + point conversion per packet vs plain wlsonar decoding, in one run.

Usage: PYTHONPATH=. python bench/sonar_decode.py [--repeat N] [FILE.sonar]
Prints a Markdown table (µs per packet, best of the repeats) for docs/sonar.md.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from pathlib import Path

import wlsonar
from wlsonar import range_image_protocol as rip

from sonar_driver import points
from sonar_driver.decode import decode_datagram, iter_stream
from sonar_driver.range_messages import SonarCore

CAPTURE = Path(__file__).resolve().parents[2] / "shared" / "data" / "sonar3d15" / "ship_short.sonar"


def per_packet_us(fn: Callable[[bytes], object], packets: list[bytes], repeat: int) -> float:
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        for p in packets:
            fn(p)
        runs.append((time.perf_counter() - t) / len(packets) * 1e6)
    return min(runs)  # the least-disturbed run: this machine is shared


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", default=str(CAPTURE))
    ap.add_argument("--repeat", type=int, default=15)
    a = ap.parse_args()
    data = Path(a.file).read_bytes()
    recs = list(iter_stream(data))
    ranges = [data[r.offset : r.offset + r.length] for r in recs if r.packet.kind == "range_image"]
    allp = [data[r.offset : r.offset + r.length] for r in recs if r.packet.ok]

    def ours_points(p: bytes) -> object:
        img = decode_datagram(p).image
        assert img is not None
        return points.point_cloud(img, 0).SerializeToString()

    def wl_points(p: bytes) -> object:
        return wlsonar.range_image_to_xyz(rip.unpackb(p))  # type: ignore[arg-type]

    def core_feed(ps: list[bytes]) -> Callable[[bytes], object]:
        core = SonarCore()
        return lambda p: core.feed(p, time.time_ns())

    rows = [
        ("wlsonar `unpackb` (reference)", "range images", per_packet_us(rip.unpackb, ranges, a.repeat)),
        (
            "ours `decode_datagram` (wlsonar + checks + numpy image)",
            "range images",
            per_packet_us(decode_datagram, ranges, a.repeat),
        ),
        (
            "ours decode + `point_cloud` + serialise",
            "range images",
            per_packet_us(ours_points, ranges, a.repeat),
        ),
        (
            "wlsonar `unpackb` + `range_image_to_xyz` (pure Python)",
            "range images",
            per_packet_us(wl_points, ranges, max(3, a.repeat // 5)),
        ),
        ("wlsonar `unpackb` (reference)", "all packets", per_packet_us(rip.unpackb, allp, a.repeat)),
        (
            "ours `SonarCore.feed` (decode, RangeImage msg, points with strength)",
            "all packets",
            per_packet_us(core_feed(allp), allp, a.repeat),
        ),
    ]
    print(
        f"Python {platform.python_version()}, {platform.machine()}, wlsonar {wlsonar_version()}, "
        f"{len(ranges)} range images / {len(allp)} packets of {Path(a.file).name}, best of {a.repeat} runs\n"
    )
    print("| path | packets | µs per packet |")
    print("| --- | --- | ---: |")
    for name, which, us in rows:
        print(f"| {name} | {which} | {us:,.0f} |")


def wlsonar_version() -> str:
    from importlib.metadata import version

    return version("wlsonar")


if __name__ == "__main__":
    main()
