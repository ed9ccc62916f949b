"""`aquabev view`: serve the bus to Foxglove (desktop app or browser) on localhost."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

LAYOUT = Path(__file__).resolve().parents[2] / "config" / "foxglove-layout.json"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="serve the live bus to Foxglove over WebSocket (localhost)")
    p.add_argument("--profile", default=None, help="profile of the running stack (default: sim)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765)")
    p.set_defaults(func=view)


def view(args: argparse.Namespace) -> int:
    import foxglove

    from aquabev import stack as profile_mod
    from aquabev.viewer import BusRelay
    from bus.errors import CliError
    from bus.session import Bus

    prof = profile_mod.load(args.profile)
    with Bus.open(prof.bus) as bus:
        ctx = foxglove.Context()
        try:
            server = foxglove.start_server(name="aquabev", host=args.host, port=args.port, context=ctx)
        except Exception as e:  # the SDK raises its own error types for a busy port
            raise CliError(f"cannot serve on {args.host}:{args.port}: {e}", 2) from None
        relay = BusRelay(bus, ctx)
        relay.start()
        print(f"Foxglove: open ws://{args.host}:{server.port} (layout: {LAYOUT})", flush=True)
        done = threading.Event()
        signal.signal(signal.SIGINT, lambda *_: done.set())
        signal.signal(signal.SIGTERM, lambda *_: done.set())
        done.wait()
        server.stop()
    return 0
