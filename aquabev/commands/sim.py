"""`aquabev sim ...`: the hardware stand-ins. Each sim_shim part registers its subcommand here."""

from __future__ import annotations

import argparse
import importlib

# Modules with register(subparsers) adding one `aquabev sim <name>` each. Imports stay light.
SIM_MODULES: list[str] = [
    "sim_shim.ardusub.cli",
    "sim_shim.sonar3d15.cli",
    "sim_shim.worlds.cli",
    "aquabev.sim_dataset",
    "sim_shim.labels_check",
    "aquabev.commands.sim_loop",
]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulators and emulators that stand in for hardware")
    s = p.add_subparsers(dest="sim_cmd", required=True, metavar="SUBCOMMAND")
    for mod in SIM_MODULES:
        importlib.import_module(mod).register(s)
