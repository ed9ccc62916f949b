"""The pool rehearsal (`aquabev mission pool --dry-run`): the pool profile as it is, with only its hardware
replaced by the simulator's emulators on loopback.

What stays the pool's: every table that is not hardware (the geofence and depth band, speeds, `[mission]`,
`[preflight]`, `[perception]` and its camera's size and intrinsics, bus auth and roles, the process table and
the recorder's file-per-start pattern) and the MAVLink port layout (the stack listens on its own port, 14551,
and BlueOS's router fans out to QGC's 14550 beside it: the simulator's ArduSub emulator sends to both, so QGC
can be open for the rehearsal). What is replaced:
- ArduSub through BlueOS -> the ArduSub emulator inside the simulator (`[sim].autopilot`), on 127.0.0.1.
- the Sonar 3D-15 at 192.168.194.96 -> the simulator's Sonar 3D-15 emulator on 127.0.0.1, multicast on
  224.0.0.96 as in the pool (joined on 127.0.0.1); its HTTP API moves off port 80 (root-only) to 9096.
- the camera (BlueOS's RTSP stream) -> the simulator's camera at the pool camera's size and focal length
  (640x360, fx 381.4 as committed), resampled onto the model by the camera contract like the real one. The
  `camera` process is disabled; the simulator publishes under its bus identity, so the pool's credentials
  file (`aquabev auth init`) covers the rehearsal.
- the DVL A50: the simulator has no DVL emulator, so `[vehicle.dvl]` is dropped; the simulator's ArduSub
  emulator has a position (as ArduSub has one from the DVL through BlueOS's extension), so the preflight's
  "position source" passes on the pose's horizontal fix.
The simulator runs at real time (speed 1) and the services follow its clock, in synchronous mode (it waits for
perception and the mission at each frame), so a slow computer slows the whole rehearsal instead of starving it.
"""

from __future__ import annotations

import copy
import socket
import tomllib
from pathlib import Path
from typing import Any

from aquabev.dryrun import free_port

STACK_PORT, QGC_PORT = 14551, 14550  # BlueOS endpoints: the stack's UDP client, QGC's GCS Client Link
SONAR_HTTP_PORT = 9096  # the pool's sonar answers HTTP on 80, which needs root on loopback
LOOPBACK = "127.0.0.1"


def _port_of(connection: str, default: int) -> int:
    tail = connection.rsplit(":", 1)[-1]
    return int(tail) if tail.isdigit() else default


def rehearsal_data(pool: dict[str, Any], sim: dict[str, Any], out_dir: Path, time_limit_s: float,
                   free_ports: bool = False) -> dict[str, Any]:
    """The rehearsal profile as TOML data: `pool` (the pool profile's data) with its hardware replaced.
    free_ports: the router, MAVLink and sonar HTTP ports on free loopback ports (same layout), so a rehearsal
    can run beside another stack on one computer (tests)."""
    d = copy.deepcopy(pool)
    out = out_dir.resolve()
    d["description"] = "Pool rehearsal: the pool profile with the simulator's emulators in place of the hardware"
    d["clock"] = "sim"
    stack_port = _port_of(d.get("vehicle", {}).get("connection", ""), STACK_PORT)
    qgc_port, http_port = QGC_PORT, SONAR_HTTP_PORT
    if free_ports:
        stack_port, qgc_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
        http_port = free_port()
        d["bus"]["router"] = f"tcp/{LOOPBACK}:{free_port()}"
    vehicle = d.setdefault("vehicle", {})
    vehicle["connection"] = f"udpin:{LOOPBACK}:{stack_port}"
    vehicle.pop("dvl", None)  # no DVL emulator: the emulated ArduSub's own position stands in
    sonar = d.setdefault("sonar", {})
    sonar.update(host=LOOPBACK, http_port=http_port, iface_ip=LOOPBACK)
    cam = d.get("perception", {}).get("camera", {})
    width, height = int(cam.get("width", 640)), int(cam.get("height", 360))
    sim_table = copy.deepcopy(sim["sim"])
    sim_table.update(
        world="pool",
        water_type="pool",
        camera_width=width,
        camera_height=height,
        speed=1.0,
        truth_images=False,
        truth_bev=False,
        sync_nodes=["perception", "mission"],
        autopilot="ardusub",
        autopilot_mavlink=[f"udpout:{LOOPBACK}:{stack_port}", f"udpout:{LOOPBACK}:{qgc_port}"],
        sonar_emulator=f"{LOOPBACK}:{http_port}",
    )
    if "fx" in cam:
        sim_table["camera_fx"] = float(cam["fx"])
        sim_table["camera_fy"] = float(cam.get("fy", cam["fx"]))
    d["sim"] = sim_table
    d.setdefault("perception", {})["sync"] = True
    mission = d.setdefault("mission", {})
    mission["time_limit_s"] = time_limit_s
    mission["sync"] = True
    mission.setdefault("maps", {})["state_dir"] = str(out / "mission")  # never resumes another run's maps
    procs = []
    for p in d.get("processes", []):
        p = dict(p)
        if p["module"] == "perception.camera":
            p["enabled"] = False  # the simulator's camera publishes camera/image
        if p["module"] == "bus.record_service":
            p["args"] = [str(out / "recordings" / "%Y%m%d-%H%M%S.mcap")]
        procs.append(p)
    sim_proc = next(p for p in sim["processes"] if p["module"] == "sim_shim")
    # the simulator stands in for the camera on the bus: the pool's credentials file has that identity
    procs.insert(0, {**sim_proc, "user": "camera"})
    d["processes"] = procs
    return d


def write_profile(pool_profile: str, out_dir: Path, time_limit_s: float | None, free_ports: bool = False
                  ) -> tuple[Path, Any]:
    """Derive, write (`out_dir/profile.toml`) and load the rehearsal profile of `pool_profile`."""
    import tomli_w

    from aquabev import stack as profile_mod

    prof_pool = profile_mod.load(pool_profile)  # the pool profile must itself be valid (exit 2 names the key)
    pool = tomllib.loads(profile_mod.resolve(pool_profile).read_text())
    sim = tomllib.loads(profile_mod.resolve("sim").read_text())
    limit = time_limit_s if time_limit_s is not None else (
        prof_pool.mission.time_limit_s if prof_pool.mission else 300.0
    )
    data = rehearsal_data(pool, sim, out_dir, limit, free_ports)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "profile.toml"
    path.write_text(tomli_w.dumps(data))
    return path, profile_mod.load(path)
