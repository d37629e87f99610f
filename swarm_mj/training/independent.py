"""`--pool independent`: the ablation of the paper's shared experience pool.

Drone i has its own networks and its own pool (or PPO rollout): it acts only on its own row, learns
only from its own transitions. Each member is an ordinary learner built for a one-drone swarm (spaces
(1, ...)), so nothing learner-specific lives here: this module only cuts the joint observations, actions
and infos into per-drone views and joins the members' actions back, in drone order.

Matching the shared run (same total env steps, same batch size per update):
- SAC/DDPG: every member updates `updates_per_step` times per env step from its own pool, so the N
  networks together take N x the gradient steps of the one shared network. Each network thus gets the
  same optimisation effort per env step as the shared one and the ablation changes only what data it
  learns from (its own 1/N of the transitions instead of all of them); the price is N x the update
  time. Each member's pool holds pool_size / N (the same env-step history as the shared pool, the same
  memory in all) and starts learning after learning_starts / N of its own transitions, i.e. at the same
  env step as the shared run.
- PPO: each member updates when its own rollout fills (every rollout_steps env steps, as shared), over
  its own drone's rollout_steps x num_envs transitions with the same minibatch size.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

PER_DRONE_INFO = ("agent_rewards", "crashed")


def drone_spaces(obs_space: gym.spaces.Dict, act_space: gym.spaces.Box) -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """The joint spaces of a one-drone swarm: every (N, ...) box cut to (1, ...)."""
    def one(box: gym.spaces.Box) -> gym.spaces.Box:
        return gym.spaces.Box(box.low[:1], box.high[:1], (1, *box.shape[1:]), box.dtype)

    return gym.spaces.Dict({k: one(s) for k, s in obs_space.spaces.items()}), one(act_space)


def drone_obs(obs: dict[str, np.ndarray], i: int, axis: int) -> dict[str, np.ndarray]:
    """Drone i's rows, keeping the drone axis (length 1): (K, N, ...) -> (K, 1, ...) with axis=1."""
    return {k: np.take(np.asarray(v), [i], axis=axis) for k, v in obs.items()}


def drone_infos(infos: dict, i: int) -> dict:
    """A vector env's step info as a one-drone swarm sees it (SAME_STEP final_obs / final_info too).
    Keys the loop never reads are left out; env-level ones (rounded_up) pass through."""
    out = {k: np.asarray(infos[k])[:, i:i + 1] for k in PER_DRONE_INFO if k in infos}
    if "rounded_up" in infos:
        out["rounded_up"] = infos["rounded_up"]
    if "final_info" in infos:
        out["final_info"] = drone_infos(infos["final_info"], i)
    if "final_obs" in infos:
        final = np.full(len(infos["final_obs"]), None, dtype=object)
        for e, o in enumerate(infos["final_obs"]):
            final[e] = None if o is None else drone_obs(o, i, axis=0)
        out["final_obs"] = final
    return out


class RowRouter:
    """Evaluation side: drone i's row of a joint obs (N, ...) goes to member i; actions (N, A) back."""

    def __init__(self, members: list) -> None:
        self.members = members

    def act(self, obs: dict[str, np.ndarray], eval_mode: bool = True) -> np.ndarray:
        n = len(self.members)
        rows = {k: np.asarray(v) for k, v in obs.items()}
        for k, v in rows.items():
            if v.shape[0] != n:
                raise ValueError(f"obs {k!r} has {v.shape[0]} rows; this independent policy drives {n} drones")
        return np.concatenate([m.act(drone_obs(rows, i, axis=0), eval_mode=eval_mode)
                               for i, m in enumerate(self.members)], axis=0)


class IndependentLearners(RowRouter):
    """N learners with the loop's learner interface (swarm_mj.training.learners), one per drone."""

    @property
    def num_updates(self) -> int:
        return sum(m.num_updates for m in self.members)

    def reseed(self, seed: int) -> None:
        for i, m in enumerate(self.members):
            m.reseed(seed + i)

    def explore(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([m.explore(drone_obs(obs, i, axis=1)) for i, m in enumerate(self.members)], axis=1)

    def observe(self, obs, actions, next_obs, terminated, truncated, infos) -> dict[str, float] | None:
        """Each member sees its own drone's step; returns the mean over members of the metrics of
        those that updated (None if none did)."""
        results = [m.observe(drone_obs(obs, i, 1), np.asarray(actions)[:, i:i + 1], drone_obs(next_obs, i, 1),
                             terminated, truncated, drone_infos(infos, i)) for i, m in enumerate(self.members)]
        updated = [r for r in results if r]
        if not updated:
            return None
        return {k: float(np.mean([r[k] for r in updated if k in r])) for k in updated[0]}

    def state_dict(self) -> dict:
        return {"pool": "independent", "num_updates": self.num_updates, "drones": [m.state_dict() for m in self.members]}

    def load_state_dict(self, state: dict) -> None:
        if len(state.get("drones", [])) != len(self.members):
            raise ValueError(f"checkpoint holds {len(state.get('drones', []))} per-drone learners; this run has "
                             f"{len(self.members)}")
        for m, s in zip(self.members, state["drones"]):
            m.load_state_dict(s)

    def pool_state(self) -> dict[str, np.ndarray] | None:
        states = [m.pool_state() for m in self.members]
        if any(s is None for s in states):
            return None
        return {f"drone{i}/{k}": v for i, s in enumerate(states) for k, v in s.items()}

    def load_pool_state(self, data: dict[str, np.ndarray]) -> None:
        for i, m in enumerate(self.members):
            prefix = f"drone{i}/"
            m.load_pool_state({k[len(prefix):]: v for k, v in data.items() if k.startswith(prefix)})

    def in_flight(self) -> list:
        return [m.in_flight() for m in self.members]

    def load_in_flight(self, state: list, pool_restored: bool) -> None:
        for m, s in zip(self.members, state, strict=True):
            m.load_in_flight(s, pool_restored)
