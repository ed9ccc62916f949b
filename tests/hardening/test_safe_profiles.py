"""Safe profiles (issue #18 item 3): every dangerous value is refused at load with exit 2 and one line
naming the key; a hardware profile must write its own safety table, and the site bounds fence and band."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from aquabev import stack as profile_mod
from aquabev.cli import main as cli_main

SIM = tomllib.loads(profile_mod.resolve("sim").read_text())
POOL = tomllib.loads(profile_mod.resolve("pool").read_text())
INF, NAN = float("inf"), float("nan")


def _set(data: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    over: dict[str, Any] = {}
    node = over
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return profile_mod.merge(data, over)


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(tomli_w.dumps(data))
    return p


def _check(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = cli_main(["config", "check", str(path)])
    err = capsys.readouterr().err
    return rc, err


DANGEROUS = [
    ("mission.maps.cell_m", 1e-200),
    ("mission.maps.cell_m", 1e200),
    ("mission.maps.x_max_m", INF),
    ("vehicle.safety.depth_max_m", INF),
    ("vehicle.safety.depth_max_m", 1e6),
    ("vehicle.safety.geofence_box", [-INF, 20.0, -20.0, 20.0]),
    ("vehicle.safety.geofence_box", [-20.0, NAN, -20.0, 20.0]),
    ("vehicle.safety.geofence_polygon", [[0.0, 0.0], [1.0, INF], [2.0, 0.0]]),
    ("vehicle.safety.geofence_polygon", [[0.0, 0.0], [NAN, 1.0], [2.0, 0.0]]),
    ("vehicle.safety.geofence_polygon", [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),  # zero area
    ("vehicle.safety.max_speed_h_m_s", 1e9),
    ("vehicle.safety.max_speed_v_m_s", INF),
    ("vehicle.safety.disarm_after_s", INF),
    ("vehicle.safety.surface_after_s", NAN),
    ("vehicle.link_timeout_s", 1e9),
    ("vehicle.baro_spec_grav", 1e6),
    ("vehicle.message_rates_hz", {"ATTITUDE": 1e9}),
    ("mission.executor.link_timeout_s", 1e9),
    ("mission.executor.arming_timeout_s", NAN),
    ("mission.executor.vz_max", INF),
    ("mission.depth_m", INF),
    ("mission.mddp.v_max", 1e9),
    ("mission.verifier.geofence", [-INF, -15.0, 15.0, 15.0]),
]


@pytest.mark.parametrize("key, value", DANGEROUS, ids=[f"{k}={v}" for k, v in DANGEROUS])
def test_dangerous_value_exits_2_naming_the_key(tmp_path, capsys, key, value):
    p = _write(tmp_path, _set(SIM, key, value))
    rc, err = _check(p, capsys)
    assert rc == 2, err
    assert f"key {key}" in err and str(p) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_non_utf8_byte_exits_2(tmp_path, capsys):
    p = tmp_path / "p.toml"
    p.write_bytes(b'[bus]\nvehicle = "rov\xff"\n')
    rc, err = _check(p, capsys)
    assert rc == 2 and "not UTF-8" in err and "line 2" in err, err
    assert len(err.strip().splitlines()) == 1


def test_hardware_profile_without_safety_table_is_an_error(tmp_path, capsys):
    data = dict(POOL)
    data["vehicle"] = {k: v for k, v in POOL["vehicle"].items() if k != "safety"}
    rc, err = _check(_write(tmp_path, data), capsys)
    assert rc == 2 and "key vehicle.safety" in err and "hardware" in err, err


def test_hardware_profile_without_a_fence_is_an_error(tmp_path, capsys):
    data = _set(POOL, "vehicle.safety.depth_max_m", 1.0)
    for k in ("geofence_polygon", "geofence_box"):
        data["vehicle"]["safety"].pop(k)
    rc, err = _check(_write(tmp_path, data), capsys)
    assert rc == 2 and "key vehicle.safety.geofence_box" in err, err


def test_serial_connection_is_hardware_too(tmp_path, capsys):
    data = _set(SIM, "vehicle.connection", "/dev/ttyACM0")
    data["vehicle"].pop("safety")
    rc, err = _check(_write(tmp_path, data), capsys)
    assert rc == 2 and "key vehicle.safety" in err, err


@pytest.mark.parametrize(
    "key, value",
    [
        ("vehicle.safety.geofence_polygon", [[1.8, 0.0], [0.0, 1.8], [-1.8, 0.0], [0.0, -1.8]]),  # past the wall margin
        ("vehicle.safety.depth_max_m", 1.4),  # under the floor margin of a 1.52 m pool
    ],
)
def test_site_bounds_fence_and_band(tmp_path, capsys, key, value):
    rc, err = _check(_write(tmp_path, _set(POOL, key, value)), capsys)
    assert rc == 2 and f"key {key}" in err and "pool" in err, err


def test_simulated_profile_keeps_the_default_safety_table(tmp_path):
    data = dict(SIM)
    data["vehicle"] = {k: v for k, v in SIM["vehicle"].items() if k != "safety"}
    prof = profile_mod.load(_write(tmp_path, data))
    assert prof.vehicle is not None and prof.vehicle.safety.depth_max_m == 5.0


@pytest.mark.parametrize("name", ["sim", "pool", "replay"])
def test_shipped_profiles_still_load(name):
    assert profile_mod.load(name).name == name


def test_the_vehicle_on_its_own_refuses_a_hardware_profile_without_safety(tmp_path, monkeypatch, capsys):
    """The vehicle reads only its own table (bus/profile.py), and still checks a hardware profile's fence and
    band before it opens the link: `python -m vehicle` without the launcher's whole-profile check."""
    from bus.node import run
    from vehicle.service import VehicleService

    data = dict(POOL)
    data["vehicle"] = {k: v for k, v in POOL["vehicle"].items() if k != "safety"}
    monkeypatch.setenv(profile_mod.ENV_PROFILE, str(_write(tmp_path, data)))
    assert run(VehicleService, argv=[]) == 2
    err = capsys.readouterr().err
    assert "key vehicle.safety" in err and "hardware" in err and err.count("\n") == 1, err
