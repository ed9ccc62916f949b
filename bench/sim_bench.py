"""Simulator benchmark: render time per frame (RGB+depth; segmentation), image formation and JPEG, physics
steps per second, sonar rays per second, and the real-time factor with the camera at 10 Hz and the sonar at
5 Hz — of the simulator core alone and of the service (`python -m sim_shim --speed 0`) over a real router.

    PYTHONPATH=. .venv/bin/python bench/sim_bench.py [--world L-1] [--seconds 10]
    PYTHONPATH=. .venv/bin/python bench/sim_bench.py --parts [--rounds 3] [--no-ardusub] [--profile sim]

`--parts`: only the CPU per simulated second of each part of a sim tick, in-process (docs/benchmarks.md,
"Simulator profile"). With `--profile NAME` (e.g. `sim`, what a dry run flies) the simulator is the profile's
`[sim]` table at its `[camera].tilt_deg`, and the camera part is the whole `render_rgb` (colour pass, the
segmentation pass beside it where `[sim].jerlov` is set, the image formation), with its wall time a frame.

Results are written down in docs/sim.md (not run by CI)."""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bus.camera_msgs import jpeg  # noqa: E402
from sim_shim.config import SimConfig  # noqa: E402
from sim_shim.simulator import Simulator  # noqa: E402


def timed(fn, n: int) -> float:  # type: ignore[no-untyped-def]
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def core(world: str, seconds: float) -> None:
    cfg = SimConfig(world=world)
    sim = Simulator(cfg)
    n, e, d, yaw = sim.world.start
    sim.set_pose((n + 1.0, e, d), yaw)
    cam = sim.camera
    assert cam is not None
    rgb, depth = cam.render(sim.data)
    print(f"world {world}, camera {cfg.camera_width}x{cfg.camera_height}, physics dt {cfg.physics_dt_s * 1e3:g} ms")
    print(f"render RGB+depth     {1e3 * timed(lambda: cam.render(sim.data), 30):7.1f} ms/frame")
    print(f"render segmentation  {1e3 * timed(lambda: cam.render_segmentation(sim.data), 30):7.1f} ms/frame")
    from sim_shim.truth_messages import depth_image, segmentation_image

    seg = cam.render_segmentation(sim.data)
    def encode() -> None:
        depth_image(0, depth).SerializeToString()
        segmentation_image(0, seg).SerializeToString()

    print(f"truth images encode  {1e3 * timed(encode, 30):7.1f} ms/frame")
    from sim_shim.camera import form_image

    rng_m = cam.range_of(depth)
    print(f"image formation      {1e3 * timed(lambda: form_image(rgb, rng_m, sim.water), 30):7.1f} ms/frame")
    print(f"JPEG encode          {1e3 * timed(lambda: jpeg(rgb, cfg.jpeg_quality), 30):7.1f} ms/frame")
    t = timed(lambda: sim.cast_sonar(), 10)
    print(f"sonar 256x64 cast    {1e3 * t:7.1f} ms/image = {256 * 64 / t:,.0f} rays/s")
    sim.command = np.array([0.5, 0.1, 0.0, 0.0, 0.0, 0.1])
    steps = 2000
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.vehicle.step(cfg.physics_dt_s, sim.command)
    dt = time.perf_counter() - t0
    print(f"physics              {steps / dt:,.0f} steps/s ({steps * cfg.physics_dt_s / dt:.1f}x real time alone)")
    # the service's tick, without the bus: physics at 100 Hz ticks, camera 10 Hz (render, formation, JPEG,
    # coverage), sonar 5 Hz, truth 10 Hz (encoded)
    from bus import codec

    sim.set_pose((n + 1.0, e, d), yaw)
    ticks = int(seconds * cfg.clock_rate_hz)
    t0 = time.perf_counter()
    for k in range(ticks):
        sim.step(1.0 / cfg.clock_rate_hz)
        if k % 10 == 0:
            img, _ = sim.render_rgb()
            jpeg(img, cfg.jpeg_quality)
            sim.update_coverage()
            codec.encode("sim/truth", sim.truth())
        if k % 20 == 0:
            sim.cast_sonar()
    dt = time.perf_counter() - t0
    print(f"core real-time factor {seconds / dt:5.2f}x (camera 10 Hz, sonar 5 Hz, {seconds:g} s simulated)")
    sim.close()


def service(world: str, seconds: float, truth_images: bool) -> None:
    import tempfile

    from aquabev import stack as profile_mod
    from bus.config import BusConfig
    from bus.session import Bus
    from tests.conftest import child_env, free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-m", "bus.router"], cwd=REPO, env=child_env(ep),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert router.stdout is not None
    router.stdout.readline()
    bus = Bus.open(BusConfig(router=ep))
    stamps: list[tuple[int, float]] = []
    frames = [0]
    lock = threading.Lock()

    def on_clock(_t: str, m, _r: int) -> None:  # type: ignore[no-untyped-def]
        with lock:
            stamps.append((m.stamp_ns, time.monotonic()))

    def on_image(_t: str, _m, _r: int) -> None:  # type: ignore[no-untyped-def]
        frames[0] += 1

    bus.subscribe("sim/clock", on_clock)
    bus.subscribe("camera/image", on_image)
    prof = Path(tempfile.mkdtemp()) / "bench.toml"  # the sim profile, its embedded sonar emulator on a free port
    profile_mod.derive("sim", {"sim": {"truth_images": truth_images,
                                       "sonar_emulator": f"127.0.0.1:{free_port()}"}}, prof)
    proc = subprocess.Popen([sys.executable, "-m", "sim_shim", "--profile", str(prof), "--world", world,
                             "--speed", "0", "--autopilot", "none"], cwd=REPO,
                            env=child_env(ep), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while True:
            time.sleep(0.5)
            with lock:
                if len(stamps) > 50:
                    break
        with lock:
            s0, w0 = stamps[-1]
        f0 = frames[0]
        time.sleep(seconds)
        with lock:
            s1, w1 = stamps[-1]
        rtf = (s1 - s0) / 1e9 / (w1 - w0)
        print(f"service real-time factor {rtf:5.2f}x over {w1 - w0:.1f} s wall, truth images "
              f"{'on' if truth_images else 'off'}; "
              f"camera/image {(frames[0] - f0) / (w1 - w0):.1f} frames/s wall")
    finally:
        proc.terminate()
        proc.wait(30)
        bus.close()
        router.terminate()
        router.wait(10)


def tick_cpu(world: str, rounds: int = 3) -> None:
    """CPU time (all threads, llvmpipe's included) per simulated second of SimService.tick, truth images off
    and on, alternating: less sensitive to other jobs on a shared machine than the wall-clock factor."""
    import os

    import msgspec

    from aquabev import stack as profile_mod
    from bus.config import BusConfig
    from bus.session import Bus
    from sim_shim.service import SimService
    from tests.conftest import child_env, free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-m", "bus.router"], cwd=REPO, env=child_env(ep),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert router.stdout is not None
    router.stdout.readline()
    os.environ["AQUABEV_ROUTER"] = ep
    prof = profile_mod.load("sim")
    res: dict[bool, list[float]] = {False: [], True: []}
    try:
        for _ in range(rounds):
            for on in (False, True):
                sim_cfg = msgspec.structs.replace(prof.sim, world=world, truth_images=on, sonar_emulator="",
                                                  autopilot="none", speed=0.0)
                svc = SimService(bus=Bus.open(BusConfig(router=ep)), config=msgspec.structs.replace(prof, sim=sim_cfg),
                                 start_ns=0)
                svc.on_start()
                for _ in range(20):
                    svc.tick()
                t = time.process_time()
                for _ in range(400):  # 4 simulated seconds
                    svc.tick()
                res[on].append((time.process_time() - t) / 4.0 * 1e3)
                svc.on_stop()
                svc.close()
    finally:
        router.terminate()
        router.wait(10)
    for on in (False, True):
        print(f"service tick CPU, truth images {'on ' if on else 'off'}  "
              f"{statistics.median(res[on]):6.0f} ms per simulated second (median of {rounds})")


def parts(world: str, seconds: float, ardusub: bool = True, profile: str | None = None) -> dict[str, float]:
    """CPU time (all threads of this process, llvmpipe's included) per simulated second of each part of the
    service's tick, in-process and without the bus: the embedded ArduSub (armed, POSHOLD, its telemetry to an
    unused UDP port) and the physics step at the 100 Hz tick, and at the camera's 10 Hz the render
    (RGB+depth), the image formation, the JPEG encode and the coverage update, at the sonar's 5 Hz the ray
    cast. The vehicle flies a slow arc from the world's start, so each run sees the same frames.

    With a profile: the simulator is its [sim] table (world replaced) at its [camera].tilt_deg, and the render
    and image formation are one part, `camera`: Simulator.render_rgb as the service calls it (with [sim].jerlov,
    the segmentation pass on its own thread beside the colour pass), also timed in wall time a frame."""
    import msgspec

    from aquabev import stack
    from bus.camera_msgs import image as camera_image
    from sim_shim import camera as cam_mod
    from sim_shim.ardusub.modes import POSHOLD
    from sim_shim.embedded_ardusub import EmbeddedArduSub
    from sim_shim.service import camera_intrinsics
    from tests.conftest import free_port

    if profile is not None:
        prof = stack.load(profile)
        cfg = msgspec.structs.replace(prof.sim, world=world)
        sim = Simulator(cfg, start_ns=0, camera_tilt_deg=prof.camera.tilt_deg)
    else:
        cfg = SimConfig(world=world)
        sim = Simulator(cfg, start_ns=0)
    ap = EmbeddedArduSub(sim, [f"udpout:127.0.0.1:{free_port()}"]) if ardusub else None
    if ap is not None:
        ap.emulator.arm()
        ap.emulator.set_mode(POSHOLD)
    intr = camera_intrinsics(cfg)
    cam = sim.camera
    assert cam is not None
    names = ("ardusub", "physics") + (("camera",) if profile else ("render", "form_image")) + (
        "jpeg", "coverage", "sonar")
    cpu = dict.fromkeys(names, 0.0)
    camera_wall, frames = 0.0, 0
    ticks = int(round(seconds * cfg.clock_rate_hz))
    tick_s = 1.0 / cfg.clock_rate_hz
    clock = time.process_time
    steer = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.15])
    t_all = clock()
    for k in range(ticks):
        t0 = clock()
        if ap is not None:
            ap(sim.t_ns, sim)  # the emulator's step (its command is replaced by the arc: POSHOLD would hold still)
        t1 = clock()
        sim.command = steer
        sim.step(tick_s)
        t2 = clock()
        cpu["ardusub"] += t1 - t0
        cpu["physics"] += t2 - t1
        if k % int(round(cfg.clock_rate_hz / cfg.camera_rate_hz)) == 0:
            t0, w0 = clock(), time.perf_counter()
            if profile:
                img, _depth = sim.render_rgb()
                t1 = clock()
                cpu["camera"] += t1 - t0
            else:
                with sim.lock:
                    rgb, depth = cam.render(sim.data)
                t1 = clock()
                rng_m = cam.range_of(depth)
                lamp = cam_mod.lamp_falloff(rng_m, 1.0 / cam.ray_scale) if cfg.lights else None
                img = cam_mod.form_image(rgb, rng_m, sim.water, lamp, 0.01, sim.rng)
                formed = clock()
                cpu["render"] += t1 - t0
                cpu["form_image"] += formed - t1
                t1 = formed
            camera_wall, frames = camera_wall + time.perf_counter() - w0, frames + 1
            camera_image(img, sim.t_ns, intr, cfg.jpeg_quality, order="rgb")
            t2 = clock()
            sim.update_coverage()
            t3 = clock()
            cpu["jpeg"] += t2 - t1
            cpu["coverage"] += t3 - t2
        if k % int(round(cfg.clock_rate_hz / cfg.sonar_rate_hz)) == 0:
            t0 = clock()
            sim.cast_sonar()
            cpu["sonar"] += clock() - t0
    total = clock() - t_all
    if ap is not None:
        ap.close()
    sim.close()
    out = {k: v / seconds * 1e3 for k, v in cpu.items()}
    out["rest"] = total / seconds * 1e3 - sum(out.values())
    out["total"] = total / seconds * 1e3
    out["camera wall ms a frame"] = camera_wall / max(frames, 1) * 1e3
    return out


def print_parts(world: str, seconds: float, rounds: int, ardusub: bool = True, profile: str | None = None) -> None:
    runs = [parts(world, seconds, ardusub, profile) for _ in range(rounds)]
    print(f"sim tick parts, {world}{f', profile {profile}' if profile else ''}, {seconds:g} s simulated, CPU ms per"
          f" simulated second (median of {rounds}):")
    for k in runs[0]:
        print(f"  {k:11s} {statistics.median(r[k] for r in runs):7.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", default="L-1")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--no-service", action="store_true")
    ap.add_argument("--parts", action="store_true", help="only the per-part CPU of a sim tick (in-process)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-ardusub", action="store_true", help="--parts without the embedded ArduSub")
    ap.add_argument("--profile", help="--parts with this profile's [sim] and camera tilt (e.g. sim: a dry run's)")
    a = ap.parse_args()
    if a.parts:
        print_parts(a.world, a.seconds, a.rounds, not a.no_ardusub, a.profile)
        return
    core(a.world, a.seconds)
    if not a.no_service:
        tick_cpu(a.world)
        service(a.world, a.seconds, truth_images=False)
        service(a.world, a.seconds, truth_images=True)


if __name__ == "__main__":
    main()
