"""The vehicle service (`python -m vehicle`): the only process that talks to the autopilot, and the
safety authority. Subscribes `cmd/setpoint`; publishes `vehicle/state`, `nav/pose` and `tf`; serves
`vehicle/cmd/{arm,disarm,hold,surface}` itself, so abort works with the mission process dead.

The link thread does the wire; this loop decodes telemetry, runs the EKF and the safety core on the
service clock, and reconciles what safety asks for (mode, disarm) with what the heartbeat reports.

Synchronous simulation (`[vehicle].sync`, docs/architecture.md "Synchronous mode"): the vehicle is inside the
simulator's frame barrier. Before a frame at t the simulator says how many MAVLink packets it has sent; the
vehicle takes exactly those (stamped on the frame and the autopilot's boot time, not on when they were read),
publishes vehicle/state and nav/pose of t and answers. After the mission has answered the frame, its setpoint
goes through safety to the wire at once and the vehicle answers with the packets its link has sent, which the
simulator takes before it steps on. Nothing wall-clock-timed then changes what the EKF or the mission see.
"""

from __future__ import annotations

import functools
import math
import queue
import time
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from bus import frames
from bus.clock import Clock, FollowedClock
from bus.messages import NavState, Setpoint, SyncAck
from bus.node import Invocation
from bus.service import Service
from bus.session import Bus
from vehicle.config import VehicleConfig, check_hardware_safety
from vehicle.connection import LinkOpenError
from vehicle.dvl import DvlClient
from vehicle.ekf import PoseEkf
from vehicle.link import CommandError, Link, LinkEvent
from vehicle.safety import ACTIVE, SafetyCore
from vehicle.telemetry import BootClock, TelemetryDecoder

REPLY_BUDGET_S = 4.5  # the service base answers "busy" after 5 s
RECONCILE_PERIOD_S = 1.0
SYNC_AFTER = "mission"  # synchronous mode: the node whose answer to a frame carries the frame's setpoint


class VehicleService(Service):
    profile_tables = {"vehicle": VehicleConfig}
    description = (
        "The vehicle service: MAVLink link to ArduSub, pose EKF, safety (setpoint clamping, link-loss policy)."
    )
    input_errors = (LinkOpenError,)  # a wrong device is reported as such, before the bus
    # cmd/setpoint is optional: without a mission (an operator, a script) the vehicle holds
    subscribes_optional = ("cmd/setpoint", "sim/sync")
    publishes = ("vehicle/state", "nav/pose", "tf", "sim/sync")
    queryables = ("vehicle/cmd/arm", "vehicle/cmd/disarm", "vehicle/cmd/hold", "vehicle/cmd/surface")

    @classmethod
    def configure(cls, config: Any, inv: Invocation) -> Any:
        if inv.data is not None and config.vehicle is not None:  # a hardware profile's fence and depth band
            written = inv.data.get("vehicle", {}).get("safety")
            check_hardware_safety(config.vehicle, written, "preflight" in inv.data, str(inv.path))
        return config

    @classmethod
    def default_clock(cls, config: Any) -> Clock:
        if (config.vehicle or VehicleConfig()).sync:
            return FollowedClock("manual")  # synchronous: the frame barrier sets the clock, not sim/clock
        return super().default_clock(config)

    @classmethod
    def create(cls, inv: Invocation, bus: Bus | None, clock: Clock, config: Any) -> VehicleService:
        link = Link(config.vehicle or VehicleConfig(), clock)
        link.open()  # before the bus: a wrong device is reported as such, not as a bus error
        try:
            return cls(link=link, bus=bus, clock=clock, config=config)
        except BaseException:
            link.close()
            raise

    def __init__(
        self, link: Link | None = None, bus: Bus | None = None, clock: Clock | None = None, config: Any = None
    ):
        super().__init__("vehicle", bus, clock, config)
        self.vcfg: VehicleConfig = self.profile.vehicle or VehicleConfig()
        v = self.vcfg
        self.boot = BootClock()
        self.ekf = PoseEkf(v.ekf)
        self.safety = SafetyCore(v.safety)
        if link is None:
            link = Link(v, self.clock)
            link.open()
        else:
            link.clock = self.clock
        self.link = link
        # the autopilot state (armed, mode, texts) is the link's one record; the decoder reads it, never feeds it
        self.decoder = TelemetryDecoder(
            v.target_system, v.target_component, v.surface_pressure_pa, v.baro_spec_grav, autopilot=link.state
        )
        self.dvl = DvlClient(v.dvl) if v.dvl is not None else None
        self.pose: NavState | None = None
        self._mode_future: Future[str] | None = None
        self._disarm_future: Future[str] | None = None
        self._last_reconcile_ns = 0
        self.sync = v.sync
        self._calls_run = 0  # synchronous: vehicle/cmd/* calls handled, against the mission's count
        self._sp_pending: list[Setpoint] = []  # synchronous: this frame's setpoints, taken after its calls
        self._sp_in = 0  # synchronous: setpoints received, against the mission's count
        self._post_wait: tuple[int, int, int, float] | None = None  # frame, the mission's calls and setpoints, deadline
        for name in ("arm", "disarm", "hold", "surface"):
            fn = getattr(self, f"_cmd_{name}")
            self.queryable(f"vehicle/cmd/{name}", self._counted(fn) if self.sync else fn)
        self.every(0.02, self._drain, wall=True)  # hand-off from the link thread, not a watchdog
        if self.sync:  # the frame barrier drives telemetry, pose, state and safety (see the module docstring)
            self._sync_q: queue.Queue[Any] = queue.Queue()
            self._rx_packets = 0  # telemetry packets taken from the link, against the simulator's count
            self._pre_stamp = 0  # the newest frame whose pose is out
            for topic in ("cmd/setpoint", "sim/sync"):  # one queue (each topic has its own Zenoh thread: no order)
                self.bus.subscribe(topic, self._on_sync_input, on_error=self._on_decode_error)
        else:
            self.subscribe("cmd/setpoint", self._on_setpoint)
            self.every(v.state_period_s, self._publish_state)
            self.every(v.pose_period_s, self._publish_pose)
            self.every(0.1, self._safety_tick)

    def on_start(self) -> None:
        if self.dvl is not None:
            self.dvl.start()

    def on_stop(self) -> None:
        self.link.close()
        if self.dvl is not None:
            self.dvl.close()

    # --- synchronous mode ---------------------------------------------------------------------------
    def _on_sync_input(self, _topic: str, msg: Any, _recv_ns: int) -> None:
        """Zenoh's thread: cmd/setpoint and sim/sync, in arrival order, onto the loop."""
        self._sync_q.put(msg)
        try:
            self._inbox.put_nowait((self._pump_sync, ()))
        except queue.Full:
            self.count("inbox_overflow")

    def _pump_sync(self) -> None:
        """Handle the barrier's inputs as they came: setpoints wait for the mission's answer (and its calls)."""
        while True:
            try:
                msg = self._sync_q.get_nowait()
            except queue.Empty:
                return
            if isinstance(msg, Setpoint):
                self._sp_pending.append(msg)  # after the calls the mission made before it (_post_frame)
                self._sp_in += 1
                self._maybe_post()
            elif isinstance(msg, SyncAck) and msg.phase == "request":
                self._call(self._pre_frame, msg)
            elif isinstance(msg, SyncAck) and msg.node == SYNC_AFTER and not msg.phase:
                deadline = time.monotonic() + self.vcfg.sync_timeout_s
                self._post_wait = (msg.stamp_ns, msg.vehicle_calls, msg.setpoints, deadline)
                self._maybe_post()

    def _counted(self, fn: Any) -> Any:
        """Synchronous: a vehicle/cmd/* handler that counts itself, so the frame's setpoint and the answer to
        the simulator wait for the calls the mission made in that frame (they come on another channel)."""

        def run(body: dict[str, Any]) -> dict[str, Any]:
            self._calls_run += 1
            try:
                return fn(body)  # type: ignore[no-any-return]
            finally:
                self._maybe_post()

        return run

    def _maybe_post(self) -> None:
        if self._post_wait is None:
            return
        stamp, calls, sps, deadline = self._post_wait
        if self._calls_run < calls or self._sp_in < sps:
            if time.monotonic() < deadline:
                return
            self.count("sync_timeouts")
            self.log("warning", f"the frame at {stamp}: {max(calls - self._calls_run, 0)} vehicle calls and"
                                f" {max(sps - self._sp_in, 0)} setpoints of the mission's did not come in"
                                f" {self.vcfg.sync_timeout_s:g} s")
            self._calls_run, self._sp_in = max(self._calls_run, calls), max(self._sp_in, sps)
        self._post_wait = None
        self._call(self._post_frame, stamp)

    def _pre_frame(self, req: SyncAck) -> None:
        t = req.stamp_ns
        if t <= self._pre_stamp:  # the simulator asked again (our answer crossed it): answer again, nothing more
            if t == self._pre_stamp:
                self.publish("sim/sync", SyncAck(node=self.name, stamp_ns=t, phase="pose"))
            return
        self._pre_stamp = t
        if isinstance(self.clock, FollowedClock):
            self.clock.set_ns(t)
        if req.boot_ns:
            self.boot.offset_ns = req.boot_ns  # the autopilot's boot on the sim clock: measurement times exact
        deadline = time.monotonic() + self.vcfg.sync_timeout_s
        while self._rx_packets < req.mavlink_packets:
            try:
                msg, _t = self.link.inbox.get(timeout=max(0.0, min(0.05, deadline - time.monotonic())))
            except queue.Empty:
                if time.monotonic() < deadline:
                    continue
                self.count("sync_timeouts")  # lost packets (one at start, before our socket was up): count from here
                self.log("warning", f"the frame at {t}: {req.mavlink_packets - self._rx_packets} MAVLink packets of"
                                    f" the simulator's did not come in {self.vcfg.sync_timeout_s:g} s")
                self._rx_packets = req.mavlink_packets
                break
            self._rx_packets += 1  # BAD_DATA too: a datagram the emulator's faults corrupted was one of its packets
            self._on_mavlink(msg, t)
        if self.vcfg.inject_delay_s > 0:
            time.sleep(self.vcfg.inject_delay_s)
        self._publish_state()
        self._publish_pose()
        self.publish("sim/sync", SyncAck(node=self.name, stamp_ns=t, phase="pose"))

    def _post_frame(self, t: int) -> None:
        sps, self._sp_pending = self._sp_pending, []
        for sp in sps:
            if not self.safety.on_setpoint(sp, self.clock.now_ns()):
                self.count("setpoints_rejected")
        self._safety_tick()  # the frame's setpoint through safety to the link, at once
        try:
            sent = self.link.flush().result(timeout=self.vcfg.sync_timeout_s)
        except FutureTimeout:
            self.count("sync_timeouts")
            sent = -1  # the simulator takes whatever came
        self.publish("sim/sync", SyncAck(node=self.name, stamp_ns=t, mavlink_packets=sent))

    # --- inputs -------------------------------------------------------------------------------------
    def _drain(self) -> None:
        if self.sync:
            self._maybe_post()  # a mission call that never came: the frame goes on after the timeout
        for _ in range(0 if self.sync else 2000):  # synchronous, the frame barrier takes telemetry (_pre_frame)
            try:
                msg, t = self.link.inbox.get_nowait()
            except queue.Empty:
                break
            self._on_mavlink(msg, t)
        while True:
            try:
                ev: LinkEvent = self.link.events.get_nowait()
            except queue.Empty:
                break
            if ev.kind == "autopilot":  # what the autopilot's heartbeats and texts announced, decoded by the link
                self.log("info", f"autopilot: {ev.text[5:]}" if ev.text.startswith("text ") else f"vehicle {ev.text}")
                continue
            self.count(f"link_{ev.kind}")
            if (
                ev.kind == "command"
                and ev.text.startswith(("message interval", "request message"))
                and ev.text.endswith(": ACCEPTED")
            ):
                continue  # periodic rate requests: counted, not logged
            level = {"up": "info", "lost": "warning", "error": "error"}.get(ev.kind, "info")
            self.log(level, f"link {ev.kind}" + (f": {ev.text}" if ev.text else ""))
        if self.dvl is not None:
            while True:
                try:
                    rep = self.dvl.reports.get_nowait()
                except queue.Empty:
                    break
                self.count("dvl_reports")  # the pool preflight's "position source": DVL data arrives
                self.ekf.update_dvl(self.clock.now_ns(), rep.velocity, max(rep.fom, self.vcfg.ekf.dvl_std_m_s))

    def _on_mavlink(self, msg: Any, t: int) -> None:
        typ = msg.get_type()
        if typ == "VISION_POSITION_DELTA" and msg.time_delta_usec > 0:  # a DVL relayed through the router
            dt = msg.time_delta_usec / 1e6
            self.count("dvl_relayed")
            pd = msg.position_delta
            self.ekf.update_dvl(t, (pd[0] / dt, pd[1] / dt, pd[2] / dt))
            return
        self.decoder.feed(msg, t)  # its events (armed, mode, texts) come from the link (_drain)
        d = self.decoder
        # the EKF gets the autopilot's own measurement time where the message carries it
        boot_ms = getattr(msg, "time_boot_ms", None)
        ours = (msg.get_srcSystem(), msg.get_srcComponent()) == d.target
        tm = self.boot.stamp(t, int(boot_ms)) if ours and isinstance(boot_ms, int) else t
        if typ in ("ATTITUDE", "ATTITUDE_QUATERNION") and d.attitude is not None and d.attitude.stamp_ns == t:
            self.ekf.update_attitude(tm, d.attitude.roll, d.attitude.pitch, d.attitude.yaw, d.attitude.yaw_rate)
        elif typ in ("SCALED_PRESSURE2", "VFR_HUD") and d.depth_m is not None and d.depth_stamp_ns == t:
            self.ekf.update_depth(tm, d.depth_m)
        elif typ == "LOCAL_POSITION_NED" and d.local is not None and d.position_ok:
            self.ekf.update_position(tm, d.local.position[0], d.local.position[1])

    def _on_setpoint(self, sp: Setpoint) -> None:
        if not self.safety.on_setpoint(sp, self.clock.now_ns()):
            self.count("setpoints_rejected")
        self._safety_tick()  # straight to the wire: no waiting for the next tick

    # --- safety ---------------------------------------------------------------------------------------
    def _safety_tick(self) -> None:
        now = self.clock.now_ns()
        if now == 0:
            return
        dec = self.safety.tick(now, self.link.up, self.decoder.armed, self.pose)
        for frm, to, why in dec.transitions:
            self.log("warning" if to not in (ACTIVE, "IDLE") else "info", f"safety {frm} -> {to}: {why}")
            self.count(f"safety_{to.lower()}")
        self.link.set_setpoint(dec.setpoint)
        if dec.command_velocity is not None:  # the velocity the setpoint (a position carrot) flies
            self.ekf.update_command_velocity(now, dec.command_velocity)
        if not self.link.up or now - self._last_reconcile_ns < RECONCILE_PERIOD_S * 1e9:
            return
        if dec.request_mode and self.decoder.mode != dec.request_mode and _idle(self._mode_future):
            self._last_reconcile_ns = now
            self._mode_future = self.link.set_mode(dec.request_mode)
            self._mode_future.add_done_callback(self._report("safety mode " + dec.request_mode))
        if dec.request_disarm and self.decoder.armed and _idle(self._disarm_future):
            self._last_reconcile_ns = now
            self._disarm_future = self.link.disarm()
            self._disarm_future.add_done_callback(self._report("safety disarm"))

    def _report(self, what: str) -> Any:
        def done(f: Future[str]) -> None:
            if f.exception() is not None:
                self.last_error = f"{what}: {f.exception()}"

        return done

    # --- queryables -----------------------------------------------------------------------------------
    def _wait(self, fut: Future[str], deadline: float) -> str:
        try:
            return fut.result(timeout=max(0.0, deadline - time.monotonic()))
        except FutureTimeout:
            raise CommandError("no confirmation from the autopilot in time (still trying)") from None

    def _cmd_arm(self, body: dict[str, Any]) -> dict[str, Any]:
        deadline = time.monotonic() + REPLY_BUDGET_S
        mode = body.get("mode", "GUIDED")
        self.safety.command("arm", self.clock.now_ns(), self.pose)
        if self.sync:  # the autopilot answers as the simulator steps, which waits for this loop: queue, answer
            if mode:
                self.link.set_mode(str(mode))
            self.link.arm(force=bool(body.get("force", False)))  # urgent: ahead of the mode change
            return {"ok": True, "queued": True, "armed": bool(self.decoder.armed), "mode": self.link_mode()}
        self._wait(self.link.arm(force=bool(body.get("force", False))), deadline)
        if mode:
            self._wait(self.link.set_mode(str(mode)), deadline)
        return {"ok": True, "armed": True, "mode": self.link_mode()}

    def _cmd_disarm(self, body: dict[str, Any]) -> dict[str, Any]:
        deadline = time.monotonic() + REPLY_BUDGET_S
        self.safety.command("disarm", self.clock.now_ns(), self.pose)
        self._safety_tick()
        if self.sync:
            self.link.disarm(force=bool(body.get("force", False)))
            return {"ok": True, "queued": True, "state": self.safety.state}
        self._wait(self.link.disarm(force=bool(body.get("force", False))), deadline)
        return {"ok": True, "armed": False, "state": self.safety.state}

    def _cmd_hold(self, body: dict[str, Any]) -> dict[str, Any]:
        name = "release" if body.get("release") else "hold"
        state = self.safety.command(name, self.clock.now_ns(), self.pose)
        self._last_reconcile_ns = 0
        self._safety_tick()
        return {"ok": True, "state": state, "link_up": self.link.up}

    def _cmd_surface(self, body: dict[str, Any]) -> dict[str, Any]:
        deadline = time.monotonic() + REPLY_BUDGET_S
        self.safety.command("surface", self.clock.now_ns(), self.pose)
        if self.sync:
            self.link.set_mode("SURFACE")
            return {"ok": True, "queued": True, "state": self.safety.state}
        self._wait(self.link.set_mode("SURFACE"), deadline)
        return {"ok": True, "state": self.safety.state, "mode": self.link_mode()}

    def link_mode(self) -> str:
        return self.link.state.mode_name

    # --- outputs --------------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        now = self.clock.now_ns()
        st = self.decoder.state(now, self.link.up)
        st.safety_state, st.safety_reason = self.safety.state, self.safety.reason
        self.publish("vehicle/state", st)
        for k, n in self.ekf.rejected.items():
            self.counters[f"ekf_rejected_{k}"] = n
        self.counters["setpoints_rejected_safety"] = self.safety.rejected
        if self.link.signature_rejected:  # unsigned or forged MAVLink dropped ([vehicle.signing] require)
            self.counters["mavlink_signature_rejected"] = self.link.signature_rejected
        if self.link.state.dropped:  # MAVLink the link could not queue for this loop (a full receive queue)
            self.counters["mavlink_inbox_dropped"] = self.link.state.dropped
        if self.decoder.rejected:  # NaN/inf fields, autopilot parameters out of range: never used
            self.counters["telemetry_rejected"] = self.decoder.rejected

    def _publish_pose(self) -> None:
        now = self.clock.now_ns()
        self.pose = self.ekf.state(now)
        self.publish("nav/pose", self.pose)
        tf = pose_transforms(now, self.pose, self.profile.camera.tilt_deg)
        if tf.transforms:
            self.publish("tf", tf)


# The camera's mounting as the simulator models it (sim_shim/vehicle_mujoco.py CAMERA_POS_FRD and the MJCF
# camera `rov_cam`, looking forward and pitched down by the profile's `[camera].tilt_deg`), in base_link (FRD):
# translation in m, and the rotation optical → FRD, bus/frames.py camera_to_body(tilt_deg) (at tilt 0
# CAMERA_TO_BODY: x_b = z_c, y_b = x_c, z_b = y_c, a turn of 120° about (1, 1, 1)).
# tests/foundation/test_foxglove.py checks both against the MuJoCo camera, level and tilted.
CAMERA_MOUNT_XYZ_M = (0.235, 0.0, 0.0)


def quat_from_matrix(r: Any) -> tuple[float, float, float, float]:
    """A rotation matrix → quaternion (x, y, z, w), w ≥ 0 (scipy's, as filterpy's EKF already loads it)."""
    x, y, z, w = (float(v) for v in Rotation.from_matrix(np.asarray(r, float)).as_quat())
    return (x, y, z, w) if w >= 0 else (-x, -y, -z, -w)


@functools.lru_cache(maxsize=8)
def camera_mount_quat(tilt_deg: float = 0.0) -> tuple[float, float, float, float]:
    """base_link → camera rotation (x, y, z, w) of a camera tilted `tilt_deg` down ([camera].tilt_deg)."""
    return quat_from_matrix(frames.camera_to_body(tilt_deg))


CAMERA_MOUNT_QUAT = camera_mount_quat(0.0)  # the level mount: (0.5, 0.5, 0.5, 0.5)


def pose_transforms(stamp_ns: int, pose: NavState, camera_tilt_deg: float = 0.0) -> Any:
    """The transform tree of one pose period, as one foxglove.FrameTransforms: world → base_link (a valid
    pose), base_link → camera (the fixed mount, pitched down by `camera_tilt_deg`, the profile's
    `[camera].tilt_deg`) and base_link → bev.

    `bev` (bus/bev_grid.py) sits at the camera with x along the camera's heading and its plane horizontal,
    so from base_link it is the mount's translation and the rotation that undoes the vehicle's roll and
    pitch: a body-fixed frame would tilt the BEV grid in Foxglove whenever the vehicle pitches."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    tf = FrameTransforms()

    def add(parent: str, child: str, xyz: tuple[float, ...], quat: tuple[float, ...]) -> None:
        t = tf.transforms.add(parent_frame_id=parent, child_frame_id=child)
        t.timestamp.FromNanoseconds(stamp_ns)
        t.translation.x, t.translation.y, t.translation.z = xyz
        t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = quat

    q = pose.orientation
    if pose.valid and all(math.isfinite(v) for v in (*pose.position, *q)):
        add("world", "base_link", pose.position, q)
    add("base_link", "camera", CAMERA_MOUNT_XYZ_M, camera_mount_quat(camera_tilt_deg))
    if all(math.isfinite(v) for v in q) and sum(v * v for v in q) > 0.5:
        roll, pitch, _ = frames.euler_from_quat(q)
        x, y, z, w = frames.quat_from_euler(roll, pitch, 0.0)
        add("base_link", "bev", CAMERA_MOUNT_XYZ_M, (-x, -y, -z, w))  # the inverse of roll then pitch
    return tf


def _idle(f: Future[str] | None) -> bool:
    return f is None or f.done()
