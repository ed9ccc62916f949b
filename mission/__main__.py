"""`python -m mission`: bus/node.py's one entry point for the service (`--help` for its flags)."""
from bus.node import run
from mission.service import MissionService

raise SystemExit(run(MissionService))
