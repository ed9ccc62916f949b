"""`python -m sim_shim.sonar3d15`: the same as `aquabev sim sonar3d15`."""

from __future__ import annotations

import argparse
import sys

from sim_shim.sonar3d15.cli import add_arguments, run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sim_shim.sonar3d15",
        description="Water Linked Sonar 3D-15 emulator (HTTP API + UDP RIP2 packets).",
    )
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
