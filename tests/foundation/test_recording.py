"""Record, SIGKILL the recorder mid-stream, recover, replay; replay timing through sim/clock."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

from bus import messages
from bus.mcap_read import iter_messages, recorded_profile
from sim_shim.replay import schedule
from tests.conftest import REPO, child_env, run_cli, wait_for


def test_record_kill_recover_replay(router, bus_client, tmp_path):
    out = tmp_path / "run.mcap"
    rec = subprocess.Popen(
        [sys.executable, "-m", "aquabev", "record", str(out)],
        cwd=REPO,
        env=child_env(router),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    pub = bus_client()
    assert wait_for(lambda: "recorder" in pub.alive_services(0.5), 30)
    time.sleep(0.3)
    sent = []
    for i in range(300):
        msg = messages.NavState(stamp_ns=1_000_000_000 + i * 10_000_000, position=(float(i), 0.0, 0.0))
        pub.publish("nav/pose", msg)
        sent.append(msg)
        time.sleep(0.005)
    time.sleep(1.5)  # more than the recorder's flush period: everything sent is on disk now
    os.kill(rec.pid, signal.SIGKILL)
    rec.wait(10)

    fixed = tmp_path / "fixed.mcap"
    r = run_cli("recover", str(out), str(fixed))
    assert r.returncode == 0, r.stderr
    kept = int(r.stdout.split("kept ")[1].split()[0])
    got = [m for m in iter_messages(fixed) if m.topic == "nav/pose"]
    assert len(got) == len(sent) and kept >= len(sent)
    from bus.codec import decode

    assert [decode("nav/pose", m.data) for m in got] == sent
    assert recorded_profile(fixed)["bus"]["router"] == router

    # Replay at speed 5 into a subscriber; the span of sim/clock vs its wall stamps shows the speed.
    sub = bus_client()
    ticks: list[messages.SimClock] = []
    poses: list[messages.NavState] = []
    lock = threading.Lock()
    sub.subscribe("sim/clock", lambda _t, m, _r: (lock.acquire(), ticks.append(m), lock.release()))
    sub.subscribe("nav/pose", lambda _t, m, _r: (lock.acquire(), poses.append(m), lock.release()))
    time.sleep(0.3)
    r = run_cli("replay", str(fixed), "--speed", "5", endpoint=router)
    assert r.returncode == 0, r.stderr
    assert wait_for(lambda: len(poses) == len(sent), 10)
    assert poses == sent
    sim_span = (ticks[-1].stamp_ns - ticks[0].stamp_ns) / 1e9
    wall_span = (ticks[-1].wall_ns - ticks[0].wall_ns) / 1e9
    assert sim_span > 1.0
    assert 3.5 < sim_span / wall_span < 6.5, (sim_span, wall_span)


def test_replay_of_truncated_file_warns_once(router, tmp_path):
    from bus.recorder import McapRecorder

    path = tmp_path / "a.mcap"
    rec = McapRecorder(path, {"name": "t"})
    from bus.codec import encode

    for i in range(50):
        rec.write("nav/pose", "aquabev.NavState", encode("nav/pose", messages.NavState(stamp_ns=i))[0], i * 1_000_000)
    rec.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    r = run_cli("replay", str(cut), "--speed", "10", endpoint=router)
    assert r.returncode == 0
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 1 and "truncated" in warnings[0]


def test_schedule_scales_and_filters():
    from bus.mcap_read import Message

    msgs = [Message("nav/pose", "aquabev.NavState", int(t * 1e9), 0, b"") for t in (10.0, 10.5, 11.0)]
    msgs.append(Message("tf", "foxglove.FrameTransforms", int(10.2e9), 0, b""))
    steps = [s for s in schedule(msgs, speed=2.0, only={"nav/pose"}) if s.msg]
    assert [round(s.wall_offset_s, 3) for s in steps] == [0.0, 0.25, 0.5]
    steps = [s for s in schedule(msgs, speed=1.0, start_s=0.4) if s.msg]
    assert [s.msg.topic for s in steps] == ["nav/pose", "nav/pose"]


def test_bad_inputs(tmp_path, endpoint):
    r = run_cli("replay", str(tmp_path / "none.mcap"), endpoint=endpoint)
    assert r.returncode == 2 and "no such file" in r.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    r = run_cli("recover", str(junk), str(tmp_path / "o.mcap"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    r = run_cli("record", str(tmp_path / "x.mcap"), "--topics", "no/such", endpoint=endpoint)
    assert r.returncode == 2 and "no/such" in r.stderr
