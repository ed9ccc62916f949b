"""The depth front end: true depth of a generated scene lands where the labels say, pitch included."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from bus import frames
from bus.bev_grid import DEFAULT_GRID
from perception.depth_frontend import DepthFrontEnd, level_rotation
from perception.training import evaluate as E


def test_level_rotation_removes_pitch_but_not_heading() -> None:
    q = frames.quat_from_euler(0.0, math.radians(-30), math.radians(50))  # nose down 30°, heading 50°
    ray = level_rotation(q) @ np.array([0.0, 0.0, 1.0])  # the optical axis
    assert np.allclose(ray, [math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))], atol=1e-9)
    right = level_rotation(q) @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(right, [0.0, 1.0, 0.0], atol=1e-9)


def test_oracle_depth_reproduces_the_labels(synth_data: Path) -> None:
    man = json.loads((synth_data / "manifest.json").read_text())
    fe = DepthFrontEnd()
    near = []
    for f in man["frames"][:6]:
        out = fe.predict_frame(f, synth_data)
        lbl = E.read_labels(synth_data, f)
        obs_iou = ((out["observability"] > 0) & (lbl["observability"] > 0)).sum() / (
            ((out["observability"] > 0) | (lbl["observability"] > 0)).sum()
        )
        assert obs_iou > 0.6
        for k in ("structure", "target"):
            pred = out[k] > 0
            if lbl[k].any() and pred.any():
                dist = cv2.distanceTransform((lbl[k] == 0).astype(np.uint8), cv2.DIST_L2, 5)
                near.append(float((dist[pred] <= 2.5).mean()))
            assert not (pred & ~DEFAULT_GRID.in_fov()).any()
    assert len(near) >= 4 and np.mean(near) > 0.8, near


def test_water_only_depth_gives_empty_fields() -> None:
    cam = {"width": 64, "height": 36, "fx": 38.0, "fy": 38.0, "cx": 32.0, "cy": 18.0}
    out = DepthFrontEnd().fields(np.zeros((36, 64), np.float32), None, cam, (0.0, 0.0, 0.0, 1.0))
    assert all(float(v.sum()) == 0.0 for v in out.values())


def test_live_depth_core_on_a_recorded_frame() -> None:
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from bus import bev_grid
    from perception.bev import FrameError
    from perception.depth_frontend import DepthBevCore
    from tests.conftest import REPO

    core = DepthBevCore(DepthFrontEnd(REPO / "perception/models/depth_net.onnx", threads=1))
    img = CompressedImage(format="jpeg", data=(REPO / "tests/data/perception/E-2_000154.jpg").read_bytes())
    img.timestamp.FromNanoseconds(42)
    cal = CameraCalibration(width=320, height=180)
    cal.K.extend([190.68, 0.0, 160.0, 0.0, 190.68, 90.0, 0.0, 0.0, 1.0])
    g = core.process(img, cal, (0.0, 0.0, 0.0, 1.0))
    f = bev_grid.from_foxglove(g)
    assert g.timestamp.ToNanoseconds() == 42
    assert f["observability"].sum() > 200 and f["target"].sum() == 0  # no segmentation on the bus
    small = CameraCalibration(width=160, height=90)
    small.K.extend([95.0, 0.0, 80.0, 0.0, 95.0, 45.0, 0.0, 0.0, 1.0])
    try:
        core.process(img, small, (0.0, 0.0, 0.0, 1.0))
        raise AssertionError("a frame of another size than the calibration must be refused")
    except FrameError as e:
        assert e.reason == "wrong_size"
