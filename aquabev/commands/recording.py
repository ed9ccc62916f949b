"""`aquabev record`, `aquabev recover`, `aquabev replay`: MCAP recordings of the bus."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from bus.errors import CliError, UsageError


def register(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("record", help="record the bus to an MCAP file (Ctrl-C to stop)")
    r.add_argument("out", help="output .mcap file")
    r.add_argument("--topics", nargs="+", metavar="T", help="topic names (default: every recorded catalog topic)")
    r.add_argument("--profile", default=None, help="profile of the running stack (default: sim)")
    r.set_defaults(func=record)
    c = sub.add_parser(
        "recover",
        help="copy everything readable from a truncated MCAP file into a valid, indexed one",
        description="Copy every complete message of SRC into a new chunked, indexed MCAP file DST (written to a "
        "temporary file, read back, then renamed). DST may not be SRC. Exit 2 when SRC is not an MCAP file "
        "or holds no complete message, or DST cannot be written; DST is then left as it was.",
    )
    c.add_argument("src", help="damaged .mcap")
    c.add_argument("dst", help="new .mcap (not the input)")
    c.set_defaults(func=recover)
    p = sub.add_parser("replay", help="publish a recording on the bus with its timing, driving sim/clock")
    p.add_argument("src", help=".mcap file")
    p.add_argument("--speed", type=float, default=1.0, help="time scale (2 = twice as fast)")
    p.add_argument("--topics", nargs="+", metavar="T", help="replay only these topics")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    p.add_argument("--profile", default=None, help="profile of the stack to replay into (default: sim)")
    p.set_defaults(func=replay)


def record(args: argparse.Namespace) -> int:
    from aquabev import stack as profile_mod
    from bus import topics
    from bus.record_service import RecorderService

    bad = [t for t in args.topics or [] if t not in topics.CATALOG and not topics.is_service_topic(t)]
    if bad:
        raise UsageError(f"--topics: not in the topic catalog: {', '.join(bad)}")
    prof = profile_mod.load(args.profile)
    try:
        svc = RecorderService(args.out, args.topics, config=prof)
    except OSError as e:
        raise UsageError(f"{args.out}: cannot write: {e.strerror}") from None
    return svc.run()


def recover(args: argparse.Namespace) -> int:
    from bus.mcap_read import McapReadError
    from bus.mcap_read import recover as do_recover

    if not Path(args.src).is_file():
        raise UsageError(f"{args.src}: no such file")
    try:
        n, res = do_recover(args.src, args.dst)
    except McapReadError as e:
        raise UsageError(str(e)) from None
    except Exception as e:  # nothing was renamed over DST; say so in one line, never exit 0
        what = f"{type(e).__name__}: {e}"
        raise CliError(f"recover {args.src} -> {args.dst} failed, {args.dst} not written: {what}") from None
    state = f"damaged at the end ({res.error})" if res.truncated else "complete"
    print(f"kept {n} messages from {args.src} ({state}) -> {args.dst}")
    return 0


def replay(args: argparse.Namespace) -> int:
    from aquabev import stack as profile_mod
    from bus import topics
    from bus.mcap_read import McapReadError
    from bus.session import Bus
    from sim_shim.replay import Replayer

    if not Path(args.src).is_file():
        raise UsageError(f"{args.src}: no such file")
    if args.speed <= 0:
        raise UsageError(f"--speed must be positive, found {args.speed}")
    bad = [t for t in args.topics or [] if t not in topics.CATALOG and not topics.is_service_topic(t)]
    if bad:
        raise UsageError(f"--topics: not in the topic catalog: {', '.join(bad)}")
    prof = profile_mod.load(args.profile)
    with Bus.open(prof.bus) as bus:
        bus.declare_alive("replay")
        rep = Replayer(bus, args.src, args.speed, args.topics, args.loop, args.start)

        def on_signal(*_: object) -> None:
            rep.stopped = True

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        try:
            rep.run()
        except McapReadError as e:
            raise UsageError(str(e)) from None
    print(f"replayed {rep.sent} messages", file=sys.stderr)
    return 0
