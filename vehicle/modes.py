"""ArduSub's flight-mode table (custom_mode numbers, ArduSub/mode.h), our own: pymavlink's lacks 20 and 21.

Also the HEARTBEAT base_mode bits ArduSub sets. `requires_position` follows `requires_GPS()`; SURFACE is
allowed without a position (newer mode.h).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Mode:
    number: int
    name: str
    requires_position: bool = False
    requires_depth: bool = False
    guided_flag: bool = False  # base_mode GUIDED_ENABLED (8) in this mode


MODES: tuple[Mode, ...] = (
    Mode(0, "STABILIZE"),
    Mode(1, "ACRO"),
    Mode(2, "ALT_HOLD", requires_depth=True),
    Mode(3, "AUTO", requires_position=True, requires_depth=True, guided_flag=True),
    Mode(4, "GUIDED", requires_position=True, requires_depth=True, guided_flag=True),
    Mode(7, "CIRCLE", requires_position=True, requires_depth=True, guided_flag=True),
    Mode(9, "SURFACE"),
    Mode(16, "POSHOLD", requires_position=True, requires_depth=True, guided_flag=True),
    Mode(19, "MANUAL"),
    Mode(20, "MOTOR_DETECT"),
    Mode(21, "SURFTRAK", requires_depth=True),
)
BY_NUMBER: dict[int, Mode] = {m.number: m for m in MODES}
BY_NAME: dict[str, Mode] = {m.name: m for m in MODES}
ALIASES = {"DEPTH_HOLD": "ALT_HOLD", "ALTHOLD": "ALT_HOLD", "MOTORDETECT": "MOTOR_DETECT"}

# HEARTBEAT base_mode bits (MAV_MODE_FLAG)
CUSTOM_MODE_ENABLED = 1
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128

MAV_TYPE_SUBMARINE = 12
MAV_AUTOPILOT_ARDUPILOTMEGA = 3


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
