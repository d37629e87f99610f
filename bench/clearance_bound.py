"""The kinematic ring bound when every drone keeps `clearance` metres from every obstacle surface: what issue 17's
clearance bar (2.2 m) costs in time before any policy flies.

For each random layout of the evaluation (seeds --seed.., the env's defaults: 5 drones from 16-21 m, 4 obstacles),
swarm_mj.metrics' ring bound with straight flights, and the same bound with each drone flying the shortest path
that keeps its centre `clearance` m from every cylinder's surface: the cylinders grown by the clearance, drawn as
polygons that enclose them (swarm_mj.task.paths; a path round one is at most 0.1% long). Along the path the drone
still accelerates at a_max to v_max and turns for free, so the bound stays a bound: no policy keeping that clearance
can round up sooner. Prints a table; writes JSON with --out.

    python bench/clearance_bound.py --episodes 100 --seed 204400 --clearance 1 1.5 2.2 2.5 \\
        --out bench/results/clearance_bound_epyc.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.metrics import kinematic_ring_bound, straight_lines  # noqa: E402
from swarm_mj.task.paths import GrownObstacles  # noqa: E402
from swarm_mj.training.checkpoint import atomic_write_text  # noqa: E402

def layouts(seed: int, episodes: int):
    """(start (N, 2), target (2,), obstacles (M, 2)) of the evaluation's random layouts, seed, seed + 1, ..."""
    import gymnasium as gym

    import swarm_mj  # noqa: F401  (registers swarm_mj/RoundUp-v0)

    env = gym.make("swarm_mj/RoundUp-v0", observation="state", dynamics="quadrotor")
    try:
        for s in range(seed, seed + episodes):
            _, info = env.reset(seed=s)
            yield (np.asarray(info["positions"])[:, :2].copy(), np.asarray(info["target_position"])[:2].copy(),
                   np.asarray(env.unwrapped.obstacle_xy, float).reshape(-1, 2).copy())
    finally:
        env.close()


def bounds(seed: int, episodes: int, clearances: list[float]) -> list[dict]:
    """Per layout: the ring bound (steps) at each clearance, 0 being straight flights."""
    cfg = EnvConfig()
    kin = dict(v_max=cfg.v_max, a_max=cfg.a_max, dt=cfg.dt, hold_steps=cfg.hold_steps)
    rows = []
    for i, (start, target, obstacles) in enumerate(layouts(seed, episodes)):
        row = {"seed": seed + i}
        for c in clearances:
            paths = GrownObstacles(obstacles, cfg.obstacle_radius + c).path_length if c > 0 else straight_lines
            row[f"{c:g}"] = kinematic_ring_bound(start, target, **kin, path_length=paths)
        rows.append(row)
    return rows


def summary(rows: list[dict], clearances: list[float], bar: float = 1.1) -> dict:
    plain = np.array([r["0"] for r in rows], float)
    out = {}
    for c in clearances:
        steps = np.array([r[f"{c:g}"] for r in rows], float)
        ratio = steps / plain
        out[f"{c:g}"] = {"bound_steps": {"mean": steps.mean(), "std": steps.std()},
                         "over_the_straight_bound": {"mean": ratio.mean(), "std": ratio.std(), "max": ratio.max()},
                         f"share_over_{bar:g}x": float((ratio > bar).mean())}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=204400)
    p.add_argument("--clearance", type=float, nargs="+", default=[0.0, 1.0, 1.5, 2.2],
                   help="metres from every obstacle surface (0: straight flights, the evaluation's bound)")
    p.add_argument("--out", default=None, help="JSON file to write")
    args = p.parse_args(argv)
    if any(not math.isfinite(c) or c < 0 for c in args.clearance):
        p.error(f"--clearance {args.clearance} is not valid; each must be a finite number of metres >= 0")
    clearances = sorted({0.0, *args.clearance})
    rows = bounds(args.seed, args.episodes, clearances)
    table = summary(rows, clearances)
    print("| clearance | ring bound (steps) | / straight bound | layouts over 1.1x |\n|---|---:|---:|---:|")
    for c, s in table.items():
        b, r = s["bound_steps"], s["over_the_straight_bound"]
        print(f"| {c} m | {b['mean']:.0f} ± {b['std']:.0f} | {r['mean']:.3f} ± {r['std']:.3f} (max {r['max']:.2f}) "
              f"| {100 * s['share_over_1.1x']:.0f}% |")
    if args.out:
        result = {"bench": "bench/clearance_bound.py", "machine": machine(), "seed": args.seed,
                  "episodes": args.episodes, "summary": table, "layouts": rows}
        atomic_write_text(Path(args.out), json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
