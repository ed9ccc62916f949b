"""`python -m mission`: run the mission service (CORAL exploration) with a profile."""

from __future__ import annotations

import argparse
import sys

from bus import profile as profile_mod
from bus.session import BusError
from mission.service import MissionService, main


def cli(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m mission",
        description="Run the CORAL exploration service: world maps from perception/bev, nav/pose and"
        " sonar/points; the target chain; the high-level planner and verifier; the MDDP local planner on"
        " cmd/setpoint; and the mission/cmd/{start,abort,pause,resume,status} queryables.",
    )
    ap.add_argument("--profile", default=None, help="profile name or path (default: $AQUABEV_PROFILE or sim)")
    args = ap.parse_args(argv)
    try:
        prof = profile_mod.load(args.profile, MissionService.profile_tables)
    except profile_mod.ProfileError as e:
        print(f"mission: profile error: {e}", file=sys.stderr)
        return 2
    try:
        return main(config=prof)
    except BusError as e:
        print(f"mission: bus error: {e}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(cli())
