"""The simulator's embedded Sonar 3D-15 emulator and the real driver (`python -m sonar_driver`) over real HTTP
and unicast UDP on loopback and a real Zenoh router: sonar/points lie on the simulated world."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from tests.conftest import REPO, child_env, free_port, stop_process, wait_for


def _rot(q: tuple[float, float, float, float]) -> np.ndarray:
    """Body FRD → NED rotation of a quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _points(pc) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(N, 4) x, y, z, range of a driver point cloud (float32 fields at their offsets)."""
    off = {f.name: f.offset for f in pc.fields}
    raw = np.frombuffer(pc.data, np.uint8).reshape(-1, pc.point_stride)
    return np.stack([raw[:, off[k]:off[k] + 4].copy().view("<f4").ravel() for k in ("x", "y", "z", "range")], 1)


def test_driver_reads_the_embedded_emulator(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from aquabev import stack as profile_mod
    from sim_shim.config import SimConfig
    from sim_shim.mujoco_gl import mujoco
    from sim_shim.simulator import Simulator
    from sim_shim.vehicle_mujoco import SONAR_POS_FRD, ned_to_mj

    http_port, udp_port = free_port(), free_port()
    prof = tmp_path / "sim_sonar.toml"
    profile_mod.derive("sim", {
        "sim": {"world": "L-1", "autopilot": "none", "speed": 1.0, "sonar_emulator": f"127.0.0.1:{http_port}"},
        "sonar": {"host": "127.0.0.1", "http_port": http_port, "udp_mode": "unicast", "udp_port": udp_port,
                  "iface_ip": "127.0.0.1", "http_backoff_s": 0.2, "http_backoff_max_s": 1.0},
    }, prof)
    got: dict[str, list] = {"sonar/points": [], "sim/truth": []}
    lock = threading.Lock()

    def on(topic: str, msg, _recv: int) -> None:  # type: ignore[no-untyped-def]
        with lock:
            got[topic].append(msg)

    bus = bus_client()
    for t in got:
        bus.subscribe(t, on)
    env = child_env(router)
    sim = subprocess.Popen([sys.executable, "-m", "sim_shim", "--profile", str(prof)], cwd=REPO, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    drv = subprocess.Popen([sys.executable, "-m", "sonar_driver", "--profile", str(prof)], cwd=REPO, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for(lambda: len(got["sonar/points"]) >= 4 and got["sim/truth"], timeout_s=120), (
            {k: len(v) for k, v in got.items()}, drv.poll(), sim.poll())
        with lock:
            pc = got["sonar/points"][-1]
            stamp = pc.timestamp.ToNanoseconds()
            truth = min(got["sim/truth"], key=lambda m: abs(m.stamp_ns - stamp))
    finally:
        drv_out = stop_process(drv)[1]
        sim_out = stop_process(sim)[1]
    assert drv.returncode == 0, drv_out
    assert sim.returncode == 0, sim_out
    assert pc.frame_id == "sonar"
    pts = _points(pc)
    assert len(pts) > 0.2 * 256 * 64  # the level sonar's lower beams reach the seabed (upper ones: open water)
    assert np.all(np.isfinite(pts)) and np.all((pts[:, 3] >= 0.2) & (pts[:, 3] <= 15.0))
    assert np.allclose(np.linalg.norm(pts[:, :3], axis=1), pts[:, 3], atol=1e-3)
    # into the world with the true pose at the image's time (the vehicle drifts mm between casts)
    r = _rot(tuple(truth.orientation))
    origin = np.asarray(truth.position) + r @ np.asarray(SONAR_POS_FRD)
    world_pts = origin + pts[:, :3] @ r.T
    model_sim = Simulator(SimConfig(world="L-1"), render=False)
    try:
        seabed = model_sim.world.seabed.depth_at(world_pts[:, 0], world_pts[:, 1])
        on_seabed = np.abs(world_pts[:, 2] - seabed) < 0.1
        assert on_seabed.mean() > 0.5, on_seabed.mean()  # the seabed below: most points lie on it
        # every point at the range of the world's first surface along its beam (MuJoCo ray, no noise)
        yaw = math.atan2(r[1, 0], r[0, 0])
        model_sim.set_pose(tuple(truth.position), yaw)
        rng = np.empty(len(pts))
        gid = np.zeros(1, np.int32)
        for i, p in enumerate(pts[::16]):
            d = r @ (p[:3] / p[3])
            rng[i] = mujoco.mj_ray(model_sim.model, model_sim.data, ned_to_mj(origin), ned_to_mj(d), None, 1,
                                   model_sim.vehicle.body, gid)
        err = np.abs(rng[: len(pts[::16])] - pts[::16, 3])
        assert np.mean(err < 0.05) > 0.95, np.percentile(err, [50, 90, 99])
        ahead = (pts[:, 0] > 0.9 * pts[:, 3]) & ~on_seabed  # near the axis and not seabed: a structure ahead
        assert ahead.sum() > 20 and np.median(pts[ahead, 3]) < 8.0
    finally:
        model_sim.close()
