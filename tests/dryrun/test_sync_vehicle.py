"""The vehicle's MAVLink path and the sonar's UDP path inside the synchronous barrier (docs/architecture.md,
synchronous mode: "vehicle" and "sonar_driver" in [sim].sync_nodes, [vehicle].sync, [sonar].sync). Each frame
the vehicle answers with the pose of that frame; the Sonar 3D-15 emulator shoots a fixed sim-time grid from the
first step, each frame waits until the driver has decoded every datagram sent before it, and the mission fuses
the driver's clouds in order at the frame's step. So the same synchronous dry run again, with both the vehicle
process and the sonar driver slowed down (injected delays, as on a loaded machine), gives the same metrics,
sonar/points, setpoints and nav/pose. Free-running, or with either outside the barrier, setpoints, telemetry
and clouds land wherever the machine's speed puts them and two runs part within seconds."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from aquabev.dryrun import DryRun, DryRunOptions
from bus import codec
from bus.mcap_read import iter_messages

SLOW_VEHICLE = {"vehicle": {"inject_delay_s": 0.05}}
# the sonar on (the profile's emulator and driver), a shorter mission: one of the slowest tests
SONAR = {"mission": {"executor": {"returning_timeout_s": 5.0, "surfacing_timeout_s": 5.0}}}
SLOW_SONAR = {"sonar": {"inject_delay_s": 0.04}}  # the driver sleeps this long per datagram (two a shot)
# not time_s: the dry run reads the mission's elapsed time from the last status it received (1 s apart)
METRICS = ("state", "coverage_pct", "targets_covered", "collisions", "vlm_calls", "explored_area_m2", "path_m")


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _dry_run(out: Path, extra: dict | None = None, time_limit_s: float = 6.0) -> DryRun:
    return DryRun(DryRunOptions(world="L-1", frontend="truth", time_limit_s=time_limit_s, out_dir=out, quiet=True,
                                isolated=True, sync=True, extra=_merge(SONAR, extra or {})))


def _ports(run: DryRun) -> set[int]:
    """The free ports the dry run picked (aquabev.dryrun.port_overrides)."""
    p = run.prof
    return {int(p.bus.router.rsplit(":", 1)[1]), int(p.vehicle.connection.rsplit(":", 1)[1]),  # type: ignore[attr-defined]
            p.sonar.http_port, p.sonar.udp_port}  # type: ignore[attr-defined]


def _run_at_once(cases: dict[str, dict]) -> dict[str, dict | BaseException]:
    """Several synchronous dry runs at the same time, one thread each (each a stack of its own on free ports): each
    one's simulator waits for its own nodes at every frame, so a run is the same run whatever else loads the
    machine, which the tests below check run against run. At once, they use the core that one synchronous stack
    leaves idle (mostly one process at a time works, the others wait on it). Each value: the run's _read(), or
    what it raised (re-raised by _got in the test using it)."""
    runs: dict[str, DryRun] = {}
    taken: set[int] = set()
    for name, kw in cases.items():
        for _ in range(5):  # free ports picked one run after another: none may be another run's
            run = _dry_run(**kw)
            if not _ports(run) & taken:
                break
        else:
            raise AssertionError(f"no free ports apart from the other runs' for {name}")
        taken |= _ports(run)
        runs[name] = run

    def one(name: str) -> dict | BaseException:
        try:
            run = runs[name]
            return _read(run.opts.out_dir, run.run())
        except Exception as e:  # noqa: BLE001 - the test that uses this run raises it
            return e

    with ThreadPoolExecutor(len(runs)) as pool:
        return dict(zip(runs, pool.map(one, runs), strict=True))


def _got(runs: dict[str, dict | BaseException], name: str) -> dict:
    run = runs[name]
    if isinstance(run, BaseException):
        raise run
    return run


def _read(out: Path, res: dict) -> dict:
    boot, cams, poses, truth, setpoints, clouds = 0, [], {}, {}, [], []
    for m in iter_messages(out / "recording.mcap"):
        if m.topic == "sim/sync" and not boot:
            boot = codec.decode(m.topic, m.data).boot_ns
        elif m.topic == "camera/image":
            cams.append(codec.decode(m.topic, m.data).timestamp.ToNanoseconds())
        elif m.topic in ("nav/pose", "sim/truth"):
            d = codec.decode(m.topic, m.data)
            (poses if m.topic == "nav/pose" else truth)[d.stamp_ns] = tuple(d.position)
        elif m.topic == "cmd/setpoint":
            setpoints.append(codec.decode(m.topic, m.data))
        elif m.topic == "sonar/points":
            clouds.append(codec.decode(m.topic, m.data))
    assert boot, "no synchronous request from the simulator in the recording"
    rel = lambda d: {t - boot: p for t, p in d.items()}  # noqa: E731  (the simulator starts at a wall time)
    logs = ("sim_shim", "vehicle", "sonar_driver", "mission")
    log = "".join((out / "logs" / f"{n}.log").read_text() for n in logs if (out / "logs" / f"{n}.log").exists())
    sps = [(s.stamp_ns - boot, s.valid_until_ns - boot, s.position, s.velocity, s.yaw, s.yaw_rate, s.source)
           for s in setpoints]
    return {"metrics": {k: res.get(k) for k in METRICS}, "cams": [t - boot for t in cams], "pose": rel(poses),
            "truth": rel(truth), "log": log, "setpoints": sps,
            "clouds": [(c.timestamp.ToNanoseconds() - boot, bytes(c.data)) for c in clouds]}


def _max_gap(a: dict, b: dict) -> float:
    common = set(a) & set(b)
    assert len(common) > 100, f"only {len(common)} common stamps"
    return max(max(abs(x - y) for x, y in zip(a[t], b[t], strict=True)) for t in common)


@pytest.fixture(scope="module")
def sonar_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict | BaseException]:
    """The two runs at once: the first, and the same run again with both the vehicle and the sonar driver slowed
    (one run for both: a slowed run that equals the first is also the same run twice; the vehicle's three light
    runs and the sonar's two took 49 + 24 s of the suite)."""
    d = tmp_path_factory.mktemp("sync-sonar")
    return _run_at_once({"first": {"out": d / "first"},
                         "slow": {"out": d / "slow", "extra": _merge(SLOW_SONAR, SLOW_VEHICLE)}})


@pytest.fixture(scope="module")
def sonar_first(sonar_runs: dict[str, dict | BaseException]) -> dict:
    return _got(sonar_runs, "first")


def test_the_vehicle_answers_every_frame_with_the_pose_of_that_frame(sonar_first: dict) -> None:
    first = sonar_first
    assert first["metrics"]["state"] == "DONE", first["metrics"]
    assert len(first["cams"]) > 100  # ~11 s of simulated time
    # one nav/pose per camera frame, stamped with it (the mission's step of a frame uses that frame's pose); the
    # pose of a frame goes out before its image, so the stack may stop between the two: one pose past the last
    # recorded image is allowed
    cams, poses = first["cams"], sorted(first["pose"])
    past = [t for t in poses if t > cams[-1]]
    assert len(past) <= 1, past
    poses = poses[: len(poses) - len(past)]
    assert poses == cams[: len(poses)]
    assert len(poses) >= len(cams) - 1
    assert "no pre-frame answer" not in first["log"] and "did not come" not in first["log"]


def _sonar_checks(run: dict) -> None:
    assert run["metrics"]["state"] == "DONE", run["metrics"]
    assert len(run["clouds"]) > 50, len(run["clouds"])  # 5 Hz from the first step: ~20 s of simulated time
    stamps = [t for t, _ in run["clouds"]]
    period = 200_000_000  # [sim].sonar_rate_hz = 5, on the grid of the casts from the first step
    assert stamps == sorted(set(stamps)) and all((t - stamps[0]) % period == 0 for t in stamps), stamps[:5]
    # the acoustics were on before the first step (the simulator waits for them): the first shot is at the first
    # frame, whatever wall time the driver's HTTP call landed at (outside the barrier it was 0.2 s or 1 s later)
    assert stamps[0] == run["cams"][0], (stamps[0], run["cams"][0])
    for needle in ("no pre-frame answer", "did not come", "datagrams sent", "acoustics on in"):
        assert needle not in run["log"], needle


def test_the_sonar_driver_answers_every_frame_before_it(sonar_first: dict) -> None:
    _sonar_checks(sonar_first)


def test_a_slow_vehicle_and_sonar_driver_change_nothing(sonar_first: dict, sonar_runs: dict) -> None:
    slow = _got(sonar_runs, "slow")
    _sonar_checks(slow)
    assert slow["metrics"] == sonar_first["metrics"]
    assert _max_gap(slow["truth"], sonar_first["truth"]) < 0.01
    # the simulator steps on after the mission's end until the stack is stopped: compare the common part
    n = min(len(slow["clouds"]), len(sonar_first["clouds"]))
    assert n > 50
    assert slow["clouds"][:n] == sonar_first["clouds"][:n]  # the same stamps, the same bytes
    k = min(len(slow["setpoints"]), len(sonar_first["setpoints"]))
    assert k > 20 and slow["setpoints"][:k] == sonar_first["setpoints"][:k]
    common = set(slow["pose"]) & set(sonar_first["pose"])
    assert len(common) > 100
    assert all(slow["pose"][t] == sonar_first["pose"][t] for t in common)  # bit-identical
