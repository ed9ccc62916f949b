"""The MAVLink messages of ArduSub's dialect (ardupilotmega, MAVLink 2) by name: a module of its own so that
checking a profile's `[vehicle].message_rates_hz` (vehicle/config.py) reads them without the telemetry decoder
(numpy, mavutil): every process of the stack loads the profile."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as _mav

MESSAGE_IDS: dict[str, int] = {cls.msgname: mid for mid, cls in _mav.mavlink_map.items()}
