"""Imports MuJoCo with a CPU offscreen GL backend chosen first: MUJOCO_GL=egl unless the environment says
otherwise (osmesa also works; see docs/sim.md). Every sim_shim module gets mujoco from here."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import mujoco  # noqa: E402

__all__ = ["mujoco"]
