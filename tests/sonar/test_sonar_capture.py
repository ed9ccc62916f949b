"""The real Sonar 3D-15 capture (ship_short.sonar, Water Linked, MIT): decoding, points, inspect, to-mcap."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sonar_driver import points  # noqa: E402
from sonar_driver.decode import decode_datagram, iter_stream  # noqa: E402
from sonar_driver.range_messages import SonarCore  # noqa: E402
from tests.sonar.sonar_helpers import CAPTURE, capture_bytes, capture_packets  # noqa: E402


def test_capture_has_12_packets_6_range_images_with_the_fact_sheet_values() -> None:
    recs = list(iter_stream(capture_bytes()))
    assert len(recs) == 12 and all(r.packet.ok for r in recs)
    ranges = [r.packet.image for r in recs if r.packet.kind == "range_image"]
    bitmaps = [r.packet.image for r in recs if r.packet.kind == "bitmap"]
    assert len(ranges) == 6 and len(bitmaps) == 6
    assert [im.sequence_id for im in ranges] == list(range(4448, 4454))
    assert [im.sequence_id for im in bitmaps] == list(range(4448, 4454))
    for im in ranges:
        assert (im.width, im.height) == (256, 64) and im.pixels.shape == (64, 256)
        assert im.scale_m == 50 / 65536
        assert (im.fov_h_deg, im.fov_v_deg) == (90.0, 40.0)
        assert im.range_m == 15.0 and im.speed_of_sound == 1491.0 and im.frequency == 5
        assert 10037 <= im.valid_pixels <= 10976
        assert int(im.pixels[im.pixels > 0].min()) >= 2266 and int(im.pixels.max()) <= 16482
    assert ranges[0].device_time_ns == 1716815835_840639990
    assert recs[0].length == 16575


def test_each_datagram_decodes_alone_as_wlsonar_does() -> None:
    from wlsonar import range_image_protocol as rip

    for raw in capture_packets():
        ours = decode_datagram(raw)
        ref = rip.unpackb(raw)
        assert ours.ok and ours.image is not None and ours.protocol == 2
        assert ours.image.sequence_id == ref.header.sequence_id
        if isinstance(ref, rip.RangeImage):
            assert ours.image.pixels.reshape(-1).tolist() == list(ref.image_pixel_data)
        else:
            assert ours.image.pixels.tobytes() == ref.image_pixel_data


def _expected_point(
    v: int, px: int, py: int, w: int, h: int, fov_h: float, fov_v: float, scale: float
) -> tuple[float, float, float, float]:
    # The fact sheet's formula, written out per pixel with math (not the numpy code under test).
    r = v * scale
    yaw = math.radians(px / (w - 1) * fov_h - fov_h / 2)
    pitch = math.radians(py / (h - 1) * fov_v - fov_v / 2)
    return (r * math.cos(pitch) * math.cos(yaw), r * math.cos(pitch) * math.sin(yaw), -r * math.sin(pitch), r)


def test_point_cloud_of_one_image_matches_an_independent_computation() -> None:
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from wlsonar import range_image_protocol as rip

    raw_ri, raw_bm = capture_packets()[2:4]  # shot 4449
    ref = rip.unpackb(raw_ri)
    ref_bm = rip.unpackb(raw_bm)
    img, bm = decode_datagram(raw_ri).image, decode_datagram(raw_bm).image
    assert img is not None and bm is not None
    pc = points.point_cloud(img, 123, bm)
    pc = PointCloud.FromString(pc.SerializeToString())  # what a subscriber gets
    assert pc.frame_id == "sonar" and pc.point_stride == 20
    assert [f.name for f in pc.fields] == ["x", "y", "z", "range", "strength"]
    assert [f.offset for f in pc.fields] == [0, 4, 8, 12, 16]
    got = np.frombuffer(pc.data, dtype="<f4").reshape(-1, 5)
    w, h = ref.width, ref.height
    expected = []
    for i, v in enumerate(ref.image_pixel_data):
        if v:
            px, py = i % w, i // w
            x, y, z, r = _expected_point(v, px, py, w, h, ref.fov_horizontal, ref.fov_vertical, ref.image_pixel_scale)
            s = ref_bm.image_pixel_data[i]
            expected.append((x, y, z, r, round(30 * 10 ** (s / 100)) if s else 0))
    exp = np.array(expected)
    assert got.shape == exp.shape == (10204, 5)
    np.testing.assert_allclose(got[:, :4], exp[:, :4], atol=1e-5, rtol=1e-6)
    np.testing.assert_allclose(got[:, 4], exp[:, 4], rtol=1e-6)
    # Row 0 is the lowest elevation: its points lie below the sonar (z down > 0); column 0 is leftmost.
    first_row = [i for i, v in enumerate(ref.image_pixel_data) if v and i < w]
    if first_row:
        assert got[0, 2] > 0
    # Spot check against wlsonar's own converter too.
    xyz = [p for p in wlsonar_xyz(ref) if p is not None]
    np.testing.assert_allclose(got[:, :3], np.array(xyz), atol=1e-5)


def wlsonar_xyz(ri: object) -> list:
    import wlsonar

    return wlsonar.range_image_to_xyz(ri)  # type: ignore[arg-type]


def test_core_publishes_range_images_and_points_with_mapped_stamps() -> None:
    from bus.messages import RangeImage

    core = SonarCore()
    recv0 = 2_000_000_000_000_000_000
    out = []
    for k, raw in enumerate(capture_packets()):
        out += core.feed(raw, recv0 + k * 83_000_000)
    ris = [m for t, m in out if t == "sonar/range_image"]
    pcs = [m for t, m in out if t == "sonar/points"]
    assert len(ris) == 6 and len(pcs) == 6
    assert all(isinstance(m, RangeImage) for m in ris)
    assert [m.sequence_id for m in ris] == list(range(4448, 4454))
    first = ris[0]
    assert first.width == 256 and first.height == 64 and math.isclose(first.fov_h_rad, math.pi / 2)
    assert len(first.pixels) == 2 * 256 * 64 and first.frequency_mode == "low-frequency"
    # pixels are uint16 little-endian row-major
    ref = decode_datagram(capture_packets()[0]).image
    assert ref is not None
    assert np.array_equal(np.frombuffer(first.pixels, "<u2").reshape(64, 256), ref.pixels)
    # stamps: device time mapped onto our clock, 0.1666 s apart as the shots were
    assert first.stamp_ns == recv0
    gaps = np.diff([m.stamp_ns for m in ris]) / 1e9
    assert np.all(np.abs(gaps - 0.1666) < 0.002)
    assert all(p.timestamp.ToNanoseconds() == m.stamp_ns for p, m in zip(pcs, ris, strict=True))
    assert core.counters["seq_next"] == 10 and core.counters["bad_packets"] == 0


def test_inspect_json_reports_the_capture(tmp_path: Path) -> None:
    from tests.conftest import run_cli

    r = run_cli("sonar", "inspect", str(CAPTURE), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["packets"] == 12 and s["range_images"] == 6 and s["bitmaps"] == 6 and s["bad_records"] == 0
    assert s["sequence_ids"] == list(range(4448, 4454))
    ri = [x for x in s["records"] if x["type"] == "range_image"]
    assert all(
        x["width"] == 256
        and x["height"] == 64
        and x["fov_h_deg"] == 90
        and x["fov_v_deg"] == 40
        and x["scale"] == 50 / 65536
        for x in ri
    )
    assert [x["valid_pixels"] for x in ri][0] == 10037
    text = run_cli("sonar", "inspect", str(CAPTURE))
    assert text.returncode == 0 and "12 packets (6 range images, 6 bitmaps), 0 bad records" in text.stdout


@pytest.mark.parametrize("bad", ["missing", "dir"])
def test_inspect_bad_path_is_a_one_line_error(tmp_path: Path, bad: str) -> None:
    from tests.conftest import run_cli

    path = tmp_path / "nope.sonar" if bad == "missing" else tmp_path
    r = run_cli("sonar", "inspect", str(path))
    assert r.returncode == 2 and "Traceback" not in r.stderr and str(path) in r.stderr


def test_to_mcap_writes_channels_with_schemas(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    from bus import codec
    from tests.conftest import run_cli

    out = tmp_path / "ship.mcap"
    r = run_cli("sonar", "to-mcap", str(CAPTURE), str(out))
    assert r.returncode == 0, r.stderr
    with out.open("rb") as f:
        reader = make_reader(f)
        msgs = list(reader.iter_messages())
        summary = reader.get_summary()
    assert summary is not None
    by_topic: dict[str, list] = {}
    for schema, channel, message in msgs:
        by_topic.setdefault(channel.topic, []).append((schema, message))
    assert {t: len(v) for t, v in by_topic.items()} == {"sonar/range_image": 6, "sonar/points": 6}
    schema, message = by_topic["sonar/points"][0]
    assert (schema.name, schema.encoding) == codec.mcap_schema("foxglove.PointCloud")[:2]
    pc = codec.decode_schema("foxglove.PointCloud", message.data)
    assert len(pc.data) == 10037 * 20 and message.log_time == 1716815835_840639990
    ri = codec.decode_schema("aquabev.RangeImage", by_topic["sonar/range_image"][5][1].data)
    assert ri.sequence_id == 4453
