"""Simulated worlds: procedural reefs (`TOPOLOGY-SEED`, topologies L S O K E) and the trial pool (`pool`).

`make_world(world_id)` is deterministic: the same id always gives the same world.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # not at run time: the model imports numpy, and the CLI reads STANDARD_WORLDS and parse_world_id
    from sim_shim.worlds.model import World

TOPOLOGIES = ("L", "S", "O", "K", "E")  # the reef shapes (sim_shim/worlds/topology.py draws them)
# the ten reefs that stand for the paper's ten environments: two seeds of each topology (the dataset's default)
STANDARD_WORLDS = [f"{t}-{s}" for t in "LSOKE" for s in (1, 2)]

_ID_RE = re.compile(r"^(?P<topo>[A-Za-z]+)(?:-(?P<seed>\d{1,9}))?$")


class WorldIdError(ValueError):
    pass


def parse_world_id(world_id: str) -> tuple[str, int]:
    m = _ID_RE.match(world_id.strip())
    if m is None:
        raise WorldIdError(f"bad world id {world_id!r}: expected TOPOLOGY-SEED (e.g. L-3) with TOPOLOGY in "
                           f"{', '.join(TOPOLOGIES)}, or pool")
    topo, seed = m.group("topo"), m.group("seed")
    if topo == "pool":
        return "pool", int(seed or 0)
    if topo not in TOPOLOGIES or seed is None:
        raise WorldIdError(f"bad world id {world_id!r}: expected TOPOLOGY-SEED (e.g. L-3) with TOPOLOGY in "
                           f"{', '.join(TOPOLOGIES)}, or pool")
    return topo, int(seed)


def make_world(world_id: str) -> World:
    topo, seed = parse_world_id(world_id)
    if topo == "pool":
        # not at the top: pool and reef import sim_shim.worlds.model (a cycle through this package)
        from sim_shim.worlds.pool import make_pool

        return make_pool(seed)
    from sim_shim.worlds.reef import make_reef

    return make_reef(topo, seed)


__all__ = ["STANDARD_WORLDS", "WorldIdError", "make_world", "parse_world_id"]
