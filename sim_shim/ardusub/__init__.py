"""ArduSub emulator: autopilot 1/1 over real MAVLink (pymavlink endpoints), moving a VehicleModel.

Embed: `ArduSubEmulator(["udpin:127.0.0.1:14550"], model).step(now_ns)`; standalone: `aquabev sim ardusub`.
"""
