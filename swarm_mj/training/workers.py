"""A rollout worker: its own worlds (a vector env of TrainConfig.worlds, cameras included) flown with a
copy of the learner's actor, returning what the learner's pool would have been written in chunks.

The worker runs the same acting code as the in-process loop (an OffPolicyLearner's `explore`: uniform
random actions until the learner's first update, then the actor, held for `action_repeat` env steps)
and the same DecisionWriter, into an Outbox instead of a pool: the driver replays each chunk's `add`
calls into the one shared experience pool, so every transition is exactly what the in-process loop
would have stored. Stream ids are offset by the worker's index, so each drone of each world of each
worker is its own stream there.

It is a plain class, usable in-process (the tests do); swarm_mj.training.ray_loop makes it a Ray actor.
"""

from __future__ import annotations

import os
import uuid
from typing import NamedTuple

import numpy as np
import torch

from swarm_mj.training.loop_parts import Counters, EpisodeStats, record_episodes
from swarm_mj.training.train_config import TrainConfig


class WorkerFailed(RuntimeError):
    """A rollout worker could not start, or died more often than Ray may restart it."""


class Chunk(NamedTuple):
    worker: int  # the worker's index
    incarnation: str  # new each time the worker's process starts (a Ray restart included)
    version: int  # the learner's update count of the weights this chunk was flown with (0: random actions)
    env_steps: int  # env steps over all of the worker's worlds
    transitions: list[tuple]  # the pool's `add` arguments, in order
    episodes: list[dict]  # metrics.csv rows of the episodes that ended (env_step/episode renumbered by the driver)
    streams: np.ndarray  # the pool stream ids this worker writes


class Outbox:
    """Takes a DecisionWriter's `add` calls in place of a pool and keeps them, in order, for the driver."""

    def __init__(self, stream_offset: int) -> None:
        self.stream_offset = stream_offset
        self.calls: list[tuple] = []

    def add(self, obs, action, reward, next_obs, discount, last, stream) -> None:
        self.calls.append((obs, action, reward, next_obs, discount, last, np.asarray(stream) + self.stream_offset))

    def drain(self) -> list[tuple]:
        calls, self.calls = self.calls, []
        return calls


class RolloutWorker:
    def __init__(self, train_config: dict, index: int) -> None:
        from swarm_mj.training.learners import build_one
        from swarm_mj.train import make_envs

        cfg = TrainConfig.from_dict(train_config)
        torch.set_num_threads(1)  # acting on a batch of a few drones; the cores are the envs'
        self.index = index
        self.incarnation = uuid.uuid4().hex
        self.envs = make_envs(cfg)
        k, n = cfg.worlds, int(self.envs.single_action_space.shape[0])
        self.streams = index * k * n + np.arange(k * n)
        self.outbox = Outbox(int(self.streams[0]))
        self.learner = build_one(cfg, self.envs.single_observation_space, self.envs.single_action_space,
                                 torch.device("cpu"), pool=self.outbox)
        self.obs: dict[str, np.ndarray] | None = None
        # Ready to fly even when Ray restarts this actor (which reruns only __init__): fresh entropy.
        self.start(int(np.random.SeedSequence().generate_state(1)[0] >> 1))

    def start(self, seed: int) -> None:
        """Seed the actions and the layouts, and begin new episodes in every world."""
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        self.learner.reseed(int(rng.integers(2**31)))
        self.learner.writer.reset()
        self.outbox.drain()
        k = self.learner.num_envs
        self.obs, _ = self.envs.reset(seed=[int(s) for s in rng.integers(0, 2**31, k)])
        self.stats = EpisodeStats(np.zeros(k), np.zeros(k, int))

    def spaces(self):
        return self.envs.single_observation_space, self.envs.single_action_space

    def pid(self) -> int:
        return os.getpid()

    def set_weights(self, actor_state: dict | None, version: int) -> None:
        """The learner's actor after `version` updates (None with version 0: act at random)."""
        agent = self.learner.agent
        if actor_state is not None:
            agent.actor.load_state_dict(actor_state)
        agent.num_updates = version

    def collect(self, steps: int, actor_state: dict | None = None, version: int = 0) -> Chunk:
        """Fly every world `steps` env steps with these weights (if newer than the worker's own)."""
        if version != self.learner.agent.num_updates:
            self.set_weights(actor_state, version)
        counters, episodes = Counters(), []
        for _ in range(steps):
            actions = self.learner.explore(self.obs)
            next_obs, reward, terminated, truncated, infos = self.envs.step(actions)
            self.learner.writer.write(next_obs, terminated, truncated, infos)
            episodes += record_episodes(self.stats, reward, terminated, truncated, infos, counters)
            self.obs = next_obs
        return Chunk(self.index, self.incarnation, self.learner.agent.num_updates, steps * self.learner.num_envs,
                     self.outbox.drain(), episodes, self.streams)

    def close(self) -> None:
        self.envs.close()
