"""A privileged path planner for the ring, flown beside issue 17 item 1's bars: can a scripted swarm keep 2.2 m
from the obstacles, 2 m between drones and a 110-degree ring within 1.1x the ring bound? A teacher, not a learner:
it reads the whole state, as `evaluate.py apf` does (`bench/apf_student.py --teacher planner` labels with it).

The planners are swarm_mj/baselines/planner.py's (how a plan is made and flown is told there). --replan-every,
--rotations, --assign, --nearest, --hold, --keep-slots and --mission-slots set how it plans; --gains its
PlannerGains. With --obstacle-map depth the paths go round the obstacles that the drones' depth cameras have shown
so far (swarm_mj.depth_map, on the `pixels` preset's camera ring) instead of the layout's; the drones' own
positions, the target's and the swarm's are still read from the state. --obstacle-map seen is the reference for it:
the layout's obstacles once within --seen-within metres of a drone, a perfect sensor of that range.

    python bench/planner_bars.py --episodes 100 --seed 901000 --replan-every 4 --rotations 12
    MUJOCO_GL=egl python bench/planner_bars.py --episodes 100 --seed 206500 --replan-every 4 --rotations 12 \
        --obstacle-map depth
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

# The planners themselves live in swarm_mj/baselines/planner.py; the benches and tests import them from here too.
from swarm_mj.baselines.planner import (  # noqa: E402, F401
    ASSIGN,
    MappedPlanner,
    Planner,
    PlannerGains,
    SeenPlanner,
    camera_env,
)
from swarm_mj.depth_map import MIN_COLUMNS  # noqa: E402
from swarm_mj.metrics import aggregate, episode_metrics  # noqa: E402
from swarm_mj.task.paths import outside  # noqa: E402, F401

# What the bars benches report of the aggregate: issue 17 item 1's figures.
BAR_KEYS = ("success_rate", "crash_free_rate", "collisions", "efficiency_ratio", "min_obstacle_clearance",
            "min_inter_uav_distance", "ring_inter_uav_distance", "max_bearing_gap_deg", "mean_specific_thrust",
            "efficiency_steps")

# What a plan goes round: the layout's obstacles (privileged) or the map the drones' depth cameras build.
OBSTACLE_MAPS = ("layout", "depth", "seen")


def fly(episodes: int, seed: int, gains: PlannerGains, scenario: str = "static", controller=None,
        mission_slots: bool = False, depth_max: float | None = None, **options) -> dict:
    """Aggregate metrics of `controller` (a Planner subclass; the Planner unless given), built with `options`
    (replan_every, rotations, ...), over the episodes; with `mission_slots`, to the env's mission order's slots.
    A MappedPlanner flies the camera ring's env (its cameras' range `depth_max`, the preset's unless given)."""
    from swarm_mj.evaluate import EpisodeSpec, make_env, run_episode

    if controller is not None and issubclass(controller, MappedPlanner):
        env = make_env(camera_env(scenario, mission_slots, depth_max))
    else:
        env = make_env({"observation": "state", "dynamics": "quadrotor", "scenario": scenario,
                        "mission_slots": mission_slots})
    planner = (controller or Planner)(env.unwrapped, gains, **options)
    try:
        per_episode = [{"seed": s, **episode_metrics(run_episode(env, planner, EpisodeSpec(s, None)))}
                       for s in range(seed, seed + episodes)]
    finally:
        env.close()
    return aggregate(per_episode)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=900600)
    p.add_argument("--clearance", type=float, default=None, help=f"m planned from the obstacles (default "
                   f"{PlannerGains.clearance}; the same as --gains clearance=...)")
    p.add_argument("--look", type=float, default=None, help=f"m of look-ahead (default {PlannerGains.look})")
    p.add_argument("--scenario", default="static", help="the target: static or dynamic (its velocity fed forward)")
    p.add_argument("--replan-every", type=int, default=0,
                   help="env steps between plans (4: every decision of a learner, as a DAgger label); 0: once per episode")
    p.add_argument("--rotations", type=int, default=24, help="ring rotations searched per plan")
    p.add_argument("--assign", default="latest", choices=ASSIGN, help="the ring's rotation and slots: soonest latest "
                   "arrival, or least total clear path")
    p.add_argument("--nearest", type=int, default=0, help="plan each drone round its k nearest obstacles only (2: "
                   "those its observation lists); 0: round all")
    p.add_argument("--hold", type=int, default=1, help="act every N steps, the action held between (4: as a DAgger "
                   "round flies it)")
    p.add_argument("--keep-slots", action="store_true", help="a replan keeps the episode's first ring of slots (moving "
                   "with the target) and plans the paths alone afresh")
    p.add_argument("--mission-slots", action="store_true", help="fly to the slots the env's mission order gives "
                   "(EnvConfig.mission_slots: the soonest ring along paths clear of the obstacles), the paths planned anew")
    p.add_argument("--obstacle-map", default="layout", choices=OBSTACLE_MAPS, help="what the paths go round: the "
                   "layout's obstacles; those the drones' depth cameras have shown so far (depth: the camera ring's "
                   "env); or the layout's that have come within --seen-within of a drone (seen)")
    p.add_argument("--seen-within", type=float, default=10.0, help="m: with --obstacle-map seen, the sensing range")
    p.add_argument("--min-columns", type=int, default=MIN_COLUMNS, help="with --obstacle-map depth, the fewest "
                   "depth columns a sighting must span to be mapped")
    p.add_argument("--depth-max", type=float, default=None, help="with --obstacle-map depth, the depth cameras' "
                   "range in m (the pixels preset's 10 unless given)")
    p.add_argument("--gains", default="", help="other PlannerGains fields, FIELD=VALUE,... (e.g. d_close=2.5,k_close=1)")
    args = p.parse_args(argv)
    from swarm_mj.evaluate import parse_gains

    named = {k: v for k, v in (("clearance", args.clearance), ("look", args.look)) if v is not None}
    gains = dataclasses.replace(parse_gains(f"planner:{args.gains}", PlannerGains), **named)
    options = {k: getattr(args, k) for k in ("replan_every", "rotations", "assign", "nearest", "hold", "keep_slots",
                                             "mission_slots")}
    controller = {"layout": Planner, "depth": MappedPlanner, "seen": SeenPlanner}[args.obstacle_map]
    if args.obstacle_map == "depth":
        options.update(min_columns=args.min_columns, depth_max=args.depth_max)
    elif args.obstacle_map == "seen":
        options.update(seen_within=args.seen_within)
    result = fly(args.episodes, args.seed, gains, args.scenario, controller, **options)
    out = {"bench": "bench/planner_bars.py", "machine": machine(), "seed": args.seed, "episodes": args.episodes,
           "gains": dataclasses.asdict(gains),
           "scenario": args.scenario, "replan_every": args.replan_every, "rotations": args.rotations,
           "assign": args.assign, "nearest": args.nearest, "hold": args.hold, "keep_slots": args.keep_slots,
           "mission_slots": args.mission_slots, "obstacle_map": args.obstacle_map,
           **({"min_columns": args.min_columns, "depth_max": args.depth_max} if args.obstacle_map == "depth" else {}),
           **({"seen_within": args.seen_within} if args.obstacle_map == "seen" else {}),
           "clearance": gains.clearance, "look": gains.look, **{k: result[k] for k in BAR_KEYS}}
    print(json.dumps(out, default=float, indent=1))
    return out


if __name__ == "__main__":
    main()
