"""The live view relays bus topics to a Foxglove WebSocket client (protocol foxglove.sdk.v1)."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time

from bus import messages
from tests.conftest import REPO, child_env, free_port, wait_for


async def advertised(port: int, want: set[str], timeout: float = 20) -> dict[str, dict]:
    import websockets

    seen: dict[str, dict] = {}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not want <= set(seen):
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=1)
            except TimeoutError:
                continue
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        seen[ch["topic"]] = ch
    return seen


def test_view_relays_bus_topics(router, bus_client):
    port = free_port()
    view = subprocess.Popen(
        [sys.executable, "-m", "aquabev", "view", "--port", str(port)],
        cwd=REPO,
        env=child_env(router),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert "Foxglove: open" in view.stdout.readline()
        bus = bus_client()
        assert wait_for(lambda: True, 0.5)
        for i in range(20):
            bus.publish("nav/pose", messages.NavState(stamp_ns=i))
            bus.publish("mission/status", messages.MissionStatus(stamp_ns=i, state="IDLE"))
            time.sleep(0.05)
        seen = asyncio.run(advertised(port, {"nav/pose", "mission/status"}))
        assert seen["nav/pose"]["schemaName"] == "aquabev.NavState"
        assert seen["nav/pose"]["encoding"] == "json"
        assert seen["mission/status"]["schemaEncoding"] == "jsonschema"
    finally:
        view.terminate()
        assert view.wait(15) == 0
