"""A privileged path planner for the ring, flown beside issue 17 item 1's bars: can a scripted swarm keep 2.2 m
from the obstacles, 2 m between drones and a 110-degree ring within 1.1x the ring bound? A lead for a teacher, not
a learner: it reads the whole state, as `evaluate.py apf` does.

At reset it picks a ring of slots at `radius` round the target (its rotation, of 24, and the drone-to-slot
assignment minimise the latest arrival along clear paths, then the total), and plans each drone's shortest path
that keeps `clearance` from every cylinder's surface (bench/clearance_bound.py's grown obstacles). Each step a drone
flies toward a point `look` metres further along its path at up to v_cap, slowing to stop at its slot; neighbours
nearer than d_rep push it away, but near the ring never outward, out of capture. The action tracks that velocity.
The path keeps more than the bar because pursuit cuts the corners a little.

    python bench/planner_bars.py --episodes 100 --seed 900800
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clearance_bound import GrownObstacles  # noqa: E402
from common import machine  # noqa: E402

from swarm_mj.baselines.apf import APFController  # noqa: E402
from swarm_mj.metrics import aggregate, episode_metrics, fastest_ring  # noqa: E402


@dataclass(frozen=True)
class PlannerGains:
    clearance: float = 2.4  # m from every obstacle surface, planned
    radius: float = 1.9  # m: the ring of slots (the ring bound's)
    v_cap: float = 1.95  # m/s
    look: float = 0.5  # m along the path to the point flown at
    k_v: float = 3.0  # 1/s: velocity error -> acceleration
    a_brake: float = 1.6  # m/s^2: the deceleration planned into the slot
    d_rep: float = 1.3  # m centre to centre: neighbours nearer push
    k_rep: float = 1.5  # 1/s


class Planner(APFController):
    """Flies each drone along its planned path into its slot (the APF's state access, its own rule)."""

    algo = "planner"

    def __init__(self, env, gains: PlannerGains = PlannerGains()):
        super().__init__(env)
        self.plan_gains, self.paths, self.slots = gains, None, None

    def reset(self) -> None:
        self.paths = self.slots = None

    def plan(self, pos: np.ndarray, target: np.ndarray) -> None:
        cfg, g = self.env.config, self.plan_gains
        grown = GrownObstacles(np.asarray(self.env.obstacle_xy, float).reshape(-1, 2), cfg.obstacle_radius + g.clearance)
        latest, slots, times = fastest_ring(pos, target, v_max=cfg.v_max, a_max=cfg.a_max, radius=g.radius,
                                            rotations=24, path_length=grown.path_length)
        _, chosen = linear_sum_assignment(np.where(times <= latest + 1e-9, times, 1e6))
        self.slots = slots[chosen]
        self.paths = [grown.path(pos[i], self.slots[i]) for i in range(len(pos))]

    def _velocity_along(self, i: int, here: np.ndarray) -> np.ndarray:
        g, path = self.plan_gains, self.paths[i]
        legs = path[1:] - path[:-1]
        lengths = np.maximum(np.linalg.norm(legs, axis=1), 1e-9)
        along = np.clip(((here - path[:-1]) * legs).sum(1) / lengths**2, 0.0, 1.0)
        k = int(np.argmin(np.linalg.norm(path[:-1] + along[:, None] * legs - here, axis=1)))
        travelled, total = lengths[:k].sum() + along[k] * lengths[k], lengths.sum()
        aim_at = min(travelled + g.look, total)
        leg = min(int(np.searchsorted(np.cumsum(lengths), aim_at)), len(legs) - 1)
        carrot = path[leg] + legs[leg] / lengths[leg] * min(aim_at - lengths[:leg].sum(), lengths[leg])
        heading = (self.slots[i] if total - travelled < 0.3 else carrot) - here
        speed = min(g.v_cap, math.sqrt(2 * g.a_brake * max(total - travelled, 0.0)),
                    1.5 * np.linalg.norm(self.slots[i] - here))
        return speed * heading / max(np.linalg.norm(heading), 1e-9)

    def _repulsion(self, i: int, pos: np.ndarray, target: np.ndarray) -> np.ndarray:
        g, push = self.plan_gains, np.zeros(2)
        for j in range(len(pos)):
            offset = pos[i] - pos[j]
            d = np.linalg.norm(offset)
            if j != i and d < g.d_rep:
                push += g.k_rep * (g.d_rep - d) * offset / max(d, 1e-9)
        radial = pos[i] - target
        r = np.linalg.norm(radial)
        if r < 2.3:  # near the ring a neighbour may slide a drone round it, never push it out of capture
            outward = radial / max(r, 1e-9)
            push -= max(push @ outward, 0.0) * outward
        return push

    def act(self, obs=None, eval_mode: bool = True) -> np.ndarray:
        pos, vel, target = self.read_state()
        if self.paths is None:
            self.plan(pos, target)
        wanted = np.array([self._velocity_along(i, pos[i]) + self._repulsion(i, pos, target) for i in range(len(pos))])
        action = self.plan_gains.k_v * (wanted - vel) / self.env.config.a_max
        action[np.asarray(self.env.crashed, bool)] = 0.0
        return np.clip(action, -1.0, 1.0)


def fly(episodes: int, seed: int, gains: PlannerGains) -> dict:
    from swarm_mj.evaluate import EpisodeSpec, make_env, run_episode

    env = make_env({"observation": "state", "dynamics": "quadrotor"})
    try:
        per_episode = [{"seed": s, **episode_metrics(run_episode(env, Planner(env.unwrapped, gains), EpisodeSpec(s, None)))}
                       for s in range(seed, seed + episodes)]
    finally:
        env.close()
    return aggregate(per_episode)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=900600)
    p.add_argument("--clearance", type=float, default=PlannerGains.clearance)
    p.add_argument("--look", type=float, default=PlannerGains.look)
    args = p.parse_args(argv)
    result = fly(args.episodes, args.seed, PlannerGains(clearance=args.clearance, look=args.look))
    keys = ("success_rate", "crash_free_rate", "collisions", "efficiency_ratio", "min_obstacle_clearance",
            "ring_inter_uav_distance", "max_bearing_gap_deg", "mean_specific_thrust", "efficiency_steps")
    out = {"bench": "bench/planner_bars.py", "machine": machine(), "seed": args.seed, "episodes": args.episodes,
           "clearance": args.clearance, "look": args.look, **{k: result[k] for k in keys}}
    print(json.dumps(out, default=float, indent=1))
    return out


if __name__ == "__main__":
    main()
