"""Env steps/s for the whole 5-drone swarm: {state, pixels} x {point_mass, quadrotor}, at 64 x 64, at
the paper's camera sizes, with a ring of 3 cameras and rendering every 4th step, plus camera frames/s.
One process, random actions. Beside each case, measured in the same run, the bare-MuJoCo references
of bench/references.py (physics of the env's model; the same frames rendered from the env's model and
from a plain scene) and the case's rate as a fraction of each. Prints JSON.

    MUJOCO_GL=egl python bench/env_throughput.py [--steps 2000]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import gymnasium as gym

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402
from references import references  # noqa: E402

import swarm_mj  # noqa: E402

CASES = [
    ("state", "point_mass", None),
    ("state", "quadrotor", None),
    ("pixels", "point_mass", {"camera_size": (64, 64)}),
    ("pixels", "quadrotor", {"camera_size": (64, 64)}),
    ("pixels", "point_mass", {"gray_size": (540, 720), "depth_size": (224, 224)}),
    ("pixels", "quadrotor", {"gray_size": (540, 720), "depth_size": (224, 224)}),
    # A ring of 3 cameras all around (--num-cameras 3 --camera-fovy-deg 120), at 64 x 64 and 40 x 40 each.
    ("pixels", "point_mass", {"camera_size": (64, 64), "num_cameras": 3, "camera_fovy_deg": 120.0}),
    ("pixels", "point_mass", {"camera_size": (40, 40), "num_cameras": 3, "camera_fovy_deg": 120.0}),
    # Rendered every 4th step only (--render-every 4, the frames an action repeat of 4 reads).
    ("pixels", "quadrotor", {"camera_size": (64, 64), "render_every": 4}),
    ("pixels", "point_mass", {"camera_size": (40, 40), "num_cameras": 3, "camera_fovy_deg": 120.0, "render_every": 4}),
]


def steps_per_second(observation: str, dynamics: str, extra: dict | None, steps: int) -> dict:
    env = gym.make(swarm_mj.ENV_ID, observation=observation, dynamics=dynamics, **(extra or {}))
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(256)]
    for i in range(20):  # warm-up: GL context, caches
        env.step(actions[i])
    done_steps, start = 0, time.perf_counter()
    while done_steps < steps:
        _, _, term, trunc, _ = env.step(actions[done_steps % 256])
        done_steps += 1
        if term or trunc:
            env.reset()
    elapsed = time.perf_counter() - start
    rate = done_steps / elapsed
    env.reset(seed=0)
    refs = references(env, max(50, steps // 4))
    env.close()
    out = {"observation": observation, "dynamics": dynamics, "steps": done_steps, "env_steps_per_s": round(rate, 1),
           "real_time_factor": round(rate * 0.05, 1), **refs}
    for name, ref in refs.items():  # the env's rate as a fraction of each bare limit (1.0: no overhead)
        out[name.replace("_steps_per_s", "_ratio")] = round(rate / ref, 3)
    if observation == "pixels":
        out.update({k: list(v) if isinstance(v, tuple) else v for k, v in (extra or {}).items()})
        cameras = (extra or {}).get("num_cameras", 1)
        rendered = rate / (extra or {}).get("render_every", 1)  # steps that render
        out["camera_frames_per_s"] = round(rendered * 5 * cameras, 1)  # 5 drones, one gray+depth frame a camera
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    results = []
    for observation, dynamics, extra in CASES:
        n = args.steps if extra is None or "camera_size" in extra else max(200, args.steps // 10)
        results.append(steps_per_second(observation, dynamics, extra, n))
    emit({"benchmark": "env_throughput", "num_drones": 5, "results": results})


if __name__ == "__main__":
    main()
