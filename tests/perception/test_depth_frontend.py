"""The depth front end: true depth of a generated scene lands where the labels say, pitch included."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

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


def raw(arr: np.ndarray, encoding: str, stamp_ns: int, pad: int = 0):  # type: ignore[no-untyped-def]
    """A foxglove.RawImage of `arr`, rows padded by `pad` bytes (step > width * itemsize)."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    b = np.ascontiguousarray(arr).view(np.uint8).reshape(arr.shape[0], -1)
    b = np.pad(b, ((0, 0), (0, pad)))
    m = RawImage(width=arr.shape[1], height=arr.shape[0], encoding=encoding, step=b.shape[1], data=b.tobytes())
    m.timestamp.FromNanoseconds(stamp_ns)
    return m


def calibration(cam: dict[str, float]):  # type: ignore[no-untyped-def]
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration

    cal = CameraCalibration(width=int(cam["width"]), height=int(cam["height"]))
    cal.K.extend([cam["fx"], 0.0, cam["cx"], 0.0, cam["fy"], cam["cy"], 0.0, 0.0, 1.0])
    return cal


def test_raw_images_decode_with_row_padding_and_refuse_other_formats() -> None:
    from perception.bev import FrameError
    from perception.depth_live import decode_raw

    d = np.arange(12, dtype=np.float32).reshape(3, 4) / 4
    assert np.array_equal(decode_raw(raw(d, "32FC1", 1, pad=8), "32FC1"), d)
    s = np.array([[0, 1, 2], [3, 2, 1]], np.uint8)
    assert np.array_equal(decode_raw(raw(s, "mono8", 1, pad=1), "mono8"), s)
    with pytest.raises(FrameError, match="encoding 'mono8'") as e:
        decode_raw(raw(s, "mono8", 1), "32FC1")
    assert e.value.reason == "wrong_format"
    short = raw(d, "32FC1", 1)
    short.data = short.data[:-4]
    with pytest.raises(FrameError, match="bytes") as e:
        decode_raw(short, "32FC1")
    assert e.value.reason == "wrong_format"


def test_oracle_core_on_raw_images_equals_the_offline_front_end(synth_data: Path) -> None:
    from bus import bev_grid
    from perception.depth_live import DepthBevCore

    man = json.loads((synth_data / "manifest.json").read_text())
    cam = man["camera"]
    core = DepthBevCore(DepthFrontEnd(), oracle=True)
    hits = 0
    for f in man["frames"][:4]:
        depth = np.load(synth_data / f["depth"]).astype(np.float32)
        seg = cv2.imread(str(synth_data / f["seg"]), cv2.IMREAD_UNCHANGED)
        msgs = {"depth": raw(depth, "32FC1", 77), "segmentation": raw(seg, "mono8", 77)}
        g = core.process(msgs, calibration(cam), f["pose"]["orientation"])
        assert g.timestamp.ToNanoseconds() == 77
        got = bev_grid.from_foxglove(g)
        want = DepthFrontEnd().predict_frame(f, synth_data)
        for k in bev_grid.FIELDS:
            assert np.array_equal(got[k], want[k]), k
        hits += int(got["target"].sum() > 0)
    assert hits >= 1  # the segmentation's targets reach the grid


def test_learned_depth_core_takes_targets_from_the_segmentation() -> None:
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from bus import bev_grid
    from perception.bev import FrameError
    from perception.depth_live import DepthBevCore
    from tests.conftest import REPO

    core = DepthBevCore(DepthFrontEnd(REPO / "perception/models/depth_net.onnx", threads=1))
    img = CompressedImage(format="jpeg", data=(REPO / "tests/data/perception/E-2_000154.jpg").read_bytes())
    img.timestamp.FromNanoseconds(42)
    cam = {"width": 320, "height": 180, "fx": 190.68, "fy": 190.68, "cx": 160.0, "cy": 90.0}
    seg = np.ones((180, 320), np.uint8)  # seabed everywhere ...
    seg[130:170, 140:180] = 3  # ... and a target low in the middle of the image
    f = bev_grid.from_foxglove(
        core.process({"image": img, "segmentation": raw(seg, "mono8", 42)}, calibration(cam), (0.0, 0.0, 0.0, 1.0))
    )
    assert f["observability"].sum() > 200 and f["target"].sum() > 0
    rows, cols = np.nonzero(f["target"])
    assert abs(cols.mean() - 32) < 6  # straight ahead (the grid's centre column)
    none = bev_grid.from_foxglove(
        core.process(
            {"image": img, "segmentation": raw(np.ones_like(seg), "mono8", 42)}, calibration(cam), (0.0, 0.0, 0.0, 1.0)
        )
    )
    assert none["target"].sum() == 0
    small = dict(cam, width=160, height=90)
    with pytest.raises(FrameError) as e:
        core.process({"image": img, "segmentation": raw(seg, "mono8", 42)}, calibration(small), (0, 0, 0, 1))
    assert e.value.reason == "wrong_size"
    with pytest.raises(FrameError) as e:
        core.process({"image": img, "segmentation": raw(seg[:90], "mono8", 42)}, calibration(cam), (0, 0, 0, 1))
    assert e.value.reason == "wrong_size"
