"""Env steps/s for the whole 5-drone swarm: {state, pixels} x {point_mass, quadrotor}, at 64 x 64, at
the paper's camera sizes, with a ring of 3 cameras and rendering every 4th step, plus camera frames/s.
One process, random actions (the batched cases also a trained policy's: --policies). Beside each case,
measured in the same run, the bare-MuJoCo references of bench/references.py (physics of the env's
model; the same frames rendered from the env's model and from a plain scene) and the case's rate as a
fraction of each. Prints JSON. A crashed drone's cameras are off, so once random actions crash drones
the pixel cases draw fewer frames than their references do; a policy's flight (--policies) draws what
training and evaluation draw.

    MUJOCO_GL=egl python bench/env_throughput.py [--steps 2000]
    MUJOCO_GL=egl python bench/env_throughput.py --batched-only --steps 20000 --worlds 16 \
        --policies results/state_quadrotor.pt results/pixels_quadrotor.pt
    MUJOCO_GL=egl python bench/env_throughput.py --batched-only --worlds 4 16 64 --physics-threads 1 2
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402
from references import references  # noqa: E402

import swarm_mj  # noqa: E402
from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.training.presets import RING as PRESET_RING  # noqa: E402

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


# The batched cases: the state env on both dynamics, and the ring of three 40 x 40 cameras, rendered
# every step: the checker floor, and the `pixels` preset's visible hulls with the plain floor.
RING = {**PRESET_RING, "render_every": 1}  # the preset's ring of three 40 x 40 cameras, drawn every step
BATCHED = [
    ("state", "quadrotor", None),
    ("state", "point_mass", None),
    ("pixels", "quadrotor", RING),
    ("pixels", "quadrotor", {**RING, "visible_hulls": True, "camera_floor": "plain"}),
]


def reference_rates(observation: str, dynamics: str, extra: dict | None, steps: int) -> dict[str, float]:
    """bench/references.py's bare limits for one world of this env: physics, and with cameras the
    render loops of the same frames on the env's model and on the plain scene."""
    env = gym.make(swarm_mj.ENV_ID, observation=observation, dynamics=dynamics, **(extra or {}))
    env.reset(seed=0)
    refs = references(env, max(50, steps // 10))
    env.close()
    return refs


def policy_actions(envs, policy: str, calls: int) -> list[np.ndarray]:
    """The actions a trained policy takes in these worlds over `calls` batch steps from reset(seed=0),
    recorded untimed: replayed from the same reset, they fly the same episodes (the env is
    deterministic), so the timed loop is the policy's flight without the policy's inference."""
    from swarm_mj.training.checkpoint import build_policy, load_checkpoint, resolve_checkpoint
    from swarm_mj.training.train_config import saved_action_repeat

    ckpt = load_checkpoint(resolve_checkpoint(policy), map_location="cpu")
    act, repeat = build_policy(ckpt, torch.device("cpu")).act, saved_action_repeat(ckpt["train_config"])
    obs, _ = envs.reset(seed=0)
    shape = envs.action_space.shape  # (B, N, 2)
    actions = []
    with torch.inference_mode():
        for i in range(calls):
            if i % repeat == 0:  # decisions every `repeat` steps, as the policy trained (held across resets)
                rows = {k: v.reshape(-1, *v.shape[2:]) for k, v in obs.items()}  # every world's drones: one swarm's rows
                held = np.asarray(act(rows, eval_mode=True), dtype=np.float32).reshape(shape)
            actions.append(held)
            obs = envs.step(held)[0]
    return actions


def policy_case(policy: str) -> tuple[str, str, dict]:
    """(observation, dynamics, env keywords) a policy was trained with, as the batched cases take them."""
    from swarm_mj.training.checkpoint import load_checkpoint, resolve_checkpoint

    kwargs = dict(load_checkpoint(resolve_checkpoint(policy), map_location="cpu")["env_kwargs"])
    kwargs.pop("render_mode", None)
    defaults = dataclasses.asdict(EnvConfig())
    changed = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()
               if k in defaults and (tuple(v) if isinstance(v, list) else v) != defaults[k]}
    return kwargs["observation"], kwargs["dynamics"], {k: v for k, v in changed.items() if k not in ("observation", "dynamics")}


def world_steps_per_second(observation: str, dynamics: str, extra: dict | None, worlds: int, steps: int,
                           rounds: int = 4, policy: str | None = None, physics_threads: int = 1) -> dict:
    """B worlds, SAME_STEP autoreset (as train.py --num-worlds), flown by random actions or by a trained
    policy's (policy_actions), in `rounds` chunks with the bare limits measured before each chunk and
    after the last: these VMs' speed drifts within a run, and the drift falls on the env and its
    references alike. Each limit is the mean of its measurements."""
    envs = gym.make_vec(swarm_mj.ENV_ID, num_envs=worlds, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, observation=observation, dynamics=dynamics,
                        physics_threads=physics_threads, **(extra or {}))
    threads = envs.unwrapped.batch.sim.worlds.threads
    chunk = max(10, steps // worlds // rounds)
    if policy:
        actions = policy_actions(envs, policy, 10 + rounds * chunk)
    else:
        envs.action_space.seed(0)
        actions = [envs.action_space.sample() for _ in range(64)]
    envs.reset(seed=0)
    for i in range(10):
        envs.step(actions[i])
    refs, elapsed = [], 0.0
    for r in range(rounds):
        refs.append(reference_rates(observation, dynamics, extra, steps // rounds))
        start = time.perf_counter()
        for i in range(10 + r * chunk, 10 + (r + 1) * chunk):
            envs.step(actions[i % len(actions)])
        elapsed += time.perf_counter() - start
    refs.append(reference_rates(observation, dynamics, extra, steps // rounds))
    envs.close()
    rate = rounds * chunk * worlds / elapsed
    out = {"observation": observation, "dynamics": dynamics, "worlds": worlds, "world_steps_per_s": round(rate, 1),
           "actions": policy or "random", "physics_threads": threads, "timed_steps": rounds * chunk * worlds}
    for name in refs[0]:
        ref = float(np.mean([r[name] for r in refs]))
        out[name] = round(ref, 1)
        out[name.replace("_steps_per_s", "_ratio")] = round(rate / ref, 3)  # 1.0: the bare limit itself
    out["cost_vs_bare_physics"] = round(out["bare_physics_steps_per_s"] / rate, 2)  # per world-step
    out.update({k: list(v) if isinstance(v, tuple) else v for k, v in (extra or {}).items()})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--batched-only", action="store_true", help="skip the single-env cases")
    parser.add_argument("--physics-threads", type=int, nargs="+", default=[1],
                        help="the batched cases' physics threads, each measured in turn (0: one per core)")
    parser.add_argument("--policies", nargs="*", default=[],
                        help="also fly the batched worlds by these trained policies' actions, each in its own env")
    args = parser.parse_args()
    results = []
    for observation, dynamics, extra in [] if args.batched_only else CASES:
        n = args.steps if extra is None or "camera_size" in extra else max(200, args.steps // 10)
        results.append(steps_per_second(observation, dynamics, extra, n))
    batched = []
    for observation, dynamics, extra in BATCHED:
        n = args.steps if observation == "state" else max(100, args.steps // 5)
        for worlds in args.worlds:
            for threads in args.physics_threads:
                batched.append(world_steps_per_second(observation, dynamics, extra, worlds, n,
                                                      physics_threads=threads))
    for policy in args.policies:
        observation, dynamics, extra = policy_case(policy)
        n = args.steps if observation == "state" else max(100, args.steps // 5)
        for worlds in args.worlds:
            batched.append(world_steps_per_second(observation, dynamics, extra, worlds, n, policy=policy))
    emit({"benchmark": "env_throughput", "num_drones": 5, "results": results, "batched": batched})


if __name__ == "__main__":
    main()
