"""The simulator service (`python -m sim_shim`): steps the MuJoCo world, owns simulated time and drives
`sim/clock`, publishes `camera/image` (JPEG) and `camera/calibration` at the profile's rate, `sim/truth`,
`sim/world_maps` (latched, at start), with `[sim].truth_images` also `sim/depth` and `sim/segmentation` of every
camera frame (camera/image's stamp), with `[sim].truth_bev` `perception/bev` (the truth front end: the view's
geometry labels) and `perception/latency` of every camera frame, and casts the sonar rays for the Sonar 3D-15
emulator.
Paced by the `[sim].speed` cap (0 = as fast as it can)."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bus import camera_msgs, messages
from bus.clock import Clock, FollowedClock
from bus.node import Invocation
from bus.service import Service
from bus.session import Bus
from sim_shim.config import SimConfig, SimFaults
from sim_shim.embedded_ardusub import EmbeddedArduSub
from sim_shim.schedule import Schedule
from sim_shim.simulator import Simulator
from sim_shim.sonar3d15.emulator import Sonar3D15Emulator
from sim_shim.sonar3d15.shots import ProviderSource
from sim_shim.truth import ViewLabeler, view_labels
from sim_shim.truth_messages import depth_image, segmentation_image, truth_bev_grid, world_maps_grid
from sim_shim.worlds import WorldIdError, parse_world_id

SYNC_CLOCK_PERIOD_NS = 50_000_000  # synchronous mode: sim/clock at least every 50 ms of sim time (and each frame)

CommandSource = Callable[[int, Simulator], "np.ndarray | None"]  # (sim ns, sim) → 6-axis command, or None


def camera_intrinsics(cfg: SimConfig) -> camera_msgs.Intrinsics:
    """The rendered camera: [sim] camera_width × camera_height, its intrinsics, no distortion."""
    fx, fy, cx, cy = cfg.intrinsics()
    return camera_msgs.Intrinsics(width=cfg.camera_width, height=cfg.camera_height, fx=fx, fy=fy, cx=cx, cy=cy)


def camera_image(stamp_ns: int, rgb: np.ndarray, cfg: SimConfig) -> camera_msgs.CompressedImage:
    """camera/image of a rendered RGB frame (bus/camera_msgs.py, the live camera's builder)."""
    return camera_msgs.image(rgb, stamp_ns, camera_intrinsics(cfg), cfg.jpeg_quality, order="rgb")


def calibration(stamp_ns: int, cfg: SimConfig) -> camera_msgs.CameraCalibration:
    """camera/calibration of the rendered camera (bus/camera_msgs.py, the live camera's builder)."""
    return camera_msgs.calibration(camera_intrinsics(cfg), stamp_ns)


def fault_summary(f: SimFaults) -> str:
    """The faults a run injects, in one line for its log (simulated seconds since the first step)."""
    import msgspec

    return ", ".join(f"{k}={v}" for k, v in msgspec.structs.asdict(f).items()
                     if v != getattr(SimFaults(), k)) or "none"


class SimService(Service):
    profile_tables = {"sim": SimConfig}
    description = "The simulator service: steps the MuJoCo world, owns simulated time and drives sim/clock."
    input_errors = (WorldIdError, ValueError)
    subscribes_optional = ("sim/sync",)  # synchronous mode: the answers to each frame
    publishes = (
        "sim/clock", "camera/image", "camera/calibration", "sim/truth", "sim/world_maps", "sim/depth",
        "sim/segmentation", "perception/bev", "perception/latency", "sim/sync",
    )

    @classmethod
    def add_arguments(cls, ap: argparse.ArgumentParser) -> None:
        ap.add_argument("--world", help="world id, overriding [sim].world (e.g. L-3, pool)")
        ap.add_argument("--speed", type=float, help="cap on sim time per wall time (1.0 real time, 0 unlimited)")
        ap.add_argument("--autopilot", choices=["none", "ardusub"], help="overriding [sim].autopilot")
        ap.add_argument("--mavlink", action="append", metavar="CONN",
                        help="emulator MAVLink endpoint (repeatable), overriding [sim].autopilot_mavlink")

    @classmethod
    def configure(cls, config: Any, inv: Invocation) -> Any:
        import msgspec

        args = inv.args
        sim_cfg = getattr(config, "sim", None) or SimConfig()
        over: dict[str, Any] = {}
        if args.world:
            parse_world_id(args.world)
            over["world"] = args.world
        if args.speed is not None:
            over["speed"] = args.speed
        if args.autopilot is not None:
            over["autopilot"] = args.autopilot
        if args.mavlink:
            over["autopilot_mavlink"] = args.mavlink
        if over:
            sim_cfg = msgspec.structs.replace(sim_cfg, **over)
            sim_cfg.__post_init__()
        config.sim = sim_cfg
        parse_world_id(sim_cfg.world)
        return config

    @classmethod
    def default_clock(cls, config: Any) -> Clock:
        return FollowedClock("manual")  # the simulator sets its own time

    def __init__(self, bus: Bus | None = None, clock: Clock | None = None, config: Any = None,
                 command_source: CommandSource | None = None, start_ns: int | None = None):
        super().__init__("sim_shim", bus, clock if clock is not None else FollowedClock("manual"), config)
        self.cfg: SimConfig = getattr(self.profile, "sim", None) or SimConfig()
        mount = getattr(self.profile, "camera", None)  # [camera]: the camera's tilt, shared with perception
        self.sim = Simulator(self.cfg, start_ns=start_ns if start_ns is not None else time.time_ns(),
                             camera_tilt_deg=mount.tilt_deg if mount is not None else 0.0)
        self.autopilot = None
        if command_source is None and self.cfg.autopilot == "ardusub":
            # [sim.faults]: the standalone emulator's fault model, on simulated time
            self.autopilot = EmbeddedArduSub(self.sim, self.cfg.autopilot_mavlink, self.cfg.faults.mavlink())
            command_source = self.autopilot
        self.command_source = command_source
        self._cut_planned = self.cfg.faults.link_cut_at_s is not None and self.cfg.faults.link_cut_for_s > 0
        self._cut = False  # the MAVLink link is cut now ([sim.faults])
        self.sonar_emulator = None
        self.sonar_source: ProviderSource | None = None
        if self.cfg.sonar_emulator:
            host, _, port = self.cfg.sonar_emulator.rpartition(":")
            rate = self.cfg.sonar_rate_hz
            # shots on the grid of the casts (from the first step, tick()), whenever acoustics come on
            self.sonar_source = ProviderSource(self.sim.sonar, rate_hz=lambda _mode: rate)
            self.sonar_emulator = Sonar3D15Emulator(self.sonar_source, http_host=host, http_port=int(port),
                                                    faults=self.cfg.faults.sonar()).start(run_sender=False)
        # the truth front end's labeler (its surface samples are made once per world, here)
        self.labeler = ViewLabeler(self.sim.world, self.sim.model) if self.cfg.truth_bev else None
        self.tick_s = 1.0 / self.cfg.clock_rate_hz
        # synchronous mode: the camera frame being waited for and who has not answered it yet
        self._await_stamp = 0
        self._awaiting: set[str] = set()
        self._await_since = 0.0
        # the vehicle inside the barrier: its pose of the frame before the frame, its packets after it
        self.vehicle_sync = "vehicle" in self.cfg.sync_nodes and self.autopilot is not None
        self._pose_stamp = 0  # the newest frame the vehicle has answered the pre-frame request of
        self._vehicle_packets: int | None = None  # packets the vehicle has sent the emulator, from its answer
        if self.vehicle_sync:
            self.autopilot.gate()  # type: ignore[union-attr]
        # the sonar's UDP path inside the barrier: before each frame the driver has decoded every datagram sent
        self.sonar_sync = "sonar_driver" in self.cfg.sync_nodes and self.sonar_emulator is not None
        self._sonar_stamp = 0  # the newest frame the sonar driver has answered the pre-frame request of
        self._sonar_lost = 0  # datagrams sent that the driver says it did not receive (logged when it grows)
        self._sonar_sent = -1  # datagrams sent, as told in the newest request
        self._pre_nodes = {"vehicle"} if self.vehicle_sync else set()
        if self.sonar_sync:
            self._pre_nodes.add("sonar_driver")
        # who answers after the frame (the sonar driver answers only before it)
        self._post_nodes = set(self.cfg.sync_nodes) - {"sonar_driver"}
        if self.cfg.sync_nodes:
            self.subscribe("sim/sync", self.on_sync, accept=lambda m: m.node != self.name)  # not our own requests
        self.schedule = Schedule()
        self._clock_sent_ns = 0  # the newest sim/clock's stamp
        self._wall0 = 0
        self._sim0 = 0
        self.frames = 0

    def _due(self, name: str, rate_hz: float) -> bool:
        return self.schedule.due(name, rate_hz, self.sim.t_ns)

    def on_start(self) -> None:
        self._wall0, self._sim0 = time.monotonic_ns(), self.sim.t_ns
        self.publish("camera/calibration", calibration(self.sim.t_ns, self.cfg))
        self.publish("sim/world_maps", world_maps_grid(self.sim.t_ns, self.sim.world))
        self.log("info", f"world {self.sim.world.id}: {len(self.sim.world.structures)} structures, "
                         f"{len(self.sim.world.targets)} target clusters; speed cap {self.cfg.speed:g}; "
                         f"autopilot {self.cfg.autopilot}; truth images {'on' if self.cfg.truth_images else 'off'}; "
                         f"truth BEV {'on (this process publishes perception/bev)' if self.labeler else 'off'}")
        if self.cfg.faults.any():
            self.log("warning", f"[sim.faults] injected: {fault_summary(self.cfg.faults)}")
        if self._pre_nodes:
            self._wait_for_peers({"vehicle", "dry-run", "sonar_driver"} & set(self.cfg.sync_nodes))
        if self.sonar_sync:
            self._wait_for_acoustics()

    def _wait_for_acoustics(self) -> None:
        """Synchronous with the sonar: the first step waits until the driver has configured the emulator and turned
        its acoustics on (over HTTP, at whatever wall time), so every run shoots the same grid from its first
        step and the mission starts with the same sonar history."""
        emu = self.sonar_emulator
        assert emu is not None
        end = time.monotonic() + self.cfg.sync_timeout_s
        while time.monotonic() < end and not self._stop.is_set():
            with emu.state.lock:
                if emu.destination() is not None:
                    return
            time.sleep(0.05)
        self.count("sync_timeouts")
        self.log("warning", f"the sonar driver did not turn the acoustics on in {self.cfg.sync_timeout_s:g} s:"
                            " starting without them (the first shots will fall wherever they come)")

    def _wait_for_peers(self, names: set[str]) -> None:
        """Synchronous: the first packets and the first frame must not go out before the vehicle service is up
        (its socket is bound before its liveliness token) and the dry run that holds a frame listens, or the
        first frame waits out a timeout."""
        end = time.monotonic() + self.cfg.sync_timeout_s
        while time.monotonic() < end and not self._stop.is_set():
            try:
                if names <= self.bus.alive_services(0.5):
                    return
            except Exception:
                pass
            time.sleep(0.1)
        self.log("warning", f"{sorted(names)} not up after {self.cfg.sync_timeout_s:g} s: starting without them")

    def tick(self) -> None:
        """One clock tick of simulated time: physics, then whatever sensors are due, then pacing."""
        if self.command_source is not None:
            cmd = self.command_source(self.sim.t_ns, self.sim)
            if cmd is not None:
                self.sim.command = np.asarray(cmd, dtype=float)
        self.sim.step(self.tick_s)
        t = self.sim.t_ns
        if self.sonar_source is not None and self.sonar_source.origin_ns is None:
            self.sonar_source.origin_ns = t  # the first step: when the first cast is made (Schedule)
        if isinstance(self.clock, FollowedClock):
            self.clock.set_ns(t)
        if self.autopilot is not None and self._cut_planned:
            self._watch_link_cut()
        speed = self.cfg.speed
        frame = self._due("camera", self.cfg.camera_rate_hz)
        # Synchronous, nobody reads the clock between frames (the vehicle's is the barrier's; every other follower
        # stamps on the frame): sim/clock at every frame's tick and at least every SYNC_CLOCK_PERIOD_NS, not every
        # tick (100 Hz into every follower and the recorder). Free-running, every tick as before.
        if not self.cfg.sync_nodes or frame or t - self._clock_sent_ns >= SYNC_CLOCK_PERIOD_NS:
            self._clock_sent_ns = t
            self.publish("sim/clock", messages.SimClock(stamp_ns=t, wall_ns=time.time_ns(), speed=speed or 0.0))
        if frame:
            # the pre-frame request goes out first and the frame renders while the vehicle and the sonar driver
            # answer it (nothing they do reads the frame, and nothing steps meanwhile); the frame goes out after
            # their answers, as before, so the mission still has the pose of t before the image of t
            request = self.pre_frame_request(t) if self._pre_nodes else None
            rgb, depth = self.sim.render_rgb()
            if request is not None:
                self.pre_frame_wait(t, request)
            if self.cfg.truth_images:  # before camera/image, so a consumer pairing on its stamp has them
                self.publish("sim/depth", depth_image(t, depth))
                self.publish("sim/segmentation", segmentation_image(t, self.sim.render_segmentation(reuse_scene=True)))
            self.publish("camera/image", camera_image(t, rgb, self.cfg))
            if self.labeler is not None:
                self.publish_truth_bev(t)
            self.sim.update_coverage()
            self.frames += 1
            if self.cfg.sync_nodes:  # nothing more happens until every synchronous consumer has answered
                self._await_stamp, self._awaiting = t, set(self._post_nodes)
                self._await_since = time.monotonic()
        if self._due("sonar", self.cfg.sonar_rate_hz):
            self.sim.cast_sonar()
        if self.sonar_emulator is not None:
            self.sonar_emulator.step(t)  # sends the newest cast when a shot is due and acoustics are on
        if frame:  # while the frame's consumers work: the next frame's random numbers, drawn ahead (exactly)
            self.sim.prefetch_frame_draws()
        if self._due("truth", self.cfg.truth_rate_hz):
            self.publish("sim/truth", self.sim.truth())
        if speed > 0:
            ahead_ns = (t - self._sim0) / speed - (time.monotonic_ns() - self._wall0)
            if ahead_ns > 0:
                time.sleep(ahead_ns / 1e9)

    def _watch_link_cut(self) -> None:
        """[sim.faults]: log (stamped in sim time) when the MAVLink link is cut and when it is back, so a recording
        shows when the fault was, and count the cuts in the health counters."""
        emu = self.autopilot.emulator  # type: ignore[union-attr]
        cut = emu.faults.link_cut(emu.t_s)
        if cut != self._cut:
            self._cut = cut
            if cut:
                self.count("fault_link_cuts")
            self.log("warning", f"[sim.faults] MAVLink link {'cut' if cut else 'restored'} at t={emu.t_s:.2f} s"
                                f" (sim time since the first step)")

    def publish_truth_bev(self, t: int) -> None:
        """The truth front end: the geometry labels of the frame just rendered (same MuJoCo state, nothing has
        stepped since) on perception/bev with the frame's stamp, and the labelling time on perception/latency."""
        assert self.labeler is not None
        t0 = time.perf_counter()
        grid = truth_bev_grid(t, view_labels(self.labeler, self.sim))
        ms = (time.perf_counter() - t0) * 1e3
        self.publish("perception/bev", grid)
        self.publish("perception/latency", messages.Latency(stamp_ns=t, service=self.name, latency_ms=ms))
        self.count("truth_bev_frames")

    def pre_frame_request(self, t: int) -> tuple[messages.SyncAck, float]:
        """Before the frame at t: tell the vehicle how many MAVLink packets the emulator has sent it, and the sonar
        driver how many datagrams the Sonar 3D-15 emulator has sent it; pre_frame_wait then waits until the
        vehicle has taken its packets and published its nav/pose of t (so the mission's step of t uses that pose)
        and the driver has decoded its datagrams and published their sonar/points (so the mission fuses them
        before that step). Returns (the request, when it was sent)."""
        emu = self.autopilot
        sent_sonar = self.sonar_emulator.sent if self.sonar_sync else -1  # type: ignore[union-attr]
        req = messages.SyncAck(node=self.name, stamp_ns=t, phase="request",
                               mavlink_packets=emu.packets_sent() if self.vehicle_sync else -1,  # type: ignore[union-attr]
                               boot_ns=emu.boot_ns if emu is not None else 0, sonar_datagrams=sent_sonar)
        self._sonar_sent = sent_sonar
        self.publish("sim/sync", req)
        return req, time.monotonic()

    def pre_frame_wait(self, t: int, request: tuple[messages.SyncAck, float]) -> None:
        """The wait for the answers to pre_frame_request's request (resent every 0.5 s, bounded by sync_timeout_s
        from when it was first sent)."""
        req, since = request
        sent = since
        while not self._stop.is_set():
            waiting = [n for n, got in (("vehicle", self._pose_stamp), ("sonar_driver", self._sonar_stamp))
                       if n in self._pre_nodes and got < t]
            if not waiting:
                return
            super().spin_once(0.02)  # wakes as soon as an answer is in the inbox; the timeout only paces
            # the resend and timeout checks below (it was 2 ms: 500 idle wake-ups a second of waiting)
            if time.monotonic() - sent > 0.5:  # again: a node that has just subscribed missed it
                sent = time.monotonic()
                self.publish("sim/sync", req)
            if time.monotonic() - since > self.cfg.sync_timeout_s:
                self.count("sync_timeouts")
                self.log("warning", f"no pre-frame answer from {waiting} for the frame at {t} in"
                                    f" {self.cfg.sync_timeout_s:g} s: going on without it")
                return

    def take_vehicle_packets(self) -> None:
        """After the frame: the emulator's next step handles exactly the packets the vehicle sent up to its
        answer (the mission's setpoint of the frame among them), however long they took to come."""
        n, self._vehicle_packets = self._vehicle_packets, None
        if n is None or self.autopilot is None:
            return
        if not self.autopilot.take(n, self.cfg.sync_timeout_s):
            self.count("sync_timeouts")
            self.log("warning", f"the vehicle's MAVLink packets up to {n} did not come in {self.cfg.sync_timeout_s:g}"
                                " s: going on with those that did")

    def on_sync(self, msg: messages.SyncAck) -> None:
        if msg.phase == "pose":
            self._pose_stamp = max(self._pose_stamp, msg.stamp_ns)
            return
        if msg.phase == "sonar":
            if msg.stamp_ns > self._sonar_stamp and msg.sonar_datagrams >= 0:
                self._sonar_stamp = msg.stamp_ns
                lost = self._sonar_sent - msg.sonar_datagrams
                if lost > self._sonar_lost:  # UDP on loopback drops under extreme load: say so (counted)
                    self.count("sonar_datagrams_lost", lost - self._sonar_lost)
                    self.log("warning", f"the frame at {msg.stamp_ns}: the sonar driver has received"
                                        f" {msg.sonar_datagrams} of the {self._sonar_sent} datagrams sent"
                                        f" ({lost - self._sonar_lost} more lost)")
                self._sonar_lost = max(self._sonar_lost, lost)
            return
        if msg.phase or msg.stamp_ns != self._await_stamp or msg.node not in self._awaiting:
            return  # our own request, or an answer to a frame no longer waited for
        self._awaiting.discard(msg.node)
        if msg.node == "vehicle" and msg.mavlink_packets >= 0:
            self._vehicle_packets = msg.mavlink_packets

    def spin_once(self, timeout_s: float = 0.05) -> None:
        if self._vehicle_packets is not None and not self._awaiting:
            self.take_vehicle_packets()
        if self._awaiting:
            super().spin_once(0.02)  # the answers come in through the inbox and wake it at once (see pre_frame_wait)
            if self._awaiting and time.monotonic() - self._await_since > self.cfg.sync_timeout_s:
                self.count("sync_timeouts")
                if "vehicle" in self._awaiting and self.vehicle_sync:
                    self._vehicle_packets = -1  # whatever the vehicle sent goes through
                self.log("warning", f"no answer to the frame at {self._await_stamp} from {sorted(self._awaiting)} in"
                                    f" {self.cfg.sync_timeout_s:g} s: going on without it")
                self._awaiting = set()
            return
        super().spin_once(0.0)
        self._call(self.tick)

    def on_stop(self) -> None:
        if self.autopilot is not None:
            self.autopilot.close()
        if self.sonar_emulator is not None:
            self.sonar_emulator.stop()
        self.sim.close()
