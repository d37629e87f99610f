"""What keeping a run's episodes in flight costs a checkpoint (swarm_mj.training.loop_state), beside the
checkpoint's own write in the same run: bytes on disk and milliseconds a checkpoint, for the `state`
preset (one world) and the `pixels` preset's cameras on 8 batched worlds.

    MUJOCO_GL=egl python bench/loop_state_cost.py --repeats 10 > bench/results/loop_state_cost_epyc.json
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit  # noqa: E402

from swarm_mj.train import checkpoint, make_envs  # noqa: E402
from swarm_mj.training import loop_state, presets  # noqa: E402
from swarm_mj.training.learners import build_learner  # noqa: E402
from swarm_mj.training.loop_parts import Counters, EpisodeStats  # noqa: E402

CASES = {"state preset, 1 world": lambda: presets.state(),
         "pixels preset's cameras, 8 worlds": lambda: dataclasses.replace(presets.pixels(), num_worlds=8)}


@dataclasses.dataclass
class Args:
    repeats: int = 10  # checkpoints timed a case
    steps: int = 40  # env steps flown before the first, so that decisions are in flight


def seconds(write, repeats: int) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        write()
    return (time.perf_counter() - start) / repeats


def measure(cfg, args: Args, folder: Path) -> dict:
    envs = make_envs(cfg)
    learner = build_learner(cfg, envs.single_observation_space, envs.single_action_space, torch.device("cpu"))
    obs, _ = envs.reset(seed=0)
    for _ in range(args.steps):
        actions = learner.explore(obs)
        next_obs, _, terminated, truncated, infos = envs.step(actions)
        learner.observe(obs, actions, next_obs, terminated, truncated, infos)
        obs = next_obs
    stats, counters, rng = EpisodeStats(np.zeros(cfg.worlds), np.zeros(cfg.worlds, int)), Counters(), np.random.default_rng()
    ckpt, state = folder / "latest.pt", folder / loop_state.FILE
    t_ckpt = seconds(lambda: checkpoint(ckpt, cfg, envs, learner, counters, rng), args.repeats)
    t_state = seconds(lambda: loop_state.save(state, loop_state.capture(envs, learner, obs, stats, args.steps)),
                      args.repeats)
    envs.close()
    return {"worlds": cfg.worlds, "checkpoint_bytes": ckpt.stat().st_size, "checkpoint_ms": 1e3 * t_ckpt,
            "loop_state_bytes": state.stat().st_size, "loop_state_ms": 1e3 * t_state,
            "loop_state_over_checkpoint_time": t_state / t_ckpt}


def main(args: Args) -> dict:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        cases = {name: measure(make(), args, Path(tmp)) for name, make in CASES.items()}
    result = {"bench": "bench/loop_state_cost.py", "repeats": args.repeats, "cases": cases}
    emit(result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
