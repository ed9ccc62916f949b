"""A second process for bus tests: publishes every sample message, serves two queryables, then waits.

Run as `python -m tests.peers.sample_peer` with AQUABEV_ROUTER set; prints READY when declared.
"""

from __future__ import annotations

import sys
import time

from aquabev import stack as profile_mod
from bus.session import Bus
from tests.peers.samples import samples


def main() -> int:
    prof = profile_mod.load("sim")
    with Bus.open(prof.bus) as bus:
        bus.declare_alive("peer")

        def status(body: dict) -> dict:
            return {"ok": True, "echo": body}

        def start(body: dict) -> dict:
            raise PermissionError("preflight failed: no pose")

        bus.queryable("mission/cmd/status", status)
        bus.queryable("mission/cmd/start", start)
        msgs = samples()
        for t in msgs:
            bus.publisher(t)
        print("READY", flush=True)
        sys.stdin.readline()  # the test says when it is subscribed
        for t, msg in msgs.items():
            bus.publish(t, msg)
        print("SENT", flush=True)
        sys.stdin.readline()
        time.sleep(0.1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
