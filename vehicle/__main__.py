"""`python -m vehicle [--profile NAME]`: run the vehicle service."""

from __future__ import annotations

import argparse
import os
import sys

from vehicle.service import main


def cli(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m vehicle",
        description=(
            "The vehicle service: MAVLink link to ArduSub, pose EKF, safety "
            "(setpoint clamping, link-loss policy)."
        ),
    )
    ap.add_argument("--profile", default=None, help="profile name or path (default: $AQUABEV_PROFILE or sim)")
    args = ap.parse_args(argv)
    if args.profile:
        os.environ["AQUABEV_PROFILE"] = args.profile
    return main()


sys.exit(cli())
