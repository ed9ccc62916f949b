"""MAVLink 2 signing between the stack and ArduSub (issue #18 item 5): the link and the ArduSub emulator on
loopback with the same key talk; unsigned or forged traffic from a third socket is refused on both sides and
counted; a wrong key means no link; a bad key file is a profile error (exit 2) naming the file."""

from __future__ import annotations

import socket
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import vehicle.connection  # noqa: F401  (MAVLINK20 before pymavlink's dialect is used)
from aquabev import stack as profile_mod
from aquabev.cli import main as cli_main
from bus.clock import WallClock
from sim_shim.ardusub import cli as emulator_cli
from sim_shim.ardusub.autopilot import ArduSubEmulator, EmulatorConfig
from sim_shim.ardusub.runner import EmulatorThread
from tests.ardusub_helpers import free_udp_port, vehicle_config, wait_until
from vehicle import signing
from vehicle.config import SigningConfig
from vehicle.link import Link

PASSPHRASE = "tether-lab-2026"
MANUAL, GUIDED = 19, 4


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    p = tmp_path / "signing-key"
    p.write_text(PASSPHRASE + "\n")
    return p


def _pair(key_file: Path, emu_key: bytes | None, require: bool = True) -> tuple[EmulatorThread, Link, int, int]:
    """An emulator on udpin (so a third socket can reach it) and a Link on udpin that the emulator sends to."""
    link_port, emu_port = free_udp_port(), free_udp_port()
    emu = ArduSubEmulator(
        [f"udpout:127.0.0.1:{link_port}", f"udpin:127.0.0.1:{emu_port}"],
        config=EmulatorConfig(signing_key=emu_key, signing_require=emu_key is not None),
    )
    th = EmulatorThread(emu)
    cfg = vehicle_config(
        link_port,
        pilot_input_failsafe=False,
        signing=SigningConfig(key_file=str(key_file), link_id=3, require=require),
    )
    link = Link(cfg, WallClock())
    link.open()
    th.__enter__()
    return th, link, link_port, emu_port


@pytest.fixture
def pair(key_file: Path) -> Iterator[tuple[ArduSubEmulator, Link, int, int]]:
    th, link, link_port, emu_port = _pair(key_file, signing.passphrase_key(PASSPHRASE))
    try:
        assert wait_until(lambda: link.up, 10), "no signed autopilot heartbeat"
        yield th.emu, link, link_port, emu_port
    finally:
        link.close()
        th.stop()


def _send(port: int, msg: Any, mav: Any) -> bytes:
    buf = bytes(msg.pack(mav))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(buf, ("127.0.0.1", port))
    return buf


def test_key_file_is_the_sha256_of_its_passphrase(key_file):
    import hashlib

    assert signing.key_from_file(key_file) == hashlib.sha256(PASSPHRASE.encode()).digest()


def test_signed_commands_and_heartbeats_flow(pair):
    emu, link, _, _ = pair
    assert link.arm().result(10) == "ACCEPTED" and emu.armed
    assert link.set_mode("GUIDED").result(10) == "ACCEPTED" and emu.mode == GUIDED
    assert emu.endpoints[0].conn.mav.signing.goodsig_count > 0  # our packets arrived signed and checked
    assert link.conn.mav.signing.goodsig_count > 0  # and so did the emulator's
    assert emu.signature_rejected == 0 and link.signature_rejected == 0


def test_unsigned_command_from_a_third_socket_is_refused(pair):
    emu, link, _, emu_port = pair
    assert emu.mode == MANUAL
    spoofer = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)  # the GCS sysid, but no key
    for _ in range(3):
        _send(emu_port, spoofer.command_long_encode(1, 1, 176, 0, 1, GUIDED, 0, 0, 0, 0, 0), spoofer)
        _send(emu_port, spoofer.set_mode_encode(1, 1, GUIDED), spoofer)
        _send(emu_port, spoofer.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), spoofer)
        _send(emu_port, spoofer.manual_control_encode(1, 1000, 0, 500, 0, 0), spoofer)
    assert wait_until(lambda: emu.signature_rejected >= 12, 5), emu.signature_rejected
    time.sleep(0.3)
    assert emu.mode == MANUAL and not emu.armed
    assert emu.endpoints[1].packets_in == 0  # the spoofer's endpoint: nothing reached the autopilot
    assert "SET_MODE" not in emu.rx_counts and "MANUAL_CONTROL" not in emu.rx_counts
    # a radio's RADIO_STATUS is the one message ArduPilot accepts unsigned
    _send(emu_port, spoofer.radio_status_encode(200, 190, 100, 50, 40, 0, 0), spoofer)
    assert wait_until(lambda: emu.rx_counts.get("RADIO_STATUS", 0) == 1, 5)
    assert link.set_mode("GUIDED").result(10) == "ACCEPTED"  # the signed link still commands it


def test_replayed_signed_command_is_refused(pair, key_file):
    emu, link, _, emu_port = pair
    signer = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    signing.setup_encoder(signer, signing.key_from_file(key_file), 7)
    buf = _send(emu_port, signer.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), signer)
    assert wait_until(lambda: emu.armed, 5)  # a genuine signed command from another holder of the key
    link.disarm().result(10)
    other_port = emu.endpoints[0].conn.port.getsockname()[1]  # the endpoint the link talks to
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(buf, ("127.0.0.1", emu_port))  # the same bytes again: an old timestamp
        s.sendto(buf, ("127.0.0.1", other_port))  # and into another endpoint: one stream table, as ArduPilot
    assert wait_until(lambda: emu.signature_rejected >= 2, 5), emu.signature_rejected
    time.sleep(0.3)
    assert not emu.armed


def test_unsigned_spoofed_heartbeat_to_the_link_is_dropped_and_counted(pair):
    emu, link, link_port, _ = pair
    spoofer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # claims to be the autopilot
    hb = spoofer.heartbeat_encode(12, 3, 81 | 128, GUIDED, 4, 3)  # "armed, GUIDED"
    ack = spoofer.command_ack_encode(400, 0, 0, 0, 0, 0)
    before = link.signature_rejected
    for _ in range(5):
        _send(link_port, hb, spoofer)
        _send(link_port, ack, spoofer)
    assert wait_until(lambda: link.signature_rejected >= before + 10, 5), link.signature_rejected
    time.sleep(0.3)
    assert link.hb.mode == MANUAL and link.hb.armed is False  # the spoof never reached the state
    seen = []
    while not link.inbox.empty():
        seen.append(link.inbox.get_nowait()[0])
    assert not any(m.get_type() == "HEARTBEAT" and m.custom_mode == GUIDED for m in seen)


def test_forged_signature_with_a_future_timestamp_does_not_cut_the_link(key_file, tmp_path):
    """pymavlink alone records a forged packet's timestamp before comparing its signature; one forged
    heartbeat stamped far in the future would then make every genuine one "old" (vehicle/signing.py)."""
    th, link, link_port, _ = _pair(key_file, signing.passphrase_key(PASSPHRASE))
    try:
        assert wait_until(lambda: link.up, 10)
        forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        signing.setup_encoder(forger, signing.passphrase_key("not-the-right-key"), th.emu.cfg.signing_link_id)
        forger.signing.timestamp = signing.now_timestamp() + 10**12  # ~115 days ahead
        _send(link_port, forger.heartbeat_encode(12, 3, 81, MANUAL, 3, 3), forger)
        assert wait_until(lambda: link.signature_rejected >= 1, 5)
        good = link.conn.mav.signing.goodsig_count
        assert wait_until(lambda: link.conn.mav.signing.goodsig_count > good + 5, 10)  # genuine ones still pass
        assert link.up
    finally:
        link.close()
        th.stop()


def test_wrong_key_means_no_link(key_file):
    th, link, _, _ = _pair(key_file, signing.passphrase_key("another-passphrase"))
    try:
        assert wait_until(lambda: link.signature_rejected >= 3 and th.emu.signature_rejected >= 3, 10)
        assert not link.up and link.hb.mode is None
        assert "HEARTBEAT" not in th.emu.rx_counts and not th.emu.armed
    finally:
        link.close()
        th.stop()


def test_unsigned_autopilot_means_no_link_when_required(key_file):
    th, link, _, _ = _pair(key_file, None)
    try:
        assert wait_until(lambda: link.signature_rejected >= 3, 10)
        assert not link.up
    finally:
        link.close()
        th.stop()


def test_not_required_signs_but_accepts_an_unsigned_autopilot(key_file):
    th, link, _, _ = _pair(key_file, None, require=False)
    try:
        assert wait_until(lambda: link.up, 10)
        assert link.signature_rejected == 0
        assert wait_until(lambda: th.emu.endpoints[0].conn.mav.signing.sig_count > 0, 5)  # ours are signed
        assert link.arm().result(10) == "ACCEPTED"  # a keyless autopilot ignores the signature
    finally:
        link.close()
        th.stop()


def test_signing_set_up_on_the_vehicle_as_mavproxy_does(key_file):
    """MAVProxy's `signing setup PASSPHRASE` sends SETUP_SIGNING with the passphrase's key: from then on the
    autopilot signs, our link (same passphrase in its key file) comes up, and unsigned input is refused,
    including an unsigned attempt to turn signing off again."""
    th, link, _, emu_port = _pair(key_file, None)
    try:
        assert wait_until(lambda: link.signature_rejected >= 2, 10) and not link.up  # unsigned autopilot
        gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        key = signing.passphrase_key(PASSPHRASE)
        _send(emu_port, gcs.setup_signing_encode(1, 1, list(key), signing.now_timestamp()), gcs)
        assert wait_until(lambda: link.up, 10), "the link did not come up once the autopilot signs"
        _send(emu_port, gcs.setup_signing_encode(1, 1, [0] * 32, 0), gcs)  # unsigned: refused
        _send(emu_port, gcs.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), gcs)
        assert wait_until(lambda: th.emu.signature_rejected >= 2, 5)
        assert th.emu.signing_key == key and not th.emu.armed
        assert link.arm().result(10) == "ACCEPTED"
    finally:
        link.close()
        th.stop()


# --- the key file at load --------------------------------------------------------------------------------
BAD_KEYS = {
    "missing": None,
    "empty": b"",
    "short": b"abc\n",
    "space": b"two words here\n",
    "two lines": b"first-line\nsecond-line\n",
    "not ascii": "pässphrase-long".encode(),
    "too long": b"x" * 65 + b"\n",
}


@pytest.mark.parametrize("case", list(BAD_KEYS))
def test_bad_key_file_is_a_profile_error_naming_the_file(tmp_path, capsys, case):
    key = tmp_path / "signing-key"
    if BAD_KEYS[case] is not None:
        key.write_bytes(BAD_KEYS[case])
    data = tomllib.loads(profile_mod.resolve("pool").read_text())
    data = profile_mod.merge(data, {"vehicle": {"signing": {"key_file": str(key)}}})
    p = tmp_path / "p.toml"
    p.write_text(tomli_w.dumps(data))
    rc = cli_main(["config", "check", str(p)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "key vehicle.signing.key_file" in err and str(key) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_good_key_file_loads(tmp_path, key_file, capsys):
    data = tomllib.loads(profile_mod.resolve("pool").read_text())
    data = profile_mod.merge(data, {"vehicle": {"signing": {"key_file": str(key_file), "link_id": 9}}})
    p = tmp_path / "p.toml"
    p.write_text(tomli_w.dumps(data))
    assert cli_main(["config", "check", str(p)]) == 0, capsys.readouterr().err
    prof = profile_mod.load(p)
    assert prof.vehicle.signing.require is True and prof.vehicle.signing.link_id == 9
    assert PASSPHRASE not in capsys.readouterr().out  # the passphrase is never printed


def test_link_id_out_of_range_is_a_profile_error(tmp_path, key_file, capsys):
    data = tomllib.loads(profile_mod.resolve("pool").read_text())
    data = profile_mod.merge(data, {"vehicle": {"signing": {"key_file": str(key_file), "link_id": 300}}})
    p = tmp_path / "p.toml"
    p.write_text(tomli_w.dumps(data))
    assert cli_main(["config", "check", str(p)]) == 2
    assert "key vehicle.signing.link_id" in capsys.readouterr().err


def test_emulator_cli_bad_key_file_exits_2(tmp_path, capsys):
    port = free_udp_port()
    rc = emulator_cli.main(["--mavlink", f"udpout:127.0.0.1:{port}", "--signing-key", str(tmp_path / "nope")])
    err = capsys.readouterr().err
    assert rc == 2 and str(tmp_path / "nope") in err and "Traceback" not in err
    rc = emulator_cli.main(["--mavlink", f"udpout:127.0.0.1:{port}", "--signing-require"])
    assert rc == 2 and "--signing-key" in capsys.readouterr().err


def test_the_vehicle_service_counts_refused_messages_in_its_health(router, key_file):
    """The service (real Zenoh router, real link) arms through the signed link and reports spoofed traffic
    as its `mavlink_signature_rejected` health counter."""
    import threading

    from bus.session import Bus
    from tests.ardusub_helpers import profile_with
    from vehicle.service import VehicleService

    port = free_udp_port()
    vcfg = vehicle_config(port, signing=SigningConfig(key_file=str(key_file)))
    prof = profile_with(vcfg)
    key = signing.passphrase_key(PASSPHRASE)
    emu = ArduSubEmulator([f"udpout:127.0.0.1:{port}"], config=EmulatorConfig(signing_key=key, signing_require=True))
    with EmulatorThread(emu):
        svc = VehicleService(config=prof)
        t = threading.Thread(target=svc.run, daemon=True)
        t.start()
        bus = Bus.open(prof.bus)
        try:
            assert wait_until(lambda: svc.link.up, 20)
            assert bus.query("vehicle/cmd/arm", {}, timeout_s=10).get("ok") and emu.armed
            spoofer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            for _ in range(4):
                _send(port, spoofer.heartbeat_encode(12, 3, 81, MANUAL, 3, 3), spoofer)
            assert wait_until(lambda: svc.health().counters.get("mavlink_signature_rejected", 0) >= 4, 10)
            assert emu.armed and emu.mode == GUIDED
        finally:
            bus.close()
            svc.stop()
            t.join(10)


def test_emulator_cli_reads_the_same_key_file(key_file):
    import argparse

    ap = argparse.ArgumentParser()
    emulator_cli.add_arguments(ap)
    args = ap.parse_args(["--mavlink", "udpout:127.0.0.1:14550", "--signing-key", str(key_file), "--signing-require"])
    cfg = emulator_cli._config(args)
    assert cfg.signing_key == signing.key_from_file(key_file) and cfg.signing_require
