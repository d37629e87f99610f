"""A local teacher for issue 17 item 1's clearance bar: the planner's ring and flight law, but each drone's heading
chosen from what its observation lists (its nearest obstacles, its slot), not from a path through the whole layout.

bench/planner_labels.py showed why the planner's students stall: which gap between grown cylinders its path takes
depends on the whole layout, so a student seeing its two nearest obstacles cannot tell its label (a share of 1.01
of it unexplained, against the APF's 0.33). Here a drone's heading is the free direction nearest the straight line
to its slot: a direction is free when a straight flight along it, as far as the slot, keeps `clearance` from the
surfaces of its `nearest` obstacles (inside that berth: any direction that does not go deeper, plus a push out).
Round one cylinder that is the shortest path (a tangent, then the arc); it needs no memory and no map. The slots are
the planner's (the soonest latest arrival, straight lines), chosen afresh every --replan-every steps, or the env's
mission order's (--mission-slots). With gap_slack >= 0 no two berths meet: each is capped at half its cylinder's
surface gap to the nearest other one heeded, less the slack, so every gap between two cylinders stays open.

    python bench/berth_bars.py --episodes 100 --seed 901200 --replan-every 4
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402
from planner_bars import ASSIGN, BAR_KEYS, Planner, PlannerGains, fly  # noqa: E402

from swarm_mj.metrics import straight_lines  # noqa: E402

SAMPLES = 72  # fallback headings, 5 degrees apart, beside the exact tangents


@dataclass(frozen=True)
class BerthGains(PlannerGains):
    clearance: float = 2.4  # m from an obstacle surface: no heading may enter it
    k_out: float = 1.0  # 1/s: inside the berth, pushed out by the depth of the intrusion
    gap_slack: float = -1.0  # m; >= 0: each cylinder's berth capped at half its surface gap to the nearest other
    # cylinder heeded, less this, so that no two berths meet and no gap closes (< 0: every berth whole)


def berth_radii(centres: np.ndarray, obstacle_radius: float, gains: BerthGains) -> np.ndarray:
    """(M,) radii of the discs a heading keeps out of: the obstacle grown by the clearance, or, with gap_slack >= 0,
    by no more than half the free gap to its nearest neighbour less the slack (at least 0.3 m)."""
    berth = np.full(len(centres), gains.clearance)
    if gains.gap_slack >= 0 and len(centres) > 1:
        apart = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
        np.fill_diagonal(apart, np.inf)
        half_gap = 0.5 * (apart.min(1) - 2 * obstacle_radius) - gains.gap_slack
        berth = np.clip(half_gap, 0.3, gains.clearance)
    return obstacle_radius + berth


def free_heading(here: np.ndarray, goal: np.ndarray, centres: np.ndarray, radius) -> np.ndarray:
    """The unit heading nearest the direction to `goal` along which a straight flight, as far as the goal, keeps out
    of every disc (centres (M, 2), radius: one or (M,)) that does not hold the goal; inside a disc, any that does not go deeper.
    The goal's own direction when nothing blocks it; the least-blocked sample when everything does."""
    to_goal = goal - here
    reach = float(np.linalg.norm(to_goal))
    aim = math.atan2(to_goal[1], to_goal[0])
    radius = np.broadcast_to(np.asarray(radius, float), (len(centres),))
    keep = np.linalg.norm(centres - goal, axis=1) >= radius  # a slot in a berth: go there anyway
    centres, radius = centres[keep], radius[keep]
    if reach < 1e-6 or not len(centres):
        return to_goal / max(reach, 1e-9)
    to_centre = centres - here
    gap = np.linalg.norm(to_centre, axis=1)
    bearing = np.arctan2(to_centre[:, 1], to_centre[:, 0])
    spread = np.where(gap > radius, np.arcsin(np.clip(radius / np.maximum(gap, 1e-9), 0, 1)), 0.5 * math.pi)
    edges = np.concatenate([bearing + spread + 1e-3, bearing - spread - 1e-3])
    angles = np.concatenate([[aim], edges, aim + 2 * math.pi * np.arange(1, SAMPLES) / SAMPLES])
    units = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (K, 2)
    along = np.clip(units @ to_centre.T, 0.0, reach)  # (K, M): the nearest approach along each flight
    miss = np.linalg.norm(along[..., None] * units[:, None, :] - to_centre[None], axis=-1)
    inside = gap <= radius
    deeper = (units @ to_centre.T) > 1e-6  # heading toward a centre it is already within
    blocked = np.where(inside[None], deeper, miss < radius - 1e-6)  # (K, M)
    off_aim = np.abs((angles - aim + math.pi) % (2 * math.pi) - math.pi)
    cost = off_aim + 10.0 * blocked.sum(1)
    return units[int(np.argmin(cost))]


class Berth(Planner):
    """Flies each drone along its free heading into its planner slot (see the module's docstring)."""

    algo = "berth"

    def __init__(self, env, gains: BerthGains = BerthGains(), replan_every: int = 4, rotations: int = 12,
                 assign: str = "latest", nearest: int = 2, hold: int = 1):
        super().__init__(env, gains, replan_every=replan_every, rotations=rotations, assign=assign,
                         nearest=nearest, hold=hold)

    def plan(self, pos: np.ndarray, target: np.ndarray) -> None:
        self.slots = self.choose_slots(pos, target, straight_lines)
        self.paths = [None] * len(pos)  # no path: a heading each step

    def _velocity_along(self, i: int, here: np.ndarray, target: np.ndarray) -> np.ndarray:
        g, cfg = self.plan_gains, self.env.config
        centres = np.asarray(self.env.obstacle_xy, float).reshape(-1, 2)
        if self.nearest:
            centres = centres[np.argsort(np.linalg.norm(centres - here, axis=1))[:self.nearest]]
        radii = berth_radii(centres, cfg.obstacle_radius, g)
        heading = free_heading(here, self.slots[i], centres, radii)
        left = float(np.linalg.norm(self.slots[i] - here))
        velocity = self.speed(left, left) * heading
        for c, radius in zip(centres, radii):  # inside a berth (a corner cut): out again, by the intrusion's depth
            offset = here - c
            r = float(np.linalg.norm(offset))
            if r < radius and np.linalg.norm(self.slots[i] - c) >= radius:
                velocity += g.k_out * (radius - r) * offset / max(r, 1e-9)
        return velocity


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=901200)
    p.add_argument("--scenario", default="static", help="the target: static or dynamic (its velocity fed forward)")
    p.add_argument("--replan-every", type=int, default=4, help="env steps between choices of the ring's slots")
    p.add_argument("--rotations", type=int, default=12, help="ring rotations searched per choice")
    p.add_argument("--assign", default="latest", choices=ASSIGN, help="the ring's rotation and slots: soonest latest "
                   "arrival, or least total straight line")
    p.add_argument("--nearest", type=int, default=2, help="each drone heads round its k nearest obstacles (2: those "
                   "its observation lists); 0: all")
    p.add_argument("--hold", type=int, default=1, help="act every N steps, the action held between")
    p.add_argument("--mission-slots", action="store_true", help="fly to the slots the env's mission order gives "
                   "(EnvConfig.mission_slots: the soonest ring along paths clear of the obstacles)")
    p.add_argument("--gains", default="", help="BerthGains fields, FIELD=VALUE,... (e.g. clearance=2.4,k_out=1)")
    args = p.parse_args(argv)
    from swarm_mj.evaluate import parse_gains

    gains = parse_gains(f"berth:{args.gains}", BerthGains)
    options = {k: getattr(args, k) for k in ("replan_every", "rotations", "assign", "nearest", "hold")}
    result = fly(args.episodes, args.seed, gains, args.scenario, controller=Berth, mission_slots=args.mission_slots,
                 **options)
    out = {"bench": "bench/berth_bars.py", "machine": machine(), "seed": args.seed, "episodes": args.episodes,
           "gains": dataclasses.asdict(gains), "scenario": args.scenario, "replan_every": args.replan_every,
           "rotations": args.rotations, "assign": args.assign, "nearest": args.nearest, "hold": args.hold,
           "mission_slots": args.mission_slots,
           **{k: result[k] for k in BAR_KEYS}}
    print(json.dumps(out, default=float, indent=1))
    return out


if __name__ == "__main__":
    main()
