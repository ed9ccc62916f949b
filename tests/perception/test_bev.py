"""The inference core: good frames become a Grid on the bus grid, bad frames and bad models fail clearly."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from bus import bev_grid
from perception.bev import BevCore, BevModel, FrameError, ModelError, decode_jpeg


def jpeg_msg(img: np.ndarray, stamp_ns: int = 1_700_000_000_123_456_789, fmt: str = "jpeg") -> CompressedImage:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    assert ok
    m = CompressedImage(frame_id="camera", format=fmt, data=buf.tobytes())
    m.timestamp.FromNanoseconds(stamp_ns)
    return m


def test_a_frame_becomes_a_grid_stamped_with_the_image_time(tiny_onnx: Path) -> None:
    core = BevCore(BevModel(tiny_onnx, threads=1))
    img = np.random.default_rng(0).integers(0, 256, (72, 128, 3), dtype=np.uint8)
    g = core.process(jpeg_msg(img))
    assert g.timestamp.ToNanoseconds() == 1_700_000_000_123_456_789
    f = bev_grid.from_foxglove(g)
    assert sorted(f) == sorted(bev_grid.FIELDS)
    for v in f.values():
        assert v.shape == bev_grid.DEFAULT_GRID.shape and np.all((v >= 0) & (v <= 1))
    # outside the camera's fan the model is certain nothing is there
    assert float(f["structure"][~bev_grid.DEFAULT_GRID.in_fov()].max()) < 1e-4


def test_bad_frames_raise_frame_errors_with_a_reason(tiny_onnx: Path) -> None:
    core = BevCore(BevModel(tiny_onnx, threads=1))
    good = jpeg_msg(np.zeros((72, 128, 3), np.uint8))
    corrupt = CompressedImage(format="jpeg", data=good.data[: len(good.data) // 3] + b"\x00" * 50)
    cases = {
        "corrupt_jpeg": CompressedImage(format="jpeg", data=b"\xff\xd8 garbage"),
        "wrong_size": jpeg_msg(np.zeros((100, 160, 3), np.uint8)),
        "wrong_format": jpeg_msg(np.zeros((72, 128, 3), np.uint8), fmt="png"),
    }
    for reason, msg in cases.items():
        with pytest.raises(FrameError) as e:
            core.process(msg)
        assert e.value.reason == reason
    with pytest.raises(FrameError):
        decode_jpeg(b"")
    try:  # a truncated JPEG may decode partially (libjpeg pads it) or fail; never anything else
        core.process(corrupt)
    except FrameError as e:
        assert e.reason == "corrupt_jpeg"


def test_bad_model_files_raise_model_errors(tmp_path: Path, tiny_onnx: Path) -> None:
    with pytest.raises(ModelError, match="no such model file"):
        BevModel(tmp_path / "absent.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x08\x07 definitely not protobuf of a model" * 10)
    with pytest.raises(ModelError, match="not a valid ONNX model"):
        BevModel(junk)
    import onnx

    m = onnx.load(str(tiny_onnx))
    for key, value, match in [
        ("aquabev.version", "7", "contract version"),
        ("aquabev.grid", '{"x_max_m": 5.0}', "differs from the bus grid"),
        ("aquabev.fields", '["occupancy"]', "lacks fields"),
    ]:
        bad = onnx.ModelProto()
        bad.CopyFrom(m)
        for p in bad.metadata_props:
            if p.key == key:
                p.value = value
        path = tmp_path / f"bad_{key}.onnx"
        onnx.save(bad, str(path))
        with pytest.raises(ModelError, match=match):
            BevModel(path)


def test_frontends_pick_the_shipped_models() -> None:
    from perception.config import PerceptionConfig

    # the tgt arm, picked on validation; the capacity sweep names its candidates tgt-<width>_<input>
    assert BevModel(PerceptionConfig().model_path(), threads=1).info.arm.split("-")[0] == "tgt"
    assert BevModel(PerceptionConfig(frontend="aquabev").model_path(), threads=1).info.arm == "base"
    assert PerceptionConfig(frontend="depth").model_path().name == "depth_net.onnx"
