"""CORAL exploration: world maps, the target chain, the high-level planner and its verifier, the MDDP
local planner, the mission executor and its metrics. `python -m mission` runs the service."""
