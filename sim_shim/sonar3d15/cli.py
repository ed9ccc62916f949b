"""`aquabev sim sonar3d15 [--http HOST:PORT] [--replay FILE.sonar] ...`: run the Sonar 3D-15 emulator."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

DEFAULT_HTTP = "127.0.0.1:9096"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sonar3d15",
        help="Water Linked Sonar 3D-15 emulator (HTTP API + UDP RIP2 packets)",
        description="Emulate a Water Linked Sonar 3D-15: its HTTP integration API and its UDP range images."
        " Images come from a .sonar recording (looped at its recorded rate) or, without --replay,"
        " from a flat wall --plane metres ahead."
        " Acoustics are off until a client enables them, as on the device.",
    )
    add_arguments(p)
    p.set_defaults(func=run)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--http",
        default=DEFAULT_HTTP,
        metavar="HOST:PORT",
        help=f"where the HTTP API listens (default {DEFAULT_HTTP}; port 0 picks one)",
    )
    p.add_argument("--replay", metavar="FILE.sonar", help="loop this recording at its recorded rate")
    p.add_argument(
        "--raw",
        action="store_true",
        help="send the recorded bytes as they are (default: re-stamp time and sequence ids)",
    )
    p.add_argument(
        "--plane",
        type=float,
        default=5.0,
        metavar="M",
        help="without --replay: a flat wall this far ahead (default 5 m)",
    )
    p.add_argument(
        "--faults",
        default="",
        metavar="SPEC",
        help="datagram faults, fractions: corrupt_crc=0.1,truncate=0.05,duplicate=0.05,"
        "reorder=0.05,garbage=0.05,seed=1",
    )
    p.add_argument(
        "--multicast-if",
        default="127.0.0.1",
        metavar="IP",
        help="interface address multicast goes out on (default 127.0.0.1)",
    )
    p.add_argument(
        "--multicast-port", type=int, default=4747, metavar="PORT", help="multicast port (default 4747)"
    )
    p.add_argument(
        "--acoustics-on", action="store_true", help="start with acoustics enabled (the device boots off)"
    )
    p.add_argument(
        "--refuse-acoustics",
        action="store_true",
        help="answer 409 to enabling acoustics, as an overheated sonar does",
    )


def _usage(msg: str) -> int:
    print(f"aquabev sim sonar3d15: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    # here, not at the top: `aquabev --help` imports register(); the emulator loads when the command runs
    from sim_shim.sonar3d15.emulator import Sonar3D15Emulator
    from sim_shim.sonar3d15.faults import FaultConfig
    from sim_shim.sonar3d15.provider import PlaneProvider
    from sim_shim.sonar3d15.shots import ProviderSource, RecordingSource

    host, sep, port_s = args.http.rpartition(":")
    if not sep or not host or not port_s.isdigit() or not 0 <= int(port_s) < 65536:
        return _usage(f"--http: expected HOST:PORT, found {args.http!r}")
    try:
        faults = FaultConfig.parse(args.faults)
    except ValueError as e:
        return _usage(f"--faults: {e}")
    try:
        source = (
            RecordingSource(args.replay, restamp=not args.raw)
            if args.replay
            else ProviderSource(PlaneProvider(args.plane))
        )
    except OSError as e:
        return _usage(f"--replay: cannot read {args.replay}: {e.strerror or e}")
    except ValueError as e:
        return _usage(f"--replay: {e}")
    try:
        emu = Sonar3D15Emulator(
            source,
            host,
            int(port_s),
            faults,
            args.multicast_if,
            args.multicast_port,
            acoustics_on=args.acoustics_on,
        )
    except OSError as e:
        return _usage(
            f"cannot listen on {args.http} or use --multicast-if {args.multicast_if}: {e.strerror or e}"
        )
    emu.state.faults.refuse_acoustics = args.refuse_acoustics
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    emu.start()
    h, p = emu.http_address
    what = f"replaying {args.replay}" if args.replay else f"plane at {args.plane:g} m"
    print(f"sonar3d15 emulator: HTTP on {h}:{p}, {what}", flush=True)
    done.wait()
    emu.stop()
    print(f"sonar3d15 emulator: stopped after {emu.sent} datagrams", flush=True)
    return 0
