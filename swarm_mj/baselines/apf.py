"""Scripted, non-learning reference controllers: an artificial potential field (APF) and a random floor.

APFController is *privileged*: it reads every drone's position and velocity, the target and the obstacle
centres straight from the MuJoCo state of the unwrapped env each step instead of from the observation.
That is fine for a reference (it shows what a hand-tuned controller with perfect knowledge achieves), but
its numbers are not comparable to an observation-limited policy's in what they assume.

The field, per drone (pure function `apf_actions`):
  - each drone owns a slot on a ring of radius `ring_radius` (< d_goal, with margin) around the target;
    slots are 360/N apart, and the ring phase and drone-to-slot assignment minimise total travel
    (brute force over permutations for N <= 7, the Hungarian method beyond), fixed per episode so drones
    do not swap targets mid-flight; a travel-minimising assignment never crosses two drones' paths;
  - a desired velocity: target velocity (feed-forward, so a moving ring is tracked) + P-term to the slot,
    plus repulsive velocities from obstacle surfaces, other drones and the region edge; obstacle
    repulsion has a tangential part so a drone directly behind a cylinder slides around it instead of
    stalling in the potential's local minimum;
  - the action is a velocity-tracking acceleration k_v (v_des - v), which is what damps it to rest,
    divided by a_max and clipped to [-1, 1].
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from scipy.optimize import linear_sum_assignment

from swarm_mj.constants import DRONE_PREFIX, TARGET_BODY


@dataclass(frozen=True)
class APFGains:
    ring_radius: float = 1.4
    k_p: float = 1.2  # 1/s, slot error -> desired speed
    k_v: float = 3.0  # 1/s, velocity error -> acceleration
    v_cap: float = 1.7  # m/s, stays under the reward's 1.8 m/s speed band
    obstacle_range: float = 3.0  # m from the cylinder surface: start bending around it
    obstacle_margin: float = 1.0  # m from the surface: no approaching velocity left
    k_slide: float = 0.5
    k_obstacle: float = 0.5
    drone_range: float = 1.6  # m centre to centre; just under the 1.65 m slot spacing so a settled ring is calm
    k_drone: float = 1.0
    chord_range: float = 0.0
    """> 0: the drone repulsion reaches at most this fraction of the ring's slot spacing, 2 R sin(pi / N) for
    the N drones flying, so one setting rings any swarm size (8 slots on a 1.85 m ring are 1.42 m apart,
    inside a 2.1 m range); 0: drone_range whatever N"""
    edge_range: float = 2.0  # m from the region boundary
    k_edge: float = 1.5


def ring_slots(target_xy: np.ndarray, n: int, radius: float, phase: float) -> np.ndarray:
    angles = phase + 2 * np.pi * np.arange(n) / n
    return target_xy[None, :] + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def assign_slots(pos_xy: np.ndarray, target_xy: np.ndarray, radius: float, phases: int = 24,
                 distance=None) -> np.ndarray:
    """(N,2) slot per drone minimising total distance over ring phase and assignment. `distance(pos (N, 2),
    slots (N, 2)) -> (N, N)` metres: straight lines unless given (swarm_mj.baselines.planner's clear paths)."""
    n = len(pos_xy)
    best, best_cost = None, np.inf
    for phase in np.linspace(0, 2 * np.pi / n, phases, endpoint=False):
        slots = ring_slots(target_xy, n, radius, phase)
        cost = (np.linalg.norm(pos_xy[:, None, :] - slots[None, :, :], axis=-1) if distance is None
                else distance(pos_xy, slots))  # (drone, slot)
        perm = _best_permutation(cost)
        total = cost[np.arange(n), perm].sum()
        if total < best_cost:
            best, best_cost = slots[perm], total
    return best


def _best_permutation(cost: np.ndarray) -> np.ndarray:
    n = len(cost)
    if n <= 7:  # kept for the swarms the published figures flew (the same optimum, ties broken as before)
        perms = np.array(list(itertools.permutations(range(n))))
        return perms[cost[np.arange(n)[None, :], perms].sum(axis=1).argmin()]
    # A greedy cheapest-pair-first assignment crossed paths: 55% and 21 drone-drone crashes in 20 episodes of 8.
    return linear_sum_assignment(cost)[1]


def for_ring(gains: APFGains, flying: int) -> APFGains:
    """The gains for a ring of `flying` slots: chord_range resolved into drone_range."""
    if gains.chord_range <= 0 or flying < 2:
        return gains
    chord = 2 * gains.ring_radius * np.sin(np.pi / flying)
    return replace(gains, drone_range=min(gains.drone_range, gains.chord_range * chord), chord_range=0.0)


def _repulsion(offset: np.ndarray, gap: np.ndarray, rng: float, k: float) -> np.ndarray:
    """Velocity away along `offset` (unit rows) growing as 1/gap - 1/rng inside rng, zero outside."""
    gap = np.maximum(gap, 0.05)
    mag = np.where(gap < rng, k * (1.0 / gap - 1.0 / rng), 0.0)
    return offset * mag[..., None]


def _avoid_obstacles(pos, v_des, to_slot, obstacles, cfg, gains: APFGains) -> np.ndarray:
    """Bend desired velocities around cylinders.

    A purely additive 1/d field loses to the attraction when a drone heads straight at a cylinder, so
    the approaching component of v_des is removed progressively inside the range (fully at
    `obstacle_margin`), a tangential slide toward the slot's side keeps the drone moving, and a 1/d push
    only acts as a last resort inside the margin.
    """
    d = pos[:, None, :] - obstacles[None, :, :]  # (N,M,2)
    dist = np.linalg.norm(d, axis=-1)
    unit = d / np.maximum(dist, 1e-9)[..., None]
    gap = dist - cfg.obstacle_radius
    w = np.clip((gains.obstacle_range - gap) / (gains.obstacle_range - gains.obstacle_margin), 0.0, 1.0)
    tangent = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
    side = np.sign(np.einsum("nmk,nk->nm", tangent, to_slot))
    side = np.where(side == 0, 1.0, side)
    for m in np.argsort(-gap.min(axis=0)):  # nearest obstacle last so its constraint wins
        n, t = unit[:, m], tangent[:, m] * side[:, m, None]
        approach = np.minimum((v_des * n).sum(1), 0.0)
        speed = np.linalg.norm(v_des, axis=1)
        v_des = v_des - (w[:, m] * approach)[:, None] * n + (w[:, m] ** 2 * gains.k_slide * speed)[:, None] * t
    push = _repulsion(unit, gap, gains.obstacle_margin + 0.3, gains.k_obstacle)
    return v_des + push.sum(1)


def apf_actions(pos, vel, slots, target_vel, obstacles, alive, cfg, gains: APFGains = APFGains()) -> np.ndarray:
    """(N,2) normalised accelerations. pos, vel, slots (N,2); obstacles (M,2); alive (N,) bool."""
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    v_des = np.asarray(target_vel, float)[None, :] + gains.k_p * (slots - pos)
    speed = np.linalg.norm(v_des, axis=1, keepdims=True)
    v_des = v_des * np.minimum(1.0, gains.v_cap / np.maximum(speed, 1e-9))
    if len(obstacles):
        v_des = _avoid_obstacles(pos, v_des, slots - pos, np.asarray(obstacles, float), cfg, gains)
    if len(pos) > 1:
        d = pos[:, None, :] - pos[None, :, :]
        dist = np.linalg.norm(d, axis=-1) + np.eye(len(pos)) * 1e6
        unit = d / np.maximum(dist, 1e-9)[..., None]
        push = _repulsion(unit, dist - 2 * cfg.drone_radius, gains.drone_range - 2 * cfg.drone_radius, gains.k_drone)
        push = push * np.asarray(alive, bool)[None, :, None]  # crashed drones stop mattering
        v_des = v_des + push.sum(1)
    for axis in range(2):
        low_gap, high_gap = pos[:, axis] - cfg.region_low, cfg.region_high - pos[:, axis]
        ones = np.ones((len(pos), 1))
        v_des[:, axis] += _repulsion(ones, low_gap, gains.edge_range, gains.k_edge)[:, 0]
        v_des[:, axis] -= _repulsion(ones, high_gap, gains.edge_range, gains.k_edge)[:, 0]
    accel = gains.k_v * (v_des - vel)
    return np.clip(accel / cfg.a_max, -1.0, 1.0)


class APFController:
    """Privileged APF reference with the Policy interface: `act(obs, eval_mode=True) -> (N,2)`.

    Build it from `env.unwrapped`; call `reset()` at each episode start (the evaluator does) so the
    ring assignment is recomputed.
    """

    algo = "apf"
    observation = None  # works under any observation mode: it never reads the observation
    dynamics = None
    env_kwargs: dict = {}

    def __init__(self, env, gains: APFGains = APFGains()):
        self.env = env
        self.gains = gains
        self._slots_offset = None
        self._ring_gains = gains  # the gains for this episode's ring (for_ring)

    def reset(self) -> None:
        self._slots_offset = None

    def _body_ids(self):
        model = self.env.model
        n = self.env.config.num_drones
        ids = []
        for i in range(n):
            prefix = f"{DRONE_PREFIX}{i}/"
            # The first body under the drone's prefix is its root (the free body or the point mass).
            root = next(b for b in range(model.nbody) if (model.body(b).name or "").startswith(prefix))
            ids.append(root)
        return ids, model.body(TARGET_BODY).id

    def read_state(self):
        """Drone (N,2) positions and velocities, target position (2,).

        Uses the env's simulator accessors when it has them, else MuJoCo world frames by body name.
        """
        sim = getattr(self.env, "sim", None)
        if sim is not None and hasattr(sim, "positions"):
            return (np.asarray(sim.positions)[:, :2].copy(), np.asarray(sim.velocities)[:, :2].copy(),
                    np.asarray(self.env.target_xy, float)[:2].copy())
        model, data = self.env.model, self.env.data
        drones, target = self._body_ids()
        pos = np.array([data.xpos[b][:2] for b in drones])
        vel = np.zeros_like(pos)
        res = np.zeros(6)
        for k, b in enumerate(drones):
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            vel[k] = res[3:5]
        return pos, vel, data.xpos[target][:2].copy()

    def act(self, obs=None, eval_mode: bool = True) -> np.ndarray:
        env, cfg = self.env, self.env.config
        pos, vel, target = self.read_state()
        present = np.asarray(getattr(env, "present", np.ones(len(pos), bool)), bool)
        if self._slots_offset is None:
            # Slots are stored relative to the target so they move with a moving target. A drone absent
            # this episode (swarm_size_mix) takes none, so the ring is the flying swarm's.
            self._slots_offset = pos - target[None, :]
            self._slots_offset[present] = assign_slots(pos[present], target, self.gains.ring_radius) - target[None, :]
            self._ring_gains = for_ring(self.gains, int(present.sum()))
        alive = ~np.asarray(getattr(env, "crashed", np.zeros(len(pos), bool)), bool) & present
        target_vel = np.asarray(getattr(env, "target_velocity", np.zeros(2)), float)[:2]
        return apf_actions(pos, vel, target[None, :] + self._slots_offset, target_vel,
                           np.asarray(env.obstacle_xy, float).reshape(-1, 2), alive, cfg, self._ring_gains)


class RandomController:
    """Uniform random actions: the floor every method must beat."""

    algo = "random"
    observation = None
    dynamics = None
    env_kwargs: dict = {}

    def __init__(self, env, seed: int | None = None):
        self.n = env.config.num_drones
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def act(self, obs=None, eval_mode: bool = True) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(self.n, 2))
