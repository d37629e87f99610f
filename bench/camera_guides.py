"""Guides put round a trained policy, nothing retrained: can a route from the depth cameras' map, or a push that
spreads the ring, buy issue 17 item 1's clearance or spacing without its step bar? (BENCHMARKS.md, "Guides round
the camera policy"; none is shipped.)

- `--guide goal`: each drone's target offset (proprio and state entries 4-5) is replaced, while the straight line
  to the target passes within --clearance of a mapped obstacle, by the offset to the next corner of its shortest
  path round the obstacles the swarm's depth cameras have mapped so far (swarm_mj.depth_map; each grown by the
  clearance, as the path planner's), scaled to the path's length. With --approach R each drone is first sent to a
  point R metres out from the target on the side of the slot a ring assignment at the start gives it (the APF's,
  along straight lines), then, within 1 m of it, to the target.
- `--guide fly`: the same route, flown by a velocity-tracking rule (the planner's speed cap and braking) while the
  straight line is blocked; the policy flies the rest.
- `--guide ring`: a push along the ring, read from the true positions (an upper bound for a camera version):
  a drone within --near metres of the target is pushed round it, away from each neighbour also that near and
  closer than --spread metres, by --push per metre short (a fraction of full acceleration).

The guide reads what the camera actor reads (its depth strip, its own position and velocity, the target's offset;
its heading tracked as the depth shield tracks it), but for the ring push, and --depth-shield (--obstacle-berth)
puts the shield outside it. --shield-heading true gives the shield each drone's true yaw, as the exported shield
reads it from the drone's compass, in place of the heading evaluate.py tracks from the proprio entries.
--camera-env flies a state policy on the `pixels` preset's camera ring (its map needs depth images).

    MUJOCO_GL=egl python bench/camera_guides.py results/pixels_targets.pt --guide goal --clearance 2.4 \
        --depth-shield 0.3 --episodes 30 --seed 907790
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402
from planner_bars import BAR_KEYS  # noqa: E402

from swarm_mj.baselines.apf import assign_slots  # noqa: E402
from swarm_mj.baselines.planner import camera_env  # noqa: E402
from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.depth_map import DepthMap, remapped  # noqa: E402
from swarm_mj.depth_shield import DepthShield, DepthShielded, HeadingTracker  # noqa: E402
from swarm_mj.metrics import aggregate, episode_metrics  # noqa: E402
from swarm_mj.task.observations import LOCAL_SCALE, OBS_LIMIT  # noqa: E402
from swarm_mj.task.paths import GrownObstacles, outside  # noqa: E402

GUIDES = ("none", "goal", "fly", "ring")
HEADINGS = ("tracked", "true")  # what the depth shield reads each drone's heading from
TARGET = slice(4, 6)  # the target's offset in proprio and state, on the LOCAL_SCALE scale
HAND_OVER = 1.0  # m from its approach point at which a drone is sent on to the target


class RouteGuided:
    """A controller routed round its cameras' map: told a goal along the route (fly=False), or flown along it."""

    def __init__(self, controller, cfg: EnvConfig, timestep: float, clearance: float, approach: float = 0.0,
                 fly: bool = False) -> None:
        self.controller, self.approach, self.fly = controller, approach, fly
        self.map, self.grow_to = DepthMap(cfg), cfg.obstacle_radius + clearance
        self.half, self.centre, self.a_max, self.v_cap = cfg.region_half, cfg.region_center, cfg.a_max, 0.975 * cfg.v_max
        self.tracker = HeadingTracker(cfg.v_max, cfg.dt, timestep, cfg.dynamics)
        self.reset()

    def reset(self) -> None:
        self.map.reset()
        self.tracker.reset()
        self.frame = self.planned = self.grown = self.sides = None
        if hasattr(self.controller, "reset"):
            self.controller.reset()

    def act(self, obs: dict, eval_mode: bool = True) -> np.ndarray:
        proprio = np.asarray(obs["proprio"])
        velocity, heading = self.tracker.update(proprio)
        position = proprio[:, 2:4].astype(np.float64) * self.half + self.centre
        depth = np.asarray(obs["depth"])
        if self.frame is None or not np.array_equal(depth, self.frame):  # a fresh frame, drawn from this pose
            self.frame = depth.copy()
            self.map.update(depth, position, heading)
        target = position + proprio[:, TARGET].astype(np.float64) * LOCAL_SCALE
        if self.approach and self.sides is None:  # each drone's side of the target, from a ring at the start
            slots = assign_slots(position, target[0], 1.9) - target[0]
            self.sides, self.handed = slots / np.linalg.norm(slots, axis=1, keepdims=True), np.zeros(len(slots), bool)
        bent, ahead, left = self.routes(position, target)
        if self.fly:
            action = np.array(self.controller.act(obs, eval_mode=eval_mode), dtype=np.float32)
            wanted = ahead * np.minimum(self.v_cap, np.sqrt(2 * 1.6 * left))[:, None]  # the planner's braking
            action[bent] = np.clip(3.0 * (wanted - velocity) / self.a_max, -1.0, 1.0)[bent]
            return action
        goals = np.where(bent[:, None], np.clip(ahead * left[:, None] / LOCAL_SCALE, -OBS_LIMIT, OBS_LIMIT),
                         proprio[:, TARGET])
        guided = {**obs, "proprio": proprio.copy()}
        guided["proprio"][:, TARGET] = goals
        if "state" in obs:  # a state actor reads the same entries of its state
            guided["state"] = np.array(obs["state"], copy=True)
            guided["state"][:, TARGET] = goals
        return self.controller.act(guided, eval_mode=eval_mode)

    def obstacles(self) -> GrownObstacles | None:
        """The mapped obstacles grown by the clearance, rebuilt only when the map has changed as the mapped planner
        replans for (one added, or an estimate moved REMAP)."""
        mapped = self.map.centres
        if remapped(self.planned, mapped):
            self.planned, self.grown = mapped, GrownObstacles(mapped, self.grow_to) if len(mapped) else None
        return self.grown

    def routes(self, position: np.ndarray, target: np.ndarray):
        """Per drone: whether its goal is off the target, the unit direction to its route's next corner, and the
        metres of route left (its approach point's distance from the target added)."""
        n, grown = len(position), self.obstacles()
        bent, ahead, left = np.zeros(n, bool), np.zeros((n, 2)), np.zeros(n)
        starts = outside(position, grown) if grown is not None else position  # a corner cut: plan from the edge
        for i in range(n):
            goal, extra = target[i], 0.0
            if self.sides is not None:
                point = target[i] + self.approach * self.sides[i]
                self.handed[i] |= np.linalg.norm(position[i] - point) < HAND_OVER
                if not self.handed[i]:
                    goal, extra = point, self.approach
            route = grown.path(starts[i], goal) if grown is not None else np.stack([starts[i], goal])
            if len(route) <= 2 and not extra:  # in plain sight (or no clear route): the target itself
                continue
            step = route[1] - position[i]
            bent[i], ahead[i] = True, step / max(np.linalg.norm(step), 1e-9)
            left[i] = np.linalg.norm(route[1] - starts[i]) + np.linalg.norm(np.diff(route[1:], axis=0), axis=1).sum() + extra
        return bent, ahead, left


class RingSpread:
    """A controller whose drones near the target are pushed round it, apart (the true positions: an upper bound)."""

    def __init__(self, controller, env, near: float, spread: float, push: float) -> None:
        self.controller, self.env, self.near, self.spread, self.push = controller, env, near, spread, push

    def reset(self) -> None:
        if hasattr(self.controller, "reset"):
            self.controller.reset()

    def act(self, obs: dict, eval_mode: bool = True) -> np.ndarray:
        action = np.array(self.controller.act(obs, eval_mode=eval_mode), dtype=np.float32)
        position = np.asarray(self.env.sim.positions)[:, :2]
        radial = position - np.asarray(self.env.target_xy)[:2]
        r = np.linalg.norm(radial, axis=1)
        close = r < self.near
        for i in np.flatnonzero(close):
            round_it = np.array([-radial[i, 1], radial[i, 0]]) / max(r[i], 1e-9)
            for j in np.flatnonzero(close):
                d = np.linalg.norm(position[i] - position[j])
                if j != i and d < self.spread:
                    side = np.sign((position[i] - position[j]) @ round_it) or 1.0  # the way round away from j
                    action[i] += self.push * (self.spread - d) * side * round_it
        return np.clip(action, -1.0, 1.0)


class TrueHeadingShield(DepthShielded):
    """The depth shield reading each drone's true yaw (the exported shield's `heading` input), not its tracked one."""

    def __init__(self, controller, shield: DepthShield, env) -> None:
        super().__init__(controller, shield)
        self.env = env

    def pose(self, obs: dict) -> tuple[np.ndarray, np.ndarray]:
        velocity, _ = super().pose(obs)
        return velocity, np.asarray(self.env.sim.yaw, float)


def guided(policy, env, args):
    """The policy as flown: inside its guide, inside the depth shield when asked for."""
    u = env.unwrapped
    if args.guide in ("goal", "fly"):
        policy = RouteGuided(policy, u.config, u.model.opt.timestep, args.clearance, args.approach, args.guide == "fly")
    elif args.guide == "ring":
        policy = RingSpread(policy, u, args.near, args.spread, args.push)
    if args.depth_shield is not None:
        shield = DepthShield.for_env(u.config, args.depth_shield, u.model.opt.timestep, args.obstacle_berth)
        policy = TrueHeadingShield(policy, shield, u) if args.shield_heading == "true" else DepthShielded(policy, shield)
    return policy


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy", help="a policy file (results/pixels_targets.pt)")
    p.add_argument("--guide", default="none", choices=GUIDES)
    p.add_argument("--clearance", type=float, default=2.4, help="m: the route's berth round each mapped obstacle")
    p.add_argument("--approach", type=float, default=0.0, help="m: with --guide goal or fly, send each drone first "
                   "to a point this far out on its side of the target (0: straight to the target)")
    p.add_argument("--near", type=float, default=2.6, help="m from the target: --guide ring pushes drones this near")
    p.add_argument("--spread", type=float, default=2.3, help="m: --guide ring pushes apart neighbours nearer")
    p.add_argument("--push", type=float, default=1.0, help="--guide ring's push, of full acceleration per metre short")
    p.add_argument("--depth-shield", type=float, default=None, help="m: the depth shield's margin, outside the guide")
    p.add_argument("--obstacle-berth", type=float, default=None, help="m: the shield's margin before a pillar")
    p.add_argument("--shield-heading", default="tracked", choices=HEADINGS, help="the shield's heading: tracked "
                   "from proprio (as evaluate.py flies it) or the drone's true yaw (as the exported shield reads it)")
    p.add_argument("--camera-env", action="store_true", help="fly a state policy on the pixels preset's camera ring")
    p.add_argument("--scenario", default="static")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=907790)
    args = p.parse_args(argv)
    if args.clearance <= 0 or args.approach < 0:
        p.error(f"--clearance {args.clearance} must be positive and --approach {args.approach} not negative")
    from swarm_mj.evaluate import EpisodeSpec, env_kwargs_for, make_env, resolve_policy, run_episode

    spec = resolve_policy(args.policy)
    if args.camera_env:
        spec.env_kwargs = {**spec.env_kwargs, **camera_env(args.scenario)}
    env = make_env(env_kwargs_for(spec, args.scenario, None))
    try:
        per_episode = [{"seed": s, **episode_metrics(run_episode(env, guided(spec.policy, env, args), EpisodeSpec(s, None)))}
                       for s in range(args.seed, args.seed + args.episodes)]
    finally:
        env.close()
    result = aggregate(per_episode)
    out = {"bench": "bench/camera_guides.py", "machine": machine(), **vars(args),
           **{k: result[k] for k in BAR_KEYS}, "ring_radius": result.get("ring_radius")}
    print(json.dumps(out, default=float, indent=1))
    return out


if __name__ == "__main__":
    main()
