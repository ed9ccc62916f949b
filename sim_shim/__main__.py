"""`python -m sim_shim`: bus/node.py's one entry point for the service (`--help` for its flags)."""
from bus.node import run
from sim_shim.service import SimService

raise SystemExit(run(SimService))
