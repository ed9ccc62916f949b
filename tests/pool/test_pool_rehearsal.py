"""The pool rehearsal, `aquabev mission pool --dry-run`: the pool profile as committed, its hardware replaced by
the simulator's emulators on loopback.

The derived profile keeps the pool's values (fence, depth band, camera size and intrinsics, the MAVLink port
layout 14551 + 14550, multicast sonar, auth) and replaces only the hardware; then the whole thing with real
processes: `aquabev auth init` for the pool, the rehearsal's preflight passes, the mission starts, Ctrl-C
aborts it (mission and vehicle), the stack stops and the recording is there. Ports on free loopback ports
(`--free-ports`: same layout) so it can run beside other stacks on this computer.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

from aquabev import pool_rehearsal
from aquabev import stack as profile_mod
from tests.conftest import REPO, child_env, run_cli


def test_the_rehearsal_profile_is_the_pool_profile_with_the_simulator_for_the_hardware(tmp_path: Path) -> None:
    pool_data = tomllib.loads(profile_mod.resolve("pool").read_text())
    pool = profile_mod.load("pool")
    path, prof = pool_rehearsal.write_profile("pool", tmp_path / "rehearsal", 42.0)
    assert path == tmp_path / "rehearsal" / "profile.toml" and path.exists()
    data = tomllib.loads(path.read_text())
    # the pool's own values
    assert data["vehicle"]["safety"] == pool_data["vehicle"]["safety"]
    assert data["preflight"] == pool_data["preflight"]
    assert prof.bus.router == pool.bus.router and prof.bus.auth == pool.bus.auth and prof.bus.roles == pool.bus.roles
    assert prof.perception.camera == pool.perception.camera and prof.perception.model == pool.perception.model
    assert prof.mission.depth_m == pool.mission.depth_m and prof.mission.time_limit_s == 42.0
    assert prof.mission.verifier.geofence == pool.mission.verifier.geofence
    assert (prof.vehicle.source_system, prof.vehicle.source_component) == (1, 191)
    # the MAVLink layout: the stack on its own 14551, QGC's 14550 beside it, both fed by the emulated ArduSub
    assert pool.vehicle.connection.endswith(":14551") and prof.vehicle.connection == "udpin:127.0.0.1:14551"
    assert prof.sim.autopilot == "ardusub"
    assert prof.sim.autopilot_mavlink == ["udpout:127.0.0.1:14551", "udpout:127.0.0.1:14550"]
    # the simulator's camera at the pool camera's size and focal length
    cam = pool.perception.camera
    assert (prof.sim.camera_width, prof.sim.camera_height) == (cam.width, cam.height) == (640, 360)
    assert prof.sim.intrinsics() == (cam.fx, cam.fy, cam.cx, cam.cy)
    assert prof.sim.world == "pool" and prof.sim.water_type == "pool"
    # the sonar: the emulator on loopback, multicast as in the pool
    assert (prof.sonar.host, prof.sonar.iface_ip) == ("127.0.0.1", "127.0.0.1")
    assert prof.sonar.udp_mode == pool.sonar.udp_mode == "multicast" and prof.sonar.udp_port == pool.sonar.udp_port
    assert prof.sim.sonar_emulator == f"127.0.0.1:{prof.sonar.http_port}"
    assert prof.vehicle.dvl is None and pool.vehicle.dvl is not None  # no DVL emulator: ArduSub's position
    procs = {p.name: p for p in prof.processes}
    assert set(procs) == {p.name for p in pool.processes} | {"sim_shim"}
    assert not procs["camera"].enabled and procs["sim_shim"].user == "camera"
    assert procs["recorder"].args == [str((tmp_path / "rehearsal" / "recordings" / "%Y%m%d-%H%M%S.mcap").resolve())]


def test_free_ports_keep_the_layout(tmp_path: Path) -> None:
    _path, prof = pool_rehearsal.write_profile("pool", tmp_path, None, free_ports=True)
    stack = prof.vehicle.connection.rsplit(":", 1)[1]
    outs = [e.rsplit(":", 1)[1] for e in prof.sim.autopilot_mavlink]
    assert outs[0] == stack and outs[1] != stack and len(outs) == 2
    assert prof.bus.router != profile_mod.load("pool").bus.router
    assert prof.mission.time_limit_s == profile_mod.load("pool").mission.time_limit_s


def test_the_rehearsal_passes_its_preflight_starts_and_aborts(tmp_path: Path) -> None:
    home = tmp_path / "home"  # `~/.config/aquabev/bus-credentials` of the pool profile, here
    home.mkdir()
    r = run_cli("auth", "init", env={"HOME": str(home)})
    assert r.returncode == 0, r.stderr
    out = tmp_path / "rehearsal"
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "aquabev", "mission", "pool", "--dry-run", "--free-ports", "--time-limit", "60",
         "--out", str(out)],
        cwd=REPO, env=child_env(HOME=str(home)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    lines: list[str] = []
    started = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if " started (time limit" in line:
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(150), "".join(lines) + (proc.stderr.read() if proc.poll() is not None else "")
        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
        proc.wait(90)
        stderr = proc.stderr.read() if proc.stderr else ""
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    text = "".join(lines)
    wall = time.monotonic() - t0
    assert proc.returncode == 1, text + stderr
    assert "preflight failed" not in stderr and "Traceback" not in stderr
    assert "✗" not in text.split(" started (time limit")[0]  # every preflight row passed
    assert "position source" in text and "camera fits model" in text
    # both halves of the abort answered (the live view's last frame ends without a newline)
    assert "abort mission: " in text and "abort mission: no answer" not in text, text
    assert "abort vehicle: HOLD" in text, text
    assert "the mission did not end normally (aborted, state ABORTED)" in stderr, stderr
    vehicle_log = (out / "logs" / "vehicle.log").read_text()
    assert "operator hold" in vehicle_log
    recs = list((out / "recordings").glob("*.mcap"))
    assert len(recs) == 1 and recs[0].stat().st_size > 0
    print(f"rehearsal wall time {wall:.0f} s")
