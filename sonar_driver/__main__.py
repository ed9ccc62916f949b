"""`python -m sonar_driver`: bus/node.py's one entry point for the service (`--help` for its flags)."""
from bus.node import run
from sonar_driver.service import SonarDriver

raise SystemExit(run(SonarDriver))
