"""MuJoCo simulator layer: scene composition, dynamics, physics accessors, cameras.

MUJOCO_GL must be chosen before mujoco/dm_control open a GL backend; headless EGL is the default here
(a caller that exported another backend keeps it).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from swarm_mj.sim.arena import build_mjcf, build_model  # noqa: E402
from swarm_mj.sim.simulator import Simulator  # noqa: E402

__all__ = ["Simulator", "build_mjcf", "build_model"]
