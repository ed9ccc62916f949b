"""`aquabev vehicle inspect FILE.tlog [--json]`: summarise an ArduSub telemetry log with our decoder."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vehicle", help="vehicle tools (MAVLink logs)")
    s = p.add_subparsers(dest="vehicle_cmd", required=True, metavar="SUBCOMMAND")
    i = s.add_parser(
        "inspect",
        help="summarise a QGroundControl/BlueOS .tlog",
        description="Decode a .tlog: duration, the autopilot's mode and armed transitions, message "
        "rates per type, bad-CRC packets and the depth range.",
    )
    i.add_argument("tlog", help="path to a .tlog file")
    i.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (duration_s, modes, armed_transitions, bad_packets, rates_hz, ...)",
    )
    i.add_argument("--sysid", type=int, default=1, help="autopilot system id (default 1)")
    i.add_argument("--compid", type=int, default=1, help="autopilot component id (default 1)")
    i.set_defaults(func=inspect)


def inspect(args: argparse.Namespace) -> int:
    from bus.errors import UsageError
    from vehicle.tlog import TlogError, summarise

    try:
        s = summarise(args.tlog, args.sysid, args.compid)
    except TlogError as e:
        raise UsageError(str(e)) from None
    if args.json:
        print(json.dumps(s.to_json()))
        return 0
    print(f"{s.path}: {s.duration_s:.1f} s, {s.messages} messages from all senders")
    print(f"modes: {' -> '.join(s.modes) or '(no autopilot heartbeat)'}")
    for t in s.armed_transitions:
        print(f"  {t['t_s']:8.1f} s  {'ARMED' if t['armed'] else 'DISARMED'}")
    print(f"bad CRC packets: {s.bad_packets}; autopilot packets lost (sequence gaps): {s.lost_packets}")
    if s.depth_range_m:
        print(f"depth: {s.depth_range_m[0]:.2f} .. {s.depth_range_m[1]:.2f} m")
    print("rates (Hz, autopilot):")
    for name, hz in sorted(s.rates_hz.items(), key=lambda kv: -kv[1]):
        print(f"  {hz:7.2f}  {name}")
    return 0
