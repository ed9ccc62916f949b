"""The vehicle component: MAVLink link to ArduSub, telemetry, pose EKF, safety authority."""
