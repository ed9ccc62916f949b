"""(Re)make the regression suite's simulator recordings: the real stack under `aquabev up`, driven.

`python -m tests.regression.make_recordings [--out tests/data/regression/sim_l1.mcap] [--seconds 20]
[--camera-tilt DEG]`

Starts a profile derived from `config/sim.toml` (free loopback ports, the simulator with its embedded
ArduSub and Sonar 3D-15 emulators, the vehicle and sonar services, and the recorder on the regression
topics) through the launcher, arms the vehicle over `vehicle/cmd/arm`, drives it with `cmd/setpoint`
(forward, then a turn), stops the stack and rewrites the recording chunked with zstd (`aquabev recover`'s
writer) so the committed file stays small. Perception and mission do not run: their outputs are what the
suite replays and compares.

The simulator's camera is pitched down by `--camera-tilt` (default: config/sim.toml's `[camera].tilt_deg`),
which must be the tilt the shipped model was trained at: the lockstep replay feeds these frames to it. The
recording carries no tilt (camera/calibration has no place for it), so re-record when the tilt changes
(/tmp/p2/switch.sh does, at the aquabev-v2 switch).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
DEFAULT_OUT = REPO / "tests" / "data" / "regression" / "sim_l1.mcap"
TOPICS = ["camera/image", "camera/calibration", "sonar/range_image", "sonar/points", "vehicle/state",
          "nav/pose", "sim/truth"]


def overrides(raw_out: Path, world: str, camera_tilt_deg: float | None = None) -> dict[str, Any]:
    from aquabev.dryrun import port_overrides
    from aquabev.stack import merge

    over: dict[str, Any] = {} if camera_tilt_deg is None else {"camera": {"tilt_deg": camera_tilt_deg}}
    return merge(port_overrides(), {
        **over,
        "sim": {"world": world, "seed": 0, "sonar_rate_hz": 1.0},
        "processes": [
            {"name": "sim_shim", "module": "sim_shim", "restart": "never"},
            {"name": "vehicle", "module": "vehicle", "restart": "never"},
            {"name": "sonar_driver", "module": "sonar_driver", "restart": "never"},
            {"name": "recorder", "module": "bus.record_service", "args": [str(raw_out), "--topics", *TOPICS],
             "restart": "never"},
        ],
    })


def drive(bus: Any, seconds: float) -> None:
    from bus.messages import Setpoint, VehicleState

    states: list[VehicleState] = []
    bus.subscribe("vehicle/state", lambda _t, m, _r: states.append(m))
    end = time.monotonic() + 120
    while not (states and states[-1].link.up) and time.monotonic() < end:
        time.sleep(0.2)
    if not states or not states[-1].link.up:
        raise SystemExit("make_recordings: the vehicle link did not come up within 120 s")
    reply = bus.query("vehicle/cmd/arm", {}, timeout_s=10)
    if not reply.get("ok"):
        raise SystemExit(f"make_recordings: vehicle/cmd/arm refused: {reply}")
    t0 = time.monotonic()
    while (el := time.monotonic() - t0) < seconds:
        now = time.time_ns()
        yaw = 0.0 if el < seconds / 2 else min(1.0, (el - seconds / 2) / (seconds / 4)) * math.pi / 2
        bus.publish("cmd/setpoint", Setpoint(stamp_ns=now, valid_until_ns=now + 500_000_000,
                                             velocity=(0.3 * math.cos(yaw), 0.3 * math.sin(yaw), 0.0), yaw=yaw))
        time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.regression.make_recordings",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"recording to write (default: {DEFAULT_OUT})")
    ap.add_argument("--seconds", type=float, default=20.0, help="driving time after arming (default: 20)")
    ap.add_argument("--world", default="L-1", help="simulator world (default: L-1)")
    ap.add_argument("--camera-tilt", type=float, default=None, metavar="DEG",
                    help="camera tilt down, degrees (default: the sim profile's [camera].tilt_deg)")
    args = ap.parse_args(argv)
    from aquabev import stack as profile_mod
    from bus.mcap_read import recover
    from bus.profile import ProfileError
    from bus.session import Bus

    with tempfile.TemporaryDirectory(prefix="aquabev-rec-") as tmp:
        raw = Path(tmp) / "raw.mcap"
        prof_path = Path(tmp) / "regression.toml"
        try:
            prof = profile_mod.derive("sim", overrides(raw, args.world, args.camera_tilt), prof_path)
        except ProfileError as e:  # a tilt out of range, a broken profile: one line, exit 2
            print(f"make_recordings: {e}", file=sys.stderr)
            return 2
        env = dict(os.environ, PYTHONPATH=str(REPO), AQUABEV_ROUTER=prof.bus.router, PYTHONUNBUFFERED="1")
        up = subprocess.Popen([sys.executable, "-m", "aquabev", "up", str(prof_path), "--logs", tmp],
                              cwd=REPO, env=env)
        try:
            time.sleep(3)
            with Bus.open(prof.bus) as bus:
                drive(bus, args.seconds)
        finally:
            up.send_signal(signal.SIGINT)
            try:
                up.wait(60)
            except subprocess.TimeoutExpired:
                up.kill()
        args.out.parent.mkdir(parents=True, exist_ok=True)
        n, res = recover(raw, args.out)
    print(f"wrote {n} messages to {args.out} ({args.out.stat().st_size / 1e6:.2f} MB, camera tilt "
          f"{prof.camera.tilt_deg:g}°"
          f"{', truncated: ' + res.error if res.truncated else ''})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
