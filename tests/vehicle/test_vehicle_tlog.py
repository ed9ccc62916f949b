"""The telemetry decoder on a real ArduSub log.

Data: ../shared/data/ardusub/small.tlog, from clydemcqueen/ardusub_log_tools (testing/small.tlog at
2b7c8b137e265b2fc3d75659390628ede9b5b6aa), MIT licence, Copyright (c) 2023-2025 Clyde McQueen.
"""

from __future__ import annotations

import json

import pytest

from tests.conftest import SHARED, run_cli
from vehicle.telemetry import TelemetryDecoder
from vehicle.tlog import summarise

TLOG = SHARED / "data" / "ardusub" / "small.tlog"
pytestmark = pytest.mark.skipif(not TLOG.exists(), reason=f"reference log {TLOG} not present")


@pytest.fixture(scope="module")
def summary():  # type: ignore[no-untyped-def]
    return summarise(TLOG)


def test_manual_mode_one_arm_one_disarm(summary):
    assert summary.modes == ["MANUAL"]
    assert [t["armed"] for t in summary.armed_transitions] == [True, False]
    assert (
        206 < summary.armed_transitions[0]["t_s"] < 207.5
        and 222 < summary.armed_transitions[1]["t_s"] < 223.5
    )


def test_attitude_near_20_hz_and_heartbeat_1_hz(summary):
    assert summary.rates_hz["ATTITUDE"] == pytest.approx(19.94, abs=0.3)
    assert summary.rates_hz["HEARTBEAT"] == pytest.approx(1.0, abs=0.05)
    assert summary.rates_hz["VFR_HUD"] == pytest.approx(11.63, abs=0.3)


def test_bad_crc_packets_counted_without_stopping(summary):
    assert summary.bad_packets == 4
    assert summary.messages > 35000  # read to the end despite them
    assert summary.duration_s == pytest.approx(263.4, abs=0.5)


def test_depth_from_scaled_pressure2_with_ardusubs_formula(summary):
    lo, hi = summary.depth_range_m
    assert -0.05 < lo < hi < 0.05  # at the surface: within a few cm


def test_decoder_ignores_blueos_heartbeat_that_says_armed():
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=194)
    hb = mav.heartbeat_encode(18, 8, 128, 0, 4)  # BlueOS onboard service: base_mode 128
    hb._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=194)
    dec = TelemetryDecoder()
    assert dec.feed(hb, 1) == [] and not dec.armed and dec.mode == "UNKNOWN"
    qgc = mav.heartbeat_encode(6, 8, 192, 0, 4)
    qgc._header = mavlink.MAVLink_header(0, srcSystem=255, srcComponent=190)
    dec.feed(qgc, 2)
    assert not dec.armed and dec.mode == "UNKNOWN"
    ap = mav.heartbeat_encode(12, 3, 209, 4, 4)
    ap._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    assert set(dec.feed(ap, 3)) == {"armed", "mode GUIDED"} and dec.armed


def test_depth_formula_uses_surface_pressure_and_specific_gravity():
    dec = TelemetryDecoder(surface_pressure_pa=101300.0, baro_spec_grav=1.024)
    assert dec.depth_from_pressure((101300.0 + 9800 * 1.024 * 2.0) / 100) == pytest.approx(2.0)
    dec2 = TelemetryDecoder()
    dec2.params["BARO2_GND_PRESS"] = 101480.0
    assert dec2.depth_from_pressure(1014.80) == pytest.approx(0.0)


def test_inspect_cli_json():
    r = run_cli("vehicle", "inspect", str(TLOG), "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {"duration_s", "modes", "armed_transitions", "bad_packets", "rates_hz"} <= set(d)
    assert d["modes"] == ["MANUAL"] and d["bad_packets"] == 4 and len(d["armed_transitions"]) == 2


def test_inspect_cli_bad_input_exits_2(tmp_path):
    r = run_cli("vehicle", "inspect", str(tmp_path / "missing.tlog"), timeout=60)
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 4)
    r = run_cli("vehicle", "inspect", str(junk), timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
