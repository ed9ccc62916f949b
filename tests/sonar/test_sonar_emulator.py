"""The emulator alone: acoustics and UDP settings gate the sender; faults; the provider path."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from sim_shim.sonar3d15.emulator import Sonar3D15Emulator  # noqa: E402
from sim_shim.sonar3d15.faults import FaultConfig, FaultInjector  # noqa: E402
from sim_shim.sonar3d15.provider import AcousticSettings, PlaneProvider, pixel_directions  # noqa: E402
from sim_shim.sonar3d15.shots import ProviderSource, RecordingSource  # noqa: E402
from sonar_driver.decode import decode_datagram  # noqa: E402
from sonar_driver.range_messages import SonarCore  # noqa: E402
from tests.conftest import free_port  # noqa: E402
from tests.sonar.sonar_helpers import CAPTURE, capture_packets  # noqa: E402

T0 = 1_800_000_000_000_000_000


def _udp_listener() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    return s


def _drain(s: socket.socket) -> list[bytes]:
    out = []
    try:
        while True:
            out.append(s.recv(65536))
    except TimeoutError:
        return out


def test_sender_honours_acoustics_and_udp_settings() -> None:
    lst = _udp_listener()
    emu = Sonar3D15Emulator(RecordingSource(CAPTURE), http_port=0, multicast_port=free_port())
    try:
        st = emu.state
        st.udp_mode, st.unicast_ip, st.unicast_port = "unicast", "127.0.0.1", lst.getsockname()[1]
        assert emu.step(T0) == 0  # acoustics are off at boot
        st.acoustics_enabled = True
        assert emu.step(T0) == 2  # shot 0: range image + bitmap
        assert emu.step(T0 + 100_000_000) == 0 and emu.step(T0 + 170_000_000) == 2  # at the recorded rate
        st.udp_mode = "disabled"
        assert emu.step(T0 + 400_000_000) == 0
        got = _drain(lst)
        assert len(got) == 4
        imgs = [decode_datagram(g).image for g in got]
        assert [i.sequence_id for i in imgs if i] == [4448, 4448, 4449, 4449]
        assert imgs[0] is not None and imgs[0].device_time_ns == T0  # re-stamped onto the emulator's clock
    finally:
        emu.stop()
        lst.close()


def test_recording_loops_with_continuing_sequence_ids() -> None:
    src = RecordingSource(CAPTURE)
    sent = []
    t = T0
    while len(sent) < 30:
        sent += src.due(t, AcousticSettings())
        t += 20_000_000
    seqs = [decode_datagram(p).image.sequence_id for p in sent]  # type: ignore[union-attr]
    assert seqs[::2] == list(range(4448, 4448 + 15))
    raw = RecordingSource(CAPTURE, restamp=False)
    assert raw.due(T0, AcousticSettings()) == capture_packets()[:2]  # byte for byte


def test_fault_injection_fractions_are_applied_and_counted() -> None:
    inj = FaultInjector(FaultConfig(corrupt_crc=0.2, truncate=0.1, duplicate=0.1, reorder=0.1, garbage=0.1, seed=1))
    pk = capture_packets()
    out: list[bytes] = []
    for _ in range(20):
        out += inj.apply(pk)
    core = SonarCore(publish_points=False)
    for d in out:
        core.feed(d, T0)
    c, i = core.counters, inj.injected
    assert i["corrupt_crc"] > 20 and i["garbage"] > 10 and i["duplicate"] > 10 and i["reorder"] > 10
    originals = set(pk)
    bad = [d for d in out if d not in originals]  # each damaged datagram, duplicates included
    flipped = [d for d in bad if d[:-4] in {o[:-4] for o in originals}]
    assert c["bad_packets"] == len(bad) and c["crc"] == len(flipped) >= i["corrupt_crc"]
    assert c["truncated"] >= i["truncate"] and len(out) == 20 * 12 + i["duplicate"] + i["garbage"]
    assert c["seq_duplicate"] > 0 and c["seq_reordered"] > 0


def test_fault_spec_is_checked() -> None:
    assert FaultConfig.parse("garbage=0.5,seed=3") == FaultConfig(garbage=0.5, seed=3)
    with pytest.raises(ValueError, match="NAME=FRACTION"):
        FaultConfig.parse("bogus=1")
    with pytest.raises(ValueError, match="fraction"):
        FaultConfig.parse("truncate=2")


def test_provider_images_become_packets_the_driver_reads() -> None:
    src = ProviderSource(PlaneProvider(4.0))
    pk = src.due(T0, AcousticSettings(mode="high-frequency", range_max_m=10.0))
    core = SonarCore()
    out = []
    for p in pk:
        out += core.feed(p, T0)
    pc = next(m for t, m in out if t == "sonar/points")
    pts = np.frombuffer(pc.data, "<f4").reshape(-1, 5)
    assert pts.shape[0] == 256 * 64
    np.testing.assert_allclose(pts[:, 0], 4.0, atol=0.002)  # a wall 4 m ahead: x = 4 everywhere
    assert pts[:, 4].min() > 0  # strengths filled
    ri = next(m for t, m in out if t == "sonar/range_image")
    assert ri.frequency_mode == "high-frequency" and abs(ri.fov_h_rad - np.radians(40)) < 1e-6
    d = pixel_directions()
    assert d.shape == (64, 256, 3) and d[0, 0, 1] < 0 and d[0, 0, 2] > 0  # row 0 col 0: left and down
    assert src.due(T0 + 10_000_000, AcousticSettings()) == []  # next shot a period later


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--replay", "/nonexistent.sonar"], "--replay: cannot read /nonexistent.sonar"),
        (["--faults", "bogus=1"], "--faults: fault 'bogus=1'"),
        (["--http", "nohost"], "--http: expected HOST:PORT"),
    ],
)
def test_emulator_cli_bad_input_exits_2(args: list[str], needle: str) -> None:
    from tests.conftest import run_cli

    r = run_cli("sim", "sonar3d15", *args)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
