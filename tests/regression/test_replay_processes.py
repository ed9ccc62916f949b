"""The simulator recording replayed over Zenoh (`aquabev replay`) into the real `python -m perception` and
`python -m mission` processes under `clock = "sim"`, compared with the lockstep reference.

Counts depend on timing (perception keeps only the newest frame), so the test compares per stamp: every
`perception/bev` the process published must carry the stamp of a recorded camera frame, match the
lockstep reference's frame of that stamp within a looser tolerance, and the process must have produced at
least MIN_FRACTION of the frames at the replay's modest speed. The mission must have fused or skipped
exactly the frames perception published, and its explored area must agree with the lockstep run's.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from aquabev import stack as profile_mod
from tests.conftest import REPO, child_env, wait_for
from tests.regression import lockstep
from tests.regression.compare import LOCKSTEP_RULES, REFS, Tolerance, compare_streams

RECORDING = REPO / "tests" / "data" / "regression" / "sim_l1.mcap"
SPEED = 1.0
MIN_FRACTION = 0.8  # the stated window: at least 80 % of the camera frames come out (all, on an idle machine)
# another process, 2 onnxruntime threads: floats within 1e-3, the lockstep rules for exact fields and counts
TOL = Tolerance(abs=1e-3, rel=1e-3, ignore=set(), rules=LOCKSTEP_RULES)


def _health_ok(health: dict[str, Any], names: tuple[str, ...]) -> bool:
    return all(health.get(n) is not None and health[n].state == "ok" for n in names)


def test_replay_through_perception_and_mission(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    prof_path = tmp_path / "replay.toml"
    profile_mod.derive("replay", {"bus": {"router": router},
                                  "mission": {"maps": {"state_dir": str(tmp_path / "mission")}}}, prof_path)
    env = child_env(router, AQUABEV_PROFILE=str(prof_path))
    procs = [subprocess.Popen([sys.executable, "-m", mod], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for mod in ("perception", "mission")]
    try:
        bus = bus_client()
        health: dict[str, Any] = {}
        bevs: list[Any] = []
        bus.subscribe("perception/health", lambda _t, m, _r: health.__setitem__("perception", m))
        bus.subscribe("mission/health", lambda _t, m, _r: health.__setitem__("mission", m))
        bus.subscribe("perception/bev", lambda _t, m, _r: bevs.append(m))
        assert wait_for(lambda: _health_ok(health, ("perception", "mission")), 90), health
        rep = subprocess.run([sys.executable, "-m", "aquabev", "replay", str(RECORDING), "--speed", str(SPEED),
                              "--topics", "camera/image", "nav/pose", "sonar/points", "vehicle/state",
                              "--profile", str(prof_path)],
                             cwd=REPO, env=env, capture_output=True, text=True, timeout=180)
        assert rep.returncode == 0, rep.stderr
        n = len(bevs)
        wait_for(lambda: len(bevs) > n, 3)  # the last frame's inference, if one was in flight
        time.sleep(1.0)
        status = bus.query("mission/cmd/status", {}, timeout_s=10)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
    ref = json.loads((REFS / "sim_l1_lockstep.json").read_text())
    by_stamp = {b["stamp"]: b for b in ref["perception/bev"]}
    out = [lockstep.bev_summary(g) for g in bevs]
    stamps = [b["stamp"] for b in out]
    assert all(s in by_stamp for s in stamps), [s for s in stamps if s not in by_stamp][:3]
    assert stamps == sorted(stamps, key=int) and len(set(stamps)) == len(stamps)
    assert len(out) >= MIN_FRACTION * len(by_stamp), (len(out), len(by_stamp))
    assert compare_streams({"perception/bev": [by_stamp[s] for s in stamps]}, {"perception/bev": out}, TOL) == []
    maps = status["maps"]
    assert maps["frames_fused"] + maps["frames_skipped"] == len(out), (maps, len(out))
    final = ref["mission/maps"][-1]
    assert maps["frames_fused"] >= MIN_FRACTION * final["fused"], (maps, final["fused"])
    assert abs(status["explored_area_m2"] - final["explored_m2"]) <= 0.1 * final["explored_m2"], (
        status["explored_area_m2"], final["explored_m2"])
