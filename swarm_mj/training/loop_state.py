"""What a training run holds between two env steps beyond its checkpoint, so that a stopped run goes on
exactly where it stopped instead of starting fresh episodes.

That is every world's episode in progress (MuJoCo's state, the controller's and the task's, the env
generators: `get_state()` of the env), the observation the policy acts on next, each env's running
episode return, and the learner's decisions in progress, partial rollout and generators
(`learner.in_flight()`). It is written beside `latest.pt` at every checkpoint (`loop_state.pt`) and read
back by `train.py --resume` when it belongs to that checkpoint. With the pool saved as well
(`--save-pool`), a run stopped and resumed trains the same networks as one never stopped, weight for
weight (tests/test_exact_resume.py).

Envs that cannot say their state (another package's env) are reported and left out; the resumed run
then starts fresh episodes, as a run on Ray workers does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from swarm_mj.training.checkpoint import atomic_write
from swarm_mj.training.loop_parts import EpisodeStats

FILE = "loop_state.pt"


def env_state(envs) -> list | dict | None:
    """The vector env's state: a RoundUpVectorEnv's (B worlds in this process), or each env's
    `episode_state` (RoundUpEnv) in a Gymnasium vector env (SyncVectorEnv, AsyncVectorEnv); None where the
    envs cannot say theirs."""
    if hasattr(envs, "get_state"):
        return envs.get_state()
    try:
        return list(envs.get_attr("episode_state"))
    except AttributeError:
        return None


def saves_episodes(envs) -> bool:
    return hasattr(envs, "get_state") or env_state(envs) is not None


def set_env_state(envs, state: list | dict) -> None:
    if hasattr(envs, "set_state"):
        envs.set_state(state)
        return
    if len(state) != envs.num_envs:
        raise ValueError(f"a saved state of {len(state)} envs is not allowed here; this run has {envs.num_envs}")
    envs.set_attr("episode_state", list(state))


def capture(envs, learner, obs: dict, stats: EpisodeStats, env_steps: int) -> dict | None:
    worlds = env_state(envs)
    if worlds is None:
        return None
    return {"env_steps": env_steps, "vector_env": type(envs).__name__, "worlds": int(envs.num_envs), "envs": worlds,
            "obs": {k: np.array(v) for k, v in obs.items()}, "team_return": stats.team_return.copy(),
            "steps": stats.steps.copy(), "learner": learner.in_flight()}


def save(path: Path, state: dict | None) -> None:
    """Written atomically; with no state (envs that cannot say theirs) an older file is removed, so that
    it is never read as this checkpoint's."""
    if state is None:
        Path(path).unlink(missing_ok=True)
        return
    atomic_write(path, lambda tmp: torch.save(_tensors(state), tmp))


def load(path: Path, env_steps: int, envs) -> dict | None:
    """The state saved with the checkpoint at `env_steps` by envs like these, or None (said why)."""
    if not Path(path).is_file():
        print(f"resume: no {FILE} beside the checkpoint; the envs start fresh episodes")
        return None
    state = _arrays(torch.load(path, map_location="cpu", weights_only=True))
    saved_by, here = (state["vector_env"], state["worlds"]), (type(envs).__name__, int(envs.num_envs))
    if state["env_steps"] != env_steps:
        why = f"is from env step {state['env_steps']:,}, the checkpoint from {env_steps:,}"
    elif saved_by != here:
        why = f"holds {saved_by[1]} envs of {saved_by[0]}, this run has {here[1]} of {here[0]}"
    else:
        return state
    print(f"resume: {FILE} {why}; the envs start fresh episodes")
    return None


def restore(state: dict, envs, learner, pool_restored: bool) -> tuple[dict, EpisodeStats]:
    """Put the saved episodes and the learner's state in flight back; returns the next observation and
    the running episode sums."""
    set_env_state(envs, state["envs"])
    learner.load_in_flight(state["learner"], pool_restored)
    return state["obs"], EpisodeStats(state["team_return"], state["steps"])


# torch.load(weights_only=True) reads tensors, not numpy arrays: arrays go in as tensors, come out as arrays.
def _tensors(x):
    if isinstance(x, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(x))
    if isinstance(x, dict):
        return {k: _tensors(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return type(x)(_tensors(v) for v in x)
    return x


def _arrays(x):
    if isinstance(x, torch.Tensor):
        return x.numpy()
    if isinstance(x, dict):
        return {k: _arrays(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return type(x)(_arrays(v) for v in x)
    return x
