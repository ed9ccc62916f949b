"""`python -m sonar_driver [--profile NAME]`: run the Sonar 3D-15 driver service."""

from __future__ import annotations

import argparse
import sys

from bus import profile as profile_mod
from bus.session import BusError
from sonar_driver.service import SonarDriver, main


def cli(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sonar_driver",
        description="Configure the Water Linked Sonar 3D-15 over HTTP, receive its UDP range images"
        " and publish sonar/range_image, sonar/points and the sonar mount on tf."
        " Settings: the profile's [sonar] table.",
    )
    ap.add_argument("--profile", help="profile name or path (default: $AQUABEV_PROFILE, else sim)")
    args = ap.parse_args(argv)
    try:
        prof = profile_mod.load(args.profile, SonarDriver.profile_tables)
        return main(config=prof)
    except profile_mod.ProfileError as e:
        print(f"sonar_driver: profile error: {e}", file=sys.stderr)
        return 2
    except BusError as e:
        print(f"sonar_driver: bus error: {e}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(cli())
