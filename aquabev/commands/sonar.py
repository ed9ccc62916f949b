"""`aquabev sonar inspect FILE.sonar [--json]` and `aquabev sonar to-mcap IN.sonar OUT.mcap`.

Both read `.sonar` recordings (the sonar's UDP datagrams back to back) with the driver's resynchronising
reader, so damage in the middle is counted and skipped, not fatal.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from bus.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sonar", help="inspect and convert Sonar 3D-15 recordings (.sonar)")
    s = p.add_subparsers(dest="sonar_cmd", required=True, metavar="SUBCOMMAND")
    i = s.add_parser(
        "inspect",
        help="list the packets of a .sonar recording and count damaged records",
        description="Print each packet's type, sequence id, timestamp, image size and scale, and"
        " the damaged records (bad CRC, truncated, garbage), which are skipped.",
    )
    i.add_argument("file", metavar="FILE.sonar")
    i.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    i.set_defaults(func=inspect)
    m = s.add_parser(
        "to-mcap",
        help="convert a .sonar recording to MCAP (sonar/range_image, sonar/points)",
        description="Write the recording's range images (aquabev.RangeImage, JSON) and point clouds"
        " (foxglove.PointCloud with range and strength) to an MCAP file, log time = sonar time.",
    )
    m.add_argument("input", metavar="IN.sonar")
    m.add_argument("output", metavar="OUT.mcap")
    m.set_defaults(func=to_mcap)


def _read(path: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a directory, expected a .sonar file") from None
    except OSError as e:
        raise UsageError(f"{path}: cannot read: {e.strerror}") from None


def summarize(data: bytes) -> dict[str, Any]:
    from sonar_driver.decode import iter_stream

    out: dict[str, Any] = {
        "bytes": len(data),
        "packets": 0,
        "range_images": 0,
        "bitmaps": 0,
        "imu_batches": 0,
        "unknown_types": 0,
        "bad_records": 0,
        "sequence_ids": [],
        "records": [],
    }
    seqs: list[int] = []
    for rec in iter_stream(data):
        pk = rec.packet
        row: dict[str, Any] = {"offset": rec.offset, "length": rec.length, "type": pk.kind}
        if not pk.ok:
            out["bad_records"] += 1
            row["error"] = pk.error
        else:
            out["packets"] += 1
            row["protocol"] = f"RIP{pk.protocol}"
            if pk.kind == "imu":
                out["imu_batches"] += 1
            elif pk.kind == "unknown_type":
                out["unknown_types"] += 1
                row["type_name"] = pk.type_name
        img = pk.image
        if img is not None:
            out["range_images" if img.kind == "range_image" else "bitmaps"] += 1
            if img.sequence_id not in seqs:
                seqs.append(img.sequence_id)
            row.update(
                sequence_id=img.sequence_id,
                timestamp_ns=img.device_time_ns,
                width=img.width,
                height=img.height,
                fov_h_deg=img.fov_h_deg,
                fov_v_deg=img.fov_v_deg,
                valid_pixels=img.valid_pixels,
                range_m=img.range_m,
                speed_of_sound=img.speed_of_sound,
                frequency=img.frequency,
            )
            if img.kind == "range_image":
                row["scale"] = img.scale_m
            else:
                row["bitmap_type"] = img.bitmap_type
        out["records"].append(row)
    out["sequence_ids"] = seqs
    return out


def inspect(args: argparse.Namespace) -> int:
    s = summarize(_read(args.file))
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(
        f"{'offset':>8} {'length':>6}  {'type':<12} {'seq':>6}  {'timestamp (s)':>18}  {'size':>7} "
        f"{'fov (deg)':>10} {'scale (m)':>12} {'valid':>6}"
    )
    for r in s["records"]:
        if "error" in r:
            print(f"{r['offset']:>8} {r['length']:>6}  {'BAD ' + r['type']:<12} {r['error']}")
            continue
        if "sequence_id" not in r:
            print(f"{r['offset']:>8} {r['length']:>6}  {r['type']:<12} {r.get('type_name', '')}")
            continue
        scale = f"{r['scale']:.9f}" if "scale" in r else "-"
        print(
            f"{r['offset']:>8} {r['length']:>6}  {r['type']:<12} {r['sequence_id']:>6}  "
            f"{r['timestamp_ns'] / 1e9:>18.6f}  {r['width']:>3}x{r['height']:<3} "
            f"{r['fov_h_deg']:>4g}x{r['fov_v_deg']:<4g} {scale:>12} {r['valid_pixels']:>6}"
        )
    print(
        f"{s['packets']} packets ({s['range_images']} range images, {s['bitmaps']} bitmaps), "
        f"{s['bad_records']} bad records, sequence ids "
        + (f"{s['sequence_ids'][0]}..{s['sequence_ids'][-1]}" if s["sequence_ids"] else "none")
    )
    return 0


def to_mcap(args: argparse.Namespace) -> int:
    from mcap.writer import Writer

    from bus import codec, topics
    from sonar_driver.decode import iter_stream
    from sonar_driver.points import point_cloud
    from sonar_driver.range_messages import to_message

    data = _read(args.input)
    recs = [r for r in iter_stream(data) if r.packet.image is not None]
    if not recs:
        raise UsageError(f"{args.input}: no range images or bitmaps (not a .sonar recording?)")
    bitmaps = {
        r.packet.image.sequence_id: r.packet.image
        for r in recs
        if r.packet.image is not None and r.packet.kind == "bitmap" and r.packet.image.bitmap_type == 0
    }
    try:
        f = open(args.output, "wb")  # noqa: SIM115 - closed below, after the writer finishes
    except OSError as e:
        raise UsageError(f"{args.output}: cannot write: {e.strerror}") from None
    counts = {"sonar/range_image": 0, "sonar/points": 0}
    with f:
        w = Writer(f)
        w.start(profile="", library="aquabev sonar to-mcap")
        chans = {}
        for topic in counts:
            schema = topics.schema_of(topic)
            name, enc, sdata = codec.mcap_schema(schema)
            sid = w.register_schema(name=name, encoding=enc, data=sdata)
            chans[topic] = w.register_channel(
                topic=topic, message_encoding=codec.message_encoding(schema), schema_id=sid
            )
        for r in recs:
            img = r.packet.image
            if img is None or img.kind != "range_image":
                continue
            t = img.device_time_ns
            msgs = [
                ("sonar/range_image", to_message(img, t)),
                ("sonar/points", point_cloud(img, t, bitmaps.get(img.sequence_id))),
            ]
            for topic, msg in msgs:
                w.add_message(
                    chans[topic],
                    log_time=t,
                    publish_time=t,
                    data=codec.encode_schema(topics.schema_of(topic), msg),
                    sequence=counts[topic],
                )
                counts[topic] += 1
        w.finish()
    print(f"{args.output}: {counts['sonar/range_image']} range images, {counts['sonar/points']} point clouds")
    return 0
