"""Bad connection strings, unreachable serial devices and bad `[vehicle]` keys: one line, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO, child_env, run_cli
from vehicle.connection import ConnectionStringError, parse

SIM = (REPO / "config" / "sim.toml").read_text()


def _profile(tmp_path: Path, replace: str, by: str) -> Path:
    assert replace in SIM
    p = tmp_path / "p.toml"
    p.write_text(SIM.replace(replace, by))
    return p


def _run_vehicle(profile: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "vehicle", "--profile", str(profile)],
        cwd=REPO,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    "conn", ["udpin:127.0.0.1", "udp-in:127.0.0.1:14550", "tcp:host:99999", "ttyACM0", ""]
)
def test_bad_connection_strings_are_rejected(conn):
    with pytest.raises(ConnectionStringError, match="expected|out of range"):
        parse(conn)


@pytest.mark.parametrize(
    "conn,kind",
    [
        ("udpin:0.0.0.0:14550", "udpin"),
        ("udpout:192.168.2.1:14550", "udpout"),
        ("tcp:127.0.0.1:5777", "tcp"),
        ("/dev/ttyACM0,57600", "serial"),
    ],
)
def test_good_connection_strings(conn, kind):
    c = parse(conn)
    assert c.kind == kind
    if kind == "serial":
        assert (c.device, c.baud) == ("/dev/ttyACM0", 57600)


def test_service_with_bad_connection_string_exits_2(tmp_path):
    r = _run_vehicle(
        _profile(tmp_path, 'connection = "udpin:127.0.0.1:14550"', 'connection = "udpin:nowhere"')
    )
    assert r.returncode == 2, r.stderr
    assert "vehicle.connection" in r.stderr and "udpin:nowhere" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_service_with_unreachable_serial_device_exits_2(tmp_path):
    r = _run_vehicle(
        _profile(tmp_path, 'connection = "udpin:127.0.0.1:14550"', 'connection = "/dev/ttyNOSUCH7"')
    )
    assert r.returncode == 2, r.stderr
    assert "/dev/ttyNOSUCH7" in r.stderr and "does not exist" in r.stderr and "Traceback" not in r.stderr


def test_profile_rejects_unknown_and_bad_vehicle_keys(tmp_path):
    r = run_cli("config", "check", str(_profile(tmp_path, "depth_max_m = 5.0", "depth_max_m = -1.0")))
    assert r.returncode == 2 and "vehicle.safety.depth_min_m" in r.stderr
    r = run_cli("config", "check", str(_profile(tmp_path, "link_timeout_s = 3.0", "link_timeout = 3.0")))
    assert r.returncode == 2 and "link_timeout" in r.stderr and "unknown key" in r.stderr


def test_vehicle_help():
    r = subprocess.run(
        [sys.executable, "-m", "vehicle", "--help"],
        cwd=REPO,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and "--profile" in r.stdout
