"""The front ends (what produces the BEV fields) that a dry run, the in-process loop and the navigation bench fly.

Names only, so that registering the CLI's commands (`aquabev --help`, every `aquabev` call) does not import
what runs them.
"""

from __future__ import annotations

FRONTENDS = ("aquabev-nav", "aquabev", "depth", "oracle", "truth")  # `aquabev dry-run --frontend`
# the navigation table's rows, in order: "truth" (the simulator's geometry labels as perception/bev) is the upper
# bound the others are read against; also `aquabev sim loop --frontend`'s choices
TABLE_ORDER = ("truth", "aquabev-nav", "aquabev", "oracle", "depth")
