"""MuJoCo simulator layer: scene composition, dynamics, physics accessors, batched worlds, cameras.

MUJOCO_GL must be chosen before mujoco/dm_control open a GL backend. On a Linux machine without a
display, headless EGL is the default; a caller that exported another backend keeps it, and machines
with a display (or macOS, which has no EGL) keep MuJoCo's own default. Libraries that bundle an LLVM
(triton, which torch.optim imports) are loaded before dm_control opens a display: see swarm_mj.sim.gl.
"""

import os
import sys

if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")

from swarm_mj.sim.gl import load_llvm_bundlers  # noqa: E402

load_llvm_bundlers()

from swarm_mj.sim.arena import build_mjcf, build_model  # noqa: E402
from swarm_mj.sim.simulator import BatchSimulator, Simulator  # noqa: E402

__all__ = ["BatchSimulator", "Simulator", "build_mjcf", "build_model"]
