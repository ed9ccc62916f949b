"""`aquabev dry-run`: the whole stack closed-loop against the simulator, through the operator path.

Derives a profile from `sim` (world, front end, speed, time limit, recording path), starts it with the
launcher as a separate process, waits for every service, starts the exploration with the same query
`aquabev start` sends, follows `mission/status` until the mission ends or the limit passes, stops the
stack, and writes the recording, a report folder and the metrics."""

from __future__ import annotations

import json
import math
import os
import queue
import socket
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aquabev import stack as profile_mod
from aquabev import stackrun
from aquabev.frontends import FRONTENDS
from bus import messages
from bus.errors import CliError
from bus.session import Bus, BusError, QueryTimeout

# "truth": the upper bound, perception/bev from the simulator itself ([sim].truth_bev: the geometry labels of
# each camera frame) with the perception process disabled; the others run the perception service.
END_STATES = ("DONE", "ABORTED")
SYNC_NODE = "dry-run"  # synchronous: the dry run answers every frame too, and holds one to start the mission
START_AT_S = 3.0  # synchronous: the mission starts at the first frame this long after the simulator's first step


@dataclass
class DryRunOptions:
    world: str = "L-1"
    frontend: str = "aquabev-nav"
    time_limit_s: float = 180.0
    speed: float = 0.0  # synchronous, a cap only matters to a person watching it live
    out_dir: Path = Path("runs/dry-run")
    profile: str = "sim"
    quiet: bool = False
    isolated: bool = False  # free loopback ports for every socket, so several runs (or tests) share a machine
    sync: bool = True  # the simulator waits for perception, mission and the vehicle at every camera frame
    extra: dict[str, Any] | None = None  # profile overrides merged last (tests: e.g. a slowed perception)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_overrides() -> dict[str, Any]:
    """Every loopback endpoint of the sim profile moved to a free port."""
    mav, http, udp = free_port(socket.SOCK_DGRAM), free_port(), free_port(socket.SOCK_DGRAM)
    return {
        "bus": {"router": f"tcp/127.0.0.1:{free_port()}"},
        "vehicle": {"connection": f"udpin:127.0.0.1:{mav}"},
        "sim": {"autopilot_mavlink": [f"udpout:127.0.0.1:{mav}"], "sonar_emulator": f"127.0.0.1:{http}"},
        "sonar": {"http_port": http, "udp_port": udp},
    }


def sonar_in_barrier(base: profile_mod.Profile, opts: DryRunOptions) -> bool:
    """Synchronous with the sonar on: the simulator embeds the Sonar 3D-15 emulator and the profile runs the
    driver (both after the run's own overrides, so a test that turns the sonar off leaves it out)."""
    sim = profile_mod.merge(profile_mod.to_dict(base.sim), (opts.extra or {}).get("sim", {}))  # type: ignore[attr-defined]
    driver = any(p.module == "sonar_driver" and p.enabled for p in base.processes)
    return bool(sim.get("sonar_emulator")) and driver and getattr(base, "sonar", None) is not None


def overrides(opts: DryRunOptions, base: profile_mod.Profile) -> dict[str, Any]:
    rec = str((opts.out_dir / "recording.mcap").resolve())
    truth_bev = opts.frontend == "truth"
    procs = []
    for p in base.processes:
        d = profile_mod.to_dict(p)
        if p.module == "bus.record_service":
            d["args"] = [rec]
        if truth_bev and p.module == "perception":
            d["enabled"] = False  # the simulator publishes perception/bev: no second publisher, none to wait for
        procs.append(d)
    # Services follow the simulator's sim/clock, so the run is the same at any --speed.
    over: dict[str, Any] = {"processes": procs, "clock": "sim"}
    if opts.isolated:
        over = profile_mod.merge(over, port_overrides())
    if base.sim is not None:  # type: ignore[attr-defined]
        # True depth and segmentation on the bus only for the depth-based front ends that read them; the truth
        # BEV only for the truth front end.
        truth_images = opts.frontend in ("depth", "oracle")
        over = profile_mod.merge(
            over,
            {"sim": {"world": opts.world, "speed": opts.speed, "truth_images": truth_images, "truth_bev": truth_bev}},
        )
        if opts.sync:  # who the simulator waits for at each camera frame (the truth BEV is its own)
            nodes = ["mission"] if truth_bev else ["perception", "mission"]
            if base.sim.autopilot == "ardusub" and base.vehicle is not None:  # type: ignore[attr-defined]
                nodes.append("vehicle")  # its MAVLink path inside the barrier too ([vehicle].sync)
                nodes.append(SYNC_NODE)  # the mission starts at a set simulated time (DryRun.on_sync)
                over = profile_mod.merge(over, {"vehicle": {"sync": True}})
            if sonar_in_barrier(base, opts):  # the sonar's UDP path too ([sonar].sync)
                nodes.append("sonar_driver")
                over = profile_mod.merge(over, {"sonar": {"sync": True}})
            over = profile_mod.merge(over, {"sim": {"sync_nodes": nodes}})
    if base.perception is not None and not truth_bev:  # type: ignore[attr-defined]
        over["perception"] = {"frontend": opts.frontend, "sync": opts.sync}
    if base.mission is not None:  # type: ignore[attr-defined]
        # a fresh state folder: a dry run never resumes another run's maps
        over["mission"] = {
            "time_limit_s": opts.time_limit_s,
            "sync": opts.sync,
            "maps": {"state_dir": str((opts.out_dir / "mission").resolve())},
        }
    out = profile_mod.merge(over, opts.extra) if opts.extra else over
    if out.get("sonar", {}).get("sync") and "sonar_driver" not in out.get("sim", {}).get("sync_nodes", []):
        out = profile_mod.merge(out, {"sonar": {"sync": False}})  # extra took the driver out of the barrier
    return out


def finish_recording(rec: Path) -> int:
    """The number of messages in a finished recording, indexing it first if it is not (a recorder that did not
    stop cleanly leaves no summary; `recover` rewrites it into an indexed file).

    A recording the recorder closed itself is kept as it is: its summary (chunk and message indexes,
    statistics) is already there, and rewriting it in large zstd chunks, as this step once did, took ~17 s of
    CPU after a 139 s run to make the file 1 % smaller than its quarter-second zstd chunks (LZ4 chunks now:
    docs/benchmarks.md)."""
    from mcap.reader import SeekingReader

    from bus.mcap_read import DAMAGE, recover

    try:
        with open(rec, "rb") as f:
            summary = SeekingReader(f, validate_crcs=True).get_summary()
    except DAMAGE:
        summary = None
    if summary is not None and summary.statistics is not None:
        return int(summary.statistics.message_count)
    tmp = rec.with_suffix(".recovered.mcap")
    n, _res = recover(rec, tmp)
    tmp.replace(rec)
    return n


def world_area(world_id: str, geofence: tuple[float, float, float, float]) -> list[float] | None:
    """The search area of a simulated world: its extent ([x_min, y_min, x_max, y_max], north and east), inside
    the mission's geofence; None when the two do not overlap."""
    from sim_shim.worlds import make_world

    n0, n1, e0, e1 = (float(v) for v in make_world(world_id).bounds)
    x0, y0, x1, y1 = geofence
    area = [max(n0, x0), max(e0, y0), min(n1, x1), min(e1, y1)]
    return area if area[2] > area[0] and area[3] > area[1] else None


class DryRun:
    def __init__(self, opts: DryRunOptions):
        if opts.frontend not in FRONTENDS:
            raise CliError(f"--frontend: expected one of {', '.join(FRONTENDS)}, found {opts.frontend!r}", 2)
        if opts.speed < 0:
            raise CliError(f"--speed must be positive (or 0: as fast as the CPU allows), found {opts.speed}", 2)
        from sim_shim.worlds import WorldIdError, parse_world_id

        try:
            parse_world_id(opts.world)
        except WorldIdError as e:
            raise CliError(f"--world: {e}", 2) from None
        self.opts = opts
        if opts.isolated:
            os.environ.pop(profile_mod.ENV_ROUTER, None)  # the ports are ours; nothing may move the router
        base = profile_mod.load(opts.profile)
        opts.out_dir.mkdir(parents=True, exist_ok=True)
        self.profile_path = opts.out_dir / "profile.toml"
        self.prof = profile_mod.derive(opts.profile, overrides(opts, base), self.profile_path)
        self.status: messages.MissionStatus | None = None
        self.sim_ns = 0
        self.position: tuple[float, float, float] | None = None
        self._lock = threading.Lock()
        sim = getattr(self.prof, "sim", None)
        self.holds = sim is not None and SYNC_NODE in sim.sync_nodes  # synchronous: start at a set sim time
        self._boot_ns = 0
        # sim time since the first step at which to hold a frame and start (from the beginning, so it is this
        # frame however long the services take to come up)
        self._start_at_ns: int | None = int(START_AT_S * 1e9) if self.holds else None
        self._held: queue.Queue[int] = queue.Queue()

    def say(self, text: str) -> None:
        if not self.opts.quiet:
            print(f"[dry-run] {text}", file=sys.stderr, flush=True)

    def on_sync(self, bus: Bus, msg: messages.SyncAck) -> None:
        """Zenoh's thread, synchronous mode: answer each frame once the mission has, except the frame the mission
        is to start at (the first START_AT_S after the simulator's first step), which `_start_held` answers after
        the start: the simulator stands still meanwhile, so the start falls on the same simulated time (and the
        same vehicle state) in every run, however long the stack took to come up."""
        if msg.phase == "request":
            self._boot_ns = self._boot_ns or msg.boot_ns
            return
        if msg.node != "mission" or msg.phase:
            return
        at = self._start_at_ns
        if at is not None and self._boot_ns and msg.stamp_ns - self._boot_ns >= at:
            self._start_at_ns = None
            self._held.put(msg.stamp_ns)
            return
        bus.publish("sim/sync", messages.SyncAck(node=SYNC_NODE, stamp_ns=msg.stamp_ns))

    def _start_held(self, bus: Bus, timeout_s: float) -> dict[str, Any]:
        """Synchronous mode: start the mission at a held frame; a refused start (preflight) is tried again a
        simulated second later."""
        end = time.monotonic() + timeout_s
        last: dict[str, Any] = {}
        while time.monotonic() < end:
            try:
                stamp = self._held.get(timeout=max(0.1, end - time.monotonic()))
            except queue.Empty:
                break
            try:
                last = bus.query("mission/cmd/start", self._start_body(), timeout_s=5.0)
            except QueryTimeout:
                last = {"error": "no answer from the mission"}
            if "error" in last:
                self._start_at_ns = stamp - self._boot_ns + int(1e9)
            bus.publish("sim/sync", messages.SyncAck(node=SYNC_NODE, stamp_ns=stamp))
            if "error" not in last:
                return last
        raise CliError(f"the mission refused to start: {last.get('error', 'no frame to start at')}", 1)

    def _start_body(self) -> dict[str, Any]:
        body: dict[str, Any] = {"time_limit_s": self.opts.time_limit_s}
        mission = getattr(self.prof, "mission", None)
        if mission is not None:  # search the world, not the default fence: the simulator knows its extent
            area = world_area(self.opts.world, tuple(mission.verifier.geofence))  # type: ignore[arg-type]
            if area is not None:
                body["area"] = area
        return body

    def _start_mission(self, bus: Bus, timeout_s: float) -> dict[str, Any]:
        body = self._start_body()
        end = time.monotonic() + timeout_s
        last: dict[str, Any] = {}
        while time.monotonic() < end:
            try:
                last = bus.query("mission/cmd/start", body, timeout_s=5.0)
            except QueryTimeout:
                continue
            if "error" not in last:
                return last
            time.sleep(1.0)  # preflight may need a moment: a pose, a perception frame
        raise CliError(f"the mission refused to start: {last.get('error', 'no answer')}", 1)

    def run(self) -> dict[str, Any]:
        o = self.opts
        logs = o.out_dir / "logs"
        self.say(f"starting the stack ({self.profile_path}), logs in {logs}")
        launcher = stackrun.start_launcher(self.profile_path, logs)
        t_wall0 = time.monotonic()
        result: dict[str, Any] = {}
        try:
            bus = Bus.open(self.prof.bus, retry_s=30.0)
        except BusError:
            launcher.terminate()
            raise
        try:
            bus.subscribe("mission/status", lambda _t, m, _r: self._set("status", m))
            bus.subscribe("sim/clock", lambda _t, m, _r: self._set("sim_ns", m.stamp_ns))
            bus.subscribe("nav/pose", lambda _t, m, _r: self._set("position", m.position))
            if self.holds:
                bus.subscribe("sim/sync", lambda _t, m, _r: self.on_sync(bus, m))
                bus.declare_alive(SYNC_NODE)  # after the subscription: the simulator waits for it to step
            stackrun.wait_services(bus, self.prof, 120.0, logs)
            self.say("all services alive; starting the exploration")
            started = self._start_held(bus, 120.0) if self.holds else self._start_mission(bus, 60.0)
            home = started.get("home") or [0.0, 0.0]
            t_sim0 = self.sim_ns
            ex = getattr(self.prof, "mission", None)
            arming_s = ex.executor.arming_timeout_s if ex is not None else 60.0
            home_by_ns: int | None = None  # once exploring ends: when the way home must be over
            wall_limit = o.time_limit_s / max(o.speed, 0.25) * 3 + 120
            while time.monotonic() - t_wall0 < wall_limit:
                if launcher.poll() is not None:
                    raise CliError(f"the launcher exited early (see {logs.parent / 'launcher.log'})", 1)
                st = self.status
                if st is not None and st.state in END_STATES and st.mission_id:
                    break
                if st is not None and st.state in ("RETURNING", "SURFACING") and home_by_ns is None:
                    home_by_ns = self.sim_ns + int(self.home_margin_s(home) * 1e9)
                limit_ns = t_sim0 + int((o.time_limit_s + arming_s + 30) * 1e9) if home_by_ns is None else home_by_ns
                if self.sim_ns and self.sim_ns > limit_ns:
                    self.say("the mission did not end in the time its limit and the way home allow; aborting")
                    bus.query("mission/cmd/abort", {"reason": "dry-run time limit"}, timeout_s=5)
                    break
                time.sleep(0.5)
            st = self.status
            result = self.metrics(st, time.monotonic() - t_wall0, (self.sim_ns - t_sim0) / 1e9)
        finally:
            stackrun.stop_stack(bus, launcher)
        from aquabev.report import write_report

        rec = o.out_dir / "recording.mcap"
        if rec.exists():
            result["recording_messages"] = finish_recording(rec)
            write_report(rec, o.out_dir / "report")
        result["recording"] = str(rec)
        result["report"] = str(o.out_dir / "report")
        (o.out_dir / "metrics.json").write_text(json.dumps(result, indent=2))
        return result

    def home_margin_s(self, home: list[float]) -> float:
        """Simulated time the way home may take once exploring has ended: the distance home at a third of the
        local planner's top speed (paths bend round structures), plus surfacing, capped by the mission's own
        RETURNING and SURFACING timeouts (after those the mission ends by itself)."""
        m = getattr(self.prof, "mission", None)
        v = m.mddp.v_max if m is not None else 0.5
        ret, surf = (m.executor.returning_timeout_s, m.executor.surfacing_timeout_s) if m is not None else (180, 60)
        pos = self.position
        d = math.hypot(pos[0] - home[0], pos[1] - home[1]) if pos is not None else float("inf")
        return min(d / (v / 3) + 30.0, ret) + surf + 10.0

    def _set(self, what: str, value: Any) -> None:
        with self._lock:
            setattr(self, what, value)

    def metrics(self, st: messages.MissionStatus | None, wall_s: float, sim_s: float) -> dict[str, Any]:
        if st is None:
            raise CliError("no mission/status was received", 1)
        return {
            "world": self.opts.world,
            "frontend": self.opts.frontend,
            **stackrun.mission_metrics(st),
            "wall_s": round(wall_s, 1),
            "sim_s": round(sim_s, 1),
            "real_time_factor": round(sim_s / wall_s, 2) if wall_s > 0 else None,
        }
