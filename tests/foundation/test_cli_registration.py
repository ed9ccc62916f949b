"""Every `aquabev` call registers every command (argparse needs them all for `--help`), so registering must not
import what the commands run: numpy, MuJoCo, OpenCV, Zenoh, the mission core, the simulator. `aquabev --help`
took 0.64–1.15 s on the 2-core machine with them, 0.11–0.15 s without; the suite makes ~100 such calls."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import REPO, child_env

HEAVY = ("numpy", "mujoco", "cv2", "zenoh", "onnxruntime", "torch", "msgspec", "mission.explorer",
         "aquabev.closed_loop", "aquabev.dryrun", "aquabev.stack", "sim_shim.simulator", "sim_shim.worlds.model")

_PROBE = """
import json, sys
from aquabev.cli import build_parser
ap = build_parser()
try:
    ap.parse_args(["--help"])
except SystemExit:
    pass
print(json.dumps(sorted(sys.modules)))
"""


def test_registering_every_command_imports_nothing_they_run() -> None:
    r = subprocess.run([sys.executable, "-c", _PROBE], cwd=REPO, env=child_env(), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    loaded = set(json.loads(r.stdout.strip().splitlines()[-1]))
    assert "aquabev.commands.sim_loop" in loaded and "aquabev.frontends" in loaded  # the probe did register
    assert not [m for m in HEAVY if m in loaded], [m for m in HEAVY if m in loaded]


def test_the_loops_and_the_dry_runs_front_ends_are_the_commands_choices() -> None:
    """The names the CLI offers are the ones the runners take (one list each, in aquabev/frontends.py)."""
    from aquabev import closed_loop, dryrun, frontends, navbench
    from aquabev.cli import build_parser

    assert dryrun.FRONTENDS == frontends.FRONTENDS and closed_loop.FRONTENDS == frontends.TABLE_ORDER
    assert list(frontends.TABLE_ORDER) == navbench.DEFAULT_FRONTENDS
    assert set(frontends.FRONTENDS) == set(frontends.TABLE_ORDER)
    ap = build_parser()
    assert ap.parse_args(["sim", "loop", "--frontend", "truth"]).frontend == "truth"
    assert ap.parse_args(["dry-run", "--frontend", "oracle"]).frontend == "oracle"
    assert ap.parse_args(["bench", "nav"]).frontends == list(frontends.TABLE_ORDER)


def test_sim_loop_registered_lazily_still_checks_its_arguments() -> None:
    from tests.conftest import run_cli

    r = run_cli("sim", "loop", "--world", "Q-1")
    assert r.returncode == 2 and "--world: bad world id 'Q-1'" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("sim", "loop", "--time-limit", "0")
    assert r.returncode == 2 and "--time-limit" in r.stderr and "Traceback" not in r.stderr


_PROFILE_PROBE = """
import json, sys
from aquabev import stack
prof = stack.load("sim")
assert prof.sim.jerlov is not None and prof.vehicle.message_rates_hz  # both checks ran
print(json.dumps(sorted(sys.modules)))
"""


def test_loading_a_profile_imports_neither_the_renderer_nor_the_telemetry_decoder() -> None:
    """Every process of the stack loads the profile; checking `[sim] jerlov` and `[vehicle].message_rates_hz`
    reads two tables (sim_shim/jerlov.py, vehicle/mavlink_ids.py), not MuJoCo, OpenCV or the decoder."""
    r = subprocess.run([sys.executable, "-c", _PROFILE_PROBE], cwd=REPO, env=child_env(), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    loaded = set(json.loads(r.stdout.strip().splitlines()[-1]))
    assert "sim_shim.jerlov" in loaded and "vehicle.mavlink_ids" in loaded
    heavy = ("mujoco", "cv2", "sim_shim.appearance", "sim_shim.camera", "vehicle.telemetry", "pymavlink.mavutil")
    assert not [m for m in heavy if m in loaded], [m for m in heavy if m in loaded]
