"""What the training loop drives: one interface over the off-policy core (SAC, DDPG) and PPO.

Every learner here answers the same calls, so swarm_mj.train has one loop for all of them:

    actions = learner.explore(obs)                          # joint vector-env obs (K, N, ...) -> (K, N, A)
    metrics = learner.observe(obs, actions, next_obs, terminated, truncated, infos)   # dict after an update
    learner.act(obs, eval_mode=True)                        # one env's obs (N, ...) -> (N, A), for evaluation
    learner.state_dict() / load_state_dict()                # the checkpoint's "agent" entry
    learner.pool_state() / load_pool_state()                # --save-pool (None: nothing worth saving)
    learner.in_flight() / load_in_flight(state, pool_restored)  # between two env steps: held decisions,
                                                            # a partial rollout, the generators

`build_learner` is the one dispatch point on --algo and --pool.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch

from swarm_mj.rl.buffer import make_pool
from swarm_mj.training.decisions import PAPER_TERMS, DecisionWriter
from swarm_mj.rl.offpolicy import TERM_WEIGHTS, OffPolicyAgent
from swarm_mj.rl.ppo import PPOAgent, PPOLearner
from swarm_mj.training.train_config import TrainConfig


class OffPolicyLearner:
    """An OffPolicyAgent and its experience pool, with the update schedule: uniform random actions
    until the first update (CleanRL), then `updates_per_step` updates per env step (fractions carry
    over in `update_debt`) once the pool holds `learning_starts` transitions. Actions are chosen every
    `action_repeat` env steps and held in between (swarm_mj.training.decisions writes the pool)."""

    def __init__(self, agent: OffPolicyAgent, pool, num_envs: int, num_drones: int, *, learning_starts: int,
                 batch_size: int, updates_per_step: float, reward_scale: float, crash_penalty: float,
                 action_repeat: int = 1, term_weights: tuple[float, ...] = PAPER_TERMS) -> None:
        self.agent, self.pool = agent, pool
        self.num_envs, self.num_drones = num_envs, num_drones
        self.learning_starts, self.batch_size, self.updates_per_step = learning_starts, batch_size, updates_per_step
        self.writer = DecisionWriter(pool, num_envs, num_drones, gamma=agent.cfg.gamma, action_repeat=action_repeat,
                                     reward_scale=reward_scale, crash_penalty=crash_penalty, term_weights=term_weights,
                                     encircle_radius=agent.cfg.encircle_radius)
        self.update_debt = 0.0
        self.rng = np.random.default_rng(0)

    @property
    def num_updates(self) -> int:
        return self.agent.num_updates

    def reseed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def explore(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        shape = (self.num_envs, self.num_drones, self.agent.act_dim)
        if self.agent.num_updates == 0:
            fresh = self.rng.uniform(-1.0, 1.0, shape).astype(np.float32)
        elif self.writer.deciding().any():
            flat = {k: v.reshape(self.num_envs * self.num_drones, *v.shape[2:]) for k, v in obs.items()}
            fresh = self.agent.act(flat).reshape(shape)
        else:
            fresh = self.writer.held
        return self.writer.hold(fresh, obs)

    def observe(self, obs, actions, next_obs, terminated, truncated, infos) -> dict[str, float] | None:
        del obs, actions  # the writer holds the decision's own observation and action
        self.writer.write(next_obs, terminated, truncated, infos)
        return self.learn(self.num_envs)

    def learn(self, env_steps: int) -> dict[str, float] | None:
        """The updates `env_steps` new env steps are owed, once the pool holds `learning_starts`
        transitions (the in-process loop calls it every step; Ray workers' chunks call it per chunk)."""
        if len(self.pool) < self.learning_starts:
            return None
        self.update_debt += self.updates_per_step * env_steps
        metrics = None
        while self.update_debt >= 1.0:
            metrics = self.agent.update(self.pool.sample(self.batch_size))
            self.update_debt -= 1.0
        return metrics

    def act(self, obs: dict[str, np.ndarray], eval_mode: bool = True) -> np.ndarray:
        return self.agent.act(obs, eval_mode=eval_mode)

    def state_dict(self) -> dict:
        # The agent's own dict at top level, so load_policy reads config and actor where it always has.
        return self.agent.state_dict() | {"update_debt": self.update_debt}

    def load_state_dict(self, state: dict) -> None:
        self.agent.load_state_dict(state)
        self.update_debt = float(state.get("update_debt", 0.0))

    def pool_state(self) -> dict[str, np.ndarray]:
        return self.pool.state_dict()

    def load_pool_state(self, data: dict[str, np.ndarray]) -> None:
        self.pool.load_state_dict(data)

    def in_flight(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "writer": self.writer.get_state(), "pool": self.pool.stream_state()}

    def load_in_flight(self, state: dict, pool_restored: bool) -> None:
        """The decisions in progress and the generators. The pool's stream links only with the pool they
        point into; without it, each stream's next transition starts its episode afresh in the new pool."""
        self.rng.bit_generator.state = state["rng"]
        self.writer.set_state(state["writer"])
        if pool_restored:
            self.pool.load_stream_state(state["pool"])
        else:
            self.pool.rng.bit_generator.state = state["pool"]["rng"]


class PPOTrainLearner:
    """PPOLearner behind the loop's interface. Its rollout is on-policy data, used once: a checkpoint
    keeps the partial rollout with the run's other state in flight (swarm_mj.training.loop_state)."""

    def __init__(self, agent: PPOAgent, num_envs: int) -> None:
        self.agent = agent
        self.learner = PPOLearner(agent, num_envs=num_envs)

    @property
    def num_updates(self) -> int:
        return self.agent.num_updates

    def reseed(self, seed: int) -> None:
        del seed  # sampling uses torch's global RNG, which the checkpoint restores

    def explore(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.learner.act(obs)

    def observe(self, obs, actions, next_obs, terminated, truncated, infos) -> dict[str, float] | None:
        del obs, actions  # PPOLearner kept them (and u, log-prob, value) at explore()
        return self.learner.observe(next_obs, infos, terminated, truncated)

    def act(self, obs: dict[str, np.ndarray], eval_mode: bool = True) -> np.ndarray:
        return self.agent.act(obs, eval_mode=eval_mode)

    def state_dict(self) -> dict:
        return self.agent.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.agent.load_state_dict(state)

    def pool_state(self) -> None:
        return None

    def load_pool_state(self, data: dict[str, np.ndarray]) -> None:
        del data

    def in_flight(self) -> dict:
        return self.learner.in_flight()

    def load_in_flight(self, state: dict, pool_restored: bool) -> None:
        del pool_restored  # PPO has no pool: its partial rollout is in the state itself
        self.learner.load_in_flight(state)


def build_one(cfg: TrainConfig, obs_space: gym.spaces.Dict, act_space: gym.spaces.Box, device: torch.device,
              share: int = 1, seed: int | None = None, pool=None):
    """One learner for these spaces. `share` > 1: it is one of that many independent learners, so its
    pool holds 1/share of the capacity and starts learning after 1/share of the transitions (see
    swarm_mj.training.independent for why). `pool`: what the off-policy writer adds to instead of a new pool
    (a rollout worker's outbox)."""
    seed = cfg.seed if seed is None else seed
    if cfg.algo == "ppo":
        return PPOTrainLearner(PPOAgent(obs_space, act_space, cfg.ppo, device), cfg.worlds)
    if cfg.algo in ("sac", "ddpg"):
        agent = OffPolicyAgent(obs_space, act_space, cfg.agent_config(), device)
        a = cfg.agent
        capacity = max(a.batch_size, cfg.pool_capacity // share)
        if pool is None:
            pool = make_pool(obs_space, act_space, capacity, device, seed=seed, n_step=a.n_step)
        return OffPolicyLearner(agent, pool, cfg.worlds, int(act_space.shape[0]),
                                learning_starts=math.ceil(a.learning_starts / share), batch_size=a.batch_size,
                                updates_per_step=a.updates_per_step, reward_scale=a.reward_scale,
                                crash_penalty=a.crash_penalty, action_repeat=a.action_repeat,
                                term_weights=tuple(getattr(a, name) for name in TERM_WEIGHTS))
    raise ValueError(f"algo={cfg.algo!r} has no learner")


def build_learner(cfg: TrainConfig, obs_space: gym.spaces.Dict, act_space: gym.spaces.Box, device: torch.device):
    """The one dispatch point on --algo and --pool."""
    if cfg.pool == "shared":
        return build_one(cfg, obs_space, act_space, device)
    if cfg.pool == "independent":
        from swarm_mj.training.independent import IndependentLearners, drone_spaces

        n = int(act_space.shape[0])
        sub_obs, sub_act = drone_spaces(obs_space, act_space)
        return IndependentLearners([build_one(cfg, sub_obs, sub_act, device, share=n, seed=cfg.seed + i)
                                    for i in range(n)])
    raise ValueError(f"pool={cfg.pool!r} has no learner")
