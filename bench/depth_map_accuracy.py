"""How well the drones' depth cameras map the obstacles (swarm_mj.depth_map), flown by the planner round that map
(planner_bars.py --obstacle-map depth): every run of pillar columns that a fresh frame shows is fitted and scored
against the layout, by how many columns it spans (runs shorter than MIN_COLUMNS are scored but not mapped), and at
each episode's end the map itself: obstacles found, missed and spurious, and each found one's error.

    python bench/depth_map_accuracy.py --episodes 20 --seed 907660
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402
from planner_bars import MappedPlanner, camera_env  # noqa: E402

from swarm_mj.depth_map import MERGE, MIN_COLUMNS, fit_circle  # noqa: E402
from swarm_mj.evaluate import EpisodeSpec, make_env, run_episode  # noqa: E402

WIDEST = 8  # runs of this many columns or more are scored together


class ScoredPlanner(MappedPlanner):
    """The mapped planner, scoring each sighting of each fresh frame against the layout before it maps it."""

    def __init__(self, env, **options) -> None:
        super().__init__(env, **options)
        self.errors = defaultdict(list)  # columns in the run (up to WIDEST) -> metres from the nearest centre

    def see(self, depth: np.ndarray, position: np.ndarray, heading: np.ndarray) -> None:
        layout = np.asarray(self.env.obstacle_xy, float).reshape(-1, 2)
        for points, ray in self.map.sightings(depth, position, heading, every_run=True):
            centre = fit_circle(points, ray, self.map.radius)
            self.errors[min(len(points), WIDEST)].append(float(np.linalg.norm(layout - centre, axis=1).min()))
        super().see(depth, position, heading)


def final_map(mapped: np.ndarray, layout: np.ndarray) -> dict:
    """The episode's map against its layout: each obstacle found (a mapped centre within MERGE) and its error."""
    if not len(mapped):
        return {"found": 0, "missed": len(layout), "spurious": 0, "errors": []}
    gap = np.linalg.norm(layout[:, None] - mapped[None], axis=-1)  # (layout, mapped)
    found = gap.min(axis=1) < MERGE
    matched = gap.min(axis=0) < MERGE
    return {"found": int(found.sum()), "missed": int((~found).sum()), "spurious": int((~matched).sum()),
            "errors": gap.min(axis=1)[found].tolist()}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=907660)
    p.add_argument("--scenario", default="static")
    args = p.parse_args(argv)
    env = make_env(camera_env(args.scenario))
    planner = ScoredPlanner(env.unwrapped, replan_every=4, rotations=12)
    maps = []
    try:
        for seed in range(args.seed, args.seed + args.episodes):
            run_episode(env, planner, EpisodeSpec(seed, None))
            maps.append(final_map(planner.map.centres, np.asarray(env.unwrapped.obstacle_xy, float).reshape(-1, 2)))
    finally:
        env.close()
    errors = [e for m in maps for e in m["errors"]]
    out = {"bench": "bench/depth_map_accuracy.py", "machine": machine(), "seed": args.seed, "episodes": args.episodes,
           "scenario": args.scenario, "min_columns": MIN_COLUMNS,
           "sightings_by_columns": {
               (f"{k}+" if k == WIDEST else str(k)): {
                   "runs": len(v), "median_error_m": float(np.median(v)), "p90_error_m": float(np.percentile(v, 90)),
                   "share_over_0.5m": float(np.mean(np.asarray(v) > 0.5)), "mapped": k >= MIN_COLUMNS}
               for k, v in sorted(planner.errors.items())},
           "final_map": {"obstacles": sum(m["found"] + m["missed"] for m in maps),
                         "found": sum(m["found"] for m in maps), "spurious": sum(m["spurious"] for m in maps),
                         "mean_error_m": float(np.mean(errors)), "max_error_m": float(np.max(errors))}}
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
