"""Message conversions (sonar clouds, map grids, poses) and the service's command line."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

from bus.messages import NavState
from mission.bus_messages import cloud_xyz, grid_layer, map_grid, pose_of, sonar_to_world
from mission.grid import GridSpec
from mission.maps import Pose2D
from tests.conftest import REPO, child_env


def cloud(points: np.ndarray) -> PointCloud:
    pc = PointCloud(frame_id="sonar", point_stride=16)
    for i, n in enumerate("xyz"):
        pc.fields.append(PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32))
    pc.fields.append(PackedElementField(name="intensity", offset=12, type=PackedElementField.FLOAT32))
    pc.pose.orientation.w = 1.0
    data = np.zeros((len(points), 4), np.float32)
    data[:, :3] = points
    pc.data = data.tobytes()
    return pc


def test_cloud_points_decode_and_go_to_the_world() -> None:
    pts = np.array([[2.0, 0.5, 0.1], [3.0, -1.0, -0.2]])
    xyz = cloud_xyz(cloud(pts))
    assert np.allclose(xyz, pts, atol=1e-6)
    x, y, z = sonar_to_world(xyz, Pose2D(1.0, 2.0, math.pi / 2, 1.5), (0.2, 0.0))
    # Facing east: 2.2 m forward is +2.2 east, 0.5 m right is 0.5 m south.
    assert np.allclose([x[0], y[0], z[0]], [1.0 - 0.5, 2.0 + 2.2, 1.6], atol=1e-6)


def test_a_cloud_without_xyz_is_an_error() -> None:
    pc = PointCloud(point_stride=4)
    pc.fields.append(PackedElementField(name="x", offset=0, type=PackedElementField.FLOAT32))
    try:
        cloud_xyz(pc)
    except ValueError as e:
        assert "x, y, z" in str(e)
    else:
        raise AssertionError("expected ValueError")


def test_map_grid_round_trip_and_layout() -> None:
    spec = GridSpec.from_extent(-2, 3, -1, 1, 0.5)
    layer = np.arange(spec.nx * spec.ny, dtype=np.float32).reshape(spec.shape)
    g = map_grid(layer, spec, "structure", 5)
    assert g.frame_id == "world" and g.column_count == spec.nx and (g.pose.position.x, g.pose.position.y) == (-2, -1)
    assert np.array_equal(grid_layer(g), layer)
    # Foxglove's cell (column c, row r) sits at origin + (c, r) * cell: column = x index, row = y index.
    assert np.frombuffer(g.data, np.float32)[1 * g.column_count + 3] == layer[3, 1]


def test_invalid_nav_state_is_no_pose() -> None:
    assert pose_of(NavState(stamp_ns=1, valid=False)) is None
    assert pose_of(NavState(stamp_ns=1, position=(float("nan"), 0.0, 0.0))) is None
    assert pose_of(NavState(stamp_ns=1, position=(1.0, 2.0, 3.0), yaw=0.5)) == Pose2D(1.0, 2.0, 0.5, 3.0)


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mission", *args], cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=60
    )


def test_cli_help() -> None:
    r = run("--help")
    assert r.returncode == 0 and "mission/cmd/" in r.stdout


def test_cli_bad_profile_is_one_line_and_status_2(tmp_path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.toml"
    bad.write_text("[mission.maps]\ncell_m = -0.1\n")
    r = run("--profile", str(bad))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "mission.maps.cell_m" in r.stderr and "Traceback" not in r.stderr
    r = run("--profile", str(tmp_path / "missing.toml"))
    assert r.returncode == 2 and "no such profile" in r.stderr
