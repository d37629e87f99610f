"""From env steps to the pool's transitions: action repeat, discounted reward sums, crashed drones.

The policy decides every `action_repeat` env steps (per env) and holds its action in between; one
transition per drone and decision goes to the pool:

    (obs at the decision, held action, sum_j gamma^j r_j over the steps it covered, next obs, discount)

with discount = gamma^(steps covered), or 0 if the drone crashed (the only terminal). A decision ends
early when its episode ends (round-up or truncation: it still bootstraps) or for a drone that crashes;
a crashed drone writes nothing more until its env resets, and a drone absent from the episode
(`info["present"]`, EnvConfig.swarm_size_mix) writes nothing at all. Stream id = env * N + drone. With
action_repeat = 1 this is the plain one-transition-per-step writer.

Why hold actions: one 50 ms step of a 2 m/s^2 acceleration moves the velocity by 0.1 m/s, so the
critic's Q differs across actions by less than its own noise (measured: the Q of 8 compass actions
spanned 0.5 of a -10 value); a held decision makes each action's effect visible.
"""

from __future__ import annotations

import numpy as np

from swarm_mj.rl.buffer import FramePool, StatePool
from swarm_mj.training.loop_parts import step_info


ENCIRCLE_RADIUS = 4.0  # m from the target (twice the paper's d_goal) within which bearings count, by default
# m: an even ring of 5 this far from the target spaces neighbours 2 r sin(36 deg) = 2.0 m apart, and
# 0.3 m inside the paper's 2 m capture radius leaves room to hold it
RING_RADIUS = 1.7
PAPER_TERMS = (1.0, 1.0, 0.0, 0.0)  # avoid, formation, encircle and ring weights: the paper's reward as it is


def shaped_reward(agent_rewards, crashed, reward_scale: float, crash_penalty: float) -> np.ndarray:
    """What a learner stores: (agent reward + crash_penalty if the drone crashed) * reward_scale.
    The env's own reward (and so metrics.csv) is never changed."""
    return (np.asarray(agent_rewards, np.float64) + crash_penalty * np.asarray(crashed, bool)) * reward_scale


def bearing_crowding(positions: np.ndarray, target: np.ndarray, flying: np.ndarray,
                     radius: float = ENCIRCLE_RADIUS, swarm: int | None = None) -> np.ndarray:
    """(N,) for one world: for each flying drone within `radius` of the target, how far the bearing of
    its nearest angular neighbour (another such drone), seen from the target, is short of an even
    ring's 2 pi / swarm (swarm: the drones in the episode, all N by default): 0 at or beyond it (or with
    no such neighbour), 1 on the same bearing."""
    rel = np.asarray(positions, np.float64)[:, :2] - np.asarray(target, np.float64)[:2]
    near = np.asarray(flying, bool) & (np.hypot(rel[:, 0], rel[:, 1]) <= radius)
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    apart = np.abs((bearing[:, None] - bearing[None, :] + np.pi) % (2 * np.pi) - np.pi)
    pair = near[:, None] & near[None, :] & ~np.eye(len(rel), dtype=bool)
    nearest = np.where(pair, apart, np.inf).min(axis=1)
    return np.where(near, np.clip(1.0 - nearest / (2 * np.pi / (swarm or len(rel))), 0.0, 1.0), 0.0)


def ring_depth(positions: np.ndarray, target: np.ndarray, flying: np.ndarray, radius: float = RING_RADIUS
               ) -> np.ndarray:
    """(N,) for one world: how far each flying drone is inside `radius` of the target, as a fraction of
    it: 0 on or beyond the ring, 1 on the target."""
    rel = np.asarray(positions, np.float64)[:, :2] - np.asarray(target, np.float64)[:2]
    depth = np.clip(1.0 - np.hypot(rel[:, 0], rel[:, 1]) / radius, 0.0, 1.0)
    return np.where(np.asarray(flying, bool), depth, 0.0)


def learner_terms(info: dict, k: int, avoid_weight: float, formation_weight: float, encircle_weight: float,
                  ring_weight: float = 0.0, encircle_radius: float = ENCIRCLE_RADIUS) -> np.ndarray:
    """(N,) what the learner adds to env k's reward (OffPolicyConfig's term weights): the paper's obstacle
    and formation terms reweighted, the encirclement and the ring terms; `info` is the step's (or final)
    info."""
    terms = info["reward_terms"]
    extra = (avoid_weight - 1.0) * terms["avoid"][k] + (formation_weight - 1.0) * terms["formation"][k]
    if encircle_weight or ring_weight:
        crashed = np.asarray(info["crashed"][k], bool)
        present = np.asarray(info["present"][k], bool) if "present" in info else np.ones_like(crashed)
        where = info["positions"][k], info["target_position"][k], ~crashed & present
        crowding = bearing_crowding(*where, encircle_radius, swarm=int(present.sum()))
        extra = extra - encircle_weight * crowding - ring_weight * ring_depth(*where)
    return extra


class DecisionWriter:
    def __init__(self, pool: StatePool | FramePool, num_envs: int, num_drones: int, *, gamma: float,
                 action_repeat: int = 1, reward_scale: float = 1.0, crash_penalty: float = 0.0,
                 term_weights: tuple[float, ...] = PAPER_TERMS, encircle_radius: float = ENCIRCLE_RADIUS) -> None:
        self.pool, self.gamma, self.action_repeat = pool, gamma, action_repeat
        self.reward_scale, self.crash_penalty = reward_scale, crash_penalty
        self.term_weights = tuple(term_weights)  # avoid, formation, encircle, ring (learner_terms)
        self.encircle_radius = encircle_radius
        self.n_envs, self.n_drones = num_envs, num_drones
        self.reset()

    def reset(self) -> None:
        """Forget every decision in progress: the envs are starting new episodes."""
        self.alive = np.ones((self.n_envs, self.n_drones), bool)  # drones that have not crashed this episode
        self.since = np.zeros(self.n_envs, np.int64)  # env steps into the current decision
        self.reward_sum = np.zeros((self.n_envs, self.n_drones))
        self.held: np.ndarray | None = None  # (K, N, A) the actions being held
        self.start_obs: dict[str, np.ndarray] | None = None  # (K, N, ...) observations they were chosen on

    def get_state(self) -> dict:
        """Copies of the decisions in progress: what a run stopped between two env steps needs to go on."""
        copy = {name: getattr(self, name).copy() for name in ("alive", "since", "reward_sum")}
        held = None if self.held is None else self.held.copy()
        start = None if self.start_obs is None else {k: v.copy() for k, v in self.start_obs.items()}
        return copy | {"held": held, "start_obs": start}

    def set_state(self, state: dict) -> None:
        self.alive, self.since, self.reward_sum = (np.array(state[k]) for k in ("alive", "since", "reward_sum"))
        self.held = None if state["held"] is None else np.array(state["held"], np.float32)
        self.start_obs = None if state["start_obs"] is None else {k: np.array(v) for k, v in state["start_obs"].items()}

    def deciding(self) -> np.ndarray:
        """(K,) envs whose policy picks a fresh action this step."""
        return self.since == 0

    def hold(self, fresh: np.ndarray, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The actions to execute: `fresh` for the deciding envs (remembered with their obs), the held
        ones elsewhere."""
        new = self.deciding()
        if self.held is None:
            self.held = np.array(fresh, np.float32)
            self.start_obs = {k: np.array(v) for k, v in obs.items()}
        for k in np.flatnonzero(new):
            self.held[k] = fresh[k]
            for key, v in obs.items():
                self.start_obs[key][k] = v[k]
        return self.held.copy()

    def write(self, next_obs: dict, terminated: np.ndarray, truncated: np.ndarray, infos: dict) -> None:
        """Account the step just taken (call once per env step, after `hold`)."""
        for k in range(len(self.since)):
            ended = bool(terminated[k] or truncated[k])
            info = step_info(infos, k, ended, ("agent_rewards", "crashed"))
            crashed = np.asarray(info["crashed"], bool)
            source = infos["final_info"] if ended else infos
            flying = self.alive[k] & (np.asarray(source["present"][k], bool) if "present" in source else True)
            reward = shaped_reward(info["agent_rewards"], crashed, self.reward_scale, self.crash_penalty)
            if self.term_weights != PAPER_TERMS:
                reward = reward + self.reward_scale * learner_terms(source, k, *self.term_weights,
                                                                          encircle_radius=self.encircle_radius)
            self.reward_sum[k, flying] += self.gamma ** self.since[k] * reward[flying]
            self.since[k] += 1
            decided = ended or self.since[k] >= self.action_repeat
            crashed_now = crashed & flying
            rows = np.flatnonzero(flying & (crashed_now | decided))
            if len(rows):
                real_next = infos["final_obs"][k] if ended else {key: v[k] for key, v in next_obs.items()}
                discount = np.where(crashed_now, 0.0, self.gamma ** self.since[k])[rows]
                self.pool.add({key: v[k][rows] for key, v in self.start_obs.items()}, self.held[k][rows],
                              self.reward_sum[k][rows].astype(np.float32), {key: v[rows] for key, v in real_next.items()},
                              discount.astype(np.float32), (crashed_now | ended)[rows], rows + k * self.n_drones)
            self.alive[k] = True if ended else ~crashed
            if decided:  # a drone that crashed mid-decision adds nothing more, so its sum waits here
                self.since[k] = 0
                self.reward_sum[k] = 0.0
