"""The joint Gymnasium env: all drones of the swarm in one env, one row of the action per drone.

Sim (MuJoCo) and task (pure functions) meet here and nowhere else: each step applies the actions,
moves the target, advances the physics, detects crashes, then computes the reward terms, the
observations and the round-up state from the new positions.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from swarm_mj.config import EnvConfig
from swarm_mj.sim.simulator import Simulator
from swarm_mj.task import geometry, target_motion
from swarm_mj.task.layouts import Layout, layout_from_options, random_layout
from swarm_mj.task.observations import OBS_LIMIT, proprio_dim, proprio_from_state, state_dim, state_observation
from swarm_mj.task.reward import TERM_NAMES, reward_terms, total_reward
from swarm_mj.task.success import RoundUpTracker

# crash_kind codes in info
CRASH_NONE, CRASH_OBSTACLE, CRASH_DRONE, CRASH_FLOOR, CRASH_REGION = 0, 1, 2, 3, 4
KNOWN_TRAJECTORIES = ("line", "circle", "figure8")


class RoundUpEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, **kwargs):
        self.config = cfg = EnvConfig(**kwargs)
        self.render_mode = cfg.render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / cfg.dt))}
        self.depth_max = cfg.depth_max
        self.num_drones = n = cfg.num_drones
        self.sim = Simulator(cfg)
        self.cameras = None
        self.frames: tuple[np.ndarray, np.ndarray] | None = None  # the last rendered (gray, depth)
        if cfg.observation == "pixels":
            # Imported here so that state-only envs never create a GL context.
            from swarm_mj.sim.cameras import DroneCameras

            self.cameras = DroneCameras(self.sim.model, cfg.gray_hw, cfg.depth_hw, cfg.depth_max)
        self._overview = None
        obs = {"state": spaces.Box(-OBS_LIMIT, OBS_LIMIT, (n, state_dim(cfg)), np.float32)}
        if cfg.observation == "pixels":
            obs["proprio"] = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (n, proprio_dim(cfg)), np.float32)
            gray_w, depth_w = cfg.image_widths
            obs["gray"] = spaces.Box(0, 255, (n, cfg.gray_hw[0], gray_w), np.uint8)
            obs["depth"] = spaces.Box(0, 255, (n, cfg.depth_hw[0], depth_w), np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (n, 2), np.float32)
        self.tracker = RoundUpTracker(cfg.d_goal, cfg.hold_steps)
        self.crashed = np.zeros(n, dtype=bool)
        self.crash_kind = np.zeros(n, dtype=np.int64)
        self.target_xy = np.zeros(2)
        self.target_velocity = np.zeros(2)
        self.trajectory: target_motion.KnownTrajectory | None = None
        self.trajectory_kind: str | None = None
        self.steps = 0

    # -- physics accessors the evaluation and the APF controller read --------------------------------
    @property
    def model(self):
        return self.sim.model

    @property
    def data(self):
        return self.sim.data

    @property
    def obstacle_xy(self) -> np.ndarray:
        return self.sim.obstacle_xy

    # -- reset / step -------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        cfg = self.config
        self.trajectory_kind = self._pick_trajectory()
        path = target_motion.trajectory_path(self.trajectory_kind, cfg) if self.trajectory_kind else None
        if options:
            layout = layout_from_options(options, self.np_random, cfg, path)
        else:
            layout = random_layout(self.np_random, cfg, path)
        self._start_target(layout)
        to_target = layout.target[None, :] - layout.drones
        heading = np.arctan2(to_target[:, 1], to_target[:, 0])
        self.sim.reset(layout.drones, layout.obstacles, self.target_xy, heading)
        self.crashed[:] = False
        self.crash_kind[:] = CRASH_NONE
        self.tracker.reset()
        self.steps = 0
        obs, info = self._observe(self._measure(), np.zeros(self.num_drones), {}, rounded_up=False, render=True)
        return obs, info

    def _pick_trajectory(self) -> str | None:
        if self.config.scenario != "dynamic":
            return None
        if self.config.trajectory == "random":
            return KNOWN_TRAJECTORIES[self.np_random.integers(len(KNOWN_TRAJECTORIES))]
        return self.config.trajectory

    def _start_target(self, layout: Layout) -> None:
        self.target_xy = layout.target.astype(np.float64).copy()
        self.target_velocity = np.zeros(2)
        self.trajectory = None
        if self.trajectory_kind:
            self.trajectory = target_motion.KnownTrajectory(self.trajectory_kind, layout.target, layout.approach_angle,
                                                            self.config)
            self.target_xy, self.target_velocity = self.trajectory.state(0)

    def step(self, action):
        accel = self._check_action(action) * self.config.a_max
        was_active = ~self.crashed
        accel[~was_active] = 0.0
        self._move_target()
        self.sim.step(accel, was_active)
        self.steps += 1
        self._detect_crashes(was_active)
        m = self._measure()
        terms = reward_terms(m["distance_to_target"], m["heading_deg"], m["obstacle_clearance"],
                             m["neighbor_distance"], m["speed"], self.config.d_goal)
        # A drone that crashed on an earlier step is out: it earns nothing any more.
        terms = {name: np.where(was_active, value, 0.0) for name, value in terms.items()}
        rewards = total_reward(terms)
        rounded_up = self.tracker.update(m["distance_to_target"][was_active], self.crashed)
        terminated = bool(rounded_up or self.crashed.all())
        truncated = bool(self.steps >= self.config.max_steps and not terminated)
        # The last frame is always fresh: a round-up or truncation bootstraps from it.
        render = terminated or truncated or self.steps % self.config.render_every == 0
        obs, info = self._observe(m, rewards, terms, rounded_up, render)
        return obs, float(rewards.sum()), terminated, truncated, info

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action shape {a.shape} is not allowed; expected {self.action_space.shape} (num_drones, 2)")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or inf: {a.tolist()}; expected finite values in [-1, 1]")
        return np.clip(a, -1.0, 1.0)

    def _move_target(self) -> None:
        cfg = self.config
        if self.trajectory is not None:
            self.target_xy, self.target_velocity = self.trajectory.state(self.steps + 1)
        elif cfg.scenario == "evasive":
            drones = self.sim.positions[:, :2]
            self.target_velocity = target_motion.evasive_velocity(self.target_xy, drones, ~self.crashed, self.obstacle_xy, cfg)
            self.target_xy = np.clip(self.target_xy + self.target_velocity * cfg.dt, cfg.region_low, cfg.region_high)
        self.sim.set_target(self.target_xy, self.target_velocity)

    def _detect_crashes(self, was_active: np.ndarray) -> None:
        drone_hit, obstacle_hit, floor_hit = self.sim.contacts()
        cfg = self.config
        out = geometry.outside_region(self.sim.positions[:, :2], cfg.region_low, cfg.region_high)
        # One kind per crash, most specific first: an obstacle hit that also grazes a drone is an obstacle crash.
        kind = np.select([obstacle_hit, drone_hit, floor_hit, out],
                         [CRASH_OBSTACLE, CRASH_DRONE, CRASH_FLOOR, CRASH_REGION], CRASH_NONE)
        new = was_active & (kind != CRASH_NONE)
        self.crash_kind[new] = kind[new]
        self.crashed |= new

    def _measure(self) -> dict[str, np.ndarray]:
        """Per-drone geometry of the current state, shared by the reward, the tracker and info."""
        cfg = self.config
        xy, vel = self.sim.positions[:, :2], self.sim.velocities[:, :2]
        return {
            "distance_to_target": geometry.distance_to_target(xy, self.target_xy),
            "heading_deg": geometry.heading_angle_deg(vel, xy, self.target_xy),
            "obstacle_clearance": geometry.obstacle_clearance(xy, self.obstacle_xy, cfg.obstacle_radius),
            "neighbor_distance": geometry.neighbor_distance(xy),
            "speed": np.linalg.norm(vel, axis=1),
        }

    def _observe(self, m: dict, rewards: np.ndarray, terms: dict, rounded_up: bool, render: bool):
        cfg = self.config
        pos, vel = self.sim.positions, self.sim.velocities
        state = state_observation(cfg, pos[:, :2], vel[:, :2], self.target_xy, self.target_velocity, self.obstacle_xy,
                                  self.sim.yaw)
        obs = {"state": state}
        if self.cameras is not None:
            obs["proprio"] = proprio_from_state(state, cfg)
            if render:
                self.frames = self.cameras.render(self.sim.data)
            obs["gray"], obs["depth"] = (frame.copy() for frame in self.frames)
        zeros = np.zeros(self.num_drones)
        info = {
            "agent_rewards": np.asarray(rewards, dtype=np.float64),
            "reward_terms": terms or {name: zeros.copy() for name in TERM_NAMES},
            "positions": pos.copy(),
            "velocities": vel.copy(),
            "target_position": np.array([*self.target_xy, cfg.altitude]),
            "target_velocity": self.target_velocity.copy(),
            "crashed": self.crashed.copy(),
            "crash_kind": self.crash_kind.copy(),
            "rounded_up": bool(rounded_up),
            "distance_to_target": m["distance_to_target"],
            "obstacle_clearance": m["obstacle_clearance"],
            "neighbor_distance": m["neighbor_distance"],
            "specific_thrust": self.sim.specific_thrust.copy(),
        }
        return obs, info

    # -- rendering ----------------------------------------------------------------------------------
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._overview is None:
            from swarm_mj.sim.cameras import OverviewRenderer

            self._overview = OverviewRenderer(self.sim.model)
        return self._overview.render(self.sim.data)

    def close(self):
        for renderer in (self.cameras, self._overview):
            if renderer is not None:
                renderer.close()
        self.cameras = self._overview = None
