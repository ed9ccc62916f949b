"""The emulator's parameter table: names and defaults of ArduSub 4.1/4.5 that the emulator reads or
that clients commonly ask for (values from the reference log where it has them)."""

from __future__ import annotations

DEFAULTS: dict[str, float] = {
    "SYSID_THISMAV": 1,
    "SYSID_MYGCS": 255,  # MAV_GCS_SYSID after the 2025 rename
    "FS_GCS_ENABLE": 2,  # 1 warn, 2 disarm, 3 ALT_HOLD, 4 SURFACE
    "FS_GCS_TIMEOUT": 5.0,
    "FS_PILOT_INPUT": 2,  # 0 off, 1 warn, 2 disarm
    "FS_PILOT_TIMEOUT": 3.0,
    "FS_LEAK_ENABLE": 1,
    "FS_EKF_ACTION": 0,
    "FS_EKF_THRESH": 0.8,
    "BARO_PRIMARY": 1,
    "BARO_SPEC_GRAV": 1.0,
    "BARO1_GND_PRESS": 100800.0,
    "BARO2_GND_PRESS": 101480.0,
    "JS_GAIN_DEFAULT": 0.5,
    "JS_THR_GAIN": 1.0,
    "SURFACE_DEPTH": -10.0,
    "RC_OVERRIDE_TIME": 3.0,
    "SERIAL0_PROTOCOL": 2,
    "SR0_RAW_SENS": 2,
    "SR0_EXT_STAT": 2,
    "SR0_RC_CHAN": 2,
    "SR0_POSITION": 3,
    "SR0_EXTRA1": 10,
    "SR0_EXTRA2": 10,
    "SR0_EXTRA3": 3,
    "SR0_PARAMS": 0,
    "EK3_SRC1_POSXY": 6,
    "EK3_SRC1_VELXY": 6,
    "EK3_SRC1_POSZ": 1,
    "VISO_TYPE": 1,
    "WPNAV_SPEED": 50.0,  # cm/s
    "WPNAV_SPEED_UP": 50.0,
    "WPNAV_SPEED_DN": 50.0,
    "FRAME_CONFIG": 2,
}

MAV_PARAM_TYPE_REAL32 = 9
