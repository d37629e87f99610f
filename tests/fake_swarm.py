"""A tiny stand-in for swarm_mj/RoundUp-v0 with the same spaces and info contract, for fast tests.

Drones are points in [-1, 1]^2 that move by 0.1 * action; the target sits at the origin. Reward per
drone: minus its distance to the target, -30 on crashing. A drone leaving the box crashes (frozen, out of the episode);
all drones within 0.2 of the target is a round-up (terminated)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class FakeSwarmEnv(gym.Env):
    def __init__(self, num_drones: int = 3, observation: str = "state", max_steps: int = 20,
                 camera_size=(16, 16), **_ignored) -> None:
        self.n, self.max_steps, self.pixels = num_drones, max_steps, observation == "pixels"
        h, w = camera_size
        spaces = {"state": gym.spaces.Box(-5.0, 5.0, (self.n, 18), np.float32)}
        if self.pixels:
            spaces.update(proprio=gym.spaces.Box(-5.0, 5.0, (self.n, 8), np.float32),
                          gray=gym.spaces.Box(0, 255, (self.n, h, w), np.uint8),
                          depth=gym.spaces.Box(0, 255, (self.n, h, w), np.uint8))
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.n, 2), np.float32)
        self.hw = (h, w)

    def _obs(self) -> dict[str, np.ndarray]:
        state = np.zeros((self.n, 18), np.float32)
        state[:, :2] = self.pos
        state[:, 2] = self.t / self.max_steps  # makes every frame distinct (alignment tests read it)
        obs = {"state": state}
        if self.pixels:
            obs["proprio"] = state[:, :8].copy()
            code = (self.t % 256) * np.ones((self.n, *self.hw), np.uint8)
            obs["gray"], obs["depth"] = code, (255 - code).astype(np.uint8)
        return obs

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-0.8, 0.8, (self.n, 2)).astype(np.float32)
        self.crashed = np.zeros(self.n, bool)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        move = 0.1 * np.clip(np.asarray(action, np.float32), -1, 1)
        self.pos = np.where(self.crashed[:, None], self.pos, self.pos + move)
        new_crash = ~self.crashed & (np.abs(self.pos).max(axis=1) > 1.0)
        self.crashed |= new_crash
        dist = np.linalg.norm(self.pos, axis=1)
        # A crash costs more than any episode of hovering, so crashing is never the learnt shortcut.
        rewards = np.where(new_crash, -30.0, np.where(self.crashed, 0.0, -dist))
        rounded_up = bool((dist < 0.2).all() and not self.crashed.any())
        terminated = rounded_up or bool(self.crashed.all())
        info = {"agent_rewards": rewards, "crashed": self.crashed.copy(), "rounded_up": rounded_up,
                "reward_terms": {"goal": rewards}}
        return self._obs(), float(rewards.sum()), terminated, self.t >= self.max_steps, info


if "FakeSwarm-v0" not in gym.registry:
    gym.register("FakeSwarm-v0", entry_point="fake_swarm:FakeSwarmEnv")
