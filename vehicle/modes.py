"""ArduSub's flight modes and the HEARTBEAT fields ArduSub sets: the one table, read by the link, the telemetry
decoder and the ArduSub emulator (sim_shim/ardusub).

Names and numbers come from pymavlink: `mavutil.mode_mapping_sub` (what pymavlink's own tools use), plus the
modes it lacks from the dialect's SUB_MODE enum (20 MOTOR_DETECT, 21 SURFTRAK, ArduSub/mode.h; pymavlink
spells the first MOTORDETECT, accepted as an alias). What pymavlink has no table for is ours: what each mode
needs before ArduSub enters it. `requires_position` follows `requires_GPS()` (SURFACE is allowed without a
position, newer mode.h); `requires_rangefinder` is SURFTRAK's, which the emulator refuses (it has no
rangefinder) while the link only needs to know its depth requirement. The base_mode bits are MAV_MODE_FLAG.
"""

from __future__ import annotations

from dataclasses import dataclass

from vehicle import connection as _connection  # noqa: F401  (sets MAVLINK20 before mavutil loads)

# isort: split
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink


@dataclass(frozen=True)
class Mode:
    number: int
    name: str
    requires_position: bool = False
    requires_depth: bool = False
    guided_flag: bool = False  # base_mode GUIDED_ENABLED (8) in this mode
    requires_rangefinder: bool = False


# what pymavlink's mode_mapping_sub lacks (numbers from the dialect's SUB_MODE enum, names as ArduSub's mode.h)
_MISSING = {mavlink.SUB_MODE_MOTORDETECT: "MOTOR_DETECT", mavlink.SUB_MODE_SURFTRAK: "SURFTRAK"}
_NAMES: dict[int, str] = {**mavutil.mode_mapping_sub, **{n: s for n, s in _MISSING.items()
                                                         if n not in mavutil.mode_mapping_sub}}
# what each mode needs (ours): position, depth, base_mode GUIDED_ENABLED, rangefinder
_NEEDS: dict[str, tuple[bool, bool, bool, bool]] = {
    "STABILIZE": (False, False, False, False),
    "ACRO": (False, False, False, False),
    "ALT_HOLD": (False, True, False, False),
    "AUTO": (True, True, True, False),
    "GUIDED": (True, True, True, False),
    "CIRCLE": (True, True, True, False),
    "SURFACE": (False, False, False, False),
    "POSHOLD": (True, True, True, False),
    "MANUAL": (False, False, False, False),
    "MOTOR_DETECT": (False, False, False, False),
    "SURFTRAK": (False, True, False, True),
}

MODES: tuple[Mode, ...] = tuple(Mode(n, s, *_NEEDS.get(s, (False,) * 4)) for n, s in sorted(_NAMES.items()))
BY_NUMBER: dict[int, Mode] = {m.number: m for m in MODES}
BY_NAME: dict[str, Mode] = {m.name: m for m in MODES}
ALIASES = {"DEPTH_HOLD": "ALT_HOLD", "ALTHOLD": "ALT_HOLD", "MOTORDETECT": "MOTOR_DETECT"}
STABILIZE, ACRO, ALT_HOLD, AUTO = (BY_NAME[n].number for n in ("STABILIZE", "ACRO", "ALT_HOLD", "AUTO"))
GUIDED, CIRCLE, SURFACE, POSHOLD = (BY_NAME[n].number for n in ("GUIDED", "CIRCLE", "SURFACE", "POSHOLD"))
MANUAL, MOTOR_DETECT, SURFTRAK = (BY_NAME[n].number for n in ("MANUAL", "MOTOR_DETECT", "SURFTRAK"))

# HEARTBEAT base_mode bits (MAV_MODE_FLAG)
CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
GUIDED_ENABLED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
STABILIZE_ENABLED = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
MANUAL_INPUT_ENABLED = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

MAV_TYPE_SUBMARINE = mavlink.MAV_TYPE_SUBMARINE
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA


class UnknownMode(ValueError):
    pass


def name_of(number: int) -> str:
    m = BY_NUMBER.get(number)
    return m.name if m else f"Mode({number})"


def number_of(name: str) -> int:
    key = name.strip().upper().replace(" ", "_")
    key = ALIASES.get(key, key)
    if key not in BY_NAME:
        raise UnknownMode(f"unknown ArduSub mode {name!r}; known: {', '.join(BY_NAME)}")
    return BY_NAME[key].number


def base_mode(number: int, armed: bool) -> int:
    """base_mode as ArduSub sets it: 81, +8 in position-controlled modes, +128 when armed."""
    bm = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED
    m = BY_NUMBER.get(number)
    if m is not None and m.guided_flag:
        bm |= GUIDED_ENABLED
    if armed:
        bm |= SAFETY_ARMED
    return bm
