"""The ArduSub emulator: autopilot 1/1 over real MAVLink endpoints, moving a `VehicleModel`.

Embeddable: construct `ArduSubEmulator(connections, model)` and call `step(now_ns)` from your own loop
(the caller owns the clock; simulated time works). `sim_shim.ardusub.runner` runs it in real time.
Behaviour follows ArduSub 4.1/4.5 as in docs/protocols/ardusub-mavlink.md §14: heartbeat fields,
mode requirements and refusals, COMMAND_ACK semantics (SET_MODE acked as 11), GUIDED targets with
ArduSub's frame and type-mask rules, GCS-sysid gating, GCS and pilot-input failsafes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402,I001

from sim_shim.ardusub import modes as M
from sim_shim.ardusub import params as P
from sim_shim.ardusub import telemetry
from sim_shim.ardusub.controllers import Controller, GuidedTarget
from sim_shim.ardusub.endpoint import Endpoint
from sim_shim.ardusub.faults import FaultConfig, FaultInjector
from sim_shim.ardusub.snapshot import ORIGIN_LAT, ORIGIN_LON, Snapshot
from sim_shim.ardusub.streams import GROUP_OF, Streams
from sim_shim.vehicle_model import Command6, KinematicModel, VehicleModel
from vehicle import connection as _connection  # noqa: F401  (sets MAVLINK20 before pymavlink loads)
from vehicle import signing as _signing
from vehicle.link import IGNORE_ACC, IGNORE_POS, IGNORE_VEL, IGNORE_YAW, IGNORE_YAW_RATE

ACCEPTED, TEMP_REJECTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED, UNSUPPORTED, FAILED = mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED
CMD_ARM, CMD_SET_MODE = mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE
CMD_INTERVAL, CMD_REQUEST_MSG = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE
SET_MODE_MSG_ID = mavlink.MAVLINK_MSG_ID_SET_MODE  # ArduSub acks the SET_MODE message with its id
AUTOPILOT_VERSION_ID = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force (no enum)
SEV_CRITICAL, SEV_WARNING = mavlink.MAV_SEVERITY_CRITICAL, mavlink.MAV_SEVERITY_WARNING
SEV_INFO = mavlink.MAV_SEVERITY_INFO
# the frames ArduSub takes a GUIDED target in; the body ones rotate by yaw, the offset ones add the position
FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
GUIDED_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                 mavlink.MAV_FRAME_BODY_OFFSET_NED, mavlink.MAV_FRAME_BODY_FRD)
BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED, mavlink.MAV_FRAME_BODY_FRD)


@dataclass
class EmulatorConfig:
    position_source: bool = True  # a DVL/UGPS-like source makes position_ok() true (GUIDED allowed)
    pilot_failsafe: bool = True  # False mimics SITL, where the pilot-input failsafe is compiled out
    depth_sensor: bool = True
    start_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw: float = 0.0
    water_temp_c: float = 12.5
    battery_v: float = 16.2
    params: dict[str, float] = field(default_factory=dict)
    faults: FaultConfig = field(default_factory=FaultConfig)
    # MAVLink 2 signing (vehicle/signing.py): with a 32-byte key everything sent is signed; with
    # signing_require unsigned input is refused except RADIO_STATUS/RADIO, as ArduPilot once signing is set up
    # (on channels other than 0: ArduPilot accepts anything unsigned on channel 0, docs/vehicle.md)
    signing_key: bytes | None = None
    signing_require: bool = False
    signing_link_id: int = 0


class ArduSubEmulator:
    def __init__(
        self, connections: list[str], model: VehicleModel | None = None, config: EmulatorConfig | None = None
    ):
        self.cfg = config or EmulatorConfig()
        self.model: VehicleModel = model if model is not None else KinematicModel()
        self.model.reset(self.cfg.start_position, self.cfg.start_yaw)
        self.params: dict[str, float] = {**P.DEFAULTS, **self.cfg.params}
        self.faults = FaultInjector(self.cfg.faults)
        if self.cfg.signing_require and self.cfg.signing_key is None:
            raise ValueError("signing: requiring signed input needs a signing key")
        self.endpoints = [Endpoint(c, self.faults) for c in connections]
        self.mav = mavlink.MAVLink(self, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.set_signing(self.cfg.signing_key, self.cfg.signing_require)
        ids = {cls.msgname: mid for mid, cls in mavlink.mavlink_map.items()}
        self.streams = Streams(self.params, ids)
        self.ctrl = Controller()
        self.boot_ns: int | None = None
        self.now_ns = 0
        self._last_ns: int | None = None
        self.armed = False
        self.mode = M.MANUAL
        self.depth_sensor_ok = self.cfg.depth_sensor
        self.leak = False
        self.ever_armed = False
        self.gcs_seen = False
        self.last_gcs_s = -1e9
        self.last_pilot_s = -1e9
        self.pilot = (0.0, 0.0, 0.0, 0.0)  # forward, lateral, vertical(down+), yaw; normalised
        self.fs_pilot = False
        self.fs_gcs = False
        self._gcs_text_s = -1e9
        self.command6: Command6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.next_hb_s = 0.0
        self.statustexts: list[str] = []  # everything sent, for tests and logs
        self.rx_counts: dict[str, int] = {}
        self._sending_ack = False

    # --- the file interface pymavlink's MAVLink.send() writes to ---------------------------------
    def write(self, buf: bytes) -> None:
        t = self.t_s
        for ep in self.endpoints:
            ep.send(t, bytes(buf), is_ack=self._sending_ack)

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    # --- time ----------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return 0.0 if self.boot_ns is None else (self.now_ns - self.boot_ns) / 1e9

    @property
    def time_boot_ms(self) -> int:
        return int(self.t_s * 1000) % 2**32

    def param(self, name: str) -> float:
        return float(self.params.get(name, 0.0))

    # --- what telemetry and the controllers read -----------------------------------------------
    def position_ok(self) -> bool:
        return self.cfg.position_source

    def snapshot(self, altitude: bool = False) -> Snapshot:
        """The autopilot now, for the telemetry builders and the mode controllers. `altitude`: also read the
        downward rangefinder (a seabed query in the simulator), which only DISTANCE_SENSOR needs."""
        alt = getattr(self.model, "altitude", None) if altitude else None
        return Snapshot(
            now_ns=self.now_ns,
            t_s=self.t_s,
            time_boot_ms=self.time_boot_ms,
            model=self.model.state(),
            mode=self.mode,
            armed=self.armed,
            pilot=self.pilot,
            command6=self.command6,
            position_ok=self.position_ok(),
            depth_sensor_ok=self.depth_sensor_ok,
            params=dict(self.params),
            water_temp_c=self.cfg.water_temp_c,
            battery_v=self.cfg.battery_v,
            altitude_m=alt() if alt is not None else None,
        )

    @property
    def mode_name(self) -> str:
        return M.name_of(self.mode)

    def system_status(self) -> int:
        if self.fs_pilot or self.fs_gcs or self.leak:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    # --- the loop --------------------------------------------------------------------------------
    def step(self, now_ns: int) -> None:
        """Handle input, run failsafes and the mode controller, move the model, send due telemetry."""
        if self.boot_ns is None:
            self.boot_ns = now_ns
        self.now_ns = now_ns
        t = self.t_s
        _signing.advance(self.mav)
        for ep in self.endpoints:
            ep.flush_delayed(t)
            for msg in ep.receive(t):
                self.handle(msg)
        dt = 0.0 if self._last_ns is None else (now_ns - self._last_ns) / 1e9
        self._last_ns = now_ns
        self._failsafes(t)
        self.ctrl.expire(t)
        self.command6 = self.ctrl.command(self.snapshot()) if self.armed else (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if dt > 0:
            self.model.step(min(dt, 0.2), self.command6)
        if t >= self.next_hb_s:
            self.next_hb_s = t + 1.0
            self.send(
                self.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_SUBMARINE,
                    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    M.base_mode(self.mode, self.armed),
                    self.mode,
                    self.system_status(),
                    3,  # mavlink_version
                )
            )
        due = self.streams.due(t)
        if due:
            snap = self.snapshot(altitude="DISTANCE_SENSOR" in due)
            for name in due:
                for m in telemetry.build(self.mav, snap, name):
                    self.send(m)

    def set_signing(self, key: bytes | None, require: bool) -> None:
        """Sign what we send with `key` and check what arrives (None: unsigned, everything accepted)."""
        self.signing_key, self.signing_require = key, require and key is not None
        streams: dict[tuple[int, int, int], int] = {}  # shared, as ArduPilot's: no replay from one port to another
        for ep in self.endpoints:
            ep.set_signing(key, self.signing_require, self.cfg.signing_link_id)
            ep.conn.mav.signing.stream_timestamps = streams
        if key is None:
            self.mav.signing.secret_key, self.mav.signing.sign_outgoing = None, False
        else:
            _signing.setup_encoder(self.mav, key, self.cfg.signing_link_id)

    @property
    def signature_rejected(self) -> int:
        """Unsigned or badly signed messages refused on every endpoint (signing_require)."""
        return sum(ep.signature_rejected for ep in self.endpoints)

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()

    # --- failsafes -------------------------------------------------------------------------------
    def _failsafes(self, t: float) -> None:
        self._pilot_failsafe(t)
        self._gcs_failsafe(t)

    def _pilot_failsafe(self, t: float) -> None:
        if not self.cfg.pilot_failsafe or self.param("FS_PILOT_INPUT") <= 0 or self.fs_pilot:
            return
        if t - self.last_pilot_s <= self.param("FS_PILOT_TIMEOUT"):
            return
        self.fs_pilot = True  # latched: acts once per loss
        self.pilot = (0.0, 0.0, 0.0, 0.0)
        if self.last_pilot_s > -1e8:  # not the boot state: a real loss
            self.text(SEV_CRITICAL, "Lost manual control")
            if self.param("FS_PILOT_INPUT") == 2 and self.armed:
                self.disarm("pilot input failsafe")

    def _gcs_failsafe(self, t: float) -> None:
        if self.param("FS_GCS_ENABLE") <= 0 or not self.gcs_seen or not self.armed:
            return
        if t - self.last_gcs_s <= self.param("FS_GCS_TIMEOUT"):
            return
        if t - self._gcs_text_s >= 30.0:
            self._gcs_text_s = t
            self.text(SEV_CRITICAL, f"MYGCS: {int(self.param('SYSID_MYGCS'))}, heartbeat lost")
        if self.fs_gcs:
            return
        self.fs_gcs = True
        action = int(self.param("FS_GCS_ENABLE"))
        if (
            action == 2
            or (action == 3 and not self.set_mode(M.ALT_HOLD)[0])
            or (action == 4 and not self.set_mode(M.SURFACE)[0])
        ):
            self.disarm("GCS failsafe")

    def text(self, severity: int, s: str) -> None:
        self.statustexts.append(s)
        self.send(self.mav.statustext_encode(severity, s.encode()[:50], 0, 0))

    # --- arming and modes ------------------------------------------------------------------------
    def arm(self) -> None:
        if not self.armed:
            self.armed = True
            if not self.ever_armed and self.position_ok():
                self.send(self.mav.gps_global_origin_encode(ORIGIN_LAT, ORIGIN_LON, 0, self.now_ns // 1000))
                self.send(
                    self.mav.home_position_encode(
                        ORIGIN_LAT, ORIGIN_LON, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, self.now_ns // 1000
                    )
                )
            self.ever_armed = True
            self.ctrl.on_mode(self.snapshot(), self.mode)

    def disarm(self, reason: str = "") -> None:
        if self.armed:
            self.armed = False
            if reason:
                self.text(SEV_WARNING, f"Disarmed: {reason}")

    def set_mode(self, mode: int) -> tuple[bool, str]:
        m = M.BY_NUMBER.get(mode)
        if m is None:
            return False, f"Flight mode change failed Mode({mode})"
        if m.requires_position and not self.position_ok():
            return False, f"Mode change failed: {m.name} requires position"
        if m.requires_depth and not self.depth_sensor_ok:
            return False, f"Mode change failed: {m.name} need alt estimate"
        if m.requires_rangefinder:
            return False, f"Flight mode change failed {m.name}"  # no rangefinder on the emulator
        self.mode = mode
        self.ctrl.on_mode(self.snapshot(), mode)
        return True, ""

    # --- incoming ------------------------------------------------------------------------------
    def _ack(self, msg: Any, command: int, result: int) -> None:
        self._sending_ack = True
        try:
            self.send(
                self.mav.command_ack_encode(
                    command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )
        finally:
            self._sending_ack = False

    def _for_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, 1) and tc in (0, 1)

    def _is_gcs(self, msg: Any) -> bool:
        return bool(msg.get_srcSystem() == int(self.param("SYSID_MYGCS")))

    # messages addressed to a target: anything for another system or component is not ours
    _TARGETED = frozenset(
        {
            "COMMAND_LONG",
            "COMMAND_INT",
            "SET_POSITION_TARGET_LOCAL_NED",
            "REQUEST_DATA_STREAM",
            "PARAM_REQUEST_LIST",
            "PARAM_REQUEST_READ",
            "PARAM_SET",
            "RC_CHANNELS_OVERRIDE",
        }
    )

    def handle(self, msg: Any) -> None:
        typ = msg.get_type()
        self.rx_counts[typ] = self.rx_counts.get(typ, 0) + 1
        if typ in self._TARGETED and not self._for_me(msg):
            return
        fn = getattr(self, f"_on_{typ.lower()}", None)
        if fn is not None:
            fn(msg, self.t_s)

    def _on_heartbeat(self, msg: Any, t: float) -> None:
        if self._is_gcs(msg):
            self.gcs_seen, self.last_gcs_s = True, t
            self.fs_gcs = False

    def _on_manual_control(self, msg: Any, t: float) -> None:
        if not (self._is_gcs(msg) and msg.target == 1):
            return  # dropped silently, as ArduSub does
        g = self.param("JS_GAIN_DEFAULT")
        # z is 0..1000 with 500 neutral (ArduSub departs from the spec); vertical is down-positive
        self.pilot = (msg.x / 1000.0 * g, msg.y / 1000.0 * g, -(msg.z - 500) / 500.0 * g, msg.r / 1000.0 * g)
        self.last_pilot_s = self.last_gcs_s = t
        self.gcs_seen, self.fs_pilot, self.fs_gcs = True, False, False

    def _on_rc_channels_override(self, msg: Any, t: float) -> None:
        if not self._is_gcs(msg):
            return

        def ch(v: int, old: float) -> float:  # 65535: unchanged, 0: release
            return old if v in (0, 65535) else max(-1.0, min(1.0, (v - 1500) / 400.0))

        f, lat, th, yaw = self.pilot
        self.pilot = (
            ch(msg.chan5_raw, f),
            ch(msg.chan6_raw, lat),
            -ch(msg.chan3_raw, -th),
            ch(msg.chan4_raw, yaw),
        )
        self.last_pilot_s = t
        self.fs_pilot = False

    def _on_command_long(self, msg: Any, t: float) -> None:
        self._command(msg)

    _on_command_int = _on_command_long

    def _on_set_mode(self, msg: Any, t: float) -> None:
        if msg.target_system != 1:
            return
        if not msg.base_mode & M.CUSTOM_MODE_ENABLED:
            self._ack(msg, SET_MODE_MSG_ID, UNSUPPORTED)
            return
        ok, why = self.set_mode(int(msg.custom_mode))
        if not ok:
            self.text(SEV_WARNING, why)
        self._ack(msg, SET_MODE_MSG_ID, ACCEPTED if ok else FAILED)  # ArduSub acks SET_MODE with the message id

    def _on_set_position_target_local_ned(self, msg: Any, t: float) -> None:
        self._position_target(msg, t)

    def _on_setup_signing(self, msg: Any, t: float) -> None:
        """What MAVProxy's `signing setup` and QGC send: store the key and sign from now on, refusing unsigned
        input; an all-zero key with timestamp 0 turns signing off (ArduPilot's handle_setup_signing; it
        keeps the key across reboots, the emulator only while it runs)."""
        if msg.target_system != 1:
            return
        key = bytes(msg.secret_key)
        if not any(key) and msg.initial_timestamp == 0:
            self.set_signing(None, False)
            return
        self.set_signing(key, True)
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, int(msg.initial_timestamp))

    def _on_request_data_stream(self, msg: Any, t: float) -> None:
        self.streams.request_stream(msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop))

    def _on_param_request_list(self, msg: Any, t: float) -> None:
        self.text(SEV_INFO, "ArduSub V4.1.1 (aquabev emulator)")
        self.text(SEV_INFO, "Frame: VECTORED_6DOF")
        for i, (k, v) in enumerate(self.params.items()):
            self._param_value(k, v, i)

    def _on_param_request_read(self, msg: Any, t: float) -> None:
        names = list(self.params)
        name = names[msg.param_index] if 0 <= msg.param_index < len(names) else _param_id(msg)
        if name in self.params:
            self._param_value(name, self.params[name], names.index(name))

    def _on_param_set(self, msg: Any, t: float) -> None:
        name = _param_id(msg)
        if not math.isfinite(float(msg.param_value)):
            return  # ArduPilot ignores a NaN or infinite PARAM_SET
        if name in self.params:
            self.params[name] = float(msg.param_value)
            self._param_value(name, self.params[name], list(self.params).index(name))

    def _param_value(self, name: str, value: float, index: int) -> None:
        self.send(
            self.mav.param_value_encode(
                name.encode(), float(value), P.MAV_PARAM_TYPE_REAL32, len(self.params), index
            )
        )

    def _command(self, msg: Any) -> None:
        cmd = int(msg.command)
        p1, p2 = float(msg.param1), float(msg.param2)
        if cmd == CMD_ARM:
            if p1 == 1.0:
                self.arm()
            elif p1 == 0.0:
                self.disarm()
            else:
                self._ack(msg, cmd, DENIED)
                return
            self._ack(msg, cmd, ACCEPTED)
        elif cmd in (CMD_SET_MODE, CMD_INTERVAL, CMD_REQUEST_MSG) and not _integral_args(cmd, p1, p2):
            # int(nan) would end the emulator; ArduSub answers an argument it cannot use with DENIED
            self._ack(msg, cmd, DENIED)
        elif cmd == CMD_SET_MODE:
            if not int(p1) & M.CUSTOM_MODE_ENABLED:
                self._ack(msg, cmd, UNSUPPORTED)
                return
            ok, why = self.set_mode(int(p2))
            if not ok:
                self.text(SEV_WARNING, why)
            self._ack(msg, cmd, ACCEPTED if ok else FAILED)
        elif cmd == CMD_INTERVAL:
            ok = self.streams.set_interval(int(p1), p2)
            self._ack(msg, cmd, ACCEPTED if ok else FAILED)
        elif cmd == CMD_REQUEST_MSG:
            if int(p1) == AUTOPILOT_VERSION_ID:
                self._ack(msg, cmd, ACCEPTED)
                self.send(
                    self.mav.autopilot_version_encode(
                        31207 | 8192,
                        0x04010180,
                        0,
                        0,
                        0,
                        b"aquabev\x00",
                        b"\x00" * 8,
                        b"\x00" * 8,
                        0,
                        0,
                        1,
                        b"\x00" * 18,
                    )
                )
            elif int(p1) == 0 or (
                int(p1) in self.streams.names and self.streams.names[int(p1)] in telemetry_names()
            ):
                self._ack(msg, cmd, ACCEPTED)
                name = self.streams.names.get(int(p1), "HEARTBEAT")
                for m in telemetry.build(self.mav, self.snapshot(altitude=name == "DISTANCE_SENSOR"), name):
                    self.send(m)
            else:
                self._ack(msg, cmd, FAILED)
        else:
            self._ack(msg, cmd, UNSUPPORTED)

    def _position_target(self, msg: Any, t: float) -> None:
        if self.mode != M.GUIDED:
            return  # ArduSub drops these outside GUIDED, with no ACK and no text
        mask = int(msg.type_mask)
        use_pos, use_vel, use_acc = not mask & IGNORE_POS, not mask & IGNORE_VEL, not mask & IGNORE_ACC
        if use_acc or not (use_pos or use_vel):
            return  # only pos, vel, or pos+vel with acceleration ignored are accepted
        frame = int(msg.coordinate_frame)
        if frame not in GUIDED_FRAMES:
            return
        st = self.model.state()
        yaw_now = telemetry.euler_from_quat(st.orientation)[2]
        pos = (float(msg.x), float(msg.y), float(msg.z))
        vel = (float(msg.vx), float(msg.vy), float(msg.vz))
        if frame in BODY_FRAMES:  # body frames rotate x/y (and velocity) by yaw only
            c, s = math.cos(yaw_now), math.sin(yaw_now)
            pos = (c * pos[0] - s * pos[1], s * pos[0] + c * pos[1], pos[2])
            vel = (c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2])
        if frame != FRAME_LOCAL_NED:
            n, e, d = st.position_ned
            pos = (n + pos[0], e + pos[1], d + pos[2])
        offset_yaw = yaw_now if frame == mavlink.MAV_FRAME_BODY_OFFSET_NED else 0.0
        yaw = None if mask & IGNORE_YAW else float(msg.yaw) + offset_yaw
        yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
        used = [*(pos if use_pos else ()), *(vel if use_vel else ()), *(v for v in (yaw, yaw_rate) if v is not None)]
        if not all(math.isfinite(v) for v in used):
            return  # a NaN target would take the vehicle model with it; dropped like any invalid target
        self.ctrl.guided = GuidedTarget(pos if use_pos else None, vel if use_vel else None, yaw, yaw_rate, t)


# The integer arguments of the commands that take them (MAVLink sends every parameter as a float):
# SET_MODE base and custom mode, SET_MESSAGE_INTERVAL message id and interval (µs; -1 disables),
# REQUEST_MESSAGE message id. Each must be finite and inside its integer range.
_INT_ARGS: dict[int, tuple[tuple[float, float], ...]] = {
    CMD_SET_MODE: ((0, 255), (0, 2**32 - 1)),
    CMD_INTERVAL: ((0, 2**24 - 1), (-1, 2**31 - 1)),
    CMD_REQUEST_MSG: ((0, 2**24 - 1),),
}


def _integral_args(cmd: int, *params: float) -> bool:
    return all(math.isfinite(v) and lo <= v <= hi for v, (lo, hi) in zip(params, _INT_ARGS[cmd], strict=False))


def _param_id(msg: Any) -> str:
    pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
    return str(pid).rstrip("\x00")


def telemetry_names() -> set[str]:
    return set(GROUP_OF)
