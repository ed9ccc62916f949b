"""A Zenoh router in a Python session (mode "router"), as the launcher runs it; `python -m bus.router`."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from bus import profile as profile_mod
from bus.config import BusConfig
from bus.session import BusError, open_session


class Router:
    def __init__(self, cfg: BusConfig, listen: list[str] | None = None):
        self.cfg = cfg
        self.session = open_session(cfg, role="router", listen=listen)

    def close(self) -> None:
        self.session.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bus.router", description="Run the stack's Zenoh router.")
    ap.add_argument("--profile", default=None, help="profile name or path (default: $AQUABEV_PROFILE or sim)")
    args = ap.parse_args(argv)
    try:
        prof = profile_mod.load(args.profile)
        router = Router(prof.bus)
    except (profile_mod.ProfileError, BusError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print(f"router listening on {prof.bus.router}", flush=True)
    done.wait()
    router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
