"""`python -m vehicle`: bus/node.py's one entry point for the service (`--help` for its flags)."""
from bus.node import run
from vehicle.service import VehicleService

raise SystemExit(run(VehicleService))
