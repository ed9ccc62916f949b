"""ArduSub's modes as the autopilot sees them (ArduSub/mode.h): number, name, what each needs."""

from __future__ import annotations

# number: (name, needs position, needs depth, base_mode GUIDED_ENABLED, needs rangefinder)
MODES: dict[int, tuple[str, bool, bool, bool, bool]] = {
    0: ("STABILIZE", False, False, False, False),
    1: ("ACRO", False, False, False, False),
    2: ("ALT_HOLD", False, True, False, False),
    3: ("AUTO", True, True, True, False),
    4: ("GUIDED", True, True, True, False),
    7: ("CIRCLE", True, True, True, False),
    9: ("SURFACE", False, False, False, False),
    16: ("POSHOLD", True, True, True, False),
    19: ("MANUAL", False, False, False, False),
    20: ("MOTOR_DETECT", False, False, False, False),
    21: ("SURFTRAK", False, True, False, True),
}
MANUAL, GUIDED, ALT_HOLD, SURFACE, POSHOLD = 19, 4, 2, 9, 16


def base_mode(mode: int, armed: bool) -> int:
    bm = 1 | 16 | 64
    if MODES.get(mode, ("", False, False, False, False))[3]:
        bm |= 8
    return bm | (128 if armed else 0)
