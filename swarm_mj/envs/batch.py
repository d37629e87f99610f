"""The round-up task over B worlds at once: the one place where sim (MuJoCo) and task (pure functions)
meet. The single env (`RoundUpEnv`) is a batch of one; the vector env (`RoundUpVectorEnv`) is a batch
of B. Each step applies the actions, moves the targets, advances the physics, detects crashes, then
computes the reward terms, the observations and the round-up state from the new positions, as arrays
shaped (B, N, ...). Only layouts (at reset), moving targets and the cameras go world by world.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from swarm_mj.constants import CRASH_DRONE, CRASH_FLOOR, CRASH_NONE, CRASH_OBSTACLE, CRASH_REGION
from swarm_mj.config import EnvConfig
from swarm_mj.depth_map import DepthMap, remapped
from swarm_mj.sim.simulator import BatchSimulator
from swarm_mj.task import geometry, target_motion
from swarm_mj.task.layouts import layout_from_options, random_layout
from swarm_mj.task.mission import mission_obstacles, ring_slot_offsets, route_corners
from swarm_mj.task.observations import OBS_LIMIT, proprio_dim, proprio_from_state, state_dim, state_observation
from swarm_mj.task.reward import TERM_NAMES, reward_terms, total_reward
from swarm_mj.task.success import RoundUpTracker

KNOWN_TRAJECTORIES = ("line", "circle", "figure8")
# m: absent drones and obstacles (EnvConfig.swarm_size_mix, obstacle_count_mix) stand this far out on
# both axes, beyond every camera, and so read in `state` exactly as a missing one does (the far corner)
PARKING = 1e3
BATCH_ARRAYS = ("crashed", "crash_kind", "present", "slot_offset", "steps")  # get_state()'s per-world arrays


def swarm_spaces(cfg: EnvConfig) -> tuple[spaces.Dict, spaces.Box]:
    """One world's observation and action spaces: a row per drone."""
    n = cfg.num_drones
    obs = {"state": spaces.Box(-OBS_LIMIT, OBS_LIMIT, (n, state_dim(cfg)), np.float32)}
    if cfg.observation == "pixels":
        obs["proprio"] = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (n, proprio_dim(cfg)), np.float32)
        gray_w, depth_w = cfg.image_widths
        obs["gray"] = spaces.Box(0, 255, (n, cfg.gray_hw[0], gray_w), np.uint8)
        obs["depth"] = spaces.Box(0, 255, (n, cfg.depth_hw[0], depth_w), np.uint8)
    return spaces.Dict(obs), spaces.Box(-1.0, 1.0, (n, 2), np.float32)


class RoundUpBatch:
    def __init__(self, cfg: EnvConfig, num_worlds: int = 1, sim: BatchSimulator | None = None, threads: int = 1):
        self.config = cfg
        self.sim = sim if sim is not None else BatchSimulator(cfg, num_worlds, threads)
        self.num_worlds = b = self.sim.num_worlds
        self.num_drones = n = cfg.num_drones
        self.observation_space, self.action_space = swarm_spaces(cfg)
        self.cameras = None
        self.frames: tuple[np.ndarray, np.ndarray] | None = None  # each world's last (gray, depth)
        if cfg.observation == "pixels":
            # Imported here so that state-only envs never create a GL context.
            from swarm_mj.sim.cameras import DroneCameras

            self.cameras = DroneCameras(self.sim.model, cfg.gray_hw, cfg.depth_hw, cfg.depth_max,
                                        plain_floor=cfg.camera_floor == "plain")
            self.frames = (np.zeros((b, *self.observation_space["gray"].shape), np.uint8),
                           np.zeros((b, *self.observation_space["depth"].shape), np.uint8))
        self.tracker = RoundUpTracker(cfg.d_goal, cfg.hold_steps, (b,))
        self.crashed = np.zeros((b, n), dtype=bool)
        self.crash_kind = np.zeros((b, n), dtype=np.int64)
        self.present = np.ones((b, n), dtype=bool)  # drones flying this episode (swarm_size_mix draws how many)
        self.slot_offset = np.zeros((b, n, 2))  # each drone's mission slot minus the target (mission_slots)
        # mission_route: each world's obstacles the route is planned round and those grown (None: plan afresh), and
        # with route_map="depth" the map its drones' depth cameras have built this episode
        self.route_map: list[tuple[np.ndarray, object] | None] = [None] * b
        self.depth_maps = [DepthMap(cfg) for _ in range(b)] if cfg.mission_route and cfg.route_map == "depth" else None
        self.trajectory: list[target_motion.KnownTrajectory | None] = [None] * b
        self.trajectory_kind: list[str | None] = [None] * b
        self.scenario: list[str] = [cfg.scenario] * b  # each world's current episode's (scenario_mix draws it)
        self.steps = np.zeros(b, dtype=np.int64)

    # -- reset ------------------------------------------------------------------------------------------
    def reset(self, worlds: np.ndarray, rngs: list[np.random.Generator], options: dict | None = None):
        """Start a new episode in each listed world, drawn from that world's generator. Returns their
        observations and infos, batched over the listed worlds."""
        worlds = np.asarray(worlds, dtype=np.int64)
        for w in worlds:
            self._reset_world(int(w), rngs[w], options)
        return self.observe(worlds, self._measure(worlds), np.zeros((len(worlds), self.num_drones)), {},
                            np.zeros(len(worlds), bool), np.ones(len(worlds), bool))

    def _reset_world(self, w: int, rng: np.random.Generator, options: dict | None) -> None:
        cfg = self.config
        if cfg.scenario_mix:  # drawn only with a mix, so a plain scenario's episodes stay as they were
            self.scenario[w] = cfg.scenario_mix[rng.integers(len(cfg.scenario_mix))]
        kind = self.trajectory_kind[w] = self._pick_trajectory(rng, self.scenario[w])
        path = target_motion.trajectory_path(kind, cfg) if kind else None
        layout = layout_from_options(options, rng, cfg, path) if options else random_layout(rng, cfg, path)
        to_target = layout.target[None, :] - layout.drones
        heading = np.arctan2(to_target[:, 1], to_target[:, 0])
        drones, obstacles = self._sit_out(w, rng, layout.drones, layout.obstacles)
        target_xy, target_velocity = layout.target.astype(np.float64), np.zeros(2)
        self.trajectory[w] = None
        if kind:
            self.trajectory[w] = target_motion.KnownTrajectory(kind, layout.target, layout.approach_angle, cfg)
            target_xy, target_velocity = self.trajectory[w].state(0)
        self.sim.reset(w, drones, obstacles, target_xy, heading)
        self.sim.set_target(w, target_xy, target_velocity)
        if cfg.mission_slots:
            self.slot_offset[w] = ring_slot_offsets(cfg, drones, target_xy, obstacles, self.present[w])
        self.crashed[w] = False
        self.crash_kind[w] = CRASH_NONE
        self.tracker.reset(w)
        self.steps[w] = 0
        self.route_map[w] = None
        if self.depth_maps is not None:
            self.depth_maps[w].reset()

    def _sit_out(self, w: int, rng: np.random.Generator, drones: np.ndarray, obstacles: np.ndarray):
        """The layout's drones and obstacles with those this episode's mixes leave out parked: the first n
        drones fly (swarm_size_mix), the first m obstacles stand (obstacle_count_mix); drawn only with a
        mix, so that plain episodes stay as they were. Parked drones are 3 m apart, obstacles 5 m, 20 m
        beyond the drones."""
        cfg = self.config
        if cfg.swarm_size_mix:
            self.present[w] = np.arange(self.num_drones) < cfg.swarm_size_mix[rng.integers(len(cfg.swarm_size_mix))]
            parked = PARKING + np.column_stack([3.0 * np.arange(self.num_drones), np.zeros(self.num_drones)])
            drones = np.where(self.present[w][:, None], drones, parked)
        if cfg.obstacle_count_mix:
            m = len(obstacles)
            standing = np.arange(m) < cfg.obstacle_count_mix[rng.integers(len(cfg.obstacle_count_mix))]
            parked = PARKING + np.column_stack([5.0 * np.arange(m), np.full(m, 20.0)])
            obstacles = np.where(standing[:, None], obstacles, parked)
        return drones, obstacles

    def _pick_trajectory(self, rng: np.random.Generator, scenario: str) -> str | None:
        if scenario != "dynamic":
            return None
        if self.config.trajectory == "random":
            return KNOWN_TRAJECTORIES[rng.integers(len(KNOWN_TRAJECTORIES))]
        return self.config.trajectory

    # -- state ------------------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Copies of everything the next step reads: the simulator's state, each world's episode (its
        step, crashes, drones flying, mission slots, target path, capture hold) and the last frames. A
        batch of the same config and number of worlds given it by set_state() flies on exactly as this
        one would."""
        arrays = {name: getattr(self, name).copy() for name in BATCH_ARRAYS}
        return {"sim": self.sim.get_state(), **arrays, "held": self.tracker.held.copy(),
                "any_crash": self.tracker.any_crash.copy(), "scenario": list(self.scenario),
                "trajectory": [None if t is None else t.args() for t in self.trajectory],
                "frames": None if self.frames is None else tuple(f.copy() for f in self.frames),
                "route_planned": [None if r is None else r[0].copy() for r in self.route_map],
                "depth_maps": None if self.depth_maps is None else [(m.sums.copy(), m.weights.copy())
                                                                     for m in self.depth_maps]}

    def set_state(self, state: dict) -> None:
        if len(state["scenario"]) != self.num_worlds:
            raise ValueError(f"a saved state of {len(state['scenario'])} worlds is not allowed here; this env has "
                             f"{self.num_worlds}")
        self.sim.set_state(state["sim"])
        for name in BATCH_ARRAYS:
            getattr(self, name)[:] = state[name]
        self.tracker.held[:], self.tracker.any_crash[:] = state["held"], state["any_crash"]
        self.scenario = list(state["scenario"])
        self.trajectory = [None if args is None else target_motion.KnownTrajectory(*args, self.config)
                           for args in state["trajectory"]]
        self.trajectory_kind = [None if args is None else args[0] for args in state["trajectory"]]
        if self.frames is not None:
            for mine, saved in zip(self.frames, state["frames"]):
                mine[:] = saved
        # The route's grown obstacles are rebuilt from what was planned round; the depth maps are restored as built.
        self.route_map = [None if planned is None else (planned, mission_obstacles(self.config, planned))
                          for planned in state.get("route_planned", [None] * self.num_worlds)]
        if self.depth_maps is not None:
            for m, (sums, weights) in zip(self.depth_maps, state["depth_maps"]):
                m.sums, m.weights = sums.copy(), weights.copy()

    # -- step -------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray):
        """Advance every world one control step with actions (B, N, 2) in [-1, 1]. Returns observations,
        team rewards (B,), terminated (B,), truncated (B,) and infos, all batched over the worlds."""
        cfg = self.config
        accel = self._check_actions(actions) * cfg.a_max
        was_active = ~self.crashed & self.present
        accel[~was_active] = 0.0
        self._move_targets()
        self.sim.step(accel, was_active)
        self.steps += 1
        self._detect_crashes(was_active)
        every = np.arange(self.num_worlds)
        m = self._measure(every)
        terms = reward_terms(m["distance_to_target"], m["heading_deg"], m["obstacle_clearance"],
                             m["neighbor_distance"], m["speed"], cfg.d_goal)
        # A drone that crashed on an earlier step is out: it earns nothing any more.
        terms = {name: np.where(was_active, value, 0.0) for name, value in terms.items()}
        rewards = total_reward(terms)
        rounded_up = self.tracker.update(m["distance_to_target"], self.crashed, self.present)
        terminated = rounded_up | (self.crashed | ~self.present).all(axis=-1)
        truncated = (self.steps >= cfg.max_steps) & ~terminated
        # The last frame is always fresh: a round-up or truncation bootstraps from it.
        render = terminated | truncated | (self.steps % cfg.render_every == 0)
        obs, info = self.observe(every, m, rewards, terms, rounded_up, render)
        return obs, rewards.sum(axis=-1), terminated, truncated, info

    def _check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        expected = (self.num_worlds, *self.action_space.shape)
        if a.shape != expected:
            raise ValueError(f"action shape {a.shape} is not allowed; expected {expected} (worlds, num_drones, 2)"
                             if self.num_worlds > 1 else
                             f"action shape {a.shape[1:]} is not allowed; expected {self.action_space.shape} "
                             "(num_drones, 2)")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or inf: {a.tolist()}; expected finite values in [-1, 1]")
        return np.clip(a, -1.0, 1.0)

    def _move_targets(self) -> None:
        cfg, sim = self.config, self.sim
        for w, trajectory in enumerate(self.trajectory):
            if trajectory is not None:
                sim.set_target(w, *trajectory.state(int(self.steps[w]) + 1))
            elif self.scenario[w] == "evasive":
                velocity = target_motion.evasive_velocity(sim.target_xy[w], sim.positions[w, :, :2],
                                                          ~self.crashed[w] & self.present[w],
                                                          sim.obstacle_xy[w], cfg)
                xy = np.clip(sim.target_xy[w] + velocity * cfg.dt, cfg.region_low, cfg.region_high)
                sim.set_target(w, xy, velocity)

    def _detect_crashes(self, was_active: np.ndarray) -> None:
        drone_hit, obstacle_hit, floor_hit = self.sim.contacts
        cfg = self.config
        out = geometry.outside_region(self.sim.positions[..., :2], cfg.region_low, cfg.region_high)
        # One kind per crash, most specific first: an obstacle hit that also grazes a drone is an obstacle crash.
        kind = np.where(obstacle_hit, CRASH_OBSTACLE, np.where(drone_hit, CRASH_DRONE, np.where(
            floor_hit, CRASH_FLOOR, np.where(out, CRASH_REGION, CRASH_NONE))))
        new = was_active & (kind != CRASH_NONE)
        self.crash_kind[new] = kind[new]
        self.crashed |= new

    # -- observation ------------------------------------------------------------------------------------
    def _measure(self, worlds: np.ndarray) -> dict[str, np.ndarray]:
        """Per-drone geometry of the listed worlds' current state, shared by the reward, the tracker and info."""
        cfg, sim = self.config, self.sim
        xy, vel, target = sim.positions[worlds, :, :2], sim.velocities[worlds, :, :2], sim.target_xy[worlds]
        return geometry.drone_geometry(xy, vel, target, sim.obstacle_xy[worlds], cfg.obstacle_radius)

    def _route_corners(self, worlds: np.ndarray, drone_xy: np.ndarray, slot_xy: np.ndarray) -> np.ndarray:
        """(W, N, 2) each drone's route's next corner (EnvConfig.mission_route), round the field's obstacles (grown
        once an episode) or round its depth map (grown again when an obstacle is added or an estimate has moved
        depth_map.REMAP, as the mapped planner replans)."""
        corners = np.empty_like(drone_xy)
        for k, w in enumerate(worlds):
            planned = None if self.route_map[w] is None else self.route_map[w][0]
            if self.depth_maps is None:
                stale, layout = planned is None, self.sim.obstacle_xy[w]
            else:
                layout = self.depth_maps[w].centres
                stale = remapped(planned, layout)
            if stale:
                self.route_map[w] = (layout.copy(), mission_obstacles(self.config, layout))
            flying = self.present[w] & ~self.crashed[w]
            corners[k] = route_corners(self.route_map[w][1], drone_xy[k], slot_xy[k], flying)
        return corners

    def observe(self, worlds: np.ndarray, m: dict, rewards: np.ndarray, terms: dict, rounded_up: np.ndarray,
                render: np.ndarray):
        """Observations and infos of the listed worlds; their cameras render where `render` is set."""
        cfg, sim = self.config, self.sim
        pos, vel = sim.positions[worlds], sim.velocities[worlds]
        if self.cameras is not None:  # drawn first: a route round the depth map reads the fresh frames
            gray, depth = self.frames
            for w in worlds[render]:  # absent and crashed drones' cameras are off: their images are 0
                flying = self.present[w] & ~self.crashed[w]
                gray[w], depth[w] = self.cameras.render(sim.worlds.datas[w], None if flying.all() else flying)
                if self.depth_maps is not None:
                    self.depth_maps[w].update(depth[w][flying], sim.positions[w][flying, :2], sim.yaw[w][flying])
        slot_xy = sim.target_xy[worlds][:, None, :] + self.slot_offset[worlds] if cfg.mission_slots else None
        corner_xy = self._route_corners(worlds, pos[..., :2], slot_xy) if cfg.mission_route else None
        state = state_observation(cfg, pos[..., :2], vel[..., :2], sim.target_xy[worlds], sim.target_velocity[worlds],
                                  sim.obstacle_xy[worlds], sim.yaw[worlds], absent=~self.present[worlds], slot_xy=slot_xy,
                                  corner_xy=corner_xy)
        obs = {"state": state}
        if self.cameras is not None:
            obs["proprio"] = proprio_from_state(state, cfg)
            obs["gray"], obs["depth"] = gray[worlds], depth[worlds]
        zeros = np.zeros(pos.shape[:-1])
        target = np.concatenate([sim.target_xy[worlds], np.full((len(worlds), 1), cfg.altitude)], axis=-1)
        info = {
            "agent_rewards": np.asarray(rewards, dtype=np.float64),
            "reward_terms": terms if terms else {name: zeros.copy() for name in TERM_NAMES},
            "positions": pos.copy(),
            "velocities": vel.copy(),
            "target_position": target,
            "target_velocity": sim.target_velocity[worlds].copy(),
            "crashed": self.crashed[worlds],
            "crash_kind": self.crash_kind[worlds],
            "present": self.present[worlds].copy(),
            "rounded_up": np.asarray(rounded_up, dtype=bool),
            "distance_to_target": m["distance_to_target"],
            "obstacle_clearance": m["obstacle_clearance"],
            "neighbor_distance": m["neighbor_distance"],
            "specific_thrust": sim.specific_thrust[worlds],
        }
        return obs, info

    def close(self) -> None:
        self.sim.worlds.close()
        if self.cameras is not None:
            self.cameras.close()
        self.cameras = None
