"""Foxglove-native recordings and live view: every JSON schema in the form Foxglove's parser accepts (and real
messages still valid against it), the layout's panels and topics real, the camera and bev frames in the tree."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from bus import codec, foxglove_schema, messages, topics
from bus.mcap_read import iter_messages
from bus.messages import NavState

REPO = Path(__file__).resolve().parents[2]
LAYOUT = REPO / "config" / "foxglove-layout.json"
CAPTURE = REPO / "tests" / "data" / "regression" / "sim_l1.mcap"  # a real sim recording (the regression input)

JSON_TOPICS = sorted(
    [t.name for t in topics.CATALOG.values() if t.encoding_kind == "json"] + [topics.health_topic("vehicle")]
)

# The panel type ids of Foxglove's built-in panels (foxglove/studio packages/studio-base/src/panels/index.ts;
# the same in lichtblick's packages/suite-base/src/panels/index.ts, where the Image panel is "Image").
PANEL_TYPES = {
    "3D", "Image", "ImageViewPanel", "Indicator", "Gauge", "Teleop", "map", "Parameters", "Plot", "Publish",
    "RawMessages", "RosOut", "StateTransitions", "Table", "TopicGraph", "SourceInfo", "GlobalVariableSliderPanel",
    "NodePlayground", "Tab", "DiagnosticStatusPanel", "DiagnosticSummary", "PieChart", "CallService",
}
FRAMES = {"world", "base_link", "camera", "bev", "sonar"}  # DESIGN's frames, all published on `tf`


def _schema_of(schema: str) -> dict[str, Any]:
    name, enc, data = codec.mcap_schema(schema)
    assert (name, enc) == (schema, "jsonschema")
    return json.loads(data)


# --- 1. the schemas ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("topic", JSON_TOPICS)
def test_every_json_schema_of_the_catalog_is_one_foxglove_accepts(topic: str) -> None:
    schema = _schema_of(topics.schema_of(topic))
    assert foxglove_schema.problems(schema) == []
    assert schema["type"] == "object" and schema["title"] == topics.schema_of(topic).split(".")[1]


def test_msgspecs_own_schema_is_what_foxglove_rejects() -> None:
    raw = messages.json_schema("aquabev.NavState")  # what the recordings carried before this converter
    errs = foxglove_schema.problems(raw)
    assert '$: expected "type": "object", got None (F1)' in errs  # the parser's first throw: the root $ref
    assert any("prefixItems" in e for e in errs) and any("$defs" in e for e in errs)
    optional = foxglove_schema.problems(messages.json_schema("aquabev.Setpoint"))
    assert any(e.endswith("yaw: has anyOf (F5)") for e in optional)


@pytest.mark.parametrize(("field", "rule"), [
    ({"anyOf": [{"type": "number"}, {"type": "null"}]}, "F2"),
    ({"type": ["number", "null"]}, "F2"),
    ({"type": "null"}, "F2"),
    ({"type": "array", "prefixItems": [{"type": "number"}], "items": False}, "F4"),
    ({"type": "array", "items": {"type": "array", "items": {"type": "number"}}}, "F4"),
    ({"type": "string", "contentEncoding": "base16"}, "F3"),
    ({"type": "object", "additionalProperties": {"type": "number"}}, "F1"),
    ({"oneOf": [{"const": "a"}, {"const": "b"}]}, "F2"),
])
def test_the_checker_finds_each_thing_the_parser_throws_on(field: dict[str, Any], rule: str) -> None:
    errs = foxglove_schema.problems({"type": "object", "properties": {"f": field}})
    assert errs and all(".f" in e for e in errs) and any(rule in e for e in errs), errs
    assert foxglove_schema.problems({"type": "object", "properties": {"f": {"type": "number"}}}) == []


def test_the_conversion_keeps_meaning_and_refuses_what_foxglove_cannot_express() -> None:
    nav = json.loads(json.dumps(foxglove_schema.to_foxglove(messages.json_schema("aquabev.NavState"))))
    assert nav["properties"]["position"] == {"type": "array", "minItems": 3, "maxItems": 3,
                                             "items": {"type": "number"}, "default": [0.0, 0.0, 0.0]}
    sp = foxglove_schema.to_foxglove(messages.json_schema("aquabev.Setpoint"))
    assert sp["properties"]["yaw"] == {"type": "number"}
    assert sp["properties"]["velocity"]["items"] == {"type": "number"}
    truth = foxglove_schema.to_foxglove(messages.json_schema("aquabev.SimTruth"))
    assert truth["properties"]["targets"]["items"]["properties"]["radius_m"] == {"type": "number"}
    health = foxglove_schema.to_foxglove(messages.json_schema("aquabev.ServiceHealth"))
    assert health["properties"]["counters"] == {"type": "object", "properties": {}, "default": {},
                                                "additionalProperties": {"type": "integer"}}
    rng = foxglove_schema.to_foxglove(messages.json_schema("aquabev.RangeImage"))
    assert rng["properties"]["pixels"] == {"type": "string", "contentEncoding": "base64"}  # uint8[] in Foxglove

    class Mixed(msgspec.Struct):
        a: tuple[int, str]

    class Union(msgspec.Struct):
        a: int | str

    for cls, what in ((Mixed, "tuple of mixed"), (Union, "anyOf"), (Tree, "recursive")):
        with pytest.raises(ValueError, match=what):
            foxglove_schema.to_foxglove(msgspec.json.schema(cls))


class Tree(msgspec.Struct):  # a recursive type: at module level, so msgspec resolves its annotation
    children: list[Tree] = []


# --- 2. real messages against their converted schema -----------------------------------------------------------


def _constructed() -> dict[str, msgspec.Struct]:
    """One message of each JSON topic the capture lacks, with optional fields both set and None."""
    m = messages
    return {
        "cmd/setpoint": m.Setpoint(stamp_ns=1, valid_until_ns=2, position=(1.0, 2.0, 3.0), yaw=0.5, source="t"),
        "mission/status": m.MissionStatus(stamp_ns=1, state="EXPLORING", waypoint=(1.0, -2.0), coverage_pct=12.5),
        "perception/latency": m.Latency(stamp_ns=1, service="perception", latency_ms=3.5),
        "sim/clock": m.SimClock(stamp_ns=1, wall_ns=2, speed=0.0),
        "sim/sync": m.SyncAck(node="perception", stamp_ns=1, published=False),
        "launcher/state": m.LauncherState(stamp_ns=1, profile="sim", state="running", processes=[
            m.ProcessState(name="vehicle", module="vehicle", state="running", pid=12),
            m.ProcessState(name="mission", module="mission", state="failed", exit_code=2, message="x")]),
        "vehicle/health": m.ServiceHealth(stamp_ns=1, service="vehicle", input_rates_hz={"cmd/setpoint": 9.5},
                                          counters={"link_up": 1}),
    }


def _real_payloads() -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for msg in iter_messages(CAPTURE):
        if msg.topic in JSON_TOPICS and len(out.setdefault(msg.topic, [])) < 3:
            out[msg.topic].append(msg.data)
    for topic, struct in _constructed().items():
        out.setdefault(topic, []).append(codec.encode(topic, struct)[0])
    return out


def _drop_absent(schema: dict[str, Any], value: Any) -> Any:
    """Foxglove's reading of a message: a null in a field that is not required is an absent value."""
    if schema.get("type") == "object" and isinstance(value, dict):
        req, props = set(schema.get("required", [])), schema.get("properties", {})
        return {k: _drop_absent(props.get(k, schema.get("additionalProperties") or {}), v)
                for k, v in value.items() if v is not None or k in req}
    if schema.get("type") == "array" and isinstance(value, list):
        return [_drop_absent(schema["items"], v) for v in value]
    return value


_PY = {"boolean": bool, "string": str, "number": (int, float), "integer": int, "object": dict, "array": list}


def _structural(schema: dict[str, Any], value: Any, path: str = "$") -> list[str]:
    """Types, required fields, no unknown fields, array lengths: what the structs mean, checked without jsonschema."""
    typ = schema["type"]
    if not isinstance(value, _PY[typ]) or (typ in ("number", "integer") and isinstance(value, bool)):
        return [f"{path}: {value!r} is not {typ}"]
    errs: list[str] = []
    if typ == "object":
        props, extra = schema["properties"], schema.get("additionalProperties", True)
        errs += [f"{path}.{k}: missing" for k in schema.get("required", []) if k not in value]
        for k, v in value.items():
            sub = props.get(k, extra if isinstance(extra, dict) else None)
            if sub is None and extra is False:
                errs.append(f"{path}.{k}: not in the schema")
            elif sub is not None:
                errs += _structural(sub, v, f"{path}.{k}")
    elif typ == "array":
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            errs.append(f"{path}: length {len(value)}")
        for i, v in enumerate(value):
            errs += _structural(schema["items"], v, f"{path}[{i}]")
    return errs


def test_real_messages_of_every_json_topic_validate_against_their_converted_schema() -> None:
    payloads = _real_payloads()
    assert {"nav/pose", "vehicle/state", "sim/truth", "sonar/range_image"} <= set(payloads)  # recorded ones
    assert set(payloads) == set(JSON_TOPICS), set(JSON_TOPICS) - set(payloads)
    try:
        import jsonschema
    except ImportError:  # not a dependency of the project (ray brings it): the structural check stands alone
        jsonschema = None
    for topic, datas in payloads.items():
        schema = _schema_of(topics.schema_of(topic))
        for data in datas:
            codec.decode(topic, data)  # a real message of the topic
            value = _drop_absent(schema, json.loads(data))
            assert _structural(schema, value) == [], topic
            if jsonschema is not None:
                jsonschema.validate(value, schema)
    # and the check can fail: a wrong type, an unknown field, a tuple of the wrong length
    nav = _schema_of("aquabev.NavState")
    assert _structural(nav, {"stamp_ns": "1"}) and _structural(nav, {"stamp_ns": 1, "x": 0})
    assert _structural(nav, {"stamp_ns": 1, "position": [0.0, 1.0]})


def test_a_recording_carries_the_converted_schemas(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    from bus.recorder import McapRecorder

    rec = McapRecorder(tmp_path / "r.mcap")
    for topic, struct in _constructed().items():
        data, enc = codec.encode(topic, struct)
        rec.write(topic, codec.schema_from_encoding(enc) or "", data, 1)
    rec.close()
    with open(tmp_path / "r.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.schemas) == len(_constructed())
    for s in summary.schemas.values():
        assert s.encoding == "jsonschema" and foxglove_schema.problems(json.loads(s.data)) == [], s.name


# --- 3. the layout ------------------------------------------------------------------------------------------


def _layout_topics(cfg: dict[str, Any]) -> list[tuple[str, str]]:
    """(topic, message path after it) of every topic the panel configuration names."""
    found: list[tuple[str, str]] = []
    for key in ("imageTopic", "calibrationTopic", "topicPath", "topicToRender"):
        for sub in (cfg, cfg.get("imageMode", {})):
            if key in sub:
                found.append((sub[key], ""))
    found += [(t, "") for t in cfg.get("topics", {})]
    for p in cfg.get("paths", []):
        topic, _, rest = p["value"].partition(".")
        found.append((topic, rest))
    return found


def _resolves(schema: dict[str, Any], path: str) -> bool:
    node = schema
    for part in path.split("."):
        name = part.split("[", 1)[0]
        node = node.get("properties", {}).get(name)
        if node is None:
            return False
        if "[" in part:
            node = node.get("items", {})
    return node.get("type") in foxglove_schema.SCALARS


def test_the_layout_uses_real_panels_on_topics_a_sim_run_records() -> None:
    from aquabev import stack as profile_mod

    layout = json.loads(LAYOUT.read_text())
    sim = profile_mod.load("sim")
    assert not sim.recorder.topics and sim.recorder.include_service_topics  # everything recorded is recorded
    services = {p.name for p in sim.processes if p.enabled}
    panels = layout["configById"]
    assert {p.split("!")[0] for p in panels} <= PANEL_TYPES, {p.split("!")[0] for p in panels} - PANEL_TYPES
    assert {"RosOut", "Plot", "StateTransitions", "RawMessages", "Image", "3D"} <= {p.split("!")[0] for p in panels}
    named = {p for p in json.dumps(layout["layout"]).split('"') if "!" in p}
    assert named == set(panels)  # every configured panel is placed, nothing placed is unconfigured
    for pid, cfg in panels.items():
        used = _layout_topics(cfg)
        assert used, f"{pid} names no topic"
        for topic, path in used:
            if topics.is_service_topic(topic):
                assert topic.split("/")[0] in services, (pid, topic)
            else:
                assert topic in topics.recorded_topics(), (pid, topic)
            if path:
                assert _resolves(_schema_of(topics.schema_of(topic)), path), (pid, topic, path)
        if "followTf" in cfg:
            assert cfg["followTf"] in FRAMES


def test_the_layout_check_can_fail() -> None:
    assert not _resolves(_schema_of("aquabev.MissionStatus"), "coverage")
    assert _resolves(_schema_of("aquabev.NavState"), "velocity[0]")
    assert "Log" not in PANEL_TYPES and not topics.is_service_topic("logs")


# --- 4. the camera and bev frames -----------------------------------------------------------------------------


def _rot(q: Any) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _chain(tf: Any, child: str) -> tuple[np.ndarray, np.ndarray]:
    """(position, rotation) of `child` in world, composed along the published tree."""
    by_child = {t.child_frame_id: t for t in tf.transforms}
    pos, rot = np.zeros(3), np.eye(3)
    while child != "world":
        t = by_child[child]
        r = _rot((t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w))
        p = np.array([t.translation.x, t.translation.y, t.translation.z])
        pos, rot = p + r @ pos, r @ rot
        child = t.parent_frame_id
    return pos, rot


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0])
def test_camera_and_bev_frames_match_the_simulated_camera(tilt_deg: float) -> None:
    from bus import frames
    from sim_shim import truth, vehicle_mujoco
    from sim_shim.mujoco_gl import mujoco
    from vehicle.service import pose_transforms

    body, acts = vehicle_mujoco.vehicle_mjcf((0.0, 0.0, 1.0), 0.0, camera_tilt_deg=tilt_deg)
    model = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{body}</worldbody><actuator>{acts}</actuator></mujoco>")
    data = mujoco.MjData(model)
    veh = vehicle_mujoco.MuJoCoVehicle(model, data)
    for roll, pitch, yaw in ((0.0, 0.0, 0.0), (0.0, 0.0, 2.0), (0.2, -0.3, -1.0)):
        veh.set_pose((3.0, -2.0, 1.5), frames.quat_from_euler(roll, pitch, yaw))
        mujoco.mj_forward(model, data)
        st = veh.state()
        pose = NavState(stamp_ns=5, position=st.position_ned, orientation=st.orientation)
        tf = pose_transforms(5, pose, tilt_deg)
        assert [(t.parent_frame_id, t.child_frame_id) for t in tf.transforms] == [
            ("world", "base_link"), ("base_link", "camera"), ("base_link", "bev")]
        assert all(t.timestamp.ToNanoseconds() == 5 for t in tf.transforms)
        cam_pos, cam_rot = truth.camera_pose(model, data, model.camera("rov_cam").id)  # optical → NED
        pos, rot = _chain(tf, "camera")
        np.testing.assert_allclose(pos, cam_pos, atol=1e-6)
        np.testing.assert_allclose(rot, cam_rot, atol=1e-6)
        if tilt_deg:  # the level mount is not the tilted camera: the check can fail
            _, level_rot = _chain(pose_transforms(5, pose), "camera")
            assert np.abs(level_rot - cam_rot).max() > 0.1
        bev_pos, bev_rot = _chain(tf, "bev")  # at the camera, level, along the vehicle's heading
        fwd = cam_rot @ frames.camera_to_body(tilt_deg).T @ np.array([1.0, 0.0, 0.0])  # body forward, in NED
        heading = math.atan2(fwd[1], fwd[0])  # at tilt 0 the optical axis's heading
        c, s = math.cos(heading), math.sin(heading)
        np.testing.assert_allclose(bev_pos, cam_pos, atol=1e-6)
        np.testing.assert_allclose(bev_rot, [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-6)


def _optical_axis_in_base_link(tf: Any) -> np.ndarray:
    t = next(t for t in tf.transforms if t.child_frame_id == "camera")
    assert t.parent_frame_id == "base_link"
    return _rot((t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)) @ np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, -10.0, 80.0])
def test_the_published_mount_pitches_the_optical_axis_down_by_the_tilt(tilt_deg: float) -> None:
    from bus import frames
    from vehicle.service import CAMERA_MOUNT_QUAT, camera_mount_quat, pose_transforms

    axis = _optical_axis_in_base_link(pose_transforms(1, NavState(stamp_ns=1), tilt_deg))  # FRD: z down
    assert math.degrees(math.atan2(axis[2], axis[0])) == pytest.approx(tilt_deg, abs=1e-9)
    assert axis[1] == pytest.approx(0.0, abs=1e-12)
    q = camera_mount_quat(tilt_deg)
    assert sum(v * v for v in q) == pytest.approx(1.0) and q[3] >= 0
    np.testing.assert_allclose(_rot(q), frames.camera_to_body(tilt_deg), atol=1e-12)
    assert pytest.approx((0.5, 0.5, 0.5, 0.5)) == CAMERA_MOUNT_QUAT


def test_the_matrix_to_quaternion_conversion_round_trips_every_branch() -> None:
    from vehicle.service import quat_from_matrix

    rng = np.random.default_rng(3)
    qs = [q / np.linalg.norm(q) for q in rng.normal(size=(200, 4))]
    qs += [np.array(q, float) for q in ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))]  # 180° turns
    for q in qs:
        back = np.array(quat_from_matrix(_rot(tuple(q))))
        np.testing.assert_allclose(back, q if q[3] >= 0 else -q, atol=1e-9)


def test_an_invalid_pose_still_has_the_camera_mount_but_no_world_link() -> None:
    from vehicle.service import pose_transforms

    tf = pose_transforms(1, NavState(stamp_ns=1, valid=False, orientation=(0.0, 0.0, 0.0, float("nan"))))
    assert [(t.parent_frame_id, t.child_frame_id) for t in tf.transforms] == [("base_link", "camera")]


def test_the_vehicle_service_publishes_the_tree_on_tf(router: str) -> None:
    from bus.session import Bus
    from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
    from sim_shim.ardusub.runner import EmulatorThread
    from tests.ardusub_helpers import free_udp_port, profile_with, vehicle_config, wait_until
    from vehicle.service import VehicleService

    port = free_udp_port()
    prof = profile_with(vehicle_config(port))
    prof = msgspec.structs.replace(prof, camera=msgspec.structs.replace(prof.camera, tilt_deg=30.0))  # [camera]
    emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"], config=EmulatorConfig())
    got: list[Any] = []
    with EmulatorThread(emu):
        svc = VehicleService(config=prof)
        t = threading.Thread(target=svc.run, daemon=True)
        t.start()
        bus = Bus.open(prof.bus)
        try:
            bus.subscribe("tf", lambda _t, m, _r: got.append(m))
            assert wait_until(lambda: any(len(m.transforms) == 3 for m in got), 30), got[-1:]
        finally:
            bus.close()
            svc.stop()
            t.join(10)
    tree = next(m for m in got if len(m.transforms) == 3)
    assert {(x.parent_frame_id, x.child_frame_id) for x in tree.transforms} == {
        ("world", "base_link"), ("base_link", "camera"), ("base_link", "bev")}
    axis = _optical_axis_in_base_link(tree)  # the profile's [camera].tilt_deg = 30: 30° below forward
    assert math.degrees(math.atan2(axis[2], axis[0])) == pytest.approx(30.0, abs=1e-6)
