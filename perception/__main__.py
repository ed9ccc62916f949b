"""`python -m perception`: bus/node.py's one entry point for the service (`--help` for its flags)."""
from bus.node import run
from perception.service import PerceptionService

raise SystemExit(run(PerceptionService))
