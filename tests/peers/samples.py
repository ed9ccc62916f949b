"""Deterministic sample messages of every custom struct and every Foxglove type we use."""

from __future__ import annotations

from typing import Any

import numpy as np

from bus import bev_grid
from bus import messages as m


def samples() -> dict[str, Any]:
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    img = CompressedImage(frame_id="camera", format="jpeg", data=bytes(range(256)) * 4)
    img.timestamp.FromNanoseconds(1_700_000_000_123_456_789)
    cal = CameraCalibration(
        frame_id="camera",
        width=320,
        height=240,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[200.0, 0, 160, 0, 200.0, 120, 0, 0, 1],
    )
    pts = np.arange(30, dtype=np.float32).reshape(10, 3)
    pc = PointCloud(frame_id="sonar", point_stride=12, data=pts.tobytes())
    for i, n in enumerate("xyz"):
        pc.fields.append(PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32))
    tf = FrameTransforms()
    t = tf.transforms.add(parent_frame_id="world", child_frame_id="base_link")
    t.translation.x, t.translation.y, t.translation.z = 1.0, -2.0, 0.5
    t.rotation.w = 1.0
    g = bev_grid.DEFAULT_GRID
    grid = bev_grid.to_foxglove(
        {"structure": np.eye(g.rows, g.cols), "target": np.zeros(g.shape), "observability": g.in_fov().astype(float)},
        42,
    )
    scene = SceneUpdate()
    e = scene.entities.add(frame_id="world", id="waypoint")
    s = e.spheres.add()
    s.size.x = s.size.y = s.size.z = 0.3
    log = Log(level=2, message="hello", name="peer")
    return {
        "vehicle/state": m.VehicleState(
            stamp_ns=1,
            armed=True,
            mode="GUIDED",
            depth_m=1.25,
            failsafe=["leak"],
            link=m.LinkStats(up=True, packets=10, bad_crc=1, heartbeat_age_s=0.2),
        ),
        "nav/pose": m.NavState(stamp_ns=2, position=(1.0, 2.0, 3.0), yaw=0.5, covariance=[0.1] * 49),
        "cmd/setpoint": m.Setpoint(stamp_ns=3, valid_until_ns=4, velocity=(0.2, 0.0, 0.0), yaw_rate=0.1),
        "mission/status": m.MissionStatus(stamp_ns=5, state="EXPLORING", coverage_pct=42.5, waypoint=(1.0, 2.0)),
        "sonar/range_image": m.RangeImage(
            stamp_ns=6,
            sequence_id=4448,
            width=4,
            height=2,
            fov_h_rad=1.57,
            fov_v_rad=0.7,
            scale_m=0.01,
            pixels=np.arange(8, dtype="<u2").tobytes(),
        ),
        "peer/health": m.ServiceHealth(stamp_ns=7, service="peer", input_rates_hz={"nav/pose": 20.0}),
        "sim/clock": m.SimClock(stamp_ns=8, wall_ns=9, speed=2.0),
        "sim/truth": m.SimTruth(
            stamp_ns=10, collisions=1, targets=[m.TargetTruth(id=1, position=(1, 2), radius_m=0.5)]
        ),
        "launcher/state": m.LauncherState(
            stamp_ns=11,
            profile="sim",
            state="running",
            processes=[m.ProcessState(name="a", module="b", state="running", pid=5)],
        ),
        "perception/latency": m.Latency(stamp_ns=12, service="perception", latency_ms=7.5),
        "camera/image": img,
        "camera/calibration": cal,
        "sonar/points": pc,
        "tf": tf,
        "perception/bev": grid,
        "mission/plan": scene,
        "peer/log": log,
    }
