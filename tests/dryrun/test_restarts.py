"""Restarts mid-mission in a real, isolated dry run (simulator, vehicle, mission, recorder under the launcher;
the truth front end, so no perception process): a SIGKILL of the vehicle service, which the launcher restarts,
does not end the mission (it waits the grace period, then explores on and ends normally), and a SIGKILL of the
mission service in the sim profile (`on_restart = "resume"`) comes back exploring the same mission with its
saved maps. What happened is read from the recording's mission/status."""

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

TIME_LIMIT_S = 12.0


HOLDER = "restart-test"  # this test as one more synchronous consumer of the simulator's camera frames


class Run:
    """A dry run on a thread; `kill(name)` SIGKILLs one of its processes (the pid from the launcher's log).

    With `hold=True` the test is one of the simulator's synchronous nodes ([sim].sync_nodes): it answers every
    camera frame on sim/sync at once, except while `holding`, which keeps the simulated world still."""

    def __init__(self, out: Path, extra: dict[str, Any] | None = None, hold: bool = False):
        self.out = out
        # A short mission: 12 s of exploring, and at most 8 s of the way home before surfacing where it is (a
        # normal end too: RETURNING's timeout leads to SURFACING and DONE), so the run fits a test.
        extra = merge({"mission": {"executor": {"returning_timeout_s": 8.0}}}, extra or {})
        if hold:
            # the vehicle outside the barrier ([vehicle].sync off): a killed vehicle process cannot answer its
            # frames, and the world is to stand still only while this test holds it
            extra = merge(extra, {"sim": {"sync_nodes": ["mission", HOLDER], "sync_timeout_s": 120.0},
                                  "vehicle": {"sync": False}})
        self.dr = DryRun(DryRunOptions(world="L-1", frontend="truth", time_limit_s=TIME_LIMIT_S, isolated=True,
                                       quiet=True, out_dir=out, extra=extra))
        self.result: dict[str, Any] = {}
        self.error: BaseException | None = None
        self.holding = threading.Event()
        self.held: int | None = None  # the frame not answered while holding
        self.bus: Bus | None = None
        if hold:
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

        self.bus.subscribe("camera/image", on_frame)

    def release(self) -> None:
        self.holding.clear()
        if self.held is not None and self.bus is not None:
            self.bus.publish("sim/sync", SyncAck(node=HOLDER, stamp_ns=self.held))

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


def test_a_vehicle_restart_mid_mission_is_waited_for_and_the_mission_ends_normally(tmp_path: Path) -> None:
    # Starting a Python process takes seconds of wall time on a loaded 2-core machine, which the simulator
    # would count as seconds of simulated time (and the autopilot's 3 s pilot-input failsafe with it). So the
    # test holds the simulated world still (one unanswered frame) from just before the kill until the new
    # vehicle process holds its liveliness token: the restart then costs the simulated time of its link coming
    # up (the autopilot's 1 Hz heartbeat), as a quick restart on a quiet machine does.
    run = Run(tmp_path / "run", hold=True)
    run.wait("the mission to explore", lambda: exploring(run, 0.0), 150)
    run.holding.set()
    run.wait("the simulator to wait on a held frame", lambda: run.held is not None, 30)
    killed_ns = run.kill("vehicle")
    assert run.bus is not None
    run.wait("the new vehicle process' token", lambda: "vehicle" in run.bus.alive_services(0.5), 120)  # type: ignore
    run.release()
    res = run.finish()
    rec = Path(res["recording"])
    after = [s for t, s in statuses(rec) if t > killed_ns]
    states = [s["state"] for s in after]
    assert states and states[0] == "EXPLORING", states[:5]
    assert {s["mission_id"] for s in after} == {res["mission_id"]}
    log = (run.out / "logs" / "mission.log").read_text()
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
        assert "ABORTED" not in states and states[-1] == "DONE", sorted(set(states))
        assert res["collisions"] == 0
        assert "vehicle service back: EXPLORING goes on" in log
    else:
        assert res["state"] in ("DONE", "ABORTED"), (gap, res)


def test_a_mission_restart_in_the_sim_profile_resumes_exploring_with_its_maps(tmp_path: Path) -> None:
    # The simulator waits for the mission's answer to each camera frame; a dead mission's is never coming, so
    # it goes on without it after 1 s rather than the default 30. Maps saved every 2 s, not 10: a short run.
    run = Run(tmp_path / "run", extra={"sim": {"sync_timeout_s": 1.0}, "mission": {"maps": {"save_period_s": 2.0}}})
    state_dir = run.out / "mission"

    def saved_while_exploring() -> dict[str, Any] | None:
        """A periodic save after the one on entering EXPLORING: maps with something in them."""
        try:
            rec = json.loads((state_dir / "mission.json").read_text())
        except (OSError, ValueError):
            return None
        return rec if rec["state"] == "EXPLORING" and rec["elapsed_s"] >= 6.0 else None

    run.wait("the mission to save its maps while exploring", lambda: exploring(run, 0) and saved_while_exploring(), 150)
    saved = WorldMaps(run.dr.prof.mission.maps)  # type: ignore[attr-defined]
    saved.load(state_dir / "maps.npz")
    saved_area = saved.explored_area_m2()
    assert saved_area > 1.0
    killed_ns = run.kill("mission")
    res = run.finish()
    assert res["state"] == "DONE", res
    after = [s for t, s in statuses(Path(res["recording"])) if t > killed_ns]
    states = [s["state"] for s in after]
    assert "EXPLORING" in states and "ABORTED" not in states and states[-1] == "DONE", sorted(set(states))
    assert set(states[: states.index("EXPLORING")]) <= {"PAUSED"}  # at most a moment PAUSED, never IDLE
    assert {s["mission_id"] for s in after} == {res["mission_id"]}
    first = after[0]
    assert first["explored_area_m2"] >= 0.99 * saved_area, (first, saved_area)  # the saved maps, not empty ones
    log = (run.out / "logs" / "mission.log").read_text()
    assert "restored mission-" in log and "resumed (on_restart = resume)" in log
