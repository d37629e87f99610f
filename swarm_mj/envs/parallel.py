"""PettingZoo ParallelEnv over the joint env: one agent per drone, named uav_0 ... uav_{N-1}.

A crashed drone terminates and leaves `agents`; the rest fly on. With a swarm-size mix
(`swarm_size_mix`), `agents` at reset are the drones that fly this episode (info["present"]); the
others sit it out and are never agents. Actions of agents that are gone (or
not given) are zeros. Observations are the joint observation's row for that drone, same keys.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarm_mj.constants import AGENT_NAME
from swarm_mj.envs.roundup import RoundUpEnv


def _row_space(space: spaces.Box) -> spaces.Box:
    return spaces.Box(space.low[0], space.high[0], space.shape[1:], space.dtype)


class RoundUpParallelEnv(ParallelEnv):
    metadata = {"render_modes": ["rgb_array"], "name": "swarm_mj_roundup_v0", "is_parallelizable": True}

    def __init__(self, **kwargs):
        self.env = RoundUpEnv(**kwargs)
        self.render_mode = self.env.render_mode
        self.possible_agents = [AGENT_NAME.format(i) for i in range(self.env.num_drones)]
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        self._obs_space = spaces.Dict({k: _row_space(s) for k, s in self.env.observation_space.spaces.items()})
        self._act_space = _row_space(self.env.action_space)

    # PettingZoo asks for the same space object on every call; these return the one built in __init__,
    # so no lru_cache is needed (on a method it would also keep every env alive in a class-wide cache).
    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def _split(self, joint: dict, agents: list[str]) -> dict:
        return {a: {k: v[self._index[a]] for k, v in joint.items()} for a in agents}

    def _agent_info(self, info: dict, agents: list[str]) -> dict:
        keys = ("distance_to_target", "obstacle_clearance", "neighbor_distance", "specific_thrust", "crashed", "crash_kind")
        return {a: {k: info[k][self._index[a]] for k in keys} | {"rounded_up": info["rounded_up"]} for a in agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.agents = [a for a in self.possible_agents if info["present"][self._index[a]]]
        return self._split(obs, self.agents), self._agent_info(info, self.agents)

    def step(self, actions: dict):
        joint = np.zeros(self.env.action_space.shape, dtype=np.float32)
        for agent, action in actions.items():
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            if agent in self.agents:
                joint[self._index[agent]] = action
        obs, _, terminated, truncated, info = self.env.step(joint)
        live = self.agents
        rewards = {a: float(info["agent_rewards"][self._index[a]]) for a in live}
        terminations = {a: bool(terminated or info["crashed"][self._index[a]]) for a in live}
        truncations = {a: bool(truncated) for a in live}
        observations = self._split(obs, live)
        infos = self._agent_info(info, live)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def get_state(self) -> dict:
        """The joint env's state (RoundUpEnv.get_state) and which agents still fly."""
        return {"env": self.env.get_state(), "agents": list(self.agents)}

    def set_state(self, state: dict) -> None:
        """Into a parallel env of the same keywords: it flies on exactly as the one it came from would."""
        self.env.set_state(state["env"])
        self.agents = list(state["agents"])

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()

    @property
    def unwrapped(self):
        return self.env
