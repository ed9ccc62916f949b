"""`python -m sim_shim.ardusub`: the standalone ArduSub emulator (same as `aquabev sim ardusub`)."""

import sys

from sim_shim.ardusub.cli import main

sys.exit(main())
