"""End to end: the emulator process and the driver process over real HTTP and UDP on loopback, onto Zenoh.

Unicast, and multicast (224.0.0.96 joined on 127.0.0.1, which works on Linux loopback) with faults
injected by the emulator and counted by the driver.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import requests

from tests.conftest import REPO, child_env, free_port, stop_process, wait_for  # noqa: E402
from tests.sonar.sonar_helpers import CAPTURE  # noqa: E402


def _profile(tmp: Path, router: str, http_port: int, mode: str, udp_port: int) -> Path:
    p = tmp / "sonar_e2e.toml"
    p.write_text(f"""
clock = "wall"
[bus]
router = "{router}"
[sonar]
host = "127.0.0.1"
http_port = {http_port}
http_backoff_s = 0.1
http_backoff_max_s = 0.5
udp_mode = "{mode}"
udp_port = {udp_port}
iface_ip = "127.0.0.1"
degraded_after_s = 1.5
mount_xyz_m = [0.3, -0.05, 0.12]
mount_rpy_deg = [0.0, 10.0, 0.0]
""")
    return p


@pytest.mark.parametrize("mode", ["unicast", "multicast"])
def test_driver_and_emulator_end_to_end(mode: str, router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from bus.messages import RangeImage

    http_port, udp_port = free_port(), free_port()
    faults = "corrupt_crc=0.15,truncate=0.1,duplicate=0.1,garbage=0.1,seed=7" if mode == "multicast" else ""
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_shim.sonar3d15",
            "--http",
            f"127.0.0.1:{http_port}",
            "--replay",
            str(CAPTURE),
            "--multicast-port",
            str(udp_port),
            "--faults",
            faults,
        ],
        cwd=REPO,
        env=child_env(router),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert emu.stdout is not None
    assert "HTTP on 127.0.0.1" in emu.stdout.readline()
    got: dict[str, list] = {"sonar/range_image": [], "sonar/points": [], "tf": [], "sonar_driver/health": []}
    b = bus_client()
    for topic, box in got.items():
        b.subscribe(topic, lambda _t, m, _r, box=box: box.append(m))
    prof = _profile(tmp_path, router, http_port, mode, udp_port)
    drv = subprocess.Popen(
        [sys.executable, "-m", "sonar_driver", "--profile", str(prof)],
        cwd=REPO,
        env=child_env(router),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert wait_for(lambda: len(got["sonar/points"]) >= 8 and got["tf"], 60), (
            {k: len(v) for k, v in got.items()},
            drv.poll(),
        )
        ri = got["sonar/range_image"][-1]
        assert isinstance(ri, RangeImage) and (ri.width, ri.height) == (256, 64)
        assert len(ri.pixels) == 2 * 256 * 64 and ri.scale_m == 50 / 65536
        pc = got["sonar/points"][-1]
        assert pc.frame_id == "sonar" and [f.name for f in pc.fields] == ["x", "y", "z", "range", "strength"]
        assert 10037 * 20 <= len(pc.data) <= 10976 * 20
        tf = got["tf"][-1].transforms[0]
        assert (tf.parent_frame_id, tf.child_frame_id) == ("base_link", "sonar")
        assert (round(tf.translation.x, 6), round(tf.translation.y, 6)) == (0.3, -0.05)
        assert abs(tf.rotation.y - 0.0871557) < 1e-6  # sin(10°/2): pitched 10° about y
        h = wait_for(
            lambda: next(
                (
                    m
                    for m in reversed(got["sonar_driver/health"])
                    if m.counters.get("range_image", 0) >= 4
                    and (mode == "unicast" or (m.counters.get("bad_packets") and m.counters.get("seq_duplicate")))
                ),
                None,
            ),
            30,
        )
        assert h is not None and h.state == "ok" and h.counters["http_configured"] == 1
        assert h.input_rates_hz["udp"] > 0 and "latency_us" in h.counters
        if mode == "multicast":  # the emulator's faults reach the driver's counters
            assert h.counters["bad_packets"] > 0 and h.counters.get("seq_duplicate", 0) > 0
            c = h.counters
            assert c.get("crc", 0) + c.get("truncated", 0) + c.get("bad_magic", 0) > 0
        stamps = [m.stamp_ns for m in got["sonar/range_image"]]
        assert stamps == sorted(stamps) or mode == "multicast"
        assert requests.get(f"http://127.0.0.1:{http_port}/api/v1/integration/acoustics/enabled", timeout=5).json()
    finally:
        rc, out = stop_process(drv, timeout_s=20)
    assert rc == 0, out
    assert "acoustics disabled" in out
    assert requests.get(f"http://127.0.0.1:{http_port}/api/v1/integration/acoustics/enabled", timeout=5).json() is False
    rc, out = stop_process(emu, timeout_s=20)
    assert rc == 0 and "stopped after" in out


def test_driver_without_sonar_table_exits_2(tmp_path: Path, router: str) -> None:
    p = tmp_path / "nosonar.toml"
    p.write_text('clock = "wall"\n')
    r = subprocess.run(
        [sys.executable, "-m", "sonar_driver", "--profile", str(p)],
        cwd=REPO,
        env=child_env(router),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "no [sonar] table" in r.stderr and "Traceback" not in r.stderr


def test_bad_sonar_table_is_a_profile_error(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[sonar]\nudp_port = 70000\n")
    r = subprocess.run(
        [sys.executable, "-m", "sonar_driver", "--profile", str(p)],
        cwd=REPO,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "key sonar.udp_port" in r.stderr and "Traceback" not in r.stderr


def test_sim_profile_runs_the_emulator_on_the_shared_capture_and_points_the_driver_at_it() -> None:
    from aquabev import stack as profile_mod

    prof = profile_mod.load("sim")
    emu, drv = prof.process("sonar3d15"), prof.process("sonar_driver")
    assert emu is not None and drv is not None and drv.module == "sonar_driver"
    replay = Path(emu.args[emu.args.index("--replay") + 1])
    assert (REPO / replay).resolve() == CAPTURE.resolve()
    assert emu.args[emu.args.index("--http") + 1] == f"{prof.sonar.host}:{prof.sonar.http_port}"  # type: ignore[union-attr]
    pool = profile_mod.load("pool")
    assert pool.sonar is not None and pool.sonar.host == "192.168.194.96" and pool.sonar.udp_mode == "multicast"
