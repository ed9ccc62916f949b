"""`aquabev mission pool`: the pool mission script. Preflight checklist (aquabev/preflight.py), start through
the operator path (`mission/cmd/start`), a live view until the mission ends, Ctrl-C = abort
(`mission/cmd/abort` and `vehicle/cmd/hold`), then the metrics. `--dry-run` is the pool rehearsal: the pool
profile as it is, its hardware replaced by the simulator's emulators on loopback (aquabev/pool_rehearsal.py),
started through the launcher. `--manual-depth-hold` is the test without a position source
(aquabev/depth_hold.py): arm in ALT_HOLD, never GUIDED."""

from __future__ import annotations

import argparse
import json
import math
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

from bus.errors import CliError

END_STATES = ("DONE", "ABORTED")
VEHICLE_REPLY_S = 6.0  # the vehicle service's reply budget (4.5 s, vehicle/service.py) and some slack
LIVE_STATES = ("PREFLIGHT", "ARMING", "EXPLORING", "RETURNING", "SURFACING", "PAUSED")


def register(sub: argparse._SubParsersAction) -> None:
    m = sub.add_parser("mission", help="mission scripts (pool: preflight, start, live view, abort)")
    msub = m.add_subparsers(dest="mission_cmd", metavar="SCRIPT", required=True)
    p = msub.add_parser(
        "pool",
        help="the pool mission: preflight checklist, start, live status, Ctrl-C aborts",
        description="Check links, sensor rates, pose, geofence, depth band and the abort path; start the "
        "mission only when every check passes; follow it live; Ctrl-C sends mission/cmd/abort and "
        "vehicle/cmd/hold. Exit 0 when the mission ends DONE, 1 when a check fails or it is aborted.",
    )
    p.add_argument("--profile", default="pool", help="profile of the running stack (default: pool)")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="pool rehearsal: the pool profile with the simulator in place of the hardware, then the same script",
    )
    p.add_argument(
        "--free-ports",
        action="store_true",
        help="--dry-run: the router, MAVLink and sonar ports on free loopback ports (beside another stack)",
    )
    p.add_argument(
        "--manual-depth-hold",
        action="store_true",
        help="no position source: arm in ALT_HOLD (depth hold only, never GUIDED), the pilot drives; "
        "surface and disarm after --hold-time or Ctrl-C",
    )
    p.add_argument("--depth", type=float, help="--manual-depth-hold: the test depth, m (default [mission].depth_m)")
    p.add_argument("--hold-time", type=float, default=60.0, help="--manual-depth-hold: armed for S seconds (60)")
    p.add_argument("--time-limit", type=float, help="mission time limit, s (default: [mission].time_limit_s)")
    p.add_argument("--json", action="store_true", help="no live view; print one JSON object at the end")
    p.add_argument(
        "--wait",
        type=float,
        default=None,
        help="repeat the preflight until it passes for up to S seconds (default 0; 120 with --dry-run)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("runs/pool-dry-run"), help="dry run: profile, logs, maps, recordings"
    )
    p.set_defaults(func=pool)


# --- the profile's written limits -----------------------------------------------------------------------
def written_limits(path: Path) -> dict[str, Any]:
    """What the profile file itself says (defaults do not count as "set"): geofence, depth band."""
    data = tomllib.loads(path.read_text())
    safety = data.get("vehicle", {}).get("safety", {})
    from aquabev.preflight import box_polygon

    fence = None
    if safety.get("geofence_polygon"):
        fence = [(float(n), float(e)) for n, e in safety["geofence_polygon"]]
    elif safety.get("geofence_box"):
        fence = box_polygon([float(v) for v in safety["geofence_box"]])
    band = None
    if "depth_min_m" in safety and "depth_max_m" in safety:
        band = (float(safety["depth_min_m"]), float(safety["depth_max_m"]))
    return {"geofence": fence, "depth_band": band}


# --- observing the bus ------------------------------------------------------------------------------------
def observe(bus: Any, prof: Any, profile_path: Path) -> Any:
    """One look at the stack: rates over the window, latest state and pose, the abort path."""
    from aquabev.preflight import Observations, PreflightConfig
    from bus import topics
    from bus.session import QueryTimeout

    cfg = prof.preflight or PreflightConfig()
    counts = {t: 0 for t in cfg.topics}
    latest: dict[str, Any] = {}
    lock = threading.Lock()

    def counter(name: str) -> Any:
        def cb(_t: str, _raw: Any, _r: int) -> None:
            with lock:
                counts[name] += 1

        return cb

    def keep(name: str) -> Any:
        def cb(_t: str, msg: Any, _r: int) -> None:
            latest[name] = msg

        return cb

    health: list[Any] = []  # vehicle/health over the window: its DVL counters

    def keep_health(_t: str, msg: Any, _r: int) -> None:
        with lock:
            health.append(msg)

    subs = [bus.subscribe(t, counter(t), raw=True) for t in cfg.topics]
    subs += [bus.subscribe(t, keep(t)) for t in ("vehicle/state", "nav/pose")]
    subs.append(bus.subscribe("vehicle/health", keep_health))
    # A stack on the simulator's clock (the rehearsal) is measured over simulated time: in synchronous mode a
    # slow computer slows every service alike, and a rate per simulated second is what the pool would see.
    sim_ns: dict[str, int] = {}
    if prof.clock == "sim":
        subs.append(bus.subscribe("sim/clock", lambda _t, m, _r: sim_ns.__setitem__("now", m.stamp_ns)))
        end = time.monotonic() + 10.0
        while "now" not in sim_ns and time.monotonic() < end:
            time.sleep(0.05)
        with lock:
            counts.update({t: 0 for t in counts})
            sim_ns["t0"] = sim_ns.get("now", 0)
    t0 = time.monotonic()
    alive = bus.alive_services(timeout_s=1.0)
    hold = _queryable_declared(bus, "vehicle/cmd/hold")
    surface = _queryable_declared(bus, "vehicle/cmd/surface")
    try:
        status: dict[str, Any] | None = bus.query("mission/cmd/status", {}, timeout_s=prof.bus.query_timeout_s)
    except QueryTimeout:
        status = None
    rest = cfg.window_s - (time.monotonic() - t0)
    if rest > 0:
        time.sleep(rest)
    window = time.monotonic() - t0
    if "t0" in sim_ns:
        give_up = t0 + 10 * cfg.window_s + 30.0
        while sim_ns.get("now", 0) - sim_ns["t0"] < cfg.window_s * 1e9 and time.monotonic() < give_up:
            time.sleep(0.05)
        with lock:
            window = max((sim_ns.get("now", 0) - sim_ns["t0"]) / 1e9, 1e-3)
    for s in subs:
        s.undeclare()
    with lock:
        rates = {t: n / window for t, n in counts.items()}
        dvl_rate = dvl_rate_hz(health)
    vs, pose = latest.get("vehicle/state"), latest.get("nav/pose")
    mission = prof.mission
    limits = written_limits(profile_path)
    from aquabev import model_camera

    cam_problems, cam_summary = model_camera.problems(prof)
    model_frontend = prof.perception is not None and prof.perception.frontend in model_camera.MODEL_FRONTENDS
    return Observations(
        window_s=round(window, 1),
        rates_hz=rates,
        catalog_hz={t: topics.CATALOG[t].rate_hz if t in topics.CATALOG else None for t in cfg.topics},
        link_up=None if vs is None else vs.link.up,
        heartbeat_age_s=None if vs is None else vs.link.heartbeat_age_s,
        pose_valid=None if pose is None else pose.valid,
        pose_reason="" if pose is None else pose.reason,
        pose_position=None if pose is None else (pose.position[0], pose.position[1]),
        geofence=limits["geofence"],
        depth_band=limits["depth_band"],
        mission_depth_m=None if mission is None else mission.depth_m,
        mission_area=None if mission is None else tuple(mission.verifier.geofence),
        vehicle_alive="vehicle" in alive,
        hold_declared=hold,
        mission_status=status,
        camera_problems=[f"{p.key}: {p.message}" for p in cam_problems] if model_frontend else None,
        camera_summary=cam_summary,
        dvl_endpoint=None if prof.vehicle is None or prof.vehicle.dvl is None
        else f"{prof.vehicle.dvl.host}:{prof.vehicle.dvl.port}",
        dvl_rate_hz=dvl_rate,
        vehicle_depth_m=None if vs is None else vs.depth_m,
        surface_declared=surface,
    )


def dvl_rate_hz(health: list[Any]) -> float | None:
    """DVL reports per second the vehicle service received (its counters dvl_reports, straight from the DVL,
    and dvl_relayed, VISION_POSITION_DELTA through BlueOS), between the first and last vehicle/health of the
    window; None without two samples."""
    if len(health) < 2:
        return None
    a, b = health[0], health[-1]
    dt = (b.stamp_ns - a.stamp_ns) / 1e9
    if dt <= 0:
        return None
    n = sum(b.counters.get(k, 0) - a.counters.get(k, 0) for k in ("dvl_reports", "dvl_relayed"))
    return max(n, 0) / dt


def _queryable_declared(bus: Any, name: str, timeout_s: float = 1.0) -> bool:
    """Whether a queryable answers on `name`, without calling it (Zenoh's querier matching status)."""
    q = bus.session.declare_querier(bus.key(name))
    try:
        end = time.monotonic() + timeout_s
        while True:
            if q.matching_status.matching:
                return True
            if time.monotonic() > end:
                return False
            time.sleep(0.05)
    finally:
        q.undeclare()


def preflight(bus: Any, prof: Any, profile_path: Path, wait_s: float, quiet: bool, evaluate: Any = None) -> Any:
    """Observe and evaluate until the checklist passes or wait_s is over; `evaluate` (observations, config) ->
    Checklist, the mission's by default."""
    from aquabev.preflight import PreflightConfig
    from aquabev.preflight import evaluate as mission_checklist

    cfg = prof.preflight or PreflightConfig()
    evaluate = evaluate or mission_checklist
    end = time.monotonic() + wait_s
    while True:
        checklist = evaluate(observe(bus, prof, profile_path), cfg)
        if checklist.ok or time.monotonic() >= end:
            return checklist
        if not quiet:
            print(f"preflight: waiting for {', '.join(checklist.failed)}", flush=True)
        time.sleep(1.0)


def render_checklist(checklist: Any, title: str = "pool preflight") -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=title)
    for col in ("", "check", "measured", "expected"):
        t.add_column(col)
    for c in checklist.checks:
        t.add_row("[green]✓[/]" if c.ok else "[red]✗[/]", escape(c.name), escape(c.measured), escape(c.expected))
    Console().print(t)


# --- running the mission ----------------------------------------------------------------------------------
class Follower:
    """The latest mission/status and vehicle/state, from Zenoh's threads."""

    def __init__(self, bus: Any):
        self.status: Any = None
        self.vehicle: Any = None
        self.pose: Any = None
        bus.subscribe("mission/status", lambda _t, m, _r: setattr(self, "status", m))
        bus.subscribe("vehicle/state", lambda _t, m, _r: setattr(self, "vehicle", m))
        bus.subscribe("nav/pose", lambda _t, m, _r: setattr(self, "pose", m))


def abort(bus: Any, reason: str, timeout_s: float) -> dict[str, Any]:
    """Both halves of the abort: the mission's and the vehicle's own hold (works with the mission dead)."""
    from bus.session import QueryTimeout

    replies: dict[str, Any] = {}
    for who, q, body, wait_s in (
        ("mission", "mission/cmd/abort", {"reason": reason}, timeout_s),
        # The vehicle answers its commands in turn, each within its 4.5 s budget: the mission's own abort may be
        # surfacing it right now (the rehearsal caught a 2 s hold timing out behind it), so wait past that.
        ("vehicle", "vehicle/cmd/hold", {"reason": reason}, max(timeout_s, VEHICLE_REPLY_S)),
    ):
        try:
            replies[who] = bus.query(q, body, timeout_s=wait_s)
        except QueryTimeout:
            replies[who] = None
    return replies


def live_table(f: Follower, started: float) -> Any:
    from rich.markup import escape
    from rich.table import Table

    t = Table(title="pool mission (Ctrl-C aborts)", show_header=False)
    t.add_column("what")
    t.add_column("value")
    st, vs, pose = f.status, f.vehicle, f.pose
    if st is not None:
        t.add_row("mission", escape(f"{st.state} {st.mission_id} {st.message}"))
        t.add_row(
            "coverage",
            f"{st.coverage_pct:.1f} %, targets {st.targets_covered}/{st.targets_total}, "
            f"explored {st.explored_area_m2:.1f} m²",
        )
        t.add_row("events", f"collisions {st.collisions}, deviations {st.deviations}, VLM calls {st.vlm_calls}")
        t.add_row("mission time", f"{st.elapsed_s:.0f} s")
    if vs is not None:
        depth = "-" if vs.depth_m is None else f"{vs.depth_m:.2f} m"
        t.add_row(
            "vehicle",
            f"{'armed' if vs.armed else 'disarmed'} {vs.mode}, depth {depth}, "
            f"safety {vs.safety_state} {vs.safety_reason}, link {'up' if vs.link.up else 'DOWN'}",
        )
    if pose is not None:
        t.add_row(
            "pose",
            f"n {pose.position[0]:.2f} e {pose.position[1]:.2f} d {pose.position[2]:.2f} "
            f"yaw {math.degrees(pose.yaw):.0f}°" + ("" if pose.valid else f" INVALID {pose.reason}"),
        )
    t.add_row("wall time", f"{time.monotonic() - started:.0f} s")
    return t


def follow(bus: Any, prof: Any, f: Follower, mission_id: str, limit_s: float, live: bool,
           interrupted: threading.Event | None = None) -> str:
    """Until the started mission ends; returns "ended", "aborted" (Ctrl-C: `interrupted` set, or a
    KeyboardInterrupt) or "timeout"."""
    interrupted = interrupted or threading.Event()
    import contextlib

    started = time.monotonic()
    view: Any = contextlib.nullcontext()
    if live:
        from rich.live import Live

        view = Live(live_table(f, started), refresh_per_second=2)
    with view as lv:
        try:
            while not interrupted.is_set():
                st = f.status
                if st is not None and st.state in END_STATES and st.mission_id == mission_id:
                    return "ended"
                if time.monotonic() - started > limit_s:
                    return "timeout"
                if lv is not None:
                    lv.update(live_table(f, started))
                interrupted.wait(0.5)
            return "aborted"
        except KeyboardInterrupt:
            return "aborted"


def run_script(bus: Any, prof: Any, profile_path: Path, args: argparse.Namespace, wait_s: float) -> int:
    quiet = bool(args.json)
    checklist = preflight(bus, prof, profile_path, wait_s, quiet)
    out: dict[str, Any] = {"profile": str(profile_path), "preflight": checklist.to_dict(), "started": False}
    if not quiet:
        render_checklist(checklist)
    if not checklist.ok:
        if quiet:
            print(json.dumps(out))
        from aquabev.preflight import DEPTH_HOLD_HINT

        hint = ""
        if "position source" in checklist.failed:
            hint = (
                "; no position source (GUIDED needs a horizontal position: the DVL's data or a fix in nav/pose):"
                f" for a depth-hold-only test run `{DEPTH_HOLD_HINT}` (never GUIDED)"
            )
        raise CliError(f"preflight failed ({', '.join(checklist.failed)}): not starting the mission{hint}", 1)
    # From the start request on, Ctrl-C means "abort the mission", wherever it lands (in the start query, before
    # the follow loop): a flag, not a KeyboardInterrupt that could skip the abort path.
    import signal

    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda _s, _f: interrupted.set())
    try:
        return _start_and_follow(bus, prof, args, out, quiet, interrupted)
    finally:
        signal.signal(signal.SIGINT, previous)


def _start_and_follow(bus: Any, prof: Any, args: argparse.Namespace, out: dict[str, Any], quiet: bool,
                      interrupted: threading.Event) -> int:
    f = Follower(bus)
    body: dict[str, Any] = {} if args.time_limit is None else {"time_limit_s": args.time_limit}
    reply = bus.query("mission/cmd/start", body, timeout_s=max(5.0, prof.bus.query_timeout_s))
    if "error" in reply:
        if quiet:
            print(json.dumps({**out, "start": reply}))
        raise CliError(f"the mission refused to start: {reply['error']}", 1)
    out.update(started=True, mission_id=reply.get("mission_id", ""))
    if not quiet:
        print(f"mission {out['mission_id']} started (time limit {reply.get('time_limit_s', '?')} s)", flush=True)
    time_limit = float(reply.get("time_limit_s") or (prof.mission.time_limit_s if prof.mission else 900.0))
    ex = prof.mission.executor if prof.mission else None
    limit = time_limit + (ex.returning_timeout_s + ex.surfacing_timeout_s if ex else 240.0) + 60.0
    how = follow(bus, prof, f, out["mission_id"], limit, live=not quiet, interrupted=interrupted)
    if how != "ended":
        reason = "operator abort (Ctrl-C)" if how == "aborted" else "mission script time limit"
        out["abort"] = abort(bus, reason, prof.bus.query_timeout_s)
        if not quiet:
            for who, r in out["abort"].items():
                print(f"abort {who}: {'no answer' if r is None else r.get('error') or r.get('state') or 'ok'}")
        end = time.monotonic() + 15.0
        while time.monotonic() < end and not (f.status is not None and f.status.state in END_STATES):
            time.sleep(0.2)
    out["ended"] = how
    from aquabev import stackrun

    out["metrics"] = stackrun.mission_metrics(f.status)
    if quiet:
        print(json.dumps(out))
    else:
        render_metrics(out["metrics"])
    if how == "ended" and out["metrics"].get("state") == "DONE":
        return 0
    raise CliError(f"the mission did not end normally ({how}, state {out['metrics'].get('state', '?')})", 1)


def render_metrics(m: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="pool mission metrics")
    t.add_column("metric")
    t.add_column("value")
    for k, v in m.items():
        t.add_row(k, f"{v:.2f}" if isinstance(v, float) else str(v))
    Console().print(t)


# --- the command ------------------------------------------------------------------------------------------
def pool(args: argparse.Namespace) -> int:
    from aquabev import pool_rehearsal, stackrun
    from aquabev import stack as profile_mod
    from bus.session import Bus

    if args.time_limit is not None and not args.time_limit > 0:
        raise CliError(f"--time-limit must be positive, found {args.time_limit}", 2)
    if args.free_ports and not args.dry_run:
        raise CliError("--free-ports: only with --dry-run (the pool's own ports are the hardware's)", 2)
    if args.manual_depth_hold:
        from aquabev import depth_hold

        depth_hold.check_args(args)
        script: Any = depth_hold.run
    else:
        script = run_script
    if not args.dry_run:
        path = profile_mod.resolve(args.profile)
        prof = profile_mod.load(path)
        with Bus.open(prof.bus) as bus:
            return int(script(bus, prof, path, args, args.wait or 0.0))
    path, prof = pool_rehearsal.write_profile(args.profile, args.out, args.time_limit, args.free_ports)
    logs = args.out / "logs"
    if not args.json:
        print(f"pool rehearsal: the {args.profile} profile with the simulator in place of the hardware ({path}),"
              f" logs in {logs}", flush=True)
    if prof.bus.auth is not None:
        from aquabev.commands.stack import _check_credentials

        _check_credentials(prof, args.profile)  # exit 2 before anything starts, as `aquabev up`
    launcher = stackrun.start_launcher(path, logs)
    sim_bus: Bus | None = None
    try:
        sim_bus = Bus.open(prof.bus, retry_s=30.0)
        stackrun.wait_services(sim_bus, prof, 120.0, logs)
        return int(script(sim_bus, prof, path, args, 120.0 if args.wait is None else args.wait))
    finally:
        stackrun.stop_stack(sim_bus, launcher)
