"""The DAgger stage's flights (swarm_mj.training.distill.collect) over B batched worlds: env steps/s of a
camera student flying its preset's env, every decision labelled by a state teacher, for each B in turn,
`rounds` times (these VMs' speed drifts within a run, and the drift falls on every B alike). Each B's
rate is also given as a ratio to the first B's. The student is a trained camera policy (its flights,
crashes and episode lengths are a real round's); the teacher is a state actor of the same spaces whose
weights do not matter for the time (a label costs the same). Prints one JSON document.

    MUJOCO_GL=egl python bench/dagger_flights.py --worlds 1 4 8 --rounds 3 --steps 3000
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # sleeping, not spinning, OpenMP workers (see train.py)

import numpy as np  # noqa: E402
import torch  # noqa: E402
import tyro  # noqa: E402
from gymnasium import spaces  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from tqdm import tqdm  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402

from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig, per_agent_shapes  # noqa: E402
from swarm_mj.train import make_envs  # noqa: E402
from swarm_mj.training.checkpoint import load_checkpoint, resolve_checkpoint  # noqa: E402
from swarm_mj.training.decision_set import DecisionSet  # noqa: E402
from swarm_mj.training.distill import collect  # noqa: E402
from swarm_mj.training.train_config import TrainConfig  # noqa: E402


@dataclass
class Args:
    student: str = "results/pixels_quadrotor.pt"  # a camera policy; its env is the one flown
    worlds: tuple[int, ...] = (1, 4, 8)
    steps: int = 3000  # env steps a measurement (a round's flights are 20,000)
    rounds: int = 3
    torch_threads: int = 2  # as the pixels preset's DAgger stage
    seed: int = 0


def flights(args: Args, ckpt: dict, worlds: int):
    """The student's env as B batched worlds, the student, a teacher of its spaces, and a decision set."""
    cfg = TrainConfig.from_dict(ckpt["train_config"]).replace(num_worlds=worlds, num_envs=1)
    envs = make_envs(cfg, AutoresetMode.DISABLED)
    agent_cfg = OffPolicyConfig(**ckpt["agent"]["config"])
    student = OffPolicyAgent(envs.single_observation_space, envs.single_action_space, agent_cfg)
    student.actor.load_state_dict(ckpt["agent"]["actor"])
    state_space = spaces.Dict({"state": envs.single_observation_space["state"]})
    teacher = OffPolicyAgent(state_space, envs.single_action_space, agent_cfg)
    n = envs.single_observation_space["state"].shape[0]
    bound = args.rounds * (args.steps + worlds * cfg.env.max_steps) * n
    data = DecisionSet(bound, per_agent_shapes(envs.single_observation_space), student.act_dim)
    return envs, teacher, student, data, cfg.action_repeat


def main(args: Args) -> dict:
    torch.set_num_threads(args.torch_threads)
    ckpt = load_checkpoint(resolve_checkpoint(args.student), map_location="cpu")
    built = {b: flights(args, ckpt, b) for b in args.worlds}
    rng = np.random.default_rng(args.seed)
    rates = {b: [] for b in args.worlds}
    episodes = {b: [] for b in args.worlds}
    for _ in range(args.rounds):
        for b, (envs, teacher, student, data, repeat) in built.items():
            start = time.perf_counter()
            stats = collect(envs, teacher, student, data, args.steps, repeat, True, rng, tqdm(disable=True))
            rates[b].append(round(stats["env_steps"] / (time.perf_counter() - start), 1))
            episodes[b].append({k: round(v, 3) for k, v in stats.items()})
    for envs, *_ in built.values():
        envs.close()
    first = sum(rates[args.worlds[0]])
    return {"benchmark": "dagger_flights", "student": args.student, "steps": args.steps,
            "torch_threads": args.torch_threads,
            "results": [{"worlds": b, "env_steps_per_s": rates[b], "ratio_to_first": round(sum(rates[b]) / first, 2),
                         "rounds": episodes[b]} for b in args.worlds],
            "load_avg_1m": round(os.getloadavg()[0], 2)}


if __name__ == "__main__":
    emit(main(tyro.cli(Args)))
