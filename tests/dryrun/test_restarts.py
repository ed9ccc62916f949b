"""Restarts mid-mission in a real, isolated dry run (simulator, vehicle, mission, recorder under the launcher;
the truth front end, so no perception process): a SIGKILL of the vehicle service, which the launcher restarts,
does not end the mission (it waits the grace period, then explores on and ends normally), and a SIGKILL of the
mission service in the sim profile (`on_restart = "resume"`) comes back exploring the same mission with its
saved maps. Both kills in one run, the vehicle's first (one stack to start, not two). What happened is read
from the recording's mission/status."""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from aquabev.dryrun import DryRun, DryRunOptions
from aquabev.stack import merge
from bus.mcap_read import ReadResult, iter_messages
from bus.messages import SyncAck
from bus.session import Bus
from mission.maps import WorldMaps

# 12 s of mission, exploring from ~3 s (arming first): the vehicle is killed at once, the mission once it has saved
# its maps after the vehicle's return (~6 s), so seconds of exploring follow each restart
TIME_LIMIT_S = 12.0
# the sonar off (neither restart involves it: its ray casting is simulator work the test has no use for), at most
# 4 s of the way home before surfacing where it is (a normal end: RETURNING's timeout leads to SURFACING, DONE),
# maps saved every 1 s, not 10
LIGHT = {"sim": {"sonar_emulator": ""},
         "mission": {"executor": {"returning_timeout_s": 4.0}, "maps": {"save_period_s": 1.0}}}


HOLDER = "restart-test"  # this test as one more synchronous consumer of the simulator's camera frames


class Run:
    """A dry run on a thread; `kill(name)` SIGKILLs one of its processes (the pid from the launcher's log).

    The test is one of the simulator's synchronous nodes ([sim].sync_nodes, with the mission): it answers every
    camera frame on sim/sync at once, except while `holding`, which keeps the simulated world still. Starting a
    Python process takes seconds of wall time on a loaded 2-core machine, which the simulator would count as
    seconds of simulated time (and the autopilot's 3 s pilot-input failsafe with it), so each restart is made with
    the world held (one unanswered frame) from just before the kill until the new process is up: the restart then
    costs the simulated time its links take to come up, as a quick restart on a quiet machine does."""

    def __init__(self, out: Path):
        self.out = out
        # the vehicle outside the barrier ([vehicle].sync off): a killed vehicle process cannot answer its frames,
        # and the world is to stand still only while this test holds it
        extra = merge(LIGHT, {"sim": {"sync_nodes": ["mission", HOLDER], "sync_timeout_s": 120.0},
                              "vehicle": {"sync": False}})
        self.dr = DryRun(DryRunOptions(world="L-1", frontend="truth", time_limit_s=TIME_LIMIT_S, isolated=True,
                                       quiet=True, out_dir=out, extra=extra))
        self.result: dict[str, Any] = {}
        self.error: BaseException | None = None
        self.holding = threading.Event()
        self.held: int | None = None  # the frame not answered while holding
        self.mission_acked = 0  # the newest frame the mission has answered
        self.mission_health = 0  # mission/health messages received (the service's loop runs)
        self.bus: Bus | None = None
        threading.Thread(target=self._answer_frames, daemon=True).start()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _answer_frames(self) -> None:
        self.bus = Bus.open(self.dr.prof.bus, retry_s=60.0)

        def on_frame(_t: str, msg: Any, _r: int) -> None:
            stamp = msg.timestamp.ToNanoseconds()
            if self.holding.is_set():
                self.held = stamp
            else:
                self.bus.publish("sim/sync", SyncAck(node=HOLDER, stamp_ns=stamp))  # type: ignore[union-attr]

        def on_sync(_t: str, msg: Any, _r: int) -> None:
            if msg.node == "mission" and not msg.phase:
                self.mission_acked = max(self.mission_acked, msg.stamp_ns)

        def on_health(_t: str, _msg: Any, _r: int) -> None:
            self.mission_health += 1

        self.bus.subscribe("sim/sync", on_sync)
        self.bus.subscribe("mission/health", on_health)
        self.bus.subscribe("camera/image", on_frame)

    def hold(self) -> int:
        """Hold the next frame: the simulated world stands still until `release`."""
        self.holding.set()
        return self.wait("the simulator to wait on a held frame", lambda: self.held, 30)

    def release(self) -> None:
        self.holding.clear()
        if self.held is not None and self.bus is not None:
            self.bus.publish("sim/sync", SyncAck(node=HOLDER, stamp_ns=self.held))
        self.held = None

    def _run(self) -> None:
        try:
            self.result = self.dr.run()
        except BaseException as e:  # noqa: BLE001 - reported by the test
            self.error = e

    def wait(self, what: str, cond, timeout_s: float = 120.0) -> Any:  # type: ignore[no-untyped-def]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            assert self.thread.is_alive() or self.error is None, self.error
            v = cond()
            if v:
                return v
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {what}")

    def starts(self, name: str) -> list[int]:
        log = self.out / "launcher.log"
        lines = log.read_text(errors="replace").splitlines() if log.exists() else []
        return [int(ln.split("(pid ")[1].split(")")[0]) for ln in lines if f"started {name} (pid " in ln]

    def kill(self, name: str) -> int:
        """SIGKILL the process; returns the wall time (ns) just before, the recording's time base."""
        pid = self.starts(name)[-1]
        t = time.time_ns()
        os.kill(pid, signal.SIGKILL)
        self.wait(f"the launcher to restart {name}", lambda: len(self.starts(name)) >= 2, 30)
        return t

    def finish(self) -> dict[str, Any]:
        self.thread.join(240)
        if self.bus is not None:
            self.bus.close()
        assert not self.thread.is_alive(), "the dry run did not end"
        assert self.error is None, self.error
        return self.result


def statuses(rec: Path) -> list[tuple[int, dict[str, Any]]]:
    res = ReadResult()
    out = [(m.log_time_ns, json.loads(m.data)) for m in iter_messages(rec, res) if m.topic == "mission/status"]
    assert not res.truncated, res.error
    return sorted(out, key=lambda s: s[0])


def exploring(run: Run, min_elapsed_s: float) -> bool:
    st = run.dr.status
    return st is not None and st.state == "EXPLORING" and st.elapsed_s >= min_elapsed_s


def vehicle_gap_s(rec: Path, killed_ns: int) -> float:
    """Simulated seconds from the killed vehicle process' last vehicle/state to the new one's first with its
    link up (what the mission had to wait); inf when the new one had no link up before the run ended."""
    last, back = None, None
    for m in iter_messages(rec):
        if m.topic == "vehicle/state":
            st = json.loads(m.data)
            if m.log_time_ns <= killed_ns:
                last = st["stamp_ns"]
            elif back is None and st["link"]["up"]:
                back = st["stamp_ns"]
    assert last is not None, "no vehicle/state before the kill"
    return (back - last) / 1e9 if back is not None else math.inf


def saved_while_exploring(run: Run, after_s: float) -> dict[str, Any] | None:
    """The mission's saved record, once a save while EXPLORING is from after `after_s` of the mission."""
    try:
        rec = json.loads((run.out / "mission" / "mission.json").read_text())
    except (OSError, ValueError):
        return None
    return rec if rec["state"] == "EXPLORING" and rec["elapsed_s"] >= after_s else None


def kill_mission(run: Run, after_s: float) -> dict[str, Any]:
    """Once the mission has saved its maps while exploring after `after_s`, SIGKILL it with the world held (a frame
    the mission has answered: the new process is not asked for it) and release the world once the new process'
    loop runs (its second health message: it has subscribed to what it answers)."""
    run.wait("the mission to save its maps while exploring",
             lambda: exploring(run, 0) and saved_while_exploring(run, after_s), 150)
    mission = run.dr.prof.mission
    assert mission is not None
    saved = WorldMaps(mission.maps)
    saved.load(run.out / "mission" / "maps.npz")
    held = run.hold()
    run.wait("the mission's answer to the held frame", lambda: run.mission_acked >= held, 30)
    killed_ns = run.kill("mission")
    n = run.mission_health
    run.wait("the new mission process' health", lambda: run.mission_health >= n + 2, 120)
    run.release()
    return {"mission_killed_ns": killed_ns, "saved_area": saved.explored_area_m2()}


@pytest.fixture(scope="module")
def restarts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One run, two restarts: the vehicle's as soon as the mission explores, then the mission's once it has saved
    its maps after the vehicle's return. Should the first end the mission (the vehicle back too late, see the
    test), the mission's restart is made in a second run."""
    d = tmp_path_factory.mktemp("restarts")
    run = Run(d / "run")
    run.wait("the mission to explore", lambda: exploring(run, 0.0), 150)
    run.hold()
    out: dict[str, Any] = {"run": run, "vehicle_killed_ns": run.kill("vehicle")}
    assert run.bus is not None
    run.wait("the new vehicle process' token", lambda: "vehicle" in run.bus.alive_services(0.5), 120)  # type: ignore
    run.release()

    def went_on_or_ended() -> Any:
        """The mission's status once the vehicle is back (or given up on): it explores on, or ends."""
        st = run.dr.status
        ended = st is not None and st.state in ("RETURNING", "SURFACING", "DONE", "ABORTED")
        if st is not None and ("vehicle service back" in mission_log(run) or ended):
            return st
        return None

    back = run.wait("the mission to go on or end", went_on_or_ended, 120)
    if back.state == "EXPLORING":
        out.update(kill_mission(run, back.elapsed_s + 1.5))  # a save from after the vehicle's return
        out["result"] = out["mission_result"] = run.finish()
        out["mission_run"] = run
    else:
        out["result"] = run.finish()
        second = Run(d / "second")
        second.wait("the mission to explore", lambda: exploring(second, 0.0), 150)
        out.update(kill_mission(second, 4.5))  # a periodic save after the one on entering EXPLORING (~3 s)
        out["mission_result"] = second.finish()
        out["mission_run"] = second
    return out


def mission_log(run: Run) -> str:
    log = run.out / "logs" / "mission.log"
    return log.read_text(errors="replace") if log.exists() else ""


def test_a_vehicle_restart_mid_mission_is_waited_for_and_the_mission_ends_normally(restarts: dict[str, Any]) -> None:
    run, res, killed_ns = restarts["run"], restarts["result"], restarts["vehicle_killed_ns"]
    rec = Path(res["recording"])
    after = [s for t, s in statuses(rec) if t > killed_ns]
    states = [s["state"] for s in after]
    assert states and states[0] == "EXPLORING", states[:5]
    assert {s["mission_id"] for s in after} == {res["mission_id"]}
    log = mission_log(run)
    assert "vehicle service went away" in log
    # How long the restart took in simulated time depends on this machine's load (starting a Python process
    # against the simulator's pace); the default grace period is 2 s, the autopilot's pilot-input failsafe
    # disarms after 3 s. Either outcome is checked for what it must be; the margin keeps the boundary out.
    gap = vehicle_gap_s(rec, killed_ns)
    if gap > 2.6:
        assert res["state"] == "ABORTED" and "not back within 2 s" in log, (gap, res)
        pytest.skip(f"the vehicle restart took {gap:.1f} s of simulated time here (> the 2 s grace): aborted, as it"
                    " must; the within-grace case needs a less loaded machine")
    if gap < 1.6:
        assert res["state"] == "DONE", (gap, res)
        # the mission's own restart later in the run is at most a moment PAUSED, never ABORTED
        assert "ABORTED" not in states and states[-1] == "DONE", sorted(set(states))
        assert res["collisions"] == 0
        assert "vehicle service back: EXPLORING goes on" in log
    else:
        assert res["state"] in ("DONE", "ABORTED"), (gap, res)


def test_a_mission_restart_in_the_sim_profile_resumes_exploring_with_its_maps(restarts: dict[str, Any]) -> None:
    run, res, killed_ns = restarts["mission_run"], restarts["mission_result"], restarts["mission_killed_ns"]
    saved_area = restarts["saved_area"]
    assert saved_area > 1.0
    assert res["state"] == "DONE", res
    after = [s for t, s in statuses(Path(res["recording"])) if t > killed_ns]
    states = [s["state"] for s in after]
    assert "EXPLORING" in states and "ABORTED" not in states and states[-1] == "DONE", sorted(set(states))
    assert set(states[: states.index("EXPLORING")]) <= {"PAUSED"}  # at most a moment PAUSED, never IDLE
    assert {s["mission_id"] for s in after} == {res["mission_id"]}
    first = after[0]
    assert first["explored_area_m2"] >= 0.99 * saved_area, (first, saved_area)  # the saved maps, not empty ones
    log = mission_log(run)
    assert "restored mission-" in log and "resumed (on_restart = resume)" in log
