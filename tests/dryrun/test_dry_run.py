"""A CI-sized dry run: the complete stack (simulator with the ArduSub and Sonar 3D-15 emulators, vehicle,
sonar_driver, perception with the shipped model, mission, recorder) closed-loop through the launcher and
the operator path, on free ports. The mission must end, with no collision and some coverage, and the
recording must be valid and replay."""

from __future__ import annotations

import json

import pytest

from bus.mcap_read import ReadResult, iter_messages
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dry") / "run"
    # 30 s of mission: it explores from ~3 s, has asked the planner and covered targets by ~10 s, and comes home by
    # itself (a 75 s mission took 102 s of simulated time, this one about half)
    r = run_cli("dry-run", "--world", "L-1", "--time-limit", "30", "--speed", "0", "--isolated", "--json",
                "--out", str(out), timeout=900)
    return r, out


def test_dry_run_ends_without_collisions_and_covers_targets(dry_run):
    r, out = dry_run
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout)
    assert res["state"] == "DONE"
    assert res["collisions"] == 0
    assert res["coverage_pct"] > 0 and res["targets_covered"] >= 1
    assert res["explored_area_m2"] > 5.0
    assert res["vlm_calls"] >= 1  # the planner was asked at least once (offline backend)
    for key in ("time_s", "deviations", "recording"):
        assert key in res
    assert (out / "report" / "trajectory.png").stat().st_size > 10_000
    assert (out / "report" / "map_structure_structure.png").exists()


def test_dry_run_recording_is_valid_and_replays(dry_run, router):
    r, out = dry_run
    rec = out / "recording.mcap"
    res = ReadResult()
    counts: dict[str, int] = {}
    for m in iter_messages(rec, res):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert not res.truncated
    for topic in ("camera/image", "sonar/points", "nav/pose", "vehicle/state", "perception/bev", "cmd/setpoint",
                  "map/structure", "mission/status", "sim/truth"):
        assert counts.get(topic, 0) > 0, (topic, counts)
    rp = run_cli("replay", str(rec), "--speed", "50", "--topics", "mission/status", endpoint=router, timeout=120)
    assert rp.returncode == 0, rp.stderr
    assert f"replayed {counts['mission/status']} messages" in rp.stderr


def test_dry_run_bad_input():
    r = run_cli("dry-run", "--world", "Z-9", "--isolated")
    assert r.returncode == 2 and "--world" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("dry-run", "--frontend", "sonar")
    assert r.returncode == 2
