"""Builds the emulator's outgoing telemetry messages from a snapshot of the autopilot (snapshot.py), with
ArduSub's units: depth in SCALED_PRESSURE2 (Bar30, instance 1), VFR_HUD.alt = -depth, LOCAL_POSITION_NED.z =
+depth. `mav` is the emulator's pymavlink encoder."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bus.frames import euler_from_quat
from sim_shim.ardusub.snapshot import Snapshot

NAMED_VALUES = ("CamTilt", "CamPan", "TetherTrn", "Lights1", "Lights2", "PilotGain", "InputHold", "RollPitch")
EKF_ATT, EKF_VEL_H, EKF_VEL_V = mavlink.EKF_ATTITUDE, mavlink.EKF_VELOCITY_HORIZ, mavlink.EKF_VELOCITY_VERT
EKF_POS_REL, EKF_POS_ABS, EKF_POS_V = mavlink.EKF_POS_HORIZ_REL, mavlink.EKF_POS_HORIZ_ABS, mavlink.EKF_POS_VERT_ABS
EKF_CONST_POS = mavlink.EKF_CONST_POS_MODE
EKF_PRED_REL, EKF_PRED_ABS = mavlink.EKF_PRED_POS_HORIZ_REL, mavlink.EKF_PRED_POS_HORIZ_ABS
RANGEFINDER_MIN_M, RANGEFINDER_MAX_M = 0.3, 30.0  # Blue Robotics Ping: 0.3 m to 30 m
DOWNWARD = mavlink.MAV_SENSOR_ROTATION_PITCH_270
GPS_FIX_3D, GPS_NO_FIX = mavlink.GPS_FIX_TYPE_3D_FIX, mavlink.GPS_FIX_TYPE_NO_GPS


def build(mav: Any, snap: Snapshot, name: str) -> list[Any]:
    st = snap.model
    t_ms = snap.time_boot_ms
    roll, pitch, yaw = euler_from_quat(st.orientation)
    depth = snap.depth_m
    n, e, d = st.position_ned
    vn, ve, vd = st.velocity_ned
    pos_ok = snap.position_ok
    if name == "ATTITUDE":
        p, q, r = st.body_rates
        return [mav.attitude_encode(t_ms, roll, pitch, yaw, p, q, r)]
    if name == "AHRS2":
        return [mav.ahrs2_encode(roll, pitch, yaw, -depth, 0, 0)]
    if name == "VFR_HUD":
        hdg = int(math.degrees(yaw) % 360)
        return [mav.vfr_hud_encode(0.0, math.hypot(vn, ve), hdg, int(snap.throttle_pct), -depth, -vd)]
    if name == "SCALED_PRESSURE":
        return [mav.scaled_pressure_encode(t_ms, 1008.0, 0.0, 3000, 0)]
    if name == "SCALED_PRESSURE2":
        if not snap.depth_sensor_ok:
            return []
        pa = snap.param("BARO2_GND_PRESS") + 9800.0 * snap.param("BARO_SPEC_GRAV") * depth
        return [mav.scaled_pressure2_encode(t_ms, pa / 100.0, 0.0, int(snap.water_temp_c * 100), 0)]
    if name == "LOCAL_POSITION_NED":
        x, y, vx, vy = (n, e, vn, ve) if pos_ok else (0.0, 0.0, 0.0, 0.0)
        return [mav.local_position_ned_encode(t_ms, x, y, depth, vx, vy, vd)]
    if name == "GLOBAL_POSITION_INT":
        lat, lon = snap.latlon() if pos_ok else (0, 0)
        return [
            mav.global_position_int_encode(
                t_ms,
                lat,
                lon,
                int(-depth * 1000),
                int(-depth * 1000),
                int(vn * 100),
                int(ve * 100),
                int(vd * 100),
                int(math.degrees(yaw) % 360 * 100),
            )
        ]
    if name == "EKF_STATUS_REPORT":
        flags = EKF_ATT | EKF_VEL_V | EKF_POS_V
        flags |= (
            (EKF_VEL_H | EKF_POS_REL | EKF_POS_ABS | EKF_PRED_REL | EKF_PRED_ABS) if pos_ok else EKF_CONST_POS
        )
        return [mav.ekf_status_report_encode(flags, 0.05, 0.05 if pos_ok else 1.0, 0.02, 0.03, 0.0, 0.0)]
    if name == "SYS_STATUS":
        ext = 0  # a leak shows through STATUSTEXT; the extended sensor bits are unused by 4.1
        return [
            mav.sys_status_encode(
                0x1, 0x1, 0x1, 200, int(snap.battery_v * 1000), 420, -1, 0, 0, 0, 0, 0, 0, ext, ext, ext
            )
        ]
    if name == "BATTERY_STATUS":
        cells = [int(snap.battery_v * 1000)] + [65535] * 9
        return [mav.battery_status_encode(0, 0, 0, 32767, cells, 420, -1, -1, -1, 0, 0, [0, 0, 0, 0], 0, 0)]
    if name == "SYSTEM_TIME":
        return [mav.system_time_encode(snap.now_ns // 1000, t_ms)]
    if name == "POWER_STATUS":
        return [mav.power_status_encode(5000, 0, 3)]
    if name == "MEMINFO":
        return [mav.meminfo_encode(0, 65535, 200000)]
    if name == "MISSION_CURRENT":
        return [mav.mission_current_encode(0, 0, 0, 0)]
    if name == "GPS_RAW_INT":
        lat, lon = snap.latlon() if pos_ok else (0, 0)
        return [
            mav.gps_raw_int_encode(
                snap.now_ns // 1000, GPS_FIX_3D if pos_ok else GPS_NO_FIX, lat, lon, 0, 65535, 65535,
                0, 0, 0, 0, 0, 0, 0, 0, 0,
            )
        ]
    if name == "NAV_CONTROLLER_OUTPUT":
        return [mav.nav_controller_output_encode(0.0, 0.0, 0, 0, 0, 0.0, 0.0, 0.0)]
    if name == "NAMED_VALUE_FLOAT":
        vals = {"PilotGain": snap.param("JS_GAIN_DEFAULT")}
        return [
            mav.named_value_float_encode(t_ms, nm.encode(), float(vals.get(nm, 0.0))) for nm in NAMED_VALUES
        ]
    if name == "RAW_IMU":
        return [mav.raw_imu_encode(snap.now_ns // 1000, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0)]
    if name == "SERVO_OUTPUT_RAW":
        pwm = [int(1500 + 400 * c) for c in snap.command6] + [1500, 1500]
        return [mav.servo_output_raw_encode(snap.now_ns // 1000 % 2**32, 0, *pwm, *([0] * 8))]
    if name == "RC_CHANNELS":
        return [mav.rc_channels_encode(t_ms, 16, *([1500] * 18), 255)]
    if name == "AHRS":
        return [mav.ahrs_encode(0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.01)]
    if name == "DISTANCE_SENSOR":
        # A downward rangefinder (Ping sonar, or a DVL's altitude through BlueOS), as ArduSub re-emits it:
        # centimetres, orientation 25 (PITCH_270). Only where the vehicle model knows the seabed.
        a = snap.altitude_m
        if a is None or not math.isfinite(a):
            return []
        cm = int(round(min(max(a, RANGEFINDER_MIN_M), RANGEFINDER_MAX_M) * 100))
        return [mav.distance_sensor_encode(t_ms, int(RANGEFINDER_MIN_M * 100), int(RANGEFINDER_MAX_M * 100), cm,
                                           1, 1, DOWNWARD, 255)]
    if name == "VIBRATION":
        return [mav.vibration_encode(snap.now_ns // 1000, 0.01, 0.01, 0.01, 0, 0, 0)]
    return []
