"""The joint Gymnasium env: all drones of the swarm in one env, one row of the action per drone.

It is a batch of one world (swarm_mj.envs.batch.RoundUpBatch): the task's logic lives there, shared
with the vector env, so world 0 of a batch and this env fly the same episodes for the same seeds.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.envs.batch import (CRASH_DRONE, CRASH_FLOOR, CRASH_NONE, CRASH_OBSTACLE, CRASH_REGION,  # noqa: F401
                                 KNOWN_TRAJECTORIES, RoundUpBatch)
from swarm_mj.sim.simulator import Simulator

FIRST = np.zeros(1, dtype=np.int64)  # the one world's index


def first_world(batched: dict) -> dict:
    """A batch-of-one's obs or info as the single env returns it (scalars as Python values)."""
    out = {}
    for key, value in batched.items():
        if isinstance(value, dict):
            out[key] = first_world(value)
        else:
            out[key] = value[0].item() if value.ndim == 1 and value.dtype == bool else value[0]
    return out


class RoundUpEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, **kwargs):
        self.config = cfg = EnvConfig(**kwargs)
        self.render_mode = cfg.render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / cfg.dt))}
        self.depth_max = cfg.depth_max
        self.num_drones = cfg.num_drones
        self.sim = Simulator(cfg)
        self.batch = RoundUpBatch(cfg, sim=self.sim.batch)
        self.observation_space, self.action_space = self.batch.observation_space, self.batch.action_space
        self._overview = None

    # -- physics and task state the evaluation, the APF controller and the videos read -----------------
    @property
    def model(self):
        return self.sim.model

    @property
    def data(self):
        return self.sim.data

    @property
    def obstacle_xy(self) -> np.ndarray:
        return self.sim.obstacle_xy

    @property
    def target_xy(self) -> np.ndarray:
        return self.sim.target_xy

    @property
    def target_velocity(self) -> np.ndarray:
        return self.sim.target_velocity

    @property
    def crashed(self) -> np.ndarray:
        return self.batch.crashed[0]

    @property
    def present(self) -> np.ndarray:
        """(N,) the drones flying this episode (all but with `swarm_size_mix`)."""
        return self.batch.present[0]

    @property
    def slot_offsets(self) -> np.ndarray:
        """(N, 2) each drone's mission slot minus the target's position (EnvConfig.mission_slots; else 0)."""
        return self.batch.slot_offset[0]

    @property
    def crash_kind(self) -> np.ndarray:
        return self.batch.crash_kind[0]

    @property
    def trajectory(self):
        return self.batch.trajectory[0]

    @property
    def trajectory_kind(self) -> str | None:
        return self.batch.trajectory_kind[0]

    @property
    def steps(self) -> int:
        return int(self.batch.steps[0])

    @property
    def cameras(self):
        return self.batch.cameras

    @property
    def frames(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last rendered (gray, depth)."""
        return None if self.batch.frames is None else (self.batch.frames[0][0], self.batch.frames[1][0])

    # -- reset / step -------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.batch.reset(FIRST, [self.np_random], options)
        return first_world(obs), first_world(info)

    def step(self, action):
        action = np.asarray(action)
        obs, reward, terminated, truncated, info = self.batch.step(action[None])
        return first_world(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]), first_world(info)

    # -- state --------------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything the next step and the next reset read (RoundUpBatch.get_state and this env's
        generator), so that an env of the same keywords given it by set_state() flies on exactly as
        this one would: how a training run stopped mid-episode goes on (swarm_mj.training.loop_state)."""
        if self._np_random is None:
            raise RuntimeError("get_state() before the first reset() is not allowed: there is no episode yet")
        return {"batch": self.batch.get_state(), "np_random": self.np_random.bit_generator.state}

    def set_state(self, state: dict) -> None:
        self.batch.set_state(state["batch"])
        rng = self._np_random or np.random.Generator(np.random.PCG64())  # gymnasium's seeding uses PCG64
        rng.bit_generator.state = state["np_random"]
        self._np_random = rng

    @property
    def episode_state(self) -> dict | None:
        """get_state() as an attribute (None before the first reset), set_state() as its setter: what a
        Gymnasium vector env's get_attr / set_attr reach, also in an AsyncVectorEnv's worker processes."""
        return None if self._np_random is None else self.get_state()

    @episode_state.setter
    def episode_state(self, state: dict) -> None:
        self.set_state(state)

    # -- rendering ----------------------------------------------------------------------------------
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._overview is None:
            from swarm_mj.sim.cameras import OverviewRenderer

            self._overview = OverviewRenderer(self.sim.model)
        return self._overview.render(self.sim.data)

    def close(self):
        self.batch.close()
        if self._overview is not None:
            self._overview.close()
        self._overview = None
