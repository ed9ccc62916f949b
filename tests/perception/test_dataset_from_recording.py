"""`aquabev dataset from-recording`: labels from the sonar of a simulator recording against the simulator's
geometry labels (sim_shim/truth.py GeometryLabeler, as `aquabev sim dataset` writes its geom_* arrays) for
the same poses.

The recording is the committed one of the regression tests (tests/data/regression/sim_l1.mcap: world L-1,
camera/image at 10 Hz, sonar/points at 1 Hz, nav/pose, vehicle/state). The sonar sees structure the camera
does not (other viewpoints within the window, behind what the camera sees) and none of what lies nearer than
its vertical fan reaches, so the two are compared where the sonar observed; the floors below are measured
values less a margin (docs/perception.md "Labels from the sonar").
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from aquabev.cli import main
from perception.training import dataset as ds

REPO = Path(__file__).resolve().parents[2]
RECORDING = REPO / "tests" / "data" / "regression" / "sim_l1.mcap"
STRIDE = 12
# The floors: measured 2026-12-20 on this recording (window 2 s): the sonar's structure cells against the
# geometry labels' structure cells where the sonar observed: every 6th frame precision 0.69, recall 0.86, IoU
# 0.62; every 12th (this test) 0.76, 0.83, 0.66 (59 cells in both). Targets (oyster beds, cups) are left out:
# they lie lower than the structure clearance above the seabed, so the sonar takes them for seabed (against
# structure | target: IoU 0.24).
PRECISION_FLOOR = 0.55
RECALL_FLOOR = 0.7
IOU_FLOOR = 0.5


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sonar_ds") / "ds"
    assert main(["dataset", "from-recording", str(RECORDING), "--out", str(out), "--stride", str(STRIDE)]) == 0
    return out


def test_the_dataset_is_in_the_training_format(built: Path) -> None:
    man = ds.load_manifest(built)
    assert man["labels"]["source"] == "sonar"
    assert man["splits"]["train"] and man["splits"]["val"]
    for f in man["frames"]:
        for key in ("rgb", "depth", "labels"):
            assert (built / f[key]).is_file()
        with np.load(built / f["labels"]) as z:
            assert set(z.files) == set(ds.LABEL_KEYS)
            assert z["structure"].shape == ds.grid_of(man).shape
            assert not (z["structure"].astype(bool) & ~z["observability"].astype(bool)).any()
    assert sum(np.load(built / f["labels"])["structure"].sum() for f in man["frames"]) > 0


def test_the_manifest_records_the_camera_tilt_the_recording_was_made_at(built: Path) -> None:
    """From the profile the recorder attached (sim_l1.mcap: the sim profile at 30° down); `dataset rectify`
    and training read the geometry from there (FT set it by hand at stop 23)."""
    from bus.mcap_read import recorded_profile

    prof = recorded_profile(RECORDING)
    assert prof is not None and prof["camera"]["tilt_deg"] == 30.0
    assert ds.load_manifest(built)["camera"]["tilt_deg"] == 30.0


def test_structure_agrees_with_the_simulators_geometry_labels(built: Path) -> None:
    from sim_shim import truth
    from sim_shim.config import SimConfig
    from sim_shim.simulator import Simulator

    man = json.loads((built / "manifest.json").read_text())
    sim = Simulator(SimConfig(world="L-1"), render=False)
    labeler = truth.GeometryLabeler(sim.world, sim.model)
    cfg = sim.config
    fx, fy, _cx, _cy = cfg.intrinsics()
    tp = fp = fn = 0
    try:
        for f in man["frames"]:
            p = f["pose"]["position"]
            sim.set_pose((p[0], p[1], p[2]), f["pose"]["yaw"])
            pos, r = sim.camera_pose()
            geom = labeler.labels(sim.data, pos, r, fx, fy, cfg.camera_width, cfg.camera_height)
            with np.load(built / f["labels"]) as z:
                son, seen = z["structure"].astype(bool), z["observability"].astype(bool)
            true = geom["structure"].astype(bool) & seen
            tp += int((son & true).sum())
            fp += int((son & ~true).sum())
            fn += int((~son & true).sum())
    finally:
        sim.close()
    precision, recall, iou = tp / max(tp + fp, 1), tp / max(tp + fn, 1), tp / max(tp + fp + fn, 1)
    print(
        f"sonar labels vs geometry labels: precision {precision:.3f}, recall {recall:.3f}, IoU {iou:.3f} "
        f"({tp} tp, {fp} fp, {fn} fn)"
    )
    assert tp > 30
    assert precision >= PRECISION_FLOOR
    assert recall >= RECALL_FLOOR
    assert iou >= IOU_FLOOR


def test_several_recordings_make_one_dataset_a_world_each(built: Path, tmp_path: Path) -> None:
    """Two recordings (here the same one under two names): one dataset, a train and a val world per recording,
    each with the frames the single recording gives, in the same format."""
    import shutil

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    shutil.copy(RECORDING, tmp_path / "a" / "recording.mcap")
    shutil.copy(RECORDING, tmp_path / "b" / "recording.mcap")
    out = tmp_path / "ds"
    assert main(["dataset", "from-recording", str(tmp_path / "a" / "recording.mcap"),
                 str(tmp_path / "b" / "recording.mcap"), "--out", str(out), "--stride", str(STRIDE)]) == 0
    one, two = ds.load_manifest(built), ds.load_manifest(out)
    assert two["splits"]["train"] == ["a-recording", "b-recording"]
    assert two["splits"]["val"] == ["a-recording-val", "b-recording-val"]
    assert len(two["frames"]) == 2 * len(one["frames"])
    for w in ("a-recording", "b-recording"):
        mine = [f for f in two["frames"] if f["world"] in (w, f"{w}-val")]
        assert [f["stamp_ns"] for f in mine] == [f["stamp_ns"] for f in one["frames"]]
    a = [f for f in two["frames"] if f["world"].startswith("a-")]
    b = [f for f in two["frames"] if f["world"].startswith("b-")]
    with np.load(out / a[3]["labels"]) as za, np.load(out / b[3]["labels"]) as zb:
        assert (za["structure"] == zb["structure"]).all() and (za["observability"] == zb["observability"]).all()
    assert len({f["index"] for f in two["frames"]}) == len(two["frames"])  # one index, one file per frame
    assert two["camera"] == one["camera"]


def test_a_recording_without_the_camera_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from bus import topics
    from bus.mcap_read import ReadResult, iter_messages
    from bus.recorder import McapRecorder

    src = tmp_path / "no_camera.mcap"
    rec = McapRecorder(src)
    n = 0
    for m in iter_messages(RECORDING, ReadResult()):
        if m.topic in ("sonar/points", "nav/pose", "vehicle/state") and n < 200:
            rec.write(m.topic, topics.schema_of(m.topic), m.data, m.log_time_ns)
            n += 1
    rec.close()
    assert main(["dataset", "from-recording", str(src), "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err.strip()
    assert "camera/image" in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "ds").exists()
