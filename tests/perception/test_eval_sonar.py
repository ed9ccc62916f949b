"""`aquabev eval sonar`: predicted BEV structure against the synchronized sonar of a recording.

A synthetic scene written with the real recorder (bus/recorder.py): a vehicle holding a pose, a box of sonar
returns standing on a flat floor ahead, the floor's own returns further out, the mounts on `tf`. The expected
BEV cells are computed here from the mounts by hand (camera 0.235 m, sonar 0.25 m forward: a return at sonar
x lands 0.015 m further in the bev frame), independently of the evaluation's frame chain.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

from aquabev.cli import main
from bus import bev_grid, codec, frames, topics
from bus.bev_grid import DEFAULT_GRID
from bus.messages import NavState, VehicleState
from bus.recorder import McapRecorder

T0 = 1_700_000_000_000_000_000
POS = (3.0, -2.0, 2.0)  # NED
YAW = 0.4
ALTITUDE = 1.5  # the floor at 3.5 m depth, 1.4 m below the sonar


def _cloud(stamp: int, pts: np.ndarray) -> PointCloud:
    pc = PointCloud(frame_id="sonar", point_stride=12, data=np.ascontiguousarray(pts, "<f4").tobytes())
    pc.timestamp.FromNanoseconds(stamp)
    pc.pose.orientation.w = 1.0
    for i, k in enumerate("xyz"):
        pc.fields.append(PackedElementField(name=k, offset=4 * i, type=PackedElementField.FLOAT32))
    return pc


def _tf(stamp: int) -> FrameTransforms:
    tf = FrameTransforms()
    for child, xyz in (("camera", (0.235, 0.0, 0.0)), ("sonar", (0.25, 0.0, 0.10))):
        t = tf.transforms.add(parent_frame_id="base_link", child_frame_id=child)
        t.timestamp.FromNanoseconds(stamp)
        t.translation.x, t.translation.y, t.translation.z = xyz
        t.rotation.w = 1.0
    return tf


def _scene_points() -> np.ndarray:
    """A 0.6 × 1.0 m box front and top (sonar frame, 0.3 m tall over the floor 1.4 m below) and floor returns."""
    ys = np.arange(-0.5, 0.5, 0.02) + 0.005
    box = [(x, y, z) for x in 2.535 + 0.1 * np.arange(6) for y in ys for z in (1.1, 1.2)]
    floor = [(r * math.cos(a), r * math.sin(a), 1.4) for r in np.arange(4.0, 6.0, 0.05)
             for a in np.radians(np.arange(-30, 30, 1.0))]
    return np.array(box + floor, float)


def expected_cells() -> np.ndarray:
    """The box's cells in the bev frame, by hand: x + 0.015 (the sonar sits 1.5 cm ahead of the camera)."""
    g = DEFAULT_GRID
    out = np.zeros(g.shape, bool)
    for x, y, z in _scene_points():
        if z < 1.3:
            out[int((x + 0.015) // g.cell_m), int((y + g.y_half_m) // g.cell_m)] = True
    return out


def _write(path: Path, structure: np.ndarray | None, skip: str = "") -> Path:
    rec = McapRecorder(path)

    def put(topic: str, msg, stamp: int) -> None:  # type: ignore[no-untyped-def]
        if topic != skip:
            rec.write(topic, topics.schema_of(topic), codec.encode(topic, msg)[0], stamp)

    q = frames.quat_from_euler(0.0, 0.0, YAW)
    pts = _scene_points()
    for k in range(41):  # 2 s: pose at 20 Hz, BEV at 10 Hz, sonar at 5 Hz
        t = T0 + k * 50_000_000
        put("nav/pose", NavState(stamp_ns=t, position=POS, orientation=q, yaw=YAW), t)
        put("vehicle/state", VehicleState(stamp_ns=t, depth_m=POS[2], altitude_m=ALTITUDE), t)
        if k % 10 == 0:
            put("tf", _tf(t), t)
        if k % 4 == 0:
            put("sonar/points", _cloud(t, pts), t)
        if k % 2 == 0 and structure is not None:
            z = np.zeros(DEFAULT_GRID.shape, np.float32)
            fields = {"structure": structure.astype(np.float32), "target": z, "observability": z + 1}
            put("perception/bev", bev_grid.to_foxglove(fields, t), t)
    rec.close()
    return path


def _eval(path: Path, out: Path, capsys: pytest.CaptureFixture[str], figures: int = 0) -> dict:
    assert main(["eval", "sonar", str(path), "--out", str(out), "--figures", str(figures)]) == 0
    capsys.readouterr()
    return json.loads((out / "sonar_eval.json").read_text())


def test_prediction_equal_to_the_sonar_scores_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cells = expected_cells()
    s = _eval(_write(tmp_path / "a.mcap", cells), tmp_path / "out", capsys, figures=1)
    o = s["overall"]
    assert s["frames_scored"] == 21 and s["mounts"]["source"] == "tf"
    assert o["iou"] == pytest.approx(1.0) and o["precision"] == pytest.approx(1.0) and o["recall"] == 1.0
    assert o["sonar_cells"] == 21 * int(cells.sum())  # the floor returns are not structure
    bins = {tuple(b["range_m"]): b for b in s["by_range"]}
    assert bins[(2.0, 3.0)]["iou"] == pytest.approx(1.0) and bins[(4.0, 5.0)]["sonar_cells"] == 0
    assert (tmp_path / "out" / "sonar_eval.md").read_text().count("|") > 20
    assert len(list((tmp_path / "out").glob("frame_*.png"))) == 1


def test_prediction_shifted_by_a_range_bin_scores_lower(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shifted = np.roll(expected_cells(), 10, axis=0)  # 1 m further out
    s = _eval(_write(tmp_path / "b.mcap", shifted), tmp_path / "out", capsys)
    o = s["overall"]
    assert o["iou"] < 0.5 and o["recall"] < 0.5
    bins = {tuple(b["range_m"]): b for b in s["by_range"]}
    assert bins[(4.0, 5.0)]["predicted_cells"] > 0 and bins[(4.0, 5.0)]["sonar_cells"] == 0


@pytest.mark.parametrize("skip", ["sonar/points", "nav/pose", "perception/bev"])
def test_a_missing_topic_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], skip: str) -> None:
    path = _write(tmp_path / "c.mcap", expected_cells(), skip=skip)
    assert main(["eval", "sonar", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert skip in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_not_a_recording_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x.mcap").write_text("not mcap")
    assert main(["eval", "sonar", str(tmp_path / "x.mcap")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert main(["eval", "sonar", str(tmp_path / "none.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err


def test_a_seabed_rising_ahead_is_not_structure() -> None:
    """The floor rises 0.6 m over the 4–10 m the sonar sees (more than the clearance above the under-vehicle
    depth): its returns stay seabed, a 0.3 m block on it is structure. (With the ground band starting at the
    clearance, the fit kept the under-vehicle depth and the whole slope was structure.)"""
    from perception import sonar_eval

    under = 4.0  # NED depth of the floor under the vehicle
    n, e = np.meshgrid(np.arange(4.0, 10.0, 0.1), np.arange(-3.0, 3.0, 0.1))
    n, e = n.ravel(), e.ravel()
    floor = under - 0.1 * n  # shallower ahead
    block = (n > 6.0) & (n < 6.5) & (np.abs(e) < 0.3)
    z = floor - np.where(block, 0.3, 0.0)
    world = np.stack([n, e, z], axis=1)
    h = sonar_eval.height_above_floor(world, np.array([0.0, 0.0, 2.5]), under, sonar_eval.CLEARANCE_M)
    structure = h >= sonar_eval.CLEARANCE_M
    assert not structure[~block].any()
    assert structure[block].all()
