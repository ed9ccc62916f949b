"""A Zenoh router in a Python session (mode "router"), as the launcher runs it; `python -m bus.router`."""

from __future__ import annotations

import threading
from typing import Any

from bus.config import BusConfig
from bus.node import Invocation, Node, run
from bus.session import open_session


class Router:
    def __init__(self, cfg: BusConfig, listen: list[str] | None = None):
        self.cfg = cfg
        self.session = open_session(cfg, role="router", listen=listen)

    def close(self) -> None:
        self.session.close()


class RouterNode(Node):
    """`python -m bus.router`: the router as a node of bus/node.py (the launcher embeds `Router` instead)."""

    command = "bus.router"
    description = "Run the stack's Zenoh router."

    def __init__(self, config: Any):
        self.config = config
        self.router = Router(config.bus)
        self._done = threading.Event()

    @classmethod
    def create(cls, inv: Invocation, bus: Any, clock: Any, config: Any) -> RouterNode:
        return cls(config)

    def run(self) -> int:
        print(f"router listening on {self.config.bus.router}", flush=True)
        try:
            self._done.wait()
        finally:
            self.router.close()
        return 0

    def stop(self) -> None:
        self._done.set()


if __name__ == "__main__":
    raise SystemExit(run(RouterNode))
