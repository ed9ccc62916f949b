"""bus/node.py's one entry point and the declared I/O: every node started the same way with an injected bus,
clock and profile; undeclared topics refused; `aquabev up` refuses a profile whose process needs a topic
no enabled process produces; the launcher's reading of the declarations equals the classes' own."""

from __future__ import annotations

import ast
import importlib
import threading
import tomllib
from pathlib import Path
from typing import Any

import pytest

from aquabev import graph
from aquabev import stack as stack_mod
from bus import messages, topics
from bus import profile as profile_mod
from bus.clock import ManualClock
from bus.node import UndeclaredTopic, build, run
from tests.conftest import REPO, free_port, run_cli, wait_for

START_NS = 10**18


def _class(module: str, cls: str) -> Any:
    return getattr(importlib.import_module(module), cls)


def _overrides(name: str, tmp: Path) -> tuple[dict[str, Any], list[str]]:
    """Profile overrides (free ports, tmp dirs, nothing on fixed ports) and argv for each node."""
    if name == "vehicle":
        return {"vehicle": {"connection": f"udpin:127.0.0.1:{free_port()}"}}, []
    if name == "mission":
        return {"mission": {"maps": {"state_dir": str(tmp / "mission")}}}, []
    if name == "perception.camera":
        return {"perception": {"camera": {"source": f"rtp-h264://127.0.0.1:{free_port()}"}}}, []
    if name == "sim_shim":
        return {"sim": {"world": "pool", "autopilot": "none", "sonar_emulator": "", "camera_rate_hz": 2.0}}, []
    if name == "sonar_driver":
        return {"sonar": {"http_port": free_port(), "udp_port": free_port(), "http_retries": 1}}, []
    if name == "bus.record_service":
        return {}, [str(tmp / "rec.mcap")]
    return {}, []


SERVICES = [m for m in graph.NODES if m != "bus.router"]


@pytest.mark.parametrize("module", SERVICES)
def test_every_service_runs_through_bus_node_with_an_injected_bus_clock_and_profile(
    module: str, router: str, bus_client, tmp_path: Path  # type: ignore[no-untyped-def]
) -> None:
    cls = _class(*graph.NODES[module])
    over, argv = _overrides(module, tmp_path)
    config = profile_mod.derive("sim", over, tmp_path / "p.toml", cls.profile_tables)
    bus, watcher, clock = bus_client(), bus_client(), ManualClock(START_NS)
    box: list[Any] = []
    rc: list[int] = []
    t = threading.Thread(target=lambda: rc.append(run(cls, argv, bus=bus, clock=clock, config=config,
                                                      started=box.append)), daemon=True)
    t.start()
    assert wait_for(lambda: box, 60), f"{module} was not built"
    node = box[0]
    try:
        assert type(node) is cls and node.bus is bus and node.clock is clock and node.profile is config
        assert wait_for(lambda: node.name in watcher.alive_services(0.2), 30), f"{node.name} not alive on the bus"
    finally:
        node.stop()
        t.join(60)
    assert not t.is_alive() and rc == [0]


def test_the_router_node_runs_and_stops(tmp_path: Path) -> None:
    from bus.router import RouterNode

    ep = f"tcp/127.0.0.1:{free_port()}"
    config = profile_mod.derive("sim", {"bus": {"router": ep}}, tmp_path / "p.toml")
    config.bus.router = ep  # over $AQUABEV_ROUTER, if a test set it
    box: list[Any] = []
    rc: list[int] = []
    t = threading.Thread(target=lambda: rc.append(run(RouterNode, [], config=config, started=box.append)))
    t.start()
    assert wait_for(lambda: box, 30)
    from bus.session import Bus

    with Bus.open(config.bus) as b:  # a client reaches it
        assert b.alive_services(0.2) is not None
    box[0].stop()
    t.join(30)
    assert rc == [0]


def test_errors_map_to_exit_statuses_with_one_line(router: str, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from bus.router import RouterNode
    from mission.service import MissionService

    assert run(MissionService, ["--profile", str(tmp_path / "absent.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mission: profile error:") and "absent.toml" in err and err.count("\n") == 1, err
    # the router's port is taken (by the fixture's router): a bus error
    config = profile_mod.derive("sim", {}, tmp_path / "p.toml")
    assert run(RouterNode, [], config=config) == 3
    err = capsys.readouterr().err
    assert err.startswith("bus.router: bus error:") and err.count("\n") == 1, err


def test_publish_subscribe_and_serve_refuse_what_is_not_declared(router: str, bus_client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from sonar_driver.service import SonarDriver, mount_transform

    over, _ = _overrides("sonar_driver", tmp_path)
    config = profile_mod.derive("sim", over, tmp_path / "p.toml", SonarDriver.profile_tables)
    svc = build(SonarDriver, [], bus=bus_client(), clock=ManualClock(START_NS), config=config)
    try:
        with pytest.raises(UndeclaredTopic, match=r"'sonar_driver' \(SonarDriver\) publishes 'vehicle/state'"):
            svc.publish("vehicle/state", messages.VehicleState(stamp_ns=START_NS))
        with pytest.raises(UndeclaredTopic, match="subscribes to 'camera/image'"):
            svc.subscribe("camera/image", lambda _m: None)
        with pytest.raises(UndeclaredTopic, match="serves 'vehicle/cmd/arm'"):
            svc.queryable("vehicle/cmd/arm", lambda _b: {})
        svc.publish("tf", mount_transform(svc.cfg, START_NS))  # declared
        svc.publish_health()  # its own health and log come with the base
    finally:
        svc.http_stop.set()
        svc.close()


# --- the launcher's graph check ---------------------------------------------------------------------------


def _sim_without(tmp_path: Path, disabled: str, **extra: Any) -> Path:
    data = tomllib.loads((REPO / "config" / "sim.toml").read_text())
    procs = [dict(p, enabled=False) if p["name"] == disabled else p for p in data["processes"]]
    over: dict[str, Any] = {"processes": procs, **extra}
    return profile_mod.write_derived("sim", over, tmp_path / f"no_{disabled}.toml")


def test_up_refuses_a_profile_whose_process_needs_a_topic_nobody_produces(tmp_path: Path) -> None:
    prof = _sim_without(tmp_path, "sim_shim")
    r = run_cli("up", str(prof), "--logs", str(tmp_path / "logs"), timeout=60)
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "'perception'" in line and "'camera/image'" in line and "no enabled process publishes" in line, line
    assert len(line.splitlines()) == 1 and "Traceback" not in line, line
    assert "started" not in r.stderr and not (tmp_path / "logs").exists()  # refused before anything spawned


def test_an_external_input_and_the_shipped_profiles_pass_the_check(tmp_path: Path) -> None:
    for name in ("sim", "pool"):
        graph.check(stack_mod.load(name), name)
    ok = _sim_without(tmp_path, "sim_shim", launcher={"external_inputs": ["camera/image", "camera/calibration"]})
    g = graph.check(stack_mod.load(ok), str(ok))
    assert g.producers["camera/image"] == ["(external)"]
    bad = _sim_without(tmp_path, "vehicle")
    with pytest.raises(profile_mod.ProfileError, match=r"'mission'.*'nav/pose'.*'mission'.*'vehicle/state'"):
        graph.check(stack_mod.load(bad), str(bad))
    clocked = _sim_without(tmp_path, "sim_shim", clock="sim",
                           launcher={"external_inputs": ["camera/image", "camera/calibration"]})
    with pytest.raises(profile_mod.ProfileError, match="'sim/clock'"):  # a followed clock needs a producer
        graph.check(stack_mod.load(clocked), str(clocked))
    typo = _sim_without(tmp_path, "ardusub", launcher={"external_inputs": ["camera/imgae"]})
    with pytest.raises(profile_mod.ProfileError, match="camera/imgae"):
        graph.build(stack_mod.load(typo))


def test_status_graph_prints_process_topic_process(tmp_path: Path) -> None:
    r = run_cli("status", "--graph", "--profile", "sim", timeout=60)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "perception (python -m perception)" in out and "  <- camera/image: sim_shim" in out, out
    assert "  -> cmd/setpoint: vehicle" in out and "serves vehicle/cmd/arm" in out, out
    r = run_cli("status", "--graph", "--profile", str(_sim_without(tmp_path, "sim_shim")), timeout=60)
    assert "  <- camera/image: NO PRODUCER" in r.stdout, r.stdout


# --- the declarations themselves --------------------------------------------------------------------------


@pytest.mark.parametrize("module", list(graph.NODES))
def test_the_launcher_reads_the_declarations_the_class_has(module: str) -> None:
    """aquabev/graph.py reads the source (no imports in the launcher); it must agree with the class."""
    cls = _class(*graph.NODES[module])
    d = graph.declared(module)
    assert d is not None
    for attr in graph.DECLARATIONS:
        assert getattr(d, attr) == getattr(cls, attr), (module, attr)
    for t in cls.subscribes + cls.subscribes_optional + cls.publishes:
        assert t in topics.CATALOG, (module, t)
    for q in cls.queryables:
        assert q in topics.QUERYABLES, (module, q)


def test_every_node_main_is_three_lines_through_bus_node_and_known_to_the_launcher() -> None:
    mains = sorted(p for d in ("bus", "vehicle", "mission", "perception", "sim_shim", "sonar_driver")
                   for p in (REPO / d).rglob("__main__.py"))
    found = {}
    for p in mains:
        tree = ast.parse(p.read_text())
        imports = {a.name: n.module for n in tree.body if isinstance(n, ast.ImportFrom) for a in n.names}
        if imports.get("run") != "bus.node":
            continue
        code = [n for n in tree.body if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))]
        assert len(code) == 3, f"{p}: not `from bus.node import run; from X import S; raise SystemExit(run(S))`"
        call = code[2].exc.args[0]  # type: ignore[attr-defined]
        cls = call.args[0].id
        found[".".join(p.relative_to(REPO).parts[:-1])] = (imports[cls], cls)
    assert set(found) >= {"vehicle", "mission", "perception", "sim_shim", "sonar_driver"}, found
    for module, target in found.items():
        assert graph.NODES[module] == target, module


def test_a_stop_signal_never_waits_for_a_lock_the_interrupted_code_holds() -> None:
    # A handler runs on the main thread between two bytecodes of whatever it interrupted; a service's stop() takes
    # its inbox queue's lock. Here the main thread holds the lock stop() needs when the signal lands: stop() must
    # run once the lock is free, not inside the handler (where it would wait for its own thread, for ever)
    import signal

    from bus.node import stop_on_signals

    held = threading.Lock()
    outcome: list[bool] = []

    def stop() -> None:
        got = held.acquire(timeout=2.0)  # inside the handler this could never succeed
        outcome.append(got)
        if got:
            held.release()

    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        stop_on_signals(stop)
        with held:
            signal.raise_signal(signal.SIGINT)  # the handler runs here, on this thread, and returns at once
            assert outcome == []
        assert wait_for(lambda: outcome, 10) and outcome == [True]
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])
