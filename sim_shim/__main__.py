"""`python -m sim_shim`: the simulator service."""

import sys

from sim_shim.service import main

sys.exit(main())
