"""Fault injection on the wire, stream control, and the emulator's command line."""

from __future__ import annotations

import subprocess
import sys
import time

from bus.clock import ManualClock
from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
from sim_shim.ardusub.faults import FaultConfig
from tests.ardusub_helpers import free_udp_port, raw_gcs
from tests.conftest import REPO, child_env, run_cli

T0 = 1_700_000_000 * 10**9


def _pump(emu: ArduSubEmulator, gcs, seconds: float, counts: dict[str, int]) -> None:  # type: ignore[no-untyped-def]
    clock = ManualClock(emu.now_ns or T0)
    for _ in range(int(seconds / 0.05)):
        clock.advance(0.05)
        emu.step(clock.now_ns())
        time.sleep(0.002)
        while (m := gcs.recv_msg()) is not None:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    time.sleep(0.05)
    while (m := gcs.recv_msg()) is not None:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1


def test_corrupted_packets_fail_crc_at_the_receiver_and_a_cut_silences_the_link():
    port = free_udp_port()
    gcs = raw_gcs(port)
    emu = ArduSubEmulator(
        [f"udpout:127.0.0.1:{port}"],
        config=EmulatorConfig(faults=FaultConfig(corrupt=0.2, cut_at_s=4.0, cut_for_s=3.0, seed=3)),
    )
    counts: dict[str, int] = {}
    _pump(emu, gcs, 4.0, counts)
    assert counts.get("BAD_DATA", 0) > 0 and emu.faults.corrupted > 0
    assert counts.get("HEARTBEAT", 0) >= 2
    during: dict[str, int] = {}
    _pump(emu, gcs, 2.5, during)
    assert sum(during.values()) == 0  # nothing crosses a cut link
    after: dict[str, int] = {}
    _pump(emu, gcs, 2.0, after)
    assert after.get("HEARTBEAT", 0) >= 1
    emu.close()
    gcs.close()


def test_default_rates_and_set_message_interval():
    port = free_udp_port()
    gcs = raw_gcs(port)
    emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"])
    counts: dict[str, int] = {}
    _pump(emu, gcs, 5.0, counts)
    assert 45 <= counts["ATTITUDE"] <= 55  # EXTRA1 at 10 Hz by default
    assert 4 <= counts["HEARTBEAT"] <= 6
    assert 9 <= counts["SCALED_PRESSURE2"] <= 11  # RAW_SENS 2 Hz
    gcs.mav.command_long_send(1, 1, 511, 0, 30, 50_000, 0, 0, 0, 0, 0)  # ATTITUDE at 20 Hz
    gcs.mav.command_long_send(1, 1, 511, 0, 137, -1, 0, 0, 0, 0, 0)  # SCALED_PRESSURE2 off
    time.sleep(0.05)
    counts = {}
    _pump(emu, gcs, 5.0, counts)
    assert 95 <= counts["ATTITUDE"] <= 105
    assert counts.get("SCALED_PRESSURE2", 0) == 0
    gcs.mav.request_data_stream_send(1, 1, 10, 4, 1)  # REQUEST_DATA_STREAM EXTRA1 at 4 Hz: no ACK
    gcs.mav.command_long_send(1, 1, 511, 0, 30, 0, 0, 0, 0, 0, 0)  # back to the group rate
    time.sleep(0.05)
    counts = {}
    _pump(emu, gcs, 5.0, counts)
    assert 18 <= counts["ATTITUDE"] <= 22 and 18 <= counts["AHRS2"] <= 22
    emu.close()
    gcs.close()


def test_bad_connection_string_exits_2_with_one_line():
    r = run_cli("sim", "ardusub", "--mavlink", "udpin:localhost", timeout=60)
    assert r.returncode == 2
    assert "udpin:localhost" in r.stderr and "expected" in r.stderr and "Traceback" not in r.stderr


def test_unreachable_serial_device_exits_2():
    r = subprocess.run(
        [sys.executable, "-m", "sim_shim.ardusub", "--mavlink", "/dev/ttyNOSUCH9,57600"],
        cwd=REPO,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert "/dev/ttyNOSUCH9" in r.stderr and "does not exist" in r.stderr and "Traceback" not in r.stderr


def test_help_lists_fault_flags():
    r = run_cli("sim", "ardusub", "--help", timeout=60)
    assert r.returncode == 0
    for flag in (
        "--mavlink",
        "--drop",
        "--delay",
        "--corrupt",
        "--cut-at",
        "--cut-for",
        "--drop-first-ack",
        "--no-position",
        "--no-pilot-failsafe",
    ):
        assert flag in r.stdout
