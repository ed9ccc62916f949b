"""A minimal real service on the Service base (liveliness, health, logs) for launcher/status tests.

Publishes nav/pose at 20 Hz so rate checks and recordings have something to see."""

from __future__ import annotations

import os
import sys

from bus import messages
from bus.service import Service


class IdleService(Service):
    publishes = ("nav/pose",)


def main() -> int:
    svc = IdleService(os.environ.get("AQUABEV_SERVICE", "idle"))
    n = [0]

    def tick() -> None:
        n[0] += 1
        svc.publish("nav/pose", messages.NavState(stamp_ns=svc.clock.now_ns(), position=(float(n[0]), 0.0, 0.0)))

    svc.every(0.05, tick, wall=True)
    return svc.run()


if __name__ == "__main__":
    sys.exit(main())
