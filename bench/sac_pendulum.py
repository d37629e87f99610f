"""The swarm's SAC class on Gymnasium Pendulum-v1, as a single "drone": observations wrapped to one
row, (1, 3), actions (1, 1) in [-1, 1] (RescaleAction maps them to the env's [-2, 2] torque).
Pass mark: mean return >= -250 over the last 10 episodes within 20,000 steps. Prints one JSON line."""

from __future__ import annotations

import json
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # sleeping, not spinning, OpenMP workers (see train.py)
import platform
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import tyro

from swarm_mj.rl.buffer import make_pool
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig


class OneAgent(gym.Wrapper):
    """Pendulum as a swarm of one: Dict(state=(1, obs_dim)) observations, (1, act_dim) actions."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(gym.wrappers.RescaleAction(env, -1.0, 1.0))
        box = env.observation_space
        self.observation_space = gym.spaces.Dict({"state": gym.spaces.Box(box.low[None], box.high[None], dtype=np.float32)})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1, *env.action_space.shape), np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return {"state": obs[None].astype(np.float32)}, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action)[0])
        return {"state": obs[None].astype(np.float32)}, reward, terminated, truncated, info


@dataclass
class Args:
    total_steps: int = 20_000
    seed: int = 0
    batch_size: int = 256
    lr: float = 3e-4
    gamma: float = 0.99
    learning_starts: int = 1_000
    threads: int = 2


def run(args: Args) -> dict:
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    env = OneAgent(gym.make("Pendulum-v1"))
    env.action_space.seed(args.seed)
    cfg = OffPolicyConfig(algo="sac", gamma=args.gamma, actor_lr=args.lr, critic_lr=args.lr, alpha_lr=args.lr)
    agent = OffPolicyAgent(env.observation_space, env.action_space, cfg)
    pool = make_pool(env.observation_space, env.action_space, args.total_steps, seed=args.seed)
    obs, _ = env.reset(seed=args.seed)
    returns, episode_return, update_seconds = [], 0.0, 0.0
    start = time.time()
    for step in range(args.total_steps):
        action = env.action_space.sample() if step < args.learning_starts else agent.act(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        pool.add(obs, action, np.array([reward], np.float32), next_obs, np.array([0.0 if terminated else args.gamma], np.float32),
                 np.array([terminated or truncated]), np.array([0]))
        obs, episode_return = next_obs, episode_return + reward
        if terminated or truncated:
            returns.append(episode_return)
            obs, episode_return = env.reset()[0], 0.0
        if step >= args.learning_starts:
            t = time.time()
            agent.update(pool.sample(args.batch_size))
            update_seconds += time.time() - t
    final = float(np.mean(returns[-10:]))
    return {"bench": "sac_pendulum", "final_mean_return_last10": round(final, 1), "passed": final >= -250.0,
            "steps": args.total_steps, "episodes": len(returns), "wall_seconds": round(time.time() - start, 1),
            "updates_per_second": round(agent.num_updates / max(update_seconds, 1e-9), 1),
            "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                        "torch": torch.__version__, "threads": args.threads}}


if __name__ == "__main__":
    print(json.dumps(run(tyro.cli(Args))))
