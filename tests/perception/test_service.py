"""`python -m perception` end to end over Zenoh: a real router, the service as its own process, the shipped
model on a recorded frame in, grids out (compared with a committed reference); bad frames are counted
skips and a missing model recovers when the file appears.

References change only by an explicit run: AQUABEV_UPDATE_REFS=1 pytest tests/perception/test_service.py
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from bus import bev_grid
from tests.conftest import REPO, child_env, stop_process, wait_for
from tests.perception.test_bev import jpeg_msg

DATA = REPO / "tests/data/perception"
FRAME = DATA / "E-2_000154.jpg"  # a test-world frame of aquabev-v1 (never trained on)
REFERENCE = DATA / "E-2_000154_reference.npz"  # the shipped model's fields on it
SHIPPED = REPO / "perception/models/aquabev_nav.onnx"


class Listener:
    def __init__(self, bus: Any):
        self.lock = threading.Lock()
        self.grids: list[Any] = []
        self.latency: list[Any] = []
        self.health: list[Any] = []
        bus.subscribe("perception/bev", lambda _n, m, _t: self._add(self.grids, m))
        bus.subscribe("perception/latency", lambda _n, m, _t: self._add(self.latency, m))
        bus.subscribe("perception/health", lambda _n, m, _t: self._add(self.health, m))

    def _add(self, box: list[Any], m: Any) -> None:
        with self.lock:
            box.append(m)

    def stamps(self) -> set[int]:
        with self.lock:
            return {g.timestamp.ToNanoseconds() for g in self.grids}


def start(endpoint: str, model: Path | None, frontend: str | None = None) -> subprocess.Popen[str]:
    args = (["--model", str(model)] if model else []) + (["--frontend", frontend] if frontend else [])
    return subprocess.Popen(
        [sys.executable, "-m", "perception", *args],
        cwd=REPO,
        env=child_env(endpoint),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def send_until(bus: Any, msg_for: Any, done: Any, timeout_s: float = 60.0) -> bool:
    """Publish frames (every 0.3 s) until done() holds: the service may still be starting."""
    end = time.monotonic() + timeout_s
    i = 0
    while time.monotonic() < end:
        bus.publish("camera/image", msg_for(i))
        i += 1
        if wait_for(done, timeout_s=0.3):
            return True
    return False


def frame(stamp_ns: int) -> CompressedImage:
    m = CompressedImage(frame_id="camera", format="jpeg", data=FRAME.read_bytes())
    m.timestamp.FromNanoseconds(stamp_ns)
    return m


def test_service_turns_a_recorded_frame_into_the_reference_grid(router: str, bus_client: Any) -> None:
    bus = bus_client()
    lis = Listener(bus)
    proc = start(router, SHIPPED)
    try:
        base = 1_800_000_000_000_000_000
        assert send_until(bus, lambda i: frame(base + i), lambda: lis.grids), "no perception/bev came back"
        assert lis.stamps() <= {base + i for i in range(1000)}  # stamped with the image's own time
        fields = bev_grid.from_foxglove(lis.grids[0])
        assert set(fields) == set(bev_grid.FIELDS)
        if os.environ.get("AQUABEV_UPDATE_REFS"):
            np.savez_compressed(REFERENCE, **fields)
        ref = np.load(REFERENCE)
        for k in bev_grid.FIELDS:
            np.testing.assert_allclose(fields[k], ref[k], atol=1e-4, err_msg=k)
        lbl = np.load(DATA / "E-2_000154_labels.npz")
        obs = lbl["observability"] > 0
        seen = (fields["observability"] > 0.5) == obs
        assert seen.mean() > 0.8  # the real model, not noise: it knows what the camera saw
        assert wait_for(lambda: lis.latency, 10) and lis.latency[0].latency_ms > 0
        # bad frames: counted skips; the service keeps serving
        bus.publish("camera/image", CompressedImage(format="jpeg", data=b"\xff\xd8 not a jpeg"))
        time.sleep(0.5)
        bus.publish("camera/image", jpeg_msg(np.zeros((90, 160, 3), np.uint8), base + 5000))
        time.sleep(0.5)
        good = base + 9999
        assert send_until(bus, lambda i: frame(good), lambda: good in lis.stamps(), 30)

        def counted() -> bool:
            with lis.lock:
                c = lis.health[-1].counters if lis.health else {}
            return c.get("skipped_corrupt_jpeg", 0) >= 1 and c.get("skipped_wrong_size", 0) >= 1

        assert wait_for(counted, 15), lis.health[-1:] if lis.health else "no health"
        assert base + 5000 not in lis.stamps()
        assert proc.poll() is None
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "Traceback" not in out, out


def test_missing_model_is_an_error_state_that_recovers(router: str, bus_client: Any, tmp_path: Path) -> None:
    model = tmp_path / "later.onnx"
    bus = bus_client()
    lis = Listener(bus)
    proc = start(router, model)
    try:

        def skipped() -> bool:
            with lis.lock:
                h = lis.health[-1] if lis.health else None
            return bool(
                h
                and h.state == "error"
                and h.counters.get("skipped_no_model", 0) >= 1
                and "no such model file" in h.last_error
            )

        assert send_until(bus, lambda i: frame(1000 + i), skipped, 30), lis.health[-1:]
        assert not lis.grids and proc.poll() is None
        shutil.copy(SHIPPED, model)  # the retry (model_retry_s) picks it up
        assert send_until(bus, lambda i: frame(2000 + i), lambda: lis.grids, 60)
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "no such model file" in out and "Traceback" not in out
