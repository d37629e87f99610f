"""Where and why the depth shield brakes (swarm_mj.depth_shield): a camera policy flown behind it, every step a
drone is braked recorded beside the true state the shield never reads (BENCHMARKS.md, "Where the depth shield
brakes").

Per braked drone and step: how far its nearest neighbour is, the other drone (if any) in a corridor of DRONE_WIDTH
along the braked ray, the drone's own speed along that ray (what the shield brakes by) and the two drones'
closing speed along it (what a collision needs), and how far the drone is from the target. Out: the episodes'
success and flight figures, braked drone-steps an episode, and the shares and quantiles of those columns.

    MUJOCO_GL=egl python bench/shield_brakes.py results/pixels_route_ff.pt --scenario dynamic --episodes 10 \\
        --seed 908730 --out bench/results/shield_brakes_epyc.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

from swarm_mj import evaluate as ev  # noqa: E402
from swarm_mj import metrics  # noqa: E402
from swarm_mj.depth_shield import DepthShield, DepthShielded, brake_rays, braked  # noqa: E402
from swarm_mj.training.checkpoint import atomic_write_text  # noqa: E402

DRONE_WIDTH = 0.6  # m either side of the braked ray: a drone there is the one braked for (hulls of 0.25 m)
NEAR = 2.5  # m centre to centre: a neighbour this near counts as beside the braked drone
TRANSIT = 4.0  # m from the target: farther out a drone is still on its way to the ring
FLOWN = ("success_rate", "crash_free_rate", "collisions", "efficiency_steps", "min_obstacle_clearance",
         "ring_inter_uav_distance", "max_bearing_gap_deg")  # the episodes' figures kept (metrics.aggregate)


class Recorded(DepthShielded):
    """DepthShielded that records, for every drone it brakes, the true state beside the braked ray."""

    def __init__(self, controller, shield: DepthShield) -> None:
        super().__init__(controller, shield)
        self.events, self.info = [], None

    def act(self, obs: dict, eval_mode: bool = True) -> np.ndarray:
        """DepthShielded.act, with the shield's rule split so that its brakes are read as it applies them."""
        action = np.asarray(self.controller.act(obs, eval_mode=eval_mode), dtype=np.float32)
        velocity, heading = self.pose(obs)
        braking, u = brake_rays(self.shield, velocity, heading, np.asarray(obs["depth"]))
        self.events += [self.event(i, u[i]) for i in np.nonzero(braking)[0]]
        return braked(action, braking, u).astype(np.float32)

    def event(self, i: int, u: np.ndarray) -> dict:
        pos = np.asarray(self.info["positions"])[:, :2]
        vel = np.asarray(self.info["velocities"])[:, :2]
        offset = pos - pos[i]
        gaps = np.hypot(offset[:, 0], offset[:, 1])
        gaps[i] = np.inf
        ahead = offset @ u
        corridor = (ahead > 0) & (np.abs(offset @ np.array([-u[1], u[0]])) < DRONE_WIDTH) & np.isfinite(gaps)
        closing = None
        if corridor.any():
            j = np.nonzero(corridor)[0][ahead[corridor].argmin()]
            closing = float((vel[i] - vel[j]) @ u)
        target = np.asarray(self.info["target_position"])[:2]
        return {"nearest_drone": float(gaps.min()), "own_closing": float(vel[i] @ u), "pair_closing": closing,
                "to_target": float(np.hypot(*(target - pos[i])))}


def fly(policy: str, scenario: str, episodes: int, seed: int, margin: float,
        max_steps: int | None = None) -> tuple[list[dict], list[dict]]:
    spec = ev.resolve_policy(policy)
    env = ev.make_env(ev.env_kwargs_for(spec, scenario, max_steps))
    unwrapped = env.unwrapped
    rows, events = [], []
    for ep in ev.episode_plan(episodes, None, seed):
        shield = DepthShield.for_env(unwrapped.config, margin, unwrapped.model.opt.timestep)
        controller = Recorded(ev.make_controller(spec, env, ep.seed), shield)

        def keep(obs, info, step, controller=controller):
            controller.info = info
        rows.append(metrics.episode_metrics(ev.run_episode(env, controller, ep, on_step=keep)))
        events += controller.events
    env.close()
    return rows, events


def quantiles(values) -> list[float] | None:
    values = [v for v in values if v is not None]
    return [round(float(q), 3) for q in np.percentile(values, [10, 25, 50, 75, 90])] if values else None


def summary(rows: list[dict], events: list[dict]) -> dict:
    flown = metrics.aggregate(rows)
    flown = {k: v for k, v in flown.items() if k in FLOWN}
    paired = [e for e in events if e["pair_closing"] is not None]

    def share(test, among=events) -> float | None:
        return round(sum(map(test, among)) / len(among), 3) if among else None
    return {
        **flown,
        "braked_drone_steps_per_episode": len(events) / len(rows),
        "share_with_a_neighbour_within_2_5_m": share(lambda e: e["nearest_drone"] < NEAR),
        "share_with_a_drone_along_the_ray": share(lambda e: e["pair_closing"] is not None),
        "share_of_those_not_closing": share(lambda e: e["pair_closing"] <= 0, paired),
        "share_more_than_4_m_from_the_target": share(lambda e: e["to_target"] > TRANSIT),
        "quantiles_10_25_50_75_90": {k: quantiles(e[k] for e in events) for k in
                                     ("nearest_drone", "own_closing", "pair_closing", "to_target")},
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policy", help="a camera policy file that the shield can fly (evaluate.py --depth-shield)")
    p.add_argument("--scenario", default="dynamic")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=908730)
    p.add_argument("--margin", type=float, default=0.3, help="the shield's margin, m (evaluate.py --depth-shield)")
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the policy's)")
    p.add_argument("--out", default=None, help="write the JSON here too (atomically)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes {args.episodes} is not valid; it must be at least 1")
    if not args.margin > 0:
        p.error(f"--margin {args.margin} is not valid; it must be a positive number of metres")
    rows, events = fly(args.policy, args.scenario, args.episodes, args.seed, args.margin, args.max_steps)
    result = {"bench": "shield_brakes", "policy": args.policy, "scenario": args.scenario, "episodes": args.episodes,
              "seed": args.seed, "margin": args.margin, **summary(rows, events), "machine": machine()}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
