"""ArduSub's modes as the autopilot sees them: the vehicle's own table (vehicle/modes.py, pymavlink's names and
numbers plus what each mode needs), so the emulator and the link cannot disagree on a mode."""

from __future__ import annotations

from vehicle.modes import (
    ACRO,
    ALT_HOLD,
    AUTO,
    BY_NUMBER,
    CIRCLE,
    CUSTOM_MODE_ENABLED,
    GUIDED,
    MANUAL,
    MODES,
    POSHOLD,
    STABILIZE,
    SURFACE,
    SURFTRAK,
    Mode,
    base_mode,
    name_of,
)

__all__ = [
    "ACRO", "ALT_HOLD", "AUTO", "BY_NUMBER", "CIRCLE", "CUSTOM_MODE_ENABLED", "GUIDED", "MANUAL", "MODES", "POSHOLD",
    "STABILIZE", "SURFACE", "SURFTRAK", "Mode", "base_mode", "name_of",
]
