"""`python -m perception --frontend oracle|depth` over Zenoh: synthetic `sim/depth` / `sim/segmentation`
RawImages (and `camera/image`) published here with a real router; frames are matched by stamp, a frame
whose partner never comes is a counted skip (`skipped_unmatched`) and never blocks the next ones."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from aquabev import stack as profile_mod
from bus import bev_grid, messages
from perception.depth_frontend import DepthFrontEnd
from tests.conftest import stop_process, wait_for
from tests.perception.test_depth_frontend import calibration, raw
from tests.perception.test_service import FRAME, Listener, frame, start


def counters(lis: Listener) -> dict[str, int]:
    with lis.lock:
        return dict(lis.health[-1].counters) if lis.health else {}


def test_oracle_frontend_matches_depth_and_segmentation_by_stamp(
    router: str, bus_client: Any, synth_data: Path
) -> None:
    man = json.loads((synth_data / "manifest.json").read_text())
    f = next(f for f in man["frames"] if (cv2.imread(str(synth_data / f["seg"]), cv2.IMREAD_UNCHANGED) == 3).any())
    depth = np.load(synth_data / f["depth"]).astype(np.float32)
    seg = cv2.imread(str(synth_data / f["seg"]), cv2.IMREAD_UNCHANGED)
    # the offline front end on the same depth and segmentation, unprojected at the tilt the service runs at
    # (its profile's [camera].tilt_deg; the embedded `sim`), not the synthetic set's own
    want = DepthFrontEnd().predict_frame(f, synth_data, tilt_deg=profile_mod.load("sim").camera.tilt_deg)
    bus = bus_client()
    lis = Listener(bus)
    proc = start(router, None, "oracle")
    try:
        base = 1_900_000_000_000_000_000
        pose = messages.NavState(stamp_ns=base, orientation=tuple(f["pose"]["orientation"]))

        def same() -> bool:
            with lis.lock:
                grids = [bev_grid.from_foxglove(g) for g in lis.grids]
            return any(all(np.array_equal(g[k], want[k]) for k in bev_grid.FIELDS) for g in grids)

        i = 0
        # the service may still be starting: keep sending the calibration, the attitude and complete frames
        end = time.monotonic() + 60
        while not same() and time.monotonic() < end:
            bus.publish("camera/calibration", calibration(man["camera"]))
            bus.publish("nav/pose", pose)
            bus.publish("sim/segmentation", raw(seg, "mono8", base + i))
            bus.publish("sim/depth", raw(depth, "32FC1", base + i))
            i += 1
            wait_for(same, 0.3)
        assert lis.grids, "no perception/bev came back"
        assert same(), "the grid differs from the offline front end on the same depth and segmentation"
        assert lis.stamps() <= {base + k for k in range(i)}  # each grid carries its frame's stamp
        assert want["target"].sum() > 0  # targets from the segmentation
        # depth whose segmentation never comes (10 Hz stamps), then one complete frame again
        lone = base + 10**10
        for k in range(8):
            bus.publish("sim/depth", raw(depth, "32FC1", lone + k * 100_000_000))
            time.sleep(0.1)
        good = lone + 2 * 10**9
        for _ in range(50):
            bus.publish("sim/segmentation", raw(seg, "mono8", good))
            bus.publish("sim/depth", raw(depth, "32FC1", good))
            if wait_for(lambda: good in lis.stamps() and counters(lis).get("skipped_unmatched", 0) >= 8, 0.5):
                break
        assert good in lis.stamps(), "a complete frame after the unmatched ones was not served"
        assert counters(lis).get("skipped_unmatched", 0) >= 8, counters(lis)
        assert not {lone + k * 100_000_000 for k in range(8)} & lis.stamps()
        assert proc.poll() is None
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "Traceback" not in out, out


def test_learned_depth_frontend_takes_targets_from_the_segmentation(router: str, bus_client: Any) -> None:
    cam = {"width": 320, "height": 180, "fx": 190.68, "fy": 190.68, "cx": 160.0, "cy": 90.0}
    seg = np.ones((180, 320), np.uint8)
    seg[130:170, 140:180] = 3
    assert FRAME.exists()
    bus = bus_client()
    lis = Listener(bus)
    proc = start(router, None, "depth")
    try:
        base = 2_000_000_000_000_000_000
        i = 0
        end = time.monotonic() + 60
        while not lis.grids and time.monotonic() < end:
            bus.publish("camera/calibration", calibration(cam))
            bus.publish("camera/image", frame(base + i))
            bus.publish("sim/segmentation", raw(seg, "mono8", base + i))
            i += 1
            wait_for(lambda: lis.grids, 0.3)
        assert lis.grids, "no perception/bev came back"
        f = bev_grid.from_foxglove(lis.grids[0])
        assert f["target"].sum() > 0 and f["observability"].sum() > 200
        assert wait_for(lambda: lis.latency, 10) and lis.latency[0].latency_ms > 0
        assert proc.poll() is None
    finally:
        out = stop_process(proc, signal.SIGTERM, 20)[1]
    assert "Traceback" not in out, out
