"""What the drones' cameras would gain from coarser tessellation: the bare render loop of
bench/references.py (the `pixels` preset's ring of three 40 x 40 cameras, every drone, colour + depth
read back) on the env's model with `<quality numslices numstacks>` set for the rendering context only,
rounds in alternating order, and the depth error each setting makes on a cylinder seen face-on.
Writes JSON. Nothing here changes what the env renders.

    MUJOCO_GL=egl python bench/camera_quality.py [--rounds 2] [--steps 300]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402
from references import render_rate  # noqa: E402

import swarm_mj  # noqa: E402
from swarm_mj.rl.presets import pixels  # noqa: E402
from swarm_mj.sim.cameras import drone_camera_ids  # noqa: E402

CANDIDATES = [(24, 8), (24, 4), (16, 8), (16, 4), (12, 4)]  # (numslices, numstacks); (24, 8) is the arena's


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    cfg = pixels().env_kwargs()
    env = gym.make(swarm_mj.ENV_ID, **cfg)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(env.action_space.shape, np.float32))
    model, data = env.unwrapped.model, env.unwrapped.data
    quality, ids = model.vis.quality, drone_camera_ids(model)
    arena = (quality.numslices, quality.numstacks)
    hw = tuple(cfg["camera_size"])
    rates: dict[tuple[int, int], list[float]] = {c: [] for c in CANDIDATES}
    for r in range(args.rounds):
        for cand in CANDIDATES if r % 2 == 0 else CANDIDATES[::-1]:
            quality.numslices, quality.numstacks = cand
            try:  # the context reads the quality when it is made, as DroneCameras' would
                rates[cand].append(render_rate(model, data, ids, hw, args.steps))
            finally:
                quality.numslices, quality.numstacks = arena
    base = statistics.median(rates[arena])
    radius = env.unwrapped.config.obstacle_radius
    results = [{"numslices": s, "numstacks": k, "env_steps_per_s": round(statistics.median(v), 1),
                "runs": [round(x, 1) for x in v], "ratio_to_arena": round(statistics.median(v) / base, 3),
                # a flat face of an s-gon lies inside the cylinder by up to r (1 - cos(pi / s))
                "cylinder_depth_error_m": round(radius * (1 - math.cos(math.pi / s)), 4)}
               for (s, k), v in rates.items()]
    env.close()
    emit({"benchmark": "camera_quality", "cameras": "ring of 3, 40 x 40, 5 drones", "results": results})


if __name__ == "__main__":
    main()
